"""Priority yielding (``detour_mode = "yield"``): who backs off, in which direction, and
when the arm goes back to its own goal; and the four-arm jam it resolves."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from coavoid import ArmGains, Cell, CooperativeController, InputError
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build
from coavoid.sim.metrics import compute_metrics
from conftest import MEETING_Q, three_arm_meeting_cell

STEP = 0.3


def _cell() -> Cell:
    return three_arm_meeting_cell()


Q = MEETING_Q


def _controller(cell: Cell, goal: np.ndarray, timeout: float = 5.0) -> CooperativeController:
    return CooperativeController(cell=cell, kind="cooperative", q_goal=goal,
                      gains=(ArmGains(k_p=5.0, k_v=2.0, mu_eps=1.0),) * 3,
                      detour_step=STEP, detour_mode="yield", detour_timeout=timeout)


def _stalled(ctrl: CooperativeController, *arms: int, finished: tuple[int, ...] = ()) -> np.ndarray:
    z = ctrl.initial_internal()
    for a in arms:  # saturated stall timers
        z[ctrl._zb(a) + ctrl.cell.arms[a].n_dof] = 2.0 * ctrl.gains[a].stall_dwell
    for a in finished:
        z[ctrl._zb(a) + 2 * ctrl.cell.arms[a].n_dof + 3] = 1.0
    return z


def _supervise(ctrl: CooperativeController, z: np.ndarray, t: float = 1.0, q: np.ndarray = Q
               ) -> tuple[np.ndarray, list[str]]:
    st = ctrl.cell.state(q, np.zeros_like(q))
    return ctrl.supervise(t, st, ctrl(st, z), z)


def _far_goal() -> np.ndarray:
    return Q + np.array([1.0, 0.5, -1.0, -0.5, 0.8, 0.3])


def test_the_cell_is_engaged() -> None:
    cell = _cell()
    phi = cell.distances(Q)
    assert np.all(phi > cell.r) and np.all(phi < cell.R)


def test_a_stalled_arm_with_way_makes_the_others_back_off() -> None:
    cell = _cell()
    ctrl = _controller(cell, _far_goal())
    z1, events = _supervise(ctrl, _stalled(ctrl, 0))
    assert events == ["yield-start:b:to:a", "yield-start:c:to:a"]
    st = cell.state(Q, np.zeros_like(Q))
    offsets = ctrl.goal_offsets(z1)
    assert np.all(offsets[cell.slices[0]] == 0)  # arm 0 keeps its goal
    for y, k in ((1, 0), (2, 1)):  # pair k joins arm y to arm 0
        s = cell.slices[y]
        step = ctrl.q_goal[s] + offsets[s] - Q[s]
        assert np.linalg.norm(step) == pytest.approx(STEP, rel=1e-12)
        assert st.grad[k, s] @ step > 0  # backing off increases the distance to arm 0


def test_a_stalled_arm_without_way_backs_off_itself() -> None:
    cell = _cell()
    ctrl = _controller(cell, _far_goal())
    z1, events = _supervise(ctrl, _stalled(ctrl, 2))
    assert events == ["yield-start:c:to:a+b"]
    offsets = ctrl.goal_offsets(z1)
    assert np.any(offsets[cell.slices[2]] != 0)
    assert np.all(offsets[:4] == 0)


def test_parked_and_finished_arms_give_way() -> None:
    cell = _cell()
    goal = _far_goal()
    goal[cell.slices[0]] = Q[cell.slices[0]]  # arm 0 rests at its goal
    ctrl = _controller(cell, goal)
    z1, events = _supervise(ctrl, _stalled(ctrl, 2))
    assert events == ["yield-start:a:to:c"]  # the parked arm backs off first
    # still stalled a dwell later: only arm 1, which has way, is left, so arm 2 backs off
    z1[ctrl._zb(2) + 2] = 2.0 * ctrl.gains[2].stall_dwell
    _, events = _supervise(ctrl, z1, t=1.5)
    assert events == ["yield-start:c:to:b"]
    # an arm that reached its goal once ranks after every arm that has not
    ctrl2 = _controller(cell, _far_goal())
    _, events2 = _supervise(ctrl2, _stalled(ctrl2, 1, finished=(0,)))
    assert events2 == ["yield-start:a:to:b", "yield-start:c:to:b"]


def test_yield_ends_when_the_arm_with_way_arrives_or_times_out() -> None:
    cell = _cell()
    ctrl = _controller(cell, _far_goal(), timeout=5.0)
    z1, _ = _supervise(ctrl, _stalled(ctrl, 0))
    # still in the way and not yet arrived: the yield stays
    z2, events = _supervise(ctrl, z1, t=2.0)
    assert events == [] and np.array_equal(ctrl.goal_offsets(z2), ctrl.goal_offsets(z1))
    # arm 0 arrives at its goal: both yields end and the goals are restored
    q = Q.copy()
    q[cell.slices[0]] = ctrl.q_goal[cell.slices[0]]
    z3, events = _supervise(ctrl, z1, t=2.0, q=q)
    assert events == ["yield-end:b:clear", "yield-end:c:clear"]
    assert np.all(ctrl.goal_offsets(z3) == 0)
    # or the timeout passes
    z4, events = _supervise(ctrl, z1, t=6.5)
    assert events == ["yield-end:b:timeout", "yield-end:c:timeout"]
    assert np.all(ctrl.goal_offsets(z4) == 0)


def test_a_yielding_arm_at_its_retreat_backs_off_further() -> None:
    cell = _cell()
    ctrl = _controller(cell, _far_goal())
    z1, _ = _supervise(ctrl, _stalled(ctrl, 0))
    offsets = ctrl.goal_offsets(z1)
    q = Q.copy()
    s = cell.slices[1]
    q[s] = ctrl.q_goal[s] + offsets[s]  # arm 1 has reached its retreat, arm 0 still near
    assert cell.distances(q)[0] < cell.R[0]
    z2, events = _supervise(ctrl, z1, t=1.5, q=q)
    assert events == ["yield-step:b"]
    new = ctrl.q_goal[s] + ctrl.goal_offsets(z2)[s]
    assert np.linalg.norm(new - q[s]) == pytest.approx(STEP, rel=1e-12)


def test_unknown_detour_mode_is_refused() -> None:
    with pytest.raises(InputError, match="detour_mode"):
        CooperativeController(cell=_cell(), kind="cooperative", q_goal=Q, gains=(ArmGains(),) * 3,
                   detour_mode="sideways")


def test_four_arm_jam_is_resolved_by_yielding() -> None:
    s = load_scenario("four-planar-3link")
    assert s.controller.detour_mode == "yield"
    m = compute_metrics(build(s).simulate())
    # V rises beyond rtol V(0) under RK4: uncertified (issue 13, item 2)
    assert m["status"] == "uncertified" and not m["collided"]
    assert m["min_distance"] > s.safety.r
    assert m["converged"] and m["convergence_time"] < s.duration
    assert m["goal_switches"] > 0
    assert m["lyapunov_max_increase_between_switches"] <= 1e-4 * m["lyapunov_initial"]


def test_deadlock_study_writes_its_report(tmp_path: Path) -> None:
    from coavoid.studies.deadlocks import VARIANTS, reproduce_deadlocks

    report = reproduce_deadlocks(tmp_path, quick=True, progress=False,
                                 scenarios=("mirror-deadlock",))
    text = report.read_text()
    assert "## mirror-deadlock" in text and (tmp_path / "errors.png").stat().st_size > 5000
    rows = json.loads((tmp_path / "summary.json").read_text())["rows"]
    assert [r["variant"] for r in rows] == list(VARIANTS)
    by = {r["variant"]: r for r in rows}
    assert by["none"]["status"] == "collision"
    # V rises beyond rtol V(0) under RK4: uncertified (issue 13, item 2)
    assert by["plain"]["status"] == "uncertified" and not by["plain"]["converged"]
    # the perturbation ends the saddle deadlock within 3 s, and the escape is measured
    assert by["perturbation"]["converged"] and by["perturbation"]["escape_time"] > 0
    # every run counts its supervisor's remedies; without a supervisor there are none
    assert all(by[v]["n_deflect"] == by[v]["n_yield"] == by[v]["n_waypoint"] == 0
               for v in ("none", "plain", "perturbation"))
    assert "| deflections | yields | waypoints |" in text


def test_stage_counts_count_each_remedy_start() -> None:
    from coavoid.studies.deadlocks import stage_counts

    events = [(1.0, "detour-start:a"), (2.0, "detour-end:a:timeout"),
              (3.0, "yield-start:b:to:a"), (3.0, "yield-start:c:to:a"),
              (4.0, "yield-step:b"), (5.0, "waypoint-start:a"),
              (6.0, "waypoint-end:a:reached")]
    assert stage_counts(events) == {"deflect": 1, "yield": 2, "waypoint": 1}


def test_unknown_reproduction_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    from coavoid.cli import main

    assert main(["reproduce", "everything", "--out", "x"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "paper, deadlocks" in err
