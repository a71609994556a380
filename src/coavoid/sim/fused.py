"""The fused closed loops: State, law and solve in one call, without allocation.

``_closed_loop`` (with ``_pack`` and ``_workspace``): that of planar end-effector cells
(``cell.fast``), the kernel of the campaign core :mod:`coavoid.sim.batch` (its module
docstring, Kernels, describes it) and of the compiled engine.

:func:`chain_closed_loop` evaluates ``xdot`` of the closed loop (``docs/math.md``, Plant
and The law) at ``x = [q, qd, z]`` for a cell of compiled chains (planar arms and plain
revolute URDF chains, capsule pairs: ``Cell._chain``) into a workspace allocated once
per run (:func:`chain_loop_work`):

* the State by :func:`~coavoid.model.cell_kernels.chain_state_into` (the serial chains'
  frames, dynamics, capsules and pair rows written in place; a pair the broad phase culls
  gets only its distance bound; a narrow pair gets rows only where the law reads them,
  ``phi < R`` (every narrow pair for the ``cooperative-paper-rate`` kind), in its two
  arms' columns only, and else its ``phidot`` and tangential speed from the capsule end
  points' velocities: the law's coefficient of a row is zero at ``phi >= R``);
* the law by :func:`~coavoid.control.cooperative.law.law_into`, inlined, with plain sums
  instead of BLAS dot products (natural branch, no disturbance);
* the plant ``M qdd = u + G - h - G`` by :func:`block_lu_into`, a plain LU with partial
  pivoting per arm block instead of LAPACK.

So the numbers are the reference's operations but for the dot products' and the
solve's summation order: they agree with the reference to rounding at one evaluation,
and trajectories agree as far as the closed loop keeps rounding small (the measured
agreement is in :mod:`coavoid.sim.engine`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numba import njit

from coavoid.control.cooperative.law import (
    BRANCH_NATURAL,
    KIND_COOPERATIVE_PAPER_RATE,
    PAIR_RMAX,
    LawState,
    law_into,
    law_work,
)
from coavoid.model.cell import Cell
from coavoid.model.cell_kernels import chain_state_into, chain_work, max_block
from coavoid.model.planar_state_into import (
    N_SQ,
    N_WJ,
    planar_pack,
    planar_state_into,
    planar_views,
    planar_work_size,
)

__all__ = ["block_lu_into", "chain_closed_loop", "chain_loop_work"]

# The planar workspace (planar_state_into's, coavoid.model.planar_state_into.planar_views)
# with the closed loop's own rows after the State's: per joint h, G and the solve's
# right-hand side (wj), the LU (sq).
WJ_H, WJ_G, WJ_B = N_WJ, N_WJ + 1, N_WJ + 2
SQ_LU = N_SQ


def _pack(cell: Cell) -> tuple[np.ndarray, np.ndarray]:
    """The per-joint and per-arm cell tables of the fast kernel (:func:`planar_pack`)."""
    return planar_pack(cell.kernel_args())


@njit(cache=True)
def _workspace(law, n_internal):  # pragma: no cover - compiled
    """Return the fast kernel's workspace for the law ``law``.

    The cell rows, the law's :class:`~coavoid.control.cooperative.law.LawWork` and its
    fixed inputs (no disturbance, natural branch).
    """
    offsets = law.offsets
    n = offsets[-1]
    n_pairs = law.pair_arms.shape[0]
    m_max = max_block(offsets)
    rows = N_WJ + 3  # the State's rows, then h, G, b (wj) and the LU (sq)
    buf = np.zeros(planar_work_size(m_max, offsets.shape[0] - 1, n, rows))
    wj, pts, wa, eeJ, sq, dM = planar_views(buf, offsets, rows)
    lw = law_work(offsets, n_pairs, n_internal)
    # fixed inputs of the law (no disturbance, natural branch) and its state arrays
    # (d, branch, w_given, z), each array once: the fused core pays per array and call
    fixed = (np.zeros(n), np.full(n_pairs, BRANCH_NATURAL, dtype=np.int64), np.zeros(n_pairs),
             np.zeros(n_internal))
    ls = LawState(np.zeros(n), np.zeros(n), np.zeros((n, n)), np.zeros(n_pairs),
                  np.zeros((n_pairs, n)), np.zeros(n_pairs), np.zeros((n_pairs, n)))
    return (wj, ls, pts, wa, eeJ, np.zeros(dM.shape[0]), sq, dM, lw, fixed)


# Compiled without numba's reference counting (``_nrt=False``): the kernel allocates
# nothing and every array it touches is held by its caller, so the 45 or so increments and
# decrements of the arrays it binds (about 0.2 us of its 1.2 us on the paper example,
# measured) are pure cost.  An allocation added here fails to compile, loudly.
@njit(cache=True, _nrt=False)  # type: ignore[call-overload]  # (numba's option, untyped)
def _closed_loop(x, xd, law, jp, ap, wj, ls, pts, wa, eeJ, y, sq, dM, lw, fixed
                 ):  # pragma: no cover - compiled
    """Compute the closed loop's ``xdot`` at ``x = [q, qd, z]`` into ``xd``.

    Returns ``(V, Vdot)``.

    The State stays in the workspace (``wj``, ``wa``: rows ``WJ_*``, ``WA_*``; ``ls``: the
    law's ``LawState``), the law's outputs in ``lw`` (a ``LawWork``).  Each
    block below follows the reference function named in its comment, operation for
    operation; the law is the reference's own :func:`law_into`, inlined.
    """
    offsets = law.offsets
    n = offsets[-1]
    # === State (planar_state_into: cell_kernels.planar_cell_state without allocation) ====
    planar_state_into(x, x[n:], offsets, law.pair_arms, jp, ap, ls.M, wj[WJ_H], wj[WJ_G],
                      ls.phi, ls.grad, ls.phidot, ls.tangent, wj, pts, wa, eeJ, sq, dM)
    # === the law (law.law_into, the dot products as plain sums) ===========================
    # The law's inputs are copies (no array views).  law, ls, fixed and lw are last used
    # at the call (only the two outputs read after it are named): numba then pairs the
    # reference counts of their arrays with those of law_into's inlined parameters and
    # prunes them, instead of paying one increment and decrement per array and call.
    for j in range(n):
        ls.q[j] = x[j]
        ls.qd[j] = x[n + j]
    for j in range(fixed[3].shape[0]):
        fixed[3][j] = x[2 * n + j]
    u, zdot = lw.u, lw.zdot
    V, Vdot = law_into(law, ls, fixed[3], fixed[0], fixed[1], fixed[2], False, lw)
    for j in range(2 * n, x.shape[0]):
        xd[j] = zdot[j - 2 * n]
    for j in range(n):
        # plant: u* = u + G (exact compensation), M qdd = u* - h - G, as the reference
        wj[WJ_B, j] = u[j] + wj[WJ_G, j] - wj[WJ_H, j] - wj[WJ_G, j]
        xd[j] = x[n + j]
    # === simulate.block_solve (LU with partial pivoting per arm block) =====================
    block_lu_into(ls.M, wj[WJ_B], offsets, sq[SQ_LU], y, xd, n)
    return V, Vdot


@njit(cache=True)
def _closed_loop_once(x, law, jp, ap):  # pragma: no cover - compiled
    """Evaluate the fast closed loop once with fresh workspace, for tests.

    Returns ``(xdot, V, Vdot, the law's LawWork, its LawState)``.
    """
    n = law.offsets[-1]
    wj, ls, pts, wa, eeJ, y, sq, dM, lw, fixed = _workspace(law, x.shape[0] - 2 * n)
    xd = np.zeros(x.shape[0])
    V, Vdot = _closed_loop(x, xd, law, jp, ap, wj, ls, pts, wa, eeJ, y, sq, dM, lw,
                           fixed)
    return xd, V, Vdot, lw, ls


@njit(cache=True)
def chain_loop_work(law: Any, cargs: tuple, n_internal: int
                    ) -> tuple:  # pragma: no cover - compiled
    """Return the workspace of :func:`chain_closed_loop` (allocated once per run).

    Args:
        law: The compiled law (:class:`~coavoid.control.cooperative.law.LawParams`).
        cargs: The cell's ``_chain`` tuple.
        n_internal: The controller states.

    Returns:
        ``(ws, ls, lw, fixed, lus)``: the State's workspace
            (:func:`~coavoid.model.cell_kernels.chain_work`), the law's ``LawState`` on it,
            its ``LawWork``, its fixed inputs ``(d, branch, w_given, z)`` and the solve's
            scratch ``(lu (m, m), y (m,) in row 0 of a (2, m) pack)``.
    """
    offsets = law.offsets
    n = offsets[-1]
    n_pairs = law.pair_arms.shape[0]
    m_max = max_block(offsets)
    ws = chain_work(n, offsets, cargs[2], cargs[3], cargs[10])
    st, _fr, pr = ws
    if law.kind != KIND_COOPERATIVE_PAPER_RATE:  # that kind reads every narrow pair's row
        for k in range(n_pairs):  # rows where the law reads them: phi < R
            pr[8][k] = law.pair[PAIR_RMAX, k]
    ls = LawState(np.zeros(n), np.zeros(n), st[0], pr[0], pr[1], pr[2], pr[3])
    lw = law_work(offsets, n_pairs, n_internal)
    fixed = (np.zeros(n), np.full(n_pairs, BRANCH_NATURAL, dtype=np.int64), np.zeros(n_pairs),
             np.zeros(n_internal))
    lus = (np.zeros((m_max, m_max)), np.zeros((2, max(m_max, n))))
    return ws, ls, lw, fixed, lus


@njit(cache=True)
def block_lu_into(M: np.ndarray, b: np.ndarray, offsets: np.ndarray, lu: np.ndarray,
                  y: np.ndarray, out: np.ndarray, out0: int
                  ) -> None:  # pragma: no cover - compiled
    """Solve ``M x = b`` per arm block by LU with partial pivoting, into ``out[out0:]``.

    The plain-loop counterpart of :func:`~coavoid.sim.steps.block_solve` (LAPACK's
    ``gesv`` there): the same pivoting rule, another summation order.  Non-finite ``M`` or
    ``b`` gives NaN.

    Args:
        M: Block-diagonal matrix ``(N, N)``; only its arm blocks are read.
        b: Right-hand side ``(N,)``.
        offsets: Arm offsets ``(A + 1,)``.
        lu: Scratch ``(m, m)``, ``m`` the largest block.
        y: Scratch ``(m,)``.
        out: Written at ``out0:out0 + N``.
        out0: First index written.
    """
    n = offsets[-1]
    finite = True
    for i in range(n):
        if not np.isfinite(b[i]):
            finite = False
        for a in range(offsets.shape[0] - 1):
            if offsets[a] <= i < offsets[a + 1]:
                for j in range(offsets[a], offsets[a + 1]):
                    if not np.isfinite(M[i, j]):
                        finite = False
    if not finite:
        for i in range(n):
            out[out0 + i] = np.nan
        return
    for a in range(offsets.shape[0] - 1):
        s = offsets[a]
        m = offsets[a + 1] - s
        for i in range(m):
            y[i] = b[s + i]
            for j in range(m):
                lu[i, j] = M[s + i, s + j]
        for col in range(m):
            piv = col
            big = abs(lu[col, col])
            for i in range(col + 1, m):
                if abs(lu[i, col]) > big:
                    big = abs(lu[i, col])
                    piv = i
            if piv != col:
                for j in range(m):
                    tmp = lu[col, j]
                    lu[col, j] = lu[piv, j]
                    lu[piv, j] = tmp
                tmp = y[col]
                y[col] = y[piv]
                y[piv] = tmp
            for i in range(col + 1, m):
                f = lu[i, col] / lu[col, col]
                for j in range(col + 1, m):
                    lu[i, j] -= f * lu[col, j]
                y[i] -= f * y[col]
        for i in range(m - 1, -1, -1):
            acc = y[i]
            for j in range(i + 1, m):
                acc -= lu[i, j] * out[out0 + s + j]
            out[out0 + s + i] = acc / lu[i, i]


@njit(cache=True)
def chain_closed_loop(x: np.ndarray, xd: np.ndarray, law: Any, cargs: tuple, cull: np.ndarray,
                      ws: tuple, ls: Any, lw: Any, fixed: tuple, lus: tuple
                      ) -> tuple[float, float]:  # pragma: no cover - compiled
    """Compute the closed loop's ``xdot`` at ``x = [q, qd, z]`` into ``xd``.

    The State stays in ``ws`` and ``ls``, the law's outputs in ``lw`` (the workspace of
    :func:`chain_loop_work`).

    Args:
        x: The ODE state ``(2 N + n_internal,)``.
        xd: Its rate, written.
        law: The compiled law.
        cargs: The cell's ``_chain`` tuple.
        cull: Broad-phase threshold per pair ``(P,)`` [m].
        ws: The State's workspace.
        ls: The law's ``LawState`` on it.
        lw: The law's ``LawWork``.
        fixed: The law's fixed inputs ``(d, branch, w_given, z)``.
        lus: The solve's scratch.

    Returns:
        ``(V, Vdot)``: the certificate [J] and its rate [W].
    """
    n = law.offsets[-1]
    for j in range(n):
        ls.q[j] = x[j]
        ls.qd[j] = x[n + j]
    for j in range(fixed[3].shape[0]):
        fixed[3][j] = x[2 * n + j]
    chain_state_into(ls.q, ls.qd, cargs[0], cargs[1], cargs[2], cargs[3], cargs[4], cargs[5],
                     cargs[6], cargs[7], cargs[8], cargs[9], cargs[10], cull, ws)
    V, Vdot = law_into(law, ls, fixed[3], fixed[0], fixed[1], fixed[2], False, lw)
    st = ws[0]
    h, G = st[1], st[2]
    b = lus[1][1]
    for j in range(n):  # plant: u* = u + G (exact compensation), M qdd = u* - h - G
        b[j] = lw.u[j] + G[j] - h[j] - G[j]
        xd[j] = x[n + j]
    for j in range(2 * n, x.shape[0]):
        xd[j] = lw.zdot[j - 2 * n]
    block_lu_into(ls.M, b, law.offsets, lus[0], lus[1][0], xd, n)
    return V, Vdot
