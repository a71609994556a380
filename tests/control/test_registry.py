"""The controller registry (coavoid.control.registry) and the options module it reads:
every registered kind builds through the API and through a scenario, the registry holds
exactly the kinds of options.CONTROLLER_KINDS, the defaults are one set of values, and the
scenario page documents every choice."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

import coavoid
from coavoid.control import options, registry
from coavoid.control.gains import ArmGains
from coavoid.errors import InputError, ScenarioError
from coavoid.scenarios import ControllerSpec, SafetySpec, load_scenario
from coavoid.scenarios.build import arm_gains, build
from coavoid.scenarios.variants import controller_variant

DOCS = Path(__file__).resolve().parents[2] / "docs"
PAPER_GOAL = np.array([np.pi / 3, 3 * np.pi / 4, 2 * np.pi / 3, np.pi / 2])


def test_registry_holds_exactly_the_kinds_of_options() -> None:
    assert tuple(registry.KINDS) == options.CONTROLLER_KINDS
    assert set(options.CLOSED_FORM_KINDS) | set(options.OPTIMISATION_KINDS) == set(
        options.CONTROLLER_KINDS)
    assert set(options.COMPARISON_KINDS) <= set(options.CONTROLLER_KINDS)
    for name, kind in registry.KINDS.items():
        assert kind.name == name
        cls = kind.controller_class()
        fields = {f.name for f in dataclasses.fields(cls)}
        assert set(registry.BASE_ARGUMENTS) <= fields, name
        assert set(kind.scenario_keys.values()) <= kind.option_names(), name
        assert set(kind.required) <= kind.option_names(), name
        assert set(kind.scenario_keys) <= {f.name for f in dataclasses.fields(ControllerSpec)}


@pytest.mark.parametrize("kind", options.CONTROLLER_KINDS)
def test_every_kind_builds_through_make_controller(kind: str) -> None:
    setup = build(load_scenario("paper-dual-2dof"))
    opts = {name: 0.01 for name in registry.get(kind).required}  # mpc: control_period
    ctrl = coavoid.make_controller(setup.cell, kind, q_goal=PAPER_GOAL, **opts)
    assert ctrl.kind == kind
    assert isinstance(ctrl, registry.get(kind).controller_class())
    assert ctrl.gains == tuple(ArmGains() for _ in range(2))  # the paper's gains


@pytest.mark.parametrize("kind", options.CONTROLLER_KINDS)
def test_every_kind_builds_through_a_scenario(kind: str) -> None:
    variant = controller_variant(load_scenario("paper-dual-2dof"), kind)
    assert not isinstance(variant, str)
    setup = build(variant)
    assert setup.controller.kind == kind
    assert isinstance(setup.controller, registry.get(kind).controller_class())
    np.testing.assert_array_equal(setup.controller.q_goal, PAPER_GOAL)
    assert setup.controller.gains == tuple(ArmGains() for _ in range(2))


def test_unknown_kind_is_refused_once_with_every_valid_kind() -> None:
    with pytest.raises(InputError, match="unknown controller kind 'pid'; valid: cooperative, "):
        registry.get("pid")
    with pytest.raises(ScenarioError, match="unknown controller kind 'pid'"):
        ControllerSpec(kind="pid")


def test_defaults_are_the_options_module() -> None:
    assert ArmGains() == ArmGains(k_p=options.K_P, k_v=options.K_V, mu_o=options.MU_O)
    c = ControllerSpec()
    assert (c.kind, c.kp, c.kv, c.ka, c.delta, c.mu_o) == (
        options.CONTROLLER_KIND, options.K_P, options.K_V, options.K_A, options.DELTA,
        options.MU_O)
    assert (c.cbf_alpha1, c.cbf_alpha2, c.qp_solver, c.mpc_horizon) == (
        options.CBF_ALPHA1, options.CBF_ALPHA2, options.QP_SOLVER, options.MPC_HORIZON)
    s = SafetySpec(r=options.R_COLLISION, R=options.R_DETECTION)
    assert (s.geometry, s.link_radius) == (options.GEOMETRY, options.LINK_RADIUS)
    # a controller spec's gains map onto ArmGains by GAIN_KEYS, without renaming anything else
    gain_fields = {f.name for f in dataclasses.fields(ArmGains)}
    assert set(options.GAIN_KEYS.values()) == gain_fields
    arm = load_scenario("paper-dual-2dof").arms[0]
    assert arm_gains(c, arm) == ArmGains()


def test_scenario_page_lists_every_option_value() -> None:
    """Every enumeration of options.py that a scenario file can set is on the page."""
    text = (DOCS / "scenarios.md").read_text(encoding="utf-8")
    not_scenario_values = {"CBF_CURVATURES",  # an option of the class, not a scenario key
                           "PHIDOT_FORMS",  # likewise (docs/api.md)
                           "PERTURBATIONS"}  # key names, documented as keys
    checked = 0
    for name in dir(options):
        values = getattr(options, name)
        if (not name.isupper() or name in not_scenario_values or not isinstance(values, tuple)
                or not all(isinstance(v, str) for v in values)):
            continue
        for value in values:
            assert f'`"{value}"`' in text, (name, value)
            checked += 1
    assert checked > 25
