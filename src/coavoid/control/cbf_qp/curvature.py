"""The exact curvature term ``gdot_k qd`` of capsule pairs on compiled revolute chains.

The CBF-QP filter's rows need ``gdot_k qd = qd^T (d^2 phi_k/dq^2) qd``, the second
derivative of the pair distance along the straight joint-space line ``q + tau qd`` (the
acceleration of ``phi`` at ``qdd = 0``).  For cells whose arms are all compiled chains
(planar or revolute URDF chains, ``Cell._chain``) without convex-mesh pairs it is
computed here exactly, in one compiled pass, instead of by the central difference of
``phidot`` (two extra evaluations of the pairs' kinematics).

Kinematics.  With ``w_j`` the world axis of joint ``j``, located at the origin
``o_{j+1}`` of body ``j + 1`` (the convention of both chain kernels), body ``b`` has
``Omega_b = sum_{j<b} w_j qd_j`` and ``V_b = Jv_b qd``, and at ``qdd = 0``::

    wdot_j  = Omega_{j+1} x w_j
    alpha_b = sum_{j<b} qd_j wdot_j
    A_b     = sum_{j<b} qd_j (wdot_j x (o_b - o_{j+1}) + w_j x (V_b - V_{j+1}))

(the time derivative of the Jacobian columns ``Jw_b[:, j] = w_j``,
``Jv_b[:, j] = w_j x (o_b - o_{j+1})``).  A point fixed on body ``b`` at ``d = p - o_b``
moves with ``v = V_b + Omega_b x d`` and ``a = A_b + alpha_b x d + Omega_b x (Omega_b x d)``.

Distance.  A capsule is a segment ``P(s) = (1 - s) p0 + s p1`` (an end-effector point has
``p0 = p1``) with a radius; ``phi = D - rho_i - rho_j`` with
``D = min_{s,t} |Q(t) - P(s)|``.  With ``F(tau, y) = |w|^2 / 2``, ``w = Q(t) - P(s)``,
``y`` the witness parameters strictly inside ``(0, 1)`` (free; those on an end stay there
to first order) and the envelope theorem::

    d^2(D^2/2)/dtau^2 = F_tautau - F_tau,y F_yy^-1 F_y,tau
    F_tautau = |wdot|^2 + w . wddot          (material witness points)
    F_tau,s  = -(u . wdot + w . udot),   F_tau,t = v . wdot + w . vdot
    F_ss = |u|^2,  F_tt = |v|^2,  F_st = -u . v     (u = p1 - p0, v = q1 - q0)

and ``gdot qd = D'' = (d^2(D^2/2)/dtau^2 - D'^2) / D`` with ``D' = n . wdot = phidot``.
With one free parameter only its own term is kept; for nearly parallel segments
(``det F_yy <= 1e-12 F_ss F_tt``, both free) the minimiser is not unique and only ``t``
is kept free (the distance of parallel lines does not depend on the sliding of one
witness along the other).  Where a witness switches between the interior and an end, or
the closest features are not unique, ``phi`` is only piecewise C^2 and this is the
curvature of the current piece (the central difference blends the two pieces there).
A pair with ``D < 1e-12`` gets 0 (its normal is undefined).
"""

from __future__ import annotations

import numpy as np
from numba import njit

from coavoid.model.arms.planar import link_frames_kernel
from coavoid.model.arms.serial_kernels import serial_frames
from coavoid.model.geometry.capsules import segment_segment

__all__ = ["PARALLEL_TOL", "chain_curvature"]

PARALLEL_TOL = 1e-12
"""Relative ``det F_yy`` below which two interior witnesses are treated as parallel."""


@njit(inline="always")
def _cross(a0, a1, a2, b0, b1, b2):  # pragma: no cover - compiled
    return a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0


@njit(cache=True)
def _body_motion(Rm, o, Jv, Jw, qd):  # pragma: no cover - compiled
    """Per body of one arm: ``Omega``, ``V``, ``alpha``, ``A`` at ``qdd = 0``, ``(B, 3)`` each."""
    B = o.shape[0]
    m = qd.shape[0]
    Om = np.zeros((B, 3))
    Vb = np.zeros((B, 3))
    al = np.zeros((B, 3))
    Ab = np.zeros((B, 3))
    for b in range(B):
        for i in range(3):
            acc_w = 0.0
            acc_v = 0.0
            for j in range(m):
                acc_w += Jw[b, i, j] * qd[j]
                acc_v += Jv[b, i, j] * qd[j]
            Om[b, i] = acc_w
            Vb[b, i] = acc_v
    for b in range(1, B):
        for j in range(b):
            w0, w1, w2 = Jw[j + 1, 0, j], Jw[j + 1, 1, j], Jw[j + 1, 2, j]
            wd0, wd1, wd2 = _cross(Om[j + 1, 0], Om[j + 1, 1], Om[j + 1, 2], w0, w1, w2)
            r0, r1, r2 = o[b, 0] - o[j + 1, 0], o[b, 1] - o[j + 1, 1], o[b, 2] - o[j + 1, 2]
            e0, e1, e2 = Vb[b, 0] - Vb[j + 1, 0], Vb[b, 1] - Vb[j + 1, 1], Vb[b, 2] - Vb[j + 1, 2]
            x0, x1, x2 = _cross(wd0, wd1, wd2, r0, r1, r2)
            y0, y1, y2 = _cross(w0, w1, w2, e0, e1, e2)
            al[b, 0] += qd[j] * wd0
            al[b, 1] += qd[j] * wd1
            al[b, 2] += qd[j] * wd2
            Ab[b, 0] += qd[j] * (x0 + y0)
            Ab[b, 1] += qd[j] * (x1 + y1)
            Ab[b, 2] += qd[j] * (x2 + y2)
    return Om, Vb, al, Ab


@njit(inline="always")
def _point(Rm, o, Om, Vb, al, Ab, b, loc, p, v, a):  # pragma: no cover - compiled
    """Place the point ``loc`` of body ``b``: position, velocity, acceleration into p, v, a."""
    for i in range(3):
        p[i] = o[b, i] + Rm[b, i, 0] * loc[0] + Rm[b, i, 1] * loc[1] + Rm[b, i, 2] * loc[2]
    d0, d1, d2 = p[0] - o[b, 0], p[1] - o[b, 1], p[2] - o[b, 2]
    c0, c1, c2 = _cross(Om[b, 0], Om[b, 1], Om[b, 2], d0, d1, d2)
    v[0], v[1], v[2] = Vb[b, 0] + c0, Vb[b, 1] + c1, Vb[b, 2] + c2
    x0, x1, x2 = _cross(al[b, 0], al[b, 1], al[b, 2], d0, d1, d2)
    y0, y1, y2 = _cross(Om[b, 0], Om[b, 1], Om[b, 2], c0, c1, c2)
    a[0], a[1], a[2] = Ab[b, 0] + x0 + y0, Ab[b, 1] + x1 + y1, Ab[b, 2] + x2 + y2


@njit(cache=True)
def chain_curvature(q, qd, offsets, kinds, prim0, lengths, p_bases, place, axes, s_bases,
                    prim_body, prim_a, prim_b, pair_prims, rows):  # pragma: no cover - compiled
    """Return ``gdot_k qd`` of the pairs ``rows`` of a chain cell (see the module text).

    The arguments after ``(q, qd)`` are those of the cell's compiled chain kernel
    (:func:`~coavoid.model.cell_kernels.chain_cell_state`): ``lengths``, ``p_bases`` of
    its planar arms, ``place``, ``axes``, ``s_bases`` of its serial ones.

    Args:
        q (ndarray): Stacked joint angles ``(N,)`` [rad].
        qd (ndarray): Stacked joint velocities ``(N,)`` [rad/s].
        offsets (ndarray): Column offsets of the arms ``(A + 1,)``.
        kinds (ndarray): Kernel of each arm ``(A,)``: 0 planar, 1 serial.
        prim0 (ndarray): First primitive of each arm ``(A + 1,)``.
        lengths (ndarray): Planar link lengths ``(N,)`` [m].
        p_bases (ndarray): Planar bases ``(A, 3)``.
        place (ndarray): Serial joint placements ``(N, 4, 4)``.
        axes (ndarray): Serial joint axes ``(N, 3)``.
        s_bases (ndarray): Serial bases ``(A, 4, 4)``.
        prim_body (ndarray): Body of each primitive in its arm ``(C,)``.
        prim_a (ndarray): First end of each primitive in its body's frame ``(C, 3)`` [m].
        prim_b (ndarray): Second end ``(C, 3)`` [m].
        pair_prims (ndarray): The two primitives of each pair ``(P, 2)``.
        rows (ndarray): The pairs to evaluate ``(m,)``.

    Returns:
        curv (ndarray): ``gdot_k qd`` per row ``(m,)`` [m/s^2].
    """
    n_arms = offsets.shape[0] - 1
    n_prim = prim_body.shape[0]
    # end points of the primitives the rows use: position, velocity, acceleration
    need = np.zeros(n_prim, dtype=np.bool_)
    for i in range(rows.shape[0]):
        need[pair_prims[rows[i], 0]] = True
        need[pair_prims[rows[i], 1]] = True
    P = np.zeros((n_prim, 2, 3))
    Vp = np.zeros((n_prim, 2, 3))
    Ap = np.zeros((n_prim, 2, 3))
    for a in range(n_arms):
        i0, i1 = prim0[a], prim0[a + 1]
        used = False
        for c in range(i0, i1):
            used = used or need[c]
        if not used:
            continue
        s, e = offsets[a], offsets[a + 1]
        if kinds[a] == 0:
            Rm, o, Jv, Jw = link_frames_kernel(q[s:e], lengths[s:e], p_bases[a])
        else:
            Rm, o, Jv, Jw = serial_frames(q[s:e], place[s:e], axes[s:e], s_bases[a])
        Om, Vb, al, Ab = _body_motion(Rm, o, Jv, Jw, qd[s:e])
        for c in range(i0, i1):
            if need[c]:
                b = prim_body[c]
                _point(Rm, o, Om, Vb, al, Ab, b, prim_a[c], P[c, 0], Vp[c, 0], Ap[c, 0])
                _point(Rm, o, Om, Vb, al, Ab, b, prim_b[c], P[c, 1], Vp[c, 1], Ap[c, 1])
    out = np.zeros(rows.shape[0])
    for i in range(rows.shape[0]):
        ca, cb = pair_prims[rows[i], 0], pair_prims[rows[i], 1]
        dist, s, t, c_p, c_q = segment_segment(P[ca, 0], P[ca, 1], P[cb, 0], P[cb, 1])
        if dist < 1e-12:
            continue
        F_tt_tau = 0.0  # F_tautau
        Edot = 0.0
        gs = 0.0
        gt = 0.0
        uu = 0.0
        vv = 0.0
        uv = 0.0
        for k in range(3):
            w = c_q[k] - c_p[k]
            wd = (1.0 - t) * Vp[cb, 0, k] + t * Vp[cb, 1, k] \
                - (1.0 - s) * Vp[ca, 0, k] - s * Vp[ca, 1, k]
            wdd = (1.0 - t) * Ap[cb, 0, k] + t * Ap[cb, 1, k] \
                - (1.0 - s) * Ap[ca, 0, k] - s * Ap[ca, 1, k]
            u = P[ca, 1, k] - P[ca, 0, k]
            v = P[cb, 1, k] - P[cb, 0, k]
            ud = Vp[ca, 1, k] - Vp[ca, 0, k]
            vd = Vp[cb, 1, k] - Vp[cb, 0, k]
            F_tt_tau += wd * wd + w * wdd
            Edot += w * wd
            gs -= u * wd + w * ud
            gt += v * wd + w * vd
            uu += u * u
            vv += v * v
            uv += u * v
        free_s = 0.0 < s < 1.0 and uu > 0.0
        free_t = 0.0 < t < 1.0 and vv > 0.0
        Edd = F_tt_tau
        det = uu * vv - uv * uv
        if free_s and free_t and det > PARALLEL_TOL * uu * vv:
            # [gs gt] F_yy^-1 [gs gt]^T with F_yy = [[uu, -uv], [-uv, vv]]
            Edd -= (vv * gs * gs + 2.0 * uv * gs * gt + uu * gt * gt) / det
        elif free_t:
            Edd -= gt * gt / vv
        elif free_s:
            Edd -= gs * gs / uu
        Dd = Edot / dist
        out[i] = (Edd - Dd * Dd) / dist
    return out
