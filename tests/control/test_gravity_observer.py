"""The bounded law's gravity observer (``controller.gravity_observer``; docs/math.md,
Bounded torques, A model error): it holds an arm whose model masses are off, within the
limits; it does nothing without a model error; its reserve keeps the torque bound."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from coavoid.control.cooperative.budget import torque_bound
from coavoid.errors import ScenarioError
from coavoid.model.bounds import joint_box
from coavoid.scenarios import loads_scenario
from coavoid.scenarios.build import build
from coavoid.scenarios.catalog import builtin_scenarios

pytest.importorskip("mujoco")

HOLD = """
name = "panda-hold"
duration = 3.0
dt = 0.001
[controller]
kind = "cooperative"
[safety]
r = 0.04
R = 0.2
geometry = "end-effector"
[plant]
engine = "mujoco"
[[arms]]
name = "left"
model = "urdf:panda"
q0 = [0.0, 0.3, 0.0, -1.8, 0.0, 2.1, 0.8]
q_goal = [0.0, 0.3, 0.0, -1.8, 0.0, 2.1, 0.8]
"""


def _hold(mass_factor: float, share: float):
    """A Panda told to hold its pose, on MuJoCo, its controller's masses scaled."""
    s = loads_scenario(HOLD).replace(plant={"mass_factor": mass_factor},
                                     controller={"gravity_observer": share})
    setup = build(s)
    res = setup.simulate_mujoco()
    dev = np.linalg.norm(res.q - res.q[0], axis=1)
    return setup, res, dev


@pytest.mark.parametrize("mass_factor", [0.9, 1.1])
def test_the_observer_holds_an_arm_whose_model_masses_are_off(mass_factor) -> None:
    # measured: without the observer the arm sags 1.47 (0.9) and 1.42 rad (1.1) in 3 s:
    # its level's tracking torque is about 1 N m, the gravity error about 6 N m
    _, res, dev = _hold(mass_factor, 0.0)
    assert dev.max() > 1.0
    # with it, 0.038 and 0.034 rad at most, and back within 0.006 rad at 3 s
    setup, res, dev = _hold(mass_factor, 0.15)
    assert dev.max() < 0.06 and dev[-1] < 0.25 * dev.max()
    m = res.metrics()
    assert not m["collided"] and m["max_torque_ratio"] <= 1.0
    # the reserve: the observer's share of every joint's gravity bound
    ctl = setup.controller
    assert np.allclose(ctl.budget.const - ctl._brake_cap, 0.15 * ctl.bounds.gravity)


def test_without_a_model_error_the_observer_changes_nothing() -> None:
    _, off, dev_off = _hold(1.0, 0.0)
    _, on, dev_on = _hold(1.0, 0.15)
    assert dev_off.max() < 1e-6 and dev_on.max() < 1e-6
    # its estimate stays at the integration error's size (states: the reference, then s)
    assert np.max(np.abs(on.u - off.u)) < 1e-3


# the paper example within its limits, with the observer: the torque bound still holds
# wherever V is within the level, whatever the estimate (it is clipped to the reserve)
SCENARIO = builtin_scenarios()["paper-limits"].read_text(encoding="utf-8")


@pytest.fixture(scope="module")
def observed():
    return build(loads_scenario(SCENARIO).replace(controller={"gravity_observer": 0.2}))


unit = st.floats(0.0, 1.0, allow_nan=False)
signed = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=100, deadline=None)
@given(fractions=st.lists(unit, min_size=4, max_size=4),
       direction=st.lists(signed, min_size=4, max_size=4),
       estimate=st.lists(st.floats(-1e3, 1e3, allow_nan=False), min_size=4, max_size=4),
       share=st.floats(0.0, 0.999, allow_nan=False))
def test_the_torque_bound_holds_with_any_estimate(observed, fractions, direction, estimate,
                                                   share) -> None:
    import copy

    cell = observed.cell
    ctl = copy.copy(observed.controller)
    ctl.effort_limit = np.full(cell.n_dof, np.inf)  # the budget unchanged, no final clip
    lo = np.concatenate([joint_box(a)[0] for a in cell.arms])
    hi = np.concatenate([joint_box(a)[1] for a in cell.arms])
    q = lo + np.asarray(fractions) * (hi - lo)
    n = cell.n_dof
    z = ctl.initial_internal(q0=q)
    assert z.shape == (ctl.n_internal,) and np.all(z[-n:] == 0.0)
    z[-n:] = estimate  # any observer state: the estimate is clipped to the reserve
    still = ctl(cell.state(q, np.zeros(n)), z)
    room = ctl.level - still.V
    assume(room > 0.0)
    M = cell.state(q, np.zeros(n)).M
    d = np.asarray(direction, dtype=float)
    assume(float(d @ M @ d) > 1e-12)
    qd = d * math.sqrt(2.0 * share * room / float(d @ M @ d))
    state = cell.state(q, qd)
    out = ctl(state, z)
    assert np.all(np.abs(out.u) <= torque_bound(ctl.level, ctl.budget) + 1e-9)
    assert np.all(np.abs(out.u + state.G) <= observed.controller.budget.effort + 1e-9)


def test_the_observer_is_the_bounded_laws_and_a_share_below_1() -> None:
    unbounded = loads_scenario(HOLD).replace(controller={"limits": "none", "kp": 6.0,
                                                         "gravity_observer": 0.1})
    with pytest.raises(ScenarioError, match="gravity_observer: is the bounded law's"):
        build(unbounded)
    with pytest.raises(ScenarioError, match="gravity_observer: .*between 0 and 0.99"):
        loads_scenario(HOLD.replace('kind = "cooperative"',
                                    'kind = "cooperative"\ngravity_observer = 1.0'))
