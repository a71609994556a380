"""The State of a ``fast`` planar cell written into preallocated arrays (numba).

:func:`planar_state_into` computes what
:func:`~coavoid.model.cell_kernels.planar_cell_state` returns (the formulas of
:mod:`coavoid.model.arms.planar` and :func:`~coavoid.model.geometry.points.point_pair`)
without allocating, on a workspace allocated once (:func:`planar_views`) and packed cell
tables (:func:`planar_pack`).  It is the one allocation-free planar State: the fused
closed loop of :mod:`coavoid.sim.fused` (four times per RK4 step) and the compiled
control step (:mod:`coavoid.control.cooperative.fast_step`) call it.

Its arithmetic: the mass matrix and its derivative on yaw-free angle differences
(``cos`` and ``sin`` of each difference once: the tables are symmetric and
antisymmetric), the points and gravity on absolute angles, the pair rows in the arms'
own columns (the others are zero), sums as plain loops.  Results agree with the
allocating kernel to rounding (a few ulp), not bit for bit.

It is inlined (``inline="always"``) into its two callers: a compiled call that passes its
nineteen arrays costs about 0.4 us, as much as a third of the State itself.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["AP_BX", "AP_BY", "AP_GX", "AP_GY", "AP_YAW", "JP_COM", "JP_INERTIA", "JP_L",
           "JP_MASS", "N_AP", "N_JP", "N_SQ", "N_WJ", "SQ_C", "SQ_CD", "SQ_SD", "WA_EEX", "WA_EEY",
           "WJ_C", "WJ_S", "WJ_TH", "planar_pack", "planar_state_into",
           "planar_views", "planar_work_size"]

# Packed cell tables (planar_pack): rows per joint (jp) and per arm (ap).
JP_L, JP_MASS, JP_COM, JP_INERTIA = range(4)
N_JP = 4
AP_BX, AP_BY, AP_YAW, AP_GX, AP_GY = range(5)
N_AP = 5

# Workspace rows (planar_views): per joint (wj), square scratch (sq).
WJ_TH, WJ_C, WJ_S = range(3)
N_WJ = 3
WA_EEX, WA_EEY = range(2)
SQ_CD, SQ_SD, SQ_C = range(3)
N_SQ = 3


def planar_pack(kernel_args: tuple) -> tuple[np.ndarray, np.ndarray]:
    """Return the packed cell tables of :func:`planar_state_into`.

    Args:
        kernel_args: :meth:`~coavoid.model.cell.Cell.kernel_args` of a ``fast`` cell,
            ``(offsets, lengths, masses, com, inertias, bases, gravity, pair_arms)``.

    Returns:
        ``(jp, ap)``: the per-joint rows ``JP_*`` ``(4, N)`` (lengths, masses,
            centre-of-mass distances [m, kg, m], inertias [kg m^2]) and the per-arm rows
            ``AP_*`` ``(5, A)`` (base x, y, yaw [m, rad], in-plane gravity [m/s^2]).
    """
    offsets, lengths, masses, com, inertias, bases, gravity, _pairs = kernel_args
    n_arms = offsets.shape[0] - 1
    jp = np.ascontiguousarray(np.vstack([lengths, masses, com, inertias]), dtype=float)
    grav = np.broadcast_to(np.asarray(gravity, dtype=float)[:, None], (2, n_arms))
    ap = np.ascontiguousarray(np.vstack([np.asarray(bases, dtype=float).T, grav]))
    return jp, ap


@njit(cache=True)
def planar_work_size(m_max: int, n_arms: int, n: int,
                     n_rows: int) -> int:  # pragma: no cover - compiled
    """Return the floats of the workspace of :func:`planar_state_into` (:func:`planar_views`).

    Args:
        m_max: The largest joint count of an arm.
        n_arms: The arms A.
        n: The stacked joints N.
        n_rows: Rows of ``wj`` and ``sq`` (see :func:`planar_views`; ``N_WJ`` at least).

    Returns:
        ``n_rows N + 2 (N + A) + 2 A + 2 A m + n_rows m^2 + m^3`` (``m = m_max``).
    """
    return (n_rows * n + 2 * (n + n_arms) + 2 * n_arms + 2 * n_arms * m_max
            + n_rows * m_max ** 2 + m_max ** 3)


@njit(cache=True)
def planar_views(buf, offsets, n_rows):  # pragma: no cover - compiled
    """Return the workspace of :func:`planar_state_into` as views of ``buf``.

    Args:
        buf (ndarray): At least :func:`planar_work_size` floats, 1-D, contiguous.
        offsets (ndarray): Column offsets of the arms ``(A + 1,)``.
        n_rows (int): Rows of ``wj`` (at least ``N_WJ``) and of ``sq`` (at least ``N_SQ``):
            a caller may keep its own rows after these.

    Returns:
        workspace (tuple): ``(wj (n_rows, N), pts (N + A, 2), wa (2, A), eeJ (A, 2, m),
            sq (n_rows, m, m), dM (m, m, m))``, ``m`` the largest joint count.
    """
    n = offsets[-1]
    n_arms = offsets.shape[0] - 1
    m = 0
    for a in range(n_arms):
        m = max(m, offsets[a + 1] - offsets[a])
    o = 0
    wj = buf[o:o + n_rows * n].reshape((n_rows, n))
    o += n_rows * n
    pts = buf[o:o + 2 * (n + n_arms)].reshape((n + n_arms, 2))
    o += 2 * (n + n_arms)
    wa = buf[o:o + 2 * n_arms].reshape((2, n_arms))
    o += 2 * n_arms
    eeJ = buf[o:o + 2 * n_arms * m].reshape((n_arms, 2, m))
    o += 2 * n_arms * m
    sq = buf[o:o + n_rows * m * m].reshape((n_rows, m, m))
    o += n_rows * m * m
    dM = buf[o:o + m * m * m].reshape((m, m, m))
    return wj, pts, wa, eeJ, sq, dM


@njit(inline="always")
def planar_state_into(q, qd, offsets, pair_arms, jp, ap, M, h, G, phi, grad, phidot, tangent,
                      wj, pts, wa, eeJ, sq, dM):  # pragma: no cover - compiled
    """Compute the State of a ``fast`` planar cell into the given arrays.

    The outputs have the shapes of :class:`~coavoid.model.cell.State` and are
    overwritten (``M`` in its arm blocks only: the rest stays as it is, zero); the
    workspace keeps the end effectors ``wa`` (rows x, y, per arm) [m].

    Args:
        q (ndarray): Stacked joint angles ``(N,)`` [rad] (a longer vector: its first N).
        qd (ndarray): Stacked joint velocities ``(N,)`` [rad/s] (idem).
        offsets (ndarray): Column offsets of the arms ``(A + 1,)``.
        pair_arms (ndarray): The two arms of each pair ``(P, 2)``.
        jp (ndarray): Per-joint table of :func:`planar_pack` ``(4, N)``.
        ap (ndarray): Per-arm table of :func:`planar_pack` ``(5, A)``.
        M (ndarray): ``(N, N)`` [kg m^2], written.
        h (ndarray): ``C qd`` ``(N,)`` [N m], written.
        G (ndarray): ``(N,)`` [N m], written.
        phi (ndarray): ``(P,)`` [m], written.
        grad (ndarray): ``(P, N)`` [m/rad], written.
        phidot (ndarray): ``(P,)`` [m/s], written.
        tangent (ndarray): ``(P, N)`` [m/rad], written.
        wj (ndarray): Workspace of :func:`planar_views`.
        pts (ndarray): Idem.
        wa (ndarray): Idem.
        eeJ (ndarray): Idem.
        sq (ndarray): Idem.
        dM (ndarray): Idem.
    """
    n = offsets[-1]
    n_arms = offsets.shape[0] - 1
    gx = ap[AP_GX, 0]
    gy = ap[AP_GY, 0]
    cd = sq[SQ_CD]
    sd = sq[SQ_SD]
    C = sq[SQ_C]
    for a in range(n_arms):
        s = offsets[a]
        m = offsets[a + 1] - s
        p0 = s + a  # this arm's joint points are rows p0 .. p0 + m of pts
        # --- planar.mass_matrix, mass_matrix_derivative (yaw-free angle differences)
        acc = 0.0
        for k in range(m):
            acc += q[s + k]
            wj[WJ_TH, s + k] = acc
        for i in range(m):  # cos is even and sin odd: half of the table is a mirror image
            z0 = wj[WJ_TH, s + i] - wj[WJ_TH, s + i]  # 0, or NaN: cos(0) = 1, sin(0) = 0
            cd[i, i] = 1.0 + z0
            sd[i, i] = z0
            for j in range(i + 1, m):
                dth = wj[WJ_TH, s + i] - wj[WJ_TH, s + j]
                cd[i, j] = np.cos(dth)
                sd[i, j] = np.sin(dth)
                cd[j, i] = cd[i, j]
                sd[j, i] = -sd[i, j]
        for i in range(m):
            for j in range(m):
                M[s + i, s + j] = 0.0
                for k in range(m):
                    dM[i, j, k] = 0.0
        for link in range(m):
            mass = jp[JP_MASS, s + link]
            cl = jp[JP_COM, s + link]
            for i in range(link + 1):
                for j in range(i, link + 1):
                    acc = 0.0
                    for ss in range(i, link + 1):
                        a_s = jp[JP_L, s + ss] if ss < link else cl
                        for t in range(j, link + 1):
                            a_t = jp[JP_L, s + t] if t < link else cl
                            acc += a_s * a_t * cd[ss, t]
                    M[s + i, s + j] += mass * acc + jp[JP_INERTIA, s + link]
            for i in range(link + 1):
                for j in range(link + 1):
                    for ss in range(i, link + 1):
                        a_s = jp[JP_L, s + ss] if ss < link else cl
                        for t in range(j, link + 1):
                            a_t = jp[JP_L, s + t] if t < link else cl
                            w = -mass * a_s * a_t * sd[ss, t]
                            if w == 0.0:
                                continue
                            # d(theta_s - theta_t)/dq_k = [k <= s] - [k <= t]
                            lo = min(ss, t)
                            hi = max(ss, t)
                            sign = 1.0 if ss > t else -1.0
                            for k in range(lo + 1, hi + 1):
                                dM[i, j, k] += w * sign
        for i in range(m):
            for j in range(i):
                M[s + i, s + j] = M[s + j, s + i]
        # --- planar.coriolis_matrix and h = C qd
        for i in range(m):
            for j in range(m):
                acc = 0.0
                for k in range(m):
                    acc += 0.5 * (dM[i, j, k] + dM[i, k, j] - dM[j, k, i]) * qd[s + k]
                C[i, j] = acc
        for i in range(m):
            acc = 0.0
            for j in range(m):
                acc += C[i, j] * qd[s + j]
            h[s + i] = acc
        # --- planar._joint_points, gravity_vector, point_kinematics (absolute angles)
        acc = ap[AP_YAW, a]
        for k in range(m):
            acc += q[s + k]
            wj[WJ_TH, s + k] = acc
            wj[WJ_C, s + k] = np.cos(acc)
            wj[WJ_S, s + k] = np.sin(acc)
        pts[p0, 0] = ap[AP_BX, a]
        pts[p0, 1] = ap[AP_BY, a]
        for k in range(m):
            pts[p0 + k + 1, 0] = pts[p0 + k, 0] + jp[JP_L, s + k] * wj[WJ_C, s + k]
            pts[p0 + k + 1, 1] = pts[p0 + k, 1] + jp[JP_L, s + k] * wj[WJ_S, s + k]
        for i in range(m):
            G[s + i] = 0.0
        for link in range(m):
            cx = pts[p0 + link, 0] + jp[JP_COM, s + link] * wj[WJ_C, s + link]
            cy = pts[p0 + link, 1] + jp[JP_COM, s + link] * wj[WJ_S, s + link]
            for i in range(link + 1):
                dx = -(cy - pts[p0 + i, 1])
                dy = cx - pts[p0 + i, 0]
                G[s + i] -= jp[JP_MASS, s + link] * (gx * dx + gy * dy)
        last = m - 1
        px = pts[p0 + last, 0] + jp[JP_L, s + last] * wj[WJ_C, s + last]
        py = pts[p0 + last, 1] + jp[JP_L, s + last] * wj[WJ_S, s + last]
        wa[WA_EEX, a] = px
        wa[WA_EEY, a] = py
        for k in range(m):
            eeJ[a, 0, k] = -(py - pts[p0 + k, 1])
            eeJ[a, 1, k] = px - pts[p0 + k, 0]
    # --- points.point_pair (planar: z = 0, right(n) = (n_y, -n_x))
    for k in range(pair_arms.shape[0]):
        i, j = pair_arms[k, 0], pair_arms[k, 1]
        d0 = wa[WA_EEX, j] - wa[WA_EEX, i]
        d1 = wa[WA_EEY, j] - wa[WA_EEY, i]
        f = np.sqrt(d0 * d0 + d1 * d1)
        if f > 1e-12:
            n0, n1 = d0 / f, d1 / f
        else:
            n0, n1 = 1.0, 0.0
        phi[k] = f
        for col in range(n):
            grad[k, col] = 0.0
            tangent[k, col] = 0.0
        si, sj = offsets[i], offsets[j]
        acc = 0.0
        for col in range(offsets[i + 1] - si):  # g_i = -n^T J_i, t_i = right(n)^T J_i
            jx, jy = eeJ[i, 0, col], eeJ[i, 1, col]
            g = -(n0 * jx + n1 * jy)
            grad[k, si + col] = g
            tangent[k, si + col] = n1 * jx - n0 * jy
            acc += g * qd[si + col]
        for col in range(offsets[j + 1] - sj):  # g_j = n^T J_j, t_j = -right(n)^T J_j
            jx, jy = eeJ[j, 0, col], eeJ[j, 1, col]
            g = n0 * jx + n1 * jy
            grad[k, sj + col] = g
            tangent[k, sj + col] = -(n1 * jx - n0 * jy)
            acc += g * qd[sj + col]
        phidot[k] = acc
