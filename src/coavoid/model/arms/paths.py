"""Forward kinematics of a whole logged path at once (numpy, vectorised over samples).

A run logs tens of thousands of samples; its metrics (``path_length``) and figures need
the end-effector position at every one.  Calling :meth:`Arm.end_effector
<coavoid.model.arms.base.Arm.end_effector>` per sample costs a few microseconds of
interpreter overhead each (tens of microseconds through Pinocchio), which made the
metrics of a 20 s two-Panda run cost seconds.  These functions compute the same
positions for all samples with a handful of array operations per joint.

They follow the conventions of :mod:`coavoid.model.arms.planar` and of
:func:`~coavoid.model.arms.serial_kernels.serial_frames` exactly (the same products in
the same order per sample), so they agree with the per-sample kernels to rounding;
``tests/model/test_paths.py`` checks that on random paths.
"""

from __future__ import annotations

import numpy as np

__all__ = ["planar_tip_path", "serial_point_path"]


def planar_tip_path(q_path: np.ndarray, lengths: np.ndarray, base: np.ndarray) -> np.ndarray:
    """Return the tip of the last link of a planar arm at every sample.

    .. math::

        p = (x_b, y_b) + sum_l L_l (cos theta_l, sin theta_l),
        theta_l = psi + q_0 + ... + q_l

    Args:
        q_path: Joint angles, ``(T, n)`` [rad].
        lengths: Link lengths ``(n,)`` [m].
        base: Base pose ``(x [m], y [m], yaw [rad])``.

    Returns:
        Tip positions ``(T, 3)`` [m] (z = 0).
    """
    q_path = np.asarray(q_path, dtype=float)
    th = base[2] + np.cumsum(q_path, axis=1)
    out = np.zeros((q_path.shape[0], 3))
    out[:, 0] = base[0] + np.cos(th) @ lengths
    out[:, 1] = base[1] + np.sin(th) @ lengths
    return out


def serial_point_path(q_path: np.ndarray, placements: np.ndarray, axes: np.ndarray,
                      base: np.ndarray, body: int, local: np.ndarray) -> np.ndarray:
    """Return a point fixed to ``body`` of a serial revolute chain at every sample.

    Body 0 is the base frame ``base``; body ``k + 1`` is joint ``k``'s frame after its
    rotation, ``F_{k+1} = F_k P_k Rot(a_k, q_k)`` from the identity (``placements[0]``
    places joint 0 in the world), Rodrigues' ``c I + s [a]x + (1 - c) a a^T``.

    Args:
        q_path: Joint angles, ``(T, n)`` [rad].
        placements: Joint placements ``(n, 4, 4)``
            (:class:`~coavoid.model.arms.serial_kernels.SerialChain`).
        axes: Joint axes ``(n, 3)``, unit, in their joints' frames.
        base: Base placement ``(4, 4)``.
        body: Body index, 0 (base) to ``n``.
        local: The point in the body's frame ``(3,)`` [m].

    Returns:
        Positions ``(T, 3)`` [m] in the world frame.
    """
    q_path = np.asarray(q_path, dtype=float)
    n_t = q_path.shape[0]
    local = np.asarray(local, dtype=float)
    if body == 0:
        return np.broadcast_to(base[:3, 3] + base[:3, :3] @ local, (n_t, 3)).copy()
    rot_p = np.broadcast_to(np.eye(3), (n_t, 3, 3))
    pos = np.zeros((n_t, 3))
    for k in range(body):
        P = placements[k]
        pos = pos + rot_p @ P[:3, 3]
        rot_j = rot_p @ P[:3, :3]
        a = axes[k]
        c = np.cos(q_path[:, k])[:, None, None]
        s = np.sin(q_path[:, k])[:, None, None]
        cross = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
        rot = c * np.eye(3) + s * cross + (1.0 - c) * np.outer(a, a)
        rot_p = rot_j @ rot
    return pos + rot_p @ local
