"""The built-in scenarios do what they are meant to show (measured, not assumed)."""

from __future__ import annotations

import dataclasses
import re

import numpy as np
import pytest

from coavoid.scenarios import Scenario, load_scenario
from coavoid.scenarios.build import build
from coavoid.sim.metrics import compute_metrics


@pytest.fixture(scope="module")
def paper() -> Scenario:
    return load_scenario("paper-dual-2dof")


def test_paper_example_safe_and_converged(paper: Scenario) -> None:
    m = compute_metrics(build(paper).simulate())
    assert m["status"] == "ok" and not m["collided"]
    assert m["min_distance"] > paper.safety.r
    assert m["converged"] and m["convergence_time"] < 8.0
    assert m["lyapunov_max_increase"] <= 1e-9


def test_paper_example_collides_without_avoidance(paper: Scenario) -> None:
    m = compute_metrics(build(paper.replace(controller=dict(kind="none"))).simulate())
    assert m["status"] == "collision" and m["collided"]
    assert 0.05 < m["t_min_distance"] < 0.2  # closest approach about 0.1 s after the start


def test_paper_example_adaptive_agrees_and_certifies(paper: Scenario) -> None:
    res = build(dataclasses.replace(paper, integrator="adaptive")).simulate()
    m = compute_metrics(res)
    assert m["status"] == "ok" and m["converged"] and m["min_distance"] > paper.safety.r
    assert m["lyapunov_max_increase"] <= 1e-9 * m["lyapunov_initial"]
    fine = build(dataclasses.replace(paper, dt=2.5e-4)).simulate()
    rk4 = compute_metrics(fine)
    # the event-located minimum distance is the limit the fixed-step runs approach: their
    # gap is no more than the state error and the sampling explain.  phi is the distance of
    # the end points of two 2-link arms with 1 m links: a joint error e moves an end point
    # by at most (l1 + 2 l2) e = 3e, phi by 6e; the minimum of samples dt apart misses the
    # true one by at most max|phi''| (dt/2)^2 / 2.  (Measured: gap 4.5e-7 m; the bound,
    # 2.7e-4 m, is from the measured joint error 3.7e-5 rad.  The order of the error is
    # tests/sim/test_convergence_order.py.)
    every = round(paper.dt / 2.5e-4)
    e_q = float(np.abs(fine.q[::every] - res.q).max())
    phidd = float(np.abs(np.diff(res.phi[:, 0], 2)).max()) / paper.dt ** 2
    assert all(np.all(a.lengths == 1.0) for a in build(paper).cell.arms)
    bound = 6 * e_q + phidd * (2.5e-4 / 2) ** 2 / 2
    assert abs(rk4["min_distance"] - m["min_distance"]) <= bound, (e_q, phidd, bound)


def test_section5_reading_is_slow_and_misses_collision(paper: Scenario) -> None:
    s = paper.replace(controller=dict(kind="none", kp_reading="section5"))
    m = compute_metrics(build(s).simulate())
    assert m["status"] == "ok" and m["min_distance"] > paper.safety.r
    assert m["final_error"] > 0.5


@pytest.fixture(scope="module")
def deadlock() -> Scenario:
    return dataclasses.replace(load_scenario("mirror-deadlock"), duration=8.0)


def test_deadlock_stalls_without_perturbation(deadlock: Scenario) -> None:
    """The stall lasts beyond 8 s (it is a saddle: round-off asymmetry ends it after about
    22 s under 1 ms RK4 and about 10 s on the event-located solution, see the docs)."""
    m = compute_metrics(build(deadlock.replace(controller=dict(mu_eps=0.0))).simulate())
    # 1 ms RK4 lets V rise by 0.99 J at t = 1.62 s (a switch of W): uncertified
    assert m["status"] == "uncertified" and not m["collided"]
    assert m["final_error"] > 0.3 and not m["converged"]


def test_deadlock_description_states_the_measured_escape(deadlock: Scenario) -> None:
    """The description's escape time is what a run measures: round-off frees the saddle."""
    said = re.search(r"round-off frees it \((\d+(?:\.\d+)?) s, RK4 1 ms\)",
                     deadlock.description)
    assert said, deadlock.description
    m = compute_metrics(build(deadlock.replace(controller=dict(mu_eps=0.0),
                                               duration=30.0)).simulate())
    assert m["converged"] and not m["collided"]
    assert m["convergence_time"] == pytest.approx(float(said.group(1)), abs=1.5)


def test_deadlock_removed_by_perturbation(deadlock: Scenario) -> None:
    res = build(deadlock).simulate()
    m = compute_metrics(res)
    # V rises by 0.98 J at t = 1.62 s under 1 ms RK4 (a switch of W): uncertified
    assert m["status"] == "uncertified" and not m["collided"]
    assert m["converged"] and m["convergence_time"] < 4.0
    assert m["perturbation_active_fraction"] > 0
    power = np.abs(np.sum(res.qd * res.u_eps, axis=1))
    assert power.max() < 1e-9  # qd^T u_eps = 0: the perturbation does no work


def test_deadlock_collides_without_avoidance(deadlock: Scenario) -> None:
    m = compute_metrics(build(deadlock.replace(controller=dict(kind="none"))).simulate())
    assert m["status"] == "collision"


def test_remark1_receding_converges_exactly() -> None:
    s = load_scenario("remark1-goals-inside")
    coop = compute_metrics(build(s).simulate())
    dist = compute_metrics(build(s.replace(controller=dict(kind="distance-only"))).simulate())
    assert coop["status"] == "ok" and coop["final_error"] < 1e-9
    # the distance-only barrier is still on at the goal: an offset remains
    assert dist["final_error"] > 1e3 * coop["final_error"]
