"""The URDF cell families of the 3-D campaign generator (see ``docs/campaigns.md``).

A family fixes the arms of a cell, their bases and, per joint, the box that start and goal
configurations are drawn from; :mod:`coavoid.campaign.generate3d` draws the tasks.  The
layouts and gains are those of the built-in scenarios ``two-pandas-crossing`` and
``three-arms-mixed``; the boxes keep each arm reaching over the shared space in front
of it (shoulder up, elbow bent, hand above the table) and lie inside every URDF limit.
Nothing here loads a robot.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

__all__ = ["FAMILIES", "URDF_FAMILIES", "FamilyArm"]


@dataclass(frozen=True)
class FamilyArm:
    """One arm of a cell family.

    Attributes:
        name: The arm's name in the generated scenarios.
        model: Its model, ``"urdf:NAME"``.
        base: Its base ``(x, y, z, roll, pitch, yaw)`` [m, rad] before the drawn jitter.
        box: Per joint, the ``(low, high)`` range of start and goal values [rad], within
            the URDF's limits (the generator also keeps ``joint_margin`` from them).
        kp: The arm's own ``kp``, or ``None`` for the campaign's.
        kv_joints: The arm's own per-joint damping [N m s/rad] (empty: the campaign's
            ``kv``).
    """

    name: str
    model: str
    base: tuple[float, float, float, float, float, float]
    box: tuple[tuple[float, float], ...]
    kp: float | None = None
    kv_joints: tuple[float, ...] = ()


_PANDA_BOX = ((-1.4, 1.4), (-0.3, 1.2), (-0.8, 0.8), (-2.6, -0.8), (-1.0, 1.0), (1.0, 3.0),
              (-0.5, 2.0))
_UR5_BOX = ((-1.4, 1.4), (-2.2, -0.6), (0.6, 2.4), (-2.6, -0.8), (-2.4, -0.8), (-1.5, 1.5))
_XARM7_BOX = ((-1.4, 1.4), (-0.3, 1.0), (-0.8, 0.8), (0.3, 1.8), (-1.0, 1.0), (0.0, 1.4),
              (-1.5, 1.5))

#: The families by name.  ``two-pandas``: the bases of ``two-pandas-crossing`` (1.0 m
#: apart, facing each other); ``two-ur5``: two UR5s 1.1 m apart facing each other (their
#: hands meet over the middle; at 1.0 m a draw is safe at start and goal less often, at
#: 1.2 m its straight paths meet less often); ``panda-ur5-xarm7``: the cell of
#: ``three-arms-mixed``, the xArm7 with its own ``kp`` and per-joint damping (its wrist is
#: nearly massless: one ``kv`` for all its joints would leave fixed-step RK4 at 1 ms).
FAMILIES: dict[str, tuple[FamilyArm, ...]] = {
    "two-pandas": (
        FamilyArm("left", "urdf:panda", (0.0, 0.0, 0.0, 0.0, 0.0, 0.0), _PANDA_BOX),
        FamilyArm("right", "urdf:panda", (1.0, 0.0, 0.0, 0.0, 0.0, math.pi), _PANDA_BOX),
    ),
    "two-ur5": (
        FamilyArm("left", "urdf:ur5", (0.0, 0.0, 0.0, 0.0, 0.0, 0.0), _UR5_BOX),
        FamilyArm("right", "urdf:ur5", (1.1, 0.0, 0.0, 0.0, 0.0, math.pi), _UR5_BOX),
    ),
    "panda-ur5-xarm7": (
        FamilyArm("panda", "urdf:panda", (0.0, 0.0, 0.0, 0.0, 0.0, 0.0), _PANDA_BOX),
        FamilyArm("ur5", "urdf:ur5", (1.25, 0.0, 0.0, 0.0, 0.0, math.pi), _UR5_BOX),
        FamilyArm("xarm7", "urdf:xarm7", (0.55, 0.95, 0.0, 0.0, 0.0, -0.5 * math.pi),
                  _XARM7_BOX, kp=3.0, kv_joints=(4.9, 5.7, 4.4, 4.1, 0.44, 0.65, 0.07)),
    ),
}
#: The names of the URDF families, in the order of :data:`FAMILIES`.
URDF_FAMILIES: tuple[str, ...] = tuple(FAMILIES)
