"""A receding-horizon (model predictive) baseline for planar end-effector cells.

Every control period ``T`` the controller solves, from the measured state ``x_0 = (q, qd)``
of all arms, the nonlinear program (multiple shooting, ``H`` intervals)::

    min  sum_{k=0}^{H-1} T [P(q_{k+1}) + 1/2 qd_{k+1}^T M(q_{k+1}) qd_{k+1} + w_u |u_k|^2]
         + P(q_H) + 1/2 qd_H^T M(q_H) qd_H
    s.t. x_{k+1} = F_T(x_k, u_k)                     k = 0 .. H-1
         |p_i(q_{k+1}) - p_j(q_{k+1})|^2 >= (r_p + m)^2   every pair p = (i, j), k = 0 .. H-1
         -u_max <= u_k <= u_max

and applies the first input ``u_0`` until the next control instant (zero-order hold,
:func:`coavoid.sim.simulate.simulate` with ``control_period = T``).

* ``F_T`` integrates the exact planar dynamics of every arm with gravity compensated,
  ``M(q) qdd + C(q, qd) qd = u`` (:mod:`coavoid.model.arms.planar_symbolic`, equal to the
  compiled model to round-off), over one period with ``substeps`` classical RK4 steps and
  ``u`` held: the same hold as the plant's.
* ``P`` is the closed-form law's own tracking potential (``sum_i P_i(q_i)``, with
  ``k_p`` under the chosen reading: stiffness ``k_p^2`` under eq. 11, and the saturation
  ``mu_o``), and ``1/2 qd^T M qd`` the kinetic energy: stage and terminal cost are the
  law's Lyapunov function without its barrier.  ``w_u |u|^2`` weights the control energy
  ``int |u|^2 dt`` that the metrics report.  The closed-form damping ``k_v`` has no place
  in an optimal-control cost (the optimiser chooses its own damping); it enters only the
  reference torque ``u_o`` of the output.
* The distance of a pair is that of the two end effectors (smooth as its square), kept
  above ``r + margin`` at every predicted node ``1 .. H`` (node 0 is the measurement,
  which the controller cannot change).  The margin covers what nodes ``T`` apart cannot
  see: the distance between nodes, and the model's one RK4 step against the plant's many.

Solver: IPOPT through CasADi's ``nlpsol`` with exact Hessians.  IPOPT ships inside the
casadi wheel, takes the non-convex distance constraints directly and reports why it
stopped; acados (SQP-RTI) or an OSQP-based SQP would be much faster, and this baseline
is not tuned for algorithmic speed: it measures the behaviour and the per-step cost of
solving the full nonlinear problem to convergence.  Its evaluations are made cheap
instead: the dynamics are block-diagonal per arm, so one interval of an ``n``-link arm,
its Jacobian and the Hessian of its multiplier-weighted sum are built once per arm
structure with the arm's numbers as inputs (:mod:`coavoid.control.mpc.blocks`), compiled
to C once per machine when a compiler is there, and evaluated over all intervals; the
constraint Jacobian and the Lagrangian's Hessian that IPOPT receives are assembled from
those blocks (:attr:`MpcController.backend` says which path runs).

Each solve is warm-started from the previous plan shifted by one period (primal values
and multipliers), when the measured state is where that plan predicted it; otherwise
(first call, after :meth:`MpcController.reset`, or a state from elsewhere) it starts
from the state held constant and zero torque.  IPOPT's iteration cap ``max_iter`` bounds
a solve; no wall-clock cap is set (one would make the result depend on the machine's
speed).  A plan is used when its largest constraint violation (dynamics defects, squared
distances, torque box) is at most ``accept_violation``, whatever IPOPT's status (except
:data:`REJECTED_STATUSES`, a diverging or failed solve): at the iteration cap a feasible
iterate is a safe if not optimal plan, while IPOPT's "acceptable" level alone tolerates
violations up to 1e-2.  Otherwise the output is
``feasible = False`` with the status in ``info``, and the run ends as ``infeasible``.

The certificate of the closed-form law does not hold for this controller; its output
carries the same ``V = sum_i P_i + 1/2 qd^T M qd`` (comparable) and its exact rate under
the held torque, ``Vdot = qd^T (u + dP/dq)`` (gravity compensated, ``Mdot - 2C``
skew-symmetric), so that the metrics measure how much it rises.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from coavoid.control import options
from coavoid.control.base import ControlOutput, NoInternalStates, check_fits
from coavoid.control.cooperative.controller import READINGS
from coavoid.control.cooperative.terms import READING_EQ11, tracking_potential, tracking_torque
from coavoid.control.gains import ArmGains, check_gains, checked_number, joint_damping
from coavoid.control.loop import StepLoop
from coavoid.control.mpc.blocks import arm_blocks, compile_allowed, nonzeros
from coavoid.errors import InputError
from coavoid.model.arms import planar_symbolic as sym
from coavoid.model.cell import Cell, State

REJECTED_STATUSES = frozenset({
    "Diverging_Iterates", "Invalid_Number_Detected", "Error_In_Step_Computation",
    "Infeasible_Problem_Detected", "Not_Enough_Degrees_Of_Freedom", "Invalid_Problem_Definition",
    "Invalid_Option", "Unrecoverable_Exception", "NonIpopt_Exception_Thrown",
    "Insufficient_Memory", "Internal_Error"})
"""IPOPT return statuses whose point is never used as a plan, whatever its violation: the
iterates diverged (e.g. from a huge measured ``q``: IPOPT stops at once, with the cold
guess, which keeps every constraint), hit a NaN, or the solve failed; a locally
infeasible problem too.  The other statuses (solved, acceptable, iteration cap, search
direction too small, restoration failed) leave the violation test to decide."""


@dataclass(frozen=True, slots=True)
class MpcSolution:
    """One solve of the program.

    Attributes:
        X: The predicted states ``(H + 1, 2N)`` (row 0 the measurement, columns
            ``[q, qd]`` stacked over arms) [rad, rad/s].
        U: The planned inputs ``(H, N)`` [N m].
        phi: The predicted pair distances ``(H + 1, P)`` [m].
        status: IPOPT's return status.
        iterations: IPOPT's iteration count.
        solve_ms: The wall time of the solve [ms].
        violation: The largest constraint violation of the returned point (dynamics
            defects, squared distances [m^2], torque box).
        feasible: Whether the plan is used (``violation <= accept_violation``, finite,
            and a status not in :data:`REJECTED_STATUSES`).
        warm: Whether the solve started from the previous plan.
        cost: The objective's value at the returned point.
    """

    X: np.ndarray
    U: np.ndarray
    phi: np.ndarray
    status: str
    iterations: int
    solve_ms: float
    violation: float
    feasible: bool
    warm: bool
    cost: float


class _Assembly:
    """A sparse matrix assembled from blocks of nonzeros.

    :meth:`add` a column of values (MX or DM) with the row and column of each (arrays of
    its length, or broadcast to it; negative rows or columns drop the entry);
    :meth:`matrix` gives the MX matrix, entries at the same place summed.
    """

    def __init__(self, nrow: int, ncol: int) -> None:
        self.shape = (nrow, ncol)
        self.values: list[Any] = []
        self.rows: list[np.ndarray] = []
        self.cols: list[np.ndarray] = []

    def add(self, values: Any, rows: np.ndarray, cols: np.ndarray) -> None:
        self.values.append(values)
        self.rows.append(np.asarray(rows, dtype=np.int64).ravel())
        self.cols.append(np.asarray(cols, dtype=np.int64).ravel())

    def matrix(self, unique: bool = False) -> Any:
        vals = ca.vertcat(*self.values)
        r, c = np.concatenate(self.rows), np.concatenate(self.cols)
        if r.size != vals.shape[0]:
            raise AssertionError("assembly: one row and column per value")
        keep = np.flatnonzero((r >= 0) & (c >= 0))
        r, c = r[keep], c[keep]
        nrow, ncol = self.shape
        key = c * nrow + r  # column-major, as CasADi stores nonzeros
        uniq, inverse = np.unique(key, return_inverse=True)
        ur, uc = uniq % nrow, uniq // nrow
        colind = np.r_[0, np.cumsum(np.bincount(uc, minlength=ncol))]
        sp = ca.Sparsity(nrow, ncol, colind.tolist(), ur.tolist())
        if uniq.size == keep.size:
            order = np.empty_like(keep)
            order[inverse] = keep
            return ca.MX(sp, vals[order.tolist()])
        if unique:
            raise AssertionError("assembly: two values at one place")
        S = ca.DM(ca.Sparsity.triplet(uniq.size, vals.shape[0], inverse.tolist(),
                                      keep.tolist()), 1.0)
        return ca.MX(sp, ca.mtimes(S, vals))


def _tracking_potential_expr(e: Any, k_p: float, mu_o: float, reading: int) -> Any:
    """CasADi form of :func:`~coavoid.control.cooperative.terms.tracking_potential`."""
    ee = ca.dot(e, e)
    quad = 0.5 * k_p * ee
    if np.isfinite(mu_o):
        ne = ca.sqrt(ee + 1e-300)  # the branch is only taken away from e = 0
        sat = mu_o * ne - mu_o * mu_o / (2.0 * k_p)
        v = ca.if_else(ee <= (mu_o / k_p) ** 2, quad, sat)
    else:
        v = quad
    return k_p * v if reading == READING_EQ11 else v


@dataclass(eq=False, kw_only=True)
class MpcController(NoInternalStates, StepLoop):
    """Receding-horizon controller for a planar end-effector cell (``cell.fast``).

    The program is in the module docstring.  It follows the simulator's controller
    protocol of :class:`~coavoid.control.cooperative.controller.CooperativeController`
    (no controller states, no detours).  All three ``codegen`` paths solve the same
    program.

    Attributes:
        cell: The cell; it must be :attr:`~coavoid.model.cell.Cell.fast`.
        q_goal: Stacked goal joint angles ``(N,)`` [rad].
        gains: One :class:`~coavoid.control.gains.ArmGains` per arm: with ``kp_reading``
            they give ``P`` (``k_p``, ``mu_o``) and the reference damping ``k_v`` of
            ``u_o``.
        control_period: ``T`` [s], > 0: the period of the plan and of its zero-order
            hold.
        horizon: The number of intervals ``H``, an integer ``>= 1``.
        torque_weight: ``w_u`` [1/(N m)^2 per s, relative to the potential], ``>= 0``.
        margin: The extra clearance of the distance constraints [m], ``>= 0``.
        torque_limit: The box on every joint torque [N m] (``inf``: none), > 0.
        kp_reading: The reading of ``k_p``, ``"eq11"`` or ``"section5"``.
        substeps: The RK4 steps of the model per period, ``>= 1``.
        max_iter: IPOPT's iteration cap, ``>= 1``.
        accept_violation: The largest constraint violation of a plan that is used.
        warm_tolerance: Largest distance [rad, rad/s] (max norm) between the measured
            state and the previous plan's prediction for a warm start.
        codegen: ``"auto"`` compiles the per-arm blocks when a C compiler is available
            (and ``COAVOID_MPC_COMPILE`` is not ``0``), ``"never"`` runs them in CasADi's
            virtual machine, ``"inlined"`` builds the earlier single-expression program
            (slow; kept to check the blocks against).
        goal_tol: Goal tolerance of its runs [rad], finite and > 0 (``converged``,
            ``stalled``: :mod:`coavoid.sim.liveness`).
        kind: ``"mpc"`` (not an argument).
        detour_step: 0: no detours (not an argument).
        last: The last solve, ``None`` before the first.

    Raises:
        InputError: On construction, if the cell is not fast, ``gains`` has not one
            entry per arm, ``kp_reading`` or ``codegen`` is unknown, ``q_goal`` has the
            wrong shape, or a number is out of the range given above.
    """

    cell: Cell
    q_goal: np.ndarray
    gains: tuple[ArmGains, ...]
    control_period: float
    horizon: int = options.MPC_HORIZON
    torque_weight: float = options.MPC_TORQUE_WEIGHT
    margin: float = options.MPC_MARGIN
    torque_limit: float = options.TORQUE_LIMIT
    kp_reading: str = options.KP_READING
    substeps: int = 1
    max_iter: int = 200
    accept_violation: float = 1e-6
    warm_tolerance: float = 1e-2
    codegen: str = "auto"
    goal_tol: float = options.GOAL_TOL
    kind: str = field(default=options.MPC_KIND, init=False)
    detour_step: float = field(default=0.0, init=False)
    last: MpcSolution | None = field(default=None, init=False, repr=False)
    history: list[tuple[str, int, float, bool]] = field(default_factory=list, init=False,
                                                        repr=False)
    """Per solve since the last reset: IPOPT status, iterations, wall time (ms), warm."""
    backend: str = field(default="", init=False)
    """How the program is evaluated: ``"compiled"`` (the per-arm blocks in C),
    ``"virtual"`` (the same blocks in CasADi's virtual machine: no C compiler, or
    ``codegen = "never"``, or ``COAVOID_MPC_COMPILE=0``) or ``"inlined"`` (the earlier
    single-expression formulation, ``codegen = "inlined"``)."""
    compile_s: float = field(default=0.0, init=False)
    """Seconds spent compiling the libraries of its blocks, in this process (0 when they
    were found in the cache directory)."""

    def __post_init__(self) -> None:
        c = self.cell
        if not c.fast:
            raise InputError("mpc supports planar end-effector cells (planar arms, "
                             "end-effector pairs between different arms)")
        self.gains = check_gains(self.gains, c)
        if self.kp_reading not in READINGS:
            raise InputError(f"unknown kp_reading {self.kp_reading!r}; valid: eq11, section5")
        self.q_goal = np.ascontiguousarray(self.q_goal, dtype=float)
        if self.q_goal.shape != (c.n_dof,) or not np.all(np.isfinite(self.q_goal)):
            raise InputError(f"q_goal: expected {c.n_dof} finite values")
        self.goal_tol = checked_number("goal_tol", self.goal_tol, options.POSITIVE)
        self.control_period = checked_number("mpc control_period (the period of its plan)",
                                             self.control_period, options.POSITIVE)
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, int | np.integer) \
                or self.horizon < 1:
            raise InputError(f"mpc horizon must be an integer >= 1, got {self.horizon!r}")
        for name, bound in (("torque_weight", options.NONNEGATIVE),
                            ("margin", options.NONNEGATIVE),
                            ("torque_limit", options.POSITIVE_OR_INF),
                            ("accept_violation", options.NONNEGATIVE),
                            ("warm_tolerance", options.NONNEGATIVE)):
            setattr(self, name, checked_number(f"mpc {name}", getattr(self, name), bound))
        for name in ("substeps", "max_iter"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | np.integer) or v < 1:
                raise InputError(f"mpc {name} must be an integer >= 1, got {v!r}")
        self.horizon = int(self.horizon)
        self._reading = READINGS[self.kp_reading]
        self._k_v = joint_damping(self.gains, c.arms)
        if self.codegen not in ("auto", "never", "inlined"):
            raise InputError(f"unknown mpc codegen {self.codegen!r}; valid: auto, never, "
                             "inlined")
        if self.codegen == "inlined":
            self._build_inlined()
        else:
            self._build()
        self._dist2_plan = self._dist2.map(self.horizon + 1)
        self.reset()

    # --- the nonlinear program ----------------------------------------------------------
    def _node_functions(self) -> tuple[Any, Any, Any]:
        """Return SX expressions of one node ``x = [q, qd]`` of the whole cell.

        The node ``x``, the stage value ``P(q) + 1/2 qd^T M qd`` and the squared
        end-effector distances of the pairs.
        """
        c = self.cell
        n = c.n_dof
        x = ca.SX.sym("x", 2 * n)
        q, qd = x[:n], x[n:]
        tips: list[Any] = []
        pot: Any = 0
        kin: Any = 0
        for a, (arm, sl) in enumerate(zip(c.arms, c.slices, strict=True)):
            qa, qda = q[sl.start:sl.stop], qd[sl.start:sl.stop]
            g = self.gains[a]
            pot = pot + _tracking_potential_expr(qa - self.q_goal[sl], g.k_p, g.mu_o,
                                                 self._reading)
            kin = kin + 0.5 * ca.dot(qda, sym.mass_matrix(arm, qa) @ qda)
            tips.append(sym.end_effector(arm, qa))
        sq = [ca.sumsqr(tips[i] - tips[j]) for i, j in c.pair_arms]
        d2 = ca.vertcat(*sq) if sq else ca.SX(0, 1)
        return x, pot + kin, d2

    def _build(self) -> None:
        """Build the program of the module docstring from per-arm blocks.

        The blocks are those of :mod:`coavoid.control.mpc.blocks`: the dynamics
        defects, their Jacobian and the Hessian of their multiplier-weighted sum are
        evaluated by one small function per arm structure over all intervals (``map``),
        and the constraint Jacobian and the Hessian of the Lagrangian handed to IPOPT are
        assembled from those blocks and from the (cheap) per-node cost and distance
        terms.  The same program as
        :meth:`_build_inlined`, and the same exact derivatives, to round-off.
        """
        c = self.cell
        n, H, T, P = c.n_dof, self.horizon, float(self.control_period), c.n_pairs
        nb, gb = 3 * n, 2 * n + P  # per interval: w = [u_k, x_{k+1}], g = [defect, dist]
        nw, ng = nb * H, gb * H
        allow = compile_allowed(self.codegen)
        blocks = [arm_blocks(arm.n_dof, int(self.substeps), allow) for arm in c.arms]
        self.backend = "compiled" if all(b.backend == "compiled" for b in blocks) \
            else "virtual"
        self.compile_s = float(sum(b.compile_s for b in blocks))

        # per-node pieces of the whole cell (the goal, gains and pairs are constants)
        x, value_expr, d2 = self._node_functions()
        value = ca.Function("value", [x], [value_expr])
        self._dist2 = ca.Function("dist2", [x], [d2])
        uu, mu = ca.SX.sym("u", n), ca.SX.sym("mu", P)
        cv, cu = ca.SX.sym("cv"), ca.SX.sym("cu")
        nh = ca.triu(ca.hessian(cv * value_expr + cu * ca.sumsqr(uu) + ca.dot(mu, d2),
                                ca.vertcat(uu, x))[0])
        node_hess = ca.Function("node_hess", [uu, x, mu, cv, cu], [nonzeros(nh)])
        dj = ca.jacobian(d2, x)
        dist_jac = ca.Function("dist_jac", [x], [nonzeros(dj)])

        W = ca.MX.sym("w", nw)
        X0 = ca.MX.sym("x0", 2 * n)
        LF = ca.MX.sym("lam_f")
        LG = ca.MX.sym("lam_g", ng)
        Wm = ca.reshape(W, nb, H)
        U, XN = Wm[:n, :], Wm[n:, :]
        XP = ca.horzcat(X0, XN[:, :H - 1]) if H > 1 else X0
        LGm = ca.reshape(LG, gb, H)
        k_col = np.arange(H)

        jac = _Assembly(ng, nw)
        hess = _Assembly(nw, nw)
        q_next, qd_next = [], []
        for arm, sl, b in zip(c.arms, c.slices, blocks, strict=True):
            na, j0 = arm.n_dof, sl.start
            rows = np.r_[j0:j0 + na, n + j0:n + j0 + na]  # [q_a, qd_a] within x or defect
            Xa, Ua = XP[rows.tolist(), :], U[j0:j0 + na, :]
            pa = ca.DM(sym.arm_params(arm))
            Fa = b.F.map(H)(Xa, Ua, pa, T)
            q_next.append(Fa[:na, :])
            qd_next.append(Fa[na:, :])
            # z = [u_a, q_a, qd_a] of interval k -> w (x_k of k = 0 is the parameter)
            zcol = np.r_[j0:j0 + na, n + rows - nb]  # w index of z entries, + k nb
            jac.add(ca.vec(b.J.map(H)(Xa, Ua, pa, T)),
                    k_col[:, None] * gb + rows[b.jac_rows][None, :],
                    k_col[:, None] * nb + zcol[b.jac_cols][None, :])
            lam_a = LGm[rows.tolist(), :]
            hi = k_col[:, None] * nb + zcol[b.hess_rows][None, :]
            hj = k_col[:, None] * nb + zcol[b.hess_cols][None, :]
            hess.add(ca.vec(b.H.map(H)(Xa, Ua, pa, T, lam_a)), np.minimum(hi, hj),
                     np.maximum(hi, hj))
        D = ca.vertcat(*q_next, *qd_next) - XN
        Gm = ca.vertcat(D, self._dist2.map(H)(XN)) if P else D
        G = ca.vec(Gm)
        # the -x_{k+1} of the defects
        r = np.arange(2 * n)
        jac.add(ca.DM(-np.ones(2 * n * H)), k_col[:, None] * gb + r[None, :],
                k_col[:, None] * nb + n + r[None, :])
        if P:
            dr, dc = (np.asarray(v) for v in dj.sparsity().get_triplet())
            jac.add(ca.vec(dist_jac.map(H)(XN)), k_col[:, None] * gb + 2 * n + dr[None, :],
                    k_col[:, None] * nb + n + dc[None, :])
        Vn = value.map(H)(XN)
        f = T * ca.sum2(Vn) + T * self.torque_weight * ca.sumsqr(U) + Vn[H - 1]
        # stage weights T (nodes 1 .. H-1) and T + 1 (node H: stage and terminal)
        wv = ca.DM([T] * (H - 1) + [T + 1.0]).T
        nr, nc = (np.asarray(v) for v in nh.sparsity().get_triplet())
        hess.add(ca.vec(node_hess.map(H)(U, XN, LGm[2 * n:, :], LF * wv,
                                         LF * T * self.torque_weight)),
                 k_col[:, None] * nb + nr[None, :], k_col[:, None] * nb + nc[None, :])

        jac_g = ca.Function("nlp_jac_g", [W, X0], [G, jac.matrix(unique=True)],
                            ["x", "p"], ["g", "jac_g_x"])
        hess_l = ca.Function("nlp_hess_l", [W, X0, LF, LG], [hess.matrix()],
                             ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"])
        nlp: dict[str, Any] = {"x": W, "p": X0, "f": f, "g": G}
        self._make_solvers(nlp, {"jac_g": jac_g, "hess_lag": hess_l})
        umax = float(self.torque_limit)
        self._lbw = np.tile(np.r_[np.full(n, -umax), np.full(2 * n, -np.inf)], H)
        self._ubw = np.tile(np.r_[np.full(n, umax), np.full(2 * n, np.inf)], H)
        bound2 = (c.r + self.margin) ** 2
        self._lbg = np.tile(np.r_[np.zeros(2 * n), bound2], H)
        self._ubg = np.tile(np.r_[np.zeros(2 * n), np.full(P, np.inf)], H)

    def _make_solvers(self, nlp: dict[str, Any], functions: dict[str, Any]) -> None:
        """Make the cold and the warm-started IPOPT solvers of ``nlp``.

        ``functions``: its derivatives, when given rather than derived by CasADi.
        """
        opts: dict[str, Any] = {
            "print_time": False,
            "calc_lam_p": False,  # unused, and they would differentiate the blocks again
            "no_nlp_grad": True,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": int(self.max_iter),
            "ipopt.tol": 1e-8,
            **functions,
        }
        self._solver = ca.nlpsol("mpc", "ipopt", nlp, opts)
        self._warm_opts: dict[str, Any] = dict(opts, **{
            "ipopt.warm_start_init_point": "yes",
            "ipopt.warm_start_bound_push": 1e-9,
            "ipopt.warm_start_mult_bound_push": 1e-9,
            "ipopt.mu_init": 1e-6,
        })
        self._warm_solver = ca.nlpsol("mpc_warm", "ipopt", nlp, self._warm_opts)
        n, H = self.cell.n_dof, self.horizon
        self._nw, self._ng = 3 * n * H, (2 * n + self.cell.n_pairs) * H
        self._block_w = 3 * n  # per interval: u_k (n), x_{k+1} (2n)
        self._block_g = 2 * n + self.cell.n_pairs

    # --- the earlier formulation: one inlined expression --------------------------------
    def _build_inlined(self) -> None:
        """Build the whole program as one SX expression.

        The formulation before the per-arm blocks: the same program, kept to check the
        blocks against (``codegen = "inlined"``).  Its exact Hessian is several million
        virtual-machine instructions for a 3-arm cell.
        """
        c = self.cell
        n, H, T = c.n_dof, self.horizon, float(self.control_period)
        q = ca.SX.sym("q", n)
        qd = ca.SX.sym("qd", n)
        u = ca.SX.sym("u", n)
        qdd: list[Any] = []
        tips: list[Any] = []
        pot: Any = 0
        kin: Any = 0
        for a, (arm, sl) in enumerate(zip(c.arms, c.slices, strict=True)):
            qa, qda, ua = q[sl.start:sl.stop], qd[sl.start:sl.stop], u[sl.start:sl.stop]
            qdd.append(sym.compensated_acceleration(arm, qa, qda, ua))
            g = self.gains[a]
            pot = pot + _tracking_potential_expr(qa - self.q_goal[sl], g.k_p, g.mu_o,
                                                 self._reading)
            kin = kin + 0.5 * ca.dot(qda, sym.mass_matrix(arm, qa) @ qda)
            tips.append(sym.end_effector(arm, qa))
        x = ca.vertcat(q, qd)
        ode = ca.Function("ode", [x, u], [ca.vertcat(qd, *qdd)])
        h = T / int(self.substeps)
        xs = x
        for _ in range(int(self.substeps)):  # classical RK4 with u held
            k1 = ode(xs, u)
            k2 = ode(xs + 0.5 * h * k1, u)
            k3 = ode(xs + 0.5 * h * k2, u)
            k4 = ode(xs + h * k3, u)
            xs = xs + (h / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)
        step = ca.Function("step", [x, u], [xs])
        value = ca.Function("value", [x], [pot + kin])
        sq = [ca.sumsqr(tips[i] - tips[j]) for i, j in c.pair_arms]
        dist2 = ca.Function("dist2", [x], [ca.vertcat(*sq) if sq else ca.DM.zeros(0)])
        self._dist2 = dist2

        x0 = ca.SX.sym("x0", 2 * n)
        w, g_all, lbg, ubg, lbw, ubw = [], [], [], [], [], []
        J: Any = 0
        xk = x0
        bound2 = list((c.r + self.margin) ** 2)
        umax = float(self.torque_limit)
        for k in range(H):
            uk = ca.SX.sym(f"u{k}", n)
            xn = ca.SX.sym(f"x{k + 1}", 2 * n)
            w += [uk, xn]
            lbw += [-umax] * n + [-np.inf] * (2 * n)
            ubw += [umax] * n + [np.inf] * (2 * n)
            g_all += [step(xk, uk) - xn, dist2(xn)]
            lbg += [0.0] * (2 * n) + bound2
            ubg += [0.0] * (2 * n) + [np.inf] * len(bound2)
            J = J + T * (value(xn) + self.torque_weight * ca.sumsqr(uk))
            xk = xn
        J = J + value(xk)
        nlp: dict[str, Any] = {"x": ca.vertcat(*w), "p": x0, "f": J, "g": ca.vertcat(*g_all)}
        self._make_solvers(nlp, {})
        self._lbw, self._ubw = np.array(lbw), np.array(ubw)
        self._lbg, self._ubg = np.array(lbg), np.array(ubg)
        self.backend = "inlined"

    # --- protocol of the simulator (no states: the plan is a warm start, not part of the
    # closed loop; NoInternalStates) ---------------------------------------------------------
    def reset(self) -> None:
        """Forget the previous plan (the next solve starts cold) and restart the step loop.

        The loop is that of :meth:`~coavoid.control.loop.StepLoop.step`.
        """
        StepLoop.reset(self)
        self._forget_plan()

    def _forget_plan(self) -> None:
        self._guess: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.last = None
        self.history = []

    def initial_internal(self, qd0: np.ndarray | None = None,
                         q0: np.ndarray | None = None) -> np.ndarray:
        """Reset the warm start at the start of a run; the controller has no states.

        Called once at the start of every run.

        Args:
            qd0: The initial joint velocities (unused).
            q0: The start configuration (unused).

        Returns:
            An empty array: no controller states.
        """
        self._forget_plan()
        return np.zeros(0)

    # --- solving ----------------------------------------------------------------------------
    def _cold_guess(self, x0: np.ndarray) -> np.ndarray:
        n = self.cell.n_dof
        block = np.concatenate([np.zeros(n), x0[:n], np.zeros(n)])
        return np.tile(block, self.horizon)

    def solve(self, state: State) -> MpcSolution:
        """Solve the program from ``state``.

        It reads nothing else of the robot; the previous plan only seeds the solver (warm
        start when the measured state is within ``warm_tolerance`` of its prediction).
        A feasible plan is shifted by one period for the next solve.

        Args:
            state: The measured state of the cell.

        Returns:
            The solution (also kept in :attr:`last` and appended to :attr:`history`).
        """
        c = self.cell
        n, H = c.n_dof, self.horizon
        x0 = np.concatenate([state.q, state.qd]).astype(float)
        warm = False
        args: dict[str, Any] = {"p": x0, "lbx": self._lbw, "ubx": self._ubw,
                                "lbg": self._lbg, "ubg": self._ubg}
        if self._guess is not None:
            w_prev, lam_x, lam_g, x1 = self._guess
            if np.max(np.abs(x1 - x0)) <= self.warm_tolerance:
                warm = True
                args.update(x0=w_prev, lam_x0=lam_x, lam_g0=lam_g)
        if not warm:
            args["x0"] = self._cold_guess(x0)
        solver = self._warm_solver if warm else self._solver
        t0 = time.perf_counter()
        sol = solver(**args)
        solve_ms = 1e3 * (time.perf_counter() - t0)
        stats = solver.stats()
        status = str(stats.get("return_status", "unknown"))
        iters = int(stats.get("iter_count", -1))
        wv = np.asarray(sol["x"]).ravel()
        gv = np.asarray(sol["g"]).ravel()
        viol = float(np.max(np.concatenate([self._lbg - gv, gv - self._ubg, [0.0]])))
        finite = bool(np.all(np.isfinite(wv)))
        # a plan is used when it keeps its constraints, whatever made IPOPT stop (at its
        # iteration cap a feasible iterate is a safe, if not optimal, plan, and
        # "Solved_To_Acceptable_Level" alone allows violations of up to 1e-2), unless the
        # status says the point is no iterate of a working solve (diverging, NaN, error)
        feasible = finite and viol <= self.accept_violation and status not in REJECTED_STATUSES
        blocks = wv.reshape(H, 3 * n)
        U = blocks[:, :n]
        X = np.vstack([x0, blocks[:, n:]])
        d2 = np.asarray(self._dist2_plan(X.T)).reshape(c.n_pairs, H + 1).T
        phi = np.sqrt(np.maximum(d2, 0.0))
        if feasible:
            # shift by one period for the next solve: drop u_0, x_1; repeat the last block
            lam_x = np.asarray(sol["lam_x"]).ravel()
            lam_g = np.asarray(sol["lam_g"]).ravel()
            bw, bg = self._block_w, self._block_g
            w_s = np.concatenate([wv[bw:], wv[-bw:]])
            lx_s = np.concatenate([lam_x[bw:], lam_x[-bw:]])
            lg_s = np.concatenate([lam_g[bg:], lam_g[-bg:]])
            self._guess = (w_s, lx_s, lg_s, X[1].copy())
        else:
            self._guess = None
        out = MpcSolution(X=X, U=U, phi=phi, status=status, iterations=iters,
                          solve_ms=solve_ms, violation=viol, feasible=feasible, warm=warm,
                          cost=float(np.asarray(sol["f"]).ravel()[0]))
        self.last = out
        self.history.append((status, iters, solve_ms, warm))
        return out

    def __call__(
        self, state: State, z: np.ndarray | None = None, *, branch: np.ndarray | None = None,
        d: np.ndarray | None = None, w_given: np.ndarray | None = None,
    ) -> ControlOutput:
        """Solve from ``state`` and return the first input of the plan as ``u``.

        A non-finite state is not solved (``u = 0``; the simulator reports it as
        diverged); a non-finite first input is replaced by 0.

        Args:
            state: The measured state of the cell.
            z: Internal states: none, ``None`` or ``(0,)``.
            branch: Accepted for the protocol and ignored.
            d: Accepted for the protocol and ignored.
            w_given: Accepted for the protocol and ignored.

        Returns:
            ``u`` [N m], ``u_o = u_track - K_v qd`` the reference torque, ``u_a = u - u_o``,
                ``V = sum_i P_i + 1/2 qd^T M qd``, ``Vdot = qd^T (u - u_track)`` (exact under
                the held torque), ``feasible`` and IPOPT's status in ``info``.

        Raises:
            InputError: If ``state`` or ``z`` do not fit the controller's cell.
        """
        c = self.cell
        n, P = c.n_dof, c.n_pairs
        check_fits(c, 0, state, z)
        u_track = np.zeros(n)
        V = 0.0
        for a, sl in enumerate(c.slices):
            g = self.gains[a]
            err = np.ascontiguousarray(state.q[sl] - self.q_goal[sl])
            u_track[sl] = tracking_torque(err, g.k_p, g.mu_o, self._reading)
            V += tracking_potential(err, g.k_p, g.mu_o, self._reading)
        V += 0.5 * float(state.qd @ state.M @ state.qd)
        u_o = u_track - self._k_v * state.qd
        zeros_p = np.zeros(P)
        if not (np.all(np.isfinite(state.q)) and np.all(np.isfinite(state.qd))):
            u = np.zeros(n)  # the simulator reports the non-finite state as diverged
            info, feasible = "mpc: non-finite state, not solved", True
        else:
            s = self.solve(state)
            u = s.U[0].copy() if np.all(np.isfinite(s.U[0])) else np.zeros(n)
            feasible = s.feasible
            info = (f"ipopt {s.status}, {s.iterations} iterations, {s.solve_ms:.2f} ms, "
                    f"{'warm' if s.warm else 'cold'}, violation {s.violation:.2e}")
        Vdot = float(state.qd @ (u - u_track))
        return ControlOutput(
            u=u, u_o=u_o, u_a=u - u_o, u_d=np.zeros(n), u_eps=np.zeros(n), W=zeros_p,
            Va=zeros_p.copy(), dVa=zeros_p.copy(), V=V, Vdot=Vdot, zdot=np.zeros(0),
            eps_amp=np.zeros(c.n_arms), feasible=feasible, info=info,
        )
