"""Hostile scenarios (issue 13, items 3 and 5): refused by `validate` and `run` alike.

Each case must give exit status 2 and exactly one line on stderr (the C-level fd 2
included, so URDF parser noise counts) that names the offending field, and `run` must
refuse it before simulating and write nothing.  All cases run in-process through
``cli.main``.
"""

from __future__ import annotations

import dataclasses
import math
import typing
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace

import pytest

from coavoid.cli import main
from coavoid.errors import ScenarioError
from coavoid.scenarios import builtin_scenarios
from coavoid.scenarios import schema as sch
from coavoid.scenarios import validate as val
from coavoid.scenarios.build import Setup

ROOT = Path(__file__).resolve().parents[2]
PAPER = "paper-dual-2dof"
PANDAS = "two-pandas-crossing"
PAPER_TEXT = builtin_scenarios()[PAPER].read_text()


def _edit(old: str, new: str) -> str:
    assert old in PAPER_TEXT, old
    return PAPER_TEXT.replace(old, new, 1)


def _link(name: str, mass: str = "1.0") -> str:
    return (f'<link name="{name}"><inertial><origin xyz="0 0 0.1"/><mass value="{mass}"/>'
            '<inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>'
            '<collision><origin xyz="0 0 0.1"/><geometry><box size="0.05 0.05 0.2"/>'
            '</geometry></collision></link>\n')


def _joint(name: str, parent: str, child: str) -> str:
    return (f'<joint name="{name}" type="revolute"><parent link="{parent}"/>'
            f'<child link="{child}"/><origin xyz="0 0 0.2"/><axis xyz="0 1 0"/>'
            '<limit lower="-3" upper="3" effort="10" velocity="5"/></joint>\n')


def _urdf(mass: str = "1.0", two_parents: bool = False) -> str:
    body = _link("base") + _link("l1") + _link("l2", mass)
    body += _joint("j1", "base", "l1") + _joint("j2", "l1", "l2")
    if two_parents:
        body += _link("l3") + _joint("j3", "l2", "l3") + _joint("j4", "l1", "l3")
    return f'<?xml version="1.0"?>\n<robot name="r">\n{body}</robot>\n'


def _urdf_arm(source: str) -> list[str]:
    """--set items that make the Pandas' first arm a 2-joint arm from ``source``."""
    return [f'arms[0].model="urdf:{source}"', "arms[0].q0=[0.1, 0.2]",
            "arms[0].q_goal=[0.1, 0.3]"]


def _urdf_file(text: str) -> Callable[[Path], tuple[str, list[str]]]:
    def make(tmp: Path) -> tuple[str, list[str]]:
        path = tmp / "robot.urdf"
        path.write_text(text)
        return PANDAS, _urdf_arm(str(path))
    return make


def _sets(*items: str, scenario: str = PAPER) -> Callable[[Path], tuple[str, list[str]]]:
    return lambda _tmp: (scenario, list(items))


def _file(text: str) -> Callable[[Path], tuple[str, list[str]]]:
    def make(tmp: Path) -> tuple[str, list[str]]:
        path = tmp / "s.toml"
        path.write_text(text)
        return str(path), []
    return make


def _dir_urdf(tmp: Path) -> tuple[str, list[str]]:
    (tmp / "robot.urdf").mkdir()
    return PANDAS, _urdf_arm(str(tmp / "robot.urdf"))


DEEP_ARRAY = "[" * 100_000 + "]" * 100_000
DEEP_TABLE = "{a=" * 5_000 + "1" + "}" * 5_000
CAPSULE = """
[[arms.capsules]]
body = 7
a = [0.0, 0.0, 0.0]
b = [0.5, 0.0, 0.0]
radius = 0.05
"""

# (id, make(tmp) -> (scenario, --set items), field the message must name, other words)
CASES: list[tuple[str, Callable[[Path], tuple[str, list[str]]], str, tuple[str, ...]]] = [
    # item 3: sane bounds on every physical quantity
    ("gravity 1e300", _sets("gravity=[0.0, 1e300]"), "gravity", ("100",)),
    ("gravity_3d 1e300", _sets("gravity_3d=[0.0, 0.0, -1e300]"), "gravity_3d", ()),
    ("q0 1e300", _sets("arms[0].q0=[1e300, 0.0]"), "arms[0].q0", ("rad",)),
    ("q_goal 1e3", _sets("arms[1].q_goal=[0.0, 1e3]"), "arms[1].q_goal", ()),
    ("qd0 1e6", _sets("arms[0].qd0=[1e6, 0.0]"), "arms[0].qd0", ("rad/s",)),
    ("mass 1e9", _sets("arms[0].masses=[1e9, 1.0]"), "arms[0].masses", ("kg",)),
    ("mass 1e-300", _sets("arms[0].masses=[1e-300, 1.0]"), "arms[0].masses", ()),
    ("link 1e-9", _sets("arms[0].links=[1e-9, 1.0]", "arms[0].com=[0.0, 0.5]"),
     "arms[0].links", ("m",)),
    ("link 1e6", _sets("arms[1].links=[1e6, 1.0]"), "arms[1].links", ()),
    ("inertia 1e300", _sets("arms[0].inertias=[1e300, 1.0]"), "arms[0].inertias", ()),
    ("base 1e9", _sets("arms[1].base=[1e9, 0.0]"), "arms[1].base", ("m",)),
    ("base yaw 1e9", _sets("arms[1].base=[0.3, 0.0, 1e9]"), "arms[1].base", ("rad",)),
    ("kv 1e300", _sets("controller.kv=1e300"), "controller.kv", ()),
    ("kp subnormal", _sets("controller.kp=5e-324"), "controller.kp", ()),
    ("ka 1e300", _sets("controller.ka=1e300"), "controller.ka", ()),
    ("arm kp 1e300", _sets("arms[0].kp=1e300"), "arms[0].kp", ()),
    ("r 1e-9", _sets("safety.r=1e-9"), "safety.r", ()),
    ("R 1e9", _sets("safety.R=1e9"), "safety.R", ()),
    ("rtol 1e-300", _sets("rtol=1e-300"), "rtol", ()),
    ("mass_factor 1e9", _sets('plant.engine="mujoco"', "plant.mass_factor=1e9"),
     "plant.mass_factor", ()),
    # item 5: step, length, memory
    ("dt subnormal", _sets("dt=5e-324"), "dt", ()),
    ("duration 1e12", _sets("duration=1e12"), "duration", ()),
    ("duration 1e23", _sets("duration=1e23"), "duration", ()),
    ("too many samples", _sets("duration=1e5"), "duration", ("samples",)),
    ("log over memory", _sets("duration=5000", scenario="four-planar-3link"), "duration",
     ("GiB",)),
    # item 5: nesting, in the file and through --set
    ("100k-deep array in file",
     _file(_edit("q0 = [2.0943951023931953, 1.5707963267948966]", "q0 = " + DEEP_ARRAY)),
     "arms[0].q0", ("nested",)),
    ("5k-deep table in file", _file(_edit("kv = 1000.0", "kv = " + DEEP_TABLE)),
     "controller.kv", ("nested",)),
    ("100-deep array in file", _file(_edit("kv = 1000.0", "kv = " + "[" * 100 + "]" * 100)),
     "controller.kv", ("nested",)),
    ("100k-deep array by --set", _sets("arms[0].q0=" + DEEP_ARRAY), "arms[0].q0",
     ("nested",)),
    ("5k-deep table by --set", _sets("controller.kv=" + DEEP_TABLE), "controller.kv",
     ("nested",)),
    # item 5: structure
    ("capsule on a missing body",
     _file(_edit('geometry = "end-effector"', 'geometry = "capsules"') + CAPSULE),
     "arms[1].capsules[0].body", ("body 7",)),
    ("arms = [] in file", _file(_edit("[controller]", "arms = []\n[controller]")
                                .split("[[arms]]")[0]), "arms", ("empty",)),
    ("arms = [] by --set", _sets("arms=[]"), "arms", ("empty",)),
    ("--controller ''", lambda _tmp: (PAPER, ["--controller", ""]), "controller.kind", ()),
    # item 5: URDF input checks
    ("URDF zero-mass link", _urdf_file(_urdf("0")), "arms[0].model", ("mass",)),
    ("URDF negative-mass link", _urdf_file(_urdf("-1")), "arms[0].model", ("mass",)),
    ("URDF NaN-mass link", _urdf_file(_urdf("nan")), "arms[0].model", ("mass", "nan")),
    ("URDF link with two parents", _urdf_file(_urdf(two_parents=True)), "arms[0].model",
     ("two parents", "l3")),
    ("URDF not a URDF", _urdf_file("<robot name='x'><link name='a'/><joint name='j' "
                                   "type='revolute'><parent link='a'/><child link='zz'/>"
                                   "</joint></robot>"), "arms[0].model", ("cannot load",)),
    ("URDF path is a directory", _dir_urdf, "arms[0].model", ("directory",)),
    ("URDF path is a device", lambda _tmp: (PANDAS, _urdf_arm("/dev/null")), "arms[0].model",
     ("not a regular file",)),
]


def _argv(command: str, scenario: str, items: list[str], tmp: Path) -> list[str]:
    argv = [command, scenario]
    it = iter(items)
    for item in it:
        argv += [item, next(it)] if item.startswith("--") else ["--set", item]
    if command == "run":
        argv += ["--out", str(tmp / "out"), "--no-figures"]
    return argv


@pytest.mark.parametrize(("make", "field", "words"), [c[1:] for c in CASES],
                         ids=[c[0] for c in CASES])
def test_refused_by_validate_and_run(make: Callable[[Path], tuple[str, list[str]]],
                                     field: str, words: tuple[str, ...], tmp_path: Path,
                                     capfd: pytest.CaptureFixture[str],
                                     monkeypatch: pytest.MonkeyPatch) -> None:
    def no_run(*_a: object, **_k: object) -> None:
        raise AssertionError("simulated a refused scenario")

    monkeypatch.setattr(Setup, "run", no_run)
    scenario, items = make(tmp_path)
    for command in ("validate", "run"):
        code = main(_argv(command, scenario, items, tmp_path))
        out, err = capfd.readouterr()
        assert code == 2, (command, err)
        assert err.count("\n") == 1 and err.startswith("coavoid: error:"), (command, err)
        assert f" {field}: " in err, (command, field, err)
        for word in words:
            assert word in err, (command, word, err)
        assert "valid" not in out
    assert not (tmp_path / "out").exists()


def test_every_physical_quantity_has_a_bound() -> None:
    exempt = {"noise_seed", "body", "arms", "name", "description", "source", "model",
              "kind", "pairs", "capsules", "controller", "safety", "plant"}
    for cls in (sch.Scenario, sch.ControllerSpec, sch.SafetySpec, sch.PairSpec,
                sch.ArmSpec, sch.CapsuleSpec, sch.PlantSpec):
        hints = typing.get_type_hints(cls)
        for f in dataclasses.fields(cls):
            hint = str(hints[f.name])
            if f.name in exempt or not ("float" in hint or "int" in hint):
                continue
            assert f.name in val.bounded_fields(cls), (cls.__name__, f.name)


def test_bounds_are_documented() -> None:
    doc = (ROOT / "docs" / "scenarios.md").read_text()
    for key, bound in val.BOUNDS.items():
        row = next((line for line in doc.splitlines() if line.startswith(f"| `{key}`")), None)
        assert row is not None, key
        assert f"{bound.hi:g}" in row and bound.unit in row, (key, row)
    assert f"{val.MAX_SAMPLES:.0e}".replace("+0", "") in doc.replace("+0", "")
    assert f"{val.MAX_DEPTH}" in doc


@pytest.mark.parametrize("key", sorted(val.BOUNDS))
def test_bound_edges(key: str) -> None:
    bound = val.BOUNDS[key]
    lo = -bound.hi if bound.magnitude else bound.lo
    if bound.lo_open and not bound.magnitude:
        lo = math.nextafter(lo, math.inf)
    for x in (lo, bound.hi):
        val.check_bounds(SimpleNamespace(**{key: x}), [key])
    for x in (math.nextafter(lo, -math.inf), math.nextafter(bound.hi, math.inf)):
        with pytest.raises(ScenarioError) as info:
            val.check_bounds(SimpleNamespace(**{key: x}), [key])
        assert info.value.field == key and "\n" not in str(info.value)


def test_goals_inside_R_warn_on_validate(capfd: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", "remark1-goals-inside"]) == 0
    out, err = capfd.readouterr()
    assert "valid" in out
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("coavoid: warning:"), err
    assert "arm0-arm1" in err and "Theorem 1" in err and "R = 0.6 m" in err
    assert main(["validate", PAPER]) == 0
    assert capfd.readouterr().err == ""


def test_goal_warning_names_urdf_links() -> None:
    from coavoid.scenarios.build import build, goal_warnings, pair_labels
    from coavoid.scenarios.io import load_with_overrides

    # a detection radius of 0.9 m puts some capsules of the two goal poses inside it
    s = load_with_overrides(PANDAS, ["safety.R=0.9"])
    setup = build(s)
    labels = pair_labels(setup.cell)
    assert all(label.count(":panda_") == 2 for label in labels), labels[:3]
    warnings = goal_warnings(setup)
    assert len(warnings) == 1 and "left:panda_" in warnings[0] and "right:panda_" in warnings[0]


def test_deep_mapping_refused_by_parse_scenario() -> None:
    from coavoid.scenarios import parse_scenario

    data: dict[str, object] = {"name": "deep"}
    cur = data
    for _ in range(5_000):  # deeper than the recursion limit: refused, not a crash
        cur["controller"] = {}
        cur = cur["controller"]  # type: ignore[assignment]
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data)
    assert str(info.value.field).startswith("controller.controller")
    assert "nested" in str(info.value) and "\n" not in str(info.value)
