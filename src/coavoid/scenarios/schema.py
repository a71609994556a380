"""The scenario file format (``docs/scenarios.md``): the frozen dataclasses of a TOML file.

:mod:`coavoid.scenarios.io` reads the files into them, :mod:`coavoid.scenarios.validate`
holds the value checkers.

A scenario file is a contract with outside tools, so the key names below are fixed; new
keys may be added, none renamed or dropped.  Layout::

    name, description, duration, dt, integrator, rtol, atol, gravity, wall_time_limit
    [controller]        gains of the control law (all optional, defaults = paper example)
    [safety]            r, R (required), geometry, [[safety.pairs]] per-pair overrides
    [[arms]]            one table per arm: model, links, masses, com, inertias, base,
                        q0, q_goal, qd0 and optional per-arm gain overrides
    [plant]             optional: engine ("coavoid" | "mujoco") and, for MuJoCo, the
                        robustness settings (model errors, disturbance, actuator limits,
                        noise, delay); see PlantSpec

Units are SI throughout: metres, kilograms, kg m^2, radians, seconds.

Validation happens at construction: every dataclass checks and normalizes its own values
in ``__post_init__`` (lists become tuples of floats, planar bases get their yaw, dependent
defaults such as ``com = l/2`` are filled in), so a spec built directly in Python is held
to the same rules as one read from a file.  Every refusal is a
:class:`~coavoid.errors.ScenarioError` whose ``field`` is the dotted path of the offending
key (``controller.kv``, ``arms[1].q0``, ``safety.pairs[0].r``) and whose text is one line
that says what is wrong and, for choices, lists the valid values.

NaN and infinite values are refused everywhere except ``mu_o`` (controller or per arm),
where ``inf`` means "no tracking saturation", and ``torque_limit`` (controller or per arm),
where it means "no limit", an arm's ``velocity_limit`` (no limit), and the ``[plant]`` keys
``torque_limit`` (no saturation),
``disturbance_tau`` (a persistent disturbance) and ``continue_after_collision`` (to the
end).  In a mapping given to :func:`parse_scenario` (for instance one
produced by :meth:`Scenario.to_dict`) these may also be the string ``"inf"``.
"""
from __future__ import annotations

import dataclasses
import math
import numbers
from collections.abc import Mapping
from typing import Any

from coavoid.control import options as o
from coavoid.control import registry
from coavoid.control.options import (
    ARM_MODELS,
    BOUNDED_KINDS,
    CBF_WEIGHTS,
    CONTROLLER_KINDS,
    DEADLOCK_DETECTORS,
    DETOUR_MODES,
    GAIN_MODES,
    GEOMETRIES,
    GRAVITY_COMPENSATIONS,
    INTEGRATORS,
    KP_READINGS,
    LIMIT_MODES,
    MUJOCO_INTEGRATORS,
    PERTURBATIONS,
    PLANNED_CONTROLLER_KINDS,
    PLANNED_GEOMETRIES,
    PLANT_ENGINES,
    QP_SOLVERS,
)
from coavoid.errors import ScenarioError
from coavoid.scenarios import validate as val
from coavoid.scenarios.validate import set_field as _set

__all__ = [
    "ARM_MODELS",
    "CONTROLLER_KINDS",
    "DEADLOCK_DETECTORS",
    "GEOMETRIES",
    "INTEGRATORS",
    "KP_READINGS",
    "PLANNED_CONTROLLER_KINDS",
    "PLANNED_GEOMETRIES",
    "QP_SOLVERS",
    "CBF_WEIGHTS",
    "ArmSpec",
    "CapsuleSpec",
    "ControllerSpec",
    "GRAVITY_COMPENSATIONS",
    "MUJOCO_INTEGRATORS",
    "PERTURBATIONS",
    "PLANT_ENGINES",
    "PairSpec",
    "PlantSpec",
    "SafetySpec",
    "Scenario",
]


# --------------------------------------------------------------------------- specs


def _plain(value: Any) -> Any:
    """Return plain JSON-able data.

    Dataclasses become dicts (None fields dropped), tuples lists, infinities the strings
    "inf" / "-inf".
    """
    if dataclasses.is_dataclass(value) and not isinstance(value, type):
        out: dict[str, Any] = {}
        for f in dataclasses.fields(value):
            if not f.metadata.get("toml", True):
                continue
            v = getattr(value, f.name)
            if v is None:
                continue
            out[f.name] = _plain(v)
        prune = getattr(value, "_prune", None)
        if prune is not None:
            prune(out)
        return out
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return value



@dataclasses.dataclass(frozen=True, kw_only=True)
class ControllerSpec:
    """Gains of the control law (``[controller]``; see ``docs/math.md``, The law).

    .. math::

        u = u_o + u_a − k_v q̇ + u_d + u_ε

    (``u = u_o + u_a - k_v q_dot + u_d + u_eps``: tracking, paper eq. 5; avoidance, eqs.
    8-9 and 12; damping; robust term; deadlock perturbation).  The defaults are the
    paper's example (:mod:`coavoid.control.options`).

    ``kind = "mpc"`` is the receding-horizon baseline (planar end-effector cells, and the
    scenario's ``control_period`` > 0 as its step); see ``docs/mpc.md``.  The CBF-QP
    filter (``kind = "cbf-qp"``, :mod:`coavoid.control.cbf_qp.controller`) uses ``kp``,
    ``kp_reading``, ``mu_o`` and ``kv`` for its nominal torque.  ``torque_limit`` is a
    constraint of the optimisation-based kinds (``cbf-qp`` and ``mpc``); the closed-form
    kinds refuse a finite one (actuator saturation of the plant is a separate setting).
    See ``docs/baselines.md``.

    Attributes:
        kind: The controller kind, one of
            :data:`~coavoid.control.options.CONTROLLER_KINDS`.
        kp: Tracking gain, > 0.  Under the paper's eq. 11 reading (``kp_reading =
            "eq11"``, the default) the quadratic zone has stiffness ``kp**2`` [N m/rad]
            and the saturated zone a torque of size ``kp * mu_o``; ``"section5"`` reads
            it as stiffness ``kp``.
        kp_reading: How ``kp`` is read, one of
            :data:`~coavoid.control.options.KP_READINGS`.
        mu_o: Tracking saturation, > 0 (``inf``: none).
        kv: Damping [N m s/rad], > 0.
        ka: Avoidance gain, > 0.
        delta: Approach offset of ``W`` [m/s], > 0.
        rho: Robust-term bound [N m], >= 0.
        rho_eps: Boundary layer of the robust term [rad/s], >= 0 (0: the discontinuous
            term).
        mu_eps: Deadlock perturbation amplitude [N m], >= 0 (0: off).
        k_eps: Activation threshold of the perturbation, ``0 <= k_eps < mu_eps`` when
            it is on.
        deadlock_detector: One of :data:`~coavoid.control.options.DEADLOCK_DETECTORS`.
        stall_speed: "stall" detector: joint speed threshold [rad/s], > 0.
        stall_error: "stall" detector: joint error threshold [rad], > 0.
        stall_dwell: "stall" detector: dwell time [s], > 0.
        stall_filter: "stall" detector: filter time constant [s], > 0.
        eta: Gain of the artificial-potential-field baseline (``kind = "apf"``), > 0;
            ``None`` leaves it to the controller's default.
        detour_step: Detour supervisor step for true local minima [rad], >= 0 (0: off);
            needs ``mu_eps > 0`` and ``deadlock_detector = "stall"``.
        detour_timeout: Longest detour [s], > 0.
        detour_tol: A detour ends within this joint distance of its waypoint [rad], > 0.
        detour_mode: "deflect" (the stalled arm's goal moves along its tie-break row) or
            "yield" (priority yielding: arms that have not reached their goals, then arms
            listed first, have way; the others back off).
        mpc_horizon: MPC horizon in intervals of the plan, an integer >= 1.
        mpc_torque_weight: MPC weight of ``|u|^2`` against the tracking potential and
            kinetic energy, >= 0.
        mpc_margin: MPC clearance added to ``r`` in its distance constraints [m], >= 0.
        cbf_alpha1: First gain of the CBF-QP's exponential barrier [1/s], > 0.
        cbf_alpha2: Second gain of the CBF-QP's exponential barrier [1/s], > 0.
        cbf_margin: CBF-QP clearance added to r in the barrier [m], >= 0 and below every
            pair's R - r.
        cbf_weight: CBF-QP objective, one of :data:`~coavoid.control.options.CBF_WEIGHTS`.
        qp_solver: CBF-QP solver, one of :data:`~coavoid.control.options.QP_SOLVERS`.
        torque_limit: Bound on each joint's torque without the gravity compensation
            [N m], > 0 (``inf``: none); finite for ``cbf-qp`` and ``mpc`` only.
        gains: ``"given"`` (the gains above) or ``"auto"`` (chosen from the robot's
            inertia bounds, limits and the control period; the keys given explicitly,
            here or in ``[[arms]]``, still win): one of
            :data:`~coavoid.control.options.GAIN_MODES`; ``None`` (the default):
            ``"auto"`` for a closed-form kind on a cell with a URDF arm, else
            ``"given"`` (:meth:`gain_mode`).
        limits: ``"none"`` (the paper's unbounded law) or ``"urdf"`` (the bounded-torque
            law within every arm's effort and velocity limits, for the kinds of
            :data:`~coavoid.control.options.BOUNDED_KINDS`): one of
            :data:`~coavoid.control.options.LIMIT_MODES`; ``None`` (the default):
            ``"urdf"`` for those kinds on a cell with a URDF arm, else ``"none"``
            (:meth:`limit_mode`).
        deadlock: ``"auto"`` (the default handling of a cell of two or more arms for the
            deadlock keys not given: the perturbation, the stall detector and the
            escalating supervisor, :mod:`coavoid.control.cooperative.deadlock`) or
            ``"given"`` (the keys as written): one of
            :data:`~coavoid.control.options.DEADLOCK_MODES`.
        gravity_observer: The bounded law only: the share, in ``[0, 0.99]``, of every
            joint's gravity bound that its momentum observer may add to compensate a
            torque the model misses (a mass error); 0: no observer.
        goal_tol: Goal tolerance [rad], finite and > 0, of every kind: the run has
            converged when its joint error ``|q - q_goal|`` reaches it and stays within it
            to the end, and is ``stalled`` when it ends above it with no progress for the
            last second (:mod:`coavoid.sim.liveness`).
    """

    kind: str = o.CONTROLLER_KIND
    kp: float = o.K_P
    kp_reading: str = o.KP_READING
    mu_o: float = o.MU_O
    kv: float = o.K_V
    ka: float = o.K_A
    delta: float = o.DELTA
    rho: float = o.RHO
    rho_eps: float = o.RHO_EPS
    mu_eps: float = o.MU_EPS
    k_eps: float = o.K_EPS
    deadlock_detector: str = o.DEADLOCK_DETECTOR
    stall_speed: float = o.STALL_SPEED
    stall_error: float = o.STALL_ERROR
    stall_dwell: float = o.STALL_DWELL
    stall_filter: float = o.STALL_FILTER
    eta: float | None = None
    detour_step: float = o.DETOUR_STEP
    detour_timeout: float = o.DETOUR_TIMEOUT
    detour_tol: float = o.DETOUR_TOL
    detour_mode: str = o.DETOUR_MODE
    mpc_horizon: int = o.MPC_HORIZON
    mpc_torque_weight: float = o.MPC_TORQUE_WEIGHT
    mpc_margin: float = o.MPC_MARGIN
    cbf_alpha1: float = o.CBF_ALPHA1
    cbf_alpha2: float = o.CBF_ALPHA2
    cbf_margin: float = o.CBF_MARGIN
    cbf_weight: str = o.CBF_WEIGHT
    qp_solver: str = o.QP_SOLVER
    torque_limit: float = o.TORQUE_LIMIT
    gains: str | None = None
    limits: str | None = None
    gravity_observer: float = o.GRAVITY_OBSERVER
    deadlock: str = o.DEADLOCK_MODE
    goal_tol: float = o.GOAL_TOL

    def __post_init__(self) -> None:
        """Check and normalize the fields (raises :class:`~coavoid.errors.ScenarioError`)."""
        if self.gains is not None:
            _set(self, "gains", val.choice(self.gains, "gains", GAIN_MODES, what="gain mode"))
        if self.limits is not None:
            _set(self, "limits", val.choice(self.limits, "limits", LIMIT_MODES,
                                         what="limit mode"))
        _set(self, "kind", val.choice(self.kind, "kind", CONTROLLER_KINDS,
                                   planned=PLANNED_CONTROLLER_KINDS, what="controller kind"))
        _set(self, "kp", val.positive(self.kp, "kp"))
        _set(self, "kp_reading", val.choice(self.kp_reading, "kp_reading", KP_READINGS,
                                         what="kp reading"))
        _set(self, "mu_o", val.positive(self.mu_o, "mu_o", allow_inf=True))
        _set(self, "kv", val.positive(self.kv, "kv"))
        _set(self, "ka", val.positive(self.ka, "ka"))
        _set(self, "delta", val.positive(self.delta, "delta"))
        _set(self, "rho", val.nonnegative(self.rho, "rho"))
        _set(self, "rho_eps", val.nonnegative(self.rho_eps, "rho_eps"))
        _set(self, "mu_eps", val.nonnegative(self.mu_eps, "mu_eps"))
        _set(self, "k_eps", val.nonnegative(self.k_eps, "k_eps"))
        if self.mu_eps > 0.0 and not self.k_eps < self.mu_eps:
            raise ScenarioError(
                f"must be smaller than mu_eps ({self.mu_eps!r}) when the deadlock "
                f"perturbation is on, got {self.k_eps!r}",
                field="k_eps",
            )
        _set(self, "deadlock_detector", val.choice(self.deadlock_detector, "deadlock_detector",
                                                DEADLOCK_DETECTORS, what="deadlock detector"))
        for name in ("stall_speed", "stall_error", "stall_dwell", "stall_filter"):
            _set(self, name, val.positive(getattr(self, name), name))
        _set(self, "eta", val.optional_positive(self.eta, "eta"))
        _set(self, "detour_step", val.nonnegative(self.detour_step, "detour_step"))
        _set(self, "detour_timeout", val.positive(self.detour_timeout, "detour_timeout"))
        _set(self, "detour_tol", val.positive(self.detour_tol, "detour_tol"))
        _set(self, "detour_mode", val.choice(self.detour_mode, "detour_mode", DETOUR_MODES,
                                          what="detour mode"))
        _set(self, "cbf_alpha1", val.positive(self.cbf_alpha1, "cbf_alpha1"))
        _set(self, "cbf_alpha2", val.positive(self.cbf_alpha2, "cbf_alpha2"))
        _set(self, "cbf_margin", val.nonnegative(self.cbf_margin, "cbf_margin"))
        _set(self, "cbf_weight", val.choice(self.cbf_weight, "cbf_weight", CBF_WEIGHTS,
                                         what="CBF weight"))
        _set(self, "qp_solver", val.choice(self.qp_solver, "qp_solver", QP_SOLVERS,
                                        what="QP solver"))
        _set(self, "torque_limit", val.positive(self.torque_limit, "torque_limit", allow_inf=True))
        _set(self, "goal_tol", val.positive(self.goal_tol, "goal_tol"))
        _set(self, "deadlock", val.choice(self.deadlock, "deadlock", o.DEADLOCK_MODES,
                                       what="deadlock mode"))
        _set(self, "gravity_observer", val.nonnegative(self.gravity_observer,
                                                       "gravity_observer"))
        if self.detour_step > 0 and (self.mu_eps <= 0 or self.deadlock_detector != "stall"):
            raise ScenarioError("detours are triggered by the stall detector: they need "
                                "mu_eps > 0 and deadlock_detector = 'stall'",
                                field="detour_step")
        h = self.mpc_horizon
        if isinstance(h, bool) or not isinstance(h, numbers.Integral) or h < 1:
            raise ScenarioError(f"must be an integer >= 1 (intervals of the plan), got "
                                f"{val.describe(h)}", field="mpc_horizon")
        _set(self, "mpc_horizon", int(h))
        _set(self, "mpc_torque_weight", val.nonnegative(self.mpc_torque_weight,
                                                     "mpc_torque_weight"))
        _set(self, "mpc_margin", val.nonnegative(self.mpc_margin, "mpc_margin"))
        val.check_bounds(self)
        limited = registry.kinds_with_option("torque_limit")
        if math.isfinite(self.torque_limit) and self.kind not in limited:
            raise ScenarioError(f"is a constraint of the kinds {val.quoted_and(limited)} only "
                                f"(kind is {self.kind!r}); leave it at inf", field="torque_limit")
        if self.limits == "urdf" and self.kind not in BOUNDED_KINDS:
            raise ScenarioError(f"'urdf' is the bounded law of the kinds "
                                f"{val.quoted_and(BOUNDED_KINDS)} (kind is {self.kind!r}); "
                                "cbf-qp takes the limits as constraints with limits = 'none'",
                                field="limits")
        if self.gains == "auto" and self.kind not in o.CLOSED_FORM_KINDS:
            raise ScenarioError(f"'auto' chooses the gains of the closed-form kinds "
                                f"{val.quoted_and(o.CLOSED_FORM_KINDS)} (kind is "
                                f"{self.kind!r})", field="gains")

    def gain_mode(self, urdf: bool) -> str:
        """Return the gain mode in effect: ``gains``, or its default for the cell.

        Args:
            urdf: Whether the cell has a URDF arm.

        Returns:
            ``"auto"`` or ``"given"``.
        """
        if self.gains is not None:
            return self.gains
        return "auto" if urdf and self.kind in o.CLOSED_FORM_KINDS else "given"

    def limit_mode(self, urdf: bool) -> str:
        """Return the limit mode in effect: ``limits``, or its default for the cell.

        Args:
            urdf: Whether the cell has a URDF arm.

        Returns:
            ``"urdf"`` or ``"none"``.
        """
        if self.limits is not None:
            return self.limits
        return "urdf" if urdf and self.kind in BOUNDED_KINDS else o.LIMIT_MODE

    def to_dict(self) -> dict[str, Any]:
        """Return plain JSON-able data, the keys of the ``[controller]`` table."""
        result: dict[str, Any] = _plain(self)
        return result


@dataclasses.dataclass(frozen=True, kw_only=True)
class PairSpec:
    """Overrides for the collision pair(s) between arms ``arms[0]`` and ``arms[1]``.

    ``r``, ``R``, ``ka`` and ``delta`` replace the ``[safety]`` / ``[controller]`` values
    for that pair of arms; ``None`` keeps them.  The effective ``r < R`` must hold.

    Attributes:
        arms: The indices of two different arms (integers >= 0, below the number of
            arms).
        r: Collision radius [m], > 0.
        R: Detection radius [m], > 0.
        ka: Avoidance gain, > 0.
        delta: Approach offset of ``W`` [m/s], > 0.
    """

    arms: tuple[int, int]
    r: float | None = None
    R: float | None = None
    ka: float | None = None
    delta: float | None = None

    def __post_init__(self) -> None:
        """Check and normalize the fields (raises :class:`~coavoid.errors.ScenarioError`)."""
        if not val.is_list(self.arms):
            raise ScenarioError(
                f"must be a list of two arm indices, got {val.describe(self.arms)}", field="arms"
            )
        if len(self.arms) != 2:
            raise ScenarioError(
                f"must have 2 arm indices, got {len(self.arms)}", field="arms"
            )
        a, b = (val.arm_index(v, "arms", k) for k, v in enumerate(self.arms))
        if a == b:
            raise ScenarioError(f"must name two different arms, got [{a}, {b}]", field="arms")
        _set(self, "arms", (a, b))
        _set(self, "r", val.optional_positive(self.r, "r"))
        _set(self, "R", val.optional_positive(self.R, "R"))
        _set(self, "ka", val.optional_positive(self.ka, "ka"))
        _set(self, "delta", val.optional_positive(self.delta, "delta"))
        if self.r is not None and self.R is not None and not self.r < self.R:
            raise ScenarioError(
                f"must be smaller than R ({self.R!r}), got {self.r!r}", field="r"
            )
        val.check_bounds(self)

    def to_dict(self) -> dict[str, Any]:
        """Return plain JSON-able data, the keys of one ``[[safety.pairs]]`` table."""
        result: dict[str, Any] = _plain(self)
        return result


@dataclasses.dataclass(frozen=True, kw_only=True)
class SafetySpec:
    """Collision sets ``phi <= r`` and detection radius ``R`` [m], ``0 < r < R``.

    ``geometry`` picks the primitives whose distance is ``phi`` ("end-effector": the two
    end-effector points, as in the paper; "capsules": one capsule per link, fitted to a
    URDF's collision geometry or along planar links with ``link_radius``, inflated by
    ``capsule_margin``; "meshes": the same capsules and pairs as "capsules", used as the
    broad phase, and for URDF arms the exact distance between the convex hulls of each
    body's collision geometry, computed with coal; ``capsule_margin`` inflates only the
    capsules, never the hulls; planar arms and arms with explicit ``capsules`` have no
    mesh data and are refused).  ``self_collision`` adds pairs between non-adjacent links
    of one arm.  ``pairs`` holds per-pair overrides; arm pairs
    not listed use ``r`` and ``R`` here and ``ka``, ``delta`` of the controller.
    See ``docs/math.md`` (Pairs, distance and its rate).

    Attributes:
        r: Collision radius [m], ``0 < r < R``.
        R: Detection radius [m].
        geometry: One of :data:`~coavoid.control.options.GEOMETRIES`.
        pairs: Per-pair overrides, at most one per two arms.
        self_collision: Add pairs between non-adjacent links of one arm.
        link_radius: Radius of the capsules along planar links [m], > 0.
        capsule_margin: Inflation of every capsule [m], >= 0.
        allow_unguaranteed: Run a ``limits = "urdf"`` scenario even where the bounded
            law's assumptions fail (its runs then report ``limits_guaranteed = false``).
    """

    r: float
    R: float
    geometry: str = o.GEOMETRY
    pairs: tuple[PairSpec, ...] = ()
    self_collision: bool = False
    link_radius: float = o.LINK_RADIUS
    capsule_margin: float = o.CAPSULE_MARGIN
    allow_unguaranteed: bool = False

    def __post_init__(self) -> None:
        """Check and normalize the fields (raises :class:`~coavoid.errors.ScenarioError`)."""
        if not isinstance(self.allow_unguaranteed, bool):
            raise ScenarioError(f"must be true or false, got "
                                f"{val.describe(self.allow_unguaranteed)}",
                                field="allow_unguaranteed")
        if not isinstance(self.self_collision, bool):
            raise ScenarioError(f"must be true or false, got {val.describe(self.self_collision)}",
                                field="self_collision")
        _set(self, "link_radius", val.positive(self.link_radius, "link_radius"))
        _set(self, "capsule_margin", val.nonnegative(self.capsule_margin, "capsule_margin"))
        _set(self, "r", val.positive(self.r, "r"))
        _set(self, "R", val.positive(self.R, "R"))
        val.check_bounds(self)
        if not self.r < self.R:
            raise ScenarioError(
                f"must be smaller than R ({self.R!r}), got {self.r!r}", field="r"
            )
        _set(self, "geometry", val.choice(self.geometry, "geometry", GEOMETRIES,
                                       planned=PLANNED_GEOMETRIES, what="geometry"))
        if not val.is_list(self.pairs):
            raise ScenarioError(
                f"must be a list of pair tables, got {val.describe(self.pairs)}", field="pairs"
            )
        pairs = tuple(self.pairs)
        seen: dict[frozenset[int], int] = {}
        for k, pair in enumerate(pairs):
            if not isinstance(pair, PairSpec):
                raise ScenarioError(
                    f"must be a PairSpec, got {val.describe(pair)}", field=f"pairs[{k}]"
                )
            r = self.r if pair.r is None else pair.r
            R = self.R if pair.R is None else pair.R
            if not r < R:
                key = f"pairs[{k}].r" if pair.r is not None else f"pairs[{k}].R"
                raise ScenarioError(
                    f"effective r ({r!r}) must be smaller than effective R ({R!r})", field=key
                )
            ident = frozenset(pair.arms)
            if ident in seen:
                raise ScenarioError(
                    f"arms {list(pair.arms)} already have overrides in pairs[{seen[ident]}]",
                    field=f"pairs[{k}].arms",
                )
            seen[ident] = k
        _set(self, "pairs", pairs)

    def to_dict(self) -> dict[str, Any]:
        """Return plain JSON-able data, the keys of the ``[safety]`` table."""
        result: dict[str, Any] = _plain(self)
        return result


@dataclasses.dataclass(frozen=True, kw_only=True)
class CapsuleSpec:
    """A capsule given in the scenario (one ``[[arms.capsules]]`` table).

    Attributes:
        body: The body it is fixed to: 0 = base, k = the body moved by joint k.
        a: One end of its segment in that body's frame [m], ``[x, y, z]``.
        b: The other end [m], ``[x, y, z]``.
        radius: Its radius [m], > 0.
    """

    body: int
    a: tuple[float, ...]
    b: tuple[float, ...]
    radius: float

    def __post_init__(self) -> None:
        """Check and normalize the fields (raises :class:`~coavoid.errors.ScenarioError`)."""
        if isinstance(self.body, bool) or not isinstance(self.body, int) or self.body < 0:
            raise ScenarioError(f"must be a body index >= 0, got {val.describe(self.body)}",
                                field="body")
        _set(self, "a", val.vector(self.a, "a", length=3, why="a point [x, y, z]"))
        _set(self, "b", val.vector(self.b, "b", length=3, why="a point [x, y, z]"))
        _set(self, "radius", val.positive(self.radius, "radius"))
        val.check_bounds(self)

    def to_dict(self) -> dict[str, Any]:
        """Return plain JSON-able data, the keys of one ``[[arms.capsules]]`` table."""
        result: dict[str, Any] = _plain(self)
        return result


def _joint_limits(value: object, key: str, n: int, why: str
                  ) -> float | tuple[float, ...] | None:
    """Return an arm's effort or velocity limits: ``None``, a number or ``n`` numbers > 0.

    ``inf`` (none) is allowed; raises :class:`~coavoid.errors.ScenarioError` naming ``key``.
    """
    if value is None:
        return None
    if val.is_list(value) and len(value) != n:  # type: ignore[arg-type]
        raise ScenarioError(f"must be a number (every joint) or a list with one value per "
                            f"joint ({why}), got {len(value)} values",  # type: ignore[arg-type]
                            field=key)
    return val.factor_or_list(value, key, allow_inf=True)


@dataclasses.dataclass(frozen=True, kw_only=True)
class ArmSpec:
    """One arm: its model, physical parameters, base placement and start/goal states.

    Planar arms (``model = "planar"``) move in the world x-y plane; ``links`` are the link
    lengths (m), ``masses`` (kg, default 1), ``com`` the distance of each link's centre of
    mass from its proximal joint (m, default half the link), ``inertias`` the moment of
    inertia of each link about its centre of mass (kg m^2, default ``m l^2 / 12``), ``base``
    ``[x, y, yaw]`` (m, m, rad; stored with yaw 0 when given as ``[x, y]``).  ``q0`` and
    ``q_goal`` (rad) are the start and goal, ``qd0`` (rad/s, default 0) the start velocity.
    ``kp``, ``kv``, ``mu_o``, ``rho`` and ``mu_eps`` override the controller's values for
    this arm (``None``: keep them).  ``torque_limit`` [N m] and ``velocity_limit`` [rad/s]
    (a number for every joint or one per joint, > 0, ``inf``: none) override the arm's own
    effort and velocity limits (a URDF arm's from its file, a planar arm has none); the
    arm's torque limits also bound ``cbf-qp``'s torque instead of
    ``controller.torque_limit`` (see :func:`~coavoid.scenarios.build.build`).

    Built directly, empty tuples mean "use the default" and an empty ``name`` is replaced
    by ``arm<index>`` when the arm becomes part of a :class:`Scenario`.

    Attributes:
        model: ``"planar"``, ``"urdf:NAME"`` or ``"urdf:PATH"`` (see
            :data:`~coavoid.control.options.ARM_MODELS` and ``docs/urdf.md``).
        name: The arm's name, unique in the scenario.
        links: Planar: link lengths [m], > 0.
        masses: Planar: link masses [kg], > 0 (default 1).
        com: Planar: distance of each link's centre of mass from its proximal joint [m],
            between 0 and the link length (default half the link).
        inertias: Planar: moment of inertia of each link about its centre of mass
            [kg m^2], > 0 (default ``m l^2 / 12``).
        base: Planar ``[x, y, yaw]`` [m, m, rad] (``[x, y]`` gets yaw 0); URDF
            ``[x, y, z, roll, pitch, yaw]`` [m, rad] (``[x, y, z]`` gets zero angles).
        q0: Start joint values [rad], one per joint.
        q_goal: Goal joint values [rad], one per joint.
        qd0: Start joint velocities [rad/s] (default 0).
        kp: Override of ``controller.kp``, > 0.
        kv: Override of ``controller.kv`` [N m s/rad], > 0.
        mu_o: Override of ``controller.mu_o``, > 0 (``inf``: none).
        rho: Override of ``controller.rho`` [N m], >= 0.
        mu_eps: Override of ``controller.mu_eps`` [N m], >= 0; above
            ``controller.k_eps`` when > 0.
        torque_limit: The arm's effort limits [N m], > 0 (``inf``: none), a number for
            every joint or one per joint; ``None``: the model's (the URDF's, none for a
            planar arm).
        velocity_limit: The arm's velocity limits [rad/s], the same forms.
        link_radius: Override of ``safety.link_radius`` [m], > 0.
        capsules: Capsules given explicitly (geometry ``"capsules"``).
        kv_joints: Damping per joint [N m s/rad], > 0, one per joint, replacing ``kv``.
    """

    model: str
    name: str = ""
    links: tuple[float, ...] = ()
    masses: tuple[float, ...] = ()
    com: tuple[float, ...] = ()
    inertias: tuple[float, ...] = ()
    base: tuple[float, ...] = (0.0, 0.0, 0.0)
    q0: tuple[float, ...]
    q_goal: tuple[float, ...]
    qd0: tuple[float, ...] = ()
    kp: float | None = None
    kv: float | None = None
    mu_o: float | None = None
    rho: float | None = None
    mu_eps: float | None = None
    torque_limit: float | tuple[float, ...] | None = None
    velocity_limit: float | tuple[float, ...] | None = None
    link_radius: float | None = None
    capsules: tuple[CapsuleSpec, ...] = ()
    kv_joints: tuple[float, ...] = ()

    @property
    def is_urdf(self) -> bool:
        """Whether the arm is a URDF arm (``model`` starts with ``"urdf:"``)."""
        return self.model.startswith("urdf:")

    def __post_init__(self) -> None:
        """Check and normalize the fields (raises :class:`~coavoid.errors.ScenarioError`)."""
        _set(self, "model", val.arm_model(self.model, "model"))
        _set(self, "name", val.string(self.name, "name"))
        _set(self, "link_radius", val.optional_positive(self.link_radius, "link_radius"))
        if not val.is_list(self.capsules):
            raise ScenarioError(f"must be a list of capsule tables, got "
                                f"{val.describe(self.capsules)}", field="capsules")
        for k, cap in enumerate(self.capsules):
            if not isinstance(cap, CapsuleSpec):
                raise ScenarioError(f"must be a capsule table, got {val.describe(cap)}",
                                    field=f"capsules[{k}]")
        _set(self, "capsules", tuple(self.capsules))
        if self.is_urdf:
            self._post_init_urdf()
            return
        if isinstance(self.links, tuple) and not self.links:
            raise ScenarioError("planar arms need their link lengths", field="links")
        links = val.positive_vector(self.links, "links", min_length=1, why="one per link")
        n = len(links)
        _set(self, "links", links)
        why = f"one per joint; the arm has {n} link{'s' if n != 1 else ''}"

        masses = (1.0,) * n if self._auto(self.masses) else val.positive_vector(
            self.masses, "masses", length=n, why=why)
        _set(self, "masses", masses)

        if self._auto(self.com):
            com = tuple(0.5 * length for length in links)
        else:
            com = val.vector(self.com, "com", length=n, why=why)
            for i, (c, length) in enumerate(zip(com, links, strict=True)):
                if not 0.0 <= c <= length:
                    raise ScenarioError(
                        f"element {i} ({c!r}) must lie between 0 and the link length "
                        f"{length!r}",
                        field="com",
                    )
        _set(self, "com", com)

        inertias = (
            tuple(m * length**2 / 12.0 for m, length in zip(masses, links, strict=True))
            if self._auto(self.inertias)
            else val.positive_vector(self.inertias, "inertias", length=n, why=why)
        )
        _set(self, "inertias", inertias)

        if not val.is_list(self.base):
            raise ScenarioError(
                f"must be a list [x, y] or [x, y, yaw], got {val.describe(self.base)}", field="base"
            )
        if len(self.base) not in (2, 3):
            raise ScenarioError(
                f"planar bases are [x, y] or [x, y, yaw]; got {len(self.base)} "
                f"value{'s' if len(self.base) != 1 else ''}",
                field="base",
            )
        base = val.vector(self.base, "base")
        _set(self, "base", base if len(base) == 3 else (*base, 0.0))

        self._set_states_and_gains(n, why)

    def _set_states_and_gains(self, n: int, why: str) -> None:
        """Validate ``q0``, ``q_goal``, ``qd0`` (``n`` values each) and the gain overrides."""
        _set(self, "q0", val.vector(self.q0, "q0", length=n, why=why))
        _set(self, "q_goal", val.vector(self.q_goal, "q_goal", length=n, why=why))
        qd0 = (0.0,) * n if self._auto(self.qd0) else val.vector(self.qd0, "qd0", length=n,
                                                               why=why)
        _set(self, "qd0", qd0)
        _set(self, "kp", val.optional_positive(self.kp, "kp"))
        _set(self, "kv", val.optional_positive(self.kv, "kv"))
        _set(self, "mu_o", val.optional_positive(self.mu_o, "mu_o", allow_inf=True))
        _set(self, "rho", val.optional_nonnegative(self.rho, "rho"))
        _set(self, "mu_eps", val.optional_nonnegative(self.mu_eps, "mu_eps"))
        for key in ("torque_limit", "velocity_limit"):
            _set(self, key, _joint_limits(getattr(self, key), key, n, why))
        if not self._auto(self.kv_joints):
            _set(self, "kv_joints", val.positive_vector(self.kv_joints, "kv_joints", length=n,
                                                     why=why))
        val.check_bounds(self)

    def _post_init_urdf(self) -> None:
        for key in ("links", "masses", "com", "inertias"):
            if not self._auto(getattr(self, key)):
                raise ScenarioError(f"only planar arms take {key}; a URDF arm's come from its "
                                    "file", field=key)
        if not val.is_list(self.base) or len(self.base) not in (3, 6):
            raise ScenarioError("a spatial base is [x, y, z] or [x, y, z, roll, pitch, yaw]",
                                field="base")
        base = val.vector(self.base, "base")
        _set(self, "base", base if len(base) == 6 else (*base, 0.0, 0.0, 0.0))
        # the joint count comes from the URDF (checked when the scenario is built)
        n = len(val.vector(self.q0, "q0", min_length=1, why="one per joint"))
        self._set_states_and_gains(n, f"one per joint; q0 has {n}")

    @staticmethod
    def _auto(value: object) -> bool:
        """An empty tuple is the "use the default" marker (an empty list is refused)."""
        return isinstance(value, tuple) and not value

    @property
    def n_dof(self) -> int:
        """Number of joints."""
        return len(self.q0)

    def _prune(self, out: dict[str, Any]) -> None:
        """Leave out a URDF arm's (empty) planar-only keys and empty capsule lists.

        So that the plain data parses back.
        """
        if self.is_urdf:
            for key in ("links", "masses", "com", "inertias"):
                out.pop(key, None)
        if not self.capsules:
            out.pop("capsules", None)
        if not self.kv_joints:
            out.pop("kv_joints", None)

    def to_dict(self) -> dict[str, Any]:
        """Return plain JSON-able data, the keys of one ``[[arms]]`` table."""
        result: dict[str, Any] = _plain(self)
        return result


@dataclasses.dataclass(frozen=True, kw_only=True)
class PlantSpec:
    """The plant that the controller drives, and how it differs from the controller's model.

    The ``[plant]`` table (see ``docs/mujoco.md``).  All keys are optional; the defaults
    are the perfect plant.

    ``engine``: "coavoid" (the reference integrator of the controller's own model) or
    "mujoco" (MuJoCo, ``coavoid.plant``; ``coavoid run --plant`` overrides it).  Every
    other key acts on the MuJoCo plant only, and a non-default value with
    ``engine = "coavoid"`` is refused.

    MuJoCo run: ``integrator`` is MuJoCo's ("rk4", "implicitfast", "implicit", "euler"),
    ``gravity_compensation`` "continuous" (G(q) of the controller's model at every
    integrator stage) or "held" (G of the control instant, held with u);
    ``continue_after_collision`` (s, >= 0, inf: to the end) keeps running that long after
    the controller's first ``phi <= r`` so that MuJoCo's contacts show (the status stays
    ``collision``).

    Robustness settings (exact definitions in ``docs/mujoco.md``):

    * ``mass_factor``, ``inertia_factor`` (> 0; a number for every arm or a list with one
      per arm): the controller's model has every link mass, resp. every rotational
      inertia about the link's centre of mass, multiplied by the factor; MuJoCo keeps the
      scenario's true values;
    * ``disturbance`` (N m, >= 0), ``disturbance_tau`` (s, > 0, inf: persistent),
      ``disturbance_freq`` (Hz, > 0): the joint torque
      ``d_j(t) = A exp(-t/tau) sin(2 pi f t + 2 pi j/n)`` on stacked joint ``j`` of ``n``
      is added at the plant, so ``|d_j| <= A`` and ``|d_i| <= A sqrt(m_i)``;
    * ``torque_limit`` (N m, > 0, inf: none; a number or one per arm, or ``"urdf"``: each
      joint at its arm's effort limit, the URDF's or the arm's ``torque_limit``): actuator
      saturation, ``clip(u + G, -limit, limit)`` per joint before the disturbance (not
      the constraint ``controller.torque_limit`` of cbf-qp and mpc);
    * ``noise_q`` (rad), ``noise_qd`` (rad/s) (>= 0): standard deviations of Gaussian
      noise added to the joint state the controller reads at each control instant, drawn
      from ``numpy.random.default_rng(noise_seed)`` (an integer >= 0);
    * ``delay_periods`` (an integer >= 0): the torque computed at a control instant is
      applied ``delay_periods`` control periods later (before the first one arrives the
      plant gets gravity compensation only, ``u = 0``).

    With any of these settings the reference's divergence test "V grew tenfold" is off:
    on such a plant V may rise for real, and a run is stopped as diverged only when
    MuJoCo's state blows up.

    Attributes:
        engine: One of :data:`~coavoid.control.options.PLANT_ENGINES`.
        integrator: MuJoCo's integrator, one of
            :data:`~coavoid.control.options.MUJOCO_INTEGRATORS`.
        gravity_compensation: One of
            :data:`~coavoid.control.options.GRAVITY_COMPENSATIONS`.
        continue_after_collision: Time to keep running after the first contact [s],
            >= 0 (``inf``: to the end).
        mass_factor: Factor on the controller model's link masses, > 0; one number or
            one per arm.
        inertia_factor: Factor on the controller model's link inertias, > 0; one number
            or one per arm.
        disturbance: Amplitude ``A`` of the disturbance [N m], >= 0.
        disturbance_tau: Its decay time ``tau`` [s], > 0 (``inf``: persistent).
        disturbance_freq: Its frequency ``f`` [Hz], > 0.
        torque_limit: Actuator saturation [N m], > 0 (``inf``: none); one number, one
            per arm, or ``"urdf"`` (every joint at its arm's effort limit).
        noise_q: Standard deviation of the joint-angle noise [rad], >= 0.
        noise_qd: Standard deviation of the joint-velocity noise [rad/s], >= 0.
        noise_seed: Seed of the noise, an integer >= 0.
        delay_periods: Delay of the torque in whole control periods, an integer >= 0.
    """

    engine: str = o.PLANT_ENGINE
    integrator: str = o.MUJOCO_INTEGRATOR
    gravity_compensation: str = o.GRAVITY_COMPENSATION
    continue_after_collision: float = 0.0
    mass_factor: float | tuple[float, ...] = 1.0
    inertia_factor: float | tuple[float, ...] = 1.0
    disturbance: float = 0.0
    disturbance_tau: float = math.inf
    disturbance_freq: float = 1.0
    torque_limit: float | tuple[float, ...] | str = math.inf
    noise_q: float = 0.0
    noise_qd: float = 0.0
    noise_seed: int = 0
    delay_periods: int = 0

    def __post_init__(self) -> None:
        """Check and normalize the fields (raises :class:`~coavoid.errors.ScenarioError`)."""
        _set(self, "engine", val.choice(self.engine, "engine", PLANT_ENGINES, what="plant engine"))
        _set(self, "integrator", val.choice(self.integrator, "integrator", MUJOCO_INTEGRATORS,
                                         what="MuJoCo integrator"))
        _set(self, "gravity_compensation", val.choice(
            self.gravity_compensation, "gravity_compensation", GRAVITY_COMPENSATIONS,
            what="gravity compensation"))
        x = val.real(self.continue_after_collision, "continue_after_collision", allow_inf=True)
        if x < 0.0:
            raise ScenarioError(f"must be >= 0 (s; inf: to the end), got {x!r}",
                                field="continue_after_collision")
        _set(self, "continue_after_collision", x)
        _set(self, "mass_factor", val.factor_or_list(self.mass_factor, "mass_factor"))
        _set(self, "inertia_factor", val.factor_or_list(self.inertia_factor, "inertia_factor"))
        _set(self, "disturbance", val.nonnegative(self.disturbance, "disturbance"))
        _set(self, "disturbance_tau", val.positive(self.disturbance_tau, "disturbance_tau",
                                                allow_inf=True))
        _set(self, "disturbance_freq", val.positive(self.disturbance_freq, "disturbance_freq"))
        if isinstance(self.torque_limit, str) and self.torque_limit.strip().lower() == "urdf":
            _set(self, "torque_limit", "urdf")
        else:
            try:
                limit = val.factor_or_list(self.torque_limit, "torque_limit", allow_inf=True)
            except ScenarioError as exc:
                raise ScenarioError(f"{exc.reason}, or \"urdf\" (each joint at its arm's "
                                    "effort limit)", field="torque_limit") from None
            _set(self, "torque_limit", limit)
        _set(self, "noise_q", val.nonnegative(self.noise_q, "noise_q"))
        _set(self, "noise_qd", val.nonnegative(self.noise_qd, "noise_qd"))
        _set(self, "noise_seed", val.count(self.noise_seed, "noise_seed", "the noise's seed"))
        _set(self, "delay_periods", val.count(self.delay_periods, "delay_periods",
                                           "whole control periods"))
        val.check_bounds(self, [k for k in val.bounded_fields(PlantSpec)
                                if not (k == "torque_limit" and self.torque_limit == "urdf")])

    def changed(self) -> tuple[str, ...]:
        """Return the keys other than ``engine`` that differ from their defaults.

        A per-arm list differs when one of its values does.

        Returns:
            The field names, in their order.
        """
        out = []
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            values = value if isinstance(value, tuple) else (value,)
            if f.name != "engine" and any(v != f.default for v in values):
                out.append(f.name)
        return tuple(out)

    def per_arm(self, key: str, n_arms: int) -> tuple[float, ...]:
        """Return ``mass_factor``, ``inertia_factor`` or ``torque_limit`` as one value per arm.

        Args:
            key: ``"mass_factor"``, ``"inertia_factor"`` or ``"torque_limit"`` (not when it
                is ``"urdf"``: the limits are then the arms', per joint).
            n_arms: The number of arms (a single number is repeated that often).

        Returns:
            One value per arm.
        """
        value = getattr(self, key)
        assert not isinstance(value, str), "per-joint limits: read them from the arms"
        return tuple(value) if isinstance(value, tuple) else (float(value),) * n_arms

    def to_dict(self) -> dict[str, Any]:
        """Return plain JSON-able data, the keys of the ``[plant]`` table."""
        result: dict[str, Any] = _plain(self)
        return result


@dataclasses.dataclass(frozen=True, kw_only=True)
class Scenario:
    """A whole scenario: timing, integrator, gravity, controller, safety and arms.

    ``duration`` and ``dt`` in s (``0 < dt <= duration``; ``dt`` is the RK4 step and the log
    interval), ``rtol``/``atol`` the tolerances of the adaptive integrator, ``gravity`` the
    gravity vector in the plane of planar arms (m/s^2, world frame, may be zero),
    ``wall_time_limit`` a wall-clock budget for the run (s), ``control_period`` the period
    of a digital controller whose torque is held in between (s, a multiple of ``dt``, RK4
    only; 0: the controller acts continuously).  ``source`` says where the
    scenario came from (a file path, ``<string>``, ``<dict>``); it is not a TOML key.
    The keys: ``docs/scenarios.md``.

    Attributes:
        name: The scenario's name, non-empty.
        description: One line or more on what it shows.
        duration: Simulated time [s], > 0.
        dt: RK4 step and log interval [s], ``0 < dt <= duration``.
        integrator: One of :data:`~coavoid.control.options.INTEGRATORS`.
        rtol: Relative tolerance of the adaptive integrator, > 0.
        atol: Absolute tolerance of the adaptive integrator, > 0.
        gravity: Gravity ``[gx, gy]`` in the plane of planar arms [m/s^2].
        gravity_3d: Gravity ``[gx, gy, gz]`` of spatial (URDF) arms [m/s^2].
        wall_time_limit: Wall-clock budget of the run [s], > 0.
        control_period: Period of a held (digital) controller [s], >= 0, a multiple of
            ``dt`` (0: continuous).
        controller: The ``[controller]`` table.
        safety: The ``[safety]`` table.
        arms: One :class:`ArmSpec` per ``[[arms]]`` table, at least one, unique names.
        plant: The ``[plant]`` table.
        source: Where the scenario came from (not a TOML key).
    """

    name: str
    description: str = ""
    duration: float
    dt: float
    integrator: str = o.INTEGRATOR
    rtol: float = 1e-7
    atol: float = 1e-9
    gravity: tuple[float, float] = (0.0, -9.81)
    gravity_3d: tuple[float, float, float] = (0.0, 0.0, -9.81)
    wall_time_limit: float = 600.0
    control_period: float = 0.0
    controller: ControllerSpec = dataclasses.field(default_factory=ControllerSpec)
    safety: SafetySpec
    arms: tuple[ArmSpec, ...]
    plant: PlantSpec = dataclasses.field(default_factory=PlantSpec)
    source: str = dataclasses.field(default="", metadata={"toml": False})

    def __post_init__(self) -> None:
        """Check and normalize the fields (raises :class:`~coavoid.errors.ScenarioError`)."""
        _set(self, "name", val.string(self.name, "name", nonempty=True))
        _set(self, "description", val.string(self.description, "description"))
        _set(self, "duration", val.positive(self.duration, "duration"))
        _set(self, "dt", val.positive(self.dt, "dt"))
        if self.dt > self.duration:
            raise ScenarioError(
                f"must not exceed duration ({self.duration!r}), got {self.dt!r}", field="dt"
            )
        _set(self, "integrator", val.choice(self.integrator, "integrator", INTEGRATORS,
                                         what="integrator"))
        _set(self, "rtol", val.positive(self.rtol, "rtol"))
        _set(self, "atol", val.positive(self.atol, "atol"))
        _set(self, "gravity_3d", val.vector(self.gravity_3d, "gravity_3d", length=3,
                                         why="the gravity vector of spatial (URDF) arms"))
        _set(self, "gravity", val.vector(self.gravity, "gravity", length=2,
                                      why="[gx, gy] in the plane of the arms"))
        _set(self, "wall_time_limit", val.positive(self.wall_time_limit, "wall_time_limit"))
        _set(self, "control_period", val.nonnegative(self.control_period, "control_period"))
        val.check_bounds(self)
        samples = self.duration / self.dt
        if samples > val.MAX_SAMPLES:
            raise ScenarioError(
                f"with dt = {self.dt!r} s makes {samples:.3g} samples, more than the "
                f"{val.MAX_SAMPLES:.0e} a run may log (its log is held in memory); shorten "
                "duration or raise dt", field="duration")
        if self.control_period > 0:
            ratio = self.control_period / self.dt
            if abs(ratio - round(ratio)) > 1e-6 or round(ratio) < 1:
                raise ScenarioError(f"must be a positive multiple of dt ({self.dt!r}), got "
                                    f"{self.control_period!r}", field="control_period")
            if self.integrator != "rk4":
                raise ScenarioError("a held (digital) controller needs integrator = 'rk4'",
                                    field="control_period")
        _set(self, "source", val.string(self.source, "source"))
        if not isinstance(self.controller, ControllerSpec):
            raise ScenarioError(
                f"must be a ControllerSpec, got {val.describe(self.controller)}", field="controller"
            )
        if not isinstance(self.safety, SafetySpec):
            raise ScenarioError(
                f"must be a SafetySpec, got {val.describe(self.safety)}", field="safety"
            )

        if not val.is_list(self.arms):
            raise ScenarioError(
                f"must be a list of arms ([[arms]] tables), got {val.describe(self.arms)}",
                field="arms",
            )
        arms = list(self.arms)
        if not arms:
            raise ScenarioError("is empty; at least one arm ([[arms]] table) is required",
                                field="arms")
        names: dict[str, int] = {}
        for i, arm in enumerate(arms):
            if not isinstance(arm, ArmSpec):
                raise ScenarioError(f"must be an ArmSpec, got {val.describe(arm)}",
                                    field=f"arms[{i}]")
            if arm.name == "":
                arm = dataclasses.replace(arm, name=f"arm{i}")
                arms[i] = arm
            if arm.name in names:
                raise ScenarioError(
                    f"name {arm.name!r} is already used by arms[{names[arm.name]}]; "
                    "arm names must be unique",
                    field=f"arms[{i}].name",
                )
            names[arm.name] = i
            k_eps = self.controller.k_eps
            if arm.mu_eps is not None and arm.mu_eps > 0.0 and not k_eps < arm.mu_eps:
                raise ScenarioError(
                    f"must be larger than controller.k_eps ({k_eps!r}) when "
                    f"the deadlock perturbation is on, got {arm.mu_eps!r}",
                    field=f"arms[{i}].mu_eps",
                )
        _set(self, "arms", tuple(arms))

        if self.safety.geometry == "meshes":
            for i, arm in enumerate(arms):
                if not arm.is_urdf:
                    raise ScenarioError(
                        f"geometry 'meshes' needs collision meshes, and arms[{i}] "
                        f"({arm.name}) is a planar arm, which has none; use 'capsules' for "
                        "planar arms", field="safety.geometry")
                if arm.capsules:
                    raise ScenarioError(
                        f"geometry 'meshes' fits capsules and hulls to the URDF's collision "
                        f"geometry, and arms[{i}] ({arm.name}) gives its capsules "
                        "explicitly; drop its [[arms.capsules]] or use 'capsules'",
                        field="safety.geometry")
        kind = registry.KINDS[self.controller.kind]
        if kind.planar_end_effector_only and (self.safety.geometry != "end-effector"
                                              or any(a.is_urdf for a in arms)):
            raise ScenarioError(f"{kind.name} supports planar end-effector cells (planar arms, "
                                "safety.geometry = 'end-effector')", field="controller.kind")
        if "control_period" in kind.required and not self.control_period > 0:
            raise ScenarioError(f"controller kind {kind.name!r} plans in steps of "
                                "control_period: set control_period > 0 (e.g. 0.01 s, a "
                                "multiple of dt)", field="control_period")
        n = len(arms)
        for k, pair in enumerate(self.safety.pairs):
            for index in pair.arms:
                if index >= n:
                    raise ScenarioError(
                        f"arm index {index} is out of range; the scenario has {n} "
                        f"arm{'s' if n != 1 else ''} (indices 0 to {n - 1})",
                        field=f"safety.pairs[{k}].arms",
                    )
        self._check_plant(n)
        saf = self.safety
        gap = min([saf.R - saf.r] + [(p.R if p.R is not None else saf.R)
                                     - (p.r if p.r is not None else saf.r) for p in saf.pairs])
        if not self.controller.cbf_margin < gap:
            raise ScenarioError(f"must be smaller than every pair's R - r ({gap:g} m), got "
                                f"{self.controller.cbf_margin!r}", field="controller.cbf_margin")

    def _check_plant(self, n_arms: int) -> None:
        plant = self.plant
        if not isinstance(plant, PlantSpec):
            raise ScenarioError(f"must be a PlantSpec, got {val.describe(plant)}", field="plant")
        if plant.engine == "coavoid":
            changed = plant.changed()
            if changed:
                raise ScenarioError(
                    "acts on the MuJoCo plant only, and plant.engine is 'coavoid'; set "
                    "plant.engine = 'mujoco' (or run with --plant mujoco)",
                    field=f"plant.{changed[0]}")
            return
        for key in ("mass_factor", "inertia_factor", "torque_limit"):
            value = getattr(plant, key)
            if isinstance(value, tuple) and len(value) != n_arms:
                raise ScenarioError(f"must be a number or a list with one value per arm "
                                    f"({n_arms}), got {len(value)} values", field=f"plant.{key}")
        if self.integrator != "rk4":
            raise ScenarioError("the MuJoCo plant steps at dt with plant.integrator; set "
                                "integrator = 'rk4'", field="integrator")

    @property
    def n_arms(self) -> int:
        """Number of arms."""
        return len(self.arms)

    def replace(self, *, controller: Mapping[str, Any] | None = None,
                plant: Mapping[str, Any] | None = None, **top: Any) -> Scenario:
        """Return a copy with some keys changed, validated again like a file.

        E.g. ``s.replace(duration=2.0, controller={"kind": "none"})``.

        Args:
            controller: ``[controller]`` keys to change.
            plant: ``[plant]`` keys to change.
            **top: Top-level keys to change.

        Returns:
            The new scenario.

        Raises:
            ScenarioError: If the changed scenario is not valid.
        """
        ctl = dataclasses.replace(self.controller, **dict(controller or {}))
        pl = dataclasses.replace(self.plant, **dict(plant or {}))
        return dataclasses.replace(self, controller=ctl, plant=pl, **top)

    def to_dict(self) -> dict[str, Any]:
        """Return plain JSON-able data with the TOML keys.

        ``source`` is left out, ``None`` overrides dropped, ``inf`` written as the string
        ``"inf"``; ``parse_scenario(s.to_dict(), source=s.source) == s``.
        """
        result: dict[str, Any] = _plain(self)
        return result
