"""``coavoid compare`` writes every file it promises, with one CSV row per scenario and
controller; and the seeded random swaps are reproducible."""

from __future__ import annotations

import csv
import json
import re
from pathlib import Path

import numpy as np
import pytest

from coavoid.scenarios.build import build
from coavoid.scenarios.random import random_planar_swap
from coavoid.sim.metrics import SPEC_KEYS
from coavoid.studies.compare import COMPARISON_SET, resolve_scenarios
from conftest import run_cli


def test_compare_writes_every_file(tmp_path: Path) -> None:
    out = tmp_path / "cmp"
    proc = run_cli("compare", "paper-dual-2dof", "random-swap-2", "--controllers",
                   "cooperative,distance-only,none", "--duration", "0.3", "--out", str(out),
                   "--quiet")
    assert proc.returncode == 0, proc.stderr
    for name in ("comparison.md", "comparison.csv", "summary.json", "energy.png",
                 "min_distance.png", "step_times.png", "distance_paper-dual-2dof.png",
                 "distance_random-swap-2.png"):
        assert (out / name).stat().st_size > 0, name
    with (out / "comparison.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 6
    assert set(rows[0]) >= {"scenario", "controller", *SPEC_KEYS}
    by = {(r["scenario"], r["controller"]): r for r in rows}
    assert by[("paper-dual-2dof", "none")]["status"] == "collision"
    assert by[("paper-dual-2dof", "cooperative")]["status"] == "ok"
    assert float(by[("paper-dual-2dof", "cooperative")]["min_distance"]) > 0.1
    md = (out / "comparison.md").read_text()
    assert "## random-swap-2" in md and "| distance-only |" in md
    # every table renders (no cell splits its row): 2 scenarios and the claims, each with
    # its header row and one row per run or claim, every header with its unit
    import markdown

    from coavoid.output.format import format_value

    html = markdown.markdown(md, extensions=["tables"])
    tables = re.findall(r"<table>.*?</table>", html, re.S)
    assert len(tables) == 3
    heads = re.findall(r"<th>(.*?)</th>", tables[0])
    assert heads[:3] == ["controller", "status", "min distance [m]"]
    assert "max ‖u‖∞ [N m]" in heads and "energy ∫‖u‖² [N² m² s]" in heads
    for table in tables[:2]:
        rows = re.findall(r"<tr>(.*?)</tr>", table, re.S)
        assert len(rows) == 4  # header + 3 controllers
        assert all(len(re.findall(r"<t[hd]>", r)) == len(heads) for r in rows)
    assert tables[2].count("<tr>") == 1 + len(summary_claims(out))
    assert "lower integral of |du/dt|^2" in tables[2]
    assert not re.search(r"^\|.*\|$", re.sub(r"<[^>]*>", "", html), re.M)
    # the numbers of the report are those of the CSV in the one report format
    coop = by[("paper-dual-2dof", "cooperative")]
    cells = re.findall(r"<td>(.*?)</td>", tables[0].split("</tr>")[1])
    assert cells[2] == format_value(float(coop["min_distance"]))
    summary = json.loads((out / "summary.json").read_text())
    assert summary["controllers"] == ["cooperative", "distance-only", "none"]


def summary_claims(out: Path) -> list[dict[str, object]]:
    claims: list[dict[str, object]] = json.loads((out / "summary.json").read_text())["claims"]
    return claims


@pytest.mark.parametrize("args, words", [
    (["paper-dual-2dof", "--controllers", "cooperative,frobnicate"], ["frobnicate", "valid"]),
    (["no-such-scenario"], ["no-such-scenario"]),
    (["paper-dual-2dof", "--duration", "-1"], ["--duration"]),
])
def test_compare_refusals(tmp_path: Path, args: list[str], words: list[str]) -> None:
    proc = run_cli("compare", *args, "--out", str(tmp_path / "x"))
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    for w in words:
        assert w in proc.stderr, proc.stderr


def test_random_swaps_are_seeded_and_safe_at_both_ends() -> None:
    a, b = random_planar_swap(7), random_planar_swap(7)
    assert a == b and a != random_planar_swap(8)
    for seed in range(10):
        setup = build(random_planar_swap(seed))
        r = setup.scenario.safety.R
        # hands start (and end) outside the detection radius, and must pass each other
        assert setup.cell.distances(setup.q0)[0] > r
        assert setup.cell.distances(setup.q_goal)[0] > r
        ee0, ee1 = setup.cell.end_effectors(setup.q0), setup.cell.end_effectors(setup.q_goal)
        np.testing.assert_allclose(ee1[0], ee0[1], atol=1e-9)
        np.testing.assert_allclose(ee1[1], ee0[0], atol=1e-9)


def test_comparison_group_expands() -> None:
    names = [s.name for s in resolve_scenarios(["comparison"])]
    assert names[:3] == list(COMPARISON_SET[:3])
    assert sum(n.startswith("random-swap-") for n in names) == 5
    assert "two-pandas-crossing" in names


def test_claim_verdicts_count_only_finished_runs() -> None:
    from coavoid.studies.compare import _Run, claims

    def run(s: str, kind: str, status: str = "ok", **m: float) -> _Run:
        return _Run(s, kind, {"status": status, **m}, None)

    runs = [run("a", "cooperative", min_distance=0.12, control_energy=5.0, step_time_us=10.0),
            run("a", "distance-only", min_distance=0.15, control_energy=4.0),
            run("b", "cooperative", min_distance=0.20, control_energy=3.0, step_time_us=9.0),
            run("b", "distance-only", min_distance=0.18, control_energy=4.0),
            run("c", "cooperative", "collision", min_distance=0.01),
            run("c", "distance-only", min_distance=0.3),
            run("a", "cbf-qp", step_time_us=400.0), run("b", "cbf-qp", "infeasible")]
    v = claims(runs, ["a", "b", "c"])
    closer = next(c for c in v if c["claim"] == "3")
    assert closer["scenarios"] == 2 and closer["wins"] == 1
    assert closer["verdict"] == "holds in 1 of 2"
    energy = next(c for c in v if "energy" in c["statement"])
    assert energy["verdict"] == "holds in 1 of 2"
    assert next(c for c in v if "smoother" in c["statement"])["verdict"] == "not measured"
    cheaper = [c for c in v if c["claim"] == "5"]
    assert {c["verdict"] for c in cheaper} == {"holds", "not measured"}
