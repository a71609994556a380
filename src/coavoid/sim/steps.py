"""The pieces of one fixed-step run that every simulator of :mod:`coavoid.sim` shares.

The block solve of the plant, the checks of a sample (:func:`check_step`), the location of
``phi = r`` between two samples (:func:`between_samples`, on the step's cubic Hermite
interpolant; see ``docs/math.md``, Integration) and the certificate's verdict on a run that
finished (:func:`certified`).  The reference loop (:mod:`coavoid.sim.simulate`, which
re-exports them) and the compiled engine (:mod:`coavoid.sim.engine`) both call these.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numba import njit

from coavoid.control.base import ControlOutput
from coavoid.model.cell import Cell, State
from coavoid.sim.metrics import certificate_check, goal_switch_times

__all__ = ["BETWEEN_SPEED_FACTOR", "BETWEEN_S_TOL", "BETWEEN_SUBSAMPLES", "DIVERGENCE_FACTOR",
           "between_message", "between_samples", "block_solve", "certified", "check_step",
           "hermite_state", "is_suspect", "locate_between", "suspect_pairs", "uncertified_message"]

@njit(cache=True)
def block_solve(M: np.ndarray, b: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Solve ``M x = b`` for block-diagonal ``M`` (one block per arm).

    Non-finite input gives NaN (the run then ends as ``diverged``) instead of an error.

    Args:
        M: Stacked inertia matrix [kg m^2], ``(n_dof, n_dof)``; only its diagonal blocks
            ``M[s:e, s:e]`` are read.
        b: Right-hand side, ``(n_dof,)`` (a torque [N m]).
        offsets: First joint of every arm and ``n_dof`` last, ``(n_arms + 1,)``.

    Returns:
        The solution ``x``, ``(n_dof,)`` (an acceleration [rad/s^2]), all NaN when ``M``
            or ``b`` is not finite.
    """
    x = np.empty_like(b)
    if not (np.all(np.isfinite(M)) and np.all(np.isfinite(b))):
        x[:] = np.nan
        return x
    for a in range(offsets.shape[0] - 1):
        s, e = offsets[a], offsets[a + 1]
        x[s:e] = np.linalg.solve(M[s:e, s:e], b[s:e])
    return x

@njit(cache=True)
def hermite_state(q0: np.ndarray, qd0: np.ndarray, q1: np.ndarray, qd1: np.ndarray, dt: float,
                  s: float) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(q, qd)`` at ``t0 + s dt`` on the cubic Hermite interpolant of one step.

    The interpolant matches ``q`` and ``qd`` at both ends of the step (the dense output
    of a one-step method; see ``docs/math.md``, Integration).

    Args:
        q0: Joint angles at the step's start [rad].
        qd0: Joint velocities there [rad/s].
        q1: Joint angles at its end [rad].
        qd1: Joint velocities there [rad/s].
        dt: The step [s].
        s: Fraction of the step, in ``[0, 1]``.

    Returns:
        The interpolated angles [rad] and their time derivative [rad/s].
    """
    s2 = s * s
    s3 = s2 * s
    h00 = 2.0 * s3 - 3.0 * s2 + 1.0
    h10 = s3 - 2.0 * s2 + s
    h01 = 3.0 * s2 - 2.0 * s3
    h11 = s3 - s2
    g = (6.0 * s2 - 6.0 * s) / dt  # d h00 / dt = -d h01 / dt
    q = h00 * q0 + (h10 * dt) * qd0 + h01 * q1 + (h11 * dt) * qd1
    qd = g * (q0 - q1) + (3.0 * s2 - 4.0 * s + 1.0) * qd0 + (3.0 * s2 - 2.0 * s) * qd1
    return q, qd

BETWEEN_SPEED_FACTOR = 2.0
"""Screen of :func:`suspect_pairs`: a pair is looked at between two samples when its
clearance ``min(phi) - r`` is within this many times the distance its witness points can
travel in one step at the larger of their two sampled speeds (the factor allows the speed
to double within the step; the minimum of the cubic Hermite interpolant of ``phi`` itself
lies within ``8/27`` of that travel, see ``docs/math.md``, Integration)."""

BETWEEN_SUBSAMPLES = 4
"""Sub-intervals of a step on which a suspect pair's ``phi`` is sampled before the
bracketed minimisation."""

BETWEEN_S_TOL = 1e-7
"""Tolerance of the located times between samples, as a fraction of the step."""

@njit(cache=True)
def suspect_pairs(phi0: np.ndarray, speed0: np.ndarray, phi1: np.ndarray, speed1: np.ndarray,
                  r: np.ndarray, dt: float) -> np.ndarray:
    """Return the pairs whose ``phi`` may reach ``r`` between two samples ``dt`` apart.

    A pair is a suspect when it was clear at the first sample and

    .. math::

        min(φ₀, φ₁) − r ≤ BETWEEN_SPEED_FACTOR · dt · max(v₀, v₁)

    with ``v = sqrt(phidot^2 + (tangent . qd)^2)`` its witness points' relative speed along
    ``n`` and ``right(n)`` at the sample.  Pairs far
    apart cost nothing more than this test.

    Args:
        phi0: Pair distances at the first sample [m], ``(P,)``.
        speed0: Their speeds there [m/s], ``(P,)``.
        phi1: Pair distances at the second sample [m], ``(P,)``.
        speed1: Their speeds there [m/s], ``(P,)``.
        r: Collision radii [m], ``(P,)``.
        dt: The step [s].

    Returns:
        The suspect pairs' indices.
    """
    out = np.empty(phi0.shape[0], dtype=np.int64)
    m = 0
    for k in range(phi0.shape[0]):
        if is_suspect(phi0, speed0, phi1, speed1, r, dt, k):
            out[m] = k
            m += 1
    return out[:m]


@njit(inline="always")
def is_suspect(phi0: np.ndarray, speed0: np.ndarray, phi1: np.ndarray, speed1: np.ndarray,
               r: np.ndarray, dt: float, k: int) -> bool:
    """Return whether pair ``k`` is a suspect of :func:`suspect_pairs` (its screen).

    Args:
        phi0: Pair distances at the first sample [m], ``(P,)``.
        speed0: Their speeds there [m/s], ``(P,)``.
        phi1: Pair distances at the second sample [m], ``(P,)``.
        speed1: Their speeds there [m/s], ``(P,)``.
        r: Collision radii [m], ``(P,)``.
        dt: The step [s].
        k: The pair.

    Returns:
        True when its ``phi`` may reach ``r`` between the samples.
    """
    if not phi0[k] > r[k]:  # already inside (a run continued past a collision)
        return False
    clear = min(phi0[k], phi1[k]) - r[k]
    return not clear > BETWEEN_SPEED_FACTOR * dt * max(speed0[k], speed1[k])

def locate_between(phi_at: Any, phi0: float, phi1: float, r: float) -> tuple[float, float, float]:
    """Locate one pair's minimum of ``phi`` on a step, and its first crossing of ``r``.

    ``phi_at(s)`` is the pair's ``phi`` at the fraction ``s`` of the step (on the cubic
    Hermite interpolant of :func:`hermite_state`).  It is sampled at
    :data:`BETWEEN_SUBSAMPLES` sub-intervals; a golden-section search on the bracket of
    the smallest sample finds the minimum; when a sample or the minimum is ``<= r``,
    bisection between the last point above ``r`` and it finds the first crossing, to
    :data:`BETWEEN_S_TOL`.

    Args:
        phi_at: The pair's distance [m] as a function of the fraction of the step.
        phi0: Its distance at the step's start (``s = 0``) [m].
        phi1: Its distance at the step's end (``s = 1``) [m].
        r: Its collision radius [m].

    Returns:
        ``(s_min, phi_min, s_hit)``: the located minimum's fraction and distance [m], and
            the fraction of the first point with ``phi <= r`` (``nan``: none).
    """
    n = BETWEEN_SUBSAMPLES
    ss = [j / n for j in range(n + 1)]
    ph = [phi0] + [float(phi_at(s)) for s in ss[1:-1]] + [phi1]
    j_best = int(np.argmin(ph))
    s_min, phi_min = ss[j_best], ph[j_best]
    lo, hi = ss[max(j_best - 1, 0)], ss[min(j_best + 1, n)]
    g = 0.5 * (math.sqrt(5.0) - 1.0)
    a, b = hi - g * (hi - lo), lo + g * (hi - lo)
    fa, fb = float(phi_at(a)), float(phi_at(b))
    while hi - lo > 1e-4:  # golden section: the minimum's value to (1e-4 dt)^2 curvature
        if fa < fb:
            hi, b, fb = b, a, fa
            a = hi - g * (hi - lo)
            fa = float(phi_at(a))
        else:
            lo, a, fa = a, b, fb
            b = lo + g * (hi - lo)
            fb = float(phi_at(b))
    for s, f in ((a, fa), (b, fb)):
        if f < phi_min:
            s_min, phi_min = s, f
    first = next((j for j in range(1, n + 1) if ph[j] <= r), None)
    if first is not None and ss[first] <= s_min:
        lo, hi = ss[first - 1], ss[first]
    elif phi_min <= r:
        lo = max(s for s, f in zip(ss, ph, strict=True) if s < s_min and f > r)
        hi = s_min
    else:
        return s_min, phi_min, math.nan
    while hi - lo > BETWEEN_S_TOL:  # bisection: phi(lo) > r >= phi(hi)
        mid = 0.5 * (lo + hi)
        if float(phi_at(mid)) <= r:
            hi = mid
        else:
            lo = mid
    return s_min, phi_min, hi

def between_samples(cell: Cell, st0: State, st1: State, dt: float, t0: float,
                    located: np.ndarray) -> tuple[float, int] | None:
    """Look for ``phi = r`` between two consecutive samples ``st0``, ``st1`` of one step.

    The screen :func:`suspect_pairs` picks the pairs close enough to matter; on each,
    :func:`locate_between` finds the minimum of ``phi`` on the cubic Hermite interpolant
    of ``q`` (:func:`hermite_state`) and its first crossing of ``r``.  Pairs the broad
    phase culled at both samples (``phi`` a lower bound above ``R``, no rates) are not
    suspects.

    Args:
        cell: The cell (its radii ``r`` [m]).
        st0: The State at the step's start ``t0``.
        st1: The State at its end ``t0 + dt``.
        dt: The step [s].
        t0: The step's start [s].
        located: Per pair, the smallest ``phi`` located between samples so far [m] and
            its time [s], ``(P, 2)`` (``nan``: none); updated in place.

    Returns:
        ``(t, pair)`` of the earliest crossing of ``r`` in the step, or ``None``.
    """
    if not cell.n_pairs:
        return None
    speed0 = np.hypot(st0.phidot, st0.tangent @ st0.qd)
    speed1 = np.hypot(st1.phidot, st1.tangent @ st1.qd)
    hit: tuple[float, int] | None = None
    for k in suspect_pairs(st0.phi, speed0, st1.phi, speed1, cell.r, dt).tolist():
        sel = np.array([k], dtype=np.int64)

        def phi_at(s: float, sel: np.ndarray = sel) -> float:
            q, qd = hermite_state(st0.q, st0.qd, st1.q, st1.qd, dt, s)
            return float(cell.pair_rates(q, qd, sel)[0][0])

        s_min, phi_min, s_hit = locate_between(phi_at, float(st0.phi[k]), float(st1.phi[k]),
                                               float(cell.r[k]))
        if not phi_min >= located[k, 0]:  # smaller, or the first
            located[k] = (phi_min, t0 + s_min * dt)
        if math.isfinite(s_hit) and (hit is None or t0 + s_hit * dt < hit[0]):
            hit = (t0 + s_hit * dt, k)
    return hit

def between_message(cell: Cell, hit: tuple[float, int], located: np.ndarray) -> str:
    """Return the status message of a crossing of ``r`` located between samples.

    Args:
        cell: The cell.
        hit: ``(t, pair)`` of :func:`between_samples`.
        located: Its ``located`` array.

    Returns:
        The message, naming the pair, the time and the located minimum.
    """
    t, k = hit
    return (f"pair {cell.pair_names()[k]} crossed phi = r = {cell.r[k]:g} m between samples "
            f"at t = {t:.6f} s (minimum phi = {located[k, 0]:.6g} m at t = {located[k, 1]:.6f} s "
            "on the step's cubic Hermite interpolant)")

def certified(t: np.ndarray, V: np.ndarray, Vdot: np.ndarray,
              events: list[tuple[float, str]], rtol: float) -> tuple[str, str]:
    """Return the status and message of a run that finished: ``ok`` or ``uncertified``.

    Args:
        t: Sample times [s].
        V: The certificate at the samples [J].
        Vdot: Its rate [W].
        events: The run's events (its goal switches reset the check).
        rtol: The run's relative tolerance.

    Returns:
        ``("ok", "finished")``, or ``("uncertified", why)`` when
            :func:`~coavoid.sim.metrics.certificate_check` finds V rising beyond the
            tolerance (or not finite).
    """
    rise, t_rise, tol = certificate_check(t, V, Vdot, goal_switch_times(events), rtol)
    if rise <= tol:
        return "ok", "finished"
    return "uncertified", uncertified_message(rise, t_rise, tol)

def uncertified_message(rise: float, t_rise: float | None, tol: float) -> str:
    """Return the message of an ``uncertified`` run (see :func:`certified`).

    Args:
        rise: The largest rise of V above its allowed level [J].
        t_rise: Its time [s].
        tol: The tolerance [J].

    Returns:
        One line naming the rise, its time and the tolerance.
    """
    when = f"{t_rise:.4f}" if t_rise is not None else "?"
    return (f"finished, but the certificate broke: V rose by {rise:.4g} J above its allowed "
            f"level at t = {when} s, beyond the integration tolerance of {tol:.3g} J "
            "(rtol x the largest allowed level)")

DIVERGENCE_FACTOR = 10.0
"""V never increases along exact solutions (see ``docs/math.md``, Certificate).

So a logged V above ``DIVERGENCE_FACTOR * (V_ref + 1)`` means the integration itself is
unstable.  ``V_ref`` is V(0), raised to the V right after each goal switch of a detour
supervisor (a switch moves V by a finite jump)."""

def check_step(st: State, out: ControlOutput, cell: Cell, v0: float | None = None
               ) -> tuple[str, str] | None:
    """Return ``(status, message)`` if the sample ``st``, ``out`` ends the run, else None.

    The tests, in this order: ``infeasible`` (``out.feasible`` false), ``collision``
    (some ``phi_k <= r_k``), ``diverged`` (V above the bound below, or a non-finite
    state or torque):

    .. math::

        V > DIVERGENCE_FACTOR · (v0 + 1)

    Args:
        st: The cell's state at the sample.
        out: The controller's output at the sample.
        cell: The cell (its radii ``r`` [m] and pair names).
        v0: Reference V of the divergence test [J]; ``None``: no test.

    Returns:
        ``(status, message)`` with status ``infeasible``, ``collision`` or ``diverged``,
            or ``None`` when the run goes on.
    """
    if not out.feasible:
        return "infeasible", "the controller's problem is infeasible" + (
            f" ({out.info})" if out.info else "")
    # before the V test: at phi <= r a barrier's V is inf, and that is a collision
    hit = np.nonzero(st.phi <= cell.r)[0]
    if hit.size:
        k = int(hit[0])
        return "collision", (f"pair {cell.pair_names()[k]} reached phi = {st.phi[k]:.6g} m "
                             f"<= r = {cell.r[k]:g} m")
    if v0 is not None and np.isfinite(v0) and out.V > DIVERGENCE_FACTOR * (v0 + 1.0):
        return "diverged", (f"the Lyapunov function grew from {v0:.4g} to {out.V:.4g}: the "
                            "integration is unstable")
    if not (np.all(np.isfinite(st.q)) and np.all(np.isfinite(st.qd))
            and np.all(np.isfinite(out.u))):
        return "diverged", "non-finite state or torque"
    return None
