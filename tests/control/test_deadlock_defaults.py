"""The default deadlock handling (``controller.deadlock = "auto"``;
coavoid.control.cooperative.deadlock, docs/math.md): what it fills in, where it does not,
and that it ends the mirror deadlock with none of the scenario's own deadlock keys."""

from __future__ import annotations

import dataclasses

import pytest

from coavoid.control.cooperative import deadlock as dl
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build
from coavoid.studies.deadlocks import variant


def _defaults(name: str):  # noqa: ANN202
    return variant(load_scenario(name), "default")


def test_a_two_arm_cell_gets_the_perturbation_and_the_escalating_supervisor() -> None:
    s = _defaults("mirror-deadlock")
    assert s.controller.deadlock == "auto" and s.controller.mu_eps == 0.0
    setup = build(s)
    c = setup.scenario.controller  # what ran, as scenario.json says it
    assert (c.detour_mode, c.detour_step, c.detour_timeout, c.deadlock_detector) == (
        "escalate", dl.DETOUR_STEP, dl.DETOUR_TIMEOUT, "stall")
    # the paper's gains (k_p = 100, no saturation): a tenth of k_p^2 x 1 rad
    assert [g.mu_eps for g in setup.controller.gains] == pytest.approx([1000.0, 1000.0])
    assert c.mu_eps == 1000.0 and [a.mu_eps for a in setup.scenario.arms] == [1000.0] * 2
    assert setup.controller.detour_step == dl.DETOUR_STEP


def test_given_keys_win_and_given_mode_keeps_them_off() -> None:
    s = _defaults("mirror-deadlock").replace(controller={"mu_eps": 50.0,
                                                         "detour_mode": "yield"})
    c = build(s).scenario.controller
    assert (c.mu_eps, c.detour_mode, c.detour_step) == (50.0, "yield", dl.DETOUR_STEP)
    off = build(load_scenario("paper-dual-2dof")).scenario.controller
    assert off.deadlock == "given" and (off.mu_eps, off.detour_step) == (0.0, 0.0)


def test_one_arm_and_no_avoidance_get_nothing() -> None:
    s = _defaults("mirror-deadlock")
    one = dataclasses.replace(s, arms=s.arms[:1])
    assert build(one).scenario.controller.detour_step == 0.0
    none = build(s.replace(controller={"kind": "none"})).scenario.controller
    assert (none.mu_eps, none.detour_step) == (0.0, 0.0)


def test_the_bounded_law_gets_a_perturbation_within_its_room_and_longer_detours() -> None:
    setup = build(_defaults("two-pandas-limits"))
    c = setup.scenario.controller
    assert c.detour_timeout == dl.DETOUR_TIMEOUT_BOUNDED and c.detour_mode == "escalate"
    ctl = setup.controller
    room = ctl.effort_limit - ctl.bounds.gravity
    for g, sl in zip(ctl.gains, setup.cell.slices, strict=True):
        assert 0.0 < g.mu_eps <= dl.C_ROOM * float(room[sl].min()) * (1 + 1e-12)
    assert setup.limits is not None and setup.limits.met  # the budget still fits


def test_the_defaults_end_the_mirror_deadlock() -> None:
    # measured: converged at 2.34 s (the paper's own perturbation: 2.40 s); without any
    # handling the arms rest at the saddle (tests/scenarios/test_scenarios_behaviour.py)
    setup = build(_defaults("mirror-deadlock").replace(duration=5.0))
    m = setup.run().metrics()
    assert m["converged"] and not m["collided"] and m["convergence_time"] < 4.0
