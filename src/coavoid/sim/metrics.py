"""Run metrics computed from a :class:`~coavoid.sim.SimulationResult`.

The keys of :data:`SPEC_KEYS` are the ``metrics.json`` contract of ``docs/formats.md``
(never renamed or dropped); extra keys are added after them.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import njit

from coavoid.control.registry import has_certificate
from coavoid.sim.limits import (
    first_joint_limit,
    gravity_torques,
    torque_ratio,
)
from coavoid.sim.liveness import goal_error, run_stall, stall_metrics
from coavoid.sim.status import FINISHED

if TYPE_CHECKING:
    from coavoid.sim.result import SimulationResult

SPEC_KEYS = (
    "min_distance", "t_min_distance", "collided", "final_error", "converged",
    "convergence_time", "control_energy", "max_torque", "avoidance_active_fraction",
    "lyapunov_max_increase", "step_time_us", "status",
)
"""The contract keys of ``metrics.json`` (see ``docs/formats.md``), in their order."""

LIMIT_KEYS = ("max_torque_ratio", "max_velocity_ratio", "joint_limit_time",
              "joint_limit_joint", "limits_guaranteed")
"""The keys of the arms' limits (:func:`limit_metrics`), in every metrics dict: the
reference's, the compiled engine's and the campaign core's
(:func:`coavoid.sim.batch.run_compiled`)."""


GOAL_SWITCH_PREFIXES = ("detour", "yield", "waypoint")
"""Event labels of the supervisor's goal switches (``V`` legitimately jumps there)."""


def goal_switch_times(events: list[tuple[float, str]]) -> list[float]:
    """Return the times of a run's goal switches (the detour supervisor's waypoint changes).

    Args:
        events: The run's ``(t, label)`` events.

    Returns:
        The times [s] of the events labelled ``detour...``, ``yield...`` or
            ``waypoint...``.
    """
    return [t_ev for t_ev, lab in events if lab.startswith(GOAL_SWITCH_PREFIXES)]


def certificate_check(t: np.ndarray, V: np.ndarray, Vdot: np.ndarray,
                      switch_times: list[float] | np.ndarray, rtol: float
                      ) -> tuple[float, float | None, float]:
    """Return how far ``V`` rose above what its certificate allows, between goal switches.

    Along an exact solution ``V`` rises only by the work its logged ``Vdot`` admits (the
    disturbance and the deadlock perturbation; ``docs/math.md``, Certificate).  With the
    allowed level ``B`` reset to ``V`` at the start and right after each goal switch (a
    switch at sample ``t_k`` changes the goal for the step ``k -> k+1``, which is skipped)
    and, on every other step,

    .. math::

        a_k = (t_{k+1} − t_k) · max(0, V̇_k, V̇_{k+1}),
        rise_{k+1} = V_{k+1} − (B + a_k),      B ← min(B + a_k, V_{k+1})

    the rise is the largest ``rise_k`` and the tolerance ``rtol · max |B|``, the largest
    allowed level of the run (its value at every segment's start included): the run's
    relative integration tolerance (``rtol``) applied to the certificate's scale.  For a
    certificate that only falls between switches that is ``V`` at a segment's start; for
    one that rises by logged work (the bounded law's reference governor, which starts at
    ``V = 0``) it is the level that work lifted it to.

    Args:
        t: Sample times [s], ``(T,)``.
        V: The certificate at the samples [J], ``(T,)``.
        Vdot: Its rate [W], ``(T,)``.
        switch_times: The goal switches' times [s].
        rtol: The run's relative tolerance.

    Returns:
        ``(rise, t_rise, tolerance)``: the largest rise [J] (``-inf`` when no step
            counts, ``nan`` when V is not finite), its time [s] (``None``: none) and the
            tolerance [J].
    """
    sw = set(np.round(np.asarray(switch_times, dtype=float), 9).tolist())
    t = np.ascontiguousarray(t, dtype=float)
    skip = np.zeros(t.shape[0], dtype=np.bool_)  # the samples of a switch (the step after)
    for ts in sw:  # a switch's samples are those within rounding of its time
        for k in np.flatnonzero(np.abs(t - ts) < 1e-6):
            skip[k] = round(float(t[k]), 9) in sw
    rise, k_rise, v_ref = _certificate_scan(t, np.ascontiguousarray(V, dtype=float),
                                            np.ascontiguousarray(Vdot, dtype=float), skip)
    return rise, (float(t[k_rise]) if k_rise >= 0 else None), rtol * v_ref


@njit(cache=True)
def _certificate_scan(t, V, Vdot, skip):  # pragma: no cover - compiled
    """The loop of :func:`certificate_check` (``skip``: the switch samples).

    Python's ``max``/``min`` semantics, NaN included.  Returns ``(rise, k, v_ref)``: the
    largest rise, its sample (-1: none) and the largest ``|B|`` (the allowed level).
    """
    level = V[0] if V.shape[0] else 0.0
    v_ref = abs(level)
    rise = -np.inf
    k_rise = -1
    for k in range(V.shape[0] - 1):
        v1 = V[k + 1]
        if skip[k]:
            level = v1
            if abs(v1) > v_ref:
                v_ref = abs(v1)
            continue
        m = 0.0
        if Vdot[k] > m:
            m = Vdot[k]
        if Vdot[k + 1] > m:
            m = Vdot[k + 1]
        allow = (t[k + 1] - t[k]) * m
        up = v1 - (level + allow)
        if not up <= rise:  # larger, or NaN
            rise = up
            k_rise = k + 1
            if np.isnan(up):
                break
        nxt = level + allow
        level = v1 if v1 < nxt else nxt
        if abs(level) > v_ref:
            v_ref = abs(level)
    return rise, k_rise, v_ref


def certificate_metrics(rise: float, t_rise: float | None, tol: float) -> dict[str, Any]:
    """Return the certificate keys of the metrics from :func:`certificate_check`'s result.

    Args:
        rise: The largest rise of V above its allowed level [J].
        t_rise: Its time [s].
        tol: The tolerance [J].

    Returns:
        ``certificate_held`` (the rise is within the tolerance), ``certificate_violation``
            (the rise when beyond the tolerance, else 0) [J], ``t_certificate_violation``
            [s] (``None`` when held) and ``certificate_tolerance`` [J].
    """
    held = bool(rise <= tol)
    return {"certificate_held": held,
            "certificate_violation": 0.0 if held else _f(rise),
            "t_certificate_violation": None if held else t_rise,
            "certificate_tolerance": _f(tol)}


def final_drift(q: np.ndarray, t: np.ndarray, window: float) -> float:
    """Return how far the arms still moved in the last ``window`` seconds of a run.

    The drift is ``|q(T) - q(T - window)|`` over all joints, ``T = t[-1]``, the earlier
    sample the first at or after ``T - window``.  Campaigns tell a deadlock from a slow
    arrival by it.

    .. math::

        drift = |q(T) − q(t_k)|,   t_k = min { t_j : t_j ≥ T − window }

    Args:
        q: Joint angles [rad], ``(T, N)``.
        t: Sample times [s], ``(T,)``, increasing.
        window: Length of the final window [s].

    Returns:
        The drift [rad]; 0 for fewer than two samples.
    """
    if t.size < 2:
        return 0.0
    k = int(np.searchsorted(t, t[-1] - window - 1e-12))
    return float(np.linalg.norm(q[-1] - q[min(k, t.size - 1)]))


def _f(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def _trapz(y: np.ndarray, t: np.ndarray) -> float:
    if y.shape[0] < 2:
        return 0.0
    return float(np.sum(0.5 * (y[1:] + y[:-1]) * np.diff(t)))


def end_effector_paths(res: SimulationResult) -> np.ndarray:
    """Return the end-effector positions of every arm at every sample.

    Args:
        res: A run.

    Returns:
        Positions [m], ``(T, n_arms, 3)``.
    """
    cell = res.cell
    out = np.empty((res.t.shape[0], cell.n_arms, 3))
    for a, (arm, sl) in enumerate(zip(cell.arms, cell.slices, strict=True)):
        out[:, a] = arm.end_effector_path(res.q[:, sl])
    return out


def tracking_error(res: SimulationResult) -> np.ndarray:
    """Return the tracking error ``|q(t) - q_goal|`` over all arms' joints.

    Args:
        res: A run; the goal is its controller's ``q_goal``.

    Returns:
        The Euclidean norm of the error over the stacked joints [rad], ``(T,)``
            (:func:`coavoid.sim.liveness.goal_error`).
    """
    return goal_error(res.q, res.controller.q_goal)


def limit_metrics(res: SimulationResult) -> dict[str, Any]:
    """Return the metrics of a run's arms' limits (:mod:`coavoid.sim.limits`).

    With ``τ = u + G(q)``, ``u`` the logged torque without the gravity compensation and
    ``G`` the gravity torques of the controller's cell's arms (the compensation the run
    applied: every plant compensates gravity, ``docs/math.md``, Plant; an arm without
    gravity has ``G = 0``, then ``τ = u``), over all samples ``k`` and the joints ``j``
    with a finite limit:

    .. math::

        max_torque_ratio = max_{k,j} |τ_kj| / effort_limit_j,
        max_velocity_ratio = max_{k,j} |q̇_kj| / velocity_limit_j

    Args:
        res: A run.

    Returns:
        :data:`LIMIT_KEYS`: the two ratios (``None`` when no joint has a finite limit,
            or when the ratio is not finite), ``joint_limit_time`` [s], the first sample
            with a joint outside its position range (``None``: never), and
            ``joint_limit_joint``, that joint's ``"ARM/JOINT"`` label
            (:meth:`~coavoid.model.cell.Cell.joint_labels`; ``None``: never).
    """
    cell = res.cell
    effort = cell.stacked_limits("effort_limit")
    m: dict[str, Any] = {"max_torque_ratio": None}
    if np.any(np.isfinite(effort)) and res.u.size:
        ctrl_cell = getattr(res.controller, "cell", None)
        tau = res.u + gravity_torques(cell if ctrl_cell is None else ctrl_cell, res.q)
        m["max_torque_ratio"] = torque_ratio(tau, effort)
    velocity = cell.stacked_limits("velocity_limit")
    m["max_velocity_ratio"] = torque_ratio(res.qd, velocity)
    hit = first_joint_limit(res.q, cell.stacked_limits("lower"), cell.stacked_limits("upper"))
    m["joint_limit_time"] = None if hit is None else float(res.t[hit[0]])
    m["joint_limit_joint"] = None if hit is None else cell.joint_labels()[hit[1]]
    m["limits_guaranteed"] = limits_guaranteed(res, effort, velocity)
    return m


def limits_guaranteed(res: SimulationResult, effort: np.ndarray,
                      velocity: np.ndarray) -> bool | None:
    """Return whether the bounded-torque theorem covered a run (``docs/math.md``).

    ``None`` when no joint has a finite effort or velocity limit (nothing to guarantee);
    ``False`` for a controller other than the bounded law (the paper's law bounds
    nothing); for the bounded law, whether its assumptions held at the start
    (:func:`~coavoid.control.cooperative.guarantee.limits_report`) and ``V`` stayed
    at or below the budget level ``Γ*`` at every sample (the law runs at ``0.9 Γ*``: the
    margin takes the integration and sampling error), so that the theorem's conclusion
    ``|u + G| <= τ̄`` applies.

    Args:
        res: A run.
        effort: Its stacked effort limits [N m].
        velocity: Its stacked velocity limits [rad/s].

    Returns:
        The verdict.
    """
    if not (np.any(np.isfinite(effort)) or np.any(np.isfinite(velocity))):
        return None
    from coavoid.control.cooperative.bounded import BoundedCooperativeController

    ctl = res.controller
    if not isinstance(ctl, BoundedCooperativeController) or not res.q.size:
        return False
    from coavoid.control.cooperative.guarantee import limits_report

    if not limits_report(ctl, res.q[0], res.qd[0]).met:
        return False
    V = np.asarray(res.V, dtype=float)
    return bool(np.all(np.isfinite(V)) and np.max(V) <= ctl.level_torque)


def compute_metrics(res: SimulationResult) -> dict[str, Any]:
    """Return all metrics of a run as JSON-ready values.

    Non-finite numbers become ``None``.  The first keys are :data:`SPEC_KEYS`, the
    contract of ``docs/formats.md``; with ``e(t) = |q(t) - q_goal|``
    (:func:`tracking_error`), integrals by the trapezoidal rule over the samples:

    - ``min_distance`` [m], ``t_min_distance`` [s]: the smallest ``phi`` over samples,
      the minima located between samples (``res.located_min``) and pairs, and its time
      (``None`` without pairs);
    - ``collided``: some ``phi <= r`` was logged or located, or the status is
      ``collision``;
    - ``final_error`` [rad]: ``e(T)``;
    - ``converged``: ``e(T) <= goal_tol`` (the controller's goal tolerance), a status
      of :data:`~coavoid.sim.status.FINISHED` and the run reached its duration;
      ``convergence_time`` [s] the first sample from which ``e`` stays within the
      tolerance (``None`` unless converged);
    - ``control_energy``: ``∫ |u|² dt`` [N² m² s]; ``max_torque`` [N m]: ``max |u_j|``;
    - ``avoidance_active_fraction``: the share of samples with ``u_a ≠ 0``;
    - ``lyapunov_max_increase``: ``max_k (V_{k+1} − V_k)``;
    - ``step_time_us`` [us]: the median controller evaluation time; ``status``.

    .. math::

        control_energy = ∫₀ᵀ |u(t)|² dt,   lyapunov_max_increase = max_k (V_{k+1} − V_k)

    The extra keys: ``message``, ``t_end`` [s], ``step_time_p95_us``,
    ``avoidance_energy`` (``∫ |u_a|² dt``), ``smoothness`` (``∫ |du/dt|² dt`` with
    forward differences), ``path_length`` [m] of each end effector, by arm name,
    ``min_distance_per_pair`` [m], by pair name, ``lyapunov_initial``,
    ``lyapunov_final``, ``goal_switches`` (supervisor ``detour``/``yield`` events),
    ``lyapunov_max_increase_between_switches`` (the rise of V over steps that start at
    no goal switch; ``None`` if every step does), ``certificate_held``,
    ``certificate_violation`` [J], ``t_certificate_violation`` [s] and
    ``certificate_tolerance`` [J] (:func:`certificate_metrics`), ``vdot_max``,
    ``perturbation_active_fraction`` (share of samples with some ``eps_amp > 0``),
    ``perturbation_max_power`` [W] (``max |qdᵀ u_eps|``), ``integrator``, ``dt``,
    ``duration``, ``n_rhs_evaluations``, ``switch_events`` (the event-locating
    integrator's ``phidot = 0`` switches), ``wall_time_s``, ``controller`` (its kind),
    ``simulator``, the limits' keys :data:`LIMIT_KEYS` (:func:`limit_metrics`),
    ``goal_tol`` [rad], the tolerance of ``converged``, and the stall's metrics
    ``stall_time`` [s], ``stall_error`` [rad], ``stall_pair``, ``stall_phi`` [m]
    (:func:`coavoid.sim.liveness.stall_metrics`: ``None`` unless the run is stuck at its
    end, whatever its status).

    Args:
        res: A run.

    Returns:
        The metrics, a dict of JSON-ready values (:data:`SPEC_KEYS` first).
    """
    with np.errstate(all="ignore"):
        return _metrics(res)


def _metrics(res: SimulationResult) -> dict[str, Any]:
    t = res.t
    cell = res.cell
    err = tracking_error(res)
    m: dict[str, Any] = {}
    located = res.located_min if res.located_min is not None \
        else np.full((cell.n_pairs, 2), np.nan)
    if cell.n_pairs and res.phi.size:
        flat = int(np.nanargmin(res.phi.min(axis=1)))
        m["min_distance"] = _f(res.phi[flat].min())
        m["t_min_distance"] = _f(t[flat])
        if np.any(located[:, 0] < res.phi[flat].min()):  # a minimum between samples
            k = int(np.nanargmin(located[:, 0]))
            m["min_distance"], m["t_min_distance"] = _f(located[k, 0]), _f(located[k, 1])
        collided = bool(np.any(res.phi <= cell.r) or np.any(located[:, 0] <= cell.r)) \
            or res.status == "collision"
    else:
        m["min_distance"] = None
        m["t_min_distance"] = None
        collided = res.status == "collision"
    m["collided"] = collided
    m["final_error"] = _f(err[-1]) if err.size else None
    goal_tol = res.controller.goal_tol
    ok = err <= goal_tol
    converged = bool(ok.size and ok[-1] and res.status in FINISHED
                     and t[-1] >= res.duration - 1e-9)
    m["converged"] = converged
    if converged:
        bad = np.nonzero(~ok)[0]
        m["convergence_time"] = _f(t[bad[-1] + 1] if bad.size else t[0])
    else:
        m["convergence_time"] = None
    usq = np.sum(res.u**2, axis=1)
    m["control_energy"] = _f(_trapz(usq, t))
    m["avoidance_energy"] = _f(_trapz(np.sum(res.u_a**2, axis=1), t))
    m["max_torque"] = _f(np.max(np.abs(res.u))) if res.u.size else 0.0
    active = np.any(res.u_a != 0.0, axis=1)
    m["avoidance_active_fraction"] = float(np.mean(active)) if active.size else 0.0
    dV = np.diff(res.V)
    m["lyapunov_max_increase"] = _f(np.max(dV)) if dV.size else 0.0
    st = res.step_times_us
    m["step_time_us"] = _f(np.median(st)) if st.size else None
    m["status"] = res.status
    # --- extra keys ---------------------------------------------------------------------
    m["message"] = res.message
    m["t_end"] = _f(t[-1]) if t.size else 0.0
    m["step_time_p95_us"] = _f(np.percentile(st, 95)) if st.size else None
    if t.size > 2:
        udot = np.diff(res.u, axis=0) / np.diff(t)[:, None]
        m["smoothness"] = _f(np.sum(np.sum(udot**2, axis=1) * np.diff(t)))
    else:
        m["smoothness"] = 0.0
    paths = end_effector_paths(res)
    seg = np.linalg.norm(np.diff(paths, axis=0), axis=2) if t.size > 1 \
        else np.zeros((0, cell.n_arms))
    m["path_length"] = {arm.name: float(seg[:, a].sum()) for a, arm in enumerate(cell.arms)}
    m["min_distance_per_pair"] = {
        name: _f(np.fmin(res.phi[:, k].min(), located[k, 0])) if res.phi.size else None
        for k, name in enumerate(cell.pair_names())}
    m["lyapunov_initial"] = _f(res.V[0]) if res.V.size else None
    m["lyapunov_final"] = _f(res.V[-1]) if res.V.size else None
    switch_t = goal_switch_times(res.events)
    m["goal_switches"] = len(switch_t)
    if dV.size and switch_t:
        # a switch at sample t_k changes the goal for the step k -> k+1
        keep = ~np.isin(np.round(t[:-1], 9), np.round(np.asarray(switch_t), 9))
        m["lyapunov_max_increase_between_switches"] = _f(np.max(dV[keep])) if keep.any() \
            else None
    else:
        m["lyapunov_max_increase_between_switches"] = m["lyapunov_max_increase"]
    if has_certificate(res.controller):
        rise, t_rise, tol = certificate_check(t, res.V, res.Vdot, switch_t, res.rtol)
        m.update(certificate_metrics(rise, t_rise, tol))
    else:  # an optimisation-based kind: its V is the task's, with no guarantee to check
        m.update(dict.fromkeys(("certificate_held", "certificate_violation",
                                "t_certificate_violation", "certificate_tolerance")))
    m["vdot_max"] = _f(np.max(res.Vdot)) if res.Vdot.size else None
    work_eps = np.abs(np.sum(res.qd * res.u_eps, axis=1))
    m["perturbation_active_fraction"] = float(np.mean(np.any(res.eps_amp > 0, axis=1))) \
        if res.eps_amp.size else 0.0
    m["perturbation_max_power"] = _f(work_eps.max()) if work_eps.size else 0.0
    m["integrator"] = res.integrator
    m["dt"] = res.dt
    m["duration"] = res.duration
    m["n_rhs_evaluations"] = res.n_rhs
    m["switch_events"] = sum(1 for _, e in res.events if e.startswith("switch"))
    m["wall_time_s"] = res.wall_time_s
    m["controller"] = res.controller.kind
    m["simulator"] = res.simulator
    m.update(limit_metrics(res))
    m["goal_tol"] = goal_tol
    m.update(stall_metrics(cell, run_stall(cell, t, err, res.phi, goal_tol)))
    return m
