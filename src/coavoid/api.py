"""Thin conveniences for scripts.

A cell in a few lines, a controller by its kind with the paper's gains as defaults, the
paper's example and the built-in scenarios.

Everything here builds the same objects as a scenario file does (the pairs of
:func:`make_cell` are those of :func:`~coavoid.scenarios.build.build`); nothing here has
logic of its own beyond choosing defaults and checking arguments::

    import coavoid
    cell = coavoid.make_cell([coavoid.PlanarArm(lengths=[1, 1]),
                              coavoid.PlanarArm(lengths=[1, 1], base=[0.3, 0])])
    ctrl = coavoid.make_controller(cell, "cooperative", q_goal=[...])
    res = coavoid.simulate(cell, ctrl, q0, duration=8.0, dt=1e-3)
    res.metrics()["min_distance"]
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from os import PathLike
from typing import Any

import numpy as np

from coavoid.control import options as o
from coavoid.control import registry
from coavoid.control.gains import ArmGains, check_pair_values
from coavoid.control.options import CONTROLLER_KINDS as CONTROLLER_KINDS  # re-exported
from coavoid.control.options import GEOMETRIES
from coavoid.errors import InputError
from coavoid.model.cell import Capsule, Cell


def urdf_arm(source: str, *, base: Sequence[float] = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0),
             name: str | None = None, locked: Mapping[str, float] | None = None,
             gravity: Sequence[float] = (0.0, 0.0, -9.81)) -> Any:
    """Return a URDF arm (see ``docs/urdf.md``).

    Args:
        source: An example-robot-data name (``"panda"``, ``"ur5"``, ...; see
            :func:`coavoid.model.arms.urdf.robot_names`), optionally prefixed ``urdf:``,
            or a URDF file path.
        base: The base pose ``[x, y, z, roll, pitch, yaw]`` [m, rad].
        name: The arm's name; defaults to the robot name or the file's stem.
        locked: Joint values to lock (fingers, extra joints), by joint name [rad or m].
        gravity: The gravity vector in the world frame [m/s^2].

    Returns:
        A :class:`~coavoid.model.arms.urdf.UrdfArm`.

    Raises:
        InputError: If ``source`` is neither a string nor a path (the arm's own
            constructor raises for an unknown robot or an unreadable file).
    """
    from pathlib import Path

    from coavoid.model.arms.urdf import UrdfArm

    if not isinstance(source, str | PathLike):
        raise InputError(f"source: expected a robot name or a URDF path, got {source!r}")
    source = str(source)
    if name is None:
        plain = source[5:] if source.startswith("urdf:") else source
        name = Path(plain).stem if plain.endswith(".urdf") else plain
    return UrdfArm(source=source, base=base, name=name, gravity=gravity, locked=locked)


def make_cell(arms: Sequence[Any], *, r: float = o.R_COLLISION, R: float = o.R_DETECTION,
              k_a: float = o.K_A, delta: float = o.DELTA, geometry: str = o.GEOMETRY,
              self_collision: bool = False, link_radius: float = o.LINK_RADIUS,
              capsule_margin: float = o.CAPSULE_MARGIN,
              capsules: Sequence[Sequence[Capsule] | None] | None = None,
              pairs: Mapping[tuple[int, int], Mapping[str, float]] | None = None) -> Cell:
    """Return a :class:`~coavoid.model.cell.Cell` of ``arms`` with the pairs a scenario would give.

    The defaults are the paper's (section 5.1): ``r`` = 0.1 m, ``R`` = 0.6 m,
    ``k_a`` = 0.5, ``delta`` = 0.1.

    Args:
        arms: The arms (:class:`~coavoid.model.arms.planar.PlanarArm`, URDF arms from
            :func:`urdf_arm`), at least one.
        r: Collision radius of every pair [m], ``0 < r < R``.
        R: Detection radius of every pair [m].
        k_a: Avoidance gain of every pair.
        delta: Weight constant of every pair.
        geometry: ``"end-effector"`` (the paper: one pair of end-effector points per two
            arms), ``"capsules"`` (link capsules: along planar links of radius
            ``link_radius``, fitted to URDF collision meshes, or ``capsules`` given per
            arm; every two capsules of different arms that can meet) or ``"meshes"``
            (URDF arms only: the convex hulls of the collision meshes, the capsules as
            broad phase).
        self_collision: Add the pairs of one arm's capsules two or more bodies apart.
        link_radius: Radius of the capsules along planar links [m], >= 0.
        capsule_margin: Inflation of every capsule [m], >= 0.
        capsules: Per arm, its capsules or ``None`` (fitted / along the links); one entry
            per arm.
        pairs: Overrides of ``r``, ``R``, ``k_a``, ``delta`` for the pairs between two
            arms, keyed by the two arm indices, e.g. ``{(0, 1): {"r": 0.05}}``.

    Returns:
        The cell, with its capsules and (for ``"meshes"``) its meshes.

    Raises:
        InputError: For no arm, an unknown ``geometry``, a negative or non-finite radius
            or margin, not ``0 < r < R``, a ``k_a`` or ``delta`` that is not finite and > 0
            (also in ``pairs``; the ranges of
            :data:`~coavoid.control.options.PAIR_GAIN_BOUNDS`), a ``capsules`` list of the
            wrong length or given with ``"end-effector"``, ``"meshes"`` with a planar arm
            or given capsules, or a ``pairs`` key that is not two arm indices or a value
            key outside ``r, R, k_a, delta``.
    """
    from coavoid.scenarios.build import PairValues, arm_capsules, arm_meshes, cell_pairs

    arms = list(arms)
    if not arms:
        raise InputError("make_cell: need at least one arm")
    if geometry not in GEOMETRIES:
        raise InputError(f"unknown geometry {geometry!r}; valid: {', '.join(GEOMETRIES)}")
    for name, v in (("r", r), ("R", R), ("link_radius", link_radius),
                    ("capsule_margin", capsule_margin)):
        if not (isinstance(v, int | float) and math.isfinite(v) and v >= 0):
            raise InputError(f"{name} must be a finite number >= 0, got {v!r}")
    if not 0 < r < R:
        raise InputError(f"need 0 < r < R, got r = {r!r}, R = {R!r}")
    given = list(capsules) if capsules is not None else [None] * len(arms)
    if len(given) != len(arms):
        raise InputError("capsules: need one entry per arm (a sequence of Capsule or None)")
    caps: list[list[Capsule]] = [[] for _ in arms]
    meshes = None
    if geometry == "end-effector":
        if any(g for g in given):
            raise InputError("capsules are used by geometry 'capsules'; this cell has "
                             "geometry 'end-effector'")
    else:
        caps = [arm_capsules(arm, given=g, link_radius=link_radius, margin=capsule_margin)
                for arm, g in zip(arms, given, strict=True)]
    if geometry == "meshes":
        for i, (arm, g) in enumerate(zip(arms, given, strict=True)):
            if arm.planar or g:
                raise InputError(f"geometry 'meshes' needs URDF arms with their own collision "
                                 f"meshes; arm {i} ({arm.name}) is planar or has capsules "
                                 "given; use 'capsules'")
        meshes = [arm_meshes(arm, c, i) for i, (arm, c) in enumerate(zip(arms, caps, strict=True))]
    overrides: dict[tuple[int, int], PairValues] = {}
    for key, vals in (pairs or {}).items():
        try:
            i, j = sorted(int(k) for k in key)
        except (TypeError, ValueError):
            raise InputError(f"pairs: keys are (arm, arm) index pairs, got {key!r}") from None
        bad = set(vals) - {"r", "R", "k_a", "delta"}
        if bad or not (0 <= i < j < len(arms)):
            raise InputError(f"pairs[{key!r}]: arms must be two indices below {len(arms)} and "
                             f"keys among r, R, k_a, delta (got {sorted(vals)})")
        overrides[(i, j)] = (vals.get("r"), vals.get("R"), vals.get("k_a"), vals.get("delta"))
    pair_list = cell_pairs(arms, caps, geometry=geometry, r=r, R=R, k_a=k_a, delta=delta,
                           self_collision=self_collision, overrides=overrides)
    cell = Cell(arms, pair_list, caps, meshes=meshes)
    check_pair_values(cell)
    return cell


_GAIN_NAMES = tuple(f.name for f in dataclasses.fields(ArmGains))


def make_controller(cell: Cell, kind: str = o.CONTROLLER_KIND, *, q_goal: Sequence[float],
                    k_p: float | None = None, k_v: float | None = None,
                    mu_o: float | None = None, rho: float | None = None,
                    mu_eps: float | None = None, k_eps: float | None = None,
                    gains: Sequence[ArmGains] | str | None = None,
                    kp_reading: str = o.KP_READING, **options: Any) -> Any:
    """Return a controller of ``kind`` (one of :data:`CONTROLLER_KINDS`) for ``cell``.

    The gains carry the paper's names (see ``docs/math.md``, The law).  ``k_a`` and
    ``delta`` belong to the pairs (see :func:`make_cell`).  The scalar gains apply to
    every arm; ``gains`` replaces them per arm.  Where no gain is given, a closed-form
    kind on a cell with a URDF arm gets gains chosen from the robot (``gains="auto"``,
    :func:`~coavoid.control.cooperative.tuning.auto_gains` at a 1 ms control period,
    ``docs/math.md``, Gains that fit the robot); every other case gets the paper's section
    5.1 values, the defaults of :mod:`coavoid.control.options`.  ``gains="auto"`` asks
    for the rule explicitly, with the scalar gains given winning over it.

    Args:
        cell: The cell to control.
        kind: The controller kind, one of :data:`CONTROLLER_KINDS` (the baselines:
            ``docs/baselines.md``).
        q_goal: The stacked goal joint values, ``(n_dof,)`` [rad], finite.
        k_p: Tracking gain; the stiffness is ``k_p^2`` under ``kp_reading = "eq11"``.
        k_v: Damping [N m s/rad].
        mu_o: Tracking saturation.
        rho: Robust term gain.
        mu_eps: Deadlock perturbation magnitude (0: off).
        k_eps: Deadlock perturbation gain (0: off).
        gains: One :class:`~coavoid.control.gains.ArmGains` per arm, replacing the scalar
            gains and the ArmGains fields in ``options``; or ``"auto"`` (above).
        kp_reading: How ``k_p`` is read, one of
            :data:`~coavoid.control.options.KP_READINGS`.
        **options: Passed to the controller's class: for the closed-form kinds
            (:class:`~coavoid.control.cooperative.controller.CooperativeController`) e.g.
            ``detour_step``, ``detour_mode``, ``detector``, ``eta``, and the ArmGains
            fields ``k_v_joints``, ``rho_eps``, ``stall_speed``, ...; for ``cbf-qp``
            (:class:`~coavoid.control.cbf_qp.controller.CbfQpController`) ``alpha1``,
            ``alpha2``, ``qp_solver``, ``torque_limit``, ``margin``; for ``mpc``
            (:class:`~coavoid.control.mpc.controller.MpcController`) ``control_period``
            (required), ``horizon``, ``torque_weight``, ``torque_limit``; for every kind
            ``goal_tol``, the goal tolerance of its runs [rad] (``converged``,
            ``stalled``; default :data:`~coavoid.control.options.GOAL_TOL`).

    Returns:
        The controller built by the kind's
            :class:`~coavoid.control.registry.ControllerKind`.

    Raises:
        InputError: For an unknown ``kind``, ``k_v_joints`` without ``gains`` in a cell
            of several arms, ArmGains fields given beside ``gains``, ``gains`` that are
            not one ArmGains per arm, a gain out of its range (NaN, ``k_v < 0``, ...: the
            ranges of :data:`~coavoid.control.options.ARM_GAIN_BOUNDS` and, for the
            cell's pairs, :data:`~coavoid.control.options.PAIR_GAIN_BOUNDS`; the message
            names the gain), a ``q_goal`` of the wrong shape or not finite, a missing
            required option or an unknown option.
    """
    entry = registry.get(kind)
    arm_opts = {k: options.pop(k) for k in list(options) if k in _GAIN_NAMES}
    given = (("k_p", k_p), ("k_v", k_v), ("mu_o", mu_o), ("rho", rho), ("mu_eps", mu_eps),
             ("k_eps", k_eps))
    scalars: dict[str, Any] = {name: value for name, value in given if value is not None}
    if isinstance(gains, str):
        if gains != "auto":
            raise InputError(f"gains: expected one ArmGains per arm or 'auto', got {gains!r}")
        if kind not in o.CLOSED_FORM_KINDS:
            raise InputError(f"gains='auto' chooses the gains of the closed-form kinds "
                             f"{', '.join(o.CLOSED_FORM_KINDS)}, not {kind!r}")
    elif gains is None and not scalars and not arm_opts and kind in o.CLOSED_FORM_KINDS \
            and any(getattr(arm, "urdf_path", None) is not None for arm in cell.arms):
        gains = "auto"
    if gains in ("auto", None) and "k_v_joints" in arm_opts and cell.n_arms > 1:
        raise InputError("k_v_joints differs per arm: give gains=(ArmGains(...), ...)")
    if gains == "auto":
        from coavoid.control.cooperative.tuning import auto_gains

        gains = auto_gains(cell, **scalars, **arm_opts)
    elif gains is None:
        paper: dict[str, Any] = {"k_p": o.K_P, "k_v": o.K_V, "mu_o": o.MU_O, "rho": o.RHO,
                 "mu_eps": o.MU_EPS, "k_eps": o.K_EPS, **scalars}
        gains = tuple(ArmGains(**paper, **arm_opts) for _ in cell.arms)
    elif arm_opts or scalars:
        raise InputError(f"give {', '.join(sorted({*arm_opts, *scalars}))} inside "
                         "gains=(ArmGains...)")
    goal = np.asarray(q_goal, dtype=float)
    if goal.shape != (cell.n_dof,) or not np.all(np.isfinite(goal)):
        raise InputError(f"q_goal: expected {cell.n_dof} finite stacked joint values, got "
                         f"shape {goal.shape}")
    valid = entry.option_names()
    for name, what in entry.required.items():
        if name not in options:
            raise InputError(f"{kind} needs {name}= ({what})")
    bad = sorted(set(options) - valid)
    if bad:
        raise InputError(f"unknown option(s) {', '.join(bad)} for controller {kind!r}; valid: "
                         f"{', '.join(sorted(valid | set(_GAIN_NAMES)))}")
    return entry.build(cell, goal, gains, kp_reading, **options)  # each checks its gains


def from_scenario(name_or_path: str | PathLike[str]) -> Any:
    """Return the ready-to-run setup of a built-in scenario or a scenario file.

    Args:
        name_or_path: A built-in scenario's name (see ``coavoid scenarios``) or the path
            of a scenario file (``docs/scenarios.md``).

    Returns:
        A :class:`~coavoid.scenarios.build.Setup`: ``.cell``, ``.controller``, ``.q0``,
            ``.q_goal``, ``.simulate()``.

    Raises:
        ScenarioError: If the scenario is unknown, unreadable or invalid.
    """
    from coavoid.scenarios import load_scenario
    from coavoid.scenarios.build import build

    return build(load_scenario(name_or_path))


def paper_example() -> Any:
    """Return the paper's example (section 5.1) ready to run.

    Two planar 2-link arms 0.3 m apart swapping places under the cooperative law with
    the paper's gains (the plant: ``docs/math.md``, Plant).
    ``paper_example().simulate().metrics()``.

    Returns:
        The :class:`~coavoid.scenarios.build.Setup` of the built-in scenario
            ``paper-dual-2dof``.
    """
    return from_scenario("paper-dual-2dof")
