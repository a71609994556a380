"""The compiled supervisor trigger: where it is False, the detour supervisor does nothing.

Random states and controller states of a three-arm cell (every pair engaged or not), in
every detour mode, drawn near the predicate's thresholds (saturated timers, goals and
detour goals reached or nearly, detours timed out or nearly).
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from coavoid import ArmGains, CooperativeController
from coavoid.control.cooperative.trigger import supervisor_may_act
from conftest import MEETING_Q, three_arm_meeting_cell

DWELL = 0.5
TOL = 0.05
ERR = 0.05
TIMEOUT = 2.0


CELL = three_arm_meeting_cell()
Q = MEETING_Q
GAINS = (ArmGains(k_p=5.0, k_v=2.0, mu_eps=1.0, stall_dwell=DWELL, stall_error=ERR),) * 3


def _near(threshold: float) -> st.SearchStrategy[float]:
    """A distance at, just below, just above, or well away from ``threshold``."""
    return st.one_of(st.sampled_from([0.0, threshold, threshold * (1 - 1e-12),
                                      threshold * (1 + 1e-12)]),
                     st.floats(0.0, 3.0 * threshold))


def _vector(draw: st.DrawFn, size: float) -> np.ndarray:
    d = np.array([draw(st.floats(-1.0, 1.0)) for _ in range(2)])
    n = np.linalg.norm(d)
    return np.zeros(2) if n == 0 else d / n * size


@settings(max_examples=150)
@given(data=st.data(), mode=st.sampled_from(["deflect", "yield", "escalate"]),
       spread=st.sampled_from([0.0, 0.3, 1.5]))
def test_false_means_the_supervisor_does_nothing(data: st.DataObject, mode: str,
                                                  spread: float) -> None:
    draw = data.draw
    t = draw(st.sampled_from([0.0, 1.0, 3.0, 10.0]))
    q = Q + spread * np.array([draw(st.floats(-1.0, 1.0)) for _ in range(6)])
    goal = q.copy()
    z = np.zeros(2 * 6 + 6 * 3)
    ctrl = CooperativeController(cell=CELL, kind="cooperative", q_goal=goal, gains=GAINS,
                                 detour_step=draw(st.sampled_from([0.0, 0.3])),
                                 detour_mode=mode, detour_timeout=TIMEOUT, detour_tol=TOL)
    for a in range(3):
        s = CELL.slices[a]
        zb = ctrl._zb(a)
        goal[s] = q[s] - _vector(draw, draw(_near(ERR)))  # parked or not
        z[zb + 2] = draw(st.sampled_from([0.0, 2 * DWELL, 2 * DWELL - 1e-9,
                                          2 * DWELL - 2e-9, 0.7 * DWELL]))
        if draw(st.booleans()):  # a detour / yield under way
            z[zb + 5] = draw(st.sampled_from([1e-12, t - TIMEOUT, t - TIMEOUT - 1e-9, t]))
            z[zb + 3:zb + 5] = q[s] - goal[s] - _vector(draw, draw(_near(TOL)))
            if mode != "deflect" and draw(st.booleans()):  # escalate: a deflection or a yield
                z[zb + 6] = float(draw(st.integers(1, 7)) & ~(1 << a) or 1 << (a + 1) % 3)
        if mode != "deflect":
            z[zb + 7] = float(draw(st.booleans()))
        if mode == "escalate":  # the stage and the goal error at the last escalation
            z[zb + 8] = float(draw(st.integers(0, 2)))
            z[zb + 9] = draw(st.sampled_from([0.0, 0.5, 2.0]))
        z[zb:zb + 2] = [draw(st.floats(-0.1, 0.1)) for _ in range(2)]
    ctrl.q_goal[:] = goal
    state = CELL.state(q, np.zeros(6))
    out = ctrl(state, z)
    acts = supervisor_may_act(ctrl.trigger_params(), t, state.q, state.phi, z)
    z_new, labels = ctrl.supervise(t, state, out, z.copy())
    if not acts:
        assert labels == []
        assert np.array_equal(z_new, z)


def test_the_trigger_fires_where_the_supervisor_acts() -> None:
    """A saturated stall timer of an engaged arm starts a detour, and the trigger fires."""
    goal = Q + np.array([1.0, 0.5, -1.0, -0.5, 0.8, 0.3])
    ctrl = CooperativeController(cell=CELL, kind="cooperative", q_goal=goal, gains=GAINS,
                                 detour_step=0.3)
    z = ctrl.initial_internal()
    state = CELL.state(Q, np.zeros(6))
    p = ctrl.trigger_params()
    assert not supervisor_may_act(p, 1.0, state.q, state.phi, z)
    z[ctrl._zb(0) + 2] = 2 * DWELL
    assert supervisor_may_act(p, 1.0, state.q, state.phi, z)
    assert ctrl.supervise(1.0, state, ctrl(state, z), z)[1] == ["detour-start:a"]
