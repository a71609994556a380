"""The CBF-QP safety filter (coavoid.control.cbf_qp.controller): safety and convergence on the paper
example with every solver, the nominal torque untouched when no row is active, the rows
against finite differences along the plant, the three solvers on the same QPs, infeasible
problems ending a run cleanly, the schema through the command line, and the certificate's
Vdot against the numerical derivative of V."""

from __future__ import annotations

import dataclasses
import json
import math
from pathlib import Path

import numpy as np
import pytest

from coavoid.control.cbf_qp.controller import QP_SOLVERS, CbfQpController
from coavoid.control.cooperative.controller import CooperativeController
from coavoid.errors import InputError
from coavoid.model.cell import Cell, State
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import Setup, build
from coavoid.sim.metrics import SPEC_KEYS, compute_metrics
from coavoid.sim.simulate import SimulationResult, block_solve, simulate
from conftest import run_cli


@pytest.fixture(scope="module")
def paper() -> Setup:
    return build(load_scenario("paper-dual-2dof").replace(controller={"kind": "cbf-qp"}))


@pytest.fixture(scope="module")
def paper_runs(paper: Setup) -> dict[str, tuple[SimulationResult, CbfQpController]]:
    """The whole paper example (8 s, 1 ms RK4) under the filter, once per solver."""
    runs = {}
    for solver in QP_SOLVERS:
        ctrl = make(paper, qp_solver=solver)
        runs[solver] = (simulate(paper.cell, ctrl, paper.q0, paper.qd0, duration=8.0,
                                 dt=1e-3), ctrl)
    return runs


@pytest.fixture(scope="module")
def pandas() -> Setup:
    return build(load_scenario("two-pandas-crossing"))


@pytest.fixture(scope="module")
def panda_states(pandas: Setup) -> list[State]:
    """States of the two Pandas while the filter is engaged (a 1 mm margin keeps the run
    off the barrier), every 20 ms from the first active row on."""
    ctrl = make(pandas, margin=1e-3)
    res = simulate(pandas.cell, ctrl, pandas.q0, pandas.qd0, duration=0.5, dt=1e-3)
    assert res.status == "ok", res.message
    active = np.nonzero(np.any(res.u_a != 0.0, axis=1))[0]
    assert active.size > 50
    return [pandas.cell.state(res.q[k], res.qd[k]) for k in active[::20]]


def make(setup: Setup, **kw: object) -> CbfQpController:
    return CbfQpController(cell=setup.cell, q_goal=setup.q_goal, gains=setup.controller.gains,
                           **kw)  # type: ignore[arg-type]


def engaged_states(res: SimulationResult, cell: Cell, every: int = 1) -> list[State]:
    rows = np.nonzero(np.any(res.u_a != 0.0, axis=1))[0][::every]
    return [cell.state(res.q[k], res.qd[k]) for k in rows]


# --- safety, convergence, nominal torque ----------------------------------------------------

@pytest.mark.parametrize("solver", QP_SOLVERS)
def test_paper_example_is_safe_and_converges_with_every_solver(paper_runs, solver: str,
                                                               paper: Setup) -> None:
    res, ctrl = paper_runs[solver]
    m = compute_metrics(res)
    assert res.status == "ok", res.message
    assert np.all(res.phi > paper.cell.r)  # h >= 0 throughout
    assert m["converged"] and m["final_error"] < 1e-6
    assert ctrl.stats["solves"] > 100 and ctrl.stats["failed"] == 0
    assert ctrl.stats["psi1_negative"] == 0  # the pair enters R slowly enough for alpha1
    # the barrier is active for a short stretch only, before the closest approach
    assert 0.0 < m["avoidance_active_fraction"] < 0.05
    assert 0.10 < m["min_distance"] < 0.2


def test_the_solvers_give_the_same_paper_run(paper_runs) -> None:
    ref, _ = paper_runs["daqp"]
    for solver in QP_SOLVERS[1:]:
        res, _ = paper_runs[solver]
        assert res.t.shape == ref.t.shape
        np.testing.assert_allclose(res.q, ref.q, rtol=0, atol=1e-6)
        assert abs(res.phi.min() - ref.phi.min()) < 1e-8


def test_nominal_torque_is_returned_bit_for_bit_when_no_row_is_active(paper: Setup,
                                                                      paper_runs) -> None:
    res, _ = paper_runs["daqp"]
    cell = paper.cell
    none = CooperativeController(cell=cell, kind="none", q_goal=paper.q_goal,
                                 gains=paper.controller.gains)
    inside = np.nonzero((res.phi[:, 0] < cell.R[0]) & np.all(res.u_a == 0.0, axis=1))[0]
    outside = np.nonzero(res.phi[:, 0] >= cell.R[0])[0]
    assert inside.size > 10 and outside.size > 10
    for solver in QP_SOLVERS:
        ctrl = make(paper, qp_solver=solver)
        for k in np.concatenate([inside[::7], outside[::400]]):
            st = cell.state(res.q[k], res.qd[k])
            out = ctrl(st)
            k_v = np.array([g.k_v for g in paper.controller.gains]).repeat(2)
            u_nom = out.u_o - k_v * st.qd
            assert np.array_equal(out.u, u_nom)  # bit for bit
            assert np.array_equal(out.u, none(st, none.initial_internal()).u)
            assert not np.any(out.u_a) and out.feasible and "skipped" in out.info
        assert ctrl.stats["solves"] == 0


def test_torque_limit_holds_and_clips_the_nominal_torque(paper: Setup) -> None:
    ctrl = make(paper, torque_limit=np.array([300.0, 200.0, 300.0, 200.0]))
    res = simulate(paper.cell, ctrl, paper.q0, paper.qd0, duration=0.3, dt=1e-3)
    assert res.status == "ok" and np.all(res.phi > paper.cell.r)
    assert np.all(np.abs(res.u) <= np.array([300.0, 200.0, 300.0, 200.0]) + 1e-6)
    st = paper.cell.state(paper.q0, paper.qd0)  # far apart: the box alone, u = clip(u_nom)
    out = ctrl(st)
    np.testing.assert_allclose(out.u, np.clip(out.u_o, [-300, -200, -300, -200],
                                              [300, 200, 300, 200]), atol=1e-6)


# --- the rows --------------------------------------------------------------------------

def rk4_plant(cell: Cell, q: np.ndarray, qd: np.ndarray, u: np.ndarray, tau: float
              ) -> tuple[np.ndarray, np.ndarray]:
    """One RK4 step of ``M qdd + h = u`` (gravity compensated) with ``u`` held."""
    def f(x: np.ndarray) -> np.ndarray:
        n = cell.n_dof
        st = cell.state(x[:n], x[n:])
        return np.concatenate((x[n:], block_solve(st.M, u - st.h, cell.offsets)))
    x = np.concatenate((q, qd))
    k1 = f(x)
    k2 = f(x + 0.5 * tau * k1)
    k3 = f(x + 0.5 * tau * k2)
    k4 = f(x + tau * k3)
    x = x + tau / 6.0 * (k1 + 2 * k2 + 2 * k3 + k4)
    return x[:cell.n_dof], x[cell.n_dof:]


def check_rows(ctrl: CbfQpController, st: State, rng: np.random.Generator,
               tau: float, rtol: float) -> int:
    """The rows' phiddot (g M^-1 (u - h) + gdot qd, at a random torque u) against the
    central difference of phidot along the plant with u held; and the normalised QP rows
    ``a_k (u - u_nom) - c_k = psi2_k(u) / |g_k M^-1|``."""
    cell = ctrl.cell
    p = ctrl.problem(st)
    if p.rows.size == 0:
        return 0
    u = p.u_nom + rng.normal(scale=20.0, size=cell.n_dof)
    q_p, qd_p = rk4_plant(cell, st.q, st.qd, u, tau)
    q_m, qd_m = rk4_plant(cell, st.q, st.qd, u, -tau)
    numeric = (cell.state(q_p, qd_p).phidot - cell.state(q_m, qd_m).phidot)[p.rows] / (2 * tau)
    Minv = np.linalg.inv(st.M)
    curv = ctrl.curvature_terms(st, p.rows)
    g = st.grad[p.rows]
    predicted = g @ Minv @ (u - st.h) + curv
    scale = np.abs(g @ Minv @ (u - st.h)) + np.abs(curv) + 1.0
    assert np.all(np.abs(predicted - numeric) <= rtol * scale), (predicted, numeric)
    a1, a2 = ctrl.alpha1, ctrl.alpha2
    psi2 = predicted + (a1 + a2) * st.phidot[p.rows] \
        + a1 * a2 * (st.phi[p.rows] - cell.r[p.rows] - ctrl.margin)
    norms = np.linalg.norm(g @ Minv, axis=1)
    np.testing.assert_allclose((p.A @ (u - p.u_nom) - p.c) * norms, psi2, rtol=1e-9,
                               atol=1e-9 * float(np.abs(psi2).max()))
    return int(p.rows.size)


def test_paper_rows_match_finite_differences_along_the_plant(paper: Setup, paper_runs) -> None:
    rng = np.random.default_rng(11)
    res, _ = paper_runs["daqp"]
    ctrl = make(paper)
    cell = paper.cell
    inside = np.nonzero(res.phi[:, 0] < cell.R[0])[0]
    states = [cell.state(res.q[k], res.qd[k]) for k in inside[::15]]
    # and random states around them, inside R
    for st in states[:10]:
        q = st.q + rng.normal(scale=0.05, size=4)
        s2 = cell.state(q, rng.normal(scale=3.0, size=4))
        if s2.phi[0] < cell.R[0]:
            states.append(s2)
    assert sum(check_rows(ctrl, st, rng, 1e-6, 1e-6) for st in states) > 20


def test_panda_capsule_rows_match_finite_differences_along_the_plant(pandas: Setup,
                                                                    panda_states) -> None:
    rng = np.random.default_rng(5)
    ctrl = make(pandas, margin=1e-3)
    assert not ctrl._analytic
    n = sum(check_rows(ctrl, st, rng, 1e-5, 1e-4) for st in panda_states)
    assert n > 50


def test_analytic_and_central_curvature_agree(paper: Setup, paper_runs) -> None:
    res, _ = paper_runs["daqp"]
    analytic, central = make(paper, curvature="analytic"), make(paper, curvature="central")
    rng = np.random.default_rng(2)
    rows = np.array([0])
    for k in range(0, res.t.shape[0], 97):
        st = paper.cell.state(res.q[k], res.qd[k] + rng.normal(size=4))
        a, c = analytic.curvature_terms(st, rows), central.curvature_terms(st, rows)
        np.testing.assert_allclose(a, c, rtol=1e-6, atol=1e-6)
    st = paper.cell.state(res.q[0], np.zeros(4))
    assert central.curvature_terms(st, rows)[0] == 0.0 == analytic.curvature_terms(st, rows)[0]


# --- the solvers ----------------------------------------------------------------------------

@pytest.mark.parametrize("which", ["paper", "pandas"])
def test_the_three_solvers_agree_on_the_same_qp(which: str, paper: Setup, paper_runs,
                                                pandas: Setup, panda_states) -> None:
    setup = paper if which == "paper" else pandas
    res, _ = paper_runs["daqp"]
    states = engaged_states(res, paper.cell, 10) if which == "paper" else panda_states
    solved = 0
    for kw in ({}, {"weight": "inverse-inertia"},
               {"torque_limit": 2000.0 if which == "paper" else 60.0}):
        extra = {} if which == "paper" else {"margin": 1e-3}
        ctrls = {s: make(setup, qp_solver=s, **kw, **extra) for s in QP_SOLVERS}
        for st in states:
            p = ctrls["daqp"].problem(st)
            if p.slack:
                continue
            out = {s: c.solve(p) for s, c in ctrls.items()}
            if not out["daqp"].ok:
                assert not any(r.ok for r in out.values()), {s: r.status for s, r in out.items()}
                continue
            ref = out["daqp"].delta
            assert ref is not None
            scale = 1.0 + float(np.abs(ref).max())
            for s, r in out.items():
                assert r.ok and r.delta is not None, (s, r.status)
                np.testing.assert_allclose(r.delta, ref, rtol=0, atol=1e-5 * scale, err_msg=s)
                assert np.all(p.A @ r.delta >= p.c - 1e-6 * scale)
            solved += 1
    assert solved > 10


def test_infeasible_problem_ends_the_run_cleanly_with_every_solver(paper: Setup) -> None:
    """Tips sent towards each other at 3 m/s with 20 N m of torque: the barrier needs more
    braking than the limits allow."""
    cell = paper.cell
    g = cell.state(paper.q0, np.zeros(4)).grad[0]
    qd0 = -3.0 * g / np.linalg.norm(g)
    for solver in QP_SOLVERS:
        ctrl = make(paper, qp_solver=solver, torque_limit=20.0)
        res = simulate(cell, ctrl, paper.q0, qd0, duration=1.0, dt=1e-3)
        assert res.status == "infeasible", (solver, res.status, res.message)
        assert solver in res.message and ("infeasible" in res.message
                                          or "max_iter" in res.message), res.message
        assert 0.1 < res.t[-1] < 0.2 and np.all(res.phi > cell.r)
        m = compute_metrics(res)
        assert m["status"] == "infeasible" and not m["converged"]


def test_controller_refuses_bad_input(paper: Setup, pandas: Setup) -> None:
    for kw in ({"qp_solver": "gurobi"}, {"weight": "mass"}, {"curvature": "spline"},
               {"alpha1": 0.0}, {"alpha2": float("inf")}, {"torque_limit": -1.0},
               {"torque_limit": np.ones(3)}, {"margin": 0.5}, {"margin": -0.1},
               {"kp_reading": "eq12"}, {"q_goal": np.zeros(3)}, {"fd_step": 0.0}):
        with pytest.raises(InputError):
            kwargs = {"cell": paper.cell, "q_goal": paper.q_goal,
                      "gains": paper.controller.gains, **kw}
            CbfQpController(**kwargs)  # type: ignore[arg-type]
    make(pandas, curvature="analytic")  # capsules on compiled chains: exact curvature
    per_arm = Cell(pandas.cell.arms, pandas.cell.pairs, pandas.cell.capsules, compiled=False)
    with pytest.raises(InputError, match="analytic"):  # no exact curvature off compiled chains
        CbfQpController(cell=per_arm, q_goal=pandas.q_goal, gains=pandas.controller.gains,
                        curvature="analytic")
    with pytest.raises(InputError):
        make(paper)(pandas.cell.state(pandas.q0, pandas.qd0))


def test_non_finite_state_is_reported_as_divergence_not_infeasibility(paper: Setup) -> None:
    st = paper.cell.state(paper.q0, np.array([np.nan, 0.0, 0.0, 0.0]))
    out = make(paper)(st)
    assert out.feasible and not np.all(np.isfinite(out.u))


def test_overflowing_data_at_a_finite_state_are_reported_infeasible(paper: Setup) -> None:
    """Issue 13 item 6: at a finite but huge q (1e300 rad: V overflows) the filter found no
    torque yet said ``feasible=True``; now it says it is not, and why.  At 1e150 rad the
    data are finite and the filter answers as usual."""
    ctrl = make(paper)
    q = paper.q0.copy()
    q[0] = 1e300
    out = ctrl(paper.cell.state(q, np.zeros(4)))
    assert not out.feasible
    assert np.all(np.isnan(out.u)) and "not finite at this finite state" in out.info
    q[0] = 1e150
    out = ctrl(paper.cell.state(q, np.zeros(4)))
    assert out.feasible and np.all(np.isfinite(out.u)) and math.isfinite(out.V)


# --- the certificate ------------------------------------------------------------------------

def test_vdot_is_the_derivative_of_v_along_the_plant(paper: Setup, paper_runs) -> None:
    """Vdot = qd^T (u - u_o + d), checked against a central difference of V along the
    plant M qdd + h = u + d with u and d held."""
    res, _ = paper_runs["daqp"]
    cell = paper.cell
    ctrl = make(paper)
    rng = np.random.default_rng(4)
    tau = 1e-6
    checked = 0
    for k in np.concatenate([np.nonzero(np.any(res.u_a != 0, axis=1))[0][::9],
                             np.arange(0, 8000, 500)]):
        st = cell.state(res.q[k], res.qd[k])
        d = rng.normal(scale=5.0, size=4)
        for dist in (None, d):
            out = ctrl(st, d=dist)
            drive = out.u if dist is None else out.u + dist
            q_p, qd_p = rk4_plant(cell, st.q, st.qd, drive, tau)
            q_m, qd_m = rk4_plant(cell, st.q, st.qd, drive, -tau)
            V_p = ctrl.problem(cell.state(q_p, qd_p)).V
            V_m = ctrl.problem(cell.state(q_m, qd_m)).V
            numeric = (V_p - V_m) / (2 * tau)
            assert abs(numeric - out.Vdot) <= 1e-5 * (abs(out.Vdot) + abs(out.V) * 1e-3 + 1.0)
            checked += 1
    assert checked > 20
    # the logged certificate: V only falls in this run (the correction does no positive work)
    assert np.max(np.diff(res.V)) <= 1e-9 * res.V[0]


# --- scenarios and the command line ------------------------------------------------------

def test_cli_run_writes_every_spec_metric(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = run_cli("run", "paper-dual-2dof", "--controller", "cbf-qp", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    m = json.loads((out / "metrics.json").read_text())
    assert all(k in m for k in SPEC_KEYS)
    assert m["status"] == "ok" and m["controller"] == "cbf-qp" and not m["collided"]
    assert m["converged"] and m["step_time_us"] > 0


@pytest.mark.parametrize(("setting", "field"), [
    ("controller.cbf_alpha1=-1.0", "controller.cbf_alpha1"),
    ("controller.cbf_alpha2=0", "controller.cbf_alpha2"),
    ('controller.qp_solver="cplex"', "controller.qp_solver"),
    ("controller.torque_limit=0", "controller.torque_limit"),
    ("controller.cbf_margin=0.6", "controller.cbf_margin"),
])
def test_cli_refuses_bad_cbf_keys_in_one_line(tmp_path: Path, setting: str, field: str) -> None:
    proc = run_cli("run", "paper-dual-2dof", "--controller", "cbf-qp", "--set", setting,
                   "--out", str(tmp_path / "x"), "--no-figures")
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and field in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr and not (tmp_path / "x").exists()


def test_scenario_keys_reach_the_controller(paper: Setup) -> None:
    s = load_scenario("paper-dual-2dof").replace(controller={
        "kind": "cbf-qp", "cbf_alpha1": 30.0, "cbf_alpha2": 20.0, "qp_solver": "osqp",
        "torque_limit": 500.0, "cbf_margin": 0.01, "cbf_weight": "inverse-inertia"})
    s = s.replace(arms=(s.arms[0], dataclasses.replace(s.arms[1], torque_limit=math.inf)))
    ctrl = build(s).controller
    assert isinstance(ctrl, CbfQpController) and ctrl.kind == "cbf-qp"
    assert (ctrl.alpha1, ctrl.alpha2, ctrl.qp_solver, ctrl.margin, ctrl.weight) == (
        30.0, 20.0, "osqp", 0.01, "inverse-inertia")
    np.testing.assert_array_equal(ctrl._tau, [500.0, 500.0, math.inf, math.inf])
    assert ctrl.n_internal == 0 and ctrl.detour_step == 0.0
    st = paper.cell.state(paper.q0, paper.qd0)
    assert ctrl.supervise(0.0, st, ctrl(st), np.zeros(0))[1] == []
