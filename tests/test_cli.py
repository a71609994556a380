"""End-to-end tests of the command line: refusals (exit 2, one line), outputs, help."""

from __future__ import annotations

import csv
import json
import os
import re
from pathlib import Path

import pytest

from coavoid.cli import main
from coavoid.sim.metrics import SPEC_KEYS
from conftest import run_cli, run_refused


def _edit(text: str, old: str, new: str, count: int = 1) -> str:
    assert old in text, old
    return text.replace(old, new, count)


def _refusal(tmp_path: Path, text: str, capsys: pytest.CaptureFixture[str]) -> str:
    path = tmp_path / "s.toml"
    path.write_text(text)
    return run_refused([str(path)], tmp_path, capsys)


CASES = [
    # (description, old, new, words the message must contain)
    ("unknown key", 'kv = 1000.0', 'kv = 1000.0\nkvv = 3', ["kvv", "controller"]),
    ("missing required key", 'duration = 8.0', '', ["duration"]),
    ("wrong vector length", 'q0 = [2.0943951023931953, 1.5707963267948966]',
     'q0 = [2.0943951023931953]', ["arms[0].q0"]),
    ("r >= R", 'r = 0.1 ', 'r = 0.7 ', ["r"]),
    ("r <= 0", 'r = 0.1 ', 'r = 0.0 ', ["r"]),
    ("non-positive gain", 'kv = 1000.0', 'kv = -5.0', ["controller.kv"]),
    ("NaN", 'ka = 0.5', 'ka = nan', ["controller.ka"]),
    ("infinity", 'delta = 0.1', 'delta = inf', ["controller.delta"]),
    ("unknown controller kind", 'kind = "cooperative"', 'kind = "magic"',
     ["controller.kind", "cooperative", "distance-only", "apf", "none"]),
    ("unknown integrator", 'integrator = "rk4"', 'integrator = "euler"', ["integrator", "rk4"]),
    ("unknown geometry", 'geometry = "end-effector"', 'geometry = "spheres"', ["geometry"]),
    ("wrong type", 'dt = 0.001', 'dt = "small"', ["dt"]),
    ("invalid TOML", 'dt = 0.001', 'dt = = 0.001', ["TOML"]),
]


@pytest.mark.parametrize("what,old,new,words", CASES, ids=[c[0] for c in CASES])
def test_refusals(tmp_path: Path, paper_text: str, capsys: pytest.CaptureFixture[str],
                  what: str, old: str, new: str, words: list[str]) -> None:
    err = _refusal(tmp_path, _edit(paper_text, old, new), capsys)
    for w in words:
        assert w in err, (what, err)


def test_start_inside_collision_set(tmp_path: Path, paper_text: str,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    # arm 1 starts where arm 0 starts, shifted by the base offset: same end-effector point
    text = _edit(paper_text, "q0 = [1.0471975511965976, 2.356194490192345]",
                 "q0 = [2.0943951023931953, 1.5707963267948966]")
    text = _edit(text, "base = [0.3, 0.0]", "base = [0.0, 0.0]")
    text = _edit(text, "q_goal = [2.0943951023931953, 1.5707963267948966]",
                 "q_goal = [2.5, 1.0]")
    err = _refusal(tmp_path, text, capsys)
    assert "start" in err and "arm0-arm1" in err and re.search(r"phi = [0-9.e-]+ m", err)


def test_goal_inside_collision_set(tmp_path: Path, paper_text: str,
                                   capsys: pytest.CaptureFixture[str]) -> None:
    text = _edit(paper_text, "base = [0.3, 0.0]", "base = [0.0, 0.0]")
    text = _edit(text, "q_goal = [2.0943951023931953, 1.5707963267948966]",
                 "q_goal = [1.0471975511965976, 2.356194490192345]")
    err = _refusal(tmp_path, text, capsys)
    assert "goal" in err and "arm0-arm1" in err and "q_goal" in err


def test_unknown_scenario_and_bad_set(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["run", "no-such-scenario", "--out", str(tmp_path)]) == 2
    assert "coavoid scenarios" in capsys.readouterr().err
    assert main(["run", "paper-dual-2dof", "--out", str(tmp_path), "--set", "novalue"]) == 2
    assert "KEY=VALUE" in capsys.readouterr().err
    assert main(["run", "paper-dual-2dof", "--out", str(tmp_path),
                 "--set", "controller.kv=0"]) == 2
    assert "controller.kv" in capsys.readouterr().err


@pytest.mark.parametrize("value", ["0", "-1e-3", "nan", "inf", '"tight"'])
def test_a_bad_goal_tolerance_is_refused_in_one_line(tmp_path: Path, value: str,
                                                     capsys: pytest.CaptureFixture[str]
                                                     ) -> None:
    assert main(["run", "paper-dual-2dof", "--out", str(tmp_path / "x"),
                 "--set", f"controller.goal_tol={value}"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("coavoid: error: ") and err.count("\n") == 1
    assert "controller.goal_tol" in err and "Traceback" not in err
    assert not (tmp_path / "x").exists()


def test_a_stalled_run_says_so_exits_0_and_its_report_warns(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The mirror swap without deadlock handling under W = delta rests at its saddle from
    0.12 s (measured): stalled, not ok; the run itself finished, so exit 0."""
    from coavoid.output.html import run_status

    out = tmp_path / "stuck"
    assert main(["run", "mirror-deadlock", "--controller", "distance-only", "--no-figures",
                 "--out", str(out), "--set", "controller.mu_eps=0", "--set",
                 "duration=3"]) == 0
    lines = capsys.readouterr().out.strip().splitlines()
    assert lines[-1].startswith("report: ")
    assert "status stalled (stalled: the arms stopped 0.404 rad short of their goals" \
        in lines[-2] and "closest pair left-right" in lines[-2]
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "stalled" and m["stall_pair"] == "left-right"
    assert m["goal_tol"] == 0.001 and m["stall_time"] < 0.2
    level, headline, detail = run_status(m)
    assert (level, headline) == ("warn", "STALLED: THE ARMS STOPPED SHORT OF THEIR GOALS")
    assert detail == m["message"]
    assert 'data-level="warn"' in (out / "report.html").read_text()


def test_usage_errors_are_one_line() -> None:
    proc = run_cli("run")
    assert proc.returncode == 2
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    proc = run_cli("frobnicate")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1


def test_help_and_version() -> None:
    proc = run_cli()
    assert proc.returncode == 0 and "run" in proc.stdout and "reproduce" in proc.stdout
    proc = run_cli("--version")
    assert proc.returncode == 0 and re.match(r"coavoid \d+\.\d+\.\d+", proc.stdout)


def test_scenarios_lists_builtins() -> None:
    proc = run_cli("scenarios")
    assert proc.returncode == 0
    for name in ("paper-dual-2dof", "mirror-deadlock", "remark1-goals-inside"):
        assert name in proc.stdout


def test_validate(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["validate", "paper-dual-2dof"]) == 0
    assert "valid" in capsys.readouterr().out


def test_run_writes_metrics_series_and_figures(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = run_cli("run", "paper-dual-2dof", "--out", str(out))
    assert proc.returncode == 0, proc.stderr
    m = json.loads((out / "metrics.json").read_text())
    for key in SPEC_KEYS:
        assert key in m
    assert m["status"] == "ok" and m["collided"] is False and m["converged"] is True
    assert m["min_distance"] > 0.1
    with (out / "trajectory.csv").open() as fh:
        rows = list(csv.reader(fh))
    header = rows[0]
    for col in ("t", "q_arm0_1", "qd_arm1_2", "u_arm0_2", "phi_arm0-arm1", "W_arm0-arm1", "V",
                "Vdot"):
        assert col in header
    assert len(rows) == 8001 + 1
    for fig in ("joint_angles.png", "paths.png", "distance.png", "lyapunov.png", "weight.png"):
        assert (out / fig).stat().st_size > 1000
    assert json.loads((out / "scenario.json").read_text())["name"] == "paper-dual-2dof"


def test_collision_is_reported_not_success(tmp_path: Path) -> None:
    out = tmp_path / "none"
    proc = run_cli("run", "paper-dual-2dof", "--out", str(out), "--controller", "none",
                   "--no-figures")
    assert proc.returncode == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "collision" and m["collided"] is True and m["converged"] is False
    assert m["min_distance"] <= 0.1


def test_divergence_is_reported(tmp_path: Path) -> None:
    out = tmp_path / "coarse"
    proc = run_cli("run", "paper-dual-2dof", "--out", str(out), "--set", "dt=0.01",
                   "--no-figures")
    assert proc.returncode == 0
    m = json.loads((out / "metrics.json").read_text())
    assert m["status"] == "diverged" and m["converged"] is False


# ------------------------------------------------------------ output paths (issue 13, item 4)

def _bad_outs(tmp_path: Path) -> dict[str, str]:
    afile = tmp_path / "afile"
    afile.write_text("not a directory\n")
    return {"an existing file": str(afile), "a path under a file": str(afile / "sub"),
            "the empty path": ""}


OUT_COMMANDS = [
    ["run", "paper-dual-2dof", "--no-figures"],
    ["compare", "paper-dual-2dof", "--controllers", "none", "--duration", "0.01"],
    ["reproduce", "paper", "--quick"],
    ["robustness", "--quick"],
    ["campaign", "demo", "--max-runs", "1"],
    ["summarize", "SOMEDIR"],
]


@pytest.mark.parametrize("argv", OUT_COMMANDS, ids=[a[0] for a in OUT_COMMANDS])
def test_bad_out_refused_before_any_work(argv: list[str], tmp_path: Path,
                                         capsys: pytest.CaptureFixture[str],
                                         monkeypatch: pytest.MonkeyPatch) -> None:
    from coavoid.scenarios.build import Setup

    def no_work(*_a: object, **_k: object) -> None:
        raise AssertionError("worked before refusing --out")

    monkeypatch.setattr(Setup, "run", no_work)
    for name in ("compare", "reproduce_paper", "reproduce_robustness"):
        for module in ("coavoid.studies.compare", "coavoid.studies.reproduce",
                       "coavoid.studies.robustness"):
            monkeypatch.setattr(f"{module}.{name}", no_work, raising=False)
    monkeypatch.setattr("coavoid.campaign.runner.run_campaign", no_work)
    monkeypatch.setattr("coavoid.campaign.summary.summarize", no_work)
    args = [str(tmp_path) if a == "SOMEDIR" else a for a in argv]
    for what, out in _bad_outs(tmp_path).items():
        assert main([*args, "--out", out]) == 2, what
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and err.startswith("coavoid: error: --out"), (what, err)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["afile"]


@pytest.mark.parametrize("argv", [["animate", "RUN"], ["report", "RUN"]])
def test_bad_out_file_refused(argv: list[str], tmp_path: Path,
                              capsys: pytest.CaptureFixture[str]) -> None:
    afile = tmp_path / "afile"
    afile.write_text("x")
    args = [str(tmp_path) if a == "RUN" else a for a in argv]
    for out in ("", str(tmp_path), str(afile / "x.gif")):
        assert main([*args, "--out", out]) == 2, out
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--out" in err, err


@pytest.mark.skipif(not hasattr(os, "geteuid") or os.geteuid() == 0,
                    reason="root writes into read-only directories")
def test_read_only_out_refused(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        for out in (ro, ro / "sub"):
            assert main(["run", "paper-dual-2dof", "--no-figures", "--out", str(out)]) == 2
            assert "not writable" in capsys.readouterr().err
        assert list(ro.iterdir()) == []
    finally:
        ro.chmod(0o755)


def test_rerun_never_mixes_two_runs(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "run"
    short = ["--set", "duration=0.05", "--set", "dt=0.005"]
    assert main(["run", "paper-dual-2dof", "--out", str(out), *short]) == 0
    first = {p.name for p in out.iterdir()}
    assert {"joint_angles.png", "metrics.json", "report.html"} <= first
    (out / "notes.txt").write_text("mine\n")  # not a file of a run: kept
    assert main(["run", "mirror-deadlock", "--out", str(out), "--no-figures", *short]) == 0
    capsys.readouterr()
    names = {p.name for p in out.iterdir()}
    assert not any(n.endswith(".png") for n in names), names
    assert names == {"metrics.json", "trajectory.csv", "scenario.json", "report.html",
                     "notes.txt"}
    assert json.loads((out / "scenario.json").read_text())["name"] == "mirror-deadlock"
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".partial")]


def test_failed_write_leaves_old_run(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                     monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "run"
    short = ["--set", "duration=0.05", "--set", "dt=0.005", "--no-figures"]
    assert main(["run", "paper-dual-2dof", "--out", str(out), *short]) == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}

    def broken(*_a: object, **_k: object) -> None:
        raise OSError("disk full")

    monkeypatch.setattr("coavoid.output.files.write_trajectory", broken)
    assert main(["run", "mirror-deadlock", "--out", str(out), *short]) == 1
    capsys.readouterr()
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run"]


def test_study_rerun_replaces_its_files(tmp_path: Path) -> None:
    from coavoid.output.files import staged_output

    out = tmp_path / "study"
    out.mkdir()
    for name in ("distance_old.png", "summary.json", "keep.txt"):
        (out / name).write_text("old")
    (out / "runs").mkdir()
    (out / "runs" / "x").write_text("old")
    def owned(name: str) -> bool:
        return name in ("runs", "summary.json") or name.endswith(".png")

    with staged_output(out, owned, marker="report.md") as tmp:  # no report.md: not a study
        (tmp / "summary.json").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == ["distance_old.png", "keep.txt", "runs",
                                                      "summary.json"]
    (out / "report.md").write_text("old")
    with staged_output(out, owned, marker="report.md") as tmp:
        (tmp / "summary.json").write_text("new")
        (tmp / "distance_new.png").write_text("new")
    assert sorted(p.name for p in out.iterdir()) == ["distance_new.png", "keep.txt",
                                                      "report.md", "summary.json"]
    assert (out / "summary.json").read_text() == "new"
    with pytest.raises(RuntimeError), staged_output(out) as tmp:
        (tmp / "summary.json").write_text("newer")
        raise RuntimeError("study failed")
    assert (out / "summary.json").read_text() == "new"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["study"]


def test_unwritable_out_refused_even_as_root(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str],
                                             monkeypatch: pytest.MonkeyPatch) -> None:
    # root may write anywhere: os.access stands in for a read-only directory
    ro = tmp_path / "ro"
    ro.mkdir()
    real = os.access
    monkeypatch.setattr("coavoid.output.files.os.access",
                        lambda p, mode: Path(p) != ro and real(p, mode))
    for out in (ro, ro / "sub"):
        assert main(["run", "paper-dual-2dof", "--no-figures", "--out", str(out)]) == 2
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "not writable" in err and str(ro) in err
    assert list(ro.iterdir()) == []


def test_python_dash_m_coavoid_is_the_command_line() -> None:
    import subprocess
    import sys

    proc = subprocess.run([sys.executable, "-m", "coavoid", "validate", "no-such-scenario"],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert proc.stderr.startswith("coavoid: error:") and "no-such-scenario" in proc.stderr


def test_scenario_json_says_what_ran(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """The keys the build fills in (here the default deadlock handling) are in the file,
    and running the file again runs the same controller."""
    out = tmp_path / "run"
    short = ["--set", "duration=0.05", "--set", "controller.deadlock=auto", "--no-figures"]
    assert main(["run", "mirror-deadlock", "--out", str(out), *short]) == 0
    ctl = json.loads((out / "scenario.json").read_text())["controller"]
    assert ctl["deadlock"] == "auto"
    assert ctl["detour_step"] == 0.5 and ctl["detour_mode"] == "escalate"  # filled in
    assert ctl["mu_eps"] == 200.0  # given by the file: kept
    # the file runs again as it is, and there is nothing more to fill in
    again = tmp_path / "again"
    assert main(["run", str(out / "scenario.json"), "--out", str(again), "--no-figures"]) == 0
    capsys.readouterr()
    assert json.loads((again / "scenario.json").read_text())["controller"] == ctl
    assert json.loads((again / "metrics.json").read_text())["goal_switches"] == \
        json.loads((out / "metrics.json").read_text())["goal_switches"]
    bad = tmp_path / "bad.json"
    bad.write_text("[1, 2]")
    assert main(["run", str(bad), "--out", str(tmp_path / "x")]) == 2
    assert "a scenario is a JSON object" in capsys.readouterr().err
