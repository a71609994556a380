"""3-D campaigns (issue 16): seeded tasks for URDF cells, their acceptance rules, the spec
format's family key, and short campaigns of every family through the runner."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from coavoid.campaign import generate3d
from coavoid.campaign.families import FAMILIES, URDF_FAMILIES
from coavoid.campaign.generate import generate
from coavoid.campaign.runner import campaign_variant, run_campaign
from coavoid.campaign.spec import (
    CellGeneratorSpec,
    builtin_campaigns,
    load_campaign,
    loads_campaign,
    parse_campaign,
)
from coavoid.campaign.store import part_paths, read_runs
from coavoid.campaign.summary import summarize
from coavoid.errors import ScenarioError
from coavoid.scenarios.build import build
from conftest import campaign_refused, run_cli

ROOT = Path(__file__).resolve().parents[2]


def cell_text(family: str, generator: str = "") -> str:
    """The TOML of a small campaign on ``family`` with the built-in specs' gains and radii."""
    return f"""
[campaign]
name = "cell"
seed = 5
n_scenarios = 2
controllers = ["cooperative"]
duration = 0.2

[generator]
family = "{family}"
{generator}

[safety]
r = 0.04
R = 0.2

[controller]
kp = 6.0
kv = 5.0
mu_eps = 10.0
deadlock_detector = "stall"
detour_step = 0.6
"""


def cell_spec(family: str, *, generator: str = "", **campaign: Any) -> Any:
    """The campaign of :func:`cell_text`, with ``[campaign]`` keys replaced."""
    spec = loads_campaign(cell_text(family, generator))
    if not campaign:
        return spec
    data = spec.to_dict()
    data["campaign"].update(campaign)
    return parse_campaign(data)


# --------------------------------------------------------------------------- generation


def test_task_is_the_same_drawn_alone_or_after_others() -> None:
    jitter = "base_offset = [-0.02, 0.02]\nbase_yaw = [-3, 3]"
    spec = cell_spec("two-pandas", generator=jitter)
    after = [generate(spec, i) for i in range(4)]
    generate3d._CELLS.clear()  # nothing left of the draws before
    alone = generate(spec, 3)
    assert alone.scenario == after[3].scenario and alone.params == after[3].params
    assert after[2].scenario.arms != after[3].scenario.arms
    other = cell_spec("two-pandas", generator=jitter, seed=6)
    assert generate(other, 3).scenario.arms != alone.scenario.arms
    # the jitter stays in its ranges and moves every base
    for g in after:
        for k, arm in enumerate(FAMILIES["two-pandas"]):
            dx = g.params[f"arm{k}_base_x"] - arm.base[0]
            dyaw = g.params[f"arm{k}_base_yaw"] - arm.base[5]
            assert 0 < abs(dx) <= 0.02 and 0 < abs(dyaw) <= math.radians(3.0)


def _path_min(cell: Any, q0: np.ndarray, qg: np.ndarray) -> tuple[float, bool]:
    """The smallest phi between two arms on the straight paths, and whether some phi <= r."""
    between = cell.pair_arms[:, 0] != cell.pair_arms[:, 1]
    phis = np.array([cell.distances(q0 + s * (qg - q0))[between]
                     for s in np.linspace(0.0, 1.0, 100)])
    return float(phis.min()), bool((phis <= cell.r[between]).any())


@pytest.mark.parametrize("family", URDF_FAMILIES)
def test_accepted_tasks_satisfy_the_rules(family: str) -> None:
    spec = cell_spec(family)
    g = spec.generator
    margin, R = g.joint_margin, spec.safety.R
    for i in range(3):
        gen = generate(spec, i)
        s = gen.scenario
        setup = build(s)  # refuses phi <= r at the start or goal, and joints out of limits
        cell = setup.cell
        assert [a.name for a in s.arms] == [a.name for a in FAMILIES[family]]
        for arm, fam, a in zip(cell.arms, FAMILIES[family], s.arms, strict=True):
            box = np.array(fam.box)
            for q in (np.array(a.q0), np.array(a.q_goal)):
                assert np.all(q >= arm.lower + margin) and np.all(q <= arm.upper - margin)
                assert np.all(q >= box[:, 0]) and np.all(q <= box[:, 1])
        phi0, phig = cell.distances(setup.q0), cell.distances(setup.q_goal)
        assert phi0.min() > R and phig.min() > R  # every pair, the default distances
        assert gen.params["start_phi_min"] == pytest.approx(phi0.min(), abs=1e-12)
        for q in (setup.q0, setup.q_goal):
            assert cell.end_effectors(q)[:, 2].min() >= g.min_hand_height
        deepest, meets = _path_min(cell, setup.q0, setup.q_goal)
        assert meets, f"task {i}: the straight paths stay clear (phi >= {deepest})"
        assert gen.params["path_phi_min"] == pytest.approx(deepest, abs=1e-12)
        assert s.controller.gains == "given" and s.controller.kp == 6.0
        assert s.controller.limits == "none"
    # the same task under the bounded law (two-pandas-limits' settings): its start outside
    # R gives V(0) = 0, and the guarantee's assumptions hold
    bounded = s.replace(controller=dict(limits="urdf", gains="auto", mu_eps=1.0,
                                        detour_timeout=8.0))
    assert build(bounded).limits.failure() is None


def test_exhausted_draws_and_a_margin_without_room_are_refused() -> None:
    spec = cell_spec("two-ur5", generator="max_tries = 3\nmin_hand_height = 5.0")
    with pytest.raises(ScenarioError, match="3 hand height") as err:
        generate(spec, 0)
    assert err.value.field == "generator" and "no acceptable draw in 3 tries" in str(err.value)
    with pytest.raises(ScenarioError, match="no range") as err:
        generate(cell_spec("two-pandas", generator="joint_margin = 2.0"), 0)
    assert err.value.field == "generator.joint_margin"


def test_nodetour_keeps_the_perturbation_and_drops_the_detours() -> None:
    s = generate(cell_spec("two-pandas"), 0).scenario
    plain = campaign_variant(s, "cooperative")
    off = campaign_variant(s, "cooperative-nodetour")
    assert not isinstance(plain, str) and not isinstance(off, str)
    assert plain.controller.detour_step == 0.6 and off.controller.detour_step == 0.0
    assert off.controller.mu_eps == plain.controller.mu_eps == 10.0


# --------------------------------------------------------------------------- the spec


def test_spec_round_trip_and_planar_identities_unchanged() -> None:
    extra = "base_yaw = [-2.0, 2.0]\ngoal_min_distance = 0.25"
    spec = cell_spec("panda-ur5-xarm7", generator=extra)
    data = spec.to_dict()
    assert data["generator"]["family"] == "panda-ur5-xarm7"
    assert "start_min_distance" not in data["generator"]  # None: R
    again = parse_campaign(json.loads(json.dumps(data)))
    assert again == spec and again.identity() == spec.identity()
    assert isinstance(again.generator, CellGeneratorSpec)
    assert again.generator.goal_distance(again.safety) == 0.25
    assert cell_spec("two-pandas", generator=extra).identity() != spec.identity()
    # the planar campaigns keep the identities of their committed directories (resumable)
    for name in ("demo", "gain-sweep", "swaps-10k"):
        meta = json.loads((ROOT / "docs" / "campaigns" / name / "campaign.json").read_text())
        assert load_campaign(name).identity() == meta["identity"], name


BAD = [
    (('family = "two-pandas"', 'family = "frobnicate"'),
     ["generator.family", "frobnicate", "two-pandas", "panda-ur5-xarm7"]),
    (('family = "two-pandas"', 'family = "two-pandas"\nn_arms = [2]'),
     ["generator.n_arms", "planar generator"]),
    (('family = "two-pandas"', 'family = "two-pandas"\ngoal_min_distance = 0.15'),
     ["generator.goal_min_distance", "Theorem 1"]),
    (('family = "two-pandas"', 'family = "two-pandas"\nstart_min_distance = 0.04'),
     ["generator.start_min_distance", "safety.r"]),
    (('family = "two-pandas"', 'family = "two-pandas"\nbase_yaw = [-60, 0]'),
     ["generator.base_yaw", "[-45, 45]"]),
    (('family = "two-pandas"', 'family = "two-pandas"\npath_samples = 1'),
     ["generator.path_samples", ">= 2"]),
    (('family = "two-pandas"\n', 'base_yaw = [-1, 1]\n'),
     ["generator.base_yaw", "URDF families"]),
    (('R = 0.2', 'R = 0.2\nframe = 1'), ["safety.frame", "unknown key"]),
    (('R = 0.2', 'R = 0.2\nself_collision = true'), ["safety.self_collision", "within R"]),
]


@pytest.mark.parametrize("change, words", BAD)
def test_spec_refusals(tmp_path: Path, change: tuple[str, str], words: list[str],
                       capsys: pytest.CaptureFixture[str]) -> None:
    text = cell_text("two-pandas")
    assert change[0] in text
    err = campaign_refused(text.replace(*change), tmp_path, capsys)
    for w in words:
        assert w in err, err


def test_cli_refuses_a_bad_family_in_one_line(tmp_path: Path) -> None:
    spec = tmp_path / "bad.toml"
    spec.write_text(cell_text("two-ur10"))
    proc = run_cli("campaign", str(spec), "--out", str(tmp_path / "x"))
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "generator.family" in proc.stderr and "two-ur10" in proc.stderr
    assert "two-ur5" in proc.stderr and not (tmp_path / "x").exists()


def test_builtin_3d_campaigns() -> None:
    names = builtin_campaigns()
    for name, family in (("pandas-1k", "two-pandas"), ("ur5s-1k", "two-ur5"),
                         ("three-arms-1k", "panda-ur5-xarm7")):
        assert name in names
        spec = load_campaign(name)
        assert isinstance(spec.generator, CellGeneratorSpec)
        assert spec.generator.family == family and spec.n_scenarios == 1000
        assert spec.controllers == ("cooperative", "cooperative-nodetour", "cbf-qp")
        assert spec.scenarios_for("cooperative") == 1000 and spec.scenarios_for("cbf-qp") == 200



# --------------------------------------------------------------------------- running


@pytest.mark.parametrize("family", URDF_FAMILIES)
def test_two_runs_of_each_family_end_to_end(family: str, tmp_path: Path) -> None:
    spec = cell_spec(family)
    out = tmp_path / family
    run = run_campaign(spec, out, serial=True, progress=False)
    assert run.new == 2 and run.total == 2
    assert part_paths(out)
    rows = read_runs(out).to_pylist()
    assert [r["run_key"] for r in rows] == ["000000/cooperative/000", "000001/cooperative/000"]
    for r in rows:
        assert r["status"] == "ok" and r["family"] == family and r["engine"] == "compiled"
        assert r["t_end"] == pytest.approx(0.2) and not r["collided"]
        assert r["n_arms"] == len(FAMILIES[family]) and r["path_phi_min"] <= 0.04
        assert r["arm0_model"] == FAMILIES[family][0].model and r["kp"] == 6.0
    again = run_campaign(spec, out, serial=True, progress=False)
    assert again.new == 0 and again.done_before == 2


def test_summary_compares_the_detours_and_stratifies_by_family(tmp_path: Path) -> None:
    spec = cell_spec("two-ur5", controllers=["cooperative", "cooperative-nodetour"])
    run_campaign(spec, tmp_path, serial=True, progress=False)
    summarize(tmp_path)
    s = json.loads((tmp_path / "summary.json").read_text())
    assert s["detours"]["pairs"] == 2 and s["perturbation"] is None
    for c in ("cooperative", "cooperative-nodetour"):
        assert s["strata"][c]["two-ur5"]["n"] == 2
    text = (tmp_path / "summary.md").read_text()
    assert "## Deadlocks with and without the detour supervisor" in text
    assert "| two-ur5 |" in text


def test_builtin_spec_runs_a_few_from_the_cli_and_summarizes(tmp_path: Path,
                                                             capsys: pytest.CaptureFixture[str]
                                                             ) -> None:
    from coavoid.cli import main

    text = (ROOT / "src/coavoid/campaign/builtin/three-arms-1k.toml").read_text()
    spec = tmp_path / "short.toml"
    spec.write_text(text.replace("duration = 20.0", "duration = 0.2"))
    out = tmp_path / "short"
    code = main(["campaign", str(spec), "--out", str(out), "--max-runs", "2", "--serial",
                 "--quiet", "--summarize"])
    assert code == 0, capsys.readouterr().err
    rows = read_runs(out).to_pylist()
    assert sorted(r["controller"] for r in rows) == ["cooperative", "cooperative-nodetour"]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["strata"]["cooperative"]["panda-ur5-xarm7"]["n"] == 1
    assert summary["detours"]["pairs"] == 1
