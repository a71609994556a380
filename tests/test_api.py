"""The scripting API (coavoid.make_cell, make_controller, urdf_arm, paper_example,
SimulationResult.metrics) and CooperativeController.step in a user's own control loop."""

from __future__ import annotations

import math

import numpy as np
import pytest

import coavoid
from coavoid import ArmGains, InputError, PlanarArm
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build

PAPER_Q0 = np.array([2 * np.pi / 3, np.pi / 2, np.pi / 3, 3 * np.pi / 4])
PAPER_GOAL = np.array([np.pi / 3, 3 * np.pi / 4, 2 * np.pi / 3, np.pi / 2])


def paper_cell() -> coavoid.Cell:
    arm = dict(lengths=[1.0, 1.0], masses=[1.0, 1.0], com=[0.5, 0.5], inertias=[1.0, 1.0],
               gravity=[0.0, -9.81])
    return coavoid.make_cell([PlanarArm(**arm, name="arm0"),
                              PlanarArm(**arm, base=[0.3, 0.0], name="arm1")])


# --- building in a few lines --------------------------------------------------------------
def test_few_line_paper_cell_reproduces_the_scenario_run() -> None:
    cell = paper_cell()
    ctrl = coavoid.make_controller(cell, q_goal=PAPER_GOAL)  # the paper's gains by default
    res = coavoid.simulate(cell, ctrl, PAPER_Q0, duration=1.0, dt=1e-3)
    ref = coavoid.paper_example().simulate(duration=1.0)
    assert res.status == ref.status == "ok"
    np.testing.assert_allclose(res.q, ref.q, rtol=0, atol=1e-12)
    m = res.metrics()
    assert m["min_distance"] == pytest.approx(ref.metrics()["min_distance"], abs=1e-12)
    assert m["min_distance"] > 0.1 and not m["collided"]
    assert m["lyapunov_max_increase"] <= 0.0


def test_make_cell_gives_the_scenario_pairs_for_two_pandas() -> None:
    setup = build(load_scenario("two-pandas-crossing"))
    cell = coavoid.make_cell(
        [coavoid.urdf_arm("panda", name="left"),
         coavoid.urdf_arm("panda", base=[1.0, 0.0, 0.0, 0.0, 0.0, math.pi], name="right")],
        r=0.04, R=0.2, geometry="capsules")
    assert cell.pair_names() == setup.cell.pair_names()
    assert cell.capsules == setup.cell.capsules
    q = setup.q0
    np.testing.assert_allclose(cell.distances(q), setup.cell.distances(q), atol=1e-12)


def test_pair_overrides_and_kinds() -> None:
    cell = coavoid.make_cell([PlanarArm(lengths=[1, 1]), PlanarArm(lengths=[1, 1], base=[1, 0]),
                              PlanarArm(lengths=[1], base=[0, 2])],
                             pairs={(1, 0): {"r": 0.05, "delta": 0.3}})
    assert [(p.arm_i, p.arm_j, p.r, p.delta) for p in cell.pairs] == [
        (0, 1, 0.05, 0.3), (0, 2, 0.1, 0.1), (1, 2, 0.1, 0.1)]
    goal = np.zeros(cell.n_dof)
    for kind in coavoid.CONTROLLER_KINDS:
        opts = {"control_period": 0.01} if kind == "mpc" else {}
        ctrl = coavoid.make_controller(cell, kind, q_goal=goal, k_p=5.0, k_v=2.0, **opts)
        assert ctrl.kind == kind
        assert [g.k_p for g in ctrl.gains] == [5.0] * 3


def test_controller_options_reach_their_class() -> None:
    cell = paper_cell()
    c = coavoid.make_controller(cell, "cooperative", q_goal=PAPER_GOAL, mu_eps=20.0,
                                detour_step=0.3, stall_speed=0.2)
    assert c.detour_step == 0.3 and c.gains[1].mu_eps == 20.0 and c.gains[0].stall_speed == 0.2
    q = coavoid.make_controller(cell, "cbf-qp", q_goal=PAPER_GOAL, alpha1=7.0)
    assert q.alpha1 == 7.0
    per_arm = (ArmGains(k_p=3.0), ArmGains(k_p=4.0))
    assert [g.k_p for g in coavoid.make_controller(cell, q_goal=PAPER_GOAL,
                                                   gains=per_arm).gains] == [3.0, 4.0]


@pytest.mark.parametrize("call, match", [
    (lambda c: coavoid.make_controller(c, "pid", q_goal=PAPER_GOAL), "unknown controller kind"),
    (lambda c: coavoid.make_controller(c, q_goal=PAPER_GOAL, alpha1=3.0), "unknown option"),
    (lambda c: coavoid.make_controller(c, q_goal=[1.0, 2.0]), "q_goal: expected 4"),
    (lambda c: coavoid.make_controller(c, "mpc", q_goal=PAPER_GOAL), "control_period"),
    (lambda c: coavoid.make_cell(c.arms, r=0.7, R=0.6), "0 < r < R"),
    (lambda c: coavoid.make_cell(c.arms, geometry="spheres"), "unknown geometry"),
    (lambda c: coavoid.make_cell(c.arms, geometry="meshes"), "needs URDF arms"),
    (lambda c: coavoid.make_cell(c.arms, pairs={(0, 5): {"r": 0.05}}), "two indices"),
    (lambda c: coavoid.make_cell([]), "at least one arm"),
    (lambda c: coavoid.urdf_arm("no-such-robot"), "source"),
])
def test_bad_arguments_are_refused(call, match: str) -> None:  # noqa: ANN001
    with pytest.raises(InputError, match=match):
        call(paper_cell())


def test_urdf_arm_name_defaults() -> None:
    assert coavoid.urdf_arm("ur5").name == "ur5"
    assert coavoid.urdf_arm("urdf:panda").name == "panda"


# --- CooperativeController.step in a user's loop ----------------------------------------
def rk4_plant(cell: coavoid.Cell, q: np.ndarray, qd: np.ndarray, torque: np.ndarray,
              dt: float, *, gravity_inside: bool) -> tuple[np.ndarray, np.ndarray]:
    """A fixed-step plant written independently of the simulator: one RK4 step of
    ``M qdd + C qd + G = applied`` with ``torque`` held.  ``gravity_inside``: the robot
    compensates gravity itself (applied = torque + G at every stage, as a torque interface
    with built-in gravity compensation does); else ``applied = torque``."""
    def f(q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        st = cell.state(q, qd)
        rhs = torque - st.h - (0.0 if gravity_inside else st.G)
        qdd = np.empty_like(q)
        for sl in cell.slices:
            qdd[sl] = np.linalg.solve(st.M[sl, sl], rhs[sl])
        return qd, qdd

    k1 = f(q, qd)
    k2 = f(q + dt / 2 * k1[0], qd + dt / 2 * k1[1])
    k3 = f(q + dt / 2 * k2[0], qd + dt / 2 * k2[1])
    k4 = f(q + dt * k3[0], qd + dt * k3[1])
    return (q + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
            qd + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]))


def user_loop(setup, steps: int, dt: float, *, send: str):  # noqa: ANN001, ANN201
    """The loop of a user: read (q, qd), call step, send the torque, let the plant run."""
    ctrl, cell = setup.controller, setup.cell
    ctrl.reset()
    q, qd = setup.q0.copy(), setup.qd0.copy()
    qs, results = [q], []
    for _ in range(steps):
        res = ctrl.step(q, qd, dt=dt)
        results.append(res)
        torque = res.u if send == "u" else res.tau
        q, qd = rk4_plant(cell, q, qd, torque, dt, gravity_inside=send == "u")
        qs.append(q)
    return np.array(qs), results


def test_step_loop_reproduces_simulate_on_the_paper_example() -> None:
    setup = coavoid.paper_example()
    dt = setup.scenario.dt
    n = int(round(setup.scenario.duration / dt))
    ref = setup.simulate(control_period=dt)  # the simulator with a zero-order hold
    qs, results = user_loop(setup, n, dt, send="u")
    assert ref.status == "ok" and qs.shape == ref.q.shape
    np.testing.assert_allclose(qs, ref.q, rtol=0, atol=1e-12)  # measured: identical
    np.testing.assert_allclose([r.V for r in results], ref.V[:-1], rtol=1e-12, atol=1e-12)
    # the certificate: V-dot <= 0 held at every step, no collision, V fell
    assert all(r.vdot_ok for r in results) and all(r.safe for r in results)
    assert max(r.Vdot for r in results) <= 0.0
    closest = min(results, key=lambda r: r.phi_min)
    assert 0.1 < closest.phi_min < 0.2 and closest.r == 0.1 and closest.pair == "arm0-arm1"
    assert results[-1].V < 1e-3 * results[0].V
    assert results[-1].t == pytest.approx((n - 1) * dt, abs=1e-12)
    # the continuous-control simulation differs by the hold only (measured 5.8e-3 rad)
    cont = setup.simulate()
    assert 1e-4 < np.abs(cont.q - qs).max() < 2e-2


def test_held_gravity_torque_differs_by_order_dt() -> None:
    """Sending tau = u + G(q_k) held over dt, gravity is compensated at the sample only:
    the trajectory departs from the exact-compensation run by O(dt) (measured within 1 s:
    1.6e-5 rad at 1 ms, 2.8e-6 at 0.5 ms, 1.4e-6 at 0.25 ms): halving dt halves the
    departure once dt is small enough (1 ms is not yet: k_v dt / lambda_min(M) = 1.45)."""
    setup = coavoid.paper_example()
    dt = setup.scenario.dt
    gaps, first = [], None
    for h in (dt, dt / 2, dt / 4):
        ref = setup.simulate(dt=h, control_period=h, duration=1.0)
        qs, results = user_loop(setup, round(1.0 / h), h, send="tau")
        every = round(dt / h)
        gaps.append(float(np.abs(qs[::every] - ref.q[::every]).max()))
        first = first or results
    assert gaps[2] > 0 and gaps[0] > gaps[1] > gaps[2]
    assert 1.7 < gaps[1] / gaps[2] < 2.3  # order 1: ratio 2 (measured 1.99)
    r = first[0]
    np.testing.assert_allclose(r.tau, r.u + r.G, rtol=0, atol=0)
    np.testing.assert_allclose(r.G, setup.cell.state(setup.q0, setup.qd0).G)
    assert np.abs(r.G).max() > 1.0


def test_step_integrates_the_detector_states_like_the_simulator() -> None:
    """mirror-deadlock: the stall detector's filter and timer (z) drive the perturbation."""
    setup = build(load_scenario("mirror-deadlock"))
    dt, n = 1e-3, 3000
    ref = setup.simulate(control_period=dt, duration=n * dt)
    qs, results = user_loop(setup, n, dt, send="u")
    np.testing.assert_allclose(qs, ref.q, rtol=0, atol=1e-11)  # measured 2e-14
    assert any(r.eps_amp.max() > 0 for r in results)  # the perturbation did act
    z = setup.controller.internal
    assert z is not None and np.abs(z).max() > 0
    assert all(r.vdot_ok for r in results)


def test_step_runs_the_detour_supervisor_like_the_simulator() -> None:
    """four-planar-3link: priority yielding switches goals at 0.997 s and later."""
    setup = build(load_scenario("four-planar-3link"))
    dt, n = 1e-3, 1800
    ref = setup.simulate(control_period=dt, duration=n * dt)
    qs, results = user_loop(setup, n, dt, send="u")
    np.testing.assert_allclose(qs, ref.q, rtol=0, atol=1e-11)  # measured 2e-14
    got = [(round(r.t, 9), e) for r in results for e in r.events]
    assert got == [(round(t, 9), e) for t, e in ref.events]
    assert got and got[0][1].startswith("yield-start")


def test_reset_restarts_and_simulate_does_not_touch_the_loop() -> None:
    setup = coavoid.paper_example()
    ctrl = setup.controller
    ctrl.reset()
    first = ctrl.step(setup.q0, setup.qd0, dt=1e-3)
    ctrl.step(setup.q0 + 0.01, setup.qd0, dt=1e-3)
    z = ctrl.internal
    setup.simulate(duration=0.01)
    np.testing.assert_array_equal(ctrl.internal, z)
    assert ctrl.step(setup.q0, setup.qd0, dt=1e-3).t == pytest.approx(2e-3)
    ctrl.reset()
    again = ctrl.step(setup.q0, setup.qd0, dt=1e-3)
    assert again.t == 0.0
    np.testing.assert_array_equal(again.tau, first.tau)


@pytest.mark.parametrize("q, qd, dt, match", [
    ([1.0, 2.0], None, 1e-3, "q: expected 4"),
    (None, np.zeros((2, 2)), 1e-3, "q_dot: expected 4"),
    ([np.nan, 0, 0, 0], None, 1e-3, "finite"),
    (None, [0, np.inf, 0, 0], 1e-3, "finite"),
    (None, None, 0.0, "dt must be"),
    (None, None, float("nan"), "dt must be"),
    (None, None, "fast", "dt: expected"),
    ("abc", None, 1e-3, "q: expected"),
])
def test_step_refuses_bad_input(q, qd, dt, match: str) -> None:  # noqa: ANN001
    setup = coavoid.paper_example()
    with pytest.raises(InputError, match=match):
        setup.controller.step(setup.q0 if q is None else q, setup.qd0 if qd is None else qd,
                              dt=dt)


def test_step_of_the_cbf_qp_filter() -> None:
    setup = coavoid.paper_example()
    ctrl = coavoid.make_controller(setup.cell, "cbf-qp", q_goal=setup.q_goal)
    res = ctrl.step(setup.q0, setup.qd0, dt=1e-3)
    ref = ctrl(setup.cell.state(setup.q0, setup.qd0))
    np.testing.assert_allclose(res.u, ref.u)
    assert res.feasible and res.events == ()


def test_old_controller_name_is_the_cooperative_controller_with_a_warning() -> None:
    """``coavoid.Controller`` (0.1) is ``CooperativeController`` for one more version."""
    with pytest.warns(DeprecationWarning, match="CooperativeController"):
        old = coavoid.Controller
    assert old is coavoid.CooperativeController
    assert "Controller" in coavoid.__all__
    with pytest.raises(AttributeError, match="no attribute 'Kontroller'"):
        coavoid.Kontroller  # noqa: B018


def test_the_step_errors_are_exported_and_documented() -> None:
    """``coavoid.CollisionSetError`` (an InputError: the state given is refused) and
    ``coavoid.NonFiniteTorqueError`` (a CoavoidError) are public, and docs/api.md says
    when ``step`` raises them."""
    from pathlib import Path

    from coavoid import errors

    assert coavoid.CollisionSetError is errors.CollisionSetError
    assert coavoid.NonFiniteTorqueError is errors.NonFiniteTorqueError
    assert {"CollisionSetError", "NonFiniteTorqueError"} <= set(coavoid.__all__)
    assert issubclass(coavoid.CollisionSetError, InputError)
    assert issubclass(coavoid.NonFiniteTorqueError, coavoid.CoavoidError)
    assert not issubclass(coavoid.NonFiniteTorqueError, InputError)
    page = (Path(__file__).parents[1] / "docs" / "api.md").read_text(encoding="utf-8")
    for name in ("CollisionSetError", "NonFiniteTorqueError"):
        assert f"coavoid.{name}" in page


def test_a_user_loop_that_reaches_the_collision_set_is_told_so() -> None:
    """The paper's swap without avoidance, by ``step``: the loop runs until the tips meet,
    then ``step`` raises (it used to return +-inf torques with ``safe=False``)."""
    setup = coavoid.paper_example()
    ctrl = coavoid.make_controller(setup.cell, "none", q_goal=setup.q_goal)
    q, qd, dt = setup.q0.copy(), setup.qd0.copy(), 1e-3
    times = []
    with pytest.raises(coavoid.CollisionSetError) as exc:
        for _ in range(2000):
            res = ctrl.step(q, qd, dt=dt)
            assert res.safe and np.all(np.isfinite(res.tau)) and math.isfinite(res.Vdot)
            times.append(res.t)
            q, qd = rk4_plant(setup.cell, q, qd, res.u, dt, gravity_inside=True)
    assert exc.value.pair == setup.cell.pair_names()[0]
    assert exc.value.distance <= exc.value.r == setup.cell.r[0]
    assert exc.value.distance == setup.cell.state(q, qd).phi[0]
    # without avoidance the paper's swap collides at t = 0.096 s
    assert 0.09 < times[-1] + dt < 0.1, times[-1]
