"""Compiled location of ``phi = r`` between two samples (numba, ``cache=True``).

The reference's :func:`~coavoid.sim.steps.locate_between` and
:func:`~coavoid.sim.steps.between_samples` in compiled code, operation for operation
(the same samples, golden section and bisection on the step's cubic Hermite
interpolant, :func:`~coavoid.sim.steps.hermite_state`), so that compiled simulators
need not return to Python at every step where :func:`~coavoid.sim.steps.suspect_pairs`
picks a pair.

The pair's distance at a configuration ``q`` is :func:`pair_phi`, by kind (``PHI_*``;
a code, not a function argument, so that the callers stay cacheable):

* ``PHI_PLANAR``: planar end-effector cells (``Cell.fast``), from their
  :meth:`~coavoid.model.cell.Cell.kernel_args` (``pargs``): the distance of
  :func:`~coavoid.model.cell_kernels.planar_cell_state`;
* ``PHI_PLANAR_SUMS``: the same pairs from the same tables with the plain angle sums of
  the fast kernel of :mod:`coavoid.sim.batch` (its own arithmetic, so its own rounding);
* ``PHI_CHAIN``: compiled chains with capsule and end-effector pairs, from the cell's
  chain tables (``Cell._chain``, ``cargs``): the distance of
  :meth:`~coavoid.model.cell.Cell.pair_rates` (end-effector points as the arms'
  ``end_effector``, capsules on the body frames, then
  :func:`~coavoid.model.geometry.capsules.segment_segment`).

The unused one of ``pargs``, ``cargs`` is ``None``: numba then compiles only the other's
distance (it prunes the ``is None`` branches of each specialization).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from coavoid.model.arms.planar import link_frames_kernel, point_kinematics
from coavoid.model.arms.serial_kernels import serial_frames
from coavoid.model.geometry.capsules import segment_segment
from coavoid.sim.steps import BETWEEN_S_TOL, BETWEEN_SUBSAMPLES, hermite_state, is_suspect

__all__ = ["PHI_CHAIN", "PHI_PLANAR", "PHI_PLANAR_SUMS", "any_suspect", "between", "chain_pair_phi",
           "locate", "pair_phi", "planar_pair_phi"]

PHI_PLANAR = 0
""":func:`pair_phi` kind: :func:`planar_pair_phi` (``pargs``: ``Cell.kernel_args()``)."""
PHI_PLANAR_SUMS = 1
""":func:`pair_phi` kind: :func:`planar_sums_phi` (``pargs``: ``Cell.kernel_args()``)."""
PHI_CHAIN = 2
""":func:`pair_phi` kind: :func:`chain_pair_phi` (``cargs``: ``Cell._chain``)."""

@njit(cache=True)
def planar_pair_phi(q, k, args):  # pragma: no cover - compiled
    """Return the distance of end-effector pair ``k`` of a planar cell at ``q``.

    The arithmetic of :func:`~coavoid.model.cell_kernels.planar_cell_state` (its
    :func:`~coavoid.model.arms.planar.point_kinematics` end effectors and
    :func:`~coavoid.model.geometry.points.point_pair` distance), without the rest.

    Args:
        q: Stacked joint angles ``(N,)`` [rad].
        k: The pair.
        args: :meth:`~coavoid.model.cell.Cell.kernel_args`.

    Returns:
        ``phi_k`` [m].
    """
    offsets, lengths, bases, pair_arms = args[0], args[1], args[5], args[7]
    i, j = pair_arms[k, 0], pair_arms[k, 1]
    s, e = offsets[i], offsets[i + 1]
    p_i, _ = point_kinematics(q[s:e], lengths[s:e], bases[i], e - s - 1, lengths[e - 1])
    s, e = offsets[j], offsets[j + 1]
    p_j, _ = point_kinematics(q[s:e], lengths[s:e], bases[j], e - s - 1, lengths[e - 1])
    d = p_j - p_i
    return np.sqrt(np.sum(d * d))


@njit(cache=True)
def planar_sums_phi(q, k, args):  # pragma: no cover - compiled
    """Return the distance of end-effector pair ``k`` of a planar cell at ``q``.

    The fast kernel's arithmetic (:mod:`coavoid.sim.batch`): running angle sums and
    ``sqrt(dx^2 + dy^2)``.

    Args:
        q: Stacked joint angles ``(N,)`` [rad].
        k: The pair.
        args: :meth:`~coavoid.model.cell.Cell.kernel_args`.

    Returns:
        ``phi_k`` [m].
    """
    offsets, lengths, bases, pair_arms = args[0], args[1], args[5], args[7]
    ex = np.zeros(2)
    ey = np.zeros(2)
    for side in range(2):
        a = pair_arms[k, side]
        th = bases[a, 2]
        px = bases[a, 0]
        py = bases[a, 1]
        for j in range(offsets[a], offsets[a + 1]):
            th += q[j]
            px += lengths[j] * np.cos(th)
            py += lengths[j] * np.sin(th)
        ex[side] = px
        ey[side] = py
    return np.sqrt((ex[1] - ex[0]) ** 2 + (ey[1] - ey[0]) ** 2)


@njit(cache=True)
def pair_phi(kind, q, k, pargs, cargs):  # pragma: no cover - compiled
    """Return the distance of pair ``k`` at ``q`` by kind (``PHI_*``).

    Args:
        kind: ``PHI_PLANAR``, ``PHI_PLANAR_SUMS`` or ``PHI_CHAIN``.
        q: Stacked joint angles ``(N,)`` [rad].
        k: The pair.
        pargs: ``Cell.kernel_args()`` (the planar kinds), else ``None``.
        cargs: The chain tables (``PHI_CHAIN``), else ``None``.

    Returns:
        ``phi_k`` [m].
    """
    # numba prunes an ``is None`` test of an argument typed None: each specialization
    # keeps only its own geometry's distance
    if cargs is None:  # planar cells
        if pargs is not None:
            if kind == PHI_PLANAR_SUMS:
                return planar_sums_phi(q, k, pargs)
            return planar_pair_phi(q, k, pargs)
        return np.nan  # (no tables: not reached)
    return chain_pair_phi(q, k, cargs)


@njit(cache=True)
def _prim_ends(q, c, args):  # pragma: no cover - compiled
    """World end points ``(p0, p1)`` [m] of primitive ``c`` of a chain cell at ``q``."""
    offsets, kinds, prim0, planar, serial = args[0], args[1], args[2], args[4], args[5]
    prim_body, prim_a, prim_b = args[6], args[7], args[8]
    a = 0
    while prim0[a + 1] <= c:
        a += 1
    s, e = offsets[a], offsets[a + 1]
    lengths, p_bases = planar[0], planar[4]
    if kinds[a] == 0:
        if c == prim0[a]:  # the end effector, as PlanarArm.end_effector
            p, _ = point_kinematics(q[s:e], lengths[s:e], p_bases[a], e - s - 1,
                                    lengths[e - 1])
            return p, p.copy()
        Rm, o, _, _ = link_frames_kernel(q[s:e], lengths[s:e], p_bases[a])
    else:
        Rm, o, _, _ = serial_frames(q[s:e], serial[0][s:e], serial[1][s:e], serial[2][a])
    b = prim_body[c]
    p0 = np.zeros(3)
    p1 = np.zeros(3)
    for side in range(2):
        loc = prim_a[c] if side == 0 else prim_b[c]
        P = p0 if side == 0 else p1
        for i in range(3):  # as place_rates / serial_point
            P[i] = o[b, i] + Rm[b, i, 0] * loc[0] + Rm[b, i, 1] * loc[1] + Rm[b, i, 2] * loc[2]
    return p0, p1


@njit(cache=True)
def chain_pair_phi(q, k, args):  # pragma: no cover - compiled
    """Return the distance of pair ``k`` of a compiled-chain cell at ``q``.

    ``Cell.pair_rates(q, qd, [k])[0][0]`` for capsule and end-effector pairs: the
    primitives' end points, then ``segment_segment`` minus the radii.

    Args:
        q: Stacked joint angles ``(N,)`` [rad].
        k: The pair.
        args: The cell's chain tables (``Cell._chain``, the arguments of
            :func:`~coavoid.model.cell_kernels.chain_cell_state` after ``(q, qd)``).

    Returns:
        ``phi_k`` [m].
    """
    rad, pair_prims = args[9], args[10]
    a, b = pair_prims[k, 0], pair_prims[k, 1]
    a0, a1 = _prim_ends(q, a, args)
    b0, b1 = _prim_ends(q, b, args)
    dist = segment_segment(a0, a1, b0, b1)[0]
    return dist - rad[a] - rad[b]


@njit(cache=True)
def _phi_at(s, kind, pargs, cargs, k, q0, qd0, q1, qd1, dt):  # pragma: no cover - compiled
    """:func:`pair_phi` at the fraction ``s`` of a step, on its Hermite interpolant."""
    q, _ = hermite_state(q0, qd0, q1, qd1, dt, s)
    return pair_phi(kind, q, k, pargs, cargs)


@njit(cache=True)
def locate(kind, pargs, cargs, k, phi0, phi1, r, q0, qd0, q1, qd1, dt
           ):  # pragma: no cover - compiled
    """Locate pair ``k``'s minimum of ``phi`` on a step and its first crossing of ``r``.

    :func:`~coavoid.sim.steps.locate_between`, compiled, with
    ``phi_at(s)`` the :func:`pair_phi` of ``kind`` at the ``q`` of
    ``hermite_state(q0, qd0, q1, qd1, dt, s)``.

    Args:
        kind: The pair distance (``PHI_*``).
        pargs: Its planar tables (see :func:`pair_phi`).
        cargs: Its chain tables.
        k: The pair.
        phi0: Its distance at the step's start [m].
        phi1: Its distance at the step's end [m].
        r: Its collision radius [m].
        q0: Joint angles at the step's start ``(N,)`` [rad].
        qd0: Joint velocities there ``(N,)`` [rad/s].
        q1: Joint angles at its end ``(N,)`` [rad].
        qd1: Joint velocities there ``(N,)`` [rad/s].
        dt: The step [s].

    Returns:
        ``(s_min, phi_min, s_hit)`` as :func:`~coavoid.sim.steps.locate_between`.
    """
    n = BETWEEN_SUBSAMPLES
    ss = np.empty(n + 1)
    ph = np.empty(n + 1)
    for j in range(n + 1):
        ss[j] = j / n
    ph[0] = phi0
    ph[n] = phi1
    for j in range(1, n):
        ph[j] = _phi_at(ss[j], kind, pargs, cargs, k, q0, qd0, q1, qd1, dt)
    j_best = int(np.argmin(ph))
    s_min, phi_min = ss[j_best], ph[j_best]
    lo, hi = ss[max(j_best - 1, 0)], ss[min(j_best + 1, n)]
    g = 0.5 * (np.sqrt(5.0) - 1.0)
    a, b = hi - g * (hi - lo), lo + g * (hi - lo)
    fa = _phi_at(a, kind, pargs, cargs, k, q0, qd0, q1, qd1, dt)
    fb = _phi_at(b, kind, pargs, cargs, k, q0, qd0, q1, qd1, dt)
    while hi - lo > 1e-4:
        if fa < fb:
            hi, b, fb = b, a, fa
            a = hi - g * (hi - lo)
            fa = _phi_at(a, kind, pargs, cargs, k, q0, qd0, q1, qd1, dt)
        else:
            lo, a, fa = a, b, fb
            b = lo + g * (hi - lo)
            fb = _phi_at(b, kind, pargs, cargs, k, q0, qd0, q1, qd1, dt)
    if fa < phi_min:
        s_min, phi_min = a, fa
    if fb < phi_min:
        s_min, phi_min = b, fb
    first = -1
    for j in range(1, n + 1):
        if ph[j] <= r:
            first = j
            break
    if first >= 0 and ss[first] <= s_min:
        lo, hi = ss[first - 1], ss[first]
    elif phi_min <= r:
        lo = 0.0
        for j in range(n + 1):  # the largest sample before s_min above r
            if ss[j] < s_min and ph[j] > r:
                lo = ss[j]
        hi = s_min
    else:
        return s_min, phi_min, np.nan
    while hi - lo > BETWEEN_S_TOL:
        mid = 0.5 * (lo + hi)
        if _phi_at(mid, kind, pargs, cargs, k, q0, qd0, q1, qd1, dt) <= r:
            hi = mid
        else:
            lo = mid
    return s_min, phi_min, hi


@njit(cache=True)
def between(kind, pargs, cargs, phi0, speed0, phi1, speed1, r, q0, qd0, q1, qd1, dt, t0, located
            ):  # pragma: no cover - compiled
    """Look for ``phi = r`` between two samples, as :func:`~coavoid.sim.steps.between_samples`.

    The pairs :func:`~coavoid.sim.steps.suspect_pairs` picks are located with
    :func:`locate`; ``located`` is updated in place as the reference does.

    Args:
        kind: The pair distance (``PHI_*``, see :func:`pair_phi`).
        pargs: Its planar tables.
        cargs: Its chain tables.
        phi0: Pair distances at the step's start ``(P,)`` [m].
        speed0: Their speeds there ``(P,)`` [m/s] (``hypot(phidot, tangent qd)``).
        phi1: Pair distances at its end ``(P,)`` [m].
        speed1: Their speeds there ``(P,)`` [m/s].
        r: Collision radii ``(P,)`` [m].
        q0: Joint angles at the step's start ``(N,)`` [rad].
        qd0: Joint velocities there ``(N,)`` [rad/s].
        q1: Joint angles at its end ``(N,)`` [rad].
        qd1: Joint velocities there ``(N,)`` [rad/s].
        dt: The step [s].
        t0: The step's start [s].
        located: Per pair, the smallest located ``phi`` [m] and its time [s], ``(P, 2)``
            (``nan``: none); updated in place.

    Returns:
        ``(t, pair)`` of the earliest crossing of ``r`` in the step, ``(nan, -1)``: none.
    """
    t_hit = np.nan
    k_hit = -1
    for k in range(phi0.shape[0]):  # the pairs suspect_pairs picks, without its array
        if not is_suspect(phi0, speed0, phi1, speed1, r, dt, k):
            continue
        s_min, phi_min, s_hit = locate(kind, pargs, cargs, k, phi0[k], phi1[k], r[k], q0,
                                       qd0, q1, qd1, dt)
        if not phi_min >= located[k, 0]:  # smaller, or the first
            located[k, 0] = phi_min
            located[k, 1] = t0 + s_min * dt
        if np.isfinite(s_hit) and (k_hit < 0 or t0 + s_hit * dt < t_hit):
            t_hit = t0 + s_hit * dt
            k_hit = k
    return t_hit, k_hit


@njit(inline="always")
def any_suspect(phi0, speed0, phi1, speed1, r, dt):  # pragma: no cover - compiled
    """Return whether :func:`between` has a pair to locate (a suspect of ``suspect_pairs``).

    The screen alone, for the callers' loops: most steps have no suspect, and then the
    call of :func:`between` (its tables of arrays) is not needed.

    Args:
        phi0: Pair distances at the step's start ``(P,)`` [m].
        speed0: Their speeds there ``(P,)`` [m/s].
        phi1: Pair distances at its end ``(P,)`` [m].
        speed1: Their speeds there ``(P,)`` [m/s].
        r: Collision radii ``(P,)`` [m].
        dt: The step [s].

    Returns:
        True when some pair is a suspect.
    """
    for k in range(phi0.shape[0]):
        if is_suspect(phi0, speed0, phi1, speed1, r, dt, k):
            return True
    return False
