"""The escalating supervisor (``detour_mode = "escalate"``): each stall of an arm that made
no progress since its last one takes the next stage (deflect, yield, waypoint), progress
starts it over, the waypoint is clear, and two arms never yield to each other."""

from __future__ import annotations

import numpy as np
import pytest

from coavoid import ArmGains, CooperativeController
from coavoid.control.cooperative.supervisor import WAYPOINT_CHECKS
from coavoid.control.options import ESCALATION_PROGRESS
from conftest import MEETING_Q, three_arm_meeting_cell

STEP = 0.3


CELL = three_arm_meeting_cell()
Q = MEETING_Q
GOAL = Q + np.array([1.0, 0.5, -1.0, -0.5, 0.8, 0.3])


def _controller(step: float = STEP) -> CooperativeController:
    return CooperativeController(cell=CELL, kind="cooperative", q_goal=GOAL.copy(),
                                 gains=(ArmGains(k_p=5.0, k_v=2.0, mu_eps=1.0),) * 3,
                                 detour_step=step, detour_mode="escalate", detour_timeout=5.0)


def _slots(ctrl: CooperativeController, a: int) -> tuple[int, int]:
    """Indices of arm a's stall timer and of its stage (the goal error follows it)."""
    m = CELL.arms[a].n_dof
    zb = ctrl._zb(a)
    return zb + m, zb + 2 * m + 4


def _stall(ctrl: CooperativeController, z: np.ndarray, a: int) -> np.ndarray:
    z = z.copy()
    z[_slots(ctrl, a)[0]] = 2.0 * ctrl.gains[a].stall_dwell
    return z


def _clear(ctrl: CooperativeController, z: np.ndarray) -> np.ndarray:
    """End every detour and yield (as their ends do), keeping stages and records."""
    z = z.copy()
    for a in range(3):
        m = CELL.arms[a].n_dof
        zb = ctrl._zb(a)
        z[zb + m:zb + 2 * m + 3] = 0.0
    return z


def _supervise(ctrl: CooperativeController, z: np.ndarray, t: float, q: np.ndarray = Q
               ) -> tuple[np.ndarray, list[str]]:
    st = CELL.state(q, np.zeros_like(q))
    return ctrl.supervise(t, st, ctrl(st, z), z)


def test_stalls_without_progress_escalate_deflect_yield_waypoint_then_start_over() -> None:
    ctrl = _controller()
    z = ctrl.initial_internal()
    stage = _slots(ctrl, 0)[1]
    seen = []
    for t in (1.0, 2.0, 3.0, 4.0):
        z, events = _supervise(ctrl, _stall(ctrl, z, 0), t)
        seen.append(events)
        z = _clear(ctrl, z)
    assert seen[0] == ["detour-start:a"]
    assert seen[1] == ["yield-start:b:to:a", "yield-start:c:to:a"]  # a has priority
    assert seen[2] == ["waypoint-start:a"]
    assert seen[3] == ["detour-start:a"]  # after the waypoint: deflect again
    assert z[stage] == 1.0
    assert z[stage + 1] == pytest.approx(np.linalg.norm(Q[:2] - GOAL[:2]))


def test_progress_since_the_last_stall_repeats_the_remedy_that_helped() -> None:
    ctrl = _controller()
    z, _ = _supervise(ctrl, _stall(ctrl, ctrl.initial_internal(), 0), 1.0)  # deflect
    z = _clear(ctrl, z)  # now at stage 1 (yield)
    e0 = np.linalg.norm(Q[:2] - GOAL[:2])
    for fraction, expected in ((0.5 * ESCALATION_PROGRESS, "yield-start:b:to:a"),
                               (1.5 * ESCALATION_PROGRESS, "detour-start:a")):
        q = Q.copy()
        q[:2] = GOAL[:2] + (1.0 - fraction) * (Q[:2] - GOAL[:2])  # closer by `fraction`
        assert np.linalg.norm(q[:2] - GOAL[:2]) == pytest.approx((1 - fraction) * e0)
        _, events = _supervise(ctrl, _stall(ctrl, z, 0), 2.0, q)
        assert events[0] == expected  # no progress: the next remedy; progress: the same


def test_the_waypoint_is_clear_of_the_other_arms_and_moves_the_goal() -> None:
    ctrl = _controller()
    z = ctrl.initial_internal()
    z[_slots(ctrl, 0)[1]] = 2.0  # the waypoint stage
    z, events = _supervise(ctrl, _stall(ctrl, z, 0), 1.0)
    assert events == ["waypoint-start:a"]
    target = GOAL[:2] + ctrl.goal_offsets(z)[:2]
    step = float(np.linalg.norm(target - Q[:2]))
    assert STEP * (1 - 1e-9) <= step <= 2 * STEP * (1 + 1e-9)
    theirs = [0, 1]  # the pairs of arm a
    for lam in WAYPOINT_CHECKS:
        q = Q.copy()
        q[:2] = Q[:2] + lam * (target - Q[:2])
        phi = CELL.distances(q)[theirs]
        floor = CELL.R[theirs] if lam == 1.0 else CELL.r[theirs] + 0.5 * (
            CELL.R[theirs] - CELL.r[theirs])
        assert np.all(phi >= floor)
    # reproducible: the same stall at the same time plans the same waypoint
    z2, _ = _supervise(ctrl, _stall(ctrl, _set_stage(ctrl, 2), 0), 1.0)
    assert np.array_equal(ctrl.goal_offsets(z2), ctrl.goal_offsets(z))


def _set_stage(ctrl: CooperativeController, stage: int) -> np.ndarray:
    z = ctrl.initial_internal()
    z[_slots(ctrl, 0)[1]] = float(stage)
    return z


def test_no_clear_waypoint_yields_instead() -> None:
    ctrl = _controller(step=1e-3)  # waypoints within 2 mrad stay inside R of the others
    z = _set_stage(ctrl, 2)
    z, events = _supervise(ctrl, _stall(ctrl, z, 0), 1.0)
    # (the 1 mrad retreats are reached at once, within detour_tol: each yields a step on)
    assert events[:2] == ["yield-start:b:to:a", "yield-start:c:to:a"]
    assert not any(lab.startswith("waypoint") for lab in events)
    assert z[_slots(ctrl, 0)[1]] == 2.0  # it stays at the waypoint stage


def test_two_stalled_arms_never_yield_to_each_other() -> None:
    ctrl = _controller()
    z = ctrl.initial_internal()
    for a in (0, 1):
        z[_slots(ctrl, a)[1]] = 1.0  # both at the yield stage
    for t in (1.0, 2.0, 3.0):
        z, events = _supervise(ctrl, _stall(ctrl, _stall(ctrl, z, 0), 1), t)
        masks = [int(z[ctrl._zb(a) + 2 * 2 + 2]) for a in range(3)]
        assert masks[0] == 0  # arm a (first, not parked) never yields
        assert not (masks[0] >> 1 & 1 and masks[1] >> 0 & 1)  # never both ways
        assert all(not lab.startswith("yield-start:a") for lab in events)


def test_a_parked_partner_in_the_way_is_made_to_yield_first() -> None:
    ctrl = _controller()
    ctrl.q_goal[CELL.slices[1]] = Q[CELL.slices[1]]  # arm b rests at its goal
    z, events = _supervise(ctrl, _stall(ctrl, ctrl.initial_internal(), 0), 1.0)
    assert events[0] == "yield-start:b:to:a"  # not a deflection of arm a
    assert not any(lab.startswith("detour-start") for lab in events)
    assert z[_slots(ctrl, 0)[1]] == 2.0  # the next stall without progress plans a waypoint
