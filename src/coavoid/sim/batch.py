"""The compiled simulation core for campaigns: a whole fixed-step RK4 run in one call.

The run is that of a planar end-effector cell under the closed-form law (paper eq. 11,
generalised; see ``docs/math.md``, The law), in one compiled call, with the run's metrics
computed on the fly (no log).

Scope.  Cells with ``cell.fast`` (planar arms, end-effector pairs between different arms)
under :class:`~coavoid.control.cooperative.controller.CooperativeController` of any kind
(cooperative, none,
distance-only, apf) and either deadlock detector with its controller states; fixed-step
RK4 with the law evaluated at every stage (``control_period = 0``).  Detours (a Python
supervisor between steps), the adaptive integrator, held torques and every other cell or
controller are refused with an :class:`~coavoid.errors.InputError`: run those with
:func:`~coavoid.sim.simulate.simulate`.

Algorithm.  The reference simulator's RK4 path (``_run_rk4``): a sample at every
``t_i = i dt`` where the closed loop is evaluated (the first RK4 stage), the reference's
checks in its order (``V > 10 (V(0) + 1)``: diverged; some ``phi <= r``: collision;
non-finite q, qd or u: diverged), then stages 2 to 4 and the update (non-finite:
diverged), with ``f`` the closed loop of ``docs/math.md`` (Plant, The law) on
``x = [q, qd, z]``:

.. math::

    k1 = f(x),  k2 = f(x + dt/2 k1),  k3 = f(x + dt/2 k2),  k4 = f(x + dt k3)
    x ← x + dt/6 (k1 + 2 k2 + 2 k3 + k4)

  There is no wall-time limit
(a run is a fixed number of steps), so the status ``timeout`` never occurs.

Between samples, as the reference (:func:`~coavoid.sim.simulate.between_samples`): the
pairs that :func:`~coavoid.sim.simulate.suspect_pairs` picks are evaluated on the step's
cubic Hermite interpolant (:func:`coavoid.sim.locate.locate`, the reference's
``locate_between`` compiled); a
crossing of ``r`` ends the run as ``collision`` at the located time (before the checks of
the sample that follows it), and the located minima enter ``min_distance``.  A run that
finished is ``uncertified`` when its V rose beyond the tolerance
(:func:`coavoid.sim.metrics.certificate_check`, one segment: no goal switches here; its
``rtol`` the scenario's), and an ``ok`` one ``stalled`` when its arms stopped short of
their goals (:mod:`coavoid.sim.liveness`: the progress records go sample by sample with
:func:`~coavoid.sim.liveness.progress_record`, the reference's own step, and the pairs'
``phi`` of the last sample is kept for the stall's pair).

Kernels.  ``kernels="fast"`` (the default) evaluates the closed loop in
:func:`_closed_loop`: one compiled function without allocation that computes the planar
State (``cell_kernels.planar_cell_state``: the dynamics of :mod:`coavoid.model.arms.planar`, the
end-effector kinematics and the point pairs of :mod:`coavoid.model.geometry.points`), the law
(:func:`~coavoid.control.cooperative.controller.control_law`, natural branch of ``W``, no
disturbance; its scalar terms are the functions of :mod:`coavoid.control.cooperative.terms`) and the
block solve, step by step as those do.  It is written out in one function because numba
pays for every array that crosses a call boundary (reference counting), which made a
composition of the per-term kernels several times slower.  Small products are plain loops
instead of BLAS calls and the block solve a plain LU instead of LAPACK, so the
trajectories differ from the reference in the last bits, and the metrics by what the
closed loop makes of that (``docs/batch.md`` gives the measured agreement).
``kernels="reference"`` runs the reference simulator's own compiled kernels
(``planar_cell_state``, ``control_law``, ``block_solve``, ``_rk4_advance``) in the
compiled loop: the trajectory is then the reference's, bit for bit, several times slower
than ``fast``.

Metrics.  :func:`run_compiled` returns the keys of :func:`coavoid.sim.metrics.compute_metrics`
with the same definitions, accumulated sample by sample (sums with Neumaier's compensated
summation where the reference uses numpy's pairwise sums, so they agree to rounding).
``step_time_us`` (the reference's median wall time of one controller evaluation) is not
measured here and is ``None``; ``time_per_step_us`` is the compiled core's wall time per
RK4 step (four closed-loop evaluations, the checks and the metrics), a different quantity.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np
from numba import njit

from coavoid.control.cooperative.controller import CooperativeController
from coavoid.control.cooperative.law import (
    PAIR_R,
    LawState,
    control_law,
)
from coavoid.errors import InputError
from coavoid.model.arms.planar import point_kinematics
from coavoid.model.cell import Cell
from coavoid.model.cell_kernels import planar_cell_state
from coavoid.model.planar_state_into import WA_EEX, WA_EEY
from coavoid.sim.fused import WJ_G
from coavoid.sim.fused import (  # the fused planar kernel (re-exported for the tests)
    _closed_loop as _closed_loop,
)
from coavoid.sim.fused import _closed_loop_once as _closed_loop_once
from coavoid.sim.fused import _pack as _pack
from coavoid.sim.fused import _workspace as _workspace
from coavoid.sim.limits import (
    JOINT_LIMIT_TOL,
    joint_limit_outcome,
)
from coavoid.sim.liveness import find_stall, progress_record, stall_metrics, stall_outcome
from coavoid.sim.locate import PHI_PLANAR, PHI_PLANAR_SUMS, locate
from coavoid.sim.metrics import certificate_metrics, final_drift
from coavoid.sim.result import DEFAULT_RTOL, FINISHED
from coavoid.sim.simulate import (
    DIVERGENCE_FACTOR,
    _rk4_advance,
    block_solve,
    check_run,
    uncertified_message,
)
from coavoid.sim.steps import is_suspect

KERNELS = ("fast", "reference")
"""The values of ``kernels`` of :func:`run_compiled` (see the module docstring)."""

STATUS_OK = 0
"""Status code: the run finished (``ok``)."""
STATUS_COLLISION = 1
"""Status code: some ``phi <= r`` at a sample (``collision``)."""
STATUS_DIVERGED_V = 2
"""Status code: ``V > DIVERGENCE_FACTOR (V(0) + 1)`` at a sample (``diverged``)."""
STATUS_DIVERGED_SAMPLE = 3
"""Status code: a non-finite state or torque at a sample (``diverged``)."""
STATUS_DIVERGED_STEP = 4
"""Status code: a non-finite state after an RK4 step (``diverged``)."""
STATUS_COLLISION_BETWEEN = 5
"""Status code: ``phi = r`` crossed between two samples (``collision``)."""
_STATUS_NAMES = ("ok", "collision", "diverged", "diverged", "diverged", "collision")

# slots of the compiled core's scalar results
A_STATUS = 0
A_SAMPLES = 1  # logged samples (the reference's log length)
A_STEPS = 2  # RK4 steps taken
A_MIN_DIST = 3
A_T_MIN_DIST = 4
A_COLLIDED = 5
A_FINAL_ERROR = 6
A_LAST_BAD = 7  # index of the last sample with error > goal_tol (-1: none)
A_ENERGY = 8
A_AVOID_ENERGY = 9
A_MAX_TORQUE = 10
A_ACTIVE = 11  # samples with some u_a != 0
A_DV_MAX = 12
A_SMOOTH = 13
A_V0 = 14
A_V_END = 15
A_VDOT_MAX = 16
A_PERT = 17  # samples with some perturbation amplitude > 0
A_PERT_POWER = 18
A_INFO_PAIR = 19  # the colliding pair
A_INFO_PHI = 20  # its phi
A_INFO_V = 21  # V at a divergence
A_INFO_T = 22  # time of the event that ended the run
A_INFO_MIN_PHI = 23  # located minimum of the colliding pair between samples
A_INFO_MIN_T = 24  # its time
A_CERT_RISE = 25  # metrics.certificate_check: the largest rise of V above its allowed level
A_CERT_T = 26  # its time
A_CERT_REF = 27  # the largest |allowed level|, the scale of its tolerance
A_TORQUE_RATIO = 28  # max |u + G| / effort_limit over the joints with a finite limit
A_VELOCITY_RATIO = 29  # max |qd| / velocity_limit, likewise
A_JL_SAMPLE = 30  # the first sample with a joint outside its position range (-1: none)
A_JL_JOINT = 31  # that joint
A_JL_VALUE = 32  # its angle there
A_T_REC = 33  # the time of the last progress record (coavoid.sim.liveness)
N_ACC = 34

# rows of the limits table ``lim`` of the core (the cell's stacked arm limits)
LIM_LOWER, LIM_UPPER, LIM_EFFORT, LIM_VELOCITY = range(4)


# --- the run ---------------------------------------------------------------------------


@njit(cache=True)
def _add(s, c, v):  # pragma: no cover - compiled
    """Neumaier's compensated sum: ``(s, c) + v``; the total is ``s + c``."""
    t = s + v
    if abs(s) >= abs(v):
        c += (s - t) + v
    else:
        c += (v - t) + s
    return t, c


@njit(cache=True)
def _nanmax(m, v):  # pragma: no cover - compiled
    """Running maximum that keeps a NaN once seen (``np.max`` of the whole series)."""
    if np.isnan(m) or np.isnan(v):
        return np.nan
    return v if v > m else m


def _make_simulate_core(name: str, exact: int) -> Any:
    """Build the compiled core for one kernel set (``exact``: the reference's own).

    ``exact`` is the closure's constant: numba prunes the branches it rules out, so the
    fast core does not compile the reference's kernels (nor they the fast one).  ``name``
    is the core's ``__qualname__`` and so its cache file.
    """

    def core(x0, n_steps, dt, law, jp, ap, cell_args, acc, pair_min, path, ring, phi_kind,
             lim, goal_tol, pair_end):  # pragma: no cover - compiled
        """Run ``n_steps`` RK4 steps from ``x0``, the results into the output arrays.

        Scalar results into ``acc`` (slots ``A_*``), the per-pair minimum distance into
        ``pair_min``, the end-effector path length per arm into ``path`` and the joint angles
        of sample ``i`` into row ``i % len(ring)`` of ``ring`` (the last samples, for the final
        drift).  ``law``: the controller's compiled law (``LawParams``), ``jp``, ``ap``: the
        cell tables of :func:`_pack`; ``exact`` (the closure's): the reference's own kernels (then
        ``cell_args``, the cell's ``kernel_args()``, is used; it gives the pair distances
        between samples in both).  ``lim``: ``(4, n)``, the stacked lower, upper, effort and
        velocity limits (rows ``LIM_*``; infinite: none).  ``goal_tol``: the goal tolerance
        [rad] of ``converged``; the progress records of :mod:`coavoid.sim.liveness` go
        sample by sample (the last record's time into slot ``A_T_REC``) and every pair's
        ``phi`` at the last sample into ``pair_end``.
        """
        offsets = law.offsets
        pair_arms = law.pair_arms
        pp = law.pair
        n = offsets[-1]
        n_arms = offsets.shape[0] - 1
        n_pairs = pair_arms.shape[0]
        nx = x0.shape[0]
        wj, ls, pts, wa, eeJ, y, sq, dM, lw, fixed = _workspace(law, nx - 2 * n)
        no_d, natural, no_w = fixed[0], fixed[1], fixed[2]
        x = x0.copy()
        k1 = np.zeros(nx)
        k2 = np.zeros(nx)
        k3 = np.zeros(nx)
        k4 = np.zeros(nx)
        xs = np.zeros(nx)
        u_prev = np.zeros(n)
        ee_prev = np.zeros((n_arms, 2))
        path_c = np.zeros(n_arms)
        for a in range(n_arms):
            path[a] = 0.0
        status = STATUS_OK
        best = np.inf
        t_best = np.nan
        collided = False
        err = np.nan
        last_bad = -1
        record = np.nan  # the progress record (coavoid.sim.liveness.progress_record)
        t_rec = 0.0
        e_s, e_c, ea_s, ea_c, sm_s, sm_c = 0.0, 0.0, 0.0, 0.0, 0.0, 0.0
        max_u = -np.inf
        active = 0
        dv_max = -np.inf
        v0 = np.nan
        v_prev = np.nan
        vdot_max = -np.inf
        vdot_prev = 0.0
        cert_level = 0.0
        cert_ref = 0.0
        cert_rise = -np.inf
        cert_t = np.nan
        pert = 0
        pert_pow = -np.inf
        usq_prev = 0.0
        uasq_prev = 0.0
        t_prev = 0.0
        samples = 0
        steps = 0
        grav = np.zeros(n)  # G at the sample
        tq_ratio = -np.inf
        vel_ratio = -np.inf
        jl_sample = -1
        jl_joint = -1
        jl_value = np.nan
        # the previous sample, for the check between samples (simulate.between_samples)
        r_pair = pp[PAIR_R].copy()
        q_prev = np.zeros(n)
        qd_prev = np.zeros(n)
        phi_prev = np.zeros(n_pairs)
        spd_prev = np.zeros(n_pairs)
        spd = np.zeros(n_pairs)
        for i in range(n_steps + 1):
            t = i * dt
            # --- the sample: first RK4 stage, with the diagnostics
            if exact == 1:
                q = x[:n].copy()
                qd = x[n:2 * n].copy()
                st = planar_cell_state(q, qd, cell_args[0], cell_args[1], cell_args[2],
                                        cell_args[3], cell_args[4], cell_args[5], cell_args[6],
                                        cell_args[7])
                out = control_law(law, LawState(q, qd, st[0], st[3], st[4], st[5], st[6]),
                                  x[2 * n:].copy(), no_d, natural, no_w)
                qdd = block_solve(st[0], out[0] + st[2] - st[1] - st[2], offsets)
                k1[:n] = qd
                k1[n:2 * n] = qdd
                k1[2 * n:] = out[10]
                ls.phi[:] = st[3]
                ls.phidot[:] = st[5]
                ls.tangent[:, :] = st[6]
                lw.u[:] = out[0]
                lw.u_a[:] = out[2]
                lw.u_eps[:] = out[4]
                lw.eps_amp[:] = out[11]
                V, Vdot = out[8], out[9]
                for j in range(n):
                    grav[j] = st[2][j]
                for a in range(n_arms):
                    s, e = offsets[a], offsets[a + 1]
                    p, _ = point_kinematics(q[s:e], cell_args[1][s:e], cell_args[5][a], e - s - 1,
                                            cell_args[1][e - 1])
                    wa[WA_EEX, a] = p[0]
                    wa[WA_EEY, a] = p[1]
            else:
                V, Vdot = _closed_loop(x, k1, law, jp, ap, wj, ls, pts, wa, eeJ, y, sq, dM,
                                       lw, fixed)
                for j in range(n):
                    grav[j] = wj[WJ_G, j]
            samples = i + 1
            r_row = i % ring.shape[0]
            for j in range(n):
                ring[r_row, j] = x[j]
            # --- metrics of the sample (the definitions of coavoid.sim.metrics)
            if n_pairs:
                row = ls.phi[0]
                for k in range(1, n_pairs):
                    if np.isnan(ls.phi[k]) or ls.phi[k] < row:
                        row = ls.phi[k]
                        if np.isnan(row):
                            break
                if not np.isnan(row) and (np.isnan(t_best) or row < best):
                    best = row
                    t_best = t
                for k in range(n_pairs):
                    v = ls.phi[k]
                    pair_end[k] = v
                    if i == 0 or np.isnan(v) or (not np.isnan(pair_min[k]) and v < pair_min[k]):
                        pair_min[k] = v
                    if v <= pp[PAIR_R, k]:
                        collided = True
                # --- between the previous sample and this one (simulate.between_samples)
                for k in range(n_pairs):
                    w = 0.0
                    for j in range(n):
                        w += ls.tangent[k, j] * x[n + j]
                    spd[k] = np.sqrt(ls.phidot[k] * ls.phidot[k] + w * w)
                if i > 0:
                    t_hit = np.inf
                    for k in range(n_pairs):  # the pairs suspect_pairs picks, no array
                        if not is_suspect(phi_prev, spd_prev, ls.phi, spd, r_pair, dt, k):
                            continue
                        s_min, phi_min, s_hit = locate(
                            phi_kind, cell_args, None, k,
                            phi_prev[k], ls.phi[k], r_pair[k], q_prev, qd_prev, x[:n],
                            x[n:2 * n], dt)
                        if not phi_min >= pair_min[k]:
                            pair_min[k] = phi_min
                        if not phi_min >= best:
                            best = phi_min
                            t_best = t_prev + s_min * dt
                        if phi_min <= pp[PAIR_R, k]:
                            collided = True
                        if np.isfinite(s_hit) and t_prev + s_hit * dt < t_hit:
                            t_hit = t_prev + s_hit * dt
                            acc[A_INFO_PAIR] = k
                            acc[A_INFO_MIN_PHI] = phi_min
                            acc[A_INFO_MIN_T] = t_prev + s_min * dt
                    if np.isfinite(t_hit):
                        status = STATUS_COLLISION_BETWEEN
                        acc[A_INFO_T] = t_hit
                for k in range(n_pairs):
                    phi_prev[k] = ls.phi[k]
                    spd_prev[k] = spd[k]
                for j in range(n):
                    q_prev[j] = x[j]
                    qd_prev[j] = x[n + j]
            e2 = 0.0
            usq = 0.0
            uasq = 0.0
            any_a = False
            pw = 0.0
            for j in range(n):
                dq = x[j] - law.q_goal[j]
                e2 += dq * dq
                uj = lw.u[j]
                uaj = lw.u_a[j]
                usq += uj * uj
                uasq += uaj * uaj
                if uaj != 0.0:
                    any_a = True
                max_u = _nanmax(max_u, abs(uj))
                pw += x[n + j] * lw.u_eps[j]
                # the arms' limits (coavoid.sim.limits): ratios, and the position range
                if np.isfinite(lim[LIM_EFFORT, j]):
                    tq_ratio = _nanmax(tq_ratio, abs(uj + grav[j]) / lim[LIM_EFFORT, j])
                if np.isfinite(lim[LIM_VELOCITY, j]):
                    vel_ratio = _nanmax(vel_ratio, abs(x[n + j]) / lim[LIM_VELOCITY, j])
                if jl_sample < 0 and (x[j] < lim[LIM_LOWER, j] - JOINT_LIMIT_TOL
                                      or x[j] > lim[LIM_UPPER, j] + JOINT_LIMIT_TOL):
                    jl_sample = i
                    jl_joint = j
                    jl_value = x[j]
            err = np.sqrt(e2)
            if not err <= goal_tol:
                last_bad = i
            if i == 0:
                record = err
                t_rec = t
            else:
                record, t_rec = progress_record(record, t_rec, t, err)
            if any_a:
                active += 1
            any_eps = False
            for a in range(n_arms):
                if lw.eps_amp[a] > 0.0:
                    any_eps = True
            if any_eps:
                pert += 1
            pert_pow = _nanmax(pert_pow, abs(pw))
            vdot_max = _nanmax(vdot_max, Vdot)
            if i == 0:
                v0 = V
                cert_level = V
                cert_ref = abs(V)
            else:
                dtk = t - t_prev
                e_s, e_c = _add(e_s, e_c, 0.5 * (usq + usq_prev) * dtk)
                ea_s, ea_c = _add(ea_s, ea_c, 0.5 * (uasq + uasq_prev) * dtk)
                du2 = 0.0
                for j in range(n):
                    du = (lw.u[j] - u_prev[j]) / dtk
                    du2 += du * du
                sm_s, sm_c = _add(sm_s, sm_c, du2 * dtk)
                dv_max = _nanmax(dv_max, V - v_prev)
                # metrics.certificate_check (no goal switches here: one segment)
                allow = dtk * max(0.0, vdot_prev, Vdot)
                up = V - (cert_level + allow)
                if not np.isnan(cert_rise) and not up <= cert_rise:
                    cert_rise = up
                    cert_t = t
                cert_level = min(cert_level + allow, V)
                cert_ref = max(cert_ref, abs(cert_level))
                for a in range(n_arms):
                    dx = wa[WA_EEX, a] - ee_prev[a, 0]
                    dy = wa[WA_EEY, a] - ee_prev[a, 1]
                    path[a], path_c[a] = _add(path[a], path_c[a], np.sqrt(dx * dx + dy * dy))
            usq_prev = usq
            uasq_prev = uasq
            t_prev = t
            v_prev = V
            vdot_prev = Vdot
            for j in range(n):
                u_prev[j] = lw.u[j]
            for a in range(n_arms):
                ee_prev[a, 0] = wa[WA_EEX, a]
                ee_prev[a, 1] = wa[WA_EEY, a]
            # --- the reference's checks, in its order
            if status == STATUS_COLLISION_BETWEEN:  # before the sample: it came first
                break
            if np.isfinite(v0) and V > DIVERGENCE_FACTOR * (v0 + 1.0):
                status = STATUS_DIVERGED_V
                acc[A_INFO_V] = V
                acc[A_INFO_T] = t
                break
            hit = -1
            for k in range(n_pairs):
                if ls.phi[k] <= pp[PAIR_R, k]:
                    hit = k
                    break
            if hit >= 0:
                status = STATUS_COLLISION
                acc[A_INFO_PAIR] = hit
                acc[A_INFO_PHI] = ls.phi[hit]
                acc[A_INFO_T] = t
                break
            finite = True
            for j in range(n):
                if not (np.isfinite(x[j]) and np.isfinite(x[n + j]) and np.isfinite(lw.u[j])):
                    finite = False
            if not finite:
                status = STATUS_DIVERGED_SAMPLE
                acc[A_INFO_T] = t
                break
            if i == n_steps:
                break
            # --- stages 2 to 4 and the update (simulate._rk4_advance)
            if exact == 1:
                x = _rk4_advance(x, k1, dt, law, cell_args, natural, no_d)
            else:
                h2 = 0.5 * dt
                for j in range(nx):
                    xs[j] = x[j] + h2 * k1[j]
                _closed_loop(xs, k2, law, jp, ap, wj, ls, pts, wa, eeJ, y, sq, dM, lw,
                             fixed)
                for j in range(nx):
                    xs[j] = x[j] + h2 * k2[j]
                _closed_loop(xs, k3, law, jp, ap, wj, ls, pts, wa, eeJ, y, sq, dM, lw,
                             fixed)
                for j in range(nx):
                    xs[j] = x[j] + dt * k3[j]
                _closed_loop(xs, k4, law, jp, ap, wj, ls, pts, wa, eeJ, y, sq, dM, lw,
                             fixed)
                h6 = dt / 6.0
                for j in range(nx):
                    x[j] = x[j] + h6 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            steps += 1
            finite = True
            for j in range(nx):
                if not np.isfinite(x[j]):
                    finite = False
            if not finite:
                status = STATUS_DIVERGED_STEP
                acc[A_INFO_T] = (i + 1) * dt
                break
        for a in range(n_arms):
            path[a] += path_c[a]
        acc[A_STATUS] = status
        acc[A_SAMPLES] = samples
        acc[A_STEPS] = steps
        acc[A_MIN_DIST] = best if n_pairs else np.nan
        acc[A_T_MIN_DIST] = t_best
        acc[A_COLLIDED] = 1.0 if collided else 0.0
        acc[A_FINAL_ERROR] = err
        acc[A_LAST_BAD] = last_bad
        acc[A_ENERGY] = e_s + e_c
        acc[A_AVOID_ENERGY] = ea_s + ea_c
        acc[A_MAX_TORQUE] = max_u
        acc[A_ACTIVE] = active
        acc[A_DV_MAX] = dv_max
        acc[A_SMOOTH] = sm_s + sm_c
        acc[A_V0] = v0
        acc[A_V_END] = v_prev
        acc[A_VDOT_MAX] = vdot_max
        acc[A_PERT] = pert
        acc[A_PERT_POWER] = pert_pow
        acc[A_CERT_RISE] = cert_rise
        acc[A_CERT_T] = cert_t
        acc[A_CERT_REF] = cert_ref
        acc[A_TORQUE_RATIO] = tq_ratio
        acc[A_VELOCITY_RATIO] = vel_ratio
        acc[A_JL_SAMPLE] = jl_sample
        acc[A_JL_JOINT] = jl_joint
        acc[A_JL_VALUE] = jl_value
        acc[A_T_REC] = t_rec


    # --- Python entry points ---------------------------------------------------------------

    core.__qualname__ = core.__name__ = name
    return njit(cache=True, nogil=True)(core)


_SIMULATE_CORES = {False: _make_simulate_core("_simulate_core_fast", 0),
                   True: _make_simulate_core("_simulate_core_reference", 1)}
"""The compiled cores, by ``kernels == "reference"``."""
_simulate_core_fast = _SIMULATE_CORES[False]  # module names: the cache check reads them
_simulate_core_reference = _SIMULATE_CORES[True]


def _f(x: float) -> float | None:
    x = float(x)
    return x if math.isfinite(x) else None


def refusal(setup: Any) -> str | None:
    """Return why :func:`run_compiled` refuses the Setup ``setup``, or ``None`` when it runs it.

    It refuses when its cell, controller, integrator or hold are out of the compiled
    core's scope.  The run's own inputs (start state, duration, step) are not checked here.

    Args:
        setup: A :class:`~coavoid.scenarios.build.Setup` or a tuple
            ``(cell, controller, q0, qd0)``.

    Returns:
        The reason (the message of the :class:`~coavoid.errors.InputError` that
            :func:`run_compiled` would raise), or ``None``.
    """
    try:
        _scope(setup, None, None, None, None)
    except InputError as exc:
        return str(exc)
    return None


def _unpack(setup: Any, duration: float | None, dt: float | None,
            integrator: str | None, control_period: float | None
            ) -> tuple[Cell, CooperativeController, np.ndarray, np.ndarray, float, float]:
    """``(cell, controller, q0, qd0, duration, dt)`` of a Setup or a 4-tuple, validated."""
    cell, controller, q0, qd0, duration, dt = _scope(setup, duration, dt, integrator,
                                                     control_period)
    q0, qd0 = check_run(cell, controller, q0, qd0, duration, dt)
    return cell, controller, q0, qd0, duration, dt


def _scope(setup: Any, duration: float | None, dt: float | None,
           integrator: str | None, control_period: float | None
           ) -> tuple[Cell, CooperativeController, Any, Any, float, float]:
    """Return ``(cell, controller, q0, qd0, duration, dt)`` of a Setup or a 4-tuple.

    Refused (:class:`~coavoid.errors.InputError`) when out of the compiled core's scope.
    """
    if isinstance(setup, tuple | list):
        if len(setup) != 4:
            raise InputError("run_compiled: give a Setup or a tuple (cell, controller, q0, qd0)")
        cell, controller, q0, qd0 = setup
        if duration is None or dt is None:
            raise InputError("run_compiled: duration and dt are required with a "
                             "(cell, controller, q0, qd0) tuple")
        integrator = "rk4" if integrator is None else integrator
        control_period = 0.0 if control_period is None else control_period
    else:
        try:
            cell, controller, q0, qd0 = setup.cell, setup.controller, setup.q0, setup.qd0
            sc = setup.scenario
        except AttributeError:
            raise InputError("run_compiled: give a Setup or a tuple (cell, controller, q0, "
                             f"qd0), not {type(setup).__name__}") from None
        duration = sc.duration if duration is None else duration
        dt = sc.dt if dt is None else dt
        integrator = sc.integrator if integrator is None else integrator
        control_period = sc.control_period if control_period is None else control_period
    if integrator != "rk4":
        raise InputError(f"the compiled core integrates with fixed-step RK4 only, not "
                         f"{integrator!r}; use coavoid.sim.simulate for the adaptive integrator")
    if control_period:
        raise InputError("the compiled core evaluates the law at every RK4 stage "
                         f"(control_period = 0), not every {control_period!r} s; use "
                         "coavoid.sim.simulate for held torques")
    if not isinstance(cell, Cell) or not cell.fast:
        raise InputError("the compiled core needs a planar end-effector cell (cell.fast: "
                         "planar arms, end-effector pairs between different arms); use "
                         "coavoid.sim.simulate for capsules, meshes and URDF arms")
    if not isinstance(controller, CooperativeController) or any(
            getattr(type(controller), name) is not getattr(CooperativeController, name)
            for name in ("__call__", "supervise", "compiled_law", "initial_internal")):
        raise InputError("the compiled core runs the closed-form law "
                         "(coavoid.CooperativeController: "
                         "cooperative, none, distance-only, apf) only, not "
                         f"{type(controller).__name__}")
    if controller.detour_step > 0.0:
        raise InputError("the compiled core does not run detours (controller.detour_step = "
                         f"{controller.detour_step:g} > 0: a supervisor between steps); use "
                         "coavoid.sim.simulate")
    return cell, controller, q0, qd0, float(duration), float(dt)


def run_compiled(setup: Any, duration: float | None = None, dt: float | None = None, *,
                 integrator: str | None = None, control_period: float | None = None,
                 kernels: str = "fast", drift_window: float = 1.0) -> dict[str, Any]:
    """Run one simulation in the compiled core and return its metrics.

    ``setup``: a :class:`~coavoid.scenarios.build.Setup` (``duration``, ``dt``,
    ``integrator`` and ``control_period`` default to its scenario's) or a tuple
    ``(cell, controller, q0, qd0)`` (``duration`` and ``dt`` required; ``qd0`` may be
    ``None``).  Refused (:class:`~coavoid.errors.InputError`): cells that are not planar
    end-effector cells, controllers other than the closed-form law, detours, an
    integrator other than ``rk4``, ``control_period != 0``.

    The final drift, how far the arms still moved at the end (the deadlock test of
    campaigns), with ``T`` the last sample:

    .. math::

        final_drift = |q(T) − q(T − w)|,      w = min(drift_window, duration/2)

    Args:
        setup: A :class:`~coavoid.scenarios.build.Setup` or a tuple
            ``(cell, controller, q0, qd0)`` (``qd0`` may be ``None``).
        duration: Simulated time [s]; ``None``: the scenario's (required with a tuple).
        dt: RK4 step and sample interval [s]; ``None``: the scenario's (required with a
            tuple).
        integrator: ``"rk4"`` only; ``None``: the scenario's (``"rk4"`` with a tuple).
        control_period: ``0`` only; ``None``: the scenario's (0 with a tuple).
        kernels: ``"fast"`` (default) or ``"reference"`` (see the module docstring).
        drift_window: Window ``w`` of the final drift [s], ``> 0``.

    Returns:
        The keys of :func:`coavoid.sim.metrics.compute_metrics` (``step_time_us`` and
            ``step_time_p95_us`` are ``None``: see the module docstring) plus ``simulator``
            (``"compiled"``), ``kernels``, ``time_per_step_us`` [us] and ``final_drift``
            [rad].

    Raises:
        InputError: On a ``drift_window`` that is not a positive number, unknown
            ``kernels``, a setup out of the compiled core's scope (above), or bad run
            inputs (as :func:`~coavoid.sim.simulate.check_run`).
    """
    if not (isinstance(drift_window, int | float) and math.isfinite(drift_window)
            and drift_window > 0):
        raise InputError(f"drift_window must be a positive number of seconds, not "
                         f"{drift_window!r}")
    if kernels not in KERNELS:
        raise InputError(f"unknown kernels {kernels!r}; valid: {', '.join(KERNELS)}")
    cell, ctrl, q0, qd0, duration, dt = _unpack(setup, duration, dt, integrator,
                                                control_period)
    law = ctrl.compiled_law()
    x0 = np.concatenate((q0, qd0, ctrl.initial_internal(qd0, q0=q0)))
    n_steps = int(round(duration / dt))
    acc = np.full(N_ACC, np.nan)
    pair_min = np.full(cell.n_pairs, np.nan)
    pair_end = np.full(cell.n_pairs, np.nan)
    path = np.zeros(cell.n_arms)
    window = min(float(drift_window), 0.5 * duration)
    ring = np.zeros((int(math.ceil(window / dt)) + 2, q0.shape[0]))
    jp, ap = _pack(cell)
    t0 = time.perf_counter()
    exact = kernels == "reference"
    lim = np.ascontiguousarray(np.stack([cell.stacked_limits(name) for name in
                                         ("lower", "upper", "effort_limit", "velocity_limit")]))
    _SIMULATE_CORES[exact](x0, n_steps, dt, law, jp, ap, cell.kernel_args(), acc, pair_min,
                           path, ring, PHI_PLANAR if exact else PHI_PLANAR_SUMS, lim,
                           float(ctrl.goal_tol), pair_end)
    wall = time.perf_counter() - t0
    rtol = float(getattr(getattr(setup, "scenario", None), "rtol", DEFAULT_RTOL))
    m = _metrics(cell, ctrl, acc, pair_min, path, duration, dt, wall, kernels, rtol, pair_end)
    m["final_drift"] = _final_drift(ring, int(acc[A_SAMPLES]), dt, window)
    return m


def _final_drift(ring: np.ndarray, samples: int, dt: float, window: float) -> float:
    """Return :func:`coavoid.sim.metrics.final_drift` of the last samples in ``ring``.

    Sample ``i`` is in row ``i % len(ring)``, at time ``i dt``.
    """
    first = max(0, samples - ring.shape[0])
    assert first == 0 or first * dt <= (samples - 1) * dt - window  # the ring spans it
    i = np.arange(first, samples)
    return final_drift(ring[i % ring.shape[0]], i * dt, window)


def _message(cell: Cell, code: int, acc: np.ndarray, dt: float) -> str:
    t = float(acc[A_INFO_T])
    if code == STATUS_COLLISION_BETWEEN:
        k = int(acc[A_INFO_PAIR])
        return (f"pair {cell.pair_names()[k]} crossed phi = r = {cell.r[k]:g} m between "
                f"samples at t = {t:.6f} s (minimum phi = {acc[A_INFO_MIN_PHI]:.6g} m at "
                f"t = {acc[A_INFO_MIN_T]:.6f} s on the step's cubic Hermite interpolant)")
    if code == STATUS_COLLISION:
        k = int(acc[A_INFO_PAIR])
        return (f"pair {cell.pair_names()[k]} reached phi = {acc[A_INFO_PHI]:.6g} m "
                f"<= r = {cell.r[k]:g} m at t = {t:.4f} s")
    if code == STATUS_DIVERGED_V:
        return (f"the Lyapunov function grew from {acc[A_V0]:.4g} to {acc[A_INFO_V]:.4g}: the "
                f"integration is unstable at t = {t:.4f} s")
    if code == STATUS_DIVERGED_SAMPLE:
        return f"non-finite state or torque at t = {t:.4f} s"
    if code == STATUS_DIVERGED_STEP:
        return f"non-finite state at t = {t:.4f} s (step {dt:g} s too large for this stiff loop?)"
    return "finished"


def _metrics(cell: Cell, ctrl: CooperativeController, acc: np.ndarray, pair_min: np.ndarray,
             path: np.ndarray, duration: float, dt: float, wall: float, kernels: str,
             rtol: float, pair_end: np.ndarray) -> dict[str, Any]:
    code = int(acc[A_STATUS])
    status = _STATUS_NAMES[code]
    rise = float(acc[A_CERT_RISE])
    t_rise = _f(acc[A_CERT_T])
    tol = rtol * float(acc[A_CERT_REF])
    message = _message(cell, code, acc, dt)
    if status == "ok" and not rise <= tol:
        status, message = "uncertified", uncertified_message(rise, t_rise, tol)
    samples = int(acc[A_SAMPLES])
    steps = int(acc[A_STEPS])
    t_end = (samples - 1) * dt
    goal_tol = float(ctrl.goal_tol)
    # the stall (coavoid.sim.liveness.stalled_status), then the position limits
    stall = find_stall(cell, float(acc[A_FINAL_ERROR]), t_end, float(acc[A_T_REC]), pair_end,
                       goal_tol)
    status, message = stall_outcome(cell, status, message, stall, goal_tol)
    jl_sample = int(acc[A_JL_SAMPLE])
    t_jl = jl_sample * dt if jl_sample >= 0 else None
    if t_jl is not None:  # the position limits, as coavoid.sim.limits.joint_limit_status
        t_end_event = float(acc[A_INFO_T]) if status not in FINISHED else math.inf
        out = joint_limit_outcome(cell, status, t_jl, int(acc[A_JL_JOINT]),
                                  float(acc[A_JL_VALUE]), t_end_event)
        if out is not None:
            status, message = out
    m: dict[str, Any] = {}
    if cell.n_pairs:
        m["min_distance"] = _f(acc[A_MIN_DIST])
        m["t_min_distance"] = _f(acc[A_T_MIN_DIST])
    else:
        m["min_distance"] = None
        m["t_min_distance"] = None
    m["collided"] = bool(acc[A_COLLIDED]) or status == "collision"
    m["final_error"] = _f(acc[A_FINAL_ERROR])
    last_bad = int(acc[A_LAST_BAD])
    ok_last = last_bad != samples - 1
    converged = bool(ok_last and status in FINISHED and t_end >= duration - 1e-9)
    m["converged"] = converged
    m["convergence_time"] = ((last_bad + 1) * dt if last_bad >= 0 else 0.0) if converged \
        else None
    m["control_energy"] = _f(acc[A_ENERGY])
    m["avoidance_energy"] = _f(acc[A_AVOID_ENERGY])
    m["max_torque"] = _f(acc[A_MAX_TORQUE])
    m["avoidance_active_fraction"] = float(acc[A_ACTIVE]) / samples
    m["lyapunov_max_increase"] = _f(acc[A_DV_MAX]) if samples > 1 else 0.0
    m["step_time_us"] = None  # not measured: see time_per_step_us
    m["status"] = status
    # --- extra keys, as coavoid.sim.metrics -------------------------------------------------
    m["message"] = message
    m["t_end"] = t_end
    m["step_time_p95_us"] = None
    m["smoothness"] = _f(acc[A_SMOOTH]) if samples > 2 else 0.0
    m["path_length"] = {arm.name: float(path[a]) for a, arm in enumerate(cell.arms)}
    m["min_distance_per_pair"] = {name: _f(pair_min[k])
                                  for k, name in enumerate(cell.pair_names())}
    m["lyapunov_initial"] = _f(acc[A_V0])
    m["lyapunov_final"] = _f(acc[A_V_END])
    m["goal_switches"] = 0
    m["lyapunov_max_increase_between_switches"] = m["lyapunov_max_increase"]
    m.update(certificate_metrics(rise, t_rise, tol))
    m["vdot_max"] = _f(acc[A_VDOT_MAX])
    m["perturbation_active_fraction"] = float(acc[A_PERT]) / samples
    m["perturbation_max_power"] = _f(acc[A_PERT_POWER])
    m["integrator"] = "rk4"
    m["dt"] = dt
    m["duration"] = duration
    m["n_rhs_evaluations"] = samples + 3 * steps
    m["switch_events"] = 0
    m["wall_time_s"] = wall
    m["controller"] = ctrl.kind
    m["simulator"] = "compiled"
    m["kernels"] = kernels
    m["time_per_step_us"] = wall / max(steps, 1) * 1e6
    effort_limited = bool(np.any(np.isfinite(cell.stacked_limits("effort_limit"))))
    velocity_limited = bool(np.any(np.isfinite(cell.stacked_limits("velocity_limit"))))
    m["max_torque_ratio"] = _f(acc[A_TORQUE_RATIO]) if effort_limited else None
    m["max_velocity_ratio"] = _f(acc[A_VELOCITY_RATIO]) if velocity_limited else None
    m["joint_limit_time"] = t_jl
    m["joint_limit_joint"] = cell.joint_labels()[int(acc[A_JL_JOINT])] if t_jl is not None \
        else None
    # the compiled cores run the paper's (unbounded) law: no guarantee where limits exist
    m["limits_guaranteed"] = False if effort_limited or velocity_limited else None
    m["goal_tol"] = goal_tol
    m.update(stall_metrics(cell, stall))
    return m


def run_batch(setups: Sequence[Any], duration: float | None = None, dt: float | None = None,
              *, workers: int = 1, kernels: str = "fast") -> list[dict[str, Any]]:
    """Run :func:`run_compiled` on every setup, in order.

    ``workers > 1`` runs them on that many threads: the compiled core releases the GIL,
    so the runs proceed in parallel within one process.  Every setup is validated before
    any run starts.

    Args:
        setups: Setups or ``(cell, controller, q0, qd0)`` tuples.
        duration: Simulated time [s]; ``None``: each scenario's.
        dt: RK4 step [s]; ``None``: each scenario's.
        workers: Threads, ``>= 1``.
        kernels: ``"fast"`` (default) or ``"reference"``.

    Returns:
        One metrics dict of :func:`run_compiled` per setup, in order.

    Raises:
        InputError: If any setup is refused (before any run starts).
    """
    for s in setups:
        _unpack(s, duration, dt, None, None)
    if workers <= 1 or len(setups) <= 1:
        return [run_compiled(s, duration, dt, kernels=kernels) for s in setups]
    with ThreadPoolExecutor(max_workers=int(workers)) as pool:
        return list(pool.map(lambda s: run_compiled(s, duration, dt, kernels=kernels), setups))
