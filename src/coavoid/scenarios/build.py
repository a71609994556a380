"""Turn a validated :class:`~coavoid.scenarios.schema.Scenario` into a cell and a controller.

Also the initial state, and the geometric checks that need kinematics: a start or goal
configuration inside a collision set is refused.  The pairs and their distances: ``docs/math.md``
(Pairs, distance and its rate).
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from coavoid.control import registry
from coavoid.control.base import Controller
from coavoid.control.gains import ArmGains
from coavoid.control.options import CAPSULE_MARGIN, GAIN_KEYS, LINK_RADIUS
from coavoid.errors import InputError, ScenarioError, UnsafeStateError
from coavoid.model.arms.planar import PlanarArm
from coavoid.model.cell import Capsule, Cell, Pair
from coavoid.scenarios.schema import (
    PERTURBATIONS,
    ArmSpec,
    ControllerSpec,
    SafetySpec,
    Scenario,
)
from coavoid.scenarios.validate import MAX_LOG_BYTES, quoted_and
from coavoid.sim.simulate import SimulationResult, simulate


@dataclass(frozen=True, kw_only=True)
class Setup:
    """Everything a run needs: the cell, the controller and the initial state.

    ``cell`` is the controller's model.  ``plant_cell`` is the true one, which the MuJoCo
    plant is built from: the same arms, pairs and geometry, with the scenario's own masses
    and inertias where ``[plant] mass_factor`` / ``inertia_factor`` give the controller's
    model errors (without model errors it is ``None`` and the plant is ``cell`` itself).

    Attributes:
        scenario: The scenario it was built from.
        cell: The controller's model of the cell.
        controller: The scenario's controller.
        q0: Stacked start joint values [rad], ``(n_dof,)``.
        qd0: Stacked start joint velocities [rad/s], ``(n_dof,)``.
        q_goal: Stacked goal joint values [rad], ``(n_dof,)``.
        plant_cell: The cell of the true arms when the controller's model differs from
            it, else ``None``.
        limits: With ``limits = "urdf"``, the
            :class:`~coavoid.control.cooperative.guarantee.LimitsReport` of the bounded
            law's assumptions at the start; else ``None``.
    """

    scenario: Scenario
    cell: Cell
    controller: Controller
    q0: np.ndarray
    qd0: np.ndarray
    q_goal: np.ndarray
    plant_cell: Cell | None = None
    limits: Any = None

    @property
    def true_cell(self) -> Cell:
        """The cell of the plant's true arms (``cell`` without model errors)."""
        return self.cell if self.plant_cell is None else self.plant_cell

    def run(self, **overrides: object) -> SimulationResult:
        """Run the scenario on its plant (``[plant] engine``).

        Args:
            **overrides: Passed on to :meth:`simulate` or :meth:`simulate_mujoco`.

        Returns:
            The run.
        """
        if self.scenario.plant.engine == "mujoco":
            return self.simulate_mujoco(**overrides)
        return self.simulate(**overrides)

    def simulate(self, **overrides: object) -> SimulationResult:
        """Run the scenario on coavoid's own plant, which is the controller's model ``cell``.

        The ``[plant]`` settings act only in :meth:`simulate_mujoco`.  The integration:
        ``docs/math.md`` (Integration).

        Args:
            **overrides: Replace arguments of :func:`~coavoid.sim.simulate.simulate`
                (e.g. ``dt``, ``integrator``, ``engine``); the defaults are the scenario's
                ``duration``, ``dt``, ``integrator``, ``rtol``, ``atol``,
                ``wall_time_limit`` and ``control_period``, and ``engine = "auto"`` (the
                compiled engine where it applies, :mod:`coavoid.sim.engine`).

        Returns:
            The run.
        """
        s = self.scenario
        kwargs: dict[str, object] = dict(duration=s.duration, dt=s.dt, integrator=s.integrator,
                                         rtol=s.rtol, atol=s.atol,
                                         wall_time_limit=s.wall_time_limit,
                                         control_period=s.control_period)
        kwargs.update(overrides)
        return simulate(self.cell, self.controller, self.q0, self.qd0, **kwargs)  # type: ignore[arg-type]

    def simulate_mujoco(self, **overrides: object) -> SimulationResult:
        """Run the scenario on the MuJoCo plant of its true arms with the ``[plant]`` settings.

        See ``docs/mujoco.md``.  The divergence test of V is off when a perturbation of
        the plant is set.

        Args:
            **overrides: Replace arguments of
                :func:`~coavoid.plant.mujoco_sim.simulate_mujoco`.

        Returns:
            The run.
        """
        from coavoid.plant.mujoco_model import compose
        from coavoid.plant.mujoco_sim import Disturbance, simulate_mujoco

        s = self.scenario
        p = s.plant
        cell = self.cell
        limits = plant_torque_limits(s, self.true_cell)
        kwargs: dict[str, Any] = dict(
            duration=s.duration, dt=s.dt, control_period=s.control_period,
            integrator=p.integrator, gravity_compensation=p.gravity_compensation,
            wall_time_limit=s.wall_time_limit,
            continue_after_collision=p.continue_after_collision,
            disturbance=Disturbance(amplitude=p.disturbance, tau=p.disturbance_tau,
                                    freq=p.disturbance_freq) if p.disturbance > 0 else None,
            torque_limit=limits, noise_q=p.noise_q, noise_qd=p.noise_qd,
            noise_seed=p.noise_seed, delay_periods=p.delay_periods,
            lyapunov_divergence=not set(p.changed()) & set(PERTURBATIONS))
        if self.plant_cell is not None and "plant" not in overrides:
            kwargs["plant"] = compose(self.plant_cell)
        kwargs.update(overrides)
        return simulate_mujoco(cell, self.controller, self.q0, self.qd0, **kwargs)


def plant_torque_limits(scenario: Scenario, cell: Cell) -> np.ndarray:
    """Return the MuJoCo actuators' saturation of every stacked joint (``[plant] torque_limit``).

    A number or one per arm applies to each of the arm's joints; ``"urdf"`` saturates each
    joint at its arm's effort limit (the URDF's, or the ``[[arms]] torque_limit`` that
    overrides it; ``inf`` where there is none, so a planar arm without one is not
    saturated).

    Args:
        scenario: The scenario.
        cell: The cell of the true arms (:attr:`Setup.true_cell`).

    Returns:
        The limits [N m], ``(n_dof,)``.
    """
    p = scenario.plant
    if p.torque_limit == "urdf":
        return cell.stacked_limits("effort_limit")
    return np.concatenate([np.full(arm.n_dof, lim) for arm, lim in
                           zip(cell.arms, p.per_arm("torque_limit", cell.n_arms), strict=True)])


def _pick(override: float | None, default: float) -> float:
    return default if override is None else float(override)


def _make_arm(spec: ArmSpec, index: int, scenario: Scenario) -> Any:
    """The arm of ``spec``, with the effort and velocity limits it gives (else the model's)."""
    if not spec.is_urdf:
        return PlanarArm(lengths=spec.links, masses=spec.masses, com=spec.com,
                         inertias=spec.inertias, base=spec.base, gravity=scenario.gravity,
                         name=spec.name,
                         effort_limit=_pick_limit(spec.torque_limit),
                         velocity_limit=_pick_limit(spec.velocity_limit))
    from coavoid.model.arms.urdf import UrdfArm

    try:
        arm = UrdfArm(source=spec.model[5:], base=spec.base, name=spec.name,
                      gravity=scenario.gravity_3d)
    except InputError as exc:
        raise ScenarioError(str(exc), field=f"arms[{index}].model") from None
    if len(spec.q0) != arm.n_dof:
        raise ScenarioError(f"expected {arm.n_dof} joint values for {spec.model} "
                            f"({', '.join(arm.joint_names)}), got {len(spec.q0)}",
                            field=f"arms[{index}].q0")
    for key in ("q0", "q_goal"):
        q = np.asarray(getattr(spec, key))
        for j, name in enumerate(arm.joint_names):
            if not arm.lower[j] <= q[j] <= arm.upper[j]:
                raise ScenarioError(
                    f"joint {name} = {q[j]:.6g} rad is outside its limits "
                    f"[{arm.lower[j]:.6g}, {arm.upper[j]:.6g}] of the URDF",
                    field=f"arms[{index}].{key}")
    if spec.torque_limit is not None or spec.velocity_limit is not None:
        arm = arm.with_limits(effort=spec.torque_limit, velocity=spec.velocity_limit)
    return arm


def _pick_limit(value: float | tuple[float, ...] | None) -> float | tuple[float, ...]:
    return np.inf if value is None else value


def _body_vertices(arm: Any) -> dict[int, np.ndarray]:
    """Every vertex of the arm's URDF collision geometry, grouped by body (body frames)."""
    per_body: dict[int, list[np.ndarray]] = {}
    for body, verts, _name in arm.collision_vertices():
        per_body.setdefault(int(body), []).append(np.asarray(verts, dtype=float))
    return {body: np.vstack(per_body[body]) for body in sorted(per_body)}


def _capsules(arm: Any, spec: ArmSpec, saf: SafetySpec, index: int) -> list[Capsule]:
    """The arm's capsules for its scenario entry (see :func:`arm_capsules`)."""
    for k, c in enumerate(spec.capsules):
        if c.body > arm.n_dof:
            raise ScenarioError(f"body {c.body} does not exist: {arm.name} has bodies 0 "
                                f"(the base) to {arm.n_dof}",
                                field=f"arms[{index}].capsules[{k}].body")
    given = [Capsule(body=c.body, a=c.a, b=c.b, radius=c.radius, name=f"cap{k}")
             for k, c in enumerate(spec.capsules)] if spec.capsules else None
    radius = spec.link_radius if spec.link_radius is not None else saf.link_radius
    return arm_capsules(arm, given=given, link_radius=radius, margin=saf.capsule_margin)


def arm_capsules(arm: Any, *, given: Sequence[Capsule] | None = None,
                 link_radius: float = LINK_RADIUS,
                 margin: float = CAPSULE_MARGIN) -> list[Capsule]:
    """Return the arm's capsules, each inflated by ``margin``.

    The capsules are ``given`` explicitly, else along planar links, else fitted to each
    body's URDF collision geometry (one capsule enclosing every vertex of the body; the
    fits are kept in the cache folder, see :mod:`coavoid.model.geometry.capsule_cache`).

    Args:
        arm: A planar or URDF arm.
        given: Explicit capsules (names default to ``cap<k>``); ``None`` or empty: none.
        link_radius: Radius of the capsules along planar links [m].
        margin: Inflation of every capsule [m].

    Returns:
        The capsules, in body frames.
    """
    if given:
        return [Capsule(body=c.body, a=tuple(c.a), b=tuple(c.b), radius=c.radius + margin,
                        name=c.name or f"cap{k}") for k, c in enumerate(given)]
    if arm.planar:
        return [Capsule(body=b, a=tuple(a), b=tuple(e), radius=rad + margin,
                        name=f"link{b}") for b, a, e, rad in arm.link_capsules(link_radius)]
    from coavoid.model.geometry.capsule_cache import fit_capsules

    caps = []
    for body, (a, b, radius) in fit_capsules(_body_vertices(arm)).items():
        caps.append(Capsule(body=body, a=tuple(map(float, a)), b=tuple(map(float, b)),
                            radius=float(radius) + margin, name=arm.body_name(body)))
    return caps


def arm_meshes(arm: Any, caps: Sequence[Capsule], index: int) -> list[Any]:
    """Return one convex hull per capsule of a URDF arm.

    Each is the hull of every collision vertex of the capsule's body (the vertex set the
    capsule was fitted to, so the capsule encloses it; the hull is not inflated by
    ``capsule_margin``).  The schema has already refused planar arms and explicit
    capsules for this geometry.

    Args:
        arm: A URDF arm.
        caps: Its capsules, from :func:`arm_capsules`.
        index: The arm's index in the scenario, for the error's field.

    Returns:
        One :class:`~coavoid.model.geometry.meshes.ConvexShape` per capsule.

    Raises:
        ScenarioError: If a body's vertices have no convex hull.
    """
    from coavoid.model.geometry.meshes import ConvexShape

    verts = _body_vertices(arm)
    shapes = []
    for cap in caps:
        try:
            shapes.append(ConvexShape(verts[cap.body]))
        except ValueError as exc:
            raise ScenarioError(f"body {cap.body} of {arm.name} has no convex hull for "
                                f"geometry 'meshes': {exc}", field=f"arms[{index}].model"
                                ) from None
    return shapes


def _reach(arm: Any, caps: Sequence[Capsule], q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return the arm's base origin and, per capsule, a bound of its distance from it.

    The bound holds for any point of the capsule over all configurations (revolute
    joints keep the distances between consecutive joint origins).
    """
    _, o, _, _ = arm.link_frames(q)
    chain = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(o, axis=0), axis=1))])
    bound = np.array([chain[c.body] + max(np.linalg.norm(c.a), np.linalg.norm(c.b)) + c.radius
                      for c in caps])
    return o[0], bound


PairValues = tuple[float | None, float | None, float | None, float | None]
"""Per-pair overrides ``(r, R, k_a, delta)``; ``None`` keeps the cell's default."""


def cell_pairs(arms: Sequence[Any], capsules: Sequence[Sequence[Capsule]], *, geometry: str,
               r: float, R: float, k_a: float, delta: float, self_collision: bool = False,
               overrides: dict[tuple[int, int], PairValues] | None = None,
               q_ref: Sequence[np.ndarray] | None = None) -> list[Pair]:
    """Return the collision pairs of a cell.

    One end-effector pair per two arms (``geometry = "end-effector"``), or every two
    capsules of different arms that can meet (not two fixed bodies, not out of reach of
    each other in every configuration), plus, with ``self_collision``, the capsules of
    one arm two or more bodies apart.  Two capsules are out of reach when the distance of
    the bases exceeds the sum of their reach bounds plus the pair's ``R``.

    Args:
        arms: The arms of the cell.
        capsules: Per arm, its capsules (unused for ``"end-effector"``).
        geometry: One of :data:`~coavoid.control.options.GEOMETRIES`.
        r: Default collision radius [m].
        R: Default detection radius [m].
        k_a: Default avoidance gain.
        delta: Default approach offset of ``W`` [m/s].
        self_collision: Add the pairs within one arm.
        overrides: Maps a sorted arm pair ``(i, j)`` to its ``(r, R, k_a, delta)``
            (:data:`PairValues`).
        q_ref: One configuration per arm for the reach bound [rad] (any configuration
            gives the same bound; default zeros).

    Returns:
        The pairs, named ``arm-arm`` or ``arm:capsule-arm:capsule``.
    """
    over = overrides or {}

    def make_pair(i: int, j: int, pi: int, pj: int, name: str) -> Pair:
        o = over.get((i, j), (None, None, None, None))
        return Pair(arm_i=i, arm_j=j, prim_i=pi, prim_j=pj, name=name,
                    r=_pick(o[0], r), R=_pick(o[1], R), k_a=_pick(o[2], k_a),
                    delta=_pick(o[3], delta))

    pairs = []
    if geometry == "end-effector":
        for i, j in itertools.combinations(range(len(arms)), 2):
            pairs.append(make_pair(i, j, -1, -1, f"{arms[i].name}-{arms[j].name}"))
        return pairs
    qs = list(q_ref) if q_ref is not None else [np.zeros(arm.n_dof) for arm in arms]
    reach = [_reach(arm, caps, q) for arm, caps, q in zip(arms, capsules, qs, strict=True)]
    for i, j in itertools.combinations(range(len(arms)), 2):
        R_ij = _pick(over.get((i, j), (None, None))[1], R)
        gap = float(np.linalg.norm(reach[i][0] - reach[j][0]))
        for ci, cap_i in enumerate(capsules[i]):
            for cj, cap_j in enumerate(capsules[j]):
                if cap_i.body == 0 and cap_j.body == 0:
                    continue  # two fixed bodies never move: they never meet
                if gap > reach[i][1][ci] + reach[j][1][cj] + R_ij:
                    continue  # out of each other's reach in every configuration
                pairs.append(make_pair(i, j, ci, cj, f"{arms[i].name}:{cap_i.name}-"
                                                f"{arms[j].name}:{cap_j.name}"))
    if self_collision:
        for i, caps in enumerate(capsules):
            for ci, cj in itertools.combinations(range(len(caps)), 2):
                if abs(caps[ci].body - caps[cj].body) >= 2:
                    pairs.append(make_pair(i, i, ci, cj, f"{arms[i].name}:{caps[ci].name}-"
                                                    f"{arms[i].name}:{caps[cj].name}"))
    return pairs


def arm_gains(ctl: ControllerSpec, arm: ArmSpec) -> ArmGains:
    """Return the :class:`~coavoid.control.gains.ArmGains` of ``arm``.

    Args:
        ctl: The ``[controller]`` table.
        arm: The arm's ``[[arms]]`` table.

    Returns:
        The arm's own overrides (``kp``, ``kv``, ...) where it gives them, else the
            ``[controller]`` values, named by :data:`~coavoid.control.options.GAIN_KEYS`.
    """
    values: dict[str, Any] = {}
    for key, name in GAIN_KEYS.items():
        own = getattr(arm, key, None)
        if key == "kv_joints":
            values[name] = tuple(own) if own else None
        elif own is not None:
            values[name] = float(own)
        else:
            values[name] = getattr(ctl, key)
    return ArmGains(**values)


def default_deadlock(scenario: Scenario, cell: Cell, gains: tuple[ArmGains, ...],
                     bounds: Any, bounded: bool) -> tuple[Scenario, tuple[ArmGains, ...]]:
    """Return the scenario and gains with the default deadlock handling filled in.

    With ``controller.deadlock = "auto"``, a kind with deadlock handling (not ``none``,
    which has no avoidance) and a cell of two or more arms, every deadlock key the
    scenario does not give (equal to its default; an arm's own ``mu_eps`` is always
    given) takes the value of
    :mod:`coavoid.control.cooperative.deadlock`: the perturbation amplitude per arm, the
    escalating supervisor, its step and timeout.  Otherwise both are returned unchanged.
    A ``deadlock_detector = "paper"`` scenario keeps its detector, and no detours (they
    are triggered by the stall detector).

    Args:
        scenario: The scenario.
        cell: The controller's cell.
        gains: The arms' gains.
        bounds: The cell's sampled bounds, or ``None``.
        bounded: Whether the controller is the bounded law.

    Returns:
        ``(scenario, gains)``: the scenario's ``[controller]`` with the keys filled (so
            that the run's ``scenario.json`` says what ran), and the gains with each arm's
            ``mu_eps``.
    """
    import dataclasses

    from coavoid.control.cooperative import deadlock as dl

    ctl = scenario.controller
    entry = registry.KINDS.get(ctl.kind)
    # kind "none" has no avoidance, so no deadlock to handle
    if (ctl.deadlock != "auto" or len(scenario.arms) < 2 or entry is None
            or not entry.deadlock_handling or ctl.kind == "none"):
        return scenario, gains
    from coavoid.model.bounds import tightest_room

    default = ControllerSpec()
    eff = cell.stacked_limits("effort_limit")
    out = []
    for spec, g, sl in zip(scenario.arms, gains, cell.slices, strict=True):
        if spec.mu_eps is None and ctl.mu_eps == default.mu_eps:  # not given
            room = tightest_room(eff[sl], None if bounds is None else bounds.gravity[sl])
            g = dataclasses.replace(g, mu_eps=dl.perturbation_amplitude(g, ctl.kp_reading,
                                                                        room))
        out.append(g)
    keys: dict[str, Any] = {}
    if ctl.deadlock_detector == "stall" and all(g.mu_eps > 0.0 for g in out):
        if ctl.detour_step == default.detour_step:
            keys["detour_step"] = dl.DETOUR_STEP
        if ctl.detour_mode == default.detour_mode:
            keys["detour_mode"] = dl.DETOUR_MODE
        if ctl.detour_timeout == default.detour_timeout:
            keys["detour_timeout"] = dl.DETOUR_TIMEOUT_BOUNDED if bounded else dl.DETOUR_TIMEOUT
    arms = scenario.arms
    if ctl.mu_eps == default.mu_eps and any(g.mu_eps > 0.0 for g in out):
        # the scenario says what ran: each arm its amplitude, the largest in [controller]
        # (which the detours' check reads)
        keys["mu_eps"] = max(g.mu_eps for g in out)
        arms = tuple(a if a.mu_eps is not None else dataclasses.replace(a, mu_eps=g.mu_eps)
                     for a, g in zip(scenario.arms, out, strict=True))
    if not keys:
        return scenario, tuple(out)
    return dataclasses.replace(scenario.replace(controller=keys), arms=arms), tuple(out)


def bounded_law(scenario: Scenario) -> bool:
    """Return whether the scenario runs the bounded-torque law (its limit mode ``"urdf"``).

    ``controller.limits``, or its default: ``"urdf"`` for the kinds of
    :data:`~coavoid.control.options.BOUNDED_KINDS` on a cell with a URDF arm
    (:meth:`~coavoid.scenarios.schema.ControllerSpec.limit_mode`).

    Args:
        scenario: The scenario.

    Returns:
        ``True`` for the bounded law.
    """
    urdf = any(a.is_urdf for a in scenario.arms)
    return scenario.controller.limit_mode(urdf) == "urdf"


def auto_arm_gains(scenario: Scenario, cell: Cell, bounds: Any) -> tuple[ArmGains, ...]:
    """Return the ``gains = "auto"`` gains of every arm, with the explicit keys winning.

    The rule is :func:`~coavoid.control.cooperative.tuning.auto_gains` at the scenario's
    control period.  Explicit means an arm's own override (``kp``, ``kv``, ...), or a
    ``[controller]`` gain that differs from its default; an explicit ``kv`` replaces the
    per-joint damping of the rule.

    Args:
        scenario: The scenario.
        cell: The controller's cell.
        bounds: The cell's sampled bounds (:func:`~coavoid.model.bounds.cell_bounds`).

    Returns:
        One ArmGains per arm.
    """
    import dataclasses

    from coavoid.control.cooperative.tuning import auto_gains

    ctl = scenario.controller
    default = ControllerSpec()
    rule = auto_gains(cell, control_period=scenario.control_period, bounds=bounds,
                      bounded=bounded_law(scenario))
    out = []
    for spec, g in zip(scenario.arms, rule, strict=True):
        values = {f.name: getattr(g, f.name) for f in dataclasses.fields(g)}
        for key, name in GAIN_KEYS.items():
            own = getattr(spec, key, None)
            if key == "kv_joints":
                if own:
                    values[name] = tuple(own)
                continue
            if own is not None:
                values[name] = float(own)
            elif getattr(ctl, key) != getattr(default, key):
                values[name] = getattr(ctl, key)
            else:
                continue
            if key == "kv" and not spec.kv_joints:
                values["k_v_joints"] = None
        out.append(ArmGains(**values))
    return tuple(out)


def _controller(scenario: Scenario, cell: Cell, arms: Sequence[Any], q_goal: np.ndarray,
                gains: tuple[ArmGains, ...], *, q0: np.ndarray, bounds: Any) -> Controller:
    """Return the scenario's controller, built by its kind's entry of the registry.

    From the ``[controller]`` keys the kind takes (the schema has checked the cell kind
    and ``control_period``); with ``limits = "urdf"`` the bounded-torque law of the kind,
    its reference starting at ``q0``.
    """
    ctl = scenario.controller
    kind = registry.get(ctl.kind)
    options: dict[str, Any] = {opt: getattr(ctl, key) for key, opt in kind.scenario_keys.items()}
    options.update({key: getattr(scenario, key) for key in kind.scenario_top_keys})
    if "torque_limit" in options:
        if kind.per_joint_torque_limit:
            options["torque_limit"] = joint_torque_bounds(scenario, arms)
        elif any(a.torque_limit is not None for a in scenario.arms):
            per_joint = [k.name for k in registry.KINDS.values() if k.per_joint_torque_limit]
            raise ScenarioError(f"per-arm torque limits are applied by {quoted_and(per_joint)} "
                                f"only; give controller.torque_limit for {ctl.kind!r}",
                                field="arms[].torque_limit")
    # eta None: the CooperativeController's default, the unit-weight FIRAS gain
    # 2 k_a (R - r)^2 (with a factor delta it would coincide exactly with the distance-only
    # barrier, docs/math.md); a number: one value per pair (the registry's adapt)
    if bounded_law(scenario):
        from coavoid.control.cooperative.bounded import BoundedCooperativeController

        if kind.adapt is not None:
            options = kind.adapt(cell, dict(options))
        try:
            return BoundedCooperativeController(
                cell=cell, q_goal=q_goal, gains=gains, kp_reading=ctl.kp_reading,
                q_start=q0, bounds=bounds, gravity_observer=ctl.gravity_observer,
                **kind.fixed, **options)
        except InputError as exc:
            raise ScenarioError(str(exc), field="controller.limits") from None
    if ctl.gravity_observer > 0.0:
        raise ScenarioError("is the bounded law's (limits = 'urdf'); the unbounded law has "
                            "no observer", field="controller.gravity_observer")
    controller: Controller = kind.build(cell, q_goal, gains, ctl.kp_reading, **options)
    return controller


def joint_torque_bounds(scenario: Scenario, arms: Sequence[Any]) -> np.ndarray:
    """Return the per-joint torque bound of the kinds that take one (``cbf-qp``).

    Per joint: the arm's ``torque_limit`` where its ``[[arms]]`` table gives one (it
    overrides ``controller.torque_limit``, as it always did), else the smaller of
    ``controller.torque_limit`` and the arm's own effort limit (a URDF arm's from its
    file; a planar arm has none).  The bound is on ``u``, the torque without the gravity
    compensation, which is what the QP constrains: the effort limit is not reduced by
    ``G``, so ``|u + G|`` may exceed it by ``|G|`` (the ``max_torque_ratio`` metric shows
    by how much).

    Args:
        scenario: The scenario.
        arms: Its arms, with their limits set (:func:`build`).

    Returns:
        The bounds [N m] of the stacked joints, ``inf`` where none.
    """
    ctl = scenario.controller.torque_limit
    return np.concatenate([
        np.broadcast_to(np.asarray(a.torque_limit, dtype=float), (arm.n_dof,))
        if a.torque_limit is not None else np.minimum(ctl, arm.effort_limit)
        for a, arm in zip(scenario.arms, arms, strict=True)])


def _check_log_size(scenario: Scenario, cell: Cell) -> None:
    """Refuse a run whose log (held in memory) would exceed :data:`MAX_LOG_BYTES`."""
    samples = round(scenario.duration / scenario.dt) + 1
    # t, V, Vdot; q, qd, u, u_o, u_a, u_eps (+ MuJoCo's torque) per joint; phi, phidot, W
    # (+ MuJoCo's distance) per pair; the perturbation amplitude per arm; step times
    per_sample = 4 + 7 * cell.n_dof + 4 * cell.n_pairs + cell.n_arms
    size = 8 * samples * per_sample
    if size > MAX_LOG_BYTES:
        raise ScenarioError(
            f"with dt = {scenario.dt!r} s the run would log {samples:.3g} samples of "
            f"{per_sample} values ({size / 1024**3:.3g} GiB), more than the "
            f"{MAX_LOG_BYTES / 1024**3:g} GiB a run may hold in memory; shorten duration or "
            "raise dt", field="duration")


def _link_names(arm: Any) -> dict[int, str]:
    """Map each body of a URDF arm (0 = base, k = moved by joint k) to its link's name."""
    names: dict[int, str] = {}
    model = getattr(arm, "model", None)
    for frame in getattr(model, "frames", ()):
        body = int(frame.parentJoint)
        if getattr(frame.type, "name", "") == "BODY" and body not in names:
            names[body] = str(frame.name)
    return names


def pair_labels(cell: Cell) -> list[str]:
    """Return a label per pair with link names where the cell has them.

    A capsule fitted to a URDF body is named by its link (``left:panda_link4``), an
    end-effector point by its arm and a given or planar capsule by its own name.

    Args:
        cell: A cell.

    Returns:
        One label per pair, ``"<i>-<j>"``.
    """
    links = [_link_names(arm) for arm in cell.arms]

    def side(arm: int, prim: int) -> str:
        label = cell.labels[arm]
        if prim < 0:
            return label
        cap = cell.capsules[arm][prim]
        if cap.name == f"body{cap.body}" and cap.body in links[arm]:
            return f"{label}:{links[arm][cap.body]}"
        return f"{label}:{cap.name}"

    return [f"{side(p.arm_i, p.prim_i)}-{side(p.arm_j, p.prim_j)}" for p in cell.pairs]


def goal_warnings(setup: Setup, *, most: int = 5) -> list[str]:
    """Return warnings about the goal configuration that Theorem 1 does not cover.

    Theorem 1 (convergence to the goals) assumes the goals outside every pair's
    detection radius ``R``; a goal configuration with a pair closer than ``R`` is
    allowed (Remark 1 of the paper), but the guarantee does not hold for it.

    Args:
        setup: A built scenario.
        most: The most pairs named, the closest first (the rest are counted).

    Returns:
        One line per warning (none when every pair's goal distance is at least ``R``).
    """
    cell = setup.cell
    phi = cell.distances(setup.q_goal)
    labels = pair_labels(cell)
    inside = sorted((k for k, pair in enumerate(cell.pairs) if phi[k] < pair.R),
                    key=lambda k: float(phi[k]))  # the closest first
    if not inside:
        return []
    listed = ", ".join(f"{labels[k]} (phi = {phi[k]:.3g} m < R = {cell.pairs[k].R:g} m)"
                       for k in inside[:most])
    more = f" and {len(inside) - most} more" if len(inside) > most else ""
    n = len(inside)
    return [f"the goal configuration puts {n} pair{'s' if n != 1 else ''} closer than R, "
            f"outside the assumption of Theorem 1 (goals outside R; convergence is not "
            f"guaranteed): {listed}{more}"]


def _cell(scenario: Scenario, arms: Sequence[Any]) -> Cell:
    """The cell of ``arms`` with the scenario's geometry and pairs (no state is checked)."""
    ctl, saf = scenario.controller, scenario.safety
    overrides = {(min(p.arms), max(p.arms)): p for p in saf.pairs}
    capsules: list[list[Capsule]] = [[] for _ in arms]
    meshes: list[list[Any]] | None = None
    if saf.geometry in ("capsules", "meshes"):
        capsules = [_capsules(arm, spec, saf, i)
                    for i, (arm, spec) in enumerate(zip(arms, scenario.arms, strict=True))]
    if saf.geometry == "meshes":  # the capsules become the broad phase of the hulls
        meshes = [arm_meshes(arm, caps, i) for i, (arm, caps) in enumerate(zip(arms, capsules,
                                                                             strict=True))]
    pairs = cell_pairs(arms, capsules, geometry=saf.geometry, r=saf.r, R=saf.R, k_a=ctl.ka,
                       delta=ctl.delta, self_collision=saf.self_collision,
                       overrides={k: (o.r, o.R, o.ka, o.delta) for k, o in overrides.items()},
                       q_ref=[np.asarray(spec.q0, dtype=float) for spec in scenario.arms])
    return Cell(arms, pairs, capsules, meshes=meshes)


def scenario_cell(scenario: Scenario) -> Cell:
    """Return the cell that :func:`build` makes of ``scenario``, without checking its states.

    The same arms (with the scenario's limits), capsules, meshes and pairs as the
    controller's cell of :func:`build` without model errors, so that its
    :meth:`~coavoid.model.cell.Cell.distances` are the ``phi`` a run of the scenario
    computes; ``q0`` and ``q_goal`` are checked against the joint limits only, not for
    collisions (a generator tries configurations with it).

    Args:
        scenario: A validated scenario.

    Returns:
        The cell.

    Raises:
        ScenarioError: If a URDF arm cannot be loaded, its joint count or limits do not
            fit ``q0`` / ``q_goal``, or a body has no convex hull.
    """
    return _cell(scenario, [_make_arm(a, i, scenario) for i, a in enumerate(scenario.arms)])


def build(scenario: Scenario, *, check_limits: bool = True) -> Setup:
    """Build the :class:`Setup` of ``scenario``.

    With ``controller.gains = "auto"`` (the default for a closed-form kind on a cell with a
    URDF arm, :meth:`~coavoid.scenarios.schema.ControllerSpec.gain_mode`) the gains not
    given are chosen from the robot (:func:`auto_arm_gains`); with
    ``controller.limits = "urdf"`` the controller is the bounded-torque law and its
    assumptions are checked (:attr:`Setup.limits`).

    Args:
        scenario: A validated scenario.
        check_limits: Refuse a ``limits = "urdf"`` scenario whose assumptions fail
            (unless ``safety.allow_unguaranteed``); ``False`` only reports them
            (``coavoid validate``).

    Returns:
        The cell, controller and initial state; with ``[plant]`` model errors also the
            true cell.

    Raises:
        UnsafeStateError: If the start or goal configuration lies inside the collision
            set of a pair (``phi <= r``).
        ScenarioError: If a URDF arm cannot be loaded, its joint count or limits do not
            fit ``q0`` / ``q_goal``, a body has no convex hull, per-arm torque limits
            are given for a kind that does not apply them, or the bounded law's
            assumptions fail (the message names the joint or the pair and the value
            that would meet them).
    """
    ctl = scenario.controller
    arms = [_make_arm(a, i, scenario) for i, a in enumerate(scenario.arms)]
    n_arms = len(arms)
    mass_f = scenario.plant.per_arm("mass_factor", n_arms)
    inertia_f = scenario.plant.per_arm("inertia_factor", n_arms)
    mismatch = any(f != 1.0 for f in mass_f + inertia_f)
    true_arms = list(arms)
    if mismatch:  # the controller's model is off by the factors; the plant keeps the truth
        arms = [arm.scaled(mass_factor=fm, inertia_factor=fi) if (fm, fi) != (1.0, 1.0)
                else arm for arm, fm, fi in zip(arms, mass_f, inertia_f, strict=True)]
    cell = _cell(scenario, arms)
    saf = scenario.safety
    _check_log_size(scenario, cell)
    plant_cell = (Cell(true_arms, cell.pairs, cell.capsules, meshes=cell.meshes) if mismatch
                  else None)
    bounds = None
    auto = ctl.gain_mode(any(a.is_urdf for a in scenario.arms)) == "auto"
    bounded = bounded_law(scenario)
    if auto or bounded:
        from coavoid.model.bounds import cell_bounds

        bounds = cell_bounds(cell)
    gains = (auto_arm_gains(scenario, cell, bounds) if auto
             else tuple(arm_gains(ctl, a) for a in scenario.arms))
    scenario, gains = default_deadlock(scenario, cell, gains, bounds, bounded)
    ctl = scenario.controller
    q0 = np.concatenate([np.asarray(a.q0, dtype=float) for a in scenario.arms])
    qd0 = np.concatenate([np.asarray(a.qd0, dtype=float) for a in scenario.arms])
    q_goal = np.concatenate([np.asarray(a.q_goal, dtype=float) for a in scenario.arms])
    names = cell.pair_names()
    for label, q, key in (("start", q0, "q0"), ("goal", q_goal, "q_goal")):
        phi = cell.distances(q)
        for k, pair in enumerate(cell.pairs):
            if phi[k] <= pair.r:
                raise UnsafeStateError(
                    f"the {label} configuration lies inside the collision set of pair "
                    f"{names[k]}: phi = {phi[k]:.4g} m <= r = {pair.r:g} m",
                    field=f"arms[{pair.arm_i}].{key}", pair=names[k], distance=float(phi[k]),
                )
    controller = _controller(scenario, cell, arms, q_goal, gains, q0=q0, bounds=bounds)
    report = None
    if bounded:
        from coavoid.control.cooperative.guarantee import limits_report

        report = limits_report(controller, q0, qd0)  # type: ignore[arg-type]
        failure = report.failure()
        if failure is not None and check_limits and not saf.allow_unguaranteed:
            raise ScenarioError(f"the bounded law's guarantee does not hold: {failure} (set "
                                "safety.allow_unguaranteed = true to run it anyway)",
                                field="controller.limits")
    return Setup(scenario=scenario, cell=cell, controller=controller, q0=q0, qd0=qd0,
                 q_goal=q_goal, plant_cell=plant_cell, limits=report)
