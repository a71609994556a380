"""The ``timeout`` status (issue 13 item 13): a run that exceeds its wall-time limit ends
early, says so in its status and message, and its metrics and files say the same."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest

from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build
from coavoid.sim.metrics import compute_metrics
from conftest import run_cli

LIMIT = 1e-3  # s of wall time: far less than the paper run needs (about 1 s)


@pytest.fixture(scope="module")
def paper_setup():  # noqa: ANN201
    return build(load_scenario("paper-dual-2dof"))


@pytest.mark.parametrize("integrator", ["rk4", "adaptive"])
def test_a_tiny_wall_time_limit_ends_the_run_as_timeout(paper_setup, integrator: str
                                                        ) -> None:  # noqa: ANN001
    res = paper_setup.simulate(integrator=integrator, wall_time_limit=LIMIT)
    assert res.status == "timeout"
    m = re.fullmatch(r"wall-time limit of ([\d.e+-]+) s reached at t = ([\d.]+) s",
                     res.message)
    assert m, res.message
    assert float(m[1]) == LIMIT
    # it ended where it says, early, and the log stops there
    assert float(m[2]) < paper_setup.scenario.duration
    assert res.t[-1] == pytest.approx(float(m[2]), abs=1e-3)
    assert res.t[-1] < 0.5 * paper_setup.scenario.duration
    assert np.all(np.isfinite(res.q))
    metrics = compute_metrics(res)
    assert metrics["status"] == "timeout" and not metrics["converged"]


def test_the_cli_reports_the_timeout(tmp_path: Path) -> None:
    out = tmp_path / "out"
    proc = run_cli("run", "paper-dual-2dof", "--set", f"wall_time_limit={LIMIT}", "--out",
                   str(out), "--no-figures")
    assert proc.returncode == 0, proc.stderr  # the run finished; its status is the verdict
    assert "status timeout (wall-time limit of 0.001 s reached" in proc.stdout
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "timeout" and not metrics["converged"]
    assert "wall-time limit" in metrics["message"]


def test_an_adaptive_run_timed_out_before_its_first_segment_is_reported(tmp_path: Path
                                                                         ) -> None:
    """Regression: the event-located integrator stopped before logging t = 0; the empty
    log made ``coavoid run`` fail with an internal error (exit 1)."""
    out = tmp_path / "out"
    proc = run_cli("run", "paper-dual-2dof", "--set", 'integrator="adaptive"', "--set",
                   "wall_time_limit=1e-9", "--out", str(out), "--no-figures")
    assert proc.returncode == 0, proc.stderr
    assert "status timeout" in proc.stdout and "internal error" not in proc.stderr
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["status"] == "timeout" and metrics["t_end"] == 0.0
    assert metrics["final_error"] > 0
