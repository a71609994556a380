"""Compiled kernels of the cell State (numba, ``cache=True``).

* :func:`planar_cell_state`: the State of a cell of planar arms with end-effector pairs
  only, in one call (the kernel the fused simulators inline);
* :func:`chain_cell_state`: the whole generic State (dynamics, body frames, capsules,
  pairs) when every arm has a compiled kernel (``arm.compiled_kernel`` is ``"planar"``
  or ``"serial"``, see :mod:`coavoid.model.arms.base`);
* the pieces the Python path of :class:`~coavoid.model.cell.Cell` shares with it:
  :func:`place_capsules`, :func:`place_rates`, :func:`capsule_pairs`,
  :func:`capsule_rates` and :func:`mesh_rows`.

The arrays and their shapes are those of :class:`~coavoid.model.cell.State`; the
conventions (stacked joints, primitive table, pair rows) are in :mod:`coavoid.model.cell`.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from coavoid.model.arms.planar import dynamics_terms, link_frames_kernel, point_kinematics
from coavoid.model.arms.serial_kernels import (
    dynamics_rows,
    serial_dynamics_into,
    serial_frames_into,
)
from coavoid.model.geometry.capsules import segment_params, segment_segment
from coavoid.model.geometry.meshes import separation_normal
from coavoid.model.geometry.points import point_pair, right_of, right_xyz

__all__ = ["capsule_jacobian_into", "capsule_pairs", "capsule_pairs_geometry",
           "capsule_pairs_into", "capsule_pairs_rates", "capsule_rates", "chain_cell_state",
           "chain_state_into", "chain_work", "max_block", "mesh_rows", "place_capsules",
           "place_capsules_into", "place_rates", "planar_cell_state"]


@njit(cache=True)
def planar_cell_state(
    q, qd, offsets, lengths, masses, com, inertias, bases, gravity, pair_arms
):  # pragma: no cover - compiled
    """Compute the State of a cell of planar arms with end-effector pairs only.

    The pairs are all end-effector pairs between different arms (``Cell.fast``).  The
    arguments after ``(q, qd)`` are :meth:`~coavoid.model.cell.Cell.kernel_args`.

    Args:
        q: Stacked joint angles ``(N,)`` [rad].
        qd: Stacked joint velocities ``(N,)`` [rad/s].
        offsets: Column offsets of the arms ``(A + 1,)``.
        lengths: Stacked link lengths ``(N,)`` [m].
        masses: Stacked link masses ``(N,)`` [kg].
        com: Stacked centre-of-mass distances along the links ``(N,)`` [m].
        inertias: Stacked link inertias about their centres of mass ``(N,)`` [kg m^2].
        bases: The bases ``(A, 3)``, ``(x, y, yaw)`` [m, rad].
        gravity: The shared in-plane gravity ``(2,)`` [m/s^2].
        pair_arms: The two arms of each pair ``(P, 2)``.

    Returns:
        ``(M, h, G, phi, grad, phidot, tangent, witness)`` with the shapes and units of
            :class:`~coavoid.model.cell.State`.
    """
    n = q.shape[0]
    n_arms = offsets.shape[0] - 1
    n_pairs = pair_arms.shape[0]
    M = np.zeros((n, n))
    h = np.zeros(n)
    G = np.zeros(n)
    ee_p = np.zeros((n_arms, 3))
    ee_J = np.zeros((n_arms, 3, n))
    for a in range(n_arms):
        s, e = offsets[a], offsets[a + 1]
        Ma, ha, Ga = dynamics_terms(
            q[s:e], qd[s:e], lengths[s:e], masses[s:e], com[s:e], inertias[s:e],
            bases[a], gravity,
        )
        M[s:e, s:e] = Ma
        h[s:e] = ha
        G[s:e] = Ga
        p, J = point_kinematics(q[s:e], lengths[s:e], bases[a], e - s - 1, lengths[e - 1])
        ee_p[a] = p
        ee_J[a, :, s:e] = J
    phi = np.zeros(n_pairs)
    phidot = np.zeros(n_pairs)
    grad = np.zeros((n_pairs, n))
    tangent = np.zeros((n_pairs, n))
    witness = np.zeros((n_pairs, 2, 3))
    for k in range(n_pairs):
        i, j = pair_arms[k, 0], pair_arms[k, 1]
        f, g_i, g_j, t_i, t_j = point_pair(ee_p[i], ee_J[i], ee_p[j], ee_J[j])
        phi[k] = f
        grad[k] = g_i + g_j  # each is zero outside its own arm's columns
        tangent[k] = t_i + t_j
        phidot[k] = grad[k] @ qd
        witness[k, 0] = ee_p[i]
        witness[k, 1] = ee_p[j]
    return M, h, G, phi, grad, phidot, tangent, witness


@njit(cache=True)
def chain_cell_state(q, qd, offsets, kinds, prim0, body0, planar, serial, prim_body,
                      prim_a, prim_b, rad, pair_prims, cull, want_frames
                      ):  # pragma: no cover - compiled
    """Compute the whole generic State in one compiled call.

    For cells whose arms are all compiled chains: planar arms (``kinds[a] = 0``) and
    plain revolute URDF chains (1).

    ``planar = (lengths, masses, com, inertias, bases (A,3), gravity (A,2))`` and
    ``serial = (placements (N,4,4), axes (N,3), bases (A,4,4), masses, levers (N,3),
    inertias (N,3,3), gravity (A,3))`` are indexed by stacked joint (per arm for bases and
    gravity; rows of the other kind are unused).  Every primitive, the end-effector point
    included, is a capsule on a body of its arm.  With ``want_frames`` the body frames are
    returned too, stacked (``body0``), with each arm's Jacobians in its own columns.

    Args:
        q: Stacked joint angles ``(N,)`` [rad].
        qd: Stacked joint velocities ``(N,)`` [rad/s].
        offsets: Column offsets of the arms ``(A + 1,)``.
        kinds: Kernel of each arm ``(A,)``: 0 planar, 1 serial.
        prim0: First primitive of each arm ``(A + 1,)`` (its end-effector point).
        body0: First stacked body of each arm ``(A + 1,)``.
        planar: The planar arms' parameters (see above).
        serial: The serial chains' parameters (see above).
        prim_body: Body of each primitive in its arm ``(C,)``.
        prim_a: First end of each primitive in its body's frame ``(C, 3)`` [m].
        prim_b: Second end ``(C, 3)`` [m].
        rad: Radius of each primitive ``(C,)`` [m].
        pair_prims: The two primitives of each pair ``(P, 2)``.
        cull: Broad-phase threshold of each pair ``(P,)`` [m] (``R``, or ``inf``).
        want_frames: Also return the stacked body frames.

    Returns:
        ``(M, h, G, phi, grad, phidot, tangent, witness, narrow, FR, FO, FJv, FJw)``: the
            State's arrays (see :class:`~coavoid.model.cell.State`), the broad-phase mask
            ``(P,)`` and the stacked body rotations ``(B, 3, 3)``, origins ``(B, 3)`` [m] and
            linear and angular Jacobians ``(B, 3, m_max)`` (``B = 0`` without
            ``want_frames``).
    """
    ws = chain_work(q.shape[0], offsets, prim0, body0, pair_prims)
    chain_state_into(q, qd, offsets, kinds, prim0, body0, planar, serial, prim_body, prim_a,
                     prim_b, rad, pair_prims, cull, ws)
    st, fr, pr = ws
    n_bodies = body0[-1] if want_frames else 0
    return (st[0], st[1], st[2], pr[0], pr[1], pr[2], pr[3], pr[4], pr[5],
            fr[0][:n_bodies], fr[1][:n_bodies], fr[2][:n_bodies], fr[3][:n_bodies])


@njit(inline="always")
def max_block(offsets: np.ndarray) -> int:  # pragma: no cover - compiled
    """Return the largest arm block ``max_a (offsets[a + 1] - offsets[a])`` (0 without arms).

    Args:
        offsets: Joint offsets of the arms ``(A + 1,)``.

    Returns:
        The most joints of one arm.
    """
    m_max = 0
    for a in range(offsets.shape[0] - 1):
        m_max = max(m_max, offsets[a + 1] - offsets[a])
    return m_max


@njit(cache=True)
def chain_work(n, offsets, prim0, body0, pair_prims):  # pragma: no cover - compiled
    """Return the workspace of :func:`chain_state_into` for a cell (allocated once).

    ``(state, frames, pairs)``: ``state = (M, h, G, p0, p1, J0, J1)``, ``frames = (FR,
    FO, FJv, FJw, w, sc, dw, cols)`` and ``pairs = (phi, grad, phidot, tangent, witness,
    narrow, rows, tspeed, need, vel, geo, hl, used)``, zeroed (with the shapes of
    :func:`chain_cell_state`'s results; ``w``, ``sc`` and ``dw`` the serial kernels'
    scratch; ``cols`` the column ranges of each pair's two arms and ``rows``, ``tspeed``,
    ``need`` (all ``inf``: every narrow pair gets its rows), ``vel`` (the end points'
    velocities ``(2, C, 3)``), ``geo`` ``(P, 8)`` and ``hl`` ``(C,)`` those of
    :func:`capsule_pairs_into`; ``used`` ``(C,)`` marks the primitives of narrow pairs).

    Args:
        n: Stacked joints N.
        offsets: Column offsets of the arms ``(A + 1,)``.
        prim0: First primitive of each arm ``(A + 1,)``.
        body0: First stacked body of each arm ``(A + 1,)``.
        pair_prims: The two primitives of each pair ``(P, 2)``.

    Returns:
        The workspace.
    """
    n_arms = offsets.shape[0] - 1
    m_max = max_block(offsets)
    n_prim = prim0[-1]
    n_bodies = body0[-1]
    n_pairs = pair_prims.shape[0]
    cols = np.zeros((n_pairs, 4), dtype=np.int64)
    for k in range(n_pairs):
        ai = 0
        aj = 0
        for a in range(n_arms):
            if prim0[a] <= pair_prims[k, 0] < prim0[a + 1]:
                ai = a
            if prim0[a] <= pair_prims[k, 1] < prim0[a + 1]:
                aj = a
        lo, hi = min(ai, aj), max(ai, aj)
        cols[k, 0], cols[k, 1] = offsets[lo], offsets[lo + 1]
        if hi != lo:
            cols[k, 2], cols[k, 3] = offsets[hi], offsets[hi + 1]
    state = (np.zeros((n, n)), np.zeros(n), np.zeros(n), np.zeros((n_prim, 3)),
             np.zeros((n_prim, 3)), np.zeros((n_prim, 3, n)), np.zeros((n_prim, 3, n)))
    frames = (np.zeros((n_bodies, 3, 3)), np.zeros((n_bodies, 3)),
              np.zeros((n_bodies, 3, m_max)), np.zeros((n_bodies, 3, m_max)),
              np.zeros((n, 3)), np.zeros((4, 3, 3)), np.zeros((dynamics_rows(m_max), 3)), cols)
    pairs = (np.zeros(n_pairs), np.zeros((n_pairs, n)), np.zeros(n_pairs),
             np.zeros((n_pairs, n)), np.zeros((n_pairs, 2, 3)),
             np.zeros(n_pairs, dtype=np.bool_), np.zeros(n_pairs, dtype=np.bool_),
             np.zeros(n_pairs), np.full(n_pairs, np.inf), np.zeros((2, n_prim, 3)),
             np.zeros((n_pairs, 8)), np.zeros(n_prim), np.zeros(n_prim, dtype=np.bool_))
    return state, frames, pairs


@njit(cache=True)
def chain_state_into(q, qd, offsets, kinds, prim0, body0, planar, serial, prim_body, prim_a,
                     prim_b, rad, pair_prims, cull, ws):  # pragma: no cover - compiled
    """Write :func:`chain_cell_state` into the workspace ``ws`` (:func:`chain_work`).

    The serial chains allocate nothing; the planar arms' kernels return fresh arrays,
    copied.  The pairs as :func:`capsule_pairs_into` (with the workspace's ``need``: all
    ``inf`` gives :func:`chain_cell_state`'s rows), in its two passes: between them the
    end points' Jacobians and velocities only of the primitives of narrow pairs (the
    only ones the second pass reads; the others' stay as they were).

    Args:
        q: Stacked joint angles ``(N,)`` [rad].
        qd: Stacked joint velocities ``(N,)`` [rad/s].
        offsets: See :func:`chain_cell_state` (the same arguments, ``want_frames`` aside).
        kinds: Idem.
        prim0: Idem.
        body0: Idem.
        planar: Idem.
        serial: Idem.
        prim_body: Idem.
        prim_a: Idem.
        prim_b: Idem.
        rad: Idem.
        pair_prims: Idem.
        cull: Idem.
        ws: The workspace, written.
    """
    n_arms = offsets.shape[0] - 1
    st, fr, pr = ws
    M, h, G, p0, p1, J0, J1 = st
    FR, FO, FJv, FJw, wax, sc, dw, cols = fr
    lengths, masses, com, inertias, p_bases, p_gravity = planar
    place, axes, s_bases, s_masses, levers, s_inertias, s_gravity = serial
    for a in range(n_arms):
        s, e = offsets[a], offsets[a + 1]
        b0 = body0[a]
        if kinds[a] == 0:
            qa = q[s:e]
            Rm, o, Jv, Jw = link_frames_kernel(qa, lengths[s:e], p_bases[a])
            Ma, ha, Ga = dynamics_terms(qa, qd[s:e], lengths[s:e], masses[s:e], com[s:e],
                                        inertias[s:e], p_bases[a], p_gravity[a])
            M[s:e, s:e] = Ma
            h[s:e] = ha
            G[s:e] = Ga
            for b in range(e - s + 1):
                FR[b0 + b] = Rm[b]
                FO[b0 + b] = o[b]
                FJv[b0 + b, :, :e - s] = Jv[b]
                FJw[b0 + b, :, :e - s] = Jw[b]
        else:
            serial_frames_into(q, s, e, place, axes, s_bases[a], b0, FR, FO, FJv, FJw, wax, sc)
            serial_dynamics_into(qd, s, e, b0, FR, FO, FJv, FJw, s_masses, levers, s_inertias,
                                 s_gravity[a], M, h, G, dw)
        place_capsules_into(FR, FO, FJv, FJw, b0, prim_body, prim_a, prim_b, prim0[a],
                            prim0[a + 1], prim0[a], s, e - s, p0, p1, J0, J1, False)
    narrow, vel, used = pr[5], pr[9], pr[12]
    capsule_pairs_geometry(p0, p1, rad, pair_prims, cull, cols, pr[0], pr[1], pr[2], pr[3],
                           pr[4], narrow, pr[6], pr[7], pr[8], pr[10], pr[11])
    for c in range(used.shape[0]):
        used[c] = False
    for k in range(pair_prims.shape[0]):
        if narrow[k]:
            used[pair_prims[k, 0]] = True
            used[pair_prims[k, 1]] = True
    for a in range(n_arms):  # the Jacobians and velocities J qd the second pass reads
        s, e = offsets[a], offsets[a + 1]
        for c in range(prim0[a], prim0[a + 1]):
            if not used[c]:
                continue
            capsule_jacobian_into(FO, FJv, FJw, body0[a] + prim_body[c], c, s, e - s, p0, p1,
                                  J0, J1)
            for i in range(3):
                v0 = 0.0
                v1 = 0.0
                for j in range(s, e):
                    v0 += J0[c, i, j] * qd[j]
                    v1 += J1[c, i, j] * qd[j]
                vel[0, c, i] = v0
                vel[1, c, i] = v1
    capsule_pairs_rates(J0, J1, pair_prims, qd, cols, pr[1], pr[2], pr[3], narrow, pr[6],
                        pr[7], vel, pr[10])


@njit(cache=True)
def place_capsules(Rm, o, Jv, Jw, bodies, a_loc, b_loc, col0, row0, p0, p1, J0, J1
                    ):  # pragma: no cover - compiled
    """Write the world end points and Jacobians of one arm's capsules into cell arrays.

    Rows ``row0:`` of the cell-level arrays; the arm's joints are columns
    ``col0:col0+n``.  An end point ``p`` of body ``b`` has the Jacobian
    ``Jv_b + Jw_b x (p - o_b)``.

    Args:
        Rm: The arm's body rotations ``(B, 3, 3)``.
        o: Body origins ``(B, 3)`` [m].
        Jv: Linear Jacobians of the origins ``(B, 3, n)`` [m/rad].
        Jw: Angular Jacobians ``(B, 3, n)``.
        bodies: Body of each capsule ``(c,)``.
        a_loc: First end of each capsule in its body's frame ``(c, 3)`` [m].
        b_loc: Second end ``(c, 3)`` [m].
        col0: First column of the arm's joints in the stacked arrays.
        row0: First row of the arm's capsules in the cell's primitive table.
        p0: Cell array of first end points ``(C, 3)`` [m], written.
        p1: Cell array of second end points ``(C, 3)`` [m], written.
        J0: Their Jacobians ``(C, 3, N)`` [m/rad], written.
        J1: Their Jacobians ``(C, 3, N)`` [m/rad], written.
    """
    place_capsules_into(Rm, o, Jv, Jw, 0, bodies, a_loc, b_loc, 0, bodies.shape[0], row0, col0,
                        Jv.shape[2], p0, p1, J0, J1, True)


@njit(cache=True)
def place_capsules_into(Rm, o, Jv, Jw, b0, bodies, a_loc, b_loc, c0, c1, row0, col0, ncols, p0,
                        p1, J0, J1, jac):  # pragma: no cover - compiled
    """Write capsules ``c0:c1`` of a table into rows ``row0:`` (:func:`place_capsules`).

    Capsule ``c`` is on body ``b0 + bodies[c]`` of the frames; its rows are
    ``row0 + c - c0``, its Jacobian columns ``col0:col0 + ncols`` (only with ``jac``:
    else :func:`capsule_jacobian_into` writes them later, where they are read).

    Args:
        Rm: Body rotations ``(B, 3, 3)``.
        o: Body origins ``(B, 3)`` [m].
        Jv: Linear Jacobians of the origins ``(B, 3, m)`` [m/rad], ``m >= ncols``.
        Jw: Angular Jacobians ``(B, 3, m)``.
        b0: The row of the arm's body 0 in the frames.
        bodies: Body of each capsule in its arm ``(c,)``.
        a_loc: First end of each capsule in its body's frame ``(c, 3)`` [m].
        b_loc: Second end ``(c, 3)`` [m].
        c0: First capsule placed.
        c1: One past the last.
        row0: The cell row of capsule ``c0``.
        col0: First column of the arm's joints.
        ncols: The arm's joints.
        p0: Cell array of first end points ``(C, 3)`` [m], written.
        p1: Cell array of second end points ``(C, 3)`` [m], written.
        J0: Their Jacobians ``(C, 3, N)`` [m/rad], written.
        J1: Their Jacobians ``(C, 3, N)`` [m/rad], written.
        jac: Also write the Jacobians.
    """
    for c in range(c0, c1):
        b = b0 + bodies[c]
        row = row0 + c - c0
        for side in range(2):
            loc = a_loc[c] if side == 0 else b_loc[c]
            P = p0 if side == 0 else p1
            for i in range(3):
                P[row, i] = o[b, i] + Rm[b, i, 0] * loc[0] + Rm[b, i, 1] * loc[1] \
                    + Rm[b, i, 2] * loc[2]
        if jac:
            capsule_jacobian_into(o, Jv, Jw, b, row, col0, ncols, p0, p1, J0, J1)


@njit(cache=True)
def capsule_jacobian_into(o, Jv, Jw, b, row, col0, ncols, p0, p1, J0, J1
                          ):  # pragma: no cover - compiled
    """Write the Jacobians of the end points of the capsule in row ``row``, on body ``b``.

    ``J = Jv_b + Jw_b x (p - o_b)`` at its placed end points ``p0[row]``, ``p1[row]``
    (:func:`place_capsules_into`), in columns ``col0:col0 + ncols``.

    Args:
        o: Body origins ``(B, 3)`` [m].
        Jv: Linear Jacobians of the origins ``(B, 3, m)`` [m/rad], ``m >= ncols``.
        Jw: Angular Jacobians ``(B, 3, m)``.
        b: The capsule's body row in the frames.
        row: Its row in the cell arrays.
        col0: First column of its arm's joints.
        ncols: Its arm's joints.
        p0: Cell array of first end points ``(C, 3)`` [m].
        p1: Cell array of second end points ``(C, 3)`` [m].
        J0: Their Jacobians ``(C, 3, N)`` [m/rad], written.
        J1: Their Jacobians ``(C, 3, N)`` [m/rad], written.
    """
    for side in range(2):
        P = p0 if side == 0 else p1
        J = J0 if side == 0 else J1
        d0, d1, d2 = P[row, 0] - o[b, 0], P[row, 1] - o[b, 1], P[row, 2] - o[b, 2]
        for j in range(ncols):  # v = Jv + Jw x d
            wx, wy, wz = Jw[b, 0, j], Jw[b, 1, j], Jw[b, 2, j]
            J[row, 0, col0 + j] = Jv[b, 0, j] + wy * d2 - wz * d1
            J[row, 1, col0 + j] = Jv[b, 1, j] + wz * d0 - wx * d2
            J[row, 2, col0 + j] = Jv[b, 2, j] + wx * d1 - wy * d0


@njit(cache=True)
def place_rates(Rm, o, Jv, Jw, bodies, a_loc, b_loc, qd, row0, p0, p1, v0, v1
                 ):  # pragma: no cover - compiled
    """Write the world end points and velocities of one arm's capsules into cell arrays.

    Rows ``row0:`` of the cell-level arrays: ``v = Jv qd + (Jw qd) x (p - o)``.

    Args:
        Rm: The arm's body rotations ``(B, 3, 3)``.
        o: Body origins ``(B, 3)`` [m].
        Jv: Linear Jacobians of the origins ``(B, 3, n)`` [m/rad].
        Jw: Angular Jacobians ``(B, 3, n)``.
        bodies: Body of each capsule ``(c,)``.
        a_loc: First end of each capsule in its body's frame ``(c, 3)`` [m].
        b_loc: Second end ``(c, 3)`` [m].
        qd: The arm's own joint rates ``(n,)`` [rad/s].
        row0: First row of the arm's capsules in the cell's primitive table.
        p0: Cell array of first end points ``(C, 3)`` [m], written.
        p1: Cell array of second end points ``(C, 3)`` [m], written.
        v0: Their velocities ``(C, 3)`` [m/s], written.
        v1: Their velocities ``(C, 3)`` [m/s], written.
    """
    n = Jv.shape[2]
    for c in range(bodies.shape[0]):
        b = bodies[c]
        vo = np.zeros(3)
        w = np.zeros(3)
        for i in range(3):
            for j in range(n):
                vo[i] += Jv[b, i, j] * qd[j]
                w[i] += Jw[b, i, j] * qd[j]
        row = row0 + c
        for side in range(2):
            loc = a_loc[c] if side == 0 else b_loc[c]
            P = p0 if side == 0 else p1
            V = v0 if side == 0 else v1
            for i in range(3):
                P[row, i] = o[b, i] + Rm[b, i, 0] * loc[0] + Rm[b, i, 1] * loc[1] \
                    + Rm[b, i, 2] * loc[2]
            d0, d1, d2 = P[row, 0] - o[b, 0], P[row, 1] - o[b, 1], P[row, 2] - o[b, 2]
            V[row, 0] = vo[0] + w[1] * d2 - w[2] * d1
            V[row, 1] = vo[1] + w[2] * d0 - w[0] * d2
            V[row, 2] = vo[2] + w[0] * d1 - w[1] * d0


@njit(cache=True)
def capsule_rates(p0, p1, v0, v1, rad, pair_prims):  # pragma: no cover - compiled
    """Return ``phi`` and ``phidot`` of the given primitive pairs, exact (no broad phase).

    From the end points and their velocities: ``phidot = n^T (v(c_q) - v(c_p))`` with
    the witness points moving as material points of their segments (the State's
    ``grad qd``); with crossing axes the fallback normal ``(1, 0, 0)``.

    Args:
        p0: First end points of all primitives ``(C, 3)`` [m].
        p1: Second end points ``(C, 3)`` [m].
        v0: Velocities of the first end points ``(C, 3)`` [m/s].
        v1: Velocities of the second end points ``(C, 3)`` [m/s].
        rad: Radii ``(C,)`` [m].
        pair_prims: The two primitives of each selected pair ``(S, 2)``.

    Returns:
        ``(phi, phidot)``, each ``(S,)``: surface distances [m] and their rates [m/s].
    """
    m = pair_prims.shape[0]
    phi = np.zeros(m)
    phidot = np.zeros(m)
    for k in range(m):
        a, b = pair_prims[k, 0], pair_prims[k, 1]
        dist, s, t, c_p, c_q = segment_segment(p0[a], p1[a], p0[b], p1[b])
        phi[k] = dist - rad[a] - rad[b]
        if dist > 1e-12:
            acc = 0.0
            for i in range(3):
                va = (1.0 - s) * v0[a, i] + s * v1[a, i]
                vb = (1.0 - t) * v0[b, i] + t * v1[b, i]
                acc += (c_q[i] - c_p[i]) / dist * (vb - va)
            phidot[k] = acc
        else:  # the State's fallback normal (1, 0, 0)
            phidot[k] = (1.0 - t) * v0[b, 0] + t * v1[b, 0] - (1.0 - s) * v0[a, 0] \
                - s * v1[a, 0]
    return phi, phidot


@njit(cache=True)
def capsule_pairs(p0, p1, rad, J0, J1, pair_prims, R, qd):  # pragma: no cover - compiled
    r"""Return distances, gradient rows, rates and tie-break rows of primitive pairs.

    With a bounding-sphere broad phase: a pair whose spheres are farther apart than its
    R gets the sphere lower bound as phi and zero rows (it contributes nothing).  For
    the others, with ``c_p``, ``c_q`` the closest points of the two segments and
    ``n = (c_q - c_p)/|c_q - c_p|`` (``(1, 0, 0)`` when the axes intersect):

    .. math::

        \phi = |c_q - c_p| - r_a - r_b,\quad
        grad = n^T (J(c_q) - J(c_p)),\quad
        tangent = right(n)^T (J(c_p) - J(c_q))

    and ``phidot = grad qd``; the witness points are on the capsule surfaces.

    Args:
        p0: First end points of all primitives ``(C, 3)`` [m].
        p1: Second end points ``(C, 3)`` [m].
        rad: Radii ``(C,)`` [m].
        J0: Jacobians of the first end points ``(C, 3, N)`` [m/rad].
        J1: Jacobians of the second end points ``(C, 3, N)`` [m/rad].
        pair_prims: The two primitives of each pair ``(P, 2)``.
        R: Broad-phase threshold of each pair ``(P,)`` [m].
        qd: Stacked joint velocities ``(N,)`` [rad/s].

    Returns:
        ``(phi, grad, phidot, tangent, witness, narrow)``: ``(P,)`` [m], ``(P, N)``
            [m/rad], ``(P,)`` [m/s], ``(P, N)`` [m/rad], ``(P, 2, 3)`` [m] and the mask
            ``(P,)`` of pairs that passed the broad phase.
    """
    n_pairs = pair_prims.shape[0]
    n = qd.shape[0]
    cols = np.zeros((n_pairs, 4), dtype=np.int64)
    cols[:, 1] = n
    out = (np.zeros(n_pairs), np.zeros((n_pairs, n)), np.zeros(n_pairs),
           np.zeros((n_pairs, n)), np.zeros((n_pairs, 2, 3)), np.zeros(n_pairs, dtype=np.bool_))
    capsule_pairs_into(p0, p1, rad, J0, J1, pair_prims, R, qd, cols, out[0], out[1], out[2],
                       out[3], out[4], out[5], np.zeros(n_pairs, dtype=np.bool_),
                       np.zeros(n_pairs), np.full(n_pairs, np.inf), np.zeros((2, 1, 3)),
                       np.zeros((n_pairs, 8)), np.zeros(p0.shape[0]))
    return out


@njit(inline="always")
def _clear_rows(k, cols, grad, tangent):  # pragma: no cover - compiled
    """Zero pair ``k``'s rows in its column ranges."""
    for r in range(2):
        for j in range(cols[k, 2 * r], cols[k, 2 * r + 1]):
            grad[k, j] = 0.0
            tangent[k, j] = 0.0


@njit(inline="always")
def _pair_rows(k, a, b, s, t, n0, n1, n2, rt0, rt1, rt2, J0, J1, qd, cols, grad, tangent
               ):  # pragma: no cover - compiled
    """Write pair ``k``'s rows; return ``(grad qd, tangent qd)``."""
    acc = 0.0
    tacc = 0.0
    for r in range(2):  # rows n^T (J(c_q) - J(c_p)) and right^T (J(c_p) - J(c_q))
        for j in range(cols[k, 2 * r], cols[k, 2 * r + 1]):
            ja0 = (1.0 - s) * J0[a, 0, j] + s * J1[a, 0, j]
            ja1 = (1.0 - s) * J0[a, 1, j] + s * J1[a, 1, j]
            ja2 = (1.0 - s) * J0[a, 2, j] + s * J1[a, 2, j]
            jb0 = (1.0 - t) * J0[b, 0, j] + t * J1[b, 0, j]
            jb1 = (1.0 - t) * J0[b, 1, j] + t * J1[b, 1, j]
            jb2 = (1.0 - t) * J0[b, 2, j] + t * J1[b, 2, j]
            g = n0 * (jb0 - ja0) + n1 * (jb1 - ja1) + n2 * (jb2 - ja2)
            tg = rt0 * (ja0 - jb0) + rt1 * (ja1 - jb1) + rt2 * (ja2 - jb2)
            grad[k, j] = g
            tangent[k, j] = tg
            acc += g * qd[j]
            tacc += tg * qd[j]
    return acc, tacc


@njit(cache=True)
def capsule_pairs_into(p0, p1, rad, J0, J1, pair_prims, R, qd, cols, phi, grad, phidot,
                       tangent, witness, narrow, rows, tspeed, need, vel, geo, hl
                       ):  # pragma: no cover - compiled
    """Write :func:`capsule_pairs` into arrays, the rows where needed and in given columns.

    A narrow pair ``k`` with ``phi < need[k]`` gets its rows, in columns
    ``cols[k, 0]:cols[k, 1]`` and then ``cols[k, 2]:cols[k, 3]`` (its arms' joints; the
    Jacobians are zero elsewhere and the other columns are left as they are, zero), and
    ``phidot = grad qd``.  Every other pair gets zero rows (only those of a pair with
    ``rows[k]`` set, rows at the last call, are cleared: the others are zero already); a
    narrow one among them gets ``phidot`` from the end points' velocities ``vel`` instead
    (the same quantity, another rounding).  ``need = inf`` gives :func:`capsule_pairs`.
    ``tspeed`` is ``tangent qd`` of every pair (the suspect screen's tangential speed).
    In two passes, :func:`capsule_pairs_geometry` then :func:`capsule_pairs_rates` (the
    State calls them apart, placing between them only the Jacobians they read).

    Args:
        p0: See :func:`capsule_pairs`.
        p1: Idem.
        rad: Idem.
        J0: Idem.
        J1: Idem.
        pair_prims: Idem.
        R: Idem.
        qd: Idem.
        cols: Column ranges of each pair ``(P, 4)``.
        phi: ``(P,)`` [m], written.
        grad: ``(P, N)`` [m/rad], written in the ranges.
        phidot: ``(P,)`` [m/s], written.
        tangent: ``(P, N)`` [m/rad], written in the ranges.
        witness: ``(P, 2, 3)`` [m], written.
        narrow: ``(P,)``, written.
        rows: ``(P,)``: the pairs with rows, read and written.
        tspeed: ``(P,)`` [m/s], written.
        need: ``(P,)`` [m]: the distance below which a pair gets rows.
        vel: The end points' velocities ``(2, C, 3)`` [m/s] (read only for narrow pairs
            without rows).
        geo: Scratch ``(P, 8)``.
        hl: Scratch ``(C,)``.
    """
    capsule_pairs_geometry(p0, p1, rad, pair_prims, R, cols, phi, grad, phidot, tangent,
                           witness, narrow, rows, tspeed, need, geo, hl)
    capsule_pairs_rates(J0, J1, pair_prims, qd, cols, grad, phidot, tangent, narrow, rows,
                        tspeed, vel, geo)


@njit(cache=True)
def capsule_pairs_geometry(p0, p1, rad, pair_prims, R, cols, phi, grad, phidot, tangent,
                           witness, narrow, rows, tspeed, need, geo, hl
                           ):  # pragma: no cover - compiled
    """The first pass of :func:`capsule_pairs_into`: all but the rows and the rates.

    Every pair's ``phi``, ``witness`` and ``narrow``, and ``rows`` (set for the narrow
    pairs with ``phi < need``, cleared with their rows for the others); a culled pair
    gets its zero rates too.  A narrow pair's closest-point parameters, normal and
    tangent direction go to ``geo[k] = (s, t, n, right(n))`` for
    :func:`capsule_pairs_rates`.

    Args:
        p0: See :func:`capsule_pairs_into`.
        p1: Idem.
        rad: Idem.
        pair_prims: Idem.
        R: Idem.
        cols: Idem.
        phi: Idem.
        grad: Idem.
        phidot: Idem.
        tangent: Idem.
        witness: Idem.
        narrow: Idem.
        rows: Idem.
        tspeed: Idem.
        need: Idem.
        geo: Scratch ``(P, 8)``, written.
        hl: Scratch ``(C,)``: half the length of each primitive [m], written.
    """
    for c in range(hl.shape[0]):
        la2 = 0.0
        for i in range(3):
            la2 += (p1[c, i] - p0[c, i]) ** 2
        hl[c] = 0.5 * np.sqrt(la2)
    n_pairs = pair_prims.shape[0]
    for k in range(n_pairs):
        a, b = pair_prims[k, 0], pair_prims[k, 1]
        dc2 = 0.0
        for i in range(3):
            dc2 += (0.5 * (p0[b, i] + p1[b, i] - p0[a, i] - p1[a, i])) ** 2
        bound = np.sqrt(dc2) - hl[a] - rad[a] - hl[b] - rad[b]
        if bound > R[k]:
            phi[k] = bound
            phidot[k] = 0.0
            tspeed[k] = 0.0
            narrow[k] = False
            if rows[k]:
                _clear_rows(k, cols, grad, tangent)
                rows[k] = False
            for i in range(3):
                witness[k, 0, i] = 0.5 * (p0[a, i] + p1[a, i])
                witness[k, 1, i] = 0.5 * (p0[b, i] + p1[b, i])
            continue
        narrow[k] = True
        s, t = segment_params(p0[a, 0], p0[a, 1], p0[a, 2], p1[a, 0], p1[a, 1], p1[a, 2],
                              p0[b, 0], p0[b, 1], p0[b, 2], p1[b, 0], p1[b, 1], p1[b, 2])
        cp0 = (1.0 - s) * p0[a, 0] + s * p1[a, 0]  # as segment_segment's c_p, c_q
        cp1 = (1.0 - s) * p0[a, 1] + s * p1[a, 1]
        cp2 = (1.0 - s) * p0[a, 2] + s * p1[a, 2]
        cq0 = (1.0 - t) * p0[b, 0] + t * p1[b, 0]
        cq1 = (1.0 - t) * p0[b, 1] + t * p1[b, 1]
        cq2 = (1.0 - t) * p0[b, 2] + t * p1[b, 2]
        e0, e1, e2 = cq0 - cp0, cq1 - cp1, cq2 - cp2
        acc = 0.0
        acc += e0 * e0
        acc += e1 * e1
        acc += e2 * e2
        dist = np.sqrt(acc)
        if dist > 1e-12:
            n0, n1, n2 = (cq0 - cp0) / dist, (cq1 - cp1) / dist, (cq2 - cp2) / dist
        else:  # intersecting axes: deterministic fallback, phi <= 0 is a collision anyway
            n0, n1, n2 = 1.0, 0.0, 0.0
        phi[k] = dist - rad[a] - rad[b]
        rt0, rt1, rt2 = right_xyz(n0, n1, n2)
        g = geo[k]
        g[0], g[1], g[2], g[3], g[4], g[5], g[6], g[7] = s, t, n0, n1, n2, rt0, rt1, rt2
        if not phi[k] < need[k]:  # no rows: the rates from the end points' velocities
            if rows[k]:
                _clear_rows(k, cols, grad, tangent)
                rows[k] = False
        else:
            rows[k] = True
        witness[k, 0, 0] = cp0 + rad[a] * n0
        witness[k, 0, 1] = cp1 + rad[a] * n1
        witness[k, 0, 2] = cp2 + rad[a] * n2
        witness[k, 1, 0] = cq0 - rad[b] * n0
        witness[k, 1, 1] = cq1 - rad[b] * n1
        witness[k, 1, 2] = cq2 - rad[b] * n2


@njit(cache=True)
def capsule_pairs_rates(J0, J1, pair_prims, qd, cols, grad, phidot, tangent, narrow, rows,
                        tspeed, vel, geo):  # pragma: no cover - compiled
    """The second pass of :func:`capsule_pairs_into`: the narrow pairs' rows and rates.

    Reads the Jacobians (rows) and ``vel`` (no rows) of the narrow pairs' primitives only.

    Args:
        J0: See :func:`capsule_pairs_into`.
        J1: Idem.
        pair_prims: Idem.
        qd: Idem.
        cols: Idem.
        grad: Idem.
        phidot: Idem.
        tangent: Idem.
        narrow: Idem (as :func:`capsule_pairs_geometry` wrote it).
        rows: Idem (idem).
        tspeed: Idem.
        vel: Idem.
        geo: Idem (idem).
    """
    for k in range(pair_prims.shape[0]):
        if not narrow[k]:
            continue
        a, b = pair_prims[k, 0], pair_prims[k, 1]
        g = geo[k]
        s, t, n0, n1, n2, rt0, rt1, rt2 = g[0], g[1], g[2], g[3], g[4], g[5], g[6], g[7]
        if rows[k]:
            phidot[k], tspeed[k] = _pair_rows(k, a, b, s, t, n0, n1, n2, rt0, rt1, rt2, J0, J1,
                                              qd, cols, grad, tangent)
        else:  # the rates from the end points' velocities
            acc = 0.0
            tacc = 0.0
            for i in range(3):
                va = (1.0 - s) * vel[0, a, i] + s * vel[1, a, i]
                vb = (1.0 - t) * vel[0, b, i] + t * vel[1, b, i]
                acc += (n0 if i == 0 else n1 if i == 1 else n2) * (vb - va)
                tacc += (rt0 if i == 0 else rt1 if i == 1 else rt2) * (va - vb)
            phidot[k] = acc
            tspeed[k] = tacc


@njit(cache=True)
def mesh_rows(ks, phi_m, points, bodies, O, JV, JW, qd, phi, grad, phidot, tangent, witness
               ):  # pragma: no cover - compiled
    """Overwrite the rows of the refined pairs ``ks`` with their mesh results.

    Per refined pair ``m``: coal's distance ``phi_m[m]``, ``points[m]`` = (witness point on
    A, witness point on B, coal's normal); ``bodies[m]`` the rows of A's and B's frames in
    the stacked body origins ``O`` (B, 3) and linear and angular Jacobians ``JV``, ``JW``
    (B, 3, N) over the stacked joints.  A witness point moves as a material point of its
    body, ``J(w) = Jv + Jw x (w - o)``; the rows are ``n^T (J(w_b) - J(w_a))`` and
    ``right(n)^T (J(w_a) - J(w_b))``, as for capsules.

    Args:
        ks: Indices of the refined pairs ``(m,)``.
        phi_m: Coal's signed distances ``(m,)`` [m].
        points: Per refined pair ``(m, 3, 3)``: witness on A, witness on B, normal.
        bodies: Stacked body rows of A and B ``(m, 2)``.
        O: Stacked body origins ``(B, 3)`` [m].
        JV: Stacked linear Jacobians ``(B, 3, N)`` [m/rad].
        JW: Stacked angular Jacobians ``(B, 3, N)``.
        qd: Stacked joint velocities ``(N,)`` [rad/s].
        phi: The State's distances ``(P,)`` [m], overwritten at ``ks``.
        grad: The State's rows ``(P, N)``, overwritten at ``ks``.
        phidot: The State's rates ``(P,)`` [m/s], overwritten at ``ks``.
        tangent: The State's tangent rows ``(P, N)``, overwritten at ``ks``.
        witness: The State's witness points ``(P, 2, 3)`` [m], overwritten at ``ks``.
    """
    n = qd.shape[0]
    for m in range(ks.shape[0]):
        k = ks[m]
        a, b = bodies[m, 0], bodies[m, 1]
        w_a, w_b = points[m, 0], points[m, 1]
        nv = separation_normal(phi_m[m], w_a, w_b, points[m, 2], O[a], O[b])
        rt = right_of(nv)
        da0, da1, da2 = w_a[0] - O[a, 0], w_a[1] - O[a, 1], w_a[2] - O[a, 2]
        db0, db1, db2 = w_b[0] - O[b, 0], w_b[1] - O[b, 1], w_b[2] - O[b, 2]
        acc = 0.0
        for j in range(n):
            ja0 = JV[a, 0, j] + JW[a, 1, j] * da2 - JW[a, 2, j] * da1
            ja1 = JV[a, 1, j] + JW[a, 2, j] * da0 - JW[a, 0, j] * da2
            ja2 = JV[a, 2, j] + JW[a, 0, j] * da1 - JW[a, 1, j] * da0
            jb0 = JV[b, 0, j] + JW[b, 1, j] * db2 - JW[b, 2, j] * db1
            jb1 = JV[b, 1, j] + JW[b, 2, j] * db0 - JW[b, 0, j] * db2
            jb2 = JV[b, 2, j] + JW[b, 0, j] * db1 - JW[b, 1, j] * db0
            g = nv[0] * (jb0 - ja0) + nv[1] * (jb1 - ja1) + nv[2] * (jb2 - ja2)
            grad[k, j] = g
            tangent[k, j] = rt[0] * (ja0 - jb0) + rt[1] * (ja1 - jb1) + rt[2] * (ja2 - jb2)
            acc += g * qd[j]
        phi[k] = phi_m[m]
        phidot[k] = acc
        for i in range(3):
            witness[k, 0, i] = w_a[i]
            witness[k, 1, i] = w_b[i]
