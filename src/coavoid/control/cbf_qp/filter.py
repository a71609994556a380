"""The mathematics of the CBF-QP safety filter (``controller.kind = "cbf-qp"``).

The nominal torque, the barrier rows and the quadratic problem they make, in compiled
kernels; the solvers are in :mod:`coavoid.control.cbf_qp.solvers`, the controller in
:mod:`coavoid.control.cbf_qp.controller`.  The same text with the measurements is in
``docs/baselines.md``.

Plant, gravity compensated exactly (see ``docs/math.md``, Plant; ``d`` a known
disturbance, 0 unless given)::

    M(q) qdd + h(q, qd) = u + d,      h = C(q, qd) qd,      (the plant adds G to u)

Nominal torque.  The same tracking torque as the closed-form law (same ``k_p`` reading,
same saturation ``mu_o``, :func:`~coavoid.control.cooperative.terms.tracking_torque`) and the same
damping (``K_v`` = ``k_v I`` or the diagonal ``k_v_joints`` per arm)::

    u_nom = u_o(q) - K_v qd

Barrier rows.  Every pair ``k`` with ``phi_k < R_k`` (the detection radius of the
closed-form law, so both controllers use the same information) gets one row of the
exponential (high-order) CBF of relative degree two on ``h_k = phi_k - r_k - margin``
(``margin = 0`` by default: the barrier is the collision set itself)::

    psi1_k = phidot_k + alpha1 h_k
    psi2_k = phiddot_k + (alpha1 + alpha2) phidot_k + alpha1 alpha2 h_k  >=  0
    phiddot_k = g_k qdd + gdot_k qd,        qdd = M^-1 (u + d - h)

which is linear in ``u``::

    (g_k M^-1) u  >=  g_k M^-1 (h - d) - gdot_k qd - (alpha1 + alpha2) phidot_k
                      - alpha1 alpha2 h_k

``g_k`` is the pair's gradient row over all stacked joints (``State.grad``).  The
curvature term ``gdot_k qd = qd^T (d^2 phi_k/dq^2) qd`` is

* analytic for end-effector points of planar arms (``curvature = "analytic"``, the
  paper example): with ``d = p_j - p_i``, ``n = d/phi``,
  ``gdot qd = n^T (Jdot_j qd_j - Jdot_i qd_i) + (|ddot|^2 - (n^T ddot)^2) / phi``, where
  ``Jdot qd = -sum_l l_l w_l^2 (cos th_l, sin th_l)`` (``w_l`` the absolute angular rate of
  link ``l``) and ``ddot = J_j qd_j - J_i qd_i``;
* exact for capsule and end-effector pairs on compiled chains (planar arms or revolute
  URDF chains, no convex meshes; ``curvature = "analytic"``, e.g. two Pandas with
  capsules): the witness points' material accelerations at ``qdd = 0`` and the sliding of
  the witnesses along their segments (envelope theorem), in
  :mod:`coavoid.control.cbf_qp.curvature`;
* a central difference of ``phidot`` along ``qd`` for every other geometry
  (``curvature = "central"``; convex meshes, arms without a compiled chain)::

      gdot qd ~ (phidot(q + e qd, qd) - phidot(q - e qd, qd)) / (2 e),   e = s/|qd|

  with ``s = fd_step`` = 1e-5 rad of joint motion, which balances an ``O(s^2)``
  truncation error against the rounding error ``~1e-16/s`` (both ~1e-10 relative).  It
  costs two extra evaluations of the pairs' kinematics (:meth:`Cell.pair_rates`: no
  dynamics, only the row pairs), timed as part of the filter's step.  It is exact up to
  ``O(s^2)`` where ``phi`` is twice differentiable.  Segment distances (a witness point
  moving from a segment's interior onto an end point) and convex-mesh distances (the
  closest features of the two hulls changing) are only piecewise C^2: within ``e`` of a
  switch the difference blends the two one-sided curvatures, like the Filippov
  convexification of a switching system.  Where the closest features are not unique
  (parallel faces) even ``phidot`` may jump, and the difference quotient is then
  meaningless for that one step.

``auto`` picks ``analytic`` where it exists (planar cells with end-effector pairs, or
compiled chains without convex meshes), else ``central``.

Safety of the rows.  If ``psi2_k >= 0`` holds from a state with ``h_k > 0`` and
``psi1_k >= 0``, then ``psi1_k`` and ``h_k`` stay non-negative (each is a first-order
CBF of the next).  Rows exist only inside ``R``, so the guarantee needs ``psi1_k >= 0`` when
a pair enters, i.e. an approach speed ``-phidot_k <= alpha1 (R_k - r_k)`` at ``phi_k = R_k``;
otherwise ``psi1`` only recovers at rate ``alpha2`` and ``h`` may dip below zero.  Calls
where some row has ``psi1 < -PSI1_TOL`` say so in ``info``.  The same happens when
``phidot`` itself jumps (capsule or mesh pairs whose closest points are not unique).

Boundary.  Where the nominal torque keeps pushing a pair together (a deadlock: goals
through each other), the active row makes ``h`` decay like ``exp(-alpha t)``: the arms
settle *on* the barrier, ``phi -> r + margin``, not at a positive clearance as under the
closed-form law (whose barrier is infinite at r).  With ``margin = 0`` a rounding error or
a jump of ``phidot`` then ends such a run as a collision (measured on the two-Panda
crossing: docs/baselines.md); a margin of a millimetre absorbs it.

QP.  With ``delta = u - u_nom`` and the rows normalised to unit length (``a_k = g_k M^-1 /
|g_k M^-1|``)::

    minimise  1/2 delta^T H delta    s.t.   a_k delta >= c_k = -psi2_k(u_nom) / |g_k M^-1|,
                                            -tau - u_nom <= delta <= tau - u_nom

with ``H = I`` (``weight = "identity"``, the least torque change) or ``H = M^-1``
(``"inverse-inertia"``: Gauss's least constraint, the least change of acceleration in the
kinetic-energy metric).  ``tau`` (``torque_limit``, per joint, ``inf``: none) bounds the
controller's torque ``u``, which excludes the gravity compensation the plant adds: the
actuators deliver ``u + G``.  When every row is slack at ``u_nom`` (all ``c_k <= 0``) and
``u_nom`` is within the limits, no solver is called and ``u = u_nom`` exactly.

Certificate.  ``V = sum_i P_i(q_i) + 1/2 qd^T M qd`` (tracking potential and kinetic
energy, no barrier term).  With gravity compensated and ``qd^T (Mdot/2 - C) qd = 0``::

    Vdot = -u_o^T qd + qd^T (u + d - h) + 1/2 qd^T Mdot qd = qd^T (u - u_o + d)
         = -qd^T K_v qd + qd^T (u - u_nom) + qd^T d

The filter's correction can inject energy (``qd^T (u - u_nom) > 0``), so ``V`` may rise:
there is no Lyapunov guarantee of convergence, and deadlocks are possible.
``ControlOutput.Va`` holds the barriers ``h_k = phi_k - r_k - margin``, ``dVa`` their rates
``phidot_k``; ``W``, ``u_d``, ``u_eps`` are zero.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from coavoid.control.cooperative.terms import tracking_potential, tracking_torque

__all__ = ["FD_STEP", "PSI1_TOL", "QpProblem", "filter_problem", "planar_tip_curvature"]

PSI1_TOL = 1e-6
"""m/s: rows with ``psi1 < -PSI1_TOL`` are reported (riding the boundary ``h = 0`` leaves
``psi1`` at round-off level, which is not an entry too fast)."""
FD_STEP = 1e-5
"""rad: the joint-space length ``s = e |qd|`` of the central difference of ``phidot``."""


@njit(cache=True)
def _nominal(q, qd, q_goal, M, offsets, k_p, mu_o, k_v, reading
             ):  # pragma: no cover - compiled
    """Return ``(u_o, u_nom, V)``.

    The tracking torque, the nominal torque ``u_o - K_v qd`` and
    ``V = sum_i P_i + 1/2 qd^T M qd``.
    """
    n = q.shape[0]
    u_o = np.zeros(n)
    u_nom = np.zeros(n)
    V = 0.0
    for a in range(offsets.shape[0] - 1):
        s, e = offsets[a], offsets[a + 1]
        err = q[s:e] - q_goal[s:e]
        u_o[s:e] = tracking_torque(err, k_p[a], mu_o[a], reading)
        V += tracking_potential(err, k_p[a], mu_o[a], reading)
        for i in range(s, e):
            for j in range(s, e):
                V += 0.5 * qd[i] * M[i, j] * qd[j]
    for j in range(n):
        u_nom[j] = u_o[j] - k_v[j] * qd[j]
    return u_o, u_nom, V


@njit(cache=True)
def _block_inverse(M, offsets):  # pragma: no cover - compiled
    """``M^-1`` of a block-diagonal ``M`` (one block per arm); NaN if not finite."""
    Minv = np.zeros_like(M)
    if not np.all(np.isfinite(M)):
        Minv[:] = np.nan
        return Minv
    for a in range(offsets.shape[0] - 1):
        s, e = offsets[a], offsets[a + 1]
        Minv[s:e, s:e] = np.linalg.inv(M[s:e, s:e])
    return Minv


@njit(cache=True)
def _barrier_rows(Minv, bias, u_nom, grad, phi, phidot, r, curv, rows, alpha1, alpha2
                  ):  # pragma: no cover - compiled
    """Return the normalised barrier rows and their bounds.

    Rows ``a`` (m, N), bounds ``c`` (m,) of ``a delta >= c``, and per row ``psi1``,
    ``psi2(u_nom)`` and the norm of ``g M^-1``.  ``bias = h - d``; ``r`` the barrier's
    zero level per pair (the collision radius plus any margin).
    """
    m = rows.shape[0]
    n = u_nom.shape[0]
    A = np.zeros((m, n))
    c = np.zeros(m)
    psi1 = np.zeros(m)
    psi2 = np.zeros(m)
    norms = np.zeros(m)
    qdd = Minv @ (u_nom - bias)  # the acceleration under u_nom
    for i in range(m):
        k = rows[i]
        hk = phi[k] - r[k]
        acc = 0.0
        nn = 0.0
        for j in range(n):
            gj = grad[k, j]
            acc += gj * qdd[j]
        for j in range(n):
            s = 0.0
            for l in range(n):
                s += grad[k, l] * Minv[l, j]
            A[i, j] = s
            nn += s * s
        nn = np.sqrt(nn)
        psi1[i] = phidot[k] + alpha1 * hk
        psi2[i] = acc + curv[i] + (alpha1 + alpha2) * phidot[k] + alpha1 * alpha2 * hk
        norms[i] = nn
        if nn > 0.0:
            for j in range(n):
                A[i, j] /= nn
            c[i] = -psi2[i] / nn
        else:
            c[i] = -psi2[i]
    return A, c, psi1, psi2, norms


@njit(cache=True)
def planar_tip_curvature(q, qd, offsets, lengths, bases, pair_arms, rows
                          ):  # pragma: no cover - compiled
    """Return ``gdot_k qd = qd^T (d^2 phi_k / dq^2) qd`` of planar end-effector pairs.

    Analytically (see the module docstring): with ``d = p_j - p_i``, ``n = d/phi`` and
    ``ddot = J_j qd_j - J_i qd_i``,
    ``gdot qd = n^T (Jdot_j qd_j - Jdot_i qd_i) + (|ddot|^2 - (n^T ddot)^2) / phi``.  A
    pair with ``phi < 1e-12`` gets 0.

    Args:
        q (ndarray): Stacked joint angles ``(N,)`` [rad].
        qd (ndarray): Stacked joint velocities ``(N,)`` [rad/s].
        offsets (ndarray): Column offsets of the arms ``(A + 1,)``.
        lengths (ndarray): Stacked link lengths ``(N,)`` [m].
        bases (ndarray): The bases ``(A, 3)``, ``(x, y, yaw)`` [m, rad].
        pair_arms (ndarray): The two arms of each pair ``(P, 2)``.
        rows (ndarray): Indices of the pairs to evaluate ``(m,)``.

    Returns:
        curv (ndarray): The curvature terms ``(m,)`` [m/s^2].
    """
    n_arms = offsets.shape[0] - 1
    p = np.zeros((n_arms, 2))
    v = np.zeros((n_arms, 2))
    a0 = np.zeros((n_arms, 2))
    for a in range(n_arms):
        th = bases[a, 2]
        w = 0.0
        p[a, 0] = bases[a, 0]
        p[a, 1] = bases[a, 1]
        for j in range(offsets[a], offsets[a + 1]):
            th += q[j]
            w += qd[j]
            cs, sn = np.cos(th), np.sin(th)
            ln = lengths[j]
            p[a, 0] += ln * cs
            p[a, 1] += ln * sn
            v[a, 0] -= ln * w * sn
            v[a, 1] += ln * w * cs
            a0[a, 0] -= ln * w * w * cs
            a0[a, 1] -= ln * w * w * sn
    out = np.zeros(rows.shape[0])
    for i in range(rows.shape[0]):
        k = rows[i]
        ai, aj = pair_arms[k, 0], pair_arms[k, 1]
        dx, dy = p[aj, 0] - p[ai, 0], p[aj, 1] - p[ai, 1]
        phi = np.sqrt(dx * dx + dy * dy)
        if phi < 1e-12:
            continue
        nx, ny = dx / phi, dy / phi
        vx, vy = v[aj, 0] - v[ai, 0], v[aj, 1] - v[ai, 1]
        vn = nx * vx + ny * vy
        out[i] = nx * (a0[aj, 0] - a0[ai, 0]) + ny * (a0[aj, 1] - a0[ai, 1]) \
            + (vx * vx + vy * vy - vn * vn) / phi
    return out


@njit(cache=True)
def filter_problem(q, qd, q_goal, M, bias, grad, phi, phidot, r, rows, curv, analytic, tau,
                    offsets, k_p, mu_o, k_v, reading, alpha1, alpha2, lengths, bases,
                    pair_arms):  # pragma: no cover - compiled
    """Compute all of one filter problem in one compiled call.

    The nominal torque, ``V`` and ``Vdot`` under ``u_nom``, ``M^-1``, the barrier rows,
    the correction's bounds ``-tau - u_nom <= delta <= tau - u_nom``, whether ``u_nom`` is
    admissible as it is, and whether the data are finite.  With ``analytic`` the
    curvature terms of planar end-effector pairs are computed here (``curv`` is then
    ignored).

    Args:
        q (ndarray): Stacked joint angles ``(N,)`` [rad].
        qd (ndarray): Stacked joint velocities ``(N,)`` [rad/s].
        q_goal (ndarray): Stacked goal angles ``(N,)`` [rad].
        M (ndarray): Block-diagonal inertia matrix ``(N, N)`` [kg m^2].
        bias (ndarray): ``h - d = C qd - d`` ``(N,)`` [N m].
        grad (ndarray): Pair rows ``(P, N)`` [m/rad].
        phi (ndarray): Pair distances ``(P,)`` [m].
        phidot (ndarray): Pair rates ``(P,)`` [m/s].
        r (ndarray): The barrier's zero level per pair ``(P,)`` [m] (``r_k + margin``).
        rows (ndarray): Indices of the pairs with a row ``(m,)``.
        curv (ndarray): Curvature terms of the rows ``(m,)`` [m/s^2] (ignored with
            ``analytic``).
        analytic (bool): Compute the curvature terms here (planar end-effector pairs).
        tau (ndarray): Torque limits ``(N,)`` [N m] (``inf``: none).
        offsets (ndarray): Column offsets of the arms ``(A + 1,)``.
        k_p (ndarray): Tracking gain per arm ``(A,)``.
        mu_o (ndarray): Tracking saturation per arm ``(A,)``.
        k_v (ndarray): Damping per stacked joint ``(N,)`` [N m s/rad].
        reading (int): The ``k_p`` reading's code.
        alpha1 (float): First class-K gain [1/s].
        alpha2 (float): Second class-K gain [1/s].
        lengths (ndarray): Stacked link lengths ``(N,)`` [m] (planar arms; else unused).
        bases (ndarray): The planar bases ``(A, 3)`` (else unused).
        pair_arms (ndarray): The two arms of each pair ``(P, 2)``.

    Returns:
        problem (tuple): ``(u_o, u_nom, V, Vdot, Minv, A, c, psi1, psi2, lo, hi, slack,
            finite, negative, Va)``: the fields of :class:`QpProblem` (``Minv`` for
            ``H``, ``negative`` for ``psi1_negative``, ``Va`` for ``h``).
    """
    u_o, u_nom, V = _nominal(q, qd, q_goal, M, offsets, k_p, mu_o, k_v, reading)
    Minv = _block_inverse(M, offsets)
    if analytic:
        curv = planar_tip_curvature(q, qd, offsets, lengths, bases, pair_arms, rows)
    A, c, psi1, psi2, _ = _barrier_rows(Minv, bias, u_nom, grad, phi, phidot, r, curv, rows,
                                        alpha1, alpha2)
    n = q.shape[0]
    lo = np.empty(n)
    hi = np.empty(n)
    slack = True
    Vdot = 0.0
    for j in range(n):
        lo[j] = -tau[j] - u_nom[j]
        hi[j] = tau[j] - u_nom[j]
        if lo[j] > 0.0 or hi[j] < 0.0:
            slack = False
        Vdot += qd[j] * (u_nom[j] - u_o[j])
    for i in range(c.shape[0]):
        if c[i] > 0.0:
            slack = False
    finite = np.all(np.isfinite(u_nom)) and np.all(np.isfinite(A)) and np.all(np.isfinite(c)) \
        and np.isfinite(V)
    negative = 0
    for i in range(c.shape[0]):
        if psi1[i] < -PSI1_TOL:
            negative += 1
    Va = phi - r
    return u_o, u_nom, V, Vdot, Minv, A, c, psi1, psi2, lo, hi, slack, finite, negative, Va


@dataclass(frozen=True, slots=True)
class QpProblem:
    """One filter problem in the correction ``delta = u - u_nom``.

    ``min 1/2 delta^T H delta`` s.t. ``A delta >= c`` (the normalised rows of the pairs
    ``rows``) and ``lo <= delta <= hi`` (``None``: no torque limit).

    Attributes:
        H: The QP's metric ``(N, N)``: ``I`` or ``M^-1``.
        A: Normalised rows ``(m, N)``.
        c: Their bounds ``(m,)``.
        lo: Lower bounds of ``delta`` ``(N,)`` [N m], ``None``: no torque limit.
        hi: Upper bounds of ``delta`` ``(N,)`` [N m], ``None``: no torque limit.
        rows: The pairs of the rows ``(m,)``.
        u_o: The tracking torque ``(N,)`` [N m].
        u_nom: The nominal torque ``(N,)`` [N m].
        psi1: ``psi1_k`` per row ``(m,)`` [m/s].
        psi2: ``psi2_k(u_nom)`` per row ``(m,)`` [m/s^2].
        V: The certificate under ``u_nom``.
        Vdot: Its rate under ``u_nom``.
        slack: Every row holds at ``u_nom`` and ``u_nom`` is within the limits
            (``delta = 0`` is the answer).
        finite: All data are finite.
    """

    H: np.ndarray
    A: np.ndarray
    c: np.ndarray
    lo: np.ndarray | None
    hi: np.ndarray | None
    rows: np.ndarray
    u_o: np.ndarray
    u_nom: np.ndarray
    psi1: np.ndarray
    psi2: np.ndarray
    V: float
    Vdot: float
    slack: bool
    finite: bool
    psi1_negative: int
    """Rows with ``psi1 < -PSI1_TOL``: the pair entered R too fast for the guarantee, or its
    ``phidot`` jumped (see the module text)."""
    h: np.ndarray
    """The barriers ``phi_k - r_k`` of all pairs."""
