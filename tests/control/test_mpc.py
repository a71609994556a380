"""Tests of the receding-horizon baseline (coavoid.control.mpc.controller) and of the CasADi form of
the planar model it predicts with (coavoid.model.arms.planar_symbolic)."""

from __future__ import annotations

import json
from pathlib import Path

import casadi as ca
import numpy as np
import pytest

from coavoid import PlanarArm
from coavoid.cli import main
from coavoid.control.cooperative.controller import READINGS
from coavoid.control.mpc.controller import REJECTED_STATUSES, MpcController
from coavoid.errors import InputError, ScenarioError
from coavoid.model.arms import planar_symbolic as sym
from coavoid.model.cell import Cell
from coavoid.scenarios import Scenario, load_scenario, parse_scenario
from coavoid.scenarios.build import Setup, build
from coavoid.sim.metrics import SPEC_KEYS, compute_metrics
from coavoid.sim.simulate import simulate
from conftest import run_refused

# --- the symbolic planar model ----------------------------------------------------------


def _random_arm(rng: np.random.Generator, n: int) -> PlanarArm:
    lengths = rng.uniform(0.3, 1.5, n)
    return PlanarArm(lengths=lengths, masses=rng.uniform(0.2, 3.0, n),
                     com=rng.uniform(0.0, 1.0, n) * lengths, inertias=rng.uniform(0.05, 2.0, n),
                     base=[rng.uniform(-1, 1), rng.uniform(-1, 1), rng.uniform(-np.pi, np.pi)],
                     gravity=rng.uniform(-10, 10, 2))


@pytest.mark.parametrize("n", [2, 3])
def test_symbolic_model_equals_the_compiled_one(n: int) -> None:
    """M, C qd, G and the end effector of the CasADi model agree with the numba kernels
    to 1e-10 at random states of random arms."""
    rng = np.random.default_rng(10 + n)
    for _ in range(4):
        arm = _random_arm(rng, n)
        q, qd, u = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("u", n)
        M = sym.mass_matrix(arm, q)
        f = ca.Function("f", [q, qd, u], [M, sym.coriolis_vector(arm, q, qd),
                                          sym.gravity_vector(arm, q), sym.end_effector(arm, q),
                                          sym.compensated_acceleration(arm, q, qd, u)])
        for _ in range(5):
            qv, qdv, uv = rng.uniform(-np.pi, np.pi, n), rng.normal(0, 3, n), rng.normal(0, 5, n)
            Ms, hs, Gs, ps, qdds = (np.asarray(v).reshape(-1) for v in f(qv, qdv, uv))
            Mn, hn, Gn = arm.dynamics(qv, qdv)
            pn, _ = arm.end_effector(qv)
            np.testing.assert_allclose(Ms.reshape(n, n, order="F"), Mn, rtol=0, atol=1e-10)
            np.testing.assert_allclose(hs, hn, rtol=0, atol=1e-10)
            np.testing.assert_allclose(Gs, Gn, rtol=0, atol=1e-10)
            np.testing.assert_allclose(ps, pn[:2], rtol=0, atol=1e-10)
            np.testing.assert_allclose(qdds, np.linalg.solve(Mn, uv - hn), rtol=0, atol=1e-9)


@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_recursive_coriolis_and_symbolic_parameters(n: int) -> None:
    """The recursive Newton-Euler ``C qd`` equals the compiled model's, and the model with
    the arm's numbers as symbolic inputs (SymbolicArm, as the MPC's blocks use it) gives
    the acceleration of the model with them as constants, to 1e-10."""
    rng = np.random.default_rng(20 + n)
    q, qd, u = ca.SX.sym("q", n), ca.SX.sym("qd", n), ca.SX.sym("u", n)
    generic = sym.SymbolicArm(n)
    acc = ca.Function("acc", [q, qd, u, generic.params],
                      [sym.compensated_acceleration(generic, q, qd, u, recursive=True)])
    for _ in range(4):
        arm = _random_arm(rng, n)
        f = ca.Function("f", [q, qd], [sym.coriolis_vector_recursive(arm, q, qd)])
        for _ in range(5):
            qv, qdv, uv = rng.uniform(-np.pi, np.pi, n), rng.normal(0, 3, n), rng.normal(0, 5, n)
            Mn, hn, _ = arm.dynamics(qv, qdv)
            np.testing.assert_allclose(np.asarray(f(qv, qdv)).ravel(), hn, rtol=0, atol=1e-10)
            qdd = np.asarray(acc(qv, qdv, uv, sym.arm_params(arm))).ravel()
            np.testing.assert_allclose(qdd, np.linalg.solve(Mn, uv - hn), rtol=0, atol=1e-9)


# --- the controller -----------------------------------------------------------------------

T_MPC = 0.01


def _mpc_scenario(**controller: object) -> Scenario:
    return load_scenario("paper-dual-2dof").replace(
        control_period=T_MPC, controller={"kind": "mpc", **controller})


@pytest.fixture(scope="module")
def paper_mpc() -> Setup:
    return build(_mpc_scenario())


@pytest.fixture(scope="module")
def engaged() -> tuple[np.ndarray, np.ndarray]:
    """A state of the paper example where the end effectors are 0.30 m apart and closing
    at 9.7 m/s: the state of the tracking law without avoidance (which collides at
    t = 0.096 s) at t = 0.07 s."""
    none = build(load_scenario("paper-dual-2dof").replace(controller={"kind": "none"}))
    res = none.simulate(duration=0.07)
    assert 0.25 < res.phi[-1, 0] < 0.35 and res.phidot[-1, 0] < -5.0
    return res.q[-1].copy(), res.qd[-1].copy()


def _plant_rk4(cell: Cell, x: np.ndarray, u: np.ndarray, T: float, steps: int) -> np.ndarray:
    """The plant of the simulator (compiled model, gravity compensated) under a held
    torque, integrated with ``steps`` RK4 steps: an independent check of the prediction."""
    n = cell.n_dof

    def f(y: np.ndarray) -> np.ndarray:
        st = cell.state(y[:n], y[n:])
        return np.concatenate([st.qd, np.linalg.solve(st.M, u - st.h)])

    h = T / steps
    for _ in range(steps):
        k1 = f(x)
        k2 = f(x + 0.5 * h * k1)
        k3 = f(x + 0.5 * h * k2)
        k4 = f(x + h * k3)
        x = x + h / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x


@pytest.mark.parametrize("torque_limit", [np.inf, 60.0])
def test_prediction_respects_its_constraints(paper_mpc: Setup, engaged, torque_limit: float
                                             ) -> None:
    """After a solve at an engaged state, every predicted node keeps phi >= r + margin
    (within IPOPT's tolerance), the constraint binds somewhere (the state is truly
    engaged), the torques stay in their box, and the predicted states are the plant's."""
    c = paper_mpc.cell
    ctrl = paper_mpc.controller
    assert isinstance(ctrl, MpcController)
    if np.isfinite(torque_limit):
        ctrl = MpcController(cell=c, q_goal=ctrl.q_goal, gains=ctrl.gains,
                             control_period=T_MPC, torque_limit=torque_limit)
    q, qd = engaged
    sol = ctrl.solve(c.state(q, qd))
    assert sol.feasible and sol.status == "Solve_Succeeded", sol.status
    bound = c.r[0] + ctrl.margin
    assert ctrl.margin > 0
    assert sol.phi.shape == (ctrl.horizon + 1, 1)
    assert np.all(sol.phi[1:] >= bound - 1e-6), sol.phi.ravel()
    assert np.min(sol.phi[1:]) < bound + 1e-5  # active: without it the ends would meet
    assert np.all(np.abs(sol.U) <= torque_limit + 1e-6)
    if np.isfinite(torque_limit):
        assert np.max(np.abs(sol.U)) > 0.99 * torque_limit  # the box binds too
    # distances recomputed from the predicted joint values with the compiled model
    for k in range(ctrl.horizon + 1):
        np.testing.assert_allclose(c.distances(sol.X[k, :c.n_dof]), sol.phi[k], atol=1e-12)
    # the prediction is the plant under the held input (one RK4 step of the model per
    # period against 20 steps of the compiled plant)
    for k in range(ctrl.horizon):
        x_next = _plant_rk4(c, sol.X[k], sol.U[k], T_MPC, 20)
        np.testing.assert_allclose(sol.X[k + 1], x_next, atol=1e-5)


def test_impossible_avoidance_is_reported_not_raised(paper_mpc: Setup, engaged) -> None:
    """With 1 N m per joint the closing arms cannot be stopped: the output says
    infeasible with IPOPT's status, and a run from there ends as 'infeasible'."""
    c = paper_mpc.cell
    base = paper_mpc.controller
    ctrl = MpcController(cell=c, q_goal=base.q_goal, gains=base.gains, control_period=T_MPC,
                         torque_limit=1.0)
    q, qd = engaged
    out = ctrl(c.state(q, qd))
    assert not out.feasible and "Infeasible" in out.info
    assert np.all(np.abs(out.u) <= 1.0 + 1e-6)
    res = simulate(c, ctrl, q, qd, duration=0.05, dt=1e-3, control_period=T_MPC)
    assert res.status == "infeasible" and "Infeasible" in res.message


def test_a_diverging_solve_is_not_used(paper_mpc: Setup) -> None:
    """Issue 13 item 6: at a huge measured q (1e150 rad) IPOPT stops at once with
    ``Diverging_Iterates`` and returns the cold guess, whose constraint violation is 0:
    that was reported ``feasible=True``.  A rejected status is never a plan."""
    ctrl = paper_mpc.controller
    q = paper_mpc.q0.copy()
    q[0] = 1e150
    out = ctrl(paper_mpc.cell.state(q, np.zeros(4)))
    assert ctrl.last is not None and ctrl.last.status in REJECTED_STATUSES
    assert ctrl.last.violation <= ctrl.accept_violation  # the violation alone would pass it
    assert not out.feasible and not ctrl.last.feasible
    assert "Diverging_Iterates" in out.info
    # the next solve starts cold, and from the start state it is a plan again
    out = ctrl(paper_mpc.cell.state(paper_mpc.q0, paper_mpc.qd0))
    assert out.feasible and ctrl.last.status not in REJECTED_STATUSES and not ctrl.last.warm


def test_output_and_certificate(paper_mpc: Setup, engaged) -> None:
    """V is the law's tracking potential + kinetic energy, Vdot its exact rate under the
    held torque (checked by finite differences along the plant), u_a = u - u_o."""
    c = paper_mpc.cell
    ctrl = paper_mpc.controller
    assert isinstance(ctrl, MpcController)
    assert ctrl.kind == "mpc" and ctrl.n_internal == 0 and ctrl.detour_step == 0.0
    q, qd = engaged
    z = ctrl.initial_internal(qd)
    assert z.shape == (0,)
    np.testing.assert_array_equal(ctrl.goal_offsets(z), np.zeros(c.n_dof))
    st = c.state(q, qd)
    out = ctrl(st, z)
    assert ctrl.supervise(0.0, st, out, z) == (z, [])
    assert out.feasible and "Solve_Succeeded" in out.info
    assert ctrl.last is not None
    np.testing.assert_array_equal(out.u, ctrl.last.U[0])
    np.testing.assert_allclose(out.u_a, out.u - out.u_o)
    assert out.W.shape == (c.n_pairs,) and not np.any(out.W)
    assert out.zdot.shape == (0,) and out.eps_amp.shape == (c.n_arms,)
    e = q - ctrl.q_goal
    k_p = ctrl.gains[0].k_p
    V_expected = 0.5 * k_p**2 * e @ e + 0.5 * qd @ st.M @ qd  # eq. 11 reading
    assert out.V == pytest.approx(V_expected, rel=1e-12)
    np.testing.assert_allclose(out.u_o, -k_p**2 * e - ctrl.gains[0].k_v * qd, rtol=1e-12)

    def V_at(x: np.ndarray) -> float:
        s = c.state(x[:c.n_dof], x[c.n_dof:])
        return float(ctrl(s).V)

    x = np.concatenate([q, qd])
    h = 1e-6
    fd = (V_at(_plant_rk4(c, x, out.u, h, 1)) - V_at(_plant_rk4(c, x, out.u, -h, 1))) / (2 * h)
    assert out.Vdot == pytest.approx(fd, rel=1e-6, abs=1e-3)


def test_short_closed_loop_run_is_safe(paper_mpc: Setup) -> None:
    """0.3 s of the paper example (the closest approach is near 0.1 s): safe, the error
    falls; every plan kept its constraints.  (Convergence needs ~0.7 s: see the slow test.)"""
    res = paper_mpc.simulate(duration=0.3)
    m = compute_metrics(res)
    assert res.status == "ok" and not m["collided"]
    assert m["min_distance"] > paper_mpc.cell.r[0] + 0.05
    err = np.linalg.norm(res.q - paper_mpc.q_goal, axis=1)
    assert err[-1] < 0.3 * err[0]
    ctrl = paper_mpc.controller
    assert isinstance(ctrl, MpcController)
    assert len(ctrl.history) == 31 and all(h[0] == "Solve_Succeeded" for h in ctrl.history)
    assert not ctrl.history[0][3] and all(h[3] for h in ctrl.history[1:])  # cold, then warm


def test_closed_loop_from_an_engaged_state_rides_the_constraint(paper_mpc: Setup, engaged
                                                                ) -> None:
    """From the closing state the constraint binds in closed loop: the distance comes
    down to r + margin and no further than the margin allows between control instants."""
    c = paper_mpc.cell
    q, qd = engaged
    res = simulate(c, paper_mpc.controller, q, qd, duration=0.1, dt=1e-3,
                   control_period=T_MPC)
    assert res.status == "ok"
    ctrl = paper_mpc.controller
    assert isinstance(ctrl, MpcController)
    bound = c.r[0] + ctrl.margin
    assert res.phi.min() < bound + 1e-3  # it came down to the constraint
    assert res.phi.min() > c.r[0] + 0.5 * ctrl.margin  # the margin held between instants
    assert np.all(res.phi[::10] >= bound - 1e-4)  # and at the control instants


def test_identical_runs_are_identical(paper_mpc: Setup) -> None:
    """The warm start is reset at the start of a run: the same controller object run twice,
    and a fresh one, give bit-identical trajectories."""
    a = paper_mpc.simulate(duration=0.1)
    b = paper_mpc.simulate(duration=0.1)
    fresh = build(_mpc_scenario()).simulate(duration=0.1)
    for other in (b, fresh):
        np.testing.assert_array_equal(a.q, other.q)
        np.testing.assert_array_equal(a.qd, other.qd)
        np.testing.assert_array_equal(a.u, other.u)


def test_warm_start_only_where_the_plan_predicted(paper_mpc: Setup, engaged) -> None:
    c = paper_mpc.cell
    ctrl = paper_mpc.controller
    assert isinstance(ctrl, MpcController)
    ctrl.reset()
    q, qd = engaged
    first = ctrl.solve(c.state(q, qd))
    x1 = first.X[1]
    assert ctrl.solve(c.state(x1[:c.n_dof], x1[c.n_dof:])).warm
    elsewhere = ctrl.solve(c.state(paper_mpc.q0, paper_mpc.qd0))
    assert not elsewhere.warm and elsewhere.feasible
    ctrl.reset()
    assert ctrl.last is None and ctrl.history == []


@pytest.mark.slow
def test_paper_example_under_mpc_is_safe_and_converges() -> None:
    """The whole 8 s paper example at T = 0.01 s, horizon 15 (docs/mpc.md)."""
    m = compute_metrics(build(_mpc_scenario()).simulate())
    assert m["status"] == "ok" and not m["collided"]
    assert m["converged"] and m["convergence_time"] < 1.5
    assert m["min_distance"] > 0.2


# --- the scenario schema and the command line ----------------------------------------------


REFUSALS = [
    ("no control_period", ["paper-dual-2dof", "--controller", "mpc"],
     ["control_period", "'mpc'"]),
    ("capsules", ["paper-dual-2dof", "--controller", "mpc", "--set", "control_period=0.01",
                  "--set", 'safety.geometry="capsules"'],
     ["mpc supports planar end-effector cells", "controller.kind"]),
    ("urdf", ["two-pandas-crossing", "--controller", "mpc", "--set", "control_period=0.01"],
     ["mpc supports planar end-effector cells"]),
    ("horizon 0", ["paper-dual-2dof", "--controller", "mpc", "--set", "control_period=0.01",
                   "--set", "controller.mpc_horizon=0"], ["controller.mpc_horizon", "integer"]),
    ("horizon 2.5", ["paper-dual-2dof", "--controller", "mpc", "--set", "control_period=0.01",
                     "--set", "controller.mpc_horizon=2.5"], ["controller.mpc_horizon"]),
    ("horizon bool", ["paper-dual-2dof", "--controller", "mpc", "--set",
                      "control_period=0.01", "--set", "controller.mpc_horizon=true"],
     ["controller.mpc_horizon"]),
    ("negative weight", ["paper-dual-2dof", "--controller", "mpc", "--set",
                         "control_period=0.01", "--set", "controller.mpc_torque_weight=-1.0"],
     ["controller.mpc_torque_weight", ">= 0"]),
    ("negative margin", ["paper-dual-2dof", "--controller", "mpc", "--set",
                         "control_period=0.01", "--set", "controller.mpc_margin=-0.01"],
     ["controller.mpc_margin"]),
    ("zero torque limit", ["paper-dual-2dof", "--controller", "mpc", "--set",
                           "control_period=0.01", "--set", "controller.torque_limit=0.0"],
     ["controller.torque_limit", "> 0"]),
    ("torque limit without mpc", ["paper-dual-2dof", "--set", "controller.torque_limit=50.0"],
     ["controller.torque_limit", "'mpc'"]),
]


@pytest.mark.parametrize("what,args,words", REFUSALS, ids=[r[0] for r in REFUSALS])
def test_cli_refusals(tmp_path: Path, capsys: pytest.CaptureFixture[str], what: str,
                      args: list[str], words: list[str]) -> None:
    err = run_refused(args, tmp_path, capsys)
    for w in words:
        assert w in err, (what, err)


def test_cli_run_writes_the_spec_metrics(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                         ) -> None:
    code = main(["run", "paper-dual-2dof", "--controller", "mpc", "--set", "control_period=0.01",
                 "--set", "duration=0.2", "--set", "controller.torque_limit=5000.0",
                 "--out", str(tmp_path), "--no-figures"])
    assert code == 0, capsys.readouterr().err
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert set(SPEC_KEYS) <= set(m)
    assert m["controller"] == "mpc" and m["status"] == "ok" and not m["collided"]
    assert m["step_time_us"] > 0 and m["max_torque"] <= 5000.0 + 1e-6
    scenario = json.loads((tmp_path / "scenario.json").read_text())
    assert scenario["control_period"] == 0.01
    assert scenario["controller"]["mpc_horizon"] == 15
    assert parse_scenario(scenario) == parse_scenario(scenario)  # the written keys parse


def test_schema_round_trip_keeps_the_mpc_keys() -> None:
    s = _mpc_scenario(mpc_horizon=7, mpc_torque_weight=0.5, mpc_margin=0.02,
                      torque_limit=80.0)
    again = parse_scenario(s.to_dict(), source=s.source)
    assert again == s and again.controller.mpc_horizon == 7
    assert isinstance(again.controller.mpc_horizon, int)
    with pytest.raises(ScenarioError, match="mpc_horizon"):
        _mpc_scenario(mpc_horizon=np.float64(3.0))


@pytest.mark.parametrize("reading", ["eq11", "section5"])
@pytest.mark.parametrize("mu_o", [np.inf, 30.0])
def test_potential_of_the_cost_is_the_laws(reading: str, mu_o: float) -> None:
    """The CasADi tracking potential equals the closed-form law's, saturated or not, and
    its gradient is minus the law's tracking torque."""
    from coavoid.control.cooperative.terms import tracking_potential, tracking_torque
    from coavoid.control.mpc.controller import _tracking_potential_expr

    code = READINGS[reading]
    e = ca.SX.sym("e", 2)
    P = _tracking_potential_expr(e, 100.0, mu_o, code)
    f = ca.Function("f", [e], [P, ca.gradient(P, e)])
    rng = np.random.default_rng(3)
    for scale in (1e-3, 0.1, 0.5, 2.0):
        ev = rng.normal(0, scale, 2)
        Pv, gv = (np.asarray(v).ravel() for v in f(ev))
        assert Pv[0] == pytest.approx(tracking_potential(ev, 100.0, mu_o, code), rel=1e-12)
        np.testing.assert_allclose(-gv, tracking_torque(ev, 100.0, mu_o, code), rtol=1e-10)


# --- the per-arm blocks against the inlined formulation -------------------------------------


def _three_arm_cell() -> tuple[Cell, np.ndarray, np.ndarray, np.ndarray]:
    """Three 3-link arms around a triangle, reaching across its centre (pairs 0.1 m)."""
    from coavoid import Pair

    arms, q0, goal = [], [], []
    for i in range(3):
        yaw = 2 * np.pi * i / 3
        base = [1.2 * np.cos(yaw), 1.2 * np.sin(yaw), yaw + np.pi]
        arms.append(PlanarArm(lengths=[0.5, 0.4, 0.3], masses=[2.0, 1.5, 1.0],
                              com=[0.25, 0.2, 0.15], inertias=[0.1, 0.05, 0.02], base=base,
                              gravity=(0.0, -9.81), name=f"a{i}"))
        q0 += [0.3, -0.4, 0.2]
        goal += [-0.2, 0.3, -0.1]
    pairs = [Pair(arm_i=i, arm_j=j, r=0.1, R=0.5, k_a=0.5, delta=0.1)
             for i, j in ((0, 1), (0, 2), (1, 2))]
    return Cell(arms, pairs), np.array(q0), np.zeros(9), np.array(goal)


def _same_plans(a: MpcController, b: MpcController, states: list[tuple[np.ndarray, np.ndarray]]
                ) -> None:
    for q, qd in states:
        sa, sb = a.solve(a.cell.state(q, qd)), b.solve(b.cell.state(q, qd))
        assert sa.status == sb.status and sa.warm == sb.warm
        assert abs(sa.iterations - sb.iterations) <= 1
        scale = np.max(np.abs(sa.U[0]))
        np.testing.assert_allclose(sb.U[0], sa.U[0], rtol=0, atol=1e-6 * scale)
        np.testing.assert_allclose(sb.X, sa.X, rtol=0, atol=1e-8)
        np.testing.assert_allclose(sb.phi, sa.phi, rtol=0, atol=1e-8)
        assert sb.cost == pytest.approx(sa.cost, rel=1e-9)


def test_blocks_give_the_inlined_programs_solution(paper_mpc: Setup, engaged) -> None:
    """The program built from per-arm blocks (compiled or not) is the inlined one: same
    first input to 1e-6 relative, same status, on the paper example (cold, engaged, then
    warm-started along the plan) and on a 3-arm cell of 3-link arms with saturated
    tracking."""
    c = paper_mpc.cell
    base = paper_mpc.controller
    assert isinstance(base, MpcController)

    def paper(codegen: str) -> MpcController:
        return MpcController(cell=c, q_goal=base.q_goal, gains=base.gains,
                             control_period=T_MPC, codegen=codegen)

    old, new = paper("inlined"), paper("auto")
    assert old.backend == "inlined" and new.backend in ("compiled", "virtual")
    q, qd = engaged
    first = old.solve(c.state(q, qd))
    x1 = first.X[1]
    old.reset()
    _same_plans(old, new, [(paper_mpc.q0, paper_mpc.qd0), (q, qd),
                           (x1[:c.n_dof], x1[c.n_dof:])])

    from coavoid.control.gains import ArmGains

    cell, q0, qd0, goal = _three_arm_cell()
    gains = tuple(ArmGains(k_p=10.0, mu_o=30.0, k_v=20.0) for _ in range(3))

    def cell3(codegen: str) -> MpcController:
        return MpcController(cell=cell, q_goal=goal, gains=gains, control_period=T_MPC,
                             horizon=10, codegen=codegen)

    old3, new3 = cell3("inlined"), cell3("auto")
    s0 = old3.solve(cell.state(q0, qd0))
    assert s0.feasible
    x1 = s0.X[1]
    old3.reset()
    _same_plans(old3, new3, [(q0, qd0), (x1[:9], x1[9:])])


def test_the_virtual_machine_backend_without_a_compiler(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path, paper_mpc: Setup, engaged) -> None:
    """Without a C compiler, or with COAVOID_MPC_COMPILE=0, or codegen = "never", the
    same blocks run in CasADi's virtual machine and give the compiled path's plan; a
    compiler that fails falls back with a warning."""
    from coavoid.control.mpc import blocks as mpc_blocks

    c = paper_mpc.cell
    base = paper_mpc.controller
    assert isinstance(base, MpcController)

    def make(**kw: object) -> MpcController:
        return MpcController(cell=c, q_goal=base.q_goal, gains=base.gains,
                             control_period=T_MPC, **kw)  # type: ignore[arg-type]

    assert make(codegen="never").backend == "virtual"
    monkeypatch.delenv("COAVOID_MPC_COMPILE", raising=False)
    with monkeypatch.context() as m:
        m.setenv("COAVOID_MPC_COMPILE", "0")
        assert make().backend == "virtual"
    with monkeypatch.context() as m:
        m.setattr(mpc_blocks, "compiler", lambda: None)
        m.setattr(mpc_blocks, "_CACHE", {})
        virtual = make()
        assert virtual.backend == "virtual" and virtual.compile_s == 0.0
    with monkeypatch.context() as m, pytest.warns(RuntimeWarning, match="virtual machine"):
        m.setattr(mpc_blocks, "compiler", lambda: "false")  # a "compiler" that fails
        m.setattr(mpc_blocks, "_CACHE", {})
        m.setenv("COAVOID_CACHE_DIR", str(tmp_path))
        assert make().backend == "virtual"
    with pytest.raises(InputError, match="codegen"):
        make(codegen="sometimes")
    q, qd = engaged
    _same_plans(base, virtual, [(q, qd)])


@pytest.mark.skipif(__import__("coavoid.control.mpc.blocks", fromlist=["x"]).compiler()
                    is None, reason="no C compiler")
def test_compiled_library_cache(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The library is named by the code's hash, built once (a second build finds it) and
    renamed into place complete (no temporary left behind)."""
    from coavoid.control.mpc import blocks as mpc_blocks

    monkeypatch.setenv("COAVOID_CACHE_DIR", str(tmp_path / "cache"))
    x = ca.SX.sym("x", 2)
    f = ca.Function("coavoid_test_f", [x], [ca.sin(x) * x[0]])
    cc = mpc_blocks.compiler()
    assert cc is not None
    lib, spent = mpc_blocks._build_library((f,), "coavoid_test", cc)
    assert spent > 0 and lib.parent == tmp_path / "cache" / "casadi" and lib.is_file()
    assert ca.CasadiMeta.version().replace(".", "_") in lib.name
    again, spent2 = mpc_blocks._build_library((f,), "coavoid_test", cc)
    assert again == lib and spent2 == 0.0
    assert [p.name for p in lib.parent.iterdir()] == [lib.name]
    ext = ca.external("coavoid_test_f", str(lib))
    np.testing.assert_allclose(np.asarray(ext([0.3, 2.0])).ravel(),
                               np.asarray(f([0.3, 2.0])).ravel(), rtol=1e-15)
    g = ca.Function("coavoid_test_f", [x], [ca.cos(x)])
    other, _ = mpc_blocks._build_library((g,), "coavoid_test", cc)
    assert other != lib  # other code, other file
