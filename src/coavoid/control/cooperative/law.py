"""The compiled cooperative law (paper eq. 11, generalised), written once.

The law and its certificate are those of ``docs/math.md`` (The law, Certificate).

:func:`law_into` is the whole law: the avoidance term of every pair, then per arm the
tracking, damping and robust terms and the deadlock perturbation, and the certificate
``V``, ``Vdot`` (the module docstring of :mod:`coavoid.control.cooperative.controller`
gives the math; each term is a function of :mod:`coavoid.control.cooperative.terms`).  It
writes into preallocated arrays and is inlined (``inline="always"``) into two kinds of
callers:

* :func:`law_blas`, the reference, compiled once: :func:`control_law` (which allocates
  the outputs, for the reference simulator), :func:`control_law_packed` (what
  :class:`~coavoid.control.cooperative.controller.CooperativeController` and the
  compiled adaptive integrator evaluate) and the compiled engine's reference kernels call
  it;
* the allocation-free closed loops (:mod:`coavoid.sim.fused`, the compiled step of
  :mod:`coavoid.control.cooperative.fast_step`), which evaluate it on their own
  workspaces, four times per RK4 step; each is its own copy (a call through the three
  named tuples costs a reference-count update per array, about a microsecond).

A change to a term is made here (or in ``terms``) once and serves both.  The one thing
the two callers do differently is the order of the few dot products (``blas``: numpy's
BLAS dot in the reference, a plain sum in the fused core; see
:func:`~coavoid.control.cooperative.terms.dot`), so each gives the numbers it always gave.

Inputs are grouped in three named tuples that numba passes as they are:
:class:`LawParams` (the controller, built once), :class:`LawState` (what the law reads of
the robot at one instant) and :class:`LawWork` (outputs and scratch).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from coavoid.control.cooperative.terms import (
    apf_potential,
    apf_potential_derivative,
    avoidance_potential,
    avoidance_potential_derivative,
    dot,
    orthogonal_direction_into,
    paper_distance_rate,
    robust_term_component,
    tracking_potential_of_norm,
    tracking_torque_component,
    velocity_weight,
)
from coavoid.model.cell_kernels import max_block

# --- codes ------------------------------------------------------------------------------

KIND_COOPERATIVE = 0
"""The paper's relative-velocity weight ``W`` (index in ``CLOSED_FORM_KINDS``)."""
KIND_NONE = 1
"""No avoidance term."""
KIND_DISTANCE_ONLY = 2
"""The same barrier with ``W = delta`` always."""
KIND_APF = 3
"""Khatib's FIRAS potential."""
KIND_COOPERATIVE_PAPER_RATE = 4
"""The cooperative weight read from the paper's own rate ``dphi/dq_i (qd_i - qd_j)``, one
``W`` per arm of the pair (Correction 1 undone; option ``phidot_form = "paper"``)."""

DETECTOR_STALL = 0
"""Deadlock detector ``stall`` (index in ``DEADLOCK_DETECTORS``)."""
DETECTOR_PAPER = 1
"""Deadlock detector ``paper``."""

BRANCH_NATURAL = -1
"""Per pair: ``W`` by its own rule (approaching or receding from the sign of ``phidot``)."""
BRANCH_RECEDING = 0
"""Per pair: ``W`` on its receding branch, whatever the sign of ``phidot``."""
BRANCH_APPROACHING = 1
"""Per pair: ``W = delta - phidot`` (approaching branch)."""
BRANCH_GIVEN = 2
"""Per pair: ``W = w_given`` (the Filippov equivalent weight while sliding on ``phidot = 0``)."""

# --- packed parameters --------------------------------------------------------------------

(ARM_KP, ARM_MUO, ARM_RHO, ARM_RHOEPS, ARM_MUEPS, ARM_KEPS, ARM_SSPEED, ARM_SERR,
 ARM_SDWELL, ARM_SFILTER) = range(10)
ARM_GAINS = ("k_p", "mu_o", "rho", "rho_eps", "mu_eps", "k_eps", "stall_speed",
             "stall_error", "stall_dwell", "stall_filter")
"""The :class:`~coavoid.control.gains.ArmGains` fields in the rows ``ARM_*`` of
:attr:`LawParams.arm`, in order."""
PAIR_R, PAIR_RMAX, PAIR_KA, PAIR_DELTA, PAIR_ETA, PAIR_WEPS = range(6)
N_PAIR_ROWS = 6

# rows of LawWork.scratch (per-arm vectors of length m_max)
S_ERR, S_RAW, S_RAWN, S_DIR, S_W1, S_W2, S_W3, S_W4 = range(8)
N_SCRATCH = 8


class LawParams(NamedTuple):
    """The compiled law's parameters (one controller; built once, read-only).

    N joints, A arms, P pairs.

    Attributes:
        kind: Code ``KIND_*``.
        reading: Code ``READING_*`` of :mod:`coavoid.control.cooperative.terms`.
        detector: Code ``DETECTOR_*``.
        offsets: The first joint of each arm and N last, ``(A + 1,)``.
        pair_arms: The arms of each pair, ``(P, 2)``.
        q_goal: The goals ``q^d`` [rad], ``(N,)``.
        k_v: The damping per joint [N m s/rad], ``(N,)``.
        arm: The per-arm gains in rows ``ARM_*`` (fields :data:`ARM_GAINS`), ``(10, A)``.
        pair: The per-pair ``r`` [m], ``R`` [m], ``k_a``, ``delta`` [m/s], ``eta``,
            ``w_eps`` [m/s] in rows ``PAIR_*``, ``(6, P)``.
    """

    kind: int
    reading: int
    detector: int
    offsets: np.ndarray
    pair_arms: np.ndarray
    q_goal: np.ndarray
    k_v: np.ndarray
    arm: np.ndarray
    pair: np.ndarray


class LawState(NamedTuple):
    """What the law reads of the robot at one instant.

    The fields of :class:`~coavoid.model.cell.State` it uses (N joints, P pairs).

    Attributes:
        q: Joint angles [rad], ``(N,)``.
        qd: Joint velocities [rad/s], ``(N,)``.
        M: Block-diagonal inertia matrix [kg m^2], ``(N, N)``.
        phi: Pair distances [m], ``(P,)``.
        grad: Pair rows ``g_k = dphi_k/dq`` over all joints [m/rad], ``(P, N)``.
        phidot: Pair rates ``grad @ qd`` [m/s], ``(P,)``.
        tangent: Tie-break rows of the perturbation's direction, ``(P, N)``.
    """

    q: np.ndarray
    qd: np.ndarray
    M: np.ndarray
    phi: np.ndarray
    grad: np.ndarray
    phidot: np.ndarray
    tangent: np.ndarray


class LawWork(NamedTuple):
    """The law's outputs (overwritten by :func:`law_into`) and its scratch.

    Per joint (N,): ``u`` (the total), ``u_o``, ``u_a``, ``u_d``, ``u_eps``; per pair (P,):
    ``W``, ``Va``, ``dVa``, ``coef`` (``u_a = -sum_k coef_k g_k^T``); ``eps_amp`` (A,)
    the perturbation amplitude per arm; ``zdot`` the rate of the controller states;
    ``tmp`` (N,) and ``scratch`` (``N_SCRATCH``, largest arm) are scratch.
    """

    u: np.ndarray
    u_o: np.ndarray
    u_a: np.ndarray
    u_d: np.ndarray
    u_eps: np.ndarray
    W: np.ndarray
    Va: np.ndarray
    dVa: np.ndarray
    coef: np.ndarray
    eps_amp: np.ndarray
    zdot: np.ndarray
    tmp: np.ndarray
    scratch: np.ndarray


@njit(inline="always")
def z_base(first_joint, arm):  # pragma: no cover - compiled
    """Return the index in ``z`` of the states of arm ``arm``: ``2 s + 6 a``.

    ``s`` is the arm's first joint ``first_joint`` (see
    ``CooperativeController.n_internal``).

    Args:
        first_joint (int): The arm's first joint ``s``.
        arm (int): The arm's index ``a``.

    Returns:
        index (int): ``2 s + 6 a``.
    """
    return 2 * first_joint + 6 * arm


@njit(cache=True)
def law_work(offsets, n_pairs, n_internal):  # pragma: no cover - compiled
    """Return a fresh :class:`LawWork` for a cell with joint ``offsets`` and ``n_pairs`` pairs.

    Args:
        offsets (ndarray): The first joint of each arm and N last, ``(A + 1,)``.
        n_pairs (int): The pairs P.
        n_internal (int): The controller states.

    Returns:
        work (LawWork): Zeroed outputs and scratch.
    """
    n = offsets[-1]
    n_arms = offsets.shape[0] - 1
    m_max = max_block(offsets)
    return LawWork(np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n), np.zeros(n),
                   np.zeros(n_pairs), np.zeros(n_pairs), np.zeros(n_pairs), np.zeros(n_pairs),
                   np.zeros(n_arms), np.zeros(n_internal), np.zeros(n),
                   np.zeros((N_SCRATCH, m_max)))


@njit(inline="always")
def _segment_dot(a, b, s, e, blas):  # pragma: no cover - compiled
    """Return ``a[s:e]^T b[s:e]`` (:func:`~coavoid.control.cooperative.terms.dot`).

    Array views only on the BLAS path.
    """
    if blas:
        return dot(a[s:e], b[s:e], True)
    acc = 0.0
    for j in range(s, e):
        acc += a[j] * b[j]
    return acc


@njit(inline="always")
def law_into(p, s, z, d, branch, w_given, blas, w):  # pragma: no cover - compiled
    """Evaluate the law (paper eq. 11, generalised) and its certificate into ``w``.

    Per pair ``k`` (paper eqs. 8-9, 12; ``W`` by ``branch`` and the kind), then per arm
    ``i`` with ``e_i = q_i - q^d_i`` (the goal plus its detour offset in ``z``):

    .. math::

        u_a  = −Σ_k k_a,k W_k V_a'(φ_k) g_kᵀ        (apf: −Σ_k U'(φ_k) g_kᵀ)
        u_i  = u_o,i(e_i) + u_a,i − K_v,i q̇_i + u_d,i + u_ε,i
        V    = Σ_i [P_i(e_i) + ½ q̇_iᵀ M_i q̇_i] + Σ_k δ_k k_a,k V_a(φ_k)
        V̇    = −Σ_i q̇_iᵀ K_v,i q̇_i + Σ_i q̇_iᵀ (u_d,i + d_i) + Σ_i q̇_iᵀ u_ε,i
               + Σ_k k_a,k (δ_k − W_k) V_a'(φ_k) φ̇_k

    The barrier term of ``V`` is ``Σ_k U_k`` for apf, none for none; the last sum of ``V̇``
    is for the cooperative kind only (see ``docs/math.md``, Certificate).  The
    perturbation ``u_eps = mu_eps a_i`` times its direction (norm at most 1; ``stall`` or
    ``paper`` detector, as in :mod:`coavoid.control.cooperative.controller`); ``zdot``
    gets the rates of the ``stall`` detector's filter and timer.

    Args:
        p (LawParams): The controller's parameters.
        s (LawState): The robot at this instant.
        z (ndarray): Controller states, ``(n_internal,)``.
        d (ndarray): Disturbance [N m], ``(N,)``, for ``Vdot`` only.
        branch (ndarray): Branch code ``BRANCH_*`` per pair (int64), ``(P,)``.
        w_given (ndarray): Weights [m/s] of the pairs in ``BRANCH_GIVEN``, ``(P,)``.
        blas (bool): The dot products' order (:func:`~coavoid.control.cooperative.terms.dot`).
        w (LawWork): Outputs and scratch, overwritten.

    Returns:
        certificate (tuple): ``(V, Vdot)``, the certificate [J] and its rate [W].
    """
    # (no local names for the arrays of p, s, w: an array bound to a name that lives
    # across loops costs numba a reference-count increment and decrement per call,
    # which the fused core, four evaluations per RK4 step, pays in full; a field read in
    # place is a temporary whose count numba prunes)
    kind = p.kind
    n = s.q.shape[0]
    n_arms = p.offsets.shape[0] - 1
    n_pairs = s.phi.shape[0]
    V = 0.0
    Vdot = 0.0
    for j in range(n):
        w.u_a[j] = 0.0
        w.u_eps[j] = 0.0
    # --- avoidance (per pair) ----------------------------------------------------------
    for k in range(n_pairs):
        r, R = p.pair[PAIR_R, k], p.pair[PAIR_RMAX, k]
        k_a, delta = p.pair[PAIR_KA, k], p.pair[PAIR_DELTA, k]
        Va = avoidance_potential(s.phi[k], r, R)
        dVa = avoidance_potential_derivative(s.phi[k], r, R)
        Wk = 0.0
        coef = 0.0
        if kind == KIND_COOPERATIVE:
            bk = branch[k]
            if bk == BRANCH_NATURAL:
                Wk = velocity_weight(s.phidot[k], delta, p.pair[PAIR_WEPS, k])
            elif bk == BRANCH_APPROACHING:
                Wk = delta - s.phidot[k]
            elif bk == BRANCH_GIVEN:  # sliding: Filippov equivalent weight, given
                Wk = w_given[k]
            else:  # BRANCH_RECEDING
                Wk = velocity_weight(max(s.phidot[k], 1e-300), delta, p.pair[PAIR_WEPS, k])
            coef = k_a * Wk * dVa if dVa != 0.0 else 0.0
            V += delta * k_a * Va if Va != 0.0 else 0.0
            if dVa != 0.0:
                Vdot += k_a * (delta - Wk) * dVa * s.phidot[k]
        elif kind == KIND_DISTANCE_ONLY:
            Wk = delta
            coef = k_a * delta * dVa if dVa != 0.0 else 0.0
            V += delta * k_a * Va if Va != 0.0 else 0.0
        elif kind == KIND_APF:
            U = apf_potential(s.phi[k], r, R, p.pair[PAIR_ETA, k])
            dU = apf_potential_derivative(s.phi[k], r, R, p.pair[PAIR_ETA, k])
            coef = dU if dU != 0.0 else 0.0
            V += U if U != 0.0 else 0.0
        elif kind == KIND_COOPERATIVE_PAPER_RATE:  # the paper's W_ij and W_ji, each its own
            ai, aj = p.pair_arms[k, 0], p.pair_arms[k, 1]
            si, sj = p.offsets[ai], p.offsets[aj]
            m = p.offsets[ai + 1] - si
            Wk = velocity_weight(paper_distance_rate(s.grad, s.qd, k, si, sj, m), delta,
                                 p.pair[PAIR_WEPS, k])
            Wj = velocity_weight(paper_distance_rate(s.grad, s.qd, k, sj, si, m), delta,
                                 p.pair[PAIR_WEPS, k])
            V += delta * k_a * Va if Va != 0.0 else 0.0
            if dVa != 0.0:  # u_a here (coef stays 0); Vdot with each arm's own W
                rate_i = 0.0
                rate_j = 0.0
                for j in range(m):
                    w.u_a[si + j] -= k_a * Wk * dVa * s.grad[k, si + j]
                    w.u_a[sj + j] -= k_a * Wj * dVa * s.grad[k, sj + j]
                    rate_i += s.grad[k, si + j] * s.qd[si + j]
                    rate_j += s.grad[k, sj + j] * s.qd[sj + j]
                Vdot += k_a * dVa * ((delta - Wk) * rate_i + (delta - Wj) * rate_j)
        w.Va[k] = Va
        w.dVa[k] = dVa
        w.W[k] = Wk
        w.coef[k] = coef
    for k in range(n_pairs):
        ck = w.coef[k]
        if ck != 0.0:
            for j in range(n):
                w.u_a[j] -= ck * s.grad[k, j]
    for j in range(w.zdot.shape[0]):
        w.zdot[j] = 0.0
    # --- per arm: tracking, damping, robust term, perturbation ---------------------------
    for a in range(n_arms):
        st = p.offsets[a]
        e = p.offsets[a + 1]
        m = e - st
        zb = z_base(st, a)  # this arm's controller states
        k_p, mu_o = p.arm[ARM_KP, a], p.arm[ARM_MUO, a]
        ne2 = 0.0
        for j in range(m):  # goal + detour offset
            ej = s.q[st + j] - p.q_goal[st + j] - z[zb + m + 1 + j]
            w.scratch[S_ERR, j] = ej
            ne2 += ej * ej
        ne = np.sqrt(ne2)
        for j in range(m):
            w.u_o[st + j] = tracking_torque_component(w.scratch[S_ERR, j], ne, k_p, mu_o,
                                                      p.reading)
        V += tracking_potential_of_norm(ne, k_p, mu_o, p.reading)
        for i in range(st, e):
            for j in range(st, e):
                V += 0.5 * s.qd[i] * s.M[i, j] * s.qd[j]
        sp2 = 0.0
        for j in range(st, e):
            sp2 += s.qd[j] * s.qd[j]
        speed = np.sqrt(sp2)
        damp = 0.0
        for j in range(m):
            ud = robust_term_component(s.qd[st + j], speed, p.arm[ARM_RHO, a],
                                       p.arm[ARM_RHOEPS, a])
            w.u_d[st + j] = ud
            damp += p.k_v[st + j] * s.qd[st + j] * s.qd[st + j]  # diagonal K_v: a gain per joint
            w.tmp[st + j] = ud + d[st + j]
        Vdot += -damp + _segment_dot(s.qd, w.tmp, st, e, blas)
        w.eps_amp[a] = 0.0
        mu_eps = p.arm[ARM_MUEPS, a]
        if mu_eps <= 0.0:
            continue
        # geometric tie-break direction from every engaged pair of this arm
        # (weights -V_a'(phi_k) >= 0; inside a collision set V_a' = -inf, and the weights'
        # limit as phi_k -> r_k+ is used: equal weights on the pairs inside, 0 elsewhere)
        for j in range(m):
            w.scratch[S_RAW, j] = 0.0
            w.scratch[S_DIR, j] = 0.0
        engaged = False
        inside = False
        for k in range(n_pairs):
            if (p.pair_arms[k, 0] == a or p.pair_arms[k, 1] == a) \
                    and s.phi[k] < p.pair[PAIR_RMAX, k]:
                engaged = True
                if np.isinf(w.dVa[k]):
                    inside = True
        for k in range(n_pairs):
            if (p.pair_arms[k, 0] == a or p.pair_arms[k, 1] == a) \
                    and s.phi[k] < p.pair[PAIR_RMAX, k]:
                if inside:
                    wk = 1.0 if np.isinf(w.dVa[k]) else 0.0
                else:
                    wk = -w.dVa[k]
                for j in range(m):
                    w.scratch[S_RAW, j] += wk * s.tangent[k, st + j]
        amp = 0.0
        active = False
        if p.detector == DETECTOR_STALL:  # filtered speed and dwell timer
            dwell = p.arm[ARM_SDWELL, a]
            sig2 = 0.0
            for j in range(m):
                w.zdot[zb + j] = (s.qd[st + j] - z[zb + j]) / p.arm[ARM_SFILTER, a]
                sig2 += z[zb + j] * z[zb + j]
            c = z[zb + m]
            stalled = engaged and np.sqrt(sig2) < p.arm[ARM_SSPEED, a] and ne > p.arm[ARM_SERR, a]
            if stalled:
                w.zdot[zb + m] = 1.0 if c < 2.0 * dwell else 0.0
            else:
                w.zdot[zb + m] = -c / dwell
            amp = min(max((c - dwell) / dwell, 0.0), 1.0)
            nr2 = 0.0
            for j in range(m):
                nr2 += w.scratch[S_RAW, j] * w.scratch[S_RAW, j]
            nraw = np.sqrt(nr2)
            if amp > 0.0 and nraw > 0.0:
                for j in range(m):
                    w.scratch[S_RAWN, j] = w.scratch[S_RAW, j] / nraw
                active = True
        else:  # DETECTOR_PAPER: u_a != 0, |u_o + u_a| <= k_eps, u_a anti-parallel to qd
            na2 = 0.0
            tot2 = 0.0
            for j in range(m):
                na2 += w.u_a[st + j] * w.u_a[st + j]
                tj = w.u_o[st + j] + w.u_a[st + j]
                tot2 += tj * tj
            na = np.sqrt(na2)
            if na > 0.0:
                ua_qd = _segment_dot(w.u_a, s.qd, st, e, blas)
                # u_a anti-parallel to qd (cosine within 1e-3), or qd = 0 (< 1e-6 rad/s)
                aligned = speed < 1e-6 or ua_qd <= -(1.0 - 1e-3) * na * speed
                if np.sqrt(tot2) <= p.arm[ARM_KEPS, a] and aligned:
                    amp = 1.0
                    active = True
                    if m == 2:  # planar_rotation_direction: Phi(pi/2) u_a/|u_a|
                        w.scratch[S_RAWN, 0] = -w.u_a[st + 1] / na
                        w.scratch[S_RAWN, 1] = w.u_a[st] / na
                    else:
                        nr2 = 0.0
                        for j in range(m):
                            nr2 += w.scratch[S_RAW, j] * w.scratch[S_RAW, j]
                        nraw = np.sqrt(nr2)
                        for j in range(m):
                            w.scratch[S_RAWN, j] = w.scratch[S_RAW, j] / nraw \
                                if nraw > 0.0 else w.scratch[S_RAW, j]
        if active:  # (array views only here: the perturbation is rarely on)
            sc = w.scratch
            orthogonal_direction_into(sc[S_RAWN, :m], w.u_a[st:e], s.qd[st:e], sc[S_DIR, :m],
                                      sc[S_W1, :m], sc[S_W2, :m], sc[S_W3, :m], sc[S_W4, :m],
                                      blas)
        w.eps_amp[a] = amp
        for j in range(m):
            w.u_eps[st + j] = mu_eps * amp * w.scratch[S_DIR, j]
        Vdot += _segment_dot(s.qd, w.u_eps, st, e, blas)
    for j in range(n):
        w.u[j] = w.u_o[j] + w.u_a[j] + (-p.k_v[j] * s.qd[j]) + w.u_d[j] + w.u_eps[j]
    return V, Vdot


@njit(cache=True, nogil=True)
def law_blas(p, s, z, d, branch, w_given, w):  # pragma: no cover - compiled
    """Evaluate :func:`law_into` with BLAS dot products into ``w`` (the reference's law).

    One compiled copy of the law for every caller that is not an allocation-free loop
    (each inlined copy costs a quarter of a minute of compile).

    Args:
        p (LawParams): The controller's parameters.
        s (LawState): The robot at this instant.
        z (ndarray): Controller states, ``(n_internal,)``.
        d (ndarray): Disturbance [N m], ``(N,)``, for ``Vdot`` only.
        branch (ndarray): Branch code ``BRANCH_*`` per pair (int64), ``(P,)``.
        w_given (ndarray): Weights [m/s] of the pairs in ``BRANCH_GIVEN``, ``(P,)``.
        w (LawWork): Outputs and scratch, overwritten.

    Returns:
        certificate (tuple): ``(V, Vdot)``.
    """
    return law_into(p, s, z, d, branch, w_given, True, w)


@njit(cache=True)
def control_law(p, s, z, d, branch, w_given):  # pragma: no cover - compiled
    """Evaluate the law (:func:`law_into`, BLAS dot products) into new arrays.

    Args:
        p (LawParams): The controller's parameters.
        s (LawState): The robot at this instant.
        z (ndarray): Controller states, ``(n_internal,)``.
        d (ndarray): Disturbance [N m], ``(N,)``, for ``Vdot`` only.
        branch (ndarray): Branch code ``BRANCH_*`` per pair (int64), ``(P,)``.
        w_given (ndarray): Weights [m/s] of the pairs in ``BRANCH_GIVEN``, ``(P,)``.

    Returns:
        outputs (tuple): ``(u, u_o, u_a, u_d, u_eps, W, Va, dVa, V, Vdot, zdot, eps_amp)``,
            the fields of :class:`~coavoid.control.base.ControlOutput` in order.
    """
    w = law_work(p.offsets, s.phi.shape[0], z.shape[0])
    V, Vdot = law_blas(p, s, z, d, branch, w_given, w)
    return (w.u, w.u_o, w.u_a, w.u_d, w.u_eps, w.W, w.Va, w.dVa, V, Vdot, w.zdot,
            w.eps_amp)


# --- the packed entry point (one call from Python with few, plain arguments) ----------

PACK_HEAD = 5
"""Leading entries of :func:`pack_law`'s integer array: kind, reading, detector, A, P."""


def pack_law(p: LawParams) -> tuple[np.ndarray, np.ndarray]:
    """Pack ``p`` into one integer and one float array for :func:`control_law_packed`.

    Numba unboxes a named tuple of arrays field by field in Python (tens of microseconds a
    call); two plain arrays cost a fraction of one.

    Args:
        p: The law's parameters.

    Returns:
        ``(ints, floats)``: ``[kind, reading, detector, A, P, offsets (A + 1),
            pair_arms (2 P)]`` (int64) and ``[q_goal (N), k_v (N), arm (10 A),
            pair (6 P)]`` (float64).
    """
    n_arms = p.offsets.shape[0] - 1
    n_pairs = p.pair_arms.shape[0]
    ints = np.concatenate((np.array([p.kind, p.reading, p.detector, n_arms, n_pairs]),
                           p.offsets, p.pair_arms.ravel())).astype(np.int64)
    floats = np.concatenate((p.q_goal, p.k_v, p.arm.ravel(), p.pair.ravel())).astype(float)
    return ints, floats


def packed_sizes(n_dof: int, n_pairs: int, n_internal: int, n_arms: int) -> tuple[int, ...]:
    """Return the layout of :func:`control_law_packed`'s output array.

    Args:
        n_dof: Joints N.
        n_pairs: Pairs P.
        n_internal: Controller states.
        n_arms: Arms A.

    Returns:
        The starts of ``u, u_o, u_a, u_d, u_eps`` (N each), ``W, Va, dVa`` (P each),
            ``zdot`` (``n_internal``), ``eps_amp`` (A), and the total length, in order.
    """
    starts = [0]
    for m in (n_dof,) * 5 + (n_pairs,) * 3 + (n_internal, n_arms):
        starts.append(starts[-1] + m)
    return tuple(starts)


@njit(cache=True)
def control_law_packed(ints, floats, q, qd, M, phi, grad, phidot, tangent, z, d, branch,
                       w_given, out):  # pragma: no cover - compiled
    """Evaluate the law as :func:`control_law` does, from packed parameters, into ``out``.

    The same arithmetic in the same order (:func:`law_into`, BLAS dot products), so the
    same numbers to the last bit.

    Args:
        ints (ndarray): Integer parameters (:func:`pack_law`).
        floats (ndarray): Float parameters (:func:`pack_law`).
        q (ndarray): Joint angles [rad], ``(N,)``.
        qd (ndarray): Joint velocities [rad/s], ``(N,)``.
        M (ndarray): Inertia matrix [kg m^2], ``(N, N)``.
        phi (ndarray): Pair distances [m], ``(P,)``.
        grad (ndarray): Pair rows [m/rad], ``(P, N)``.
        phidot (ndarray): Pair rates [m/s], ``(P,)``.
        tangent (ndarray): Tie-break rows, ``(P, N)``.
        z (ndarray): Controller states, ``(n_internal,)``.
        d (ndarray): Disturbance [N m], ``(N,)``, for ``Vdot`` only.
        branch (ndarray): Branch code ``BRANCH_*`` per pair (int64), ``(P,)``.
        w_given (ndarray): Weights [m/s] of the pairs in ``BRANCH_GIVEN``, ``(P,)``.
        out (ndarray): Output, ``(5 N + 3 P + n_internal + A,)`` in the layout of
            :func:`packed_sizes`, overwritten.

    Returns:
        certificate (tuple): ``(V, Vdot)``.
    """
    n_arms, n_pairs = ints[3], ints[4]
    n = q.shape[0]
    o = PACK_HEAD + n_arms + 1
    f_arm = 2 * n
    f_pair = f_arm + len(ARM_GAINS) * n_arms
    p = LawParams(ints[0], ints[1], ints[2], ints[PACK_HEAD:o],
                  ints[o:o + 2 * n_pairs].reshape((n_pairs, 2)), floats[:n], floats[n:f_arm],
                  floats[f_arm:f_pair].reshape((len(ARM_GAINS), n_arms)),
                  floats[f_pair:f_pair + N_PAIR_ROWS * n_pairs].reshape((N_PAIR_ROWS, n_pairs)))
    s = LawState(q, qd, M, phi, grad, phidot, tangent)
    m_max = max_block(p.offsets)
    nz = z.shape[0]
    b = 5 * n + 3 * n_pairs
    w = LawWork(out[:n], out[n:2 * n], out[2 * n:3 * n], out[3 * n:4 * n], out[4 * n:5 * n],
                out[5 * n:5 * n + n_pairs], out[5 * n + n_pairs:5 * n + 2 * n_pairs],
                out[5 * n + 2 * n_pairs:b], np.zeros(n_pairs), out[b + nz:b + nz + n_arms],
                out[b:b + nz], np.zeros(n), np.zeros((N_SCRATCH, m_max)))
    return law_blas(p, s, z, d, branch, w_given, w)
