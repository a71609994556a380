"""URDF arms and link capsules in a scenario: building, refusals, and the two-Panda
crossing (collides without avoidance; the cooperative law keeps it safe, and the detour
supervisor ends its true local minimum)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from coavoid.cli import main
from coavoid.scenarios import Scenario, load_scenario
from coavoid.scenarios.build import build
from coavoid.sim.metrics import compute_metrics

NONE = {"kind": "none", "mu_eps": 0.0, "detour_step": 0.0}
"""Controller keys for "no avoidance": the perturbation and detours off as well."""


@pytest.fixture(scope="module")
def pandas() -> Scenario:
    return load_scenario("two-pandas-crossing")


def test_two_pandas_cell(pandas: Scenario) -> None:
    setup = build(pandas)
    cell = setup.cell
    assert [a.n_dof for a in cell.arms] == [7, 7] and cell.n_dof == 14
    # one fitted capsule per body that has collision geometry, fixed-fixed pairs pruned
    assert all(len(c) == 8 for c in cell.capsules)
    assert cell.n_pairs < 64
    assert not any(p.prim_i >= 0 and p.prim_j >= 0 and cell.capsules[p.arm_i][p.prim_i].body == 0
                   and cell.capsules[p.arm_j][p.prim_j].body == 0 for p in cell.pairs)
    st = cell.state(setup.q0, setup.qd0)
    assert st.phi.min() > pandas.safety.R  # a safe start, all pairs outside R
    # pair gradients through the URDF kinematics agree with finite differences
    q = setup.q0 + np.linspace(-0.3, 0.3, 14)
    st = cell.state(q, np.zeros(14))
    eps = 1e-6
    for k in np.nonzero(st.narrow)[0][:6]:
        for j in range(14):
            dq = np.zeros(14)
            dq[j] = eps
            fd = (cell.state(q + dq, np.zeros(14)).phi[k]
                  - cell.state(q - dq, np.zeros(14)).phi[k]) / (2 * eps)
            assert abs(fd - st.grad[k, j]) < 1e-6


def test_two_pandas_collide_without_avoidance(pandas: Scenario) -> None:
    m = compute_metrics(build(pandas.replace(controller=NONE)).simulate(duration=2.0))
    assert m["status"] == "collision" and m["collided"]


def test_two_pandas_safe_and_certified(pandas: Scenario) -> None:
    """The first 3 s (the approach and the stall): no collision, V never rises beyond the
    RK4 error (relative 1e-6 of V(0))."""
    res = build(pandas.replace(controller=dict(mu_eps=0.0, detour_step=0.0))).simulate(duration=3.0)
    m = compute_metrics(res)
    # V rises beyond rtol V(0) under RK4: uncertified (issue 13, item 2)
    assert m["status"] == "uncertified" and not m["collided"]
    assert m["min_distance"] > pandas.safety.r
    assert m["lyapunov_max_increase"] <= 1e-6 * m["lyapunov_initial"]
    assert m["final_error"] > 0.5  # stalled short of the goals


@pytest.mark.slow
def test_two_pandas_detour_ends_the_local_minimum(pandas: Scenario) -> None:
    plain = compute_metrics(
        build(pandas.replace(controller=dict(mu_eps=10.0, detour_step=0.0))).simulate())
    # 0.25 ms: near the stiff barrier the RK4 error lets V rise by 6e-6 V(0) at 1 ms and
    # 2e-6 at 0.5 ms (measured, shrinking about 3x per halving); 7e-7 at 0.25 ms
    full = compute_metrics(build(pandas).simulate(dt=2.5e-4))
    assert not plain["converged"] and plain["final_error"] > 0.5  # workless: stays stuck
    assert full["converged"] and not full["collided"] and full["goal_switches"] >= 1
    assert full["lyapunov_max_increase_between_switches"] <= 1e-6 * full["lyapunov_initial"]


def _panda_text(**edits: str) -> str:
    from coavoid.scenarios import builtin_scenarios

    text = builtin_scenarios()["two-pandas-crossing"].read_text()
    for old, new in edits.items():
        assert old in text
        text = text.replace(old, new, 1)
    return text


@pytest.mark.parametrize(("old", "new", "words"), [
    ('model = "urdf:panda"', 'model = "urdf:pandaa"', ["arms[0].model", "panda", "ur5"]),
    ('model = "urdf:panda"', 'model = "urdf:/no/such/robot.urdf"', ["arms[0].model",
                                                                     "/no/such/robot.urdf"]),
    ("q_goal = [-0.8, 0.3, 0.0, -1.8, 0.0, 2.1, 0.8]",
     "q_goal = [-0.8, 0.3, 0.0, -0.01, 0.0, 2.1, 0.8]", ["arms[0].q_goal", "panda_joint4",
                                                         "limits"]),
    ("q0 = [0.8, 0.3, 0.0, -1.8, 0.0, 2.1, 0.8]", "q0 = [0.8, 0.3, 0.0, -1.8, 0.0, 2.1]",
     ["arms[0]"]),
    ("detour_step = 0.6 ", "detour_step = -1.0 ", ["controller.detour_step"]),
])
def test_refusals(tmp_path: Path, capsys: pytest.CaptureFixture[str], old: str, new: str,
                  words: list[str]) -> None:
    path = tmp_path / "s.toml"
    path.write_text(_panda_text(**{old: new}))
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    for w in words:
        assert w in err, err


def test_detour_supervisor_moves_and_restores_the_goal(pandas: Scenario) -> None:
    setup = build(pandas)
    ctrl = setup.controller
    cell = setup.cell
    res = setup.simulate(duration=3.0)  # stalled by now
    q, qd = res.q[-1], res.qd[-1]
    st = cell.state(q, qd)
    z = ctrl.initial_internal(qd)
    for a in range(cell.n_arms):  # a saturated stall timer on every arm
        z[ctrl._zb(a) + cell.arms[a].n_dof] = 2.0 * ctrl.gains[a].stall_dwell
    out = ctrl(st, z)
    z1, events = ctrl.supervise(3.0, st, out, z)
    # turns: the two arms are engaged with each other, so only the first one detours
    assert events == [f"detour-start:{cell.labels[0]}"]
    offsets = ctrl.goal_offsets(z1)
    moved = [a for a, s in enumerate(cell.slices) if np.any(offsets[s] != 0)]
    assert moved == [0]
    for a in moved:
        s = cell.slices[a]
        target = setup.q_goal[s] + offsets[s]
        assert np.linalg.norm(target - q[s]) <= pandas.controller.detour_step + 1e-12
        assert np.all(target >= cell.arms[a].lower) and np.all(target <= cell.arms[a].upper)
    # the tracking error the law sees is towards the detour target
    out1 = ctrl(st, z1)
    assert not np.allclose(out1.u_o, out.u_o)
    # past the timeout arm 0's goal is restored, and the waiting arm takes its turn
    z2, events2 = ctrl.supervise(3.0 + pandas.controller.detour_timeout + 0.1, st, out1, z1)
    assert events2 == [f"detour-end:{cell.labels[0]}:timeout",
                       f"detour-start:{cell.labels[1]}"]
    off2 = ctrl.goal_offsets(z2)
    assert np.all(off2[cell.slices[0]] == 0) and np.any(off2[cell.slices[1]] != 0)


def test_broad_phase_changes_nothing_that_matters(pandas: Scenario) -> None:
    """Culled pairs get a lower bound above R and zero rows; the torques are identical and
    every distance at or below R is exact."""
    from coavoid.model.cell import Cell

    setup = build(pandas)
    cell = setup.cell
    off = Cell(cell.arms, cell.pairs, cell.capsules, broad_phase=False)
    res = setup.simulate(duration=1.0)
    for k in (0, 400, 999):
        q, qd = res.q[k], res.qd[k]
        a, b = cell.state(q, qd), off.state(q, qd)
        assert b.narrow is not None and bool(b.narrow.all())
        exact = b.phi <= cell.R
        np.testing.assert_array_equal(a.phi[exact], b.phi[exact])
        assert np.all(a.phi[~a.narrow] > cell.R[~a.narrow])
        assert np.all(a.phi[~a.narrow] <= b.phi[~a.narrow] + 1e-12)  # a lower bound
        z = setup.controller.initial_internal(qd)
        np.testing.assert_allclose(setup.controller(a, z).u, setup.controller(b, z).u,
                                   rtol=0, atol=1e-12)


def test_spatial_figures(tmp_path: Path, pandas: Scenario) -> None:
    from coavoid.output.plots import run_figures

    res = build(pandas).simulate(duration=0.3)
    files = run_figures(res, tmp_path, "pandas")
    names = {f.name for f in files}
    assert {"snapshots.png", "paths.png", "distance.png", "joint_angles.png"} <= names
    assert all(f.stat().st_size > 5000 for f in files)


@pytest.mark.parametrize("name", ["three-arms-mixed", "four-planar-3link"])
def test_multi_arm_cells_collide_without_avoidance_and_are_safe_with_it(name: str) -> None:
    s = load_scenario(name)
    none = compute_metrics(build(s.replace(controller=NONE)).simulate(duration=1.0))
    assert none["status"] == "collision"
    # 0.5 ms: at 1 ms the RK4 error where W switches lets V rise by 6e-6 V(0) in the
    # four-arm jam (measured); at 0.5 ms by 2e-7 V(0)
    coop = compute_metrics(build(s).simulate(duration=1.5, dt=5e-4))
    # V rises beyond rtol V(0) under RK4: uncertified (issue 13, item 2)
    assert coop["status"] == ("uncertified" if name == "four-planar-3link" else "ok")
    assert not coop["collided"]
    assert coop["min_distance"] > s.safety.r
    assert coop["lyapunov_max_increase_between_switches"] <= 1e-6 * coop["lyapunov_initial"]


@pytest.mark.parametrize("robot", ["panda", "ur5", "xarm7"])
def test_fitted_capsules_contain_every_collision_vertex(robot: str) -> None:
    """Each body's capsule (fitted by the scenario builder) encloses every vertex of that
    body's URDF collision geometry."""
    from coavoid.model.arms.urdf import UrdfArm
    from coavoid.model.geometry.capsules import segment_segment
    from coavoid.scenarios.build import _capsules
    from coavoid.scenarios.schema import ArmSpec, SafetySpec

    arm = UrdfArm(source=robot)
    spec = ArmSpec(model=f"urdf:{robot}", q0=(0.0,) * arm.n_dof, q_goal=(0.0,) * arm.n_dof)
    caps = {c.body: c for c in _capsules(arm, spec, SafetySpec(r=0.01, R=0.1,
                                                               geometry="capsules"), 0)}
    checked = 0
    for body, verts, _name in arm.collision_vertices():
        cap = caps[int(body)]
        a, b = np.asarray(cap.a), np.asarray(cap.b)
        for v in np.asarray(verts):
            d = segment_segment(v, v, a, b)[0]
            assert d <= cap.radius + 1e-9, (robot, body, d, cap.radius)
            checked += 1
    assert checked > 100


def test_three_arms_converge_with_per_joint_damping() -> None:
    s = load_scenario("three-arms-mixed")
    assert s.arms[2].kv_joints  # the xArm7 has per-joint damping
    m = compute_metrics(build(s).simulate())
    assert m["status"] == "ok" and not m["collided"] and m["min_distance"] > s.safety.r
    assert m["converged"] and m["convergence_time"] < s.duration
    assert m["lyapunov_max_increase_between_switches"] <= 1e-6 * m["lyapunov_initial"]


def test_per_joint_damping_enters_torque_and_certificate() -> None:
    from coavoid import ArmGains, Cell, CooperativeController, InputError, Pair, PlanarArm

    arms = [PlanarArm(lengths=[1.0, 1.0], name="a"),
            PlanarArm(lengths=[1.0, 1.0], base=[0.3, 0.0], name="b")]
    cell = Cell(arms, [Pair(arm_i=0, arm_j=1, r=0.1, R=0.6, k_a=0.5, delta=0.1)])
    kv = (3.0, 0.5)
    ctrl = CooperativeController(cell=cell, kind="none", q_goal=np.zeros(4),
                      gains=(ArmGains(k_p=2.0, k_v_joints=kv), ArmGains(k_p=2.0, k_v=1.5)))
    q, qd = np.array([2.0, 1.5, 1.0, 2.3]), np.array([0.3, -0.7, 0.2, 0.4])
    out = ctrl(cell.state(q, qd))
    K = np.array([*kv, 1.5, 1.5])
    np.testing.assert_allclose(out.u - out.u_o, -K * qd, rtol=1e-14)
    np.testing.assert_allclose(out.Vdot, -np.sum(K * qd * qd), rtol=1e-14)
    with pytest.raises(InputError):
        CooperativeController(cell=cell, kind="none", q_goal=np.zeros(4),
                   gains=(ArmGains(k_v_joints=(1.0,)), ArmGains()))


def _folding_arm(broad_phase: bool = True):  # noqa: ANN202
    from coavoid import Cell, Pair, PlanarArm
    from coavoid.model.cell import Capsule

    arm = PlanarArm(lengths=[0.5, 0.4, 0.4, 0.3], gravity=(0.0, 0.0), name="folder")
    caps = [Capsule(body=b, a=tuple(a), b=tuple(e), radius=r, name=f"l{b}")
            for b, a, e, r in arm.link_capsules(0.03)]
    pairs = [Pair(arm_i=0, arm_j=0, prim_i=i, prim_j=j, r=0.01, R=0.15, k_a=0.5, delta=0.1)
             for i in range(4) for j in range(i + 2, 4)]
    return Cell([arm], pairs, [caps], broad_phase=broad_phase)


def test_self_collision_rows_match_finite_differences() -> None:
    from conftest import central_fd

    cell = _folding_arm(broad_phase=False)  # exact rows for every pair
    rng = np.random.default_rng(5)
    for _ in range(20):
        q = rng.uniform(-2.5, 2.5, size=cell.n_dof)
        st = cell.state(q, rng.normal(size=cell.n_dof))
        ok = st.phi > 0.02  # away from contact, where phi is smooth
        fd = central_fd(lambda x: cell.distances(x), q, h=1e-6)
        np.testing.assert_allclose(st.grad[ok], fd[ok], atol=1e-6)
        np.testing.assert_allclose(st.phidot, st.grad @ st.qd, rtol=1e-12, atol=1e-12)


def test_self_collision_pairs_keep_the_certificate() -> None:
    """An arm told to fold onto itself: without avoidance its links collide; with the
    cooperative law over its own link pairs they stay apart and V does not rise (beyond
    RK4 error at the barrier)."""
    from coavoid import ArmGains, CooperativeController, simulate

    cell = _folding_arm()
    q0, goal = np.array([0.0, 0.3, 0.3, 0.3]), np.array([0.0, 2.4, 2.4, 1.5])
    runs = {}
    for kind in ("none", "cooperative"):
        ctrl = CooperativeController(cell=cell, kind=kind, q_goal=goal,
                          gains=(ArmGains(k_p=5.0, k_v=3.0),))
        runs[kind] = compute_metrics(simulate(cell, ctrl, q0, duration=4.0, dt=1e-3))
    assert runs["none"]["status"] == "collision"
    coop = runs["cooperative"]
    # V rises beyond rtol V(0) under RK4: uncertified (issue 13, item 2)
    assert coop["status"] == "uncertified" and coop["min_distance"] > 0.01
    assert coop["lyapunov_max_increase"] <= 1e-5 * coop["lyapunov_initial"]
