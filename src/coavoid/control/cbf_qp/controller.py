"""A control-barrier-function safety filter at torque level (``controller.kind = "cbf-qp"``).

The optimisation-based baseline of paper claim 5 (the paper's claims are in
``docs/reproduction/report.md``; the measurements of this baseline in
``docs/baselines.md``).

:class:`CbfQpController` tracks the goal with the closed-form law's nominal torque and
corrects it, where a pair is inside its detection radius, by the least change that keeps
an exponential control barrier function of relative degree two non-negative: a small
quadratic program per step.  The mathematics (plant, nominal torque, barrier rows, their
curvature terms, safety, the QP and the certificate) is in
:mod:`coavoid.control.cbf_qp.filter`; the three QP solvers in
:mod:`coavoid.control.cbf_qp.solvers`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from coavoid.control import options
from coavoid.control.base import ControlOutput, NoInternalStates, check_fits
from coavoid.control.cbf_qp.curvature import chain_curvature
from coavoid.control.cbf_qp.direct import (
    CURV_CHAIN,
    CURV_GIVEN,
    CURV_PLANAR,
    filter_packed,
    pack_filter,
)
from coavoid.control.cbf_qp.filter import FD_STEP, QpProblem, filter_problem, planar_tip_curvature
from coavoid.control.cbf_qp.solvers import DaqpSolver, QpResult, make_solver
from coavoid.control.cooperative.controller import READINGS
from coavoid.control.gains import ArmGains, check_gains, checked_number, joint_damping
from coavoid.control.loop import StepLoop
from coavoid.errors import InputError
from coavoid.model.cell import Cell, State

KIND = options.CBF_QP_KIND
QP_SOLVERS = options.QP_SOLVERS
DEFAULT_QP_SOLVER = options.QP_SOLVER
DEFAULT_ALPHA1 = options.CBF_ALPHA1
DEFAULT_ALPHA2 = options.CBF_ALPHA2
WEIGHTS = options.CBF_WEIGHTS
CURVATURES = options.CBF_CURVATURES


def _frozen(a: np.ndarray) -> np.ndarray:
    a.flags.writeable = False
    return a


@dataclass(eq=False)
class CbfQpController(NoInternalStates, StepLoop):
    """The CBF-QP safety filter (see :mod:`coavoid.control.cbf_qp.filter`) for ``cell``.

    The controller has no states of its own (``n_internal = 0``) and no detours; it keeps
    its QP solver's workspace between calls (warm start) and counts its calls in
    ``stats``.

    Attributes:
        cell: The cell the filter controls.
        q_goal: Stacked goal joint angles ``(N,)`` [rad].
        gains: One :class:`~coavoid.control.gains.ArmGains` per arm: the nominal
            controller (``k_p``, ``mu_o``, ``k_v`` / ``k_v_joints``; the avoidance,
            robust and perturbation gains are not used).
        alpha1: The CBF's first class-K gain [1/s], finite and > 0.
        alpha2: The CBF's second class-K gain [1/s], finite and > 0.
        qp_solver: The QP solver, one of :data:`QP_SOLVERS`.
        torque_limit: A bound on ``|u_j|`` [N m], scalar or one per stacked joint
            (``inf``: none; the plant adds the gravity compensation G on top), > 0.
        margin: A clearance added to every pair's ``r`` in the barrier [m]
            (``h_k = phi_k - r_k - margin``; 0: the barrier is the collision set itself),
            ``>= 0`` and below every pair's ``R - r``.
        kp_reading: The reading of ``k_p``, ``"eq11"`` or ``"section5"`` (see
            ``docs/math.md``, The law).
        weight: The QP's metric, one of :data:`WEIGHTS`.
        curvature: How ``gdot qd`` is computed, one of :data:`CURVATURES` (``"auto"``:
            exact where it exists, see :mod:`coavoid.control.cbf_qp.filter`).
        fd_step: Joint-space length of the central difference [rad], finite and > 0.
        goal_tol: Goal tolerance of its runs [rad], finite and > 0 (``converged``,
            ``stalled``: :mod:`coavoid.sim.liveness`).
        kind: ``"cbf-qp"`` (not an argument).
        detour_step: 0: the filter has no detours (not an argument).
        stats: Counts of ``calls``, ``solves``, ``skipped``, ``failed``, ``iterations``
            and ``psi1_negative`` (calls with a row entering too fast).
        backend: The QP solver's adapter
            (:func:`~coavoid.control.cbf_qp.solvers.make_solver`), set on construction.

    Raises:
        InputError: On construction, if an option is not one of its valid values, a gain
            or ``fd_step`` is not finite and > 0, ``margin`` is out of range, ``gains``
            has not one entry per arm or a pair value of the cell is out of range
            (:func:`~coavoid.control.gains.check_gains`), ``q_goal`` or ``torque_limit``
            has the wrong shape, ``q_goal`` is not finite, a torque limit is not > 0, or
            ``curvature = "analytic"`` is asked for a cell without an exact curvature term
            (arms that are not all compiled chains, or convex-mesh pairs).
    """

    cell: Cell
    q_goal: np.ndarray
    gains: tuple[ArmGains, ...]
    alpha1: float = DEFAULT_ALPHA1
    alpha2: float = DEFAULT_ALPHA2
    qp_solver: str = DEFAULT_QP_SOLVER
    torque_limit: float | np.ndarray = options.TORQUE_LIMIT
    margin: float = options.CBF_MARGIN
    kp_reading: str = options.KP_READING
    weight: str = options.CBF_WEIGHT
    curvature: str = options.CBF_CURVATURE
    fd_step: float = FD_STEP
    goal_tol: float = options.GOAL_TOL
    kind: str = field(default=KIND, init=False)
    detour_step: float = field(default=0.0, init=False)
    stats: dict[str, int] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        c = self.cell
        self.gains = check_gains(self.gains, c)
        if self.qp_solver not in QP_SOLVERS:
            raise InputError(f"unknown qp_solver {self.qp_solver!r}; valid: "
                             f"{', '.join(QP_SOLVERS)}")
        if self.weight not in WEIGHTS:
            raise InputError(f"unknown weight {self.weight!r}; valid: {', '.join(WEIGHTS)}")
        if self.curvature not in CURVATURES:
            raise InputError(f"unknown curvature {self.curvature!r}; valid: "
                             f"{', '.join(CURVATURES)}")
        if self.kp_reading not in READINGS:
            raise InputError(f"unknown kp_reading {self.kp_reading!r}; valid: eq11, section5")
        for name in ("alpha1", "alpha2", "fd_step"):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and v > 0):
                raise InputError(f"{name} must be finite and > 0, got {v!r}")
            setattr(self, name, v)
        self.goal_tol = checked_number("goal_tol", self.goal_tol, options.POSITIVE)
        self.margin = float(self.margin)
        gap = float(np.min(c.R - c.r)) if c.n_pairs else math.inf
        if not (math.isfinite(self.margin) and 0.0 <= self.margin < gap):
            raise InputError(f"margin must be >= 0 and below every pair's R - r ({gap:g} m), "
                             f"got {self.margin!r}")
        self._r0 = c.r + self.margin
        self.q_goal = np.ascontiguousarray(self.q_goal, dtype=float)
        if self.q_goal.shape != (c.n_dof,) or not np.all(np.isfinite(self.q_goal)):
            raise InputError(f"q_goal: expected {c.n_dof} finite values")
        try:
            tau = np.array(np.broadcast_to(np.asarray(self.torque_limit, dtype=float),
                                           (c.n_dof,)))
        except ValueError:
            raise InputError(f"torque_limit: expected a scalar or {c.n_dof} values, got "
                             f"shape {np.shape(self.torque_limit)}") from None
        if np.any(np.isnan(tau)) or np.any(tau <= 0):
            raise InputError("torque_limit must be > 0 (inf: none), scalar or one per joint")
        self._tau = tau
        self._box = bool(np.any(np.isfinite(tau)))
        # exact curvature terms: planar end-effector pairs (in filter_problem) or capsule
        # pairs on compiled chains without convex meshes (coavoid.control.cbf_qp.curvature)
        chain = getattr(c, "_chain", None)
        chain_ok = chain is not None and not getattr(c, "_mesh_k", np.zeros(0)).size
        if self.curvature == "analytic" and not (c.fast or chain_ok):
            raise InputError("curvature 'analytic' needs arms that are all compiled chains "
                             "(planar, or revolute URDF chains) and no convex-mesh pairs; "
                             "use 'central'")
        exact = self.curvature in ("auto", "analytic")
        self._analytic = c.fast and exact
        self._chain_exact = chain_ok and exact and not c.fast
        self._curv_mode = (CURV_PLANAR if self._analytic else
                           CURV_CHAIN if self._chain_exact else CURV_GIVEN)
        if chain is not None:
            (_, kinds, prim0, _, planar, serial, bodies, a_loc, b_loc, _, pair_prims) = chain
            self._geo = (kinds, prim0, serial[0], serial[1], serial[2], bodies, a_loc, b_loc,
                         pair_prims)
            self._chain_lengths, self._chain_bases = planar[0], planar[4]
        else:  # unused placeholders of the compiled kernels' chain arguments
            self._geo = (np.zeros(c.n_arms, dtype=np.int64), np.zeros(c.n_arms + 1, dtype=np.int64),
                         np.zeros((c.n_dof, 4, 4)), np.zeros((c.n_dof, 3)),
                         np.zeros((c.n_arms, 4, 4)), np.zeros(0, dtype=np.int64),
                         np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 2), dtype=np.int64))
            self._chain_lengths, self._chain_bases = np.zeros(c.n_dof), np.zeros((c.n_arms, 3))
        self._k_v = joint_damping(self.gains, c.arms)
        self._k_p = np.array([g.k_p for g in self.gains], dtype=float)
        self._mu_o = np.array([g.mu_o for g in self.gains], dtype=float)
        self._reading = READINGS[self.kp_reading]
        self._eye = np.eye(c.n_dof)
        if self._analytic:
            _, lengths, _, _, _, bases, _, _ = c.kernel_args()
        else:  # unused placeholders of the compiled kernel's planar arguments
            lengths, bases = np.zeros(c.n_dof), np.zeros((c.n_arms, 3))
        self._planar = (c.offsets, lengths, bases, c.pair_arms)
        self._args = (c.offsets, self._k_p, self._mu_o, self._k_v, self._reading)
        self._no_rows = np.zeros(0)
        # shared zero outputs, read-only so that no caller can change them for the next call
        self._zeros_n, self._zeros_p, self._zeros_a, self._zeros_z = (
            _frozen(np.zeros(m)) for m in (c.n_dof, c.n_pairs, c.n_arms, 0))
        self.backend = make_solver(self.qp_solver, n=c.n_dof, n_pairs=c.n_pairs, box=self._box,
                                   cell=c, weight=self.weight)
        # DAQP on its fastest path: the problem assembled by one compiled call into DAQP's
        # own arrays, DAQP's C entry called on them (coavoid.control.cbf_qp.direct)
        self._direct = None
        if isinstance(self.backend, DaqpSolver) and self.backend.direct.ok:
            self._direct = self.backend.direct
            lengths, bases = ((self._chain_lengths, self._chain_bases)
                              if self._curv_mode == CURV_CHAIN else self._planar[1:3])
            g = self._geo
            self._packed = pack_filter(
                (c.offsets, c.pair_arms, g[0], g[1], g[5], g[8]),
                (self.q_goal, self._r0, self._tau, self._k_p, self._mu_o, self._k_v,
                 self.alpha1, self.alpha2, c.R, lengths, bases, g[2], g[3], g[4], g[6], g[7]),
                (self._reading, self._curv_mode, int(self.weight == "identity"),
                 self._direct.address))
        self.stats = {"calls": 0, "solves": 0, "skipped": 0, "failed": 0, "iterations": 0,
                      "psi1_negative": 0}

    # --- the filter --------------------------------------------------------------------
    def curvature_terms(self, state: State, rows: np.ndarray) -> np.ndarray:
        """Return the curvature terms ``gdot_k qd`` of the pairs ``rows`` at ``state``.

        Analytic for planar end-effector pairs, else the central difference of
        ``phidot`` along ``qd`` (see :mod:`coavoid.control.cbf_qp.filter`); 0 at rest.

        Args:
            state: The cell's state.
            rows: Indices of the pairs, ``(m,)``.

        Returns:
            ``gdot_k qd = qd^T (d^2 phi_k/dq^2) qd`` per row, ``(m,)`` [m/s^2].
        """
        if rows.shape[0] == 0:
            return np.zeros(0)
        if self._analytic:
            offsets, lengths, bases, pair_arms = self._planar
            return planar_tip_curvature(state.q, state.qd, offsets, lengths, bases, pair_arms,
                                        rows)
        if self._chain_exact:
            g = self._geo
            return chain_curvature(state.q, state.qd, self.cell.offsets, g[0], g[1],
                                   self._chain_lengths, self._chain_bases, g[2], g[3], g[4],
                                   g[5], g[6], g[7], g[8], rows)
        qd = state.qd
        speed = float(np.sqrt(qd @ qd))
        if speed == 0.0:
            return np.zeros(rows.shape[0])  # qd^T H qd = 0
        e = self.fd_step / speed
        _, up = self.cell.pair_rates(state.q + e * qd, qd, rows)
        _, down = self.cell.pair_rates(state.q - e * qd, qd, rows)
        return (up - down) / (2.0 * e)

    def problem(self, state: State, d: np.ndarray | None = None) -> QpProblem:
        """Return the QP of the filter at ``state`` (rows, bounds, nominal torque, V).

        Args:
            state: The cell's state.
            d: A known disturbance ``(N,)`` [N m] (``None``: 0), in the rows and the
                certificate.

        Returns:
            The problem; its rows are the pairs with ``phi < R``.
        """
        c = self.cell
        rows = np.nonzero(state.phi < c.R)[0]
        curv = self._no_rows if self._analytic else self.curvature_terms(state, rows)
        (u_o, u_nom, V, Vdot, Minv, A, cb, psi1, psi2, lo, hi, slack, finite, negative,
         h) = filter_problem(
            state.q, state.qd, self.q_goal, state.M, state.h if d is None else state.h - d,
            state.grad, state.phi, state.phidot, self._r0, rows, curv, self._analytic, self._tau,
            *self._args, self.alpha1, self.alpha2, *self._planar[1:3], c.pair_arms)
        H = self._eye if self.weight == "identity" else Minv
        if not self._box:
            lo = hi = None
        return QpProblem(H, A, cb, lo, hi, rows, u_o, u_nom, psi1, psi2, V, Vdot, slack,
                         finite, negative, h)

    def solve(self, p: QpProblem) -> QpResult:
        """Solve ``p`` with the backend; solver errors become a failed result.

        Args:
            p: The filter problem.

        Returns:
            The backend's result; on a ``ValueError``, ``RuntimeError``,
                ``ArithmeticError`` or ``TypeError`` a failed result with status
                ``"error: <type>: <message>"``.
        """
        try:
            return self.backend.solve(p)
        except (ValueError, RuntimeError, ArithmeticError, TypeError) as exc:
            return QpResult(None, False, f"error: {type(exc).__name__}: {exc}", 0)

    def __call__(
        self, state: State, z: np.ndarray | None = None, *, branch: np.ndarray | None = None,
        d: np.ndarray | None = None, w_given: np.ndarray | None = None,
    ) -> ControlOutput:
        """Filter the nominal torque at ``state``.

        When every row is slack at ``u_nom`` no solver is called and ``u = u_nom``; when
        the solver fails ``u = u_nom`` and ``feasible`` is False.  A non-finite state
        gives ``u = nan`` (the simulator reports ``diverged``); a finite state whose
        problem data are not (a huge ``q`` whose ``V`` or rows overflow) gives
        ``u = nan`` with ``feasible`` False: no torque was found.

        Args:
            state: The cell's state.
            z: Internal states: the filter has none, ``None`` or ``(0,)``.
            branch: Ignored.
            d: A known disturbance ``(N,)`` [N m], in the rows and the certificate.
            w_given: Ignored.

        Returns:
            The torque ``u = u_nom + delta`` [N m] with ``u_a = delta``, ``Va`` the
                barriers ``h_k`` [m], ``dVa`` their rates ``phidot`` [m/s], ``V`` and ``Vdot``
                the certificate and ``info`` the solver's status.

        Raises:
            InputError: If ``state`` or ``z`` do not fit the controller's cell.
        """
        c = self.cell
        check_fits(c, 0, state, z)
        st = self.stats
        st["calls"] += 1
        if self._direct is not None:
            return self._call_direct(state, d)
        p = self.problem(state, d)
        n_rows = p.rows.shape[0]
        neg = p.psi1_negative
        feasible = True
        Vdot = p.Vdot
        u_a = self._zeros_n
        if not p.finite:
            u = np.full(c.n_dof, np.nan)
            if np.all(np.isfinite(state.q)) and np.all(np.isfinite(state.qd)):
                # finite state, overflowing data: no torque found, and say so
                feasible = False
                info = (f"{self.qp_solver}: not solved, the problem data are not finite at "
                        f"this finite state (V = {p.V:g})")
            else:
                info = "non-finite state"  # the simulator reports "diverged"
        elif p.slack:
            u = p.u_nom
            st["skipped"] += 1
            info = f"{self.qp_solver}: skipped, {n_rows} rows slack"
        else:
            res = self.solve(p)
            st["solves"] += 1
            st["iterations"] += res.iterations
            info = f"{self.qp_solver}: {res.status}, {res.iterations} iterations, {n_rows} rows"
            if res.ok and res.delta is not None:
                u_a = res.delta
                u = p.u_nom + u_a
                Vdot += float(state.qd @ u_a)
            else:
                st["failed"] += 1
                feasible = False
                u = p.u_nom
        if neg:
            st["psi1_negative"] += 1
            info += f", {neg} rows with psi1 < 0"
        if d is not None:
            Vdot += float(state.qd @ d)
        return ControlOutput(
            u=u, u_o=p.u_o, u_a=u_a, u_d=self._zeros_n, u_eps=self._zeros_n, W=self._zeros_p,
            Va=p.h, dVa=state.phidot, V=p.V, Vdot=Vdot, zdot=self._zeros_z,
            eps_amp=self._zeros_a, feasible=feasible, info=info)

    def _call_direct(self, state: State, d: np.ndarray | None) -> ControlOutput:
        """:meth:`__call__` with DAQP on its direct path (:mod:`.direct`); same results."""
        c = self.cell
        st = self.stats
        dx = self._direct
        assert dx is not None
        n = c.n_dof
        curv = self._no_rows
        if self._curv_mode == CURV_GIVEN:
            curv = self.curvature_terms(state, np.nonzero(state.phi < c.R)[0])
        pi, pf = self._packed
        V, Vdot, n_rows, slack, finite, neg, flag, iters = filter_packed(
            state.q, state.qd, state.M, state.h if d is None else state.h - d, state.grad,
            state.phi, state.phidot, curv, pi, pf, dx.wf, dx.wi)
        out = dx.out.copy()  # u_o, u_nom, h, then u and delta when solved
        p = c.n_pairs
        u_o, u_nom, h = out[:n], out[n:2 * n], out[2 * n:2 * n + p]
        feasible = True
        u_a = self._zeros_n
        if not finite:
            u = np.full(n, np.nan)
            if np.all(np.isfinite(state.q)) and np.all(np.isfinite(state.qd)):
                feasible = False
                info = (f"{self.qp_solver}: not solved, the problem data are not finite at "
                        f"this finite state (V = {V:g})")
            else:
                info = "non-finite state"
        elif slack:
            u = u_nom
            st["skipped"] += 1
            info = f"{self.qp_solver}: skipped, {n_rows} rows slack"
        else:  # solved in the kernel (Vdot includes qd^T delta when optimal)
            st["solves"] += 1
            st["iterations"] += iters
            info = (f"{self.qp_solver}: {DaqpSolver.status(flag)}, {iters} iterations, "
                    f"{n_rows} rows")
            if flag == 1:
                u, u_a = out[2 * n + p:3 * n + p], out[3 * n + p:]
            else:
                st["failed"] += 1
                feasible = False
                u = u_nom
        if neg:
            st["psi1_negative"] += 1
            info += f", {neg} rows with psi1 < 0"
        if d is not None:
            Vdot += float(state.qd @ d)
        return ControlOutput(
            u=u, u_o=u_o, u_a=u_a, u_d=self._zeros_n, u_eps=self._zeros_n, W=self._zeros_p,
            Va=h, dVa=state.phidot, V=V, Vdot=Vdot, zdot=self._zeros_z,
            eps_amp=self._zeros_a, feasible=feasible, info=info)
