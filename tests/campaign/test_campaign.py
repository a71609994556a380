"""Campaigns (issue 6): seeded generation, resumable Parquet parts, the process pool and
Dask paths, the summary's statistics and the gain sweep."""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow.parquet as pq
import pytest
from faults import TINY  # the tiny campaign of every test here

from coavoid.campaign.generate import generate, planar_mass_matrices
from coavoid.campaign.runner import campaign_variant, classify, plan, run_campaign, run_one
from coavoid.campaign.spec import GROWABLE, LATER_KEYS, loads_campaign, parse_campaign
from coavoid.campaign.stats import clopper_pearson, pareto_mask, upper_bound
from coavoid.campaign.store import TIMING_COLUMNS, read_runs
from coavoid.campaign.summary import summarize
from coavoid.errors import ScenarioError
from coavoid.model.arms.planar import PlanarArm
from coavoid.scenarios.build import build
from conftest import campaign_refused, run_cli


def tiny(**campaign: Any) -> Any:
    spec = loads_campaign(TINY)
    data = spec.to_dict()
    data["campaign"].update(campaign)
    return parse_campaign(data)


def _table(out: Path) -> Any:
    return read_runs(out).drop_columns(list(TIMING_COLUMNS)).sort_by("run_key")


# --------------------------------------------------------------------------- generation


def test_same_seed_same_scenarios_and_any_subset_alone() -> None:
    spec = tiny(n_scenarios=50)
    first = [generate(spec, i) for i in range(12)]
    again = [generate(spec, i) for i in reversed(range(12))][::-1]
    assert [g.scenario for g in first] == [g.scenario for g in again]
    assert [g.params for g in first] == [g.params for g in again]
    other = tiny(seed=12)
    assert generate(other, 3).scenario != first[3].scenario
    assert generate(spec, 3).scenario.name == "tiny-000003"


def test_generated_scenarios_are_safe_and_as_drawn() -> None:
    spec = tiny(n_scenarios=60)
    R = spec.safety.R
    kinds = set()
    for i in range(60):
        g = generate(spec, i)
        s, p = g.scenario, g.params
        setup = build(s)  # refuses an unsafe start or goal
        kinds.add(p["swap_kind"])
        assert s.n_arms == p["n_arms"] and 2 <= s.n_arms <= 3
        assert p["lambda_min_M"] >= spec.generator.min_mass_eigenvalue
        goals = np.array([arm.end_effector(np.asarray(a.q_goal))[0][:2]
                          for arm, a in zip(setup.cell.arms, s.arms, strict=True)])
        gaps = [np.linalg.norm(goals[a] - goals[b]) for a in range(len(goals))
                for b in range(a + 1, len(goals))]
        assert min(gaps) == pytest.approx(p["goal_gap_min"], abs=1e-9)
        assert (min(gaps) < R) == p["goal_inside"]
        if p["swap_kind"] == "mirror":
            a0, a1 = s.arms
            assert a1.q0[0] == pytest.approx(math.pi - a0.q0[0])
            assert a1.links == a0.links and a1.base[0] == pytest.approx(-a0.base[0])
    assert kinds == {"head-on", "crossing", "mirror"}


def test_vectorized_inertia_matrix_matches_the_arm() -> None:
    rng = np.random.default_rng(1)
    for n in (2, 3):
        L, m, c, inertia = (rng.uniform(0.5, 1.5, n) for _ in range(4))
        c = c * L / 2
        q = rng.uniform(-3, 3, (4, n))
        arm = PlanarArm(lengths=L, masses=m, com=c, inertias=inertia)
        M = planar_mass_matrices(q, L, m, c, inertia)
        for k in range(4):
            np.testing.assert_allclose(M[k], arm.mass_matrix(q[k]), atol=1e-12)


def test_plan_respects_max_scenarios_and_sweep_points() -> None:
    data = loads_campaign(TINY).to_dict()
    data["campaign"]["max_scenarios"] = {"none": 2}
    data["sweep"] = {"mode": "grid", "ka": [0.2, 1.0]}
    spec = parse_campaign(data)
    tasks = plan(spec)
    assert len(tasks) == 2 * (4 + 4 + 2)
    assert len({t.key for t in tasks}) == len(tasks)
    assert max(t.scenario for t in tasks if t.controller == "none") == 1


# --------------------------------------------------------------------------- running


def test_same_seed_same_results_and_parts_are_atomic(tmp_path: Path) -> None:
    spec = tiny()
    a = run_campaign(spec, tmp_path / "a", serial=True, progress=False, part_size=5)
    run_campaign(spec, tmp_path / "b", serial=True, progress=False)
    assert a.new == 12 and len(a.parts) == 3  # 5 + 5 + 2 rows
    assert _table(tmp_path / "a").equals(_table(tmp_path / "b"))
    rows = read_runs(tmp_path / "a").to_pylist()
    by = {r["run_key"]: r for r in rows}
    assert by["000000/none/000"]["mu_eps"] == 50.0
    assert by["000000/cooperative-noperturb/000"]["mu_eps"] == 0.0
    assert {r["engine"] for r in rows} == {"compiled"}  # closed-form kinds, planar cells


def test_compiled_engine_agrees_with_the_reference_path(tmp_path: Path) -> None:
    """``engine="auto"`` runs the closed-form kinds in the compiled core and the rest on
    the reference path; every row agrees with ``engine="reference"``: the same status and
    outcome, the metrics to 1e-6 relative (docs/batch.md: 1e-9 measured; the margin is
    for chaotic mirror swaps, none of which is among these scenarios)."""
    spec = tiny(n_scenarios=5, duration=1.5,
                controllers=["cooperative", "distance-only", "apf", "none", "cbf-qp"])
    run_campaign(spec, tmp_path / "auto", serial=True, progress=False)
    run_campaign(spec, tmp_path / "ref", serial=True, progress=False, engine="reference")
    auto = {r["run_key"]: r for r in read_runs(tmp_path / "auto").to_pylist()}
    ref = {r["run_key"]: r for r in read_runs(tmp_path / "ref").to_pylist()}
    assert auto.keys() == ref.keys() and len(auto) == 25
    assert all(r["swap_kind"] != "mirror" for r in ref.values())
    for key, a in auto.items():
        b = ref[key]
        assert b["engine"] == "reference"
        assert a["engine"] == ("reference" if a["controller"] == "cbf-qp" else "compiled")
        assert (a["status"], a["outcome"]) == (b["status"], b["outcome"]), key
        for col in ("min_distance", "control_energy", "final_error", "max_torque",
                    "final_drift", "avoidance_active_fraction", "t_min_distance"):
            x, y = a[col], b[col]
            assert (x is None) == (y is None), (key, col)
            if x is not None:
                assert abs(x - y) <= 1e-6 * max(abs(y), 1e-9) + 1e-12, (key, col, x, y)
        if a["converged"]:
            assert abs(a["convergence_time"] - b["convergence_time"]) <= 1.5 * spec.dt
    assert {r["outcome"] for r in ref.values()} >= {"collision"}


def _metrics(status: str = "ok", *, collided: bool = False, converged: bool = False,
             final_error: float | None = 0.3, final_drift: float | None = 0.001
             ) -> dict[str, Any]:
    return {"status": status, "collided": collided, "converged": converged,
            "final_error": final_error, "final_drift": final_drift}


@pytest.mark.parametrize("metrics, outcome", [
    (_metrics(converged=True, final_error=2e-4, final_drift=1e-6), "converged"),
    # deadlock: ok, not converged, >= 0.05 rad from the goal, < 0.01 rad of motion in 1 s
    (_metrics(final_error=0.3, final_drift=0.001), "deadlock"),
    (_metrics(final_error=0.05, final_drift=0.0099), "deadlock"),
    (_metrics(final_error=0.0499, final_drift=0.001), "unsettled"),  # near the goal
    (_metrics(final_error=0.3, final_drift=0.01), "unsettled"),  # still moving
    (_metrics(final_error=0.3, final_drift=None), "unsettled"),  # no drift measured
    # stalled (no 5 % progress over the last second): a finished run, by what it reached
    (_metrics("stalled", final_error=0.3, final_drift=0.001), "deadlock"),
    (_metrics("stalled", final_error=0.3, final_drift=0.02), "unsettled"),  # chatters
    (_metrics("stalled", final_error=0.01, final_drift=0.0), "unsettled"),  # near the goal
    (_metrics("stalled", collided=True), "collision"),
    (_metrics("diverged", final_error=None, final_drift=None), "diverged"),
    (_metrics("timeout"), "timeout"),
    (_metrics("collision", collided=True, final_drift=0.5), "collision"),
    (_metrics("diverged", collided=True), "collision"),  # collided, then blew up
    (_metrics("ok", collided=True, converged=True), "collision"),
    # a status this version does not know is never a convergence (nor a deadlock)
    (_metrics("certificate-broken", converged=True, final_error=1e-4), "certificate-broken"),
    (_metrics("certificate-broken", final_error=0.3, final_drift=0.0), "certificate-broken"),
    ({"status": "not applicable", "message": "cbf-qp: not applicable"}, "not applicable"),
    ({"status": "error", "message": "RuntimeError: boom"}, "error"),
])
def test_outcome_of_hand_built_metrics(metrics: dict[str, Any], outcome: str) -> None:
    assert classify(metrics) == outcome


def test_summary_counts_an_unknown_status_as_a_run_that_did_not_converge(
        tmp_path: Path) -> None:
    """Rows written by hand (known outcomes): one converged, one deadlock, one collision,
    one with a status this version does not know (converged flag set), one error."""
    from coavoid.campaign.runner import Task, _row
    from coavoid.campaign.store import PartWriter, write_meta

    spec = tiny(n_scenarios=5, controllers=["cooperative"])
    cases = [_metrics(converged=True, final_error=1e-4, final_drift=0.0),
             _metrics(final_error=0.3, final_drift=0.0),
             _metrics("collision", collided=True),
             _metrics("certificate-broken", converged=True, final_error=1e-4),
             {"status": "error", "message": "worker died"}]
    out = tmp_path / "hand"
    out.mkdir()
    write_meta(out, {"name": spec.name, "identity": spec.identity(), "spec": spec.to_dict(),
                     "sessions": []})
    writer = PartWriter(out)
    writer.add([_row(spec, Task(i, 0, "cooperative"), None, None,
                     {**m, "convergence_time": 1.0 if m.get("converged") else None}, 0.1)
                for i, m in enumerate(cases)])
    writer.flush()
    summarize(out)
    coop = json.loads((out / "summary.json").read_text())["controllers"]["cooperative"]
    assert coop["rows"] == 5 and coop["simulated"] == 4 and coop["error"] == 1
    assert coop["outcomes"] == {"certificate-broken": 1, "collision": 1, "converged": 1,
                                "deadlock": 1, "error": 1}
    assert (coop["convergence"]["k"], coop["convergence"]["n"]) == (1, 4)
    assert (coop["collision"]["k"], coop["deadlock"]["k"]) == (1, 1)
    assert coop["convergence_time"]["n"] == 1


def test_summary_counts_stalled_runs_and_keeps_their_distances(tmp_path: Path) -> None:
    """A stalled run was ok before the status existed: it counts in the distances and the
    energies as before, apart in its own count, and never as a convergence."""
    from coavoid.campaign.runner import Task, _row
    from coavoid.campaign.store import PartWriter, write_meta

    spec = tiny(n_scenarios=4, controllers=["cooperative"])
    cases = [{**_metrics(converged=True, final_error=1e-4, final_drift=0.0),
              "min_distance": 0.3, "control_energy": 1.0, "convergence_time": 1.0},
             {**_metrics("stalled", final_error=0.3, final_drift=0.0), "min_distance": 0.2,
              "control_energy": 2.0, "stall_time": 0.5, "stall_pair": "arm0-arm1"},
             {**_metrics("stalled", final_error=0.3, final_drift=0.5), "min_distance": 0.25,
              "control_energy": 3.0},
             {**_metrics("uncertified", converged=True, final_error=1e-4),
              "min_distance": 0.01, "control_energy": 9.0, "convergence_time": 2.0}]
    out = tmp_path / "stalled"
    out.mkdir()
    write_meta(out, {"name": spec.name, "identity": spec.identity(), "spec": spec.to_dict(),
                     "sessions": []})
    writer = PartWriter(out)
    writer.add([_row(spec, Task(i, 0, "cooperative"), None, None, m, 0.1)
                for i, m in enumerate(cases)])
    writer.flush()
    rows = read_runs(out).sort_by("run_key").to_pylist()
    assert [r["stall_pair"] for r in rows] == [None, "arm0-arm1", None, None]
    assert rows[1]["stall_time"] == 0.5
    summarize(out)
    coop = json.loads((out / "summary.json").read_text())["controllers"]["cooperative"]
    assert coop["simulated"] == 4 and coop["stalled"] == 2 and coop["uncertified"] == 1
    assert coop["outcomes"] == {"converged": 2, "deadlock": 1, "unsettled": 1}
    assert (coop["convergence"]["k"], coop["deadlock"]["k"]) == (2, 1)
    # the distances and energies of the ok and stalled runs, not of the uncertified one
    assert coop["min_distance"]["n"] == 3 and coop["min_distance"]["min"] == 0.2
    assert coop["control_energy"]["max"] == 3.0
    md = (out / "summary.md").read_text()
    assert "goal_tol = 0.001 rad" in md and "`ok` or `stalled`" in md


class _Interrupt:
    """A run_one that presses Ctrl-C at its n-th call."""

    def __init__(self, n: int) -> None:
        self.n, self.calls = n, 0

    def __call__(self, scenario: Any, controller: str) -> dict[str, Any]:
        self.calls += 1
        if self.calls == self.n:
            raise KeyboardInterrupt
        return run_one(scenario, controller)


def test_resumption_after_an_interrupted_run(tmp_path: Path) -> None:
    spec = tiny()
    out = tmp_path / "c"
    with pytest.raises(KeyboardInterrupt):
        run_campaign(spec, out, serial=True, progress=False, batch_size=1,
                     run_one_fn=_Interrupt(6))
    written = read_runs(out)
    assert written.num_rows == 5  # every finished run was written before giving up
    (out / "runs" / ".part-00009.parquet.tmp").write_bytes(b"a part cut short")
    again = run_campaign(spec, out, serial=True, progress=False)
    assert again.done_before == 5 and again.new == 7
    table = read_runs(out)
    keys = table.column("run_key").to_pylist()
    assert len(keys) == len(set(keys)) == 12
    raw = sum(pq.read_table(p).num_rows for p in sorted((out / "runs").glob("part-*")))
    assert raw == 12  # nothing was run twice
    assert not list((out / "runs").glob(".*.tmp"))
    run_campaign(spec, tmp_path / "whole", serial=True, progress=False)
    assert _table(out).equals(_table(tmp_path / "whole"))
    meta = json.loads((out / "campaign.json").read_text())
    assert [s["interrupted"] for s in meta["sessions"]] == [True, False]
    assert run_campaign(spec, out, serial=True, progress=False).new == 0


def test_errors_are_rows_and_can_be_retried(tmp_path: Path) -> None:
    def broken(scenario: Any, controller: str) -> dict[str, Any]:
        if controller == "none":
            raise RuntimeError("boom")
        return run_one(scenario, controller)

    spec = tiny(n_scenarios=2)
    out = tmp_path / "e"
    run_campaign(spec, out, serial=True, progress=False, run_one_fn=broken)
    rows = {r["run_key"]: r for r in read_runs(out).to_pylist()}
    assert rows["000001/none/000"]["status"] == "error"
    assert rows["000001/none/000"]["message"] == "RuntimeError: boom"
    assert run_campaign(spec, out, serial=True, progress=False).new == 0
    retry = run_campaign(spec, out, serial=True, progress=False, retry_errors=True)
    assert retry.new == 2
    assert read_runs(out).num_rows == 6
    assert "error" not in read_runs(out).column("status").to_pylist()


def test_cli_max_runs_then_resume_on_a_process_pool(tmp_path: Path) -> None:
    spec = tmp_path / "tiny.toml"
    spec.write_text(TINY)
    out = tmp_path / "p"
    proc = run_cli("campaign", str(spec), "--out", str(out), "--max-runs", "5", "--workers",
                   "2", "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert "5 new runs" in proc.stdout and "5 of 12 done" in proc.stdout
    proc = run_cli("campaign", str(spec), "--out", str(out), "--workers", "2", "--quiet")
    assert proc.returncode == 0, proc.stderr
    assert "7 new runs" in proc.stdout and "12 of 12 done" in proc.stdout
    assert (out / "campaign.toml").read_text() == TINY
    run_campaign(loads_campaign(TINY), tmp_path / "s", serial=True, progress=False)
    assert _table(out).equals(_table(tmp_path / "s"))
    grown = TINY.replace("n_scenarios = 4", "n_scenarios = 5")
    spec.write_text(grown)
    proc = run_cli("campaign", str(spec), "--out", str(out), "--dry-run")
    assert proc.returncode == 0 and "15 runs" in proc.stdout and "12 already" in proc.stdout
    spec.write_text(grown.replace("seed = 11", "seed = 12"))
    proc = run_cli("campaign", str(spec), "--out", str(out), "--quiet")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert "campaign.seed: 11 before, 12 now" in proc.stderr


def test_dask_local_cluster_equals_the_process_pool(tmp_path: Path) -> None:
    distributed = pytest.importorskip("distributed")
    spec = tiny(n_scenarios=3)
    run_campaign(spec, tmp_path / "pool", workers=2, progress=False)
    with distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                  dashboard_address=None) as cluster:
        run = run_campaign(spec, tmp_path / "dask", scheduler=cluster.scheduler_address,
                           progress=False, batch_size=2)
    assert run.backend.startswith("dask") and run.workers == 2 and run.new == 9
    assert _table(tmp_path / "dask").equals(_table(tmp_path / "pool"))


# --------------------------------------------------------------------------- statistics


def test_clopper_pearson_known_values() -> None:
    assert upper_bound(0, 100) == pytest.approx(1 - 0.05 ** 0.01)
    assert upper_bound(0, 100) == pytest.approx(0.029513, abs=1e-6)
    assert upper_bound(0, 10_000) == pytest.approx(2.9953e-4, rel=1e-4)
    assert clopper_pearson(0, 10) == pytest.approx((0.0, 1 - 0.025 ** 0.1))
    lo, hi = clopper_pearson(5, 10)
    assert lo == pytest.approx(0.187086, abs=1e-6) and hi == pytest.approx(0.812914, abs=1e-6)
    assert clopper_pearson(10, 10)[0] == pytest.approx(0.025 ** 0.1)
    # the definition, through binomial tails rather than beta quantiles
    from scipy.stats import binom

    for k, n in ((3, 50), (1, 7), (40, 41)):
        lo, hi = clopper_pearson(k, n)
        assert binom.sf(k - 1, n, lo) == pytest.approx(0.025, abs=1e-9)
        assert binom.cdf(k, n, hi) == pytest.approx(0.025, abs=1e-9)
        assert binom.cdf(k, n, upper_bound(k, n)) == pytest.approx(0.05, abs=1e-9)


def test_pareto_mask() -> None:
    obj = np.array([[1, 5], [2, 2], [3, 3], [5, 1], [np.nan, 0], [1, 5]], dtype=float)
    assert pareto_mask(obj).tolist() == [True, True, False, True, False, True]


def test_summarize_writes_every_file(tmp_path: Path) -> None:
    spec = tiny(n_scenarios=5, controllers=("cooperative", "cooperative-noperturb", "none"))
    out = tmp_path / "sum"
    run_campaign(spec, out, serial=True, progress=False)
    proc = run_cli("summarize", str(out))
    assert proc.returncode == 0, proc.stderr
    for name in ("summary.md", "summary.json", "rates.png", "min_distance.png", "energy.png",
                 "convergence_time.png", "distributions.png"):
        assert (out / name).stat().st_size > 0, name
    s = json.loads((out / "summary.json").read_text())
    coop = s["controllers"]["cooperative"]
    assert coop["simulated"] == 5 and coop["collision"]["k"] == 0
    assert coop["collision"]["upper95"] == pytest.approx(1 - 0.05 ** 0.2)
    assert coop["collision"]["ci95"] == pytest.approx([0.0, 1 - 0.025 ** 0.2])
    none = s["controllers"]["none"]
    k = none["collision"]["k"]
    assert none["collision"]["ci95"] == pytest.approx(list(clopper_pearson(k, 5)))
    assert s["perturbation"]["pairs"] == 5
    assert [p["b"] for p in s["paired"]] == ["cooperative-noperturb", "none"]
    md = (out / "summary.md").read_text()
    assert "| cooperative | 5 | 0.00 % [0.00, 52.18]" in md
    assert "Deadlocks with and without the perturbation" in md


def test_gain_sweep_writes_the_pareto_plot(tmp_path: Path) -> None:
    data = loads_campaign(TINY).to_dict()
    data["campaign"].update(n_scenarios=2, controllers=["cooperative"])
    data["sweep"] = {"mode": "random", "n_points": 3, "ka": [0.1, 2.0], "kv": [500.0, 1000.0],
                     "log": ["ka"]}
    spec = parse_campaign(data)
    points = spec.sweep_points()
    assert points == parse_campaign(data).sweep_points() and len(points) == 3
    assert all(0.1 <= p["ka"] <= 2.0 and 500 <= p["kv"] <= 1000 for p in points)
    out = tmp_path / "sweep"
    run_campaign(spec, out, serial=True, progress=False)
    rows = read_runs(out).to_pylist()
    assert sorted({(r["sweep_point"], r["ka"], r["kv"]) for r in rows}) == [
        (p, points[p]["ka"], points[p]["kv"]) for p in range(3)]
    summarize(out)
    assert (out / "sweep_pareto.png").stat().st_size > 0
    s = json.loads((out / "summary.json").read_text())
    pts = s["sweep"]["controllers"]["cooperative"]
    assert len(pts) == 3 and any(p["pareto"] for p in pts)
    assert "## Gain sweep" in (out / "summary.md").read_text()


# --------------------------------------------------------------------------- refusals


@pytest.mark.parametrize("change, words", [
    (("n_scenarios = 4", "n_scenarios = 0"), ["campaign.n_scenarios", ">= 1"]),
    (('"none"]', '"frobnicate"]'), ["campaign.controllers", "frobnicate", "valid"]),
    (("duration = 0.3", "duration = 0.3\nspeed = 2"), ["campaign.speed", "unknown key"]),
    (("[controller]", "[generator]\nn_arms = [2, 5]\n[controller]"),
     ["generator.n_arms", "<= 3"]),
    (("[controller]", "[generator]\nlink_length = [1.2, 0.7]\n[controller]"),
     ["generator.link_length", "must not exceed"]),
    (("[controller]", "[generator]\nswap_kinds = [\"sideways\"]\n[controller]"),
     ["generator.swap_kinds", "sideways"]),
    (("[controller]", "[generator]\nmin_gap = 0.05\n[controller]"),
     ["generator.min_gap", "safety.r"]),
    (("[controller]", "[generator]\ngeometry = [\"capsules\"]\n[controller]"),
     ["generator.geometry", "cross each other's links"]),
    (("mu_eps = 50.0", "mu_eps = 50.0\nkind = \"apf\""), ["controller.kind"]),
    (("mu_eps = 50.0", "mu_eps = 50.0\n[sweep]\nka = [0.5, -1.0]"), ["sweep.ka", "> 0"]),
    (("mu_eps = 50.0", "mu_eps = 50.0\n[sweep]\nmode = \"random\"\nka = [0.1, 1.0]"),
     ["sweep.n_points"]),
    (("mu_eps = 50.0", "mu_eps = 50.0\n[sweep]\nmode = \"grid\"\nbeta = [1]"),
     ["sweep.beta", "unknown key"]),
])
def test_spec_refusals(tmp_path: Path, change: tuple[str, str], words: list[str],
                       capsys: pytest.CaptureFixture[str]) -> None:
    """In-process (a subprocess costs seconds of imports per case; the command's
    subprocess path is tested by the resume test and tests/test_cli.py)."""
    err = campaign_refused(TINY.replace(*change), tmp_path, capsys)
    for w in words:
        assert w in err, err
    with pytest.raises(ScenarioError):
        loads_campaign(TINY.replace(*change))


def test_cli_refuses_a_missing_campaign_and_directory(tmp_path: Path) -> None:
    proc = run_cli("campaign", "no-such-campaign", "--out", str(tmp_path / "x"))
    assert proc.returncode == 2 and "no-such-campaign" in proc.stderr and "demo" in proc.stderr
    proc = run_cli("summarize", str(tmp_path))
    assert proc.returncode == 2 and "not a campaign directory" in proc.stderr
    proc = run_cli("campaign", "demo", "--out", str(tmp_path / "y"), "--scheduler", "nowhere")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert "--scheduler nowhere" in proc.stderr and not (tmp_path / "y").exists()


def test_builtin_campaigns_parse() -> None:
    from coavoid.campaign.spec import builtin_campaigns, load_campaign

    names = builtin_campaigns()
    assert {"demo", "swaps-10k", "gain-sweep"} <= set(names)
    big = load_campaign("swaps-10k")
    assert big.scenarios_for("cooperative") == big.scenarios_for("distance-only") == 10_000
    assert all(big.scenarios_for(c) >= 1000 for c in big.controllers)
    demo = load_campaign("demo")
    assert demo.identity() != big.identity()
    assert generate(demo, 7).scenario.arms == generate(big, 7).scenario.arms


def test_goal_tol_in_the_identity_only_when_it_is_not_the_default() -> None:
    """A campaign written before ``[controller] goal_tol`` existed keeps its identity (and
    so resumes); another tolerance is another campaign, since it changes the outcomes."""
    base = loads_campaign(TINY)
    same = loads_campaign(TINY.replace("mu_eps = 50.0", "mu_eps = 50.0\ngoal_tol = 0.001"))
    other = loads_campaign(TINY.replace("mu_eps = 50.0", "mu_eps = 50.0\ngoal_tol = 1e-6"))
    assert base.to_dict()["controller"]["goal_tol"] == 0.001
    assert same.identity() == base.identity() != other.identity()
    # the identity an older version computed: the same spec without the key
    old = base.to_dict()
    for key in LATER_KEYS:  # goal_tol, and the keys that came after it
        del old["controller"][key]
    for key in GROWABLE:
        old["campaign"].pop(key, None)
    text = json.dumps(old, sort_keys=True)
    assert base.identity() == hashlib.sha256(text.encode()).hexdigest()[:16]
    with pytest.raises(ScenarioError) as info:
        loads_campaign(TINY.replace("mu_eps = 50.0", "mu_eps = 50.0\ngoal_tol = 0.0"))
    assert info.value.field == "controller.goal_tol"


def test_nodetour_under_the_default_handling_is_the_default_without_its_supervisor() -> None:
    data = loads_campaign(TINY).to_dict()
    del data["controller"]["mu_eps"]  # the default handling chooses the amplitude
    data["controller"]["deadlock"] = "auto"
    data["campaign"]["controllers"] = ["cooperative", "cooperative-nodetour"]
    spec = parse_campaign(data)
    s = generate(spec, 0).scenario
    ran = build(campaign_variant(s, "cooperative")).scenario.controller
    off = campaign_variant(s, "cooperative-nodetour")
    assert not isinstance(off, str)
    assert ran.detour_step > 0.0 and ran.detour_mode == "escalate" and ran.mu_eps > 0.0
    assert off.controller.deadlock == "given" and off.controller.detour_step == 0.0
    assert off.controller.mu_eps == ran.mu_eps  # the same perturbation, chosen per arm
    assert off.controller.deadlock_detector == ran.deadlock_detector == "stall"
    assert build(off).scenario.controller.detour_step == 0.0
    # the row's mu_eps is the amplitude that ran
    assert run_one(s, "cooperative")["mu_eps"] == ran.mu_eps
