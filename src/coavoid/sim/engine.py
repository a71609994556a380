"""The compiled simulation engine: the reference's RK4 run, with its log, in one compiled loop.

What it runs.  The reference simulator's fixed-step RK4 path
(:func:`coavoid.sim.simulate.simulate`, ``integrator = "rk4"``, ``control_period = 0``)
for cells of compiled chains (every arm with a compiled kernel: planar arms, plain
revolute URDF chains) whose pairs are capsule or end-effector pairs (no convex meshes),
under :class:`~coavoid.control.cooperative.controller.CooperativeController` (kinds
cooperative, none, distance-only, apf; both deadlock detectors; the perturbation; the
detour supervisor in both modes).  :func:`refusal` says why a run is out of scope;
:func:`~coavoid.sim.simulate.simulate` then uses the reference (``engine = "auto"``) or
refuses (``engine = "compiled"``).

How.  A compiled loop (one of :data:`CORES`) runs the reference's RK4 (the same stages
and the same elementwise update) and logs every sample into preallocated arrays (the
fields of :class:`~coavoid.sim.simulate.RunLog`).  The loops share one source
(:func:`_make_core`) and differ only in the closed loop they evaluate, so that a run
compiles only its own kernel set (``kernels`` of :func:`simulate_compiled`):

* ``"fast"`` (the default): fused, allocation-free closed loops of
  :mod:`coavoid.sim.fused` on workspaces allocated once per run -- batch's planar kernel
  ``_closed_loop`` on planar end-effector cells (``cell.fast``), and
  :func:`~coavoid.sim.fused.chain_closed_loop` on cells of compiled chains (the State
  written in place, pair rows only where the law reads them, the law
  :func:`~coavoid.control.cooperative.law.law_into` with plain sums, a plain LU per arm
  block).  The operations are the reference's but for the order of the sums and the
  solve, so the run is the reference's to rounding as far as the closed loop keeps
  rounding small: ``tests/sim/test_engine.py`` asserts the same statuses, messages and
  events, metrics (:func:`~coavoid.sim.metrics.compute_metrics`) equal to 1e-9 relative
  and logs within 1e-8 of each field's scale on runs without a symmetric saddle
  (measured on its paper, two-Panda, three-arm and four-arm cases: within 1.1e-13);
* ``"reference"``: the reference's own compiled kernels in its order
  (:func:`~coavoid.model.cell_kernels.planar_cell_state` or
  :func:`~coavoid.model.cell_kernels.chain_cell_state`, ``law_into`` with BLAS dot
  products, :func:`~coavoid.sim.steps.block_solve`): the reference's trajectory bit for
  bit (the BLAS dot products may sum in another order on other memory alignments).

The loop returns to Python only where Python code has to decide, and resumes where it
stopped:

* the run's first crossing of ``r`` between two samples: the pairs that
  :func:`~coavoid.sim.steps.suspect_pairs` picks are located in the loop
  (:func:`~coavoid.sim.locate.between`, the reference's
  :func:`~coavoid.sim.steps.between_samples` compiled, which updates the located
  minima); Python builds the message;
* a sample that ends the run (some ``phi <= r``, V beyond the divergence bound, a
  non-finite state or torque): Python builds its message with the reference's
  :func:`~coavoid.sim.steps.check_step` (with ``stop_on_collision = False`` the first
  collision is recorded and the run goes on; later samples with some ``phi <= r``, for
  which ``check_step`` says only "collision", do not return);
* a sample where the detour supervisor may act
  (:func:`~coavoid.control.cooperative.trigger.supervisor_may_act`): Python runs
  :meth:`~coavoid.control.cooperative.controller.CooperativeController.supervise` as the
  reference does (labels: new ``z``, events, V rebased, first stage re-evaluated);
* every :data:`CHUNK` samples, for the wall-time limit.

What differs from the reference.  ``step_times_us`` (the wall time of one controller
evaluation, ``CooperativeController.__call__`` from Python, as the reference times it at
every sample) is measured only every :data:`CHUNK` samples, at the last sample and at
the first return to Python (at least one sample), each time on a second call at the same
sample (the first warms Python's caches after the compiled loop, as the reference's
previous sample does); the wall-time limit is checked every :data:`CHUNK` samples (and at
every return to Python) instead of every sample.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np
from numba import njit

from coavoid.control.base import Controller, supervisor_changed
from coavoid.control.cooperative.controller import CooperativeController
from coavoid.control.cooperative.law import BRANCH_NATURAL, LawState, law_blas, law_work
from coavoid.control.cooperative.trigger import MODE_OFF, supervisor_may_act
from coavoid.control.registry import has_certificate
from coavoid.errors import InputError
from coavoid.model.cell import Cell
from coavoid.model.cell_kernels import chain_cell_state, planar_cell_state
from coavoid.sim.fused import _closed_loop, _pack, _workspace, chain_closed_loop, chain_loop_work
from coavoid.sim.limits import joint_limit_status
from coavoid.sim.liveness import stalled_status
from coavoid.sim.locate import (
    PHI_CHAIN,
    PHI_PLANAR,
    any_suspect,
    between,
)
from coavoid.sim.result import DEFAULT_RTOL, SimulationResult
from coavoid.sim.steps import (
    DIVERGENCE_FACTOR,
    between_message,
    block_solve,
    certified,
    check_step,
)

ENGINES = ("auto", "compiled", "reference")
"""The values of ``engine`` of :func:`~coavoid.sim.simulate.simulate`."""

CHUNK = 2000
"""Samples between two returns of the compiled loop to Python (the wall-time check)."""

GEOMETRY_PLANAR = 0
"""The State kernel: :func:`~coavoid.model.cell_kernels.planar_cell_state` (``cell.fast``)."""
GEOMETRY_CHAIN = 1
"""The State kernel: :func:`~coavoid.model.cell_kernels.chain_cell_state`."""

KERNELS = ("fast", "reference")
"""The values of ``kernels`` of :func:`simulate_compiled` (see the module docstring)."""
K_FAST = 0
K_REFERENCE = 1

# where the compiled loop starts or resumes at sample i
R_SAMPLE = 0  # evaluate and log sample i
R_CHECKS = 1  # sample i logged and looked at between samples: its checks
R_POST = 2  # sample i checked: the last sample?, the supervisor trigger, the chunk
R_STEP = 3  # the RK4 step from sample i (its first stage in k1)
R_RESTAGE = 4  # re-evaluate the first stage at x (z changed), then the step
R_K2 = 5  # (inside the loop) the second stage at xs, then the third, the fourth
R_K3 = 6
R_K4 = 7

# why it returned
C_DONE = 0  # the last sample is checked
C_BETWEEN = 1  # suspects between samples i-1 and i
C_BAD = 2  # sample i fails a check
C_SUPERVISE = 3  # the supervisor may act at sample i
C_PAUSE = 4  # CHUNK samples done (sample i checked)
C_STEP_NAN = 5  # non-finite state after the step from sample i

# slots of the compiled loop's scalars (``scal``)
S_V_REF = 0  # the divergence reference V
S_REBASE = 1  # 1: raise S_V_REF to the next sample's V (after a goal switch)
S_N_RHS = 2  # closed-loop evaluations so far
S_HIT = 3  # 1: the run's first collision is recorded (at a sample or between samples)
S_GO_ON = 4  # 1: stop_on_collision is False (later collisions are not returned)
S_HIT_T = 5  # the time of a crossing of r between samples (C_BETWEEN) [s]
S_HIT_PAIR = 6  # its pair
N_SCAL = 7

# the log arrays, in the order of RunLog's fields
LOG_FIELDS = ("t", "q", "qd", "u", "u_o", "u_a", "u_eps", "phi", "phidot", "W", "V", "Vdot",
              "eps_amp")


@njit(cache=True, nogil=True)
def _evaluate_reference(x, xd, law, q, qd, M, h, G, phi, grad, phidot, tangent, lw, ls,
                        no_d, natural, no_w):  # pragma: no cover - compiled
    """The reference's ``_Plant.evaluate`` at ``x`` from its State: ``xdot`` into ``xd``.

    ``q`` and ``qd`` are copies of ``x``'s, the State from the reference's kernels
    (allocating) at them; the law is
    :func:`~coavoid.control.cooperative.law.law_blas` (BLAS dot products) into ``lw``;
    ``phi``, ``phidot`` and ``tangent`` are copied into ``ls``.  Returns ``(V, Vdot)``.
    """
    offsets = law.offsets
    n = offsets[-1]
    z = x[2 * n:].copy()
    V, Vdot = law_blas(law, LawState(q, qd, M, phi, grad, phidot, tangent), z, no_d, natural,
                       no_w, lw)
    qdd = block_solve(M, lw.u + G - h - G, offsets)  # u* = u + G; M qdd = u* - h - G
    xd[:n] = qd
    xd[n:2 * n] = qdd
    xd[2 * n:] = lw.zdot
    ls.phi[:] = phi
    ls.phidot[:] = phidot
    ls.tangent[:] = tangent
    return V, Vdot


def _make_core(kmode: int, geometry: int) -> Any:
    """Build the engine's compiled loop for one kernel set and geometry (see :data:`CORES`).

    ``kmode`` and ``geometry`` become the closure's constants: numba prunes the branches
    they rule out, so a loop compiles only its own closed-loop kernel (one loop for every
    kernel compiled all of them, several minutes of CPU, on any first run).  Each loop has
    its own ``__qualname__`` and so its own cache file.
    """
    planar = int(geometry == GEOMETRY_PLANAR)
    planar_fast = int(kmode == K_FAST and planar)
    chain_fast = int(kmode == K_FAST and not planar)

    def core(x, i, resume, n_steps, dt, law, trig, pargs, cargs, cull, r, fp, fw, cw, log,
             k1, spd_prev, scal, chunk, located, phi_kind):  # pragma: no cover - compiled
        """Run the reference's RK4 loop from sample ``i`` (entry ``resume``, ``R_*``).

        ``x`` (the ODE state at sample ``i``) and ``k1`` (its first stage) are updated
        in place, the log (a tuple of the :data:`LOG_FIELDS` arrays) row by row;
        ``spd_prev`` holds the pair speeds of the last sample, ``scal[0]`` the divergence
        reference V and ``scal[1]`` the rebase flag (1: raise it to the next sample's
        V), ``scal[2]`` the closed-loop evaluations so far, the other ``S_*`` slots the
        first collision; the pairs located between samples update ``located`` (``(P,
        2)``, as the reference's ``between_samples``).  ``fp``, ``fw``, ``cw``: the
        kernels' workspaces (see :func:`simulate_compiled`); ``phi_kind``: the pair
        distance between samples (``PHI_*``, an argument: as a constant it would compile
        :func:`~coavoid.sim.locate.between` once more).  Returns ``(code, i)``: why it
        stopped (``C_*``) and at which sample.
        """
        n = law.offsets[-1]
        nx = x.shape[0]
        n_pairs = r.shape[0]
        if planar_fast == 1:
            lw = fw[8]
            ls = fw[1]
        elif chain_fast == 1:
            lw = cw[2]
            ls = cw[1]
        else:  # the reference's kernels, with the law's fixed inputs
            no_d = np.zeros(n)
            natural = np.full(n_pairs, BRANCH_NATURAL, dtype=np.int64)
            no_w = np.zeros(n_pairs)
            lw = law_work(law.offsets, n_pairs, nx - 2 * n)
            ls = LawState(np.zeros(n), np.zeros(n), np.zeros((n, n)), np.zeros(n_pairs),
                          np.zeros((n_pairs, n)), np.zeros(n_pairs), np.zeros((n_pairs, n)))
        t_log, q_log, qd_log, u_log, uo_log, ua_log, ue_log, phi_log, phidot_log, w_log, \
            v_log, vdot_log, amp_log = log
        # the outputs read at every sample, bound once (a field read in a loop costs a
        # reference-count increment and decrement per read)
        l_u, l_uo, l_ua, l_ue, l_w, l_amp = lw.u, lw.u_o, lw.u_a, lw.u_eps, lw.W, lw.eps_amp
        l_phi, l_phidot, l_tan = ls.phi, ls.phidot, ls.tangent
        spd = np.zeros(n_pairs)
        xs = np.zeros(nx)
        kk = np.zeros((4, nx))  # the stages k1 (a copy of the caller's k1) to k4
        kk[0] = k1
        # the workspaces' arrays, bound once: a call passes only its own kernel's arrays
        # (a loop reads only its own kernel's workspace: the others may be empty tuples)
        if planar_fast == 1:
            jp, ap = fp
            f_wj, f_ls, f_pts, f_wa, f_eeJ, f_y, f_sq, f_dM, f_lw, f_fixed = fw
        if chain_fast == 1:
            c_ws, c_ls, c_lw, c_fixed, c_lus = cw
            l_tsp = c_ws[2][7]  # the fused chain State's tangential speeds
        mode = resume
        done = 0
        half = 0.5 * dt
        sixth = dt / 6.0
        V = 0.0
        Vdot = 0.0
        while True:
            t = i * dt
            if mode == R_SAMPLE or mode == R_RESTAGE or mode >= R_K2:
                # --- the one evaluation site: the first stage at x, or stage 2-4 at xs
                stage = mode - R_K2 + 1 if mode >= R_K2 else 0
                src = xs if mode >= R_K2 else x
                dst = kk[stage]
                if planar_fast == 1:
                    V, Vdot = _closed_loop(src, dst, law, jp, ap, f_wj, f_ls, f_pts, f_wa,
                                           f_eeJ, f_y, f_sq, f_dM, f_lw, f_fixed)
                elif chain_fast == 1:
                    V, Vdot = chain_closed_loop(src, dst, law, cargs, cull, c_ws, c_ls, c_lw,
                                                c_fixed, c_lus)
                else:
                    q, qd = src[:n].copy(), src[n:2 * n].copy()
                    if planar == 1:
                        st = planar_cell_state(q, qd, pargs[0], pargs[1], pargs[2], pargs[3],
                                               pargs[4], pargs[5], pargs[6], pargs[7])
                    else:
                        st = chain_cell_state(q, qd, cargs[0], cargs[1], cargs[2], cargs[3],
                                              cargs[4], cargs[5], cargs[6], cargs[7],
                                              cargs[8], cargs[9], cargs[10], cull, False)
                    V, Vdot = _evaluate_reference(src, dst, law, q, qd, st[0], st[1], st[2],
                                                  st[3], st[4], st[5], st[6], lw, ls, no_d,
                                                  natural, no_w)
                scal[2] += 1.0
                if mode == R_K2 or mode == R_K3:  # as the reference's _Plant.rk4_advance: the
                    c = half if mode == R_K2 else dt  # same elementwise expressions
                    for j in range(nx):
                        xs[j] = x[j] + c * kk[stage, j]
                    mode += 1
                    continue
                if mode == R_K4:
                    for j in range(nx):
                        x[j] = x[j] + sixth * (kk[0, j] + 2.0 * kk[1, j] + 2.0 * kk[2, j]
                                               + kk[3, j])
                    for j in range(nx):
                        if not np.isfinite(x[j]):
                            k1[:] = kk[0]
                            return C_STEP_NAN, i
                    i += 1
                    mode = R_SAMPLE
                    continue
                k1[:] = kk[0]
            if mode == R_RESTAGE:
                mode = R_STEP
            if mode == R_SAMPLE:
                t_log[i] = t
                for j in range(n):
                    q_log[i, j] = x[j]
                    qd_log[i, j] = x[n + j]
                    u_log[i, j] = l_u[j]
                    uo_log[i, j] = l_uo[j]
                    ua_log[i, j] = l_ua[j]
                    ue_log[i, j] = l_ue[j]
                for k in range(n_pairs):
                    phi_log[i, k] = l_phi[k]
                    phidot_log[i, k] = l_phidot[k]
                    w_log[i, k] = l_w[k]
                for a in range(amp_log.shape[1]):
                    amp_log[i, a] = l_amp[a]
                v_log[i] = V
                vdot_log[i] = Vdot
                if i == 0:
                    scal[0] = V
                elif scal[1] != 0.0:  # right after a goal switch: max(v0, V) as Python's max
                    if V > scal[0]:
                        scal[0] = V
                    scal[1] = 0.0
                mode = R_CHECKS
                if n_pairs:
                    for k in range(n_pairs):
                        acc = 0.0  # the tangential speed tangent_k . qd
                        if chain_fast == 1:
                            acc = l_tsp[k]
                        else:
                            for j in range(n):
                                acc += l_tan[k, j] * x[n + j]
                        spd[k] = np.hypot(l_phidot[k], acc)
                    if i > 0 and any_suspect(phi_log[i - 1], spd_prev, phi_log[i], spd, r, dt):
                        # between samples, as the reference's between_samples
                        t_hit, k_hit = between(phi_kind, pargs, cargs, phi_log[i - 1], spd_prev,
                                               phi_log[i], spd, r, q_log[i - 1], qd_log[i - 1],
                                               q_log[i], qd_log[i], dt, t - dt, located)
                        if k_hit >= 0 and scal[S_HIT] == 0.0:  # the run's first hit
                            scal[S_HIT] = 1.0
                            scal[S_HIT_T] = t_hit
                            scal[S_HIT_PAIR] = k_hit
                            spd_prev[:] = spd
                            return C_BETWEEN, i
                    spd_prev[:] = spd
            if mode == R_CHECKS:
                bad = False
                for k in range(n_pairs):
                    if phi_log[i, k] <= r[k]:
                        bad = True
                if bad and scal[S_HIT] != 0.0 and scal[S_GO_ON] != 0.0:
                    mode = R_POST  # a collision after the first hit: check_step says only that
                v0 = scal[0]
                if np.isfinite(v0) and v_log[i] > DIVERGENCE_FACTOR * (v0 + 1.0):
                    bad = True
                for j in range(n):
                    if not (np.isfinite(x[j]) and np.isfinite(x[n + j])
                            and np.isfinite(u_log[i, j])):
                        bad = True
                if mode == R_CHECKS and bad:
                    return C_BAD, i
                mode = R_POST
            if mode == R_POST:
                if i == n_steps:
                    return C_DONE, i
                done += 1
                if trig.mode != MODE_OFF and supervisor_may_act(trig, t, x[:n], phi_log[i],
                                                                x[2 * n:]):
                    return C_SUPERVISE, i
                if done >= chunk:
                    return C_PAUSE, i
                mode = R_STEP
            if mode == R_STEP:  # stages 2 to 4 (the loop's head) and the update
                for j in range(nx):
                    xs[j] = x[j] + half * kk[0, j]
                mode = R_K2

    core.__qualname__ = core.__name__ = (f"_core_{'planar' if planar else 'chain'}_"
                                         f"{KERNELS[kmode]}")
    return njit(cache=True, nogil=True)(core)


CORES = {(kmode, geometry): _make_core(kmode, geometry)
         for kmode in (K_FAST, K_REFERENCE) for geometry in (GEOMETRY_PLANAR, GEOMETRY_CHAIN)}
"""The compiled loops, by ``(kernels, geometry)`` (``K_*``, ``GEOMETRY_*``)."""
_core_planar_fast = CORES[K_FAST, GEOMETRY_PLANAR]  # module names: the cache check reads them
_core_chain_fast = CORES[K_FAST, GEOMETRY_CHAIN]
_core_planar_reference = CORES[K_REFERENCE, GEOMETRY_PLANAR]
_core_chain_reference = CORES[K_REFERENCE, GEOMETRY_CHAIN]


# --- Python ----------------------------------------------------------------------------


def _geometry(cell: Cell) -> int | str:
    """The State kernel of ``cell`` (``GEOMETRY_*``), or why it has none."""
    if cell.fast:
        return GEOMETRY_PLANAR
    chain = getattr(cell, "_chain", None)
    if chain is None:
        return ("some arm has no compiled kernel (the compiled engine needs planar arms "
                "or plain revolute URDF chains)")
    if getattr(cell, "_mesh_k", np.zeros(0)).size:
        return "the cell has convex-mesh pairs (the compiled engine runs capsule pairs only)"
    return GEOMETRY_CHAIN


def refusal(cell: Cell, controller: Any, integrator: str = "rk4",
            control_period: float = 0.0) -> str | None:
    """Return why the compiled engine cannot run this setup, or ``None`` when it can.

    Args:
        cell: The cell.
        controller: Its controller.
        integrator: The integrator asked for.
        control_period: The zero-order-hold period asked for [s].

    Returns:
        A one-line reason, or ``None``.
    """
    if integrator != "rk4":
        return f"it integrates with fixed-step RK4 only, not {integrator!r}"
    if control_period:
        return ("it evaluates the law at every RK4 stage (control_period = 0), not every "
                f"{control_period!r} s")
    if not isinstance(controller, CooperativeController) or any(
            getattr(type(controller), name) is not getattr(CooperativeController, name)
            for name in ("__call__", "supervise", "compiled_law", "initial_internal",
                         "trigger_params")):
        return ("it runs the closed-form law (CooperativeController: cooperative, none, "
                f"distance-only, apf) only, not {type(controller).__name__}")
    g = _geometry(cell)
    return g if isinstance(g, str) else None


def simulate_compiled(cell: Cell, controller: Controller, q0: np.ndarray,
                      qd0: np.ndarray, *, duration: float, dt: float,
                      rtol: float = DEFAULT_RTOL, wall_time_limit: float = 600.0,
                      stop_on_collision: bool = True, kernels: str = "fast"
                      ) -> SimulationResult:
    """Run the reference's RK4 simulation in the compiled engine (see the module docstring).

    The inputs are those of :func:`~coavoid.sim.simulate.simulate`, already checked
    (:func:`~coavoid.sim.simulate.check_run`), with ``integrator = "rk4"`` and
    ``control_period = 0``.

    Args:
        cell: The cell (in scope: :func:`refusal` is ``None``).
        controller: Its controller.
        q0: Initial stacked joint angles [rad], ``(n_dof,)``.
        qd0: Initial stacked joint velocities [rad/s], ``(n_dof,)``.
        duration: Simulated time [s].
        dt: RK4 step and log interval [s].
        rtol: Relative tolerance of the certificate check.
        wall_time_limit: Wall time after which the run ends as ``timeout`` [s].
        stop_on_collision: ``False`` keeps integrating after ``phi <= r``.
        kernels: ``"fast"`` (the fused kernels) or ``"reference"`` (the reference's own,
            bit for bit); see the module docstring.

    Returns:
        The run, as :func:`~coavoid.sim.simulate.simulate` returns it (``step_times_us``
            at fewer samples: see the module docstring).

    Raises:
        InputError: If the setup is out of the engine's scope or ``kernels`` unknown.
    """
    if kernels not in KERNELS:
        raise InputError(f"unknown kernels {kernels!r}; valid: {', '.join(KERNELS)}")
    why = refusal(cell, controller)
    if why is not None or not isinstance(controller, CooperativeController):
        raise InputError(f"the compiled engine cannot run this setup: {why}")
    geometry = _geometry(cell)
    assert isinstance(geometry, int)  # (refusal is None)
    n = cell.n_dof
    n_steps = int(round(duration / dt))
    cap = n_steps + 1
    p, a = cell.n_pairs, cell.n_arms
    shapes = {"t": (cap,), "V": (cap,), "Vdot": (cap,), "phi": (cap, p), "phidot": (cap, p),
              "W": (cap, p), "eps_amp": (cap, a)}
    log = tuple(np.zeros(shapes.get(name, (cap, n))) for name in LOG_FIELDS)
    # the other geometry's tables are None: the loop compiles only its own geometry's
    pargs: tuple | None = cell.kernel_args() if geometry == GEOMETRY_PLANAR else None
    cargs: tuple | None = None if geometry == GEOMETRY_PLANAR else cell._chain
    cull = np.ascontiguousarray(cell.R if cell.broad_phase else np.full(p, np.inf), dtype=float)
    r = np.ascontiguousarray(cell.r, dtype=float)
    law = controller.compiled_law()
    trig = controller.trigger_params()
    x = np.concatenate((q0, qd0, controller.initial_internal(qd0, q0=q0)))
    n_int = x.shape[0] - 2 * n
    core = CORES[K_FAST if kernels == "fast" else K_REFERENCE, geometry]
    phi_kind = PHI_PLANAR if geometry == GEOMETRY_PLANAR else PHI_CHAIN
    fp: tuple = ()  # the loop reads only its own kernel's workspace
    fw: tuple = ()
    cw: tuple = ()
    if kernels == "fast" and geometry == GEOMETRY_PLANAR:
        fp, fw = _pack(cell), _workspace(law, n_int)
    elif kernels == "fast":
        assert cargs is not None
        cw = chain_loop_work(law, cargs, n_int)
    k1 = np.zeros(x.shape[0])
    spd_prev = np.zeros(p)
    scal = np.zeros(N_SCAL)
    scal[S_V_REF] = np.nan
    scal[S_GO_ON] = 0.0 if stop_on_collision else 1.0
    located = np.full((p, 2), np.nan)
    events: list[tuple[float, str]] = []
    step_times: list[float] = []
    first_hit: tuple[str, str] | None = None
    status: str | None = None
    message = ""
    i, resume = 0, R_SAMPLE
    last = -1  # the last sample logged
    start = time.perf_counter()

    def state_at(row: int) -> Any:
        return cell.state(log[1][row], log[2][row])

    with np.errstate(all="ignore"):
        while status is None:
            code, i = core(x, i, resume, n_steps, dt, law, trig, pargs, cargs, cull, r, fp,
                           fw, cw, log, k1, spd_prev, scal, CHUNK, located, phi_kind)
            last = i
            t = i * dt
            if code in (C_PAUSE, C_DONE) or not step_times and code != C_STEP_NAN:
                # x is sample i's: time one controller evaluation there
                st_i = state_at(i)
                z_i = x[2 * n:].copy()
                # a warm call first: the reference times each evaluation right after the
                # previous one, while here the compiled loop has just run for up to CHUNK
                # samples (a cold first call read 40 us against 7 us warm on the paper
                # example, and made the comparison's per-step claim read backwards)
                controller(st_i, z_i)
                t0 = time.perf_counter()
                controller(st_i, z_i)
                step_times.append(time.perf_counter() - t0)
            if code == C_BETWEEN:  # the run's first hit, located between samples
                hit = (float(scal[S_HIT_T]), int(scal[S_HIT_PAIR]))
                resume = R_CHECKS
                if first_hit is None:
                    events.append((hit[0], "collision"))
                    first_hit = ("collision", between_message(cell, hit, located))
                    if stop_on_collision:
                        status, message = first_hit
                        break
                    first_hit = (first_hit[0], first_hit[1] + " (run continued)")
                continue
            if code == C_BAD:
                st = state_at(i)
                out = controller(st, x[2 * n:])
                bad = check_step(st, out, cell, float(scal[0]))
                assert bad is not None  # the compiled checks are check_step's
                resume = R_POST
                if bad[0] != "collision" or stop_on_collision:
                    events.append((t, bad[0]))
                    status, message = bad[0], f"{bad[1]} at t = {t:.4f} s"
                    break
                if first_hit is None:
                    events.append((t, bad[0]))
                    first_hit = (bad[0], f"{bad[1]} at t = {t:.4f} s (run continued)")
                    scal[S_HIT] = 1.0  # later collisions need no Python
                continue
            if code == C_STEP_NAN:
                last = i
                events.append(((i + 1) * dt, "diverged"))
                status = "diverged"
                message = (f"non-finite state at t = {(i + 1) * dt:.4f} s "
                           f"(step {dt:g} s too large for this stiff loop?)")
                break
            if code == C_DONE:
                break
            # C_SUPERVISE or C_PAUSE: sample i is checked and not the last
            if time.perf_counter() - start > wall_time_limit:
                status = "timeout"
                message = f"wall-time limit of {wall_time_limit:g} s reached at t = {t:.3f} s"
                break
            resume = R_STEP
            if code == C_SUPERVISE:
                st = state_at(i)
                z = x[2 * n:].copy()
                z_new, labels = controller.supervise(t, st, controller(st, z), z)
                if labels or supervisor_changed(z, z_new):
                    x[2 * n:] = z_new
                    events.extend((t, lab) for lab in labels)
                    if labels:
                        scal[1] = 1.0  # a goal switch moves V by a finite jump
                    resume = R_RESTAGE
    wall = time.perf_counter() - start
    k = last + 1
    arrs = {name: arr[:k] for name, arr in zip(LOG_FIELDS, log, strict=True)}
    if status is None:
        if first_hit is not None:
            status, message = first_hit
        else:
            status, message = "ok", "finished"
            if has_certificate(controller):
                status, message = certified(arrs["t"], arrs["V"], arrs["Vdot"], events, rtol)
    status, message = stalled_status(cell, controller, arrs["t"], arrs["q"], arrs["phi"], status,
                                     message)
    status, message, events = joint_limit_status(cell, arrs["t"], arrs["q"], status, message,
                                                 events)
    return SimulationResult(
        cell=cell, controller=controller, status=status, message=message, integrator="rk4",
        dt=dt, duration=duration, step_times_us=np.asarray(step_times) * 1e6,
        wall_time_s=wall, events=events, n_rhs=int(scal[2]), located_min=located, rtol=rtol,
        simulator="compiled", **arrs)
