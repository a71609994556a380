"""Run outcomes that must never read ``ok`` (issue 13, items 1 and 2).

1. A collision between samples: two 1-link arms whose end effectors meet head on at
   about 26 m/s.  At a 10 ms step no sample lies inside ``r`` (the old sample-only check
   called the run ``ok``); the crossing is located on the step's cubic Hermite
   interpolant.  A pass 0.12 m apart (r = 0.1 m) stays clear and ``ok``.
2. A broken certificate: the paper example at dt = 1.9 ms lets V rise by tens of J
   (near RK4's stability limit) and is ``uncertified``; at 1 ms it is ``ok``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from coavoid.api import paper_example
from coavoid.campaign.runner import classify
from coavoid.output.html import run_status
from coavoid.scenarios.build import Setup
from coavoid.sim.batch import run_compiled
from coavoid.sim.metrics import certificate_check
from coavoid.sim.result import STATUSES
from coavoid.sim.simulate import hermite_state, simulate
from conftest import one_link_pair

R = 0.1
OMEGA = 20.0  # rad/s of each arm
A0 = 0.2  # rad, start angle of arm 0 (arm 1 mirrored)


def pass_through(dt: float, offset: float = 0.0, integrator: str = "rk4") -> Setup:
    """Two mirrored 1-link arms, bases 1.5 m apart; ``offset`` lifts arm 1's base [m]."""
    return one_link_pair(name="pass-through", dt=dt, duration=0.06, q0=(A0, math.pi - A0),
                         qd0=(OMEGA, -OMEGA), q_goal=(1.5, math.pi - 1.5),
                         base1=(1.5, offset), integrator=integrator, r=R, link_radius=None)


@pytest.fixture(scope="module")
def event_time() -> float:
    """The crossing time located by the event-locating integrator."""
    res = pass_through(0.01, integrator="adaptive").simulate()
    assert res.status == "collision"
    return float(res.events[-1][0])


def test_hermite_interpolant_matches_both_ends_and_is_exact_on_cubics() -> None:
    rng = np.random.default_rng(1)
    c = rng.standard_normal((4, 3))  # q(t) = c0 + c1 t + c2 t^2 + c3 t^3
    t0, dt = 0.3, 0.05
    def q(t: float) -> np.ndarray:
        return c[0] + c[1] * t + c[2] * t**2 + c[3] * t**3
    def qd(t: float) -> np.ndarray:
        return c[1] + 2 * c[2] * t + 3 * c[3] * t**2
    for s in (0.0, 0.37, 1.0):
        qs, qds = hermite_state(q(t0), qd(t0), q(t0 + dt), qd(t0 + dt), dt, s)
        np.testing.assert_allclose(qs, q(t0 + s * dt), rtol=0, atol=1e-12)
        np.testing.assert_allclose(qds, qd(t0 + s * dt), rtol=0, atol=1e-10)


def test_pass_through_between_samples_is_a_collision(event_time: float) -> None:
    res = pass_through(0.01).simulate()
    assert float(res.phi.min()) > R  # no sample saw it: the old check said "ok"
    m = res.metrics()
    assert res.status == "collision" and m["collided"]
    assert "between samples" in res.message
    t_hit = res.events[-1][0]
    assert res.events[-1][1] == "collision"
    # the Hermite interpolant at 10 ms against Radau's event: the O(dt^4) error of the
    # dense output, 26 m/s closing speed; measured 2e-7 s
    assert abs(t_hit - event_time) < 1e-5
    assert m["min_distance"] < R and res.t[-2] < m["t_min_distance"] < res.t[-1]


@pytest.mark.parametrize("kernels", ["fast", "reference"])
def test_compiled_core_reports_the_same_collision(kernels: str) -> None:
    ref = pass_through(0.01).simulate().metrics()
    m = run_compiled(pass_through(0.01), kernels=kernels)
    assert m["status"] == "collision" and m["collided"]
    assert m["message"].split(" (")[0] == ref["message"].split(" (")[0]
    assert m["min_distance"] == pytest.approx(ref["min_distance"], rel=1e-6, abs=1e-9)
    assert m["t_min_distance"] == pytest.approx(ref["t_min_distance"], abs=1e-9)


def test_collision_at_a_sample_gets_the_located_time(event_time: float) -> None:
    res = pass_through(0.001).simulate()
    assert res.status == "collision"
    assert abs(res.events[-1][0] - event_time) < 1e-7  # not the next 1 ms sample
    assert abs(run_compiled(pass_through(0.001))["t_end"] - res.t[-1]) < 1e-12


def test_close_pass_that_stays_clear_is_ok_and_reports_its_located_minimum() -> None:
    res = pass_through(0.01, offset=0.12).simulate()
    m = res.metrics()
    assert res.status == "ok" and not m["collided"]
    assert float(res.phi.min()) > 0.15  # the samples miss the closest approach
    # the arms pass 0.12 m apart exactly (mirror symmetry); the located minimum
    # is that to the interpolant's O(dt^4) error
    assert m["min_distance"] == pytest.approx(0.12, abs=1e-6)
    fused = run_compiled(pass_through(0.01, offset=0.12))
    assert fused["status"] == "ok" and not fused["collided"]
    assert fused["min_distance"] == pytest.approx(m["min_distance"], rel=1e-9)


def test_far_apart_pairs_cost_no_located_evaluation() -> None:
    setup = pass_through(0.01, offset=1.5)  # clear by 1.4 m, more than 2 steps of travel
    res = setup.simulate()
    assert res.status == "ok"
    assert res.located_min is not None and np.all(np.isnan(res.located_min))


def test_certificate_check_on_known_series() -> None:
    t = np.arange(4.0)
    V = np.array([10.0, 9.0, 9.5, 8.0])
    rise, t_rise, tol = certificate_check(t, V, np.zeros(4), [], 1e-3)
    assert (rise, t_rise, tol) == (0.5, 2.0, 1e-2)
    rise, _, _ = certificate_check(t, V, np.zeros(4), [1.0], 1e-3)  # a goal switch at t1
    assert rise == -1.0  # the step 1 -> 2 is skipped; then 8 - 9.5 = -1.5 < 9 - 10
    rise, _, _ = certificate_check(t, V, np.full(4, 0.2), [], 1e-3)  # work admitted by Vdot
    assert rise == pytest.approx(0.3)


def test_certificate_tolerance_scales_with_the_level_the_logged_work_reached() -> None:
    # a certificate that starts at 0 and rises by logged work (the bounded law's governor):
    # the tolerance is rtol times the level reached, not times V(0) = 0
    t = np.arange(5.0)
    V = np.array([0.0, 1.0, 2.0, 2.0 + 5e-4, 1.5])
    Vdot = np.array([1.0, 1.0, 0.0, 0.0, 0.0])
    rise, t_rise, tol = certificate_check(t, V, Vdot, [], 1e-3)
    assert rise == pytest.approx(5e-4) and t_rise == 3.0
    assert tol == pytest.approx(2e-3)  # rtol x 2 J, so this rise is within it
    rise, _, tol = certificate_check(t, V + np.array([0, 0, 0, 0.01, 0]), Vdot, [], 1e-3)
    assert rise > tol  # a rise beyond rtol x the level still breaks the certificate


@pytest.fixture(scope="module")
def paper() -> Setup:
    return paper_example()


@pytest.mark.parametrize(("dt", "expected"), [(0.0019, "uncertified"), (0.001, "ok")])
def test_paper_certificate(paper: Setup, dt: float, expected: str) -> None:
    # the rise at 1.9 ms happens at t = 0.09 s, in the first avoidance manoeuvre
    res = simulate(paper.cell, paper.controller, paper.q0, paper.qd0, duration=0.3, dt=dt)
    m = res.metrics()
    assert res.status == expected
    assert m["certificate_held"] is (expected == "ok")
    fused = run_compiled(paper, duration=0.3, dt=dt)
    assert fused["status"] == expected
    assert fused["certificate_held"] is m["certificate_held"]
    assert fused["certificate_tolerance"] == pytest.approx(m["certificate_tolerance"])
    if expected == "uncertified":
        assert m["certificate_violation"] > 10.0 > 1e3 * m["certificate_tolerance"]
        assert fused["certificate_violation"] == pytest.approx(m["certificate_violation"],
                                                               rel=1e-6)
        assert "certificate broke" in res.message
        level, headline, _ = run_status(m)
        assert level == "fail" and "CERTIFICATE" in headline
    else:
        assert m["certificate_violation"] == 0.0


def test_uncertified_is_a_status_and_campaigns_classify_it_by_what_it_reached() -> None:
    assert "uncertified" in STATUSES
    row = {"status": "uncertified", "collided": False, "converged": True}
    assert classify(row) == "converged"
    assert classify({**row, "status": "diverged"}) == "diverged"


def test_mujoco_plant_locates_the_crossing_between_samples() -> None:
    pytest.importorskip("mujoco")
    from coavoid.plant.mujoco_sim import simulate_mujoco

    s = pass_through(0.01)
    res = simulate_mujoco(s.cell, s.controller, s.q0, s.qd0, duration=0.06, dt=0.01)
    assert res.status == "collision" and "between samples" in res.message
    assert res.metrics()["collided"]
    # MuJoCo's plant moves differently (the last sample is inside r there): the crossing
    # is located inside the last step, where phi goes from above r to below it
    t_hit = res.events[-1][0]
    assert res.phi[-2, 0] > R >= res.phi[-1, 0]
    assert res.t[-2] < t_hit < res.t[-1]


def test_only_the_closed_form_kinds_are_judged_by_their_certificate(paper: Setup) -> None:
    from coavoid.control.cbf_qp.controller import CbfQpController
    from coavoid.control.options import CLOSED_FORM_KINDS
    from coavoid.control.registry import KINDS, has_certificate

    assert {k for k, entry in KINDS.items() if entry.certificate} == set(CLOSED_FORM_KINDS)
    assert has_certificate(paper.controller)
    # a CBF-QP filter may raise the tracking task's V (two Pandas: by 3.9 J in 0.29 s),
    # which breaks no promise of its own: its run is not uncertified, its keys are null
    qp = CbfQpController(cell=paper.cell, q_goal=paper.q_goal, gains=paper.controller.gains)
    assert not has_certificate(qp)
    res = simulate(paper.cell, qp, paper.q0, paper.qd0, duration=0.05, dt=1e-3)
    m = res.metrics()
    assert res.status == "ok"
    assert m["certificate_held"] is None and m["certificate_tolerance"] is None
