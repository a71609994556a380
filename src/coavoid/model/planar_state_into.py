"""The State of a ``fast`` planar cell written into preallocated arrays (numba).

:func:`planar_cell_state_into` computes what
:func:`~coavoid.model.cell_kernels.planar_cell_state` returns (the same formulas of
:mod:`coavoid.model.arms.planar` and :func:`~coavoid.model.geometry.points.point_pair`,
in the same order) without allocating: the compiled control step
(:mod:`coavoid.control.cooperative.fast_step`) calls it once per step, where the
allocating kernel spends most of its time in its two dozen small allocations and BLAS
calls.  Sums are plain loops, so results agree with the allocating kernel to rounding
(a few ulp), not bit for bit.
"""

from __future__ import annotations

import numpy as np
from numba import njit

__all__ = ["planar_cell_state_into", "planar_work_size"]


def planar_work_size(m_max: int, n_arms: int, n: int) -> int:
    """Return the scratch length :func:`planar_cell_state_into` needs.

    Args:
        m_max: The largest joint count of an arm.
        n_arms: The arms A.
        n: The stacked joints N.

    Returns:
        ``3 m_max + 2 (m_max + 1) + m_max^3 + m_max^2 + 3 A + 3 A N`` floats.
    """
    return 3 * m_max + 2 * (m_max + 1) + m_max ** 3 + m_max ** 2 + 3 * n_arms + 3 * n_arms * n


@njit(cache=True)
def planar_cell_state_into(q, qd, offsets, lengths, masses, com, inertias, bases, gravity,
                           pair_arms, M, h, G, phi, grad, phidot, tangent, witness, work
                           ):  # pragma: no cover - compiled
    """Compute the State of a ``fast`` planar cell into the given arrays.

    The arguments up to ``pair_arms`` are those of
    :func:`~coavoid.model.cell_kernels.planar_cell_state`; the outputs have the shapes of
    :class:`~coavoid.model.cell.State` and are overwritten.

    Args:
        q: Stacked joint angles ``(N,)`` [rad].
        qd: Stacked joint velocities ``(N,)`` [rad/s].
        offsets: Column offsets of the arms ``(A + 1,)``.
        lengths: Stacked link lengths ``(N,)`` [m].
        masses: Stacked link masses ``(N,)`` [kg].
        com: Stacked centre-of-mass distances ``(N,)`` [m].
        inertias: Stacked link inertias ``(N,)`` [kg m^2].
        bases: The bases ``(A, 3)``, ``(x, y, yaw)`` [m, rad].
        gravity: The in-plane gravity ``(2,)`` [m/s^2].
        pair_arms: The two arms of each pair ``(P, 2)``.
        M: ``(N, N)`` [kg m^2], written.
        h: ``C qd`` ``(N,)`` [N m], written.
        G: ``(N,)`` [N m], written.
        phi: ``(P,)`` [m], written.
        grad: ``(P, N)`` [m/rad], written.
        phidot: ``(P,)`` [m/s], written.
        tangent: ``(P, N)`` [m/rad], written.
        witness: ``(P, 2, 3)`` [m], written.
        work: Scratch of :func:`planar_work_size` floats.
    """
    n = q.shape[0]
    n_arms = offsets.shape[0] - 1
    m_max = 0
    for a in range(n_arms):
        m_max = max(m_max, offsets[a + 1] - offsets[a])
    o = 0
    th0 = work[o:o + m_max]
    o += m_max
    th = work[o:o + m_max]
    o += m_max
    seg = work[o:o + m_max]
    o += m_max
    pts = work[o:o + 2 * (m_max + 1)].reshape((m_max + 1, 2))
    o += 2 * (m_max + 1)
    dM = work[o:o + m_max ** 3].reshape((m_max, m_max, m_max))
    o += m_max ** 3
    C = work[o:o + m_max ** 2].reshape((m_max, m_max))
    o += m_max ** 2
    ee_p = work[o:o + 3 * n_arms].reshape((n_arms, 3))
    o += 3 * n_arms
    ee_J = work[o:o + 3 * n_arms * n].reshape((n_arms, 3, n))
    for i in range(n):
        for j in range(n):
            M[i, j] = 0.0
    for a in range(n_arms):
        s = offsets[a]
        m = offsets[a + 1] - s
        yaw = bases[a, 2]
        acc0 = 0.0
        acc = yaw
        for k in range(m):  # _angles(q, 0) for M and dM, _angles(q, yaw) for the rest
            acc0 += q[s + k]
            th0[k] = acc0
            acc += q[s + k]
            th[k] = acc
        pts[0, 0] = bases[a, 0]
        pts[0, 1] = bases[a, 1]
        for k in range(m):
            pts[k + 1, 0] = pts[k, 0] + lengths[s + k] * np.cos(th[k])
            pts[k + 1, 1] = pts[k, 1] + lengths[s + k] * np.sin(th[k])
        # mass matrix (planar.mass_matrix)
        for link in range(m):
            for r in range(link):
                seg[r] = lengths[s + r]
            seg[link] = com[s + link]
            for i in range(link + 1):
                for j in range(i, link + 1):
                    acc = 0.0
                    for r in range(i, link + 1):
                        for t in range(j, link + 1):
                            acc += seg[r] * seg[t] * np.cos(th0[r] - th0[t])
                    M[s + i, s + j] += masses[s + link] * acc + inertias[s + link]
        for i in range(m):
            for j in range(i):
                M[s + i, s + j] = M[s + j, s + i]
        # Coriolis (planar.mass_matrix_derivative, coriolis_matrix), h = C qd
        for i in range(m):
            for j in range(m):
                for k in range(m):
                    dM[i, j, k] = 0.0
        for link in range(m):
            for r in range(link):
                seg[r] = lengths[s + r]
            seg[link] = com[s + link]
            for i in range(link + 1):
                for j in range(link + 1):
                    for r in range(i, link + 1):
                        for t in range(j, link + 1):
                            w = -masses[s + link] * seg[r] * seg[t] * np.sin(th0[r] - th0[t])
                            if w == 0.0:
                                continue
                            lo = min(r, t)
                            hi = max(r, t)
                            sign = 1.0 if r > t else -1.0
                            for k in range(lo + 1, hi + 1):
                                dM[i, j, k] += w * sign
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
        # gravity (planar.gravity_vector)
        for i in range(m):
            G[s + i] = 0.0
        for link in range(m):
            cx = pts[link, 0] + com[s + link] * np.cos(th[link])
            cy = pts[link, 1] + com[s + link] * np.sin(th[link])
            for i in range(link + 1):
                dx = -(cy - pts[i, 1])
                dy = cx - pts[i, 0]
                G[s + i] -= masses[s + link] * (gravity[0] * dx + gravity[1] * dy)
        # end-effector point and Jacobian (planar.point_kinematics at the tip)
        last = m - 1
        px = pts[last, 0] + lengths[s + last] * np.cos(th[last])
        py = pts[last, 1] + lengths[s + last] * np.sin(th[last])
        ee_p[a, 0] = px
        ee_p[a, 1] = py
        ee_p[a, 2] = 0.0
        for r in range(3):
            for c in range(n):
                ee_J[a, r, c] = 0.0
        for k in range(m):
            ee_J[a, 0, s + k] = -(py - pts[k, 1])
            ee_J[a, 1, s + k] = px - pts[k, 0]
    # end-effector pairs (points.point_pair; the points lie in the plane z = 0)
    for k in range(pair_arms.shape[0]):
        i, j = pair_arms[k, 0], pair_arms[k, 1]
        d0 = ee_p[j, 0] - ee_p[i, 0]
        d1 = ee_p[j, 1] - ee_p[i, 1]
        d2 = ee_p[j, 2] - ee_p[i, 2]
        f = np.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if f > 1e-12:
            n0, n1, n2 = d0 / f, d1 / f, d2 / f
        else:
            n0, n1, n2 = 1.0, 0.0, 0.0
        r0, r1, r2 = n1, -n0, 0.0  # right_of(n) in the plane
        phi[k] = f
        acc = 0.0
        for c in range(n):
            gi = -(n0 * ee_J[i, 0, c] + n1 * ee_J[i, 1, c] + n2 * ee_J[i, 2, c])
            gj = n0 * ee_J[j, 0, c] + n1 * ee_J[j, 1, c] + n2 * ee_J[j, 2, c]
            ti = r0 * ee_J[i, 0, c] + r1 * ee_J[i, 1, c] + r2 * ee_J[i, 2, c]
            tj = -(r0 * ee_J[j, 0, c] + r1 * ee_J[j, 1, c] + r2 * ee_J[j, 2, c])
            grad[k, c] = gi + gj
            tangent[k, c] = ti + tj
            acc += grad[k, c] * qd[c]
        phidot[k] = acc
        for r in range(3):
            witness[k, 0, r] = ee_p[i, r]
            witness[k, 1, r] = ee_p[j, r]
