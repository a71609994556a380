"""Simulation of a cell under a controller: fixed-step RK4 or an event-locating integrator.

The adaptive integrator locates the collision boundary ``phi = r`` and the switch
``phidot = 0`` as events (see ``docs/math.md``, Integration).  The plant (paper eq. 1;
see ``docs/math.md``, Plant), gravity compensated by the controller (``u* = u + G``, so
that it is the paper's eq. 2), in [N m]:

.. math::

    M(q) q̈ + C(q, q̇) q̇ + G(q) = u* + d,      u* = u + G
    ⇒   M(q) q̈ + C(q, q̇) q̇ = u + d

The ODE state is ``x = [q, qd, z]`` with ``z`` the controller's own states (the
deadlock detector's filter and timer).  A run stops with status ``collision`` as soon
as some ``phi <= r`` at a logged or event time, ``diverged`` on a non-finite state,
``timeout`` past the wall-time limit, ``infeasible`` when an optimisation-based controller
finds no admissible torque; a run that finished otherwise is ``uncertified`` when its
certificate V rose beyond the integration tolerance between goal switches, else ``ok``.
"""

from __future__ import annotations

import functools
import time
from typing import Any

import numpy as np
from numba import njit

from coavoid.control.base import Controller, ControlOutput, supervisor_changed
from coavoid.control.cooperative.law import (
    BRANCH_APPROACHING,
    BRANCH_GIVEN,
    BRANCH_NATURAL,
    BRANCH_RECEDING,
    LawState,
    control_law,
)
from coavoid.control.options import INTEGRATORS
from coavoid.control.registry import has_certificate
from coavoid.errors import InputError
from coavoid.model.cell import Cell, State
from coavoid.model.cell_kernels import planar_cell_state
from coavoid.sim.limits import joint_limit_status
from coavoid.sim.liveness import stalled_status
from coavoid.sim.result import DEFAULT_RTOL, SimulationResult
from coavoid.sim.steps import BETWEEN_S_TOL as BETWEEN_S_TOL
from coavoid.sim.steps import BETWEEN_SPEED_FACTOR as BETWEEN_SPEED_FACTOR
from coavoid.sim.steps import BETWEEN_SUBSAMPLES as BETWEEN_SUBSAMPLES
from coavoid.sim.steps import DIVERGENCE_FACTOR as DIVERGENCE_FACTOR
from coavoid.sim.steps import between_message as between_message
from coavoid.sim.steps import between_samples as between_samples
from coavoid.sim.steps import block_solve as block_solve
from coavoid.sim.steps import certified as certified
from coavoid.sim.steps import check_step as check_step
from coavoid.sim.steps import hermite_state as hermite_state
from coavoid.sim.steps import locate_between as locate_between
from coavoid.sim.steps import suspect_pairs as suspect_pairs
from coavoid.sim.steps import uncertified_message as uncertified_message


@njit(cache=True)
def _closed_loop_rhs(x, law, cell_args, branch, d, w_given):  # pragma: no cover - compiled
    """Return the fused right-hand side (state, law, plant) for the integrator's inner stages.

    ``law`` is the controller's :meth:`compiled_law`, ``cell_args`` the cell's
    ``kernel_args()``.  ``xdot = [qd, M^-1 (u - h), zdot]`` with ``h = C qd + G`` and
    ``u`` the law's torque (gravity compensated exactly).
    """
    offsets = cell_args[0]
    n = offsets[-1]
    q = x[:n].copy()  # contiguous copies: the law's BLAS dot products take them as they are
    qd = x[n:2 * n].copy()
    z = x[2 * n:].copy()
    M, h, G, phi, grad, phidot, tangent, _w = planar_cell_state(
        q, qd, cell_args[0], cell_args[1], cell_args[2], cell_args[3], cell_args[4],
        cell_args[5], cell_args[6], cell_args[7])
    out = control_law(law, LawState(q, qd, M, phi, grad, phidot, tangent), z, d, branch,
                      w_given)
    u = out[0]
    zdot = out[10]
    qdd = block_solve(M, u + G - h - G, offsets)
    xd = np.empty(x.shape[0])
    xd[:n] = qd
    xd[n:2 * n] = qdd
    xd[2 * n:] = zdot
    return xd


@njit(cache=True)
def _rk4_advance(x, k1, dt, law, cell_args, branch, d):  # pragma: no cover - compiled
    """One classical RK4 step from ``x`` given its first stage ``k1``."""
    w0 = np.zeros(branch.shape[0])
    k2 = _closed_loop_rhs(x + 0.5 * dt * k1, law, cell_args, branch, d, w0)
    k3 = _closed_loop_rhs(x + 0.5 * dt * k2, law, cell_args, branch, d, w0)
    k4 = _closed_loop_rhs(x + dt * k3, law, cell_args, branch, d, w0)
    return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class RunLog:
    """The samples of one run (time, state, torques, certificate), in growing arrays.

    The arrays grow as needed; the simulators of :mod:`coavoid.sim` and
    :mod:`coavoid.plant` fill it.  Each array attribute holds one row per sample.

    Attributes:
        k: Samples logged so far.
        t: Sample times [s], ``(cap,)``.
        q: Joint angles [rad], ``(cap, n)``.
        qd: Joint velocities [rad/s], ``(cap, n)``.
        u: Commanded torque without gravity compensation [N m], ``(cap, n)``.
        u_o: Tracking torque [N m], ``(cap, n)``.
        u_a: Avoidance torque [N m], ``(cap, n)``.
        u_eps: Deadlock perturbation [N m], ``(cap, n)``.
        phi: Pair distances [m], ``(cap, p)``.
        phidot: Their rates [m/s], ``(cap, p)``.
        W: Velocity weights [m/s], ``(cap, p)``.
        V: The certificate ``V`` [J], ``(cap,)``.
        Vdot: Its rate [W], ``(cap,)``.
        eps_amp: Perturbation amplitude per arm [N m], ``(cap, a)``.
    """

    def __init__(self, cap: int, n: int, p: int, a: int) -> None:
        """Allocate the arrays for ``cap`` samples.

        Args:
            cap: Initial capacity (samples); doubled whenever it is full.
            n: Stacked joints ``n_dof``.
            p: Pairs ``n_pairs``.
            a: Arms ``n_arms``.
        """
        self.k = 0
        self.t = np.empty(cap)
        self.q = np.empty((cap, n))
        self.qd = np.empty((cap, n))
        self.u = np.empty((cap, n))
        self.u_o = np.empty((cap, n))
        self.u_a = np.empty((cap, n))
        self.u_eps = np.empty((cap, n))
        self.phi = np.empty((cap, p))
        self.phidot = np.empty((cap, p))
        self.W = np.empty((cap, p))
        self.V = np.empty(cap)
        self.Vdot = np.empty(cap)
        self.eps_amp = np.empty((cap, a))

    def add(self, t: float, st: State, out: ControlOutput) -> None:
        """Append one sample.

        Args:
            t: Sample time [s].
            st: The cell's state at ``t``.
            out: The controller's output logged at ``t``.
        """
        k = self.k
        if k >= self.t.shape[0]:
            self._grow()
        self.t[k] = t
        self.q[k] = st.q
        self.qd[k] = st.qd
        self.u[k] = out.u
        self.u_o[k] = out.u_o
        self.u_a[k] = out.u_a
        self.u_eps[k] = out.u_eps
        self.phi[k] = st.phi
        self.phidot[k] = st.phidot
        self.W[k] = out.W
        self.V[k] = out.V
        self.Vdot[k] = out.Vdot
        self.eps_amp[k] = out.eps_amp
        self.k = k + 1

    def extend(self, t: np.ndarray, fields: dict[str, np.ndarray]) -> None:
        """Append ``t.shape[0]`` samples at once.

        Args:
            t: Sample times [s], ``(m,)``.
            fields: Every other array attribute by name, ``(m, ...)`` each.
        """
        k, m = self.k, t.shape[0]
        while k + m > self.t.shape[0]:
            self._grow()
        self.t[k:k + m] = t
        for name, arr in fields.items():
            getattr(self, name)[k:k + m] = arr
        self.k = k + m

    def _grow(self) -> None:
        for name, arr in list(vars(self).items()):
            if isinstance(arr, np.ndarray):
                setattr(self, name, np.concatenate([arr, np.empty_like(arr)]))

    def arrays(self) -> dict[str, np.ndarray]:
        """Return the logged samples.

        Returns:
            Every array attribute by name, cut to the ``k`` samples logged (views, not
                copies).
        """
        return {name: arr[: self.k] for name, arr in vars(self).items()
                if isinstance(arr, np.ndarray)}


class _Plant:
    """Closed-loop right-hand side; counts evaluations."""

    def __init__(self, cell: Cell, controller: Controller) -> None:
        self.cell = cell
        self.ctrl = controller
        self.n = cell.n_dof
        self.n_rhs = 0
        # fused compiled stages on planar fast cells, for controllers with a compiled law
        law = controller.compiled_law() if cell.fast else None
        self.fast = law is not None
        if law is not None:
            self._fused = (law, cell.kernel_args())
        self._natural = np.full(cell.n_pairs, BRANCH_NATURAL, dtype=np.int64)
        self._d = np.zeros(cell.n_dof)

    def derivative(self, x: np.ndarray, branch: np.ndarray | None = None) -> np.ndarray:
        """``xdot`` only, through the fused compiled kernel (planar fast cells)."""
        if not self.fast:
            return self.evaluate(x, branch)[0]
        self.n_rhs += 1
        law, cargs = self._fused
        return _closed_loop_rhs(x, law, cargs, self._natural if branch is None else branch,
                                self._d, np.zeros(self.cell.n_pairs))

    def held_derivative(self, x: np.ndarray, held: ControlOutput) -> np.ndarray:
        """``xdot`` with the torque and controller-state rates ``held`` (zero-order hold)."""
        n = self.n
        st = self.cell.state(x[:n], x[n:2 * n])
        self.n_rhs += 1
        qdd = block_solve(st.M, held.u - st.h, self.cell.offsets)  # u + G - h - G
        return np.concatenate((st.qd, qdd, held.zdot))

    def rk4_advance(self, x: np.ndarray, k1: np.ndarray, dt: float,
                    held: ControlOutput | None = None) -> np.ndarray:
        """Finish an RK4 step (stages 2-4 in one compiled call on planar fast cells).

        With ``held``, under that held torque.
        """
        if held is not None:
            k2 = self.held_derivative(x + 0.5 * dt * k1, held)
            k3 = self.held_derivative(x + 0.5 * dt * k2, held)
            k4 = self.held_derivative(x + dt * k3, held)
            return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        if not self.fast:
            k2 = self.derivative(x + 0.5 * dt * k1)
            k3 = self.derivative(x + 0.5 * dt * k2)
            k4 = self.derivative(x + dt * k3)
            return x + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
        self.n_rhs += 3
        law, cargs = self._fused
        return _rk4_advance(x, k1, dt, law, cargs, self._natural, self._d)

    def evaluate(self, x: np.ndarray, branch: np.ndarray | None = None, *,
                 w_given: np.ndarray | None = None, step_times: list[float] | None = None
                 ) -> tuple[np.ndarray, State, ControlOutput]:
        """Return ``(xdot, State, ControlOutput)`` at ``x``.

        ``step_times`` collects the wall time of the controller evaluation (the figure
        ``step_time_us`` reports).
        """
        n = self.n
        st = self.cell.state(x[:n], x[n:2 * n])
        t0 = time.perf_counter()
        out = self.ctrl(st, x[2 * n:], branch=branch, w_given=w_given)
        if step_times is not None:
            step_times.append(time.perf_counter() - t0)
        u_star = out.u + st.G  # exact gravity compensation
        qdd = block_solve(st.M, u_star - st.h - st.G, self.cell.offsets)
        self.n_rhs += 1
        return np.concatenate((st.qd, qdd, out.zdot)), st, out


def check_run(cell: Cell, controller: Controller, q0: np.ndarray, qd0: np.ndarray | None,
              duration: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """Refuse a run's bad inputs; return ``(q0, qd0)`` as float arrays.

    Shared by every simulator.

    Args:
        cell: The cell to simulate.
        controller: Its controller (must have been built for ``cell``).
        q0: Initial stacked joint angles [rad], ``(n_dof,)``.
        qd0: Initial stacked joint velocities [rad/s], ``(n_dof,)``; ``None``: zeros.
        duration: Simulated time [s], finite and ``> 0``.
        dt: Step [s], finite and ``> 0``.

    Returns:
        ``(q0, qd0)`` as float arrays, ``qd0`` zero when ``None``.

    Raises:
        InputError: If ``dt`` or ``duration`` is not finite and ``> 0``, ``q0`` or ``qd0``
            has not ``n_dof`` values, or the controller was built for another cell.
    """
    if not (dt > 0 and duration > 0 and np.isfinite(dt) and np.isfinite(duration)):
        raise InputError("dt and duration must be finite and > 0")
    n = cell.n_dof
    q0 = np.asarray(q0, dtype=float)
    qd0 = np.zeros(n) if qd0 is None else np.asarray(qd0, dtype=float)
    if q0.shape != (n,) or qd0.shape != (n,):
        raise InputError(f"q0 and qd0: expected {n} stacked joint values each, got shapes "
                         f"{q0.shape} and {qd0.shape}")
    if controller.cell is not cell:
        raise InputError("the controller was built for another cell")
    return q0, qd0


def period_steps(control_period: float, dt: float) -> int:
    """Return the number of steps of ``dt`` in one ``control_period``.

    Args:
        control_period: Control period [s].
        dt: Integration step [s].

    Returns:
        ``control_period / dt``, rounded, ``>= 1``.

    Raises:
        InputError: Unless ``control_period`` is a positive multiple of ``dt`` (within
            ``1e-6`` steps).
    """
    ratio = control_period / dt
    if not (np.isfinite(ratio) and ratio >= 1.0 - 1e-9 and abs(ratio - round(ratio)) < 1e-6):
        raise InputError(f"control_period must be a positive multiple of dt ({dt:g} s), "
                         f"got {control_period!r}")
    return int(round(ratio))


def simulate(
    cell: Cell,
    controller: Controller,
    q0: np.ndarray,
    qd0: np.ndarray | None = None,
    *,
    duration: float,
    dt: float,
    integrator: str = "rk4",
    rtol: float = DEFAULT_RTOL,
    atol: float = 1e-9,
    wall_time_limit: float = 600.0,
    max_switch_events: int = 5000,
    stop_on_collision: bool = True,
    control_period: float = 0.0,
    engine: str = "auto",
) -> SimulationResult:
    """Simulate ``cell`` under ``controller`` from ``(q0, qd0)`` for ``duration`` seconds.

    ``dt`` is the RK4 step and the log interval.  ``integrator="adaptive"`` uses
    scipy's Radau with error control ``rtol``/``atol`` between events.
    ``stop_on_collision=False`` (RK4 only, for figures of what would have happened)
    keeps integrating after ``phi <= r``; the status is still ``collision``.  RK4 also
    looks for ``phi = r`` between samples (:func:`between_samples`).  A run that
    finished is ``uncertified`` instead of ``ok`` when V rose beyond the tolerance
    between goal switches (:func:`certified`; not with a held torque, for which the
    continuous law's certificate is not a claim; its metrics still report the check).

    ``control_period`` (RK4 only; a multiple of ``dt``; 0: continuous) evaluates the
    controller only every ``control_period`` seconds and holds its torque (zero-order
    hold) in between, as a digital controller does.  The samples in between log the held
    output (torque, W, V of the last control instant) with the current state.  A
    controller that reports an infeasible problem ends the run with status
    ``infeasible``.

    ``engine``: ``"auto"`` runs the compiled engine (:mod:`coavoid.sim.engine`: the same
    RK4 run and log in one compiled loop) where it applies (RK4, ``control_period = 0``,
    the closed-form law, cells of compiled chains without meshes; see
    :func:`coavoid.sim.engine.refusal`), the reference loop here otherwise;
    ``"compiled"`` insists on it; ``"reference"`` always runs the loop here.

    Between samples the plant of the module docstring is integrated under the controller's
    torque; every sample logs the state, the torques and the certificate ``V``, ``Vdot``
    of ``docs/math.md`` (Certificate).

    Args:
        cell: The cell to simulate.
        controller: Its controller (built for ``cell``).
        q0: Initial stacked joint angles [rad], ``(n_dof,)``.
        qd0: Initial stacked joint velocities [rad/s], ``(n_dof,)``; ``None``: zeros.
        duration: Simulated time [s], ``> 0``.
        dt: RK4 step and log interval [s], ``> 0``.
        integrator: ``"rk4"`` (fixed step) or ``"adaptive"`` (Radau between located
            events; see ``docs/math.md``, Integration).
        rtol: Relative tolerance of ``"adaptive"``, and of the certificate check of
            every integrator (:func:`certified`).
        atol: Absolute tolerance of ``"adaptive"``.
        wall_time_limit: Wall time after which the run ends as ``timeout`` [s].
        max_switch_events: ``"adaptive"``: switch events after which the run ends as
            ``timeout``.
        stop_on_collision: ``False`` (RK4 only) keeps integrating after ``phi <= r``.
        control_period: Zero-order-hold period of the controller [s] (RK4 only; a
            multiple of ``dt``; 0: continuous).
        engine: ``"auto"`` (default), ``"compiled"`` or ``"reference"`` (above).

    Returns:
        The run's log, status, message and events.

    Raises:
        InputError: On an unknown ``integrator``, bad ``dt``, ``duration``, ``q0`` or
            ``qd0``, a controller of another cell, or a ``control_period`` that is not a
            positive multiple of ``dt`` or is combined with ``integrator = "adaptive"``,
            an unknown ``engine``, or ``engine = "compiled"`` on a setup it cannot run.
    """
    from coavoid.sim import engine as compiled  # here: the engine imports this module

    if engine not in compiled.ENGINES:
        raise InputError(f"unknown engine {engine!r}; valid: {', '.join(compiled.ENGINES)}")
    if integrator not in INTEGRATORS:
        raise InputError(f"unknown integrator {integrator!r}; valid: {', '.join(INTEGRATORS)}")
    q0, qd0 = check_run(cell, controller, q0, qd0, duration, dt)
    n = cell.n_dof
    hold = 0
    if control_period:
        hold = period_steps(control_period, dt)
        if integrator != "rk4":
            raise InputError("control_period needs integrator = 'rk4'")
    if integrator != "rk4" and getattr(controller, "phidot_form", "true") != "true":
        raise InputError("phidot_form 'paper' needs integrator = 'rk4' (the event-locating "
                         "integrator switches W on the true phidot)")
    if engine != "reference":
        why = compiled.refusal(cell, controller, integrator, control_period)
        if why is None:
            return compiled.simulate_compiled(
                cell, controller, q0, qd0, duration=duration, dt=dt, rtol=rtol,
                wall_time_limit=wall_time_limit, stop_on_collision=stop_on_collision)
        if engine == "compiled":
            raise InputError(f"engine 'compiled' cannot run this setup: {why}")
    x0 = np.concatenate((q0, qd0, controller.initial_internal(qd0, q0=q0)))
    plant = _Plant(cell, controller)
    n_steps = int(round(duration / dt))
    log = RunLog(n_steps + 1, n, cell.n_pairs, cell.n_arms)
    step_times: list[float] = []
    start = time.perf_counter()
    located = np.full((cell.n_pairs, 2), np.nan)
    if integrator == "rk4":
        status, message, events = _run_rk4(plant, x0, dt, n_steps, log, step_times, start,
                                           wall_time_limit, stop_on_collision, hold, located)
    else:
        status, message, events = _run_adaptive(plant, x0, dt, duration, log, step_times, start,
                                                wall_time_limit, rtol, atol, max_switch_events,
                                                compiled_rhs=engine != "reference")
    wall = time.perf_counter() - start
    arrs: dict[str, Any] = log.arrays()
    # the certificate is that of the continuous law, and only the closed-form kinds have one
    if status == "ok" and not hold and has_certificate(controller):
        status, message = certified(arrs["t"], arrs["V"], arrs["Vdot"], events, rtol)
    status, message = stalled_status(cell, controller, arrs["t"], arrs["q"], arrs["phi"], status,
                                     message)
    status, message, events = joint_limit_status(cell, arrs["t"], arrs["q"], status, message,
                                                 events)
    return SimulationResult(
        cell=cell, controller=controller, status=status, message=message,
        integrator=integrator, dt=dt, duration=duration,
        step_times_us=np.asarray(step_times) * 1e6, wall_time_s=wall, events=events,
        n_rhs=plant.n_rhs, located_min=located, rtol=rtol, **arrs,
    )


def _run_rk4(plant: _Plant, x: np.ndarray, dt: float, n_steps: int, log: RunLog,
             step_times: list[float], start: float, wall_limit: float,
             stop_on_collision: bool = True, hold: int = 0,
             located: np.ndarray | None = None
             ) -> tuple[str, str, list[tuple[float, str]]]:
    events: list[tuple[float, str]] = []
    if located is None:
        located = np.full((plant.cell.n_pairs, 2), np.nan)
    st_prev: State | None = None
    cell = plant.cell
    n = plant.n
    first_hit: tuple[str, str] | None = None
    v0: float | None = None
    rebase = False
    held: ControlOutput | None = None
    with np.errstate(all="ignore"):
        for i in range(n_steps + 1):
            t = i * dt
            instant = hold == 0 or i % hold == 0
            if instant:
                k1, st, out = plant.evaluate(x, step_times=step_times)
                held = out if hold else None
            else:
                assert held is not None
                out = held
                st = cell.state(x[:n], x[n:2 * n])
                k1 = plant.held_derivative(x, held)
            log.add(t, st, out)
            if v0 is None or rebase:  # the reference is V(0), or V right after a switch
                v0 = float(out.V) if v0 is None else max(v0, float(out.V))
                rebase = False
            hit = None if st_prev is None else between_samples(cell, st_prev, st, dt, t - dt,
                                                                located)
            st_prev = st
            if hit is not None and first_hit is None:  # before the sample: it came first
                events.append((hit[0], "collision"))
                first_hit = ("collision", between_message(cell, hit, located))
                if stop_on_collision:
                    return first_hit[0], first_hit[1], events
                first_hit = (first_hit[0], first_hit[1] + " (run continued)")
            bad = check_step(st, out, cell, v0)
            if bad is not None:
                if bad[0] != "collision" or stop_on_collision:
                    events.append((t, bad[0]))
                    return bad[0], f"{bad[1]} at t = {t:.4f} s", events
                if first_hit is None:
                    events.append((t, bad[0]))
                    first_hit = (bad[0], f"{bad[1]} at t = {t:.4f} s (run continued)")
            if i == n_steps:
                break
            if time.perf_counter() - start > wall_limit:
                return "timeout", f"wall-time limit of {wall_limit:g} s reached at t = {t:.3f} s", \
                    events
            z_new, labels = plant.ctrl.supervise(t, st, out, x[2 * plant.n:]) if instant \
                else (x[2 * n:], [])
            if labels or supervisor_changed(x[2 * n:], z_new):
                x = x.copy()
                x[2 * plant.n:] = z_new
                events.extend((t, lab) for lab in labels)
                rebase = rebase or bool(labels)  # a goal switch moves V by a finite jump
                if held is None:
                    k1 = plant.derivative(x)
                else:  # re-evaluate at the switched controller states and hold that
                    k1, st, held = plant.evaluate(x)
            x = plant.rk4_advance(x, k1, dt, held)
            if not np.all(np.isfinite(x)):
                events.append(((i + 1) * dt, "diverged"))
                return "diverged", f"non-finite state at t = {(i + 1) * dt:.4f} s " \
                    f"(step {dt:g} s too large for this stiff loop?)", events
    if first_hit is not None:
        return first_hit[0], first_hit[1], events
    return "ok", "finished", events


MODE_NATURAL = -1
"""Adaptive integrator: the pair's branch of ``W`` follows the sign of ``phidot``."""
MODE_RECEDE = BRANCH_RECEDING
"""Adaptive integrator: the pair is held on the receding branch (``W = 0``)."""
MODE_APPROACH = BRANCH_APPROACHING
"""Adaptive integrator: the pair is held on the approaching branch (``W = delta - phidot``)."""
MODE_SLIDE = BRANCH_GIVEN
"""Adaptive integrator: the pair slides on ``phidot = 0`` with the equivalent weight ``W_eq``."""


class _Filippov:
    """Closed loop with the branch of ``W`` fixed per pair, and Filippov sliding.

    The sliding motion is on ``phidot_k = 0`` for pairs in ``MODE_SLIDE``.  Sliding:
    ``phidd_k`` is affine in ``W_k``; the equivalent weight (see ``docs/math.md``,
    Integration)

    .. math::

        W_eq = δ (a* − a(0)) / (a(δ) − a(0)),      a* = −φ̇_k/τ

    with ``a(W) = phidd_k`` under weight ``W`` and ``a* = -phidot_k / tau`` (a
    stabilised sliding surface) keeps the pair on ``phidot = 0``.  It is a convex
    combination of the two branches while it lies in ``[0, delta]``; leaving that
    interval ends the sliding (an event).
    """

    def __init__(self, plant: _Plant, tau: float) -> None:
        self.plant = plant
        self.cell = plant.cell
        self.tau = tau
        self.modes = np.full(self.cell.n_pairs, MODE_NATURAL, dtype=np.int64)
        self.w_raw = np.zeros(self.cell.n_pairs)

    def pair_accel(self, y: np.ndarray, k: int, w: np.ndarray) -> float:
        """``phidd_k`` at ``y`` with the weights ``w`` for the pairs in MODE_SLIDE."""
        n = self.plant.n
        xd, st_y, _ = self.plant.evaluate(y, self.modes, w_given=w)
        q, qd = y[:n], y[n:2 * n]
        eps = 1e-7 / max(1.0, float(np.linalg.norm(qd)))
        shifted = self.cell.state(q + eps * qd, qd)
        curvature = (shifted.phidot[k] - st_y.phidot[k]) / eps
        return float(curvature + st_y.grad[k] @ xd[n:2 * n])

    def weights(self, y: np.ndarray) -> np.ndarray:
        """Equivalent weights of the sliding pairs at ``y`` (others 0)."""
        w = np.zeros(self.cell.n_pairs)
        n = self.plant.n
        sliding = np.nonzero(self.modes == MODE_SLIDE)[0]
        if sliding.size:
            st = self.cell.state(y[:n], y[n:2 * n])
            for k in sliding:
                w[k] = 0.0
                a0 = self.pair_accel(y, int(k), w)
                w[k] = self.cell.delta[k]
                ad = self.pair_accel(y, int(k), w)
                target = -st.phidot[k] / self.tau
                raw = self.cell.delta[k] * (target - a0) / (ad - a0) if ad != a0 else 0.0
                self.w_raw[k] = raw
                w[k] = min(max(raw, 0.0), self.cell.delta[k])
        return w

    def rhs(self, y: np.ndarray) -> np.ndarray:
        if not np.any(self.modes == MODE_SLIDE):
            return self.plant.derivative(y, self.modes)
        return self.plant.evaluate(y, self.modes, w_given=self.weights(y))[0]

    def full(self, y: np.ndarray, step_times: list[float] | None = None
             ) -> tuple[np.ndarray, State, ControlOutput]:
        """Evaluation with diagnostics, for logging (sliding weights included)."""
        return self.plant.evaluate(y, self.modes, w_given=self.weights(y),
                                   step_times=step_times)

    def classify(self, y: np.ndarray, k: int) -> int:
        """Filippov classification at ``phidot_k = 0``: cross to a branch, or slide."""
        saved = self.modes[k]
        self.modes[k] = MODE_SLIDE
        w = self.weights(y)  # weights of other sliding pairs, this one overwritten below
        w[k] = 0.0
        a0 = self.pair_accel(y, k, w)
        w[k] = self.cell.delta[k]
        ad = self.pair_accel(y, k, w)
        self.modes[k] = saved
        if a0 > 0.0:
            return MODE_RECEDE
        if ad < 0.0:
            return MODE_APPROACH
        return MODE_SLIDE


@functools.cache
def _compiled_filippov_class() -> type:
    """``_Filippov`` with :class:`~coavoid.sim.adaptive_compiled.CompiledFilippov`."""
    from coavoid.sim.adaptive_compiled import CompiledFilippov  # here: only this path

    class CompiledFil(CompiledFilippov, _Filippov):
        """``_Filippov`` with the compiled right-hand side and weights."""

    return CompiledFil


def _run_adaptive(plant: _Plant, x: np.ndarray, dt: float, duration: float, log: RunLog,
                  step_times: list[float], start: float, wall_limit: float, rtol: float,
                  atol: float, max_switch_events: int, compiled_rhs: bool = False
                  ) -> tuple[str, str, list[tuple[float, str]]]:
    """Event-driven integration with a stiff method (Radau) between events.

    With ``compiled_rhs`` (``engine`` other than ``"reference"``), where it applies
    (:func:`coavoid.sim.adaptive_compiled.applies`), the right-hand side and the sliding
    weights are evaluated by one compiled call each (vectorised for Radau's Jacobian):
    the same arithmetic as the reference's Python evaluation.

    Within a segment the branch of ``W`` of every pair inside its detection radius is
    fixed, so the right-hand side is smooth.  A segment ends at ``phi_k = r_k``
    (collision, the run stops), ``phi_k = R_k`` (zone entry or exit), ``phidot_k = 0``
    (switch: Filippov classification into approach, recede or sliding) or, for a sliding
    pair, when its equivalent weight leaves ``[0, delta]``.
    """
    from scipy.integrate import solve_ivp  # here, not at import: only this integrator uses it

    cell = plant.cell
    n = plant.n
    cooperative = plant.ctrl.kind == "cooperative"
    fil = _Filippov(plant, tau=dt)
    vectorized = False
    if compiled_rhs:
        from coavoid.sim import adaptive_compiled  # here: it imports this module

        if adaptive_compiled.applies(cell, plant.ctrl):
            fil = _compiled_filippov_class()(plant, tau=dt)
            fil.setup()
            vectorized = True
    events: list[tuple[float, str]] = []
    grid = np.arange(0.0, duration + 0.5 * dt, dt)
    next_log = 0
    t = 0.0
    n_switch = 0
    pending: dict[int, int] = {}
    memo: dict[str, Any] = {"y": None, "st": None}

    def state_at(y: np.ndarray) -> State:
        """The State at ``y``; every event function asks at the same points, so keep one."""
        if memo["y"] is not None and np.array_equal(memo["y"], y):
            return memo["st"]
        st = cell.state(y[:n], y[n:2 * n])
        memo["y"] = y.copy()
        memo["st"] = st
        return st

    st_start = cell.state(x[:n], x[n:2 * n])
    inside = st_start.phi < cell.R  # zone membership, updated by the zone events
    v_ref = -np.inf  # V(0) at the first sample, raised after each goal switch
    rebase = True

    while t < duration - 1e-12:
        if time.perf_counter() - start > wall_limit:
            if next_log == 0:  # keep the initial sample: a run's log is never empty
                _, st0, out0 = fil.full(x)
                log.add(t, st0, out0)
            return "timeout", f"wall-time limit of {wall_limit:g} s reached at t = {t:.3f} s", \
                events
        if getattr(plant.ctrl, "detour_step", 0.0) > 0.0:
            _, st_s, out_s = fil.full(x)
            z_new, labels = plant.ctrl.supervise(t, st_s, out_s, x[2 * n:])
            if labels or supervisor_changed(x[2 * n:], z_new):
                x = x.copy()
                x[2 * n:] = z_new
                events.extend((t, lab) for lab in labels)
                rebase = rebase or bool(labels)
        st0 = cell.state(x[:n], x[n:2 * n])
        fil.modes[:] = MODE_NATURAL
        if cooperative:
            for k in range(cell.n_pairs):
                if inside[k]:
                    fil.modes[k] = pending.get(k, MODE_APPROACH if st0.phidot[k] <= 0
                                               else MODE_RECEDE)
        pending.clear()
        ev_funcs: list = []
        ev_kinds: list[tuple[str, int]] = []

        def add(kind: str, k: int, fun, direction: float,  # noqa: ANN001
                funcs: list = ev_funcs, kinds: list = ev_kinds) -> None:
            fun.terminal = True
            fun.direction = direction
            funcs.append(fun)
            kinds.append((kind, k))

        for k in range(cell.n_pairs):
            add("collision", k, lambda _t, y, k=k: state_at(y).phi[k] - cell.r[k], -1)
            if cooperative:
                add("zone", k, lambda _t, y, k=k: state_at(y).phi[k] - cell.R[k],
                    1 if inside[k] else -1)
            mode = fil.modes[k]
            if mode == MODE_APPROACH:
                add("switch", k, lambda _t, y, k=k: state_at(y).phidot[k], 1)
            elif mode == MODE_RECEDE:
                add("switch", k, lambda _t, y, k=k: state_at(y).phidot[k], -1)
            elif mode == MODE_SLIDE:
                def low(_t, y, k=k):  # noqa: ANN001
                    fil.weights(y)
                    return fil.w_raw[k]

                def high(_t, y, k=k):  # noqa: ANN001
                    fil.weights(y)
                    return cell.delta[k] - fil.w_raw[k]
                add("slide-exit-low", k, low, -1)
                add("slide-exit-high", k, high, -1)

        with np.errstate(all="ignore"):
            t_stop = duration if plant.ctrl.detour_step <= 0.0 else min(duration, t + 0.05)
            sol = solve_ivp(lambda _t, y: fil.rhs(y), (t, t_stop), x, method="Radau",
                            rtol=rtol, atol=atol, events=ev_funcs or None, dense_output=True,
                            max_step=max(50 * dt, 1e-3), vectorized=vectorized)
        t_seg_end = float(sol.t[-1])
        if vectorized:  # the segment's samples in one compiled call (the same numbers)
            stop = next_log
            while stop < grid.shape[0] and grid[stop] <= t_seg_end + 1e-12:
                stop += 1
            if stop > next_log:
                ended, v_ref, rebase = _log_segment(fil, sol, grid[next_log:stop], t, x, log,
                                                    step_times, v_ref, rebase)
                if ended is not None:
                    events.append((ended[2], ended[0]))
                    return ended[0], f"{ended[1]} at t = {ended[2]:.4f} s", events
                next_log = stop
        while next_log < grid.shape[0] and grid[next_log] <= t_seg_end + 1e-12:
            tg = float(grid[next_log])
            y = sol.sol(tg) if tg > t else x
            _, st, out = fil.full(y, step_times)
            log.add(tg, st, out)
            if rebase:
                v_ref = max(v_ref, float(out.V))
                rebase = False
            bad = check_step(st, out, cell, v_ref)
            if bad is not None:
                events.append((tg, bad[0]))
                return bad[0], f"{bad[1]} at t = {tg:.4f} s", events
            next_log += 1
        if sol.status == -1:
            return "diverged", f"integration failed at t = {t_seg_end:.4f} s: {sol.message}", \
                events
        x_new = sol.y[:, -1]
        if not np.all(np.isfinite(x_new)):
            return "diverged", f"non-finite state at t = {t_seg_end:.4f} s", events
        if sol.status == 1:
            for i, te_arr in enumerate(sol.t_events):
                if not te_arr.size:
                    continue
                kind, k = ev_kinds[i]
                te = float(te_arr[0])
                ye = sol.y_events[i][0]
                if kind == "collision":
                    _, st, out = fil.full(ye, step_times)
                    log.add(te, st, out)
                    events.append((te, "collision"))
                    return "collision", (f"pair {cell.pair_names()[k]} reached phi = r = "
                                         f"{cell.r[k]:g} m at t = {te:.6f} s (event)"), events
                if kind == "switch":
                    n_switch += 1
                    pending[k] = fil.classify(ye, k)
                    events.append((te, f"switch:{k}:"
                                   f"{ {0: 'recede', 1: 'approach', 2: 'slide'}[pending[k]] }"))
                elif kind == "slide-exit-low":
                    pending[k] = MODE_RECEDE
                    events.append((te, f"slide-exit:{k}:recede"))
                elif kind == "slide-exit-high":
                    pending[k] = MODE_APPROACH
                    events.append((te, f"slide-exit:{k}:approach"))
                else:
                    inside[k] = not inside[k]
                    events.append((te, f"zone:{k}:{'enter' if inside[k] else 'leave'}"))
            if n_switch > max_switch_events:
                return "timeout", (f"more than {max_switch_events} switch events by "
                                   f"t = {t_seg_end:.4f} s"), events
        x = x_new
        t = t_seg_end
    return "ok", "finished", events


def _log_segment(fil: Any, sol: Any, ts: np.ndarray, t: float, x: np.ndarray, log: RunLog,
                 step_times: list[float], v_ref: float, rebase: bool
                 ) -> tuple[tuple[str, str, float] | None, float, bool]:
    """Log a segment's samples ``ts`` as the reference's loop does, in one compiled call.

    The states are the dense output's at each sample (``x`` at ``t`` itself); the fields
    are :func:`~coavoid.sim.adaptive_compiled.log_batch`'s.  The first sample's controller
    evaluation is also timed through Python (``step_times``); a sample that may fail
    :func:`check_step` is checked by it, and the log stops there.

    Returns:
        ``((status, message, time) or None, v_ref, rebase)``.
    """
    from coavoid.sim import adaptive_compiled

    Y = np.empty((x.shape[0], ts.shape[0]))
    for j, tg in enumerate(ts):
        Y[:, j] = sol.sol(float(tg)) if tg > t else x
    fields = adaptive_compiled.log_batch(fil, Y)
    n_rhs = fil.plant.n_rhs
    fil.full(Y[:, 0], step_times)  # the wall time of one evaluation, as the reference times it
    fil.plant.n_rhs = n_rhs
    if rebase:
        v_ref = max(v_ref, float(fields["V"][0]))
        rebase = False
    for i in adaptive_compiled.first_bad(fields, fil.cell.r, v_ref):
        _, st, out = fil.full(Y[:, i])
        failed = check_step(st, out, fil.cell, v_ref)
        fil.plant.n_rhs = n_rhs  # the samples are counted once, by log_batch
        if failed is not None:
            log.extend(ts[:i + 1], {k: v[:i + 1] for k, v in fields.items()})
            return (failed[0], failed[1], float(ts[i])), v_ref, rebase
    log.extend(ts, fields)
    return None, v_ref, rebase
