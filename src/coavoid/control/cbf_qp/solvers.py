"""The quadratic-program solvers of the CBF-QP filter (``qp_solver``).

Adapters that take a :class:`~coavoid.control.cbf_qp.filter.QpProblem` and return a
:class:`QpResult`.  Each solver package is imported when its adapter is built, not with
this module.

All are given the same problem: ``"daqp"`` (dual active set, :mod:`daqp`, given only the
rows of the pairs inside R), ``"proxqp"`` (proxsuite's dense
ProxQP, built once with one row per pair and inactive rows relaxed to ``-inf``, so the
structure is fixed; ``update`` and warm start from the previous solution between steps)
and ``"osqp"`` (sparse ADMM with polishing, one row per pair on a fixed sparsity pattern:
the columns of the pair's two arms; matrices and bounds updated in place, warm started).
The default, DAQP, is the fastest of the three as measured by ``benchmarks/bench_qp.py``
(``benchmarks/results/qp.json``, ``docs/baselines.md``).  The controller calls DAQP on its
fastest path, :mod:`coavoid.control.cbf_qp.direct` (the problem assembled by one compiled
call into DAQP's own arrays, DAQP's C entry called from that kernel); :class:`DaqpSolver`
serves :meth:`~coavoid.control.cbf_qp.controller.CbfQpController.solve` and the fallback.
Medians of one filter step with the State given, at engaged states on a loaded 2-core
machine (paper example: 1 row; two Pandas with capsules: 30 rows, 8 active): DAQP 34 /
75 us, ProxQP 165 / 267 us, OSQP 249 / 459 us, against 13 / 16 us for the closed-form law
on the same states (ratios 2.6 and 4.8; 1.7 and 1.8 including the State).
A failed or infeasible solve gives
``feasible = False`` (the simulator then ends the run with status ``infeasible``) and the
solver's status in ``info``; the controller never raises on one
(:meth:`~coavoid.control.cbf_qp.controller.CbfQpController.solve`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from coavoid.control.cbf_qp.filter import QpProblem
from coavoid.errors import InputError
from coavoid.model.cell import Cell

__all__ = ["SOLVERS", "DaqpSolver", "OsqpSolver", "ProxQpSolver", "QpResult", "QpSolver",
           "make_solver"]


@dataclass(frozen=True, slots=True)
class QpResult:
    """A solve's answer.

    Attributes:
        delta: The correction ``delta = u - u_nom`` ``(N,)`` [N m], ``None`` unless
            ``ok``.
        ok: Whether the solver reports it optimal.
        status: The solver's status in words (e.g. ``"optimal"``, ``"infeasible"``).
        iterations: The solver's iteration count.
    """

    delta: np.ndarray | None
    ok: bool
    status: str
    iterations: int


class QpSolver(Protocol):
    """What the filter needs of a solver: its ``name`` and ``solve``."""

    name: str

    def solve(self, p: QpProblem) -> QpResult:
        """Return the correction of problem ``p``; solver errors may raise.

        Args:
            p: The filter problem.

        Returns:
            The result: ``delta``, whether it is optimal, the status and iterations.
        """
        ...


class DaqpSolver:
    """DAQP (dual active set), given only the rows of the pairs inside R.

    Solved from a cold start each step (its active set is empty at the start of each
    solve).

    Args:
        n: Number of stacked joints ``N``.
        **_: The other keywords of :func:`make_solver`, unused.
    """

    name = "daqp"

    def __init__(self, n: int, **_: Any) -> None:
        import daqp

        from coavoid.control.cbf_qp.direct import DaqpDirect

        self._daqp = daqp
        self._f = np.zeros(n)
        #: DAQP's C entry on preallocated arrays, for the controller's compiled path
        self.direct = DaqpDirect(n, int(_.get("n_pairs", 0)))

    _FLAGS = {1: "optimal", 2: "soft optimal", -1: "infeasible", -2: "cycling",
              -3: "unbounded", -4: "iteration limit", -5: "nonconvex",
              -6: "overdetermined initial active set", -7: "time limit", -8: "unsupported"}

    @classmethod
    def status(cls, flag: int) -> str:
        """Return DAQP's exit flag ``flag`` in words.

        Args:
            flag: The exit flag.

        Returns:
            E.g. ``"optimal"``, ``"infeasible"``; ``"exitflag <flag>"`` if unknown.
        """
        return cls._FLAGS.get(flag, f"exitflag {flag}")

    def solve(self, p: QpProblem) -> QpResult:
        """Solve ``p`` from a cold start (the rows of ``p`` only).

        Args:
            p: The filter problem.

        Returns:
            The result: ``delta`` (``None`` unless optimal), the solver's status in
                words and its iteration count.
        """
        m = p.c.shape[0]
        up = np.full(m, np.inf)
        if p.lo is not None and p.hi is not None:
            bu = np.concatenate((p.hi, up))
            bl = np.concatenate((p.lo, p.c))
        else:
            bu, bl = up, p.c
        x, _f, flag, info = self._daqp.solve(p.H, self._f, p.A, bu, bl)
        flag = int(flag)
        ok = flag == 1
        return QpResult(np.asarray(x, dtype=float) if ok else None, ok,
                        self._FLAGS.get(flag, f"exitflag {flag}"), int(info["iterations"]))


class ProxQpSolver:
    """ProxQP (dense), built once, with one row per pair.

    Rows of pairs outside R are relaxed to ``-inf``; ``update`` plus a warm start from the
    previous result between steps.  Tolerances 1e-9 (absolute, and on the duality gap),
    at most 1000 iterations.

    Args:
        n: Number of stacked joints ``N``.
        n_pairs: Number of pairs ``P`` of the cell.
        box: Whether the problems have torque limits.
        weight: The filter's ``weight`` (``"identity"``: ``H`` never changes).
        **_: The other keywords of :func:`make_solver`, unused.
    """

    name = "proxqp"

    def __init__(self, n: int, n_pairs: int, box: bool, weight: str, **_: Any) -> None:
        from proxsuite import proxqp

        self._proxqp = proxqp
        self._box = box
        self._weighted = weight != "identity"
        self._qp = proxqp.dense.QP(n, 0, max(n_pairs, 1), box)
        st = self._qp.settings
        st.eps_abs = 1e-9
        st.eps_rel = 0.0
        st.max_iter = 1000
        st.verbose = False
        # a warm start from the previous solution can satisfy the primal and dual residual
        # tests at iteration 0 while no longer optimal (a bound moved away from an active
        # box constraint whose multiplier is kept): test the duality gap as well
        st.check_duality_gap = True
        st.eps_duality_gap_abs = 1e-9
        st.eps_duality_gap_rel = 1e-9
        self._C = np.zeros((max(n_pairs, 1), n))
        self._l = np.full(max(n_pairs, 1), -np.inf)
        self._u = np.full(max(n_pairs, 1), np.inf)
        self._g = np.zeros(n)
        self._ready = False

    def solve(self, p: QpProblem) -> QpResult:
        """Solve ``p``, warm started from the previous result.

        Args:
            p: The filter problem.

        Returns:
            The result: ``delta`` (``None`` unless optimal), the solver's status in
                words and its iteration count.
        """
        C, lo_rows = self._C, self._l
        C[:] = 0.0
        lo_rows[:] = -np.inf
        C[p.rows] = p.A
        lo_rows[p.rows] = p.c
        qp = self._qp
        box = (p.lo, p.hi) if self._box else ()
        first = not self._ready
        if first:
            qp.init(p.H, self._g, None, None, C, lo_rows, self._u, *box)
            self._ready = True
        else:
            qp.update(H=p.H if self._weighted else None, C=C, l=lo_rows,
                      **({"l_box": p.lo, "u_box": p.hi} if box else {}))
        qp.solve()
        if first:  # warm starts need a previous result (before one exists ProxQP crashes)
            qp.settings.initial_guess = self._proxqp.InitialGuess.WARM_START_WITH_PREVIOUS_RESULT
        info = qp.results.info
        ok = info.status == self._proxqp.PROXQP_SOLVED
        status = str(info.status).rsplit(".", 1)[-1].removeprefix("PROXQP_").lower()
        return QpResult(np.array(qp.results.x) if ok else None, ok, status, int(info.iter))


class OsqpSolver:
    """OSQP (sparse ADMM with polishing) on a fixed sparsity pattern.

    One row per pair over the columns of its two arms, then the identity rows of the
    torque limits; values and bounds updated in place, warm started from the previous
    solution (settings: :attr:`SETTINGS`).

    Args:
        n: Number of stacked joints ``N``.
        n_pairs: Number of pairs ``P`` of the cell.
        box: Whether the problems have torque limits.
        cell: The cell (its pairs' arms give the pattern).
        weight: The filter's ``weight`` (``"identity"``: ``H`` never changes; else
            ``H = M^-1`` on the arms' diagonal blocks).
        **_: The other keywords of :func:`make_solver`, unused.
    """

    name = "osqp"

    def __init__(self, n: int, n_pairs: int, box: bool, cell: Cell, weight: str,
                 **_: Any) -> None:
        import osqp
        from scipy import sparse

        self._osqp = osqp
        pattern = np.zeros((n_pairs, n), dtype=bool)
        for k, (i, j) in enumerate(cell.pair_arms):
            pattern[k, cell.slices[int(i)]] = True
            pattern[k, cell.slices[int(j)]] = True
        full = np.vstack((pattern, np.eye(n, dtype=bool))) if box else pattern
        A = sparse.csc_matrix(full.astype(float))
        A.sort_indices()
        cols = np.repeat(np.arange(n), np.diff(A.indptr))
        self._ri, self._ci = A.indices.copy(), cols
        self._dense = np.zeros(full.shape)
        if box:
            self._dense[n_pairs:] = np.eye(n)
        self._n_pairs = n_pairs
        self._n = n
        self._box = box
        self._weighted = weight != "identity"
        blocks = np.zeros((n, n), dtype=bool)
        for sl in cell.slices:
            blocks[sl, sl] = True
        Pm = sparse.csc_matrix(np.triu(blocks if self._weighted else np.eye(n, dtype=bool))
                               .astype(float))
        Pm.sort_indices()
        self._pi = Pm.indices.copy()
        self._pj = np.repeat(np.arange(n), np.diff(Pm.indptr))
        m = full.shape[0]
        self._l = np.full(m, -np.inf)
        self._u = np.full(m, np.inf)
        self._A, self._P = A, Pm
        self._prob: Any = None  # set up at the first solve, with that problem's values

    SETTINGS: dict[str, Any] = {"verbose": False, "eps_abs": 1e-9, "eps_rel": 1e-9,
                                "polishing": True, "warm_starting": True, "max_iter": 20000}

    def solve(self, p: QpProblem) -> QpResult:
        """Solve ``p``, set up at the first call and updated in place after it.

        Args:
            p: The filter problem.

        Returns:
            The result: ``delta`` (``None`` unless optimal), the solver's status in
                words and its iteration count.
        """
        P = self._n_pairs
        dense, lo_all = self._dense, self._l
        dense[:P] = 0.0
        lo_all[:P] = -np.inf
        dense[p.rows] = p.A
        lo_all[p.rows] = p.c
        up_all = self._u
        if self._box and p.lo is not None and p.hi is not None:
            lo_all[P:] = p.lo
            up_all[P:] = p.hi
        Ax = dense[self._ri, self._ci]
        Px = p.H[self._pi, self._pj]
        if self._prob is None:
            self._A.data[:] = Ax
            self._P.data[:] = Px
            self._prob = self._osqp.OSQP()
            self._prob.setup(self._P, np.zeros(self._n), self._A, lo_all, up_all,
                             **self.SETTINGS)
        else:
            kw: dict[str, Any] = {"Ax": Ax, "l": lo_all, "u": up_all}
            if self._weighted:
                kw["Px"] = Px
            self._prob.update(**kw)
        res = self._prob.solve(raise_error=False)
        info = res.info
        ok = info.status_val == self._osqp.SolverStatus.OSQP_SOLVED
        return QpResult(np.array(res.x) if ok else None, ok, str(info.status), int(info.iter))


SOLVERS: dict[str, Callable[..., QpSolver]] = {
    s.name: s for s in (DaqpSolver, ProxQpSolver, OsqpSolver)}
"""The adapters by solver name; each is built with the keywords of :func:`make_solver`."""


def make_solver(name: str, *, n: int, n_pairs: int, box: bool, cell: Cell,
                weight: str) -> QpSolver:
    """Return the adapter of solver ``name`` for the problems of a filter on ``cell``.

    Args:
        name: The solver, one of :data:`SOLVERS` (``"daqp"``, ``"proxqp"``, ``"osqp"``).
        n: Number of stacked joints ``N``.
        n_pairs: Number of pairs ``P`` of the cell.
        box: Whether the problems have torque limits.
        cell: The cell.
        weight: The filter's ``weight``, which sets ``H``.

    Returns:
        The adapter (its solver package imported now).

    Raises:
        InputError: If ``name`` is not a known solver.
    """
    if name not in SOLVERS:
        raise InputError(f"unknown qp_solver {name!r}; valid: {', '.join(SOLVERS)}")
    return SOLVERS[name](n=n, n_pairs=n_pairs, box=box, cell=cell, weight=weight)
