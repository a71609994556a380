"""Honest outcomes (coavoid.sim.liveness): the goal tolerance ``goal_tol`` of
``converged``, the progress rule and the status ``stalled``, on synthetic series and on
real runs, in the reference simulators and the compiled campaign core alike."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import coavoid
from coavoid.control.options import GOAL_TOL
from coavoid.errors import InputError
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build
from coavoid.sim import liveness as lv
from coavoid.sim.batch import run_compiled
from coavoid.sim.limits import joint_limit_outcome
from coavoid.sim.status import FINISHED, SOUND, STATUSES

# --------------------------------------------------------------------------- goal_tol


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


# --------------------------------------------------------------------------- the rule


def _record(e: list[float], dt: float = 0.5) -> tuple[float, float]:
    """The last record of a series sampled every ``dt`` (exact binary times)."""
    t = np.arange(len(e)) * dt
    return lv.last_record(t, np.asarray(e, dtype=float))


def test_a_record_needs_5_percent_of_progress() -> None:
    assert _record([1.0, 0.95]) == (0.95, 0.5)  # exactly 5 % closer: a record
    assert _record([1.0, 0.9500001]) == (1.0, 0.0)  # a hair less: none
    # the next record is measured from the last one, not from the start
    assert _record([1.0, 0.95, 0.91, 0.9025]) == (0.9025, 1.5)
    assert _record([1.0, 0.95, 0.91, 0.903]) == (0.95, 0.5)
    # the compiled step is the same rule
    assert lv.progress_record(1.0, 0.0, 0.5, 0.95) == (0.95, 0.5)
    assert lv.progress_record(1.0, 0.0, 0.5, math.nan) == (1.0, 0.0)


def test_stuck_for_exactly_the_window_and_less() -> None:
    # the last record at t = 2.0 s, the run ends at T = 3.0 s: exactly the window
    e = [1.0, 0.5, 0.3, 0.2, 0.1, 0.1, 0.1]
    t_rec = _record(e)[1]
    assert t_rec == 2.0
    assert lv.is_stuck(0.1, 3.0, t_rec, GOAL_TOL)
    assert not lv.is_stuck(0.1, 2.999, t_rec, GOAL_TOL)  # less than the window
    # still making 5 % progress at T - 0.5 s: not stuck
    e_late = [1.0, 0.5, 0.3, 0.2, 0.1, 0.09, 0.089]
    assert _record(e_late)[1] == 2.5 and not lv.is_stuck(0.089, 3.0, 2.5, GOAL_TOL)
    # within the goal tolerance is never stuck, however long ago the last record
    assert not lv.is_stuck(GOAL_TOL, 10.0, 0.0, GOAL_TOL)
    assert lv.is_stuck(1.001 * GOAL_TOL, 10.0, 0.0, GOAL_TOL)
    # a NaN error (a diverged log) is not a stall
    assert not lv.is_stuck(math.nan, 10.0, 0.0, GOAL_TOL)


def test_a_detour_back_to_no_better_than_the_record_is_no_progress() -> None:
    # the arms back off (e rises), then come back, but not 5 % below the record (0.5)
    e = [1.0, 0.5, 0.7, 0.9, 0.7, 0.55, 0.48, 0.48]
    record, t_rec = _record(e)
    assert (record, t_rec) == (0.5, 0.5)
    assert lv.is_stuck(e[-1], 3.5, t_rec, GOAL_TOL)
    # coming back 5 % below the record is a new one
    assert _record([*e[:-1], 0.475]) == (0.475, 3.5)


def _cell3() -> coavoid.Cell:
    arms = [coavoid.PlanarArm(lengths=[1, 1], name="a"),
            coavoid.PlanarArm(lengths=[1, 1], base=[0.3, 0.0], name="b"),
            coavoid.PlanarArm(lengths=[1, 1], base=[2.0, 0.0], name="c")]
    return coavoid.make_cell(arms, R=0.6, pairs={(0, 2): {"R": 0.3}})


def test_stall_pair_is_the_closest_pair_within_its_R() -> None:
    cell = _cell3()
    assert cell.pair_names() == ["a-b", "a-c", "b-c"]
    assert lv.stall_pair(cell, np.array([0.5, 0.2, 0.4])) == 1  # a-c: 0.2 < its R 0.3
    assert lv.stall_pair(cell, np.array([0.5, 0.35, 0.4])) == 2  # a-c beyond its R
    assert lv.stall_pair(cell, np.array([0.7, 0.35, 0.65])) is None  # none within R
    assert lv.stall_pair(cell, np.array([np.nan, 0.35, 0.5])) == 2


def test_stall_pair_prefers_pairs_between_two_arms() -> None:
    arms = [coavoid.PlanarArm(lengths=[1, 1, 1], name="a"),
            coavoid.PlanarArm(lengths=[1, 1, 1], base=[0.3, 0.0], name="b")]
    cell = coavoid.make_cell(arms, geometry="capsules", self_collision=True)
    self_pairs = [k for k, (i, j) in enumerate(cell.pair_arms) if i == j]
    assert self_pairs
    phi = np.full(cell.n_pairs, 0.5)
    phi[self_pairs[0]] = 0.05  # a self pair is the closest: not where two arms block
    k = lv.stall_pair(cell, phi)
    assert k is not None and cell.pair_arms[k][0] != cell.pair_arms[k][1]
    # a cell of one arm: its own pairs are all there is
    one = coavoid.make_cell([coavoid.PlanarArm(lengths=[1, 1, 1], name="a")],
                            geometry="capsules", self_collision=True)
    assert lv.stall_pair(one, np.array([0.2])) == 0


def test_stall_keys_message_and_precedence() -> None:
    cell = _cell3()
    phi = np.array([0.2, 0.5, 0.9])
    stall = lv.find_stall(cell, 1.14, 10.0, 3.2, phi, 1e-3)
    assert stall is not None
    assert lv.stall_metrics(cell, stall) == {"stall_time": 3.2, "stall_error": 1.14,
                                             "stall_pair": "a-b", "stall_phi": 0.2}
    assert lv.stall_message(cell, stall, 1e-3) == (
        "stalled: the arms stopped 1.14 rad short of their goals (goal_tol 0.001 rad), no "
        "progress since t = 3.2 s; closest pair a-b at 0.2 m (R 0.6 m)")
    far = lv.find_stall(cell, 1.14, 10.0, 3.2, np.array([0.7, 0.5, 0.9]), 1e-3)
    assert far is not None and lv.stall_metrics(cell, far)["stall_pair"] is None
    assert lv.stall_message(cell, far, 1e-3).endswith("; no pair within its R")
    assert lv.find_stall(cell, 1.14, 10.0, 9.5, phi, 1e-3) is None
    assert lv.stall_metrics(cell, None) == dict.fromkeys(lv.STALL_KEYS)
    # only ok becomes stalled
    assert lv.stall_outcome(cell, "ok", "finished", stall, 1e-3)[0] == "stalled"
    assert lv.stall_outcome(cell, "ok", "finished", None, 1e-3) == ("ok", "finished")
    for status in set(STATUSES) - {"ok", "stalled"}:
        assert lv.stall_outcome(cell, status, "why", stall, 1e-3) == (status, "why")
    # joint_limit wins over stalled as over ok
    out = joint_limit_outcome(cell, "stalled", 2.0, 0, 9.0, math.inf)
    assert out is not None and out[0] == "joint_limit"
    assert "stalled" in STATUSES and "stalled" in FINISHED and "stalled" in SOUND


# --------------------------------------------------------------------------- real runs

KEYS = ("status", "stall_time", "stall_error", "stall_pair", "stall_phi")


def _mirror(**controller: object) -> object:
    return load_scenario("mirror-deadlock").replace(controller=controller)


@pytest.fixture(scope="module")
def deadlock() -> dict[str, object]:
    """The mirror swap with its deadlock handling off (mu_eps = 0), 10 s at 1 ms RK4.

    Measured: under ``distance-only`` (W = delta, no switch) the arms reach the saddle by
    0.123 s and stay (error 0.404 rad, phi 0.124 m); under the cooperative law they do the
    same from 0.131 s (0.412 rad) but RK4 at the switches of W lets V rise by 0.79 J:
    uncertified, which wins.
    """
    return {"distance-only": build(_mirror(kind="distance-only", mu_eps=0.0)),
            "cooperative": build(_mirror(mu_eps=0.0))}


def test_a_deadlocked_run_is_stalled_with_its_time_and_pair(deadlock) -> None:  # noqa: ANN001
    m = deadlock["distance-only"].simulate().metrics()
    assert m["status"] == "stalled" and not m["converged"] and not m["collided"]
    assert m["stall_time"] == pytest.approx(0.123, abs=0.0015)
    assert m["stall_error"] == m["final_error"] == pytest.approx(0.404, abs=1e-3)
    assert m["stall_pair"] == "left-right" and m["stall_phi"] == pytest.approx(0.124, abs=1e-3)
    assert m["message"].startswith("stalled: the arms stopped 0.404 rad short of their goals")
    assert "closest pair left-right" in m["message"]
    # the reference's Python loop says the same
    ref = deadlock["distance-only"].simulate(engine="reference").metrics()
    assert [ref[k] for k in KEYS] == [m[k] for k in KEYS]


def test_an_uncertified_run_keeps_its_status_and_says_where_it_stalled(deadlock  # noqa: ANN001
                                                                       ) -> None:
    m = deadlock["cooperative"].simulate().metrics()
    assert m["status"] == "uncertified"
    assert m["stall_time"] == pytest.approx(0.131, abs=0.0015)
    assert m["stall_pair"] == "left-right" and m["stall_error"] == pytest.approx(0.412, abs=1e-3)


def test_a_converging_run_stays_ok() -> None:
    m = coavoid.paper_example().simulate().metrics()
    assert m["status"] == "ok" and m["converged"]
    assert [m[k] for k in KEYS[1:]] == [None] * 4
    # cut at 1 s, 8e-5 rad away, and at a tolerance it cannot reach yet: still closing in
    # (5 % every few ms), so ok, not stalled
    short = load_scenario("paper-dual-2dof").replace(duration=1.0,
                                                     controller={"goal_tol": 1e-9})
    tight = build(short).simulate().metrics()
    assert tight["status"] == "ok" and not tight["converged"]
    assert [tight[k] for k in KEYS[1:]] == [None] * 4


def test_goal_tol_decides_converged_and_stalled() -> None:
    """Remark 1's goals inside R under distance-only: an offset of 5.2e-5 rad, at rest."""
    rem = load_scenario("remark1-goals-inside").replace(controller={"kind": "distance-only"})
    loose = build(rem).simulate().metrics()
    assert loose["goal_tol"] == GOAL_TOL
    assert loose["status"] == "ok" and loose["converged"]
    assert loose["final_error"] == pytest.approx(5.24e-5, rel=1e-2)
    tight = build(rem.replace(controller={"goal_tol": 1e-9})).simulate().metrics()
    assert tight["status"] == "stalled" and not tight["converged"]
    assert tight["convergence_time"] is None
    # the barrier holds the arms off their goals: the pair within R is the stall's
    assert tight["stall_pair"] == "arm0-arm1" and tight["stall_phi"] == pytest.approx(0.4, abs=1e-3)
    assert "(goal_tol 1e-09 rad)" in tight["message"]


# --------------------------------------------------------------------------- compiled core


@pytest.mark.parametrize("name", ["stalled", "converging"])
def test_the_compiled_core_applies_the_same_rule(name: str) -> None:
    if name == "stalled":
        setup = build(_mirror(kind="distance-only", mu_eps=0.0).replace(duration=4.0))
    else:
        setup = coavoid.paper_example()
    ref = setup.simulate().metrics()
    for kernels in ("fast", "reference"):
        got = run_compiled(setup, kernels=kernels)
        assert got["status"] == ref["status"] == ("stalled" if name == "stalled" else "ok")
        assert got["message"] == ref["message"]
        assert got["goal_tol"] == ref["goal_tol"] == GOAL_TOL
        assert got["stall_pair"] == ref["stall_pair"]
        if ref["stall_time"] is None:
            assert [got[k] for k in KEYS[1:]] == [None] * 4
        else:
            assert abs(got["stall_time"] - ref["stall_time"]) <= setup.scenario.dt + 1e-12
            assert got["stall_error"] == pytest.approx(ref["stall_error"], rel=1e-9)
            assert got["stall_phi"] == pytest.approx(ref["stall_phi"], rel=1e-9)


def test_the_compiled_core_reads_the_goal_tolerance() -> None:
    rem = load_scenario("remark1-goals-inside").replace(controller={"kind": "distance-only"},
                                                          duration=3.0)
    for tol, status in ((GOAL_TOL, "ok"), (1e-9, "stalled")):
        setup = build(rem.replace(controller={"goal_tol": tol}))
        got, ref = run_compiled(setup), setup.simulate().metrics()
        assert got["status"] == ref["status"] == status
        assert got["converged"] == ref["converged"] == (status == "ok")
        assert got["convergence_time"] == ref["convergence_time"]


def test_the_mujoco_plant_applies_the_same_rule() -> None:
    pytest.importorskip("mujoco")
    scenario = _mirror(kind="distance-only", mu_eps=0.0).replace(duration=2.0)
    res = build(scenario.replace(plant={"engine": "mujoco"})).run()
    m = res.metrics()
    # measured: the same rest at the saddle, from 0.129 s (0.404 rad off, phi 0.124 m)
    assert res.integrator.startswith("mujoco") and m["status"] == res.status == "stalled"
    assert m["stall_pair"] == "left-right" and m["stall_time"] < 0.2
    assert m["stall_error"] == pytest.approx(0.404, abs=2e-3)
