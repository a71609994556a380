"""The reproduction's runs on a process pool (``coavoid.studies.pool``): the same logs and
metrics as in the calling process (wall times aside), in the jobs' order; and the whole
quick reproduction gives the same report tables pooled and serial (slow)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from coavoid.scenarios import load_scenario
from coavoid.studies import reproduce
from coavoid.studies.pool import default_workers, map_jobs

TIMING_KEYS = {"step_time_us", "step_time_p95_us", "wall_time_s", "time_per_step_us"}


def _square(x: int) -> int:
    return x * x


def test_map_jobs_keeps_the_order_and_reports_each() -> None:
    seen: list[int] = []
    jobs = [3, 1, 2]
    assert map_jobs(_square, jobs, workers=1, done=lambda j, r: seen.append(j)) == [9, 1, 4]
    assert seen == jobs
    assert 1 <= default_workers() <= 2


def test_pooled_runs_equal_the_serial_ones(tmp_path: Path) -> None:
    paper = load_scenario("paper-dual-2dof")
    jobs = [reproduce._job("coop", paper.replace(duration=0.25)),
            reproduce._job("apf", paper.replace(controller={"kind": "apf"}, duration=0.4),
                           stop_on_collision=False),
            reproduce._Job(label="literal", scenario=paper.replace(duration=0.2),
                           phidot_form="paper", write=False)]
    serial_task = reproduce._Task(tmp_path / "serial", True)
    pooled_task = reproduce._Task(tmp_path / "pooled", True)
    serial = map_jobs(serial_task, jobs, workers=1)
    done: list[str] = []
    pooled = map_jobs(pooled_task, jobs, workers=2, cost=lambda j: j.cost,
                      done=lambda j, r: done.append(j.label))
    assert sorted(done) == sorted(j.label for j in jobs)
    for job, (res_s, m_s), (res_p, m_p) in zip(jobs, serial, pooled, strict=True):
        assert res_s is not None and res_p is not None
        for field in ("t", "q", "qd", "u", "u_a", "phi", "W", "V"):
            assert np.array_equal(getattr(res_s, field), getattr(res_p, field)), field
        assert res_s.status == res_p.status
        keys = set(m_s) - TIMING_KEYS
        assert keys == set(m_p) - TIMING_KEYS
        assert json.dumps({k: m_s[k] for k in sorted(keys)}) == \
            json.dumps({k: m_p[k] for k in sorted(keys)}), job.label
        written = (tmp_path / "pooled" / "runs" / job.label / "trajectory.csv")
        assert written.is_file() == job.write
        if job.write:
            assert written.read_bytes() == (tmp_path / "serial" / "runs" / job.label
                                             / "trajectory.csv").read_bytes()


def _without_timings(report: str) -> list[str]:
    """The report's lines with its wall times masked: the ``step [us]`` and ``wall [s]``
    columns of the tables, and the numbers in microseconds and times of claim 5."""
    out: list[str] = []
    masked: set[int] = set()
    for line in report.splitlines():
        if line.startswith("|"):
            cells = re.split(r"(?<!\\)\|", line)
            if any(c.strip() in ("step [us]", "wall [s]") for c in cells):
                masked = {i for i, c in enumerate(cells) if c.strip() in ("step [us]",
                                                                         "wall [s]")}
            cells = ["T" if i in masked else c for i, c in enumerate(cells)]
            line = "|".join(cells)
        else:
            masked = set()
        out.append(_mask(line))
    return out


def _mask(text: str) -> str:
    """A text with its timed numbers (microseconds, their ratios) replaced."""
    text = re.sub(r"[\d.e+-]+ us\b", "T us", text)
    return re.sub(r"[\d.]+ times the cooperative law's", "N times", text)


@pytest.mark.slow
def test_pooled_quick_reproduction_gives_the_serial_report(tmp_path: Path) -> None:
    from coavoid.cli import main

    for name, workers in (("serial", "1"), ("pooled", "2")):
        assert main(["reproduce", "paper", "--out", str(tmp_path / name), "--quick",
                     "--quiet", "--no-trajectories", "--workers", workers]) == 0
    s = json.loads((tmp_path / "serial" / "summary.json").read_text())
    p = json.loads((tmp_path / "pooled" / "summary.json").read_text())

    def strip(x: object) -> object:
        if isinstance(x, dict):
            return {k: strip(v) for k, v in x.items()
                    if k not in TIMING_KEYS and k != "timing"}
        if isinstance(x, list):
            return [strip(v) for v in x]
        return _mask(x) if isinstance(x, str) else x

    assert strip(s) == strip(p)
    rs = _without_timings((tmp_path / "serial" / "report.md").read_text())
    rp = _without_timings((tmp_path / "pooled" / "report.md").read_text())
    assert rs == rp


class _Mark:
    """A warm-up function that leaves a file named by its worker's process id."""

    def __init__(self, folder: Path, name: str) -> None:
        self.folder, self.name = folder, name

    def __call__(self) -> None:
        import os

        (self.folder / f"{self.name}-{os.getpid()}").write_text("")


def _pid_and_marks(folder: Path) -> tuple[int, int]:
    import os

    return os.getpid(), len(list(folder.iterdir()))


def test_warm_runs_once_per_worker_before_any_job(tmp_path: Path) -> None:
    warm = [_Mark(tmp_path, "a"), _Mark(tmp_path, "b")]
    out = map_jobs(_pid_and_marks, [tmp_path] * 4, workers=2, warm=warm)
    marks = sorted(p.name for p in tmp_path.iterdir())
    assert [m.split("-")[0] for m in marks] == ["a", "b"]  # each share once
    warmed = {int(m.split("-")[1]) for m in marks}
    assert len(warmed) == 2  # one share a worker
    # every job ran on a warmed worker (one worker may take all four tiny jobs: the pool
    # promises no spread)
    assert {pid for pid, _ in out} <= warmed
    assert all(seen == 2 for _, seen in out)  # every job after both shares
