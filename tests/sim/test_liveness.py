"""Honest outcomes: the goal tolerance ``goal_tol`` of ``converged``, in the reference
simulators and the compiled campaign core alike."""

from __future__ import annotations

import dataclasses
import math

import pytest

import coavoid
from coavoid.control.options import GOAL_TOL
from coavoid.errors import InputError
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build
from coavoid.sim.batch import run_compiled


def test_goal_tol_decides_converged() -> None:
    """The paper example cut at 1 s: 8e-5 rad from its goals, within 1e-3 but not 1e-9."""
    paper = dataclasses.replace(load_scenario("paper-dual-2dof"), duration=1.0)
    loose = build(paper).simulate().metrics()
    assert loose["goal_tol"] == GOAL_TOL and 1e-9 < loose["final_error"] < 1e-3
    assert loose["converged"] and loose["convergence_time"] == pytest.approx(0.753)
    setup = build(paper.replace(controller={"goal_tol": 1e-9}))
    tight = setup.simulate().metrics()
    assert tight["goal_tol"] == 1e-9 and tight["final_error"] == loose["final_error"]
    assert not tight["converged"] and tight["convergence_time"] is None
    for kernels in ("fast", "reference"):  # the compiled campaign core reads it too
        got = run_compiled(setup, kernels=kernels)
        assert (got["goal_tol"], got["converged"], got["convergence_time"]) == (1e-9, False,
                                                                                 None)
    got = run_compiled(build(paper))
    assert got["converged"] and got["convergence_time"] == loose["convergence_time"]


def test_every_controller_kind_carries_its_goal_tolerance() -> None:
    setup = coavoid.paper_example()
    for kind in ("cooperative", "none", "distance-only", "apf", "cbf-qp"):
        ctl = coavoid.make_controller(setup.cell, kind, q_goal=setup.q_goal, goal_tol=1e-6)
        assert ctl.goal_tol == 1e-6, kind
        assert coavoid.make_controller(setup.cell, kind, q_goal=setup.q_goal).goal_tol \
            == GOAL_TOL
    for bad in (0.0, -1.0, math.nan, math.inf, "1e-3"):
        with pytest.raises(InputError, match="goal_tol"):
            coavoid.make_controller(setup.cell, q_goal=setup.q_goal, goal_tol=bad)
    for kind in ("cbf-qp", "distance-only"):  # a scenario's key reaches every kind
        scenario = load_scenario("paper-dual-2dof").replace(
            controller={"kind": kind, "goal_tol": 2e-3})
        assert build(scenario).controller.goal_tol == 2e-3
    bounded = build(load_scenario("paper-limits").replace(controller={"goal_tol": 2e-3}))
    assert type(bounded.controller).__name__ == "BoundedCooperativeController"
    assert bounded.controller.goal_tol == 2e-3
