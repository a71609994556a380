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
  ``M(q) qdd + C(q, qd) qd = u`` (:mod:`coavoid.arms.planar_symbolic`, equal to the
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
is not tuned for speed: it measures the behaviour and the per-step cost of solving the
full nonlinear problem to convergence.  Each solve is warm-started from the previous plan
shifted by one period (primal values and multipliers), when the measured state is where
that plan predicted it; otherwise (first call, after :meth:`MpcController.reset`, or a
state from elsewhere) it starts from the state held constant and zero torque.  IPOPT's
iteration cap ``max_iter`` bounds a solve; no wall-clock cap is set (one would make the
result depend on the machine's speed).  A plan is used when its largest constraint
violation (dynamics defects, squared distances, torque box) is at most
``accept_violation``, whatever IPOPT's status: at the iteration cap a feasible iterate is
a safe if not optimal plan, while IPOPT's "acceptable" level alone tolerates violations
up to 1e-2.  Otherwise the output is ``feasible = False`` with the status in ``info``,
and the run ends as ``infeasible``.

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

from ..arms import planar_symbolic as sym
from ..cell import Cell, State
from ..errors import InputError
from .cooperative import READINGS, ArmGains, ControlOutput
from .terms import READING_EQ11, tracking_potential, tracking_torque


@dataclass(frozen=True, slots=True)
class MpcSolution:
    """One solve: the predicted states ``X`` (H+1, 2N) (row 0 the measurement, columns
    ``[q, qd]`` stacked over arms), inputs ``U`` (H, N), the predicted pair distances
    ``phi`` (H+1, P), IPOPT's ``status`` and ``iterations``, the wall time of the solve
    (ms), the largest constraint violation of the returned point and whether it is used
    (``feasible``), and whether it started from the previous plan (``warm``)."""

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


def _tracking_potential_expr(e: Any, k_p: float, mu_o: float, reading: int) -> Any:
    """CasADi form of :func:`~coavoid.control.terms.tracking_potential`."""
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
class MpcController:
    """Receding-horizon controller (see the module docstring) for a planar end-effector
    cell (``cell.fast``).  ``control_period`` [s] is ``T``, ``horizon`` the number of
    intervals ``H``, ``torque_weight`` ``w_u`` [1/(N m)^2 per s, relative to the
    potential], ``margin`` [m] the extra clearance of the constraints, ``torque_limit``
    [N m] the box on every joint torque (``inf``: none), ``substeps`` the RK4 steps of the
    model per period, ``max_iter`` IPOPT's iteration cap.  ``gains`` and ``kp_reading``
    give ``P`` (``k_p``, ``mu_o``) and the reference damping ``k_v`` of ``u_o``.

    It follows the simulator's controller protocol of
    :class:`~coavoid.control.cooperative.Controller` (no controller states, no detours).
    """

    cell: Cell
    q_goal: np.ndarray
    gains: tuple[ArmGains, ...]
    control_period: float
    horizon: int = 15
    torque_weight: float = 0.1
    margin: float = 0.01
    torque_limit: float = np.inf
    kp_reading: str = "eq11"
    substeps: int = 1
    max_iter: int = 200
    accept_violation: float = 1e-6
    warm_tolerance: float = 1e-2
    kind: str = field(default="mpc", init=False)
    detour_step: float = field(default=0.0, init=False)
    last: MpcSolution | None = field(default=None, init=False, repr=False)
    history: list[tuple[str, int, float, bool]] = field(default_factory=list, init=False,
                                                        repr=False)
    """Per solve since the last reset: IPOPT status, iterations, wall time (ms), warm."""

    def __post_init__(self) -> None:
        c = self.cell
        if not c.fast:
            raise InputError("mpc supports planar end-effector cells (planar arms, "
                             "end-effector pairs between different arms)")
        if len(self.gains) != c.n_arms:
            raise InputError("need one ArmGains per arm")
        if self.kp_reading not in READINGS:
            raise InputError(f"unknown kp_reading {self.kp_reading!r}; valid: eq11, section5")
        self.q_goal = np.ascontiguousarray(self.q_goal, dtype=float)
        if self.q_goal.shape != (c.n_dof,):
            raise InputError(f"q_goal: expected {c.n_dof} values")
        if not (np.isfinite(self.control_period) and self.control_period > 0):
            raise InputError("mpc needs control_period > 0 (the period of its plan)")
        if isinstance(self.horizon, bool) or not isinstance(self.horizon, int | np.integer) \
                or self.horizon < 1:
            raise InputError(f"mpc horizon must be an integer >= 1, got {self.horizon!r}")
        if not (np.isfinite(self.torque_weight) and self.torque_weight >= 0):
            raise InputError("mpc torque_weight must be finite and >= 0")
        if not (np.isfinite(self.margin) and self.margin >= 0):
            raise InputError("mpc margin must be finite and >= 0")
        if not self.torque_limit > 0:
            raise InputError("torque_limit must be > 0 (inf: none)")
        if not (int(self.substeps) >= 1 and int(self.max_iter) >= 1):
            raise InputError("substeps and max_iter must be >= 1")
        self.horizon = int(self.horizon)
        self._reading = READINGS[self.kp_reading]
        kv = []
        for g, arm in zip(self.gains, c.arms, strict=True):
            kv += list(g.k_v_joints) if g.k_v_joints is not None else [g.k_v] * arm.n_dof
        self._k_v = np.array(kv, dtype=float)
        self._build()
        self.reset()

    # --- the nonlinear program ----------------------------------------------------------
    def _build(self) -> None:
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
        opts: dict[str, Any] = {
            "print_time": False,
            "ipopt.print_level": 0,
            "ipopt.sb": "yes",
            "ipopt.max_iter": int(self.max_iter),
            "ipopt.tol": 1e-8,
        }
        self._solver = ca.nlpsol("mpc", "ipopt", nlp, opts)
        self._warm_opts: dict[str, Any] = dict(opts, **{
            "ipopt.warm_start_init_point": "yes",
            "ipopt.warm_start_bound_push": 1e-9,
            "ipopt.warm_start_mult_bound_push": 1e-9,
            "ipopt.mu_init": 1e-6,
        })
        self._warm_solver = ca.nlpsol("mpc_warm", "ipopt", nlp, self._warm_opts)
        self._lbw, self._ubw = np.array(lbw), np.array(ubw)
        self._lbg, self._ubg = np.array(lbg), np.array(ubg)
        self._step = step
        self._nw, self._ng = int(nlp["x"].shape[0]), int(nlp["g"].shape[0])
        self._block_w = 3 * n  # per interval: u_k (n), x_{k+1} (2n)
        self._block_g = 2 * n + c.n_pairs

    # --- protocol of the simulator --------------------------------------------------------
    @property
    def n_internal(self) -> int:
        """No controller states (the plan is a warm start, not part of the closed loop)."""
        return 0

    def reset(self) -> None:
        """Forget the previous plan: the next solve starts cold."""
        self._guess: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None = None
        self.last = None
        self.history = []

    def initial_internal(self, qd0: np.ndarray | None = None) -> np.ndarray:
        """Called once at the start of every run: resets the warm start, no states."""
        self.reset()
        return np.zeros(0)

    def goal_offsets(self, z: np.ndarray) -> np.ndarray:
        return np.zeros(self.cell.n_dof)

    def supervise(self, t: float, state: State, out: ControlOutput, z: np.ndarray
                  ) -> tuple[np.ndarray, list[str]]:
        return z, []

    # --- solving ----------------------------------------------------------------------------
    def _cold_guess(self, x0: np.ndarray) -> np.ndarray:
        n = self.cell.n_dof
        block = np.concatenate([np.zeros(n), x0[:n], np.zeros(n)])
        return np.tile(block, self.horizon)

    def solve(self, state: State) -> MpcSolution:
        """Solve the program from ``state`` (reads nothing else of the robot; the previous
        plan only seeds the solver)."""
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
        # a plan is used when it keeps its constraints, whatever made IPOPT stop: at its
        # iteration cap a feasible iterate is a safe (if not optimal) plan, and
        # "Solved_To_Acceptable_Level" alone allows violations of up to 1e-2
        feasible = finite and viol <= self.accept_violation
        blocks = wv.reshape(H, 3 * n)
        U = blocks[:, :n]
        X = np.vstack([x0, blocks[:, n:]])
        phi = np.sqrt(np.maximum(np.array([np.asarray(self._dist2(xk)).ravel()
                                           for xk in X]), 0.0)).reshape(H + 1, c.n_pairs)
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
        """Solve from ``state`` and return the first input of the plan as ``u`` (``branch``,
        ``d`` and ``w_given`` are accepted for the protocol and ignored)."""
        c = self.cell
        n, P = c.n_dof, c.n_pairs
        if state.q.shape != (n,) or state.phi.shape != (P,):
            raise InputError(f"state does not fit this controller's cell ({n} joints, "
                             f"{P} pairs)")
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
