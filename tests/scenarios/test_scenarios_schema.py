"""Tests of the scenario TOML schema (coavoid.scenarios.schema, docs/scenarios.md)."""

from __future__ import annotations

import copy
import json
import math
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from coavoid.errors import InputError, ScenarioError
from coavoid.scenarios import (
    ArmSpec,
    ControllerSpec,
    PairSpec,
    SafetySpec,
    Scenario,
    builtin_description,
    builtin_scenarios,
    load_scenario,
    loads_scenario,
    parse_scenario,
)

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

PI = math.pi
PAPER = "paper-dual-2dof"

MINIMAL_TOML = """
name = "minimal"
duration = 2.0
dt = 0.01

[safety]
r = 0.1
R = 0.6

[[arms]]
model = "planar"
links = [1.0, 0.5]
q0 = [0.0, 0.0]
q_goal = [1.0, 1.0]

[[arms]]
model = "planar"
links = [1.0, 0.5]
base = [2.0, 0.0]
q0 = [3.0, 0.0]
q_goal = [2.0, 0.5]
"""


def paper_data() -> dict[str, Any]:
    """A fresh mutable copy of the paper scenario as raw TOML data."""
    with builtin_scenarios()[PAPER].open("rb") as fh:
        return copy.deepcopy(tomllib.load(fh))


def refused(data: Any) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    return info.value


def check_error(exc: ScenarioError, field: str | None, *words: str) -> None:
    assert isinstance(exc, ScenarioError)
    assert isinstance(exc, InputError)
    assert exc.field == field
    text = str(exc)
    assert "\n" not in text, text
    assert text.strip() == text and text, text
    if field is not None:
        assert text.startswith(field), text
        assert field.rsplit(".", 1)[-1].split("[")[0] in text
    for word in words:
        assert word in text, (word, text)


# --------------------------------------------------------------------------- loading


def test_paper_scenario_has_the_spec_values() -> None:
    s = load_scenario(PAPER)
    assert s.name == PAPER
    assert s.description
    assert s.duration == 8.0
    assert s.dt == 0.001
    assert s.integrator == "rk4"
    c = s.controller
    assert c.kind == "cooperative"
    assert c.kp == 100.0
    assert c.kp_reading == "eq11"
    assert c.mu_o == math.inf
    assert (c.kv, c.ka, c.delta) == (1000.0, 0.5, 0.1)
    assert (c.rho, c.mu_eps, c.k_eps) == (0.0, 0.0, 0.0)
    assert s.safety.r == 0.1
    assert s.safety.R == 0.6
    assert s.safety.geometry == "end-effector"
    assert s.safety.pairs == ()
    assert len(s.arms) == 2 and s.n_arms == 2
    a, b = s.arms
    for arm in s.arms:
        assert arm.model == "planar"
        assert arm.n_dof == 2
        assert arm.links == (1.0, 1.0)
        assert arm.masses == (1.0, 1.0)
        assert arm.com == (0.5, 0.5)
        assert arm.inertias == (1.0, 1.0)
        assert arm.qd0 == (0.0, 0.0)
        assert isinstance(arm.q0, tuple)
    assert (a.name, b.name) == ("arm0", "arm1")
    assert a.base == (0.0, 0.0, 0.0)
    assert b.base == (0.3, 0.0, 0.0)
    assert a.q0 == pytest.approx((2 * PI / 3, PI / 2), abs=1e-15)
    assert a.q_goal == pytest.approx((PI / 3, 3 * PI / 4), abs=1e-15)
    assert b.q0 == a.q_goal
    assert b.q_goal == a.q0
    assert s.source == str(builtin_scenarios()[PAPER])


def test_load_by_path_and_pathlike(tmp_path: Path) -> None:
    target = tmp_path / "mine.toml"
    target.write_text(MINIMAL_TOML, encoding="utf-8")
    for arg in (target, str(target)):
        s = load_scenario(arg)
        assert s.name == "minimal"
        assert s.source == str(target)


def test_builtin_path_equals_builtin_name() -> None:
    assert load_scenario(builtin_scenarios()[PAPER]) == load_scenario(PAPER)


def test_builtin_scenarios_sorted_and_described() -> None:
    found = builtin_scenarios()
    assert PAPER in found
    assert list(found) == sorted(found)
    for name, path in found.items():
        assert path.suffix == ".toml" and path.is_file() and path.stem == name
    assert "paper" in builtin_description(PAPER).lower()
    assert "\n" not in builtin_description(PAPER)


def test_builtin_description_unknown_name() -> None:
    with pytest.raises(ScenarioError) as info:
        builtin_description("no-such-scenario")
    check_error(info.value, None, "no-such-scenario", PAPER)


@pytest.mark.parametrize("name", sorted(builtin_scenarios()))
def test_every_builtin_scenario_loads(name: str) -> None:
    s = load_scenario(name)
    assert s.name == name, "a built-in scenario's name should match its file name"
    assert builtin_description(name), "built-in scenarios need a description line"
    assert parse_scenario(s.to_dict(), source=s.source) == s


def test_missing_file_names_path_and_points_to_builtin_list(tmp_path: Path) -> None:
    missing = tmp_path / "nope.toml"
    with pytest.raises(ScenarioError) as info:
        load_scenario(missing)
    check_error(info.value, None, str(missing), "coavoid scenarios")
    with pytest.raises(ScenarioError) as info:
        load_scenario("not-a-builtin")
    check_error(info.value, None, "not-a-builtin", "coavoid scenarios")


def test_directory_is_refused(tmp_path: Path) -> None:
    with pytest.raises(ScenarioError) as info:
        load_scenario(tmp_path)
    check_error(info.value, None, str(tmp_path))


def test_invalid_toml_file(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "x"\nduration = \n[safety\n', encoding="utf-8")
    with pytest.raises(ScenarioError) as info:
        load_scenario(bad)
    check_error(info.value, None, f"invalid TOML in {bad}: ")


def test_non_utf8_file(tmp_path: Path) -> None:
    bad = tmp_path / "latin1.toml"
    bad.write_bytes('name = "caf\u00e9"\n'.encode("latin-1"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(bad)
    check_error(info.value, None, f"invalid TOML in {bad}: ")


def test_invalid_toml_string() -> None:
    with pytest.raises(ScenarioError) as info:
        loads_scenario("name = = 3")
    check_error(info.value, None, "invalid TOML in <string>: ")
    with pytest.raises(ScenarioError) as info:
        loads_scenario("name = = 3", source="inline")
    check_error(info.value, None, "invalid TOML in inline: ")


def test_top_level_not_a_table() -> None:
    check_error(refused([1, 2]), None, "table")


# --------------------------------------------------------------------------- round trip


def test_round_trip_to_dict() -> None:
    s = load_scenario(PAPER)
    d = s.to_dict()
    assert "source" not in d
    assert d["controller"]["mu_o"] == "inf"
    text = json.dumps(d, allow_nan=False)  # plain JSON, no NaN/Infinity tokens
    again = parse_scenario(json.loads(text), source=s.source)
    assert again == s


def test_round_trip_with_overrides() -> None:
    data = paper_data()
    data["controller"].update(mu_eps=2.0, k_eps=1.0, eta=3.0, rho=0.5, rho_eps=0.01)
    data["safety"]["pairs"] = [{"arms": [1, 0], "r": 0.05, "ka": 2.0}]
    data["arms"][0].update(name="left", kp=50.0, mu_o=math.inf, kv=10.0, rho=0.0, mu_eps=3.0)
    data["arms"][1].update(name="right", base=[0.3, 0.0, 0.25], qd0=[0.1, -0.1])
    s = parse_scenario(data)
    assert s.safety.pairs == (PairSpec(arms=(1, 0), r=0.05, ka=2.0),)
    assert s.arms[0].mu_o == math.inf
    assert s.arms[1].base == (0.3, 0.0, 0.25)
    d = s.to_dict()
    assert d["safety"]["pairs"] == [{"arms": [1, 0], "r": 0.05, "ka": 2.0}]
    assert d["arms"][0]["mu_o"] == "inf"
    assert "kp" not in d["arms"][1]  # None overrides are dropped (TOML has no null)
    assert parse_scenario(json.loads(json.dumps(d, allow_nan=False))) == s


@settings(max_examples=50, deadline=None)
@given(
    kv=st.floats(min_value=1e-6, max_value=1e6),
    mu_o=st.one_of(st.just(math.inf), st.floats(min_value=1e-3, max_value=1e3)),
    q=st.lists(st.floats(min_value=-10, max_value=10), min_size=2, max_size=2),
)
def test_round_trip_property(kv: float, mu_o: float, q: list[float]) -> None:
    data = paper_data()
    data["controller"]["kv"] = kv
    data["controller"]["mu_o"] = mu_o
    data["arms"][0]["q0"] = q
    s = parse_scenario(data)
    assert s.controller.kv == kv and s.arms[0].q0 == tuple(q)
    assert parse_scenario(s.to_dict()) == s


# --------------------------------------------------------------------------- defaults


def test_defaults_filled_in() -> None:
    s = loads_scenario(MINIMAL_TOML)
    assert s.source == "<string>"
    assert s.description == ""
    assert s.integrator == "rk4"
    assert (s.rtol, s.atol) == (1e-7, 1e-9)
    assert s.gravity == (0.0, -9.81)
    assert s.wall_time_limit == 600.0
    assert s.controller == ControllerSpec()
    assert s.safety.geometry == "end-effector"
    a, b = s.arms
    assert (a.name, b.name) == ("arm0", "arm1")
    assert a.masses == (1.0, 1.0)
    assert a.com == (0.5, 0.25)
    assert a.inertias == pytest.approx((1.0 / 12.0, 0.25 / 12.0))
    assert a.base == (0.0, 0.0, 0.0)
    assert b.base == (2.0, 0.0, 0.0)
    assert a.qd0 == (0.0, 0.0)
    assert a.kp is None and a.mu_o is None


def test_inertia_default_uses_given_masses() -> None:
    data = paper_data()
    arm = data["arms"][0]
    del arm["inertias"], arm["com"]
    arm["masses"] = [2.0, 3.0]
    arm["links"] = [1.0, 2.0]
    s = parse_scenario(data)
    assert s.arms[0].inertias == pytest.approx((2.0 / 12.0, 3.0 * 4.0 / 12.0))
    assert s.arms[0].com == (0.5, 1.0)


def test_controller_defaults() -> None:
    c = ControllerSpec()
    assert c.kind == "cooperative" and c.kp == 100.0 and c.kp_reading == "eq11"
    assert c.mu_o == math.inf and c.kv == 1000.0 and c.ka == 0.5 and c.delta == 0.1
    assert c.deadlock_detector == "stall"
    assert (c.stall_speed, c.stall_error, c.stall_dwell, c.stall_filter) == (
        0.05, 0.05, 0.3, 0.05)
    assert c.eta is None


def test_cbf_qp_defaults_match_the_controller() -> None:
    from coavoid.control.cbf_qp import controller as cbf_qp

    c = ControllerSpec()
    assert (c.cbf_alpha1, c.cbf_alpha2) == (cbf_qp.DEFAULT_ALPHA1, cbf_qp.DEFAULT_ALPHA2)
    assert c.qp_solver == cbf_qp.DEFAULT_QP_SOLVER == cbf_qp.QP_SOLVERS[0]
    assert c.cbf_weight == cbf_qp.WEIGHTS[0] and c.cbf_margin == 0.0
    assert c.torque_limit == math.inf


def test_torque_limit_inf_and_round_trip() -> None:
    text = MINIMAL_TOML.replace("[safety]", "[controller]\nkind = \"cbf-qp\"\n"
                                "torque_limit = 50.0\nqp_solver = \"osqp\"\n\n[safety]")
    text = text.replace('links = [1.0, 0.5]\nbase', 'links = [1.0, 0.5]\ntorque_limit = inf\nbase')
    s = loads_scenario(text)
    assert s.controller.torque_limit == 50.0 and s.arms[1].torque_limit == math.inf
    assert parse_scenario(s.to_dict(), source=s.source) == s


def test_arm_limits_a_number_or_one_per_joint_and_round_trip() -> None:
    text = MINIMAL_TOML.replace('links = [1.0, 0.5]\nq0', 'links = [1.0, 0.5]\n'
                                'torque_limit = [40, inf]\nvelocity_limit = 2.5\nq0', 1)
    s = loads_scenario(text)
    assert s.arms[0].torque_limit == (40.0, math.inf) and s.arms[0].velocity_limit == 2.5
    assert s.arms[1].torque_limit is None and s.arms[1].velocity_limit is None
    assert s.to_dict()["arms"][0]["torque_limit"] == [40.0, "inf"]
    assert parse_scenario(s.to_dict(), source=s.source) == s
    assert parse_scenario(json.loads(json.dumps(s.to_dict())), source=s.source) == s


@pytest.mark.parametrize("key", ["torque_limit", "velocity_limit"])
@pytest.mark.parametrize("value, words", [
    (-1.0, "> 0"), (0.0, "> 0"), (math.nan, "nan"), ([1.0, 2.0, 3.0], "one value per joint"),
    ([], "one value per joint"), ([1.0, -2.0], "element 1"), ("fast", "a string"),
    ([1.0, "x"], "element 1"), (True, "a boolean"), (1e12, "sane range")])
def test_arm_limits_refused_naming_the_field(key: str, value: object, words: str) -> None:
    data = loads_scenario(MINIMAL_TOML).to_dict()
    data["arms"][1][key] = value
    check_error(refused(data), f"arms[1].{key}", words)


def test_plant_torque_limit_urdf_and_round_trip() -> None:
    data = loads_scenario(MINIMAL_TOML).to_dict()
    data["plant"] = {"engine": "mujoco", "torque_limit": "urdf"}
    s = parse_scenario(data)
    assert s.plant.torque_limit == "urdf" and "torque_limit" in s.plant.changed()
    assert parse_scenario(s.to_dict(), source=s.source) == s
    data["plant"]["torque_limit"] = "URDF"
    assert parse_scenario(data).plant.torque_limit == "urdf"
    for bad, words in (("urdf2", "urdf"), (-5.0, "> 0"), ([1.0, 2.0, 3.0], "per arm")):
        data["plant"]["torque_limit"] = bad
        check_error(refused(data), "plant.torque_limit", words)
    data["plant"] = {"torque_limit": "urdf"}  # a MuJoCo key, refused on coavoid's plant
    check_error(refused(data), "plant.torque_limit", "mujoco")


def test_integers_accepted_as_floats() -> None:
    s = loads_scenario(MINIMAL_TOML.replace("duration = 2.0", "duration = 2"))
    assert s.duration == 2.0 and isinstance(s.duration, float)
    assert isinstance(s.arms[0].q0[0], float)


def test_direct_construction_validates_and_fills_defaults() -> None:
    arm = ArmSpec(model="planar", links=[1.0], q0=[0.0], q_goal=[1.0], base=[1.0, 2.0])  # type: ignore[arg-type]
    assert arm.links == (1.0,) and arm.base == (1.0, 2.0, 0.0)
    assert arm.com == (0.5,) and arm.inertias == (1.0 / 12.0,) and arm.qd0 == (0.0,)
    s = Scenario(name="direct", duration=1.0, dt=0.01, safety=SafetySpec(r=0.1, R=0.5),
                 arms=(arm, arm))
    assert [a.name for a in s.arms] == ["arm0", "arm1"]
    with pytest.raises(ScenarioError) as info:
        ArmSpec(model="planar", links=(1.0,), q0=(0.0, 0.0), q_goal=(0.0,))
    check_error(info.value, "q0", "1")
    with pytest.raises(ScenarioError) as info:
        ControllerSpec(kv=-1.0)
    check_error(info.value, "kv", "> 0")


def test_mu_o_inf_allowed() -> None:
    text = MINIMAL_TOML.replace("[safety]", "[controller]\nmu_o = inf\n\n[safety]")
    text = text.replace('links = [1.0, 0.5]\nbase', 'links = [1.0, 0.5]\nmu_o = inf\nbase')
    s = loads_scenario(text)
    assert s.controller.mu_o == math.inf
    assert s.arms[1].mu_o == math.inf


# --------------------------------------------------------------------------- refusals

Mutation = Callable[[dict[str, Any]], None]


def _set_in(path: tuple[Any, ...], value: Any) -> Mutation:
    def mutate(data: dict[str, Any]) -> None:
        target: Any = data
        for key in path[:-1]:
            target = target[key]
        target[path[-1]] = value

    return mutate


def _delete(path: tuple[Any, ...]) -> Mutation:
    def mutate(data: dict[str, Any]) -> None:
        target: Any = data
        for key in path[:-1]:
            target = target[key]
        del target[path[-1]]

    return mutate


def _pairs(*pairs: dict[str, Any]) -> Mutation:
    return _set_in(("safety", "pairs"), list(pairs))


UNKNOWN_KEYS = [
    (_set_in(("foo",), 1), "foo", ("duration", "valid keys")),
    (_set_in(("source",), "x"), "source", ("valid keys",)),
    (_set_in(("controller", "kvv"), 1.0), "controller.kvv", ("did you mean 'kv'", "valid keys")),
    (_set_in(("safety", "rr"), 0.1), "safety.rr", ("geometry", "valid keys")),
    (_pairs({"arms": [0, 1], "x": 1.0}), "safety.pairs[0].x", ("delta", "valid keys")),
    (_set_in(("arms", 1, "mass"), [1.0, 1.0]), "arms[1].mass",
     ("did you mean 'masses'", "q_goal")),
]

MISSING_KEYS = [
    (_delete(("name",)), "name"),
    (_delete(("duration",)), "duration"),
    (_delete(("dt",)), "dt"),
    (_delete(("safety",)), "safety"),
    (_delete(("arms",)), "arms"),
    (_delete(("safety", "r")), "safety.r"),
    (_delete(("safety", "R")), "safety.R"),
    (_delete(("arms", 0, "model")), "arms[0].model"),
    (_delete(("arms", 0, "links")), "arms[0].links"),
    (_delete(("arms", 1, "q0")), "arms[1].q0"),
    (_delete(("arms", 0, "q_goal")), "arms[0].q_goal"),
    (_pairs({"r": 0.05}), "safety.pairs[0].arms"),
]

WRONG_TYPES = [
    (_set_in(("controller", "kv"), True), "controller.kv", "boolean"),
    (_set_in(("controller", "kv"), "1000"), "controller.kv", "string"),
    (_set_in(("controller", "goal_tol"), "1e-3"), "controller.goal_tol", "string"),
    (_set_in(("controller", "eta"), [1.0]), "controller.eta", "number"),
    (_set_in(("controller", "kind"), 3), "controller.kind", "string"),
    (_set_in(("duration",), "8"), "duration", "string"),
    (_set_in(("dt",), False), "dt", "boolean"),
    (_set_in(("name",), 5), "name", "string"),
    (_set_in(("name",), ""), "name", "non-empty"),
    (_set_in(("description",), 5), "description", "string"),
    (_set_in(("gravity",), 9.81), "gravity", "list"),
    (_set_in(("controller",), [1]), "controller", "table"),
    (_set_in(("safety",), 3), "safety", "table"),
    (_set_in(("safety", "pairs"), {"arms": [0, 1]}), "safety.pairs", "array of tables"),
    (_set_in(("safety", "pairs"), [3]), "safety.pairs[0]", "table"),
    (_set_in(("arms",), {"model": "planar"}), "arms", "array of tables"),
    (_set_in(("arms",), []), "arms", "at least one arm"),
    (_set_in(("arms", 0), 5), "arms[0]", "table"),
    (_set_in(("arms", 0, "q0"), 1.0), "arms[0].q0", "list"),
    (_set_in(("arms", 0, "q0"), "0 1"), "arms[0].q0", "list"),
    (_set_in(("arms", 0, "q0"), {"a": 1}), "arms[0].q0", "list"),
    (_set_in(("arms", 0, "links"), [1.0, "a"]), "arms[0].links", "element 1"),
    (_set_in(("arms", 1, "q_goal"), [1.0, True]), "arms[1].q_goal", "boolean"),
    (_set_in(("arms", 0, "base"), "origin"), "arms[0].base", "list"),
    (_set_in(("arms", 0, "name"), 3), "arms[0].name", "string"),
    (_set_in(("arms", 0, "name"), ""), "arms[0].name", "non-empty"),
    (_set_in(("arms", 0, "model"), 1), "arms[0].model", "string"),
    (_set_in(("arms", 0, "kp"), "high"), "arms[0].kp", "string"),
    (_pairs({"arms": [0, 1.0]}), "safety.pairs[0].arms", "integer"),
    (_pairs({"arms": [0, True]}), "safety.pairs[0].arms", "boolean"),
    (_pairs({"arms": 1}), "safety.pairs[0].arms", "list"),
    (_pairs({"arms": [0, 1], "r": "small"}), "safety.pairs[0].r", "string"),
]

WRONG_LENGTHS = [
    (_set_in(("arms", 1, "q0"), [0.0, 0.0, 0.0]), "arms[1].q0", "2"),
    (_set_in(("arms", 0, "q_goal"), [0.0]), "arms[0].q_goal", "2"),
    (_set_in(("arms", 0, "qd0"), [0.0, 0.0, 0.0]), "arms[0].qd0", "2"),
    (_set_in(("arms", 0, "qd0"), []), "arms[0].qd0", "2"),
    (_set_in(("arms", 0, "masses"), [1.0]), "arms[0].masses", "2"),
    (_set_in(("arms", 0, "com"), [0.5, 0.5, 0.5]), "arms[0].com", "2"),
    (_set_in(("arms", 0, "inertias"), []), "arms[0].inertias", "2"),
    (_set_in(("arms", 0, "base"), [0.0, 0.0, 0.0, 0.0]), "arms[0].base", "[x, y]"),
    (_set_in(("arms", 0, "base"), [0.0]), "arms[0].base", "[x, y]"),
    (_set_in(("arms", 0, "links"), []), "arms[0].links", "at least 1"),
    (_set_in(("gravity",), [0.0, -9.81, 0.0]), "gravity", "2"),
    (_pairs({"arms": [0]}), "safety.pairs[0].arms", "2"),
    (_pairs({"arms": [0, 1, 1]}), "safety.pairs[0].arms", "2"),
]

NOT_POSITIVE = [
    *[(_set_in(("controller", k), v), f"controller.{k}", "> 0")
      for k in ("kp", "kv", "ka", "delta", "stall_speed", "stall_error", "stall_dwell",
                "stall_filter", "eta", "mu_o", "cbf_alpha1", "cbf_alpha2", "torque_limit",
                "goal_tol")
      for v in (0.0, -1.0)],
    (_set_in(("controller", "mu_o"), -math.inf), "controller.mu_o", "inf"),
    (_set_in(("controller", "torque_limit"), -math.inf), "controller.torque_limit", "inf"),
    *[(_set_in(("controller", k), -0.1), f"controller.{k}", ">= 0")
      for k in ("rho", "rho_eps", "mu_eps", "k_eps", "cbf_margin")],
    (_set_in(("controller", "cbf_margin"), 0.5), "controller.cbf_margin", "R - r"),
    (lambda d: (d["controller"].update(cbf_margin=0.3),
                d["safety"].update(pairs=[{"arms": [0, 1], "R": 0.35}])),
     "controller.cbf_margin", "R - r"),
    (_set_in(("duration",), 0.0), "duration", "> 0"),
    (_set_in(("duration",), -8.0), "duration", "> 0"),
    (_set_in(("dt",), 0.0), "dt", "> 0"),
    (_set_in(("dt",), 9.0), "dt", "duration"),
    (_set_in(("rtol",), 0.0), "rtol", "> 0"),
    (_set_in(("atol",), -1e-9), "atol", "> 0"),
    (_set_in(("wall_time_limit",), 0), "wall_time_limit", "> 0"),
    (_set_in(("arms", 0, "links"), [1.0, 0.0]), "arms[0].links", "element 1"),
    (_set_in(("arms", 0, "masses"), [-1.0, 1.0]), "arms[0].masses", "element 0"),
    (_set_in(("arms", 1, "inertias"), [1.0, 0.0]), "arms[1].inertias", "> 0"),
    (_set_in(("arms", 0, "com"), [-0.1, 0.5]), "arms[0].com", "between 0"),
    (_set_in(("arms", 0, "com"), [0.5, 1.5]), "arms[0].com", "link length"),
    *[(_set_in(("arms", 1, k), 0.0), f"arms[1].{k}", "> 0")
      for k in ("kp", "kv", "mu_o", "torque_limit")],
    *[(_set_in(("arms", 1, k), -1.0), f"arms[1].{k}", ">= 0") for k in ("rho", "mu_eps")],
    (_pairs({"arms": [0, 1], "r": 0.0}), "safety.pairs[0].r", "> 0"),
    (_pairs({"arms": [0, 1], "R": -1.0}), "safety.pairs[0].R", "> 0"),
    (_pairs({"arms": [0, 1], "ka": 0.0}), "safety.pairs[0].ka", "> 0"),
    (_pairs({"arms": [0, 1], "delta": -0.1}), "safety.pairs[0].delta", "> 0"),
    (_pairs({"arms": [0, -1]}), "safety.pairs[0].arms", ">= 0"),
]

K_EPS = [
    (lambda d: d["controller"].update(mu_eps=1.0, k_eps=1.0), "controller.k_eps", "mu_eps"),
    (lambda d: d["controller"].update(mu_eps=1.0, k_eps=2.0), "controller.k_eps", "mu_eps"),
    (lambda d: (d["controller"].update(k_eps=0.5), d["arms"][1].update(mu_eps=0.5)),
     "arms[1].mu_eps", "controller.k_eps"),
]

R_CHECKS = [
    (_set_in(("safety", "r"), 0.0), "safety.r", "> 0"),
    (_set_in(("safety", "r"), -0.1), "safety.r", "> 0"),
    (_set_in(("safety", "R"), 0.0), "safety.R", "> 0"),
    (_set_in(("safety", "r"), 0.6), "safety.r", "smaller than R"),
    (_set_in(("safety", "r"), 0.7), "safety.r", "smaller than R"),
    (_pairs({"arms": [0, 1], "r": 0.6}), "safety.pairs[0].r", "effective R"),
    (_pairs({"arms": [0, 1], "R": 0.1}), "safety.pairs[0].R", "effective r"),
    (_pairs({"arms": [0, 1], "r": 0.3, "R": 0.2}), "safety.pairs[0].r", "smaller than R"),
]

PAIR_ARMS = [
    (_pairs({"arms": [1, 1]}), "safety.pairs[0].arms", "different"),
    (_pairs({"arms": [0, 2]}), "safety.pairs[0].arms", "out of range"),
    (_pairs({"arms": [0, 1]}, {"arms": [1, 0], "r": 0.05}), "safety.pairs[1].arms",
     "pairs[0]"),
    (lambda d: d["arms"][1].update(name="arm0"), "arms[1].name", "unique"),
    (lambda d: (d["arms"][0].update(name="twin"), d["arms"][1].update(name="twin")),
     "arms[1].name", "unique"),
]

CHOICES = [
    (_set_in(("controller", "kind"), "mpc"), "control_period", ("'mpc'", "control_period > 0")),
    (_set_in(("controller", "qp_solver"), "gurobi"), "controller.qp_solver",
     ("'gurobi'", "'daqp'", "'proxqp'", "'osqp'")),
    (_set_in(("controller", "cbf_weight"), "mass"), "controller.cbf_weight",
     ("'identity'", "'inverse-inertia'")),
    (_set_in(("controller", "kind"), "pid"), "controller.kind",
     ("'pid'", "'cooperative'", "'none'", "'distance-only'", "'apf'")),
    (_set_in(("controller", "kp_reading"), "eq12"), "controller.kp_reading",
     ("'eq11'", "'section5'")),
    (_set_in(("controller", "deadlock_detector"), "off"), "controller.deadlock_detector",
     ("'stall'", "'paper'")),
    (_set_in(("integrator",), "euler"), "integrator", ("'rk4'", "'adaptive'")),
    # meshes is a valid choice, refused for arms without collision meshes (planar ones)
    (_set_in(("safety", "geometry"), "meshes"), "safety.geometry",
     ("'meshes'", "planar arm", "'capsules'")),
    (_set_in(("safety", "geometry"), "spheres"), "safety.geometry",
     ("'end-effector'", "'capsules'", "'meshes'")),
    (_set_in(("arms", 1, "model"), "urdf:"), "arms[1].model", ("urdf:", "robot name")),
    (_set_in(("arms", 0, "model"), "scara"), "arms[0].model", ("'scara'", "'planar'")),
]


@pytest.mark.parametrize(("mutate", "field", "words"), UNKNOWN_KEYS)
def test_unknown_keys(mutate: Mutation, field: str, words: tuple[str, ...]) -> None:
    data = paper_data()
    mutate(data)
    check_error(refused(data), field, "unknown key", *words)


@pytest.mark.parametrize(("mutate", "field"), MISSING_KEYS)
def test_missing_required_keys(mutate: Mutation, field: str) -> None:
    data = paper_data()
    mutate(data)
    check_error(refused(data), field, "missing")


@pytest.mark.parametrize(
    ("mutate", "field", "word"),
    WRONG_TYPES + WRONG_LENGTHS + NOT_POSITIVE + K_EPS + R_CHECKS + PAIR_ARMS,
)
def test_refused_values(mutate: Mutation, field: str, word: str) -> None:
    data = paper_data()
    mutate(data)
    check_error(refused(data), field, word)


@pytest.mark.parametrize(("mutate", "field", "words"), CHOICES)
def test_invalid_choices(mutate: Mutation, field: str, words: tuple[str, ...]) -> None:
    data = paper_data()
    mutate(data)
    check_error(refused(data), field, *words)


def test_urdf_arm_parses_without_links() -> None:
    data = paper_data()
    data["arms"][0] = {"model": "urdf:panda", "q0": [0.0] * 7, "q_goal": [0.0] * 7,
                       "base": [1.0, 2.0, 0.5]}
    arm = parse_scenario(data).arms[0]
    assert arm.is_urdf and arm.n_dof == 7 and arm.base == (1.0, 2.0, 0.5, 0.0, 0.0, 0.0)


@pytest.mark.parametrize(("extra", "field", "word"), [
    ({"links": [1.0, 1.0]}, "arms[0].links", "planar"),
    ({"base": [0.0, 0.0]}, "arms[0].base", "[x, y, z"),
    ({"q_goal": [0.0] * 6}, "arms[0].q_goal", "7"),
])
def test_urdf_arm_refusals(extra: dict[str, Any], field: str, word: str) -> None:
    data = paper_data()
    data["arms"][0] = {"model": "urdf:panda", "q0": [0.0] * 7, "q_goal": [0.0] * 7, **extra}
    check_error(refused(data), field, word)


def test_capsule_tables_parse_and_refuse() -> None:
    data = paper_data()
    data["safety"]["geometry"] = "capsules"
    data["arms"][0]["capsules"] = [{"body": 1, "a": [0, 0, 0], "b": [1, 0, 0], "radius": 0.05}]
    s = parse_scenario(data)
    assert s.arms[0].capsules[0].radius == 0.05 and s.safety.geometry == "capsules"
    data["arms"][0]["capsules"][0]["radius"] = -1.0
    check_error(refused(data), "arms[0].capsules[0].radius", "radius")
    data["arms"][0]["capsules"][0] = {"body": 1, "a": [0, 0], "b": [1, 0, 0], "radius": 0.05}
    check_error(refused(data), "arms[0].capsules[0].a", "a")


PAPER_TEXT = builtin_scenarios()[PAPER].read_text(encoding="utf-8")


def _replace_in_text(old: str, new: str, count: int = 1) -> str:
    assert old in PAPER_TEXT, old
    return PAPER_TEXT.replace(old, new, count)


NON_FINITE = [
    ("kv = 1000.0", "kv = nan", "controller.kv"),
    ("kv = 1000.0", "kv = inf", "controller.kv"),
    ("ka = 0.5", "ka = -inf", "controller.ka"),
    ("mu_o = inf", "mu_o = nan", "controller.mu_o"),
    ("mu_o = inf", "mu_o = -inf", "controller.mu_o"),
    ("mu_o = inf", "mu_o = inf\ngoal_tol = nan", "controller.goal_tol"),
    ("mu_o = inf", "mu_o = inf\ngoal_tol = inf", "controller.goal_tol"),
    ("mu_o = inf", "mu_o = inf\ntorque_limit = nan", "controller.torque_limit"),
    ("mu_o = inf", "mu_o = inf\ncbf_alpha1 = inf", "controller.cbf_alpha1"),
    ("duration = 8.0", "duration = inf", "duration"),
    ("dt = 0.001", "dt = nan", "dt"),
    ("r = 0.1 ", "r = nan ", "safety.r"),
    ("R = 0.6", "R = inf", "safety.R"),
    ("base = [0.0, 0.0]", "base = [inf, 0.0]", "arms[0].base"),
    ("q0 = [2.0943951023931953", "q0 = [nan", "arms[0].q0"),
    ('name = "paper-dual-2dof"', 'name = "x"\ngravity = [0.0, nan]', "gravity"),
    ("base = [0.3, 0.0]", "base = [0.3, 0.0]\nmu_o = nan", "arms[1].mu_o"),
    ("base = [0.3, 0.0]", "base = [0.3, 0.0]\nkp = inf", "arms[1].kp"),
    ("masses = [1.0, 1.0]", "masses = [1.0, inf]", "arms[0].masses"),
]


@pytest.mark.parametrize(("old", "new", "field"), NON_FINITE)
def test_non_finite_values_refused(old: str, new: str, field: str) -> None:
    text = _replace_in_text(old, new)
    with pytest.raises(ScenarioError) as info:
        loads_scenario(text)
    exc = info.value
    check_error(exc, field)
    assert "nan" in str(exc) or "inf" in str(exc) or "finite" in str(exc)


def test_pair_out_of_range_with_three_arms() -> None:
    data = paper_data()
    third = copy.deepcopy(data["arms"][0])
    third["base"] = [5.0, 0.0]
    data["arms"].append(third)
    data["safety"]["pairs"] = [{"arms": [0, 2], "R": 0.5}, {"arms": [2, 3]}]
    check_error(refused(data), "safety.pairs[1].arms", "3 arms")


# --------------------------------------------------------------------------- fuzzing

_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
)
_values = st.recursive(
    _scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(st.text(max_size=6), inner, max_size=3),
    ),
    max_leaves=8,
)
_places = st.sampled_from(
    [(), ("controller",), ("safety",), ("arms", 0), ("arms", 1)]
)
_keys = st.sampled_from(
    ["name", "duration", "dt", "gravity", "controller", "safety", "arms", "kind", "kp",
     "mu_o", "k_eps", "r", "R", "pairs", "geometry", "model", "links", "masses", "com",
     "inertias", "base", "q0", "q_goal", "qd0", "name", "arms", "other"]
)


@settings(max_examples=300, deadline=None)
@given(place=_places, key=_keys, value=_values)
def test_bad_input_only_raises_scenario_error(
    place: tuple[Any, ...], key: str, value: Any
) -> None:
    data = paper_data()
    target: Any = data
    for step in place:
        target = target[step]
    target[key] = value
    try:
        s = parse_scenario(data)
    except ScenarioError as exc:
        assert "\n" not in str(exc)
    else:
        assert isinstance(s, Scenario)


def test_scenario_replace_changes_keys_and_validates_again() -> None:
    s = load_scenario(PAPER)
    t = s.replace(duration=2.0, controller={"kind": "none", "kv": 50.0})
    assert (t.duration, t.controller.kind, t.controller.kv) == (2.0, "none", 50.0)
    assert t.controller.ka == s.controller.ka and t.arms == s.arms and s.duration == 8.0
    with pytest.raises(ScenarioError) as info:
        s.replace(controller={"kv": -1.0})
    assert info.value.field == "kv"


@pytest.mark.parametrize("table, key, value, words", [
    ("controller", "gains", "fast", "auto"), ("controller", "limits", "hard", "urdf"),
    ("controller", "gains", 1.0, "a number"), ("safety", "allow_unguaranteed", "yes",
                                                 "true or false")])
def test_limit_and_gain_modes_refused_naming_the_field(table: str, key: str, value: object,
                                                        words: str) -> None:
    data = loads_scenario(MINIMAL_TOML).to_dict()
    data.setdefault(table, {})[key] = value
    check_error(refused(data), f"{table}.{key}", words)


def test_limit_and_gain_modes_round_trip() -> None:
    data = loads_scenario(MINIMAL_TOML).to_dict()
    data["controller"].update(gains="auto", limits="urdf")
    data["safety"]["allow_unguaranteed"] = True
    s = parse_scenario(data)
    assert (s.controller.gains, s.controller.limits, s.safety.allow_unguaranteed) == (
        "auto", "urdf", True)
    assert parse_scenario(s.to_dict(), source=s.source) == s
    default = loads_scenario(MINIMAL_TOML)
    assert (default.controller.gains, default.controller.limits) == (None, None)
    # and the bounded law for the kinds it serves on a cell with a URDF arm
    assert default.controller.limit_mode(urdf=False) == "none"
    assert default.controller.limit_mode(urdf=True) == "urdf"
    assert default.replace(controller={"kind": "cbf-qp"}).controller.limit_mode(True) == "none"
    assert s.controller.limit_mode(urdf=False) == "urdf"
    # the default is by cell: auto gains for a closed-form kind on a cell with a URDF arm
    assert default.controller.gain_mode(urdf=False) == "given"
    assert default.controller.gain_mode(urdf=True) == "auto"
    assert default.replace(controller={"kind": "cbf-qp"}).controller.gain_mode(True) == "given"
    assert s.controller.gain_mode(urdf=False) == "auto"
