"""Shared fixtures: scenario files written to a temporary folder, and a CLI runner.

The hypothesis profiles live in :mod:`hypothesis_profiles` (loaded here as a plugin).
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from coavoid.scenarios import builtin_scenarios

pytest_plugins = ["hypothesis_profiles"]

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def paper_text() -> str:
    return builtin_scenarios()["paper-dual-2dof"].read_text()


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Run ``python -m coavoid.cli ARGS`` in a subprocess (as a user would)."""
    return subprocess.run([sys.executable, "-m", "coavoid.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=600)


def run_refused(args: list[str], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> str:
    """``coavoid run ARGS`` in-process must refuse: exit 2, one ``coavoid: error:`` line on
    stderr, no traceback, no metrics written.  Returns the message."""
    from coavoid.cli import main

    code = main(["run", *args, "--out", str(tmp_path / "out"), "--no-figures"])
    err = capsys.readouterr().err
    assert code == 2, err
    assert err.count("\n") == 1 and err.startswith("coavoid: error:"), err
    assert "Traceback" not in err
    assert not (tmp_path / "out" / "metrics.json").exists()
    return err


def central_fd(f, x: np.ndarray, h: float = 1e-6) -> np.ndarray:  # noqa: ANN001
    """Central finite differences of ``f`` at ``x``; the last axis of the result is the
    coordinate index (a scalar ``f`` gives the gradient vector)."""
    cols = []
    for k in range(x.shape[0]):
        e = np.zeros_like(x)
        e[k] = h
        cols.append((np.asarray(f(x + e)) - np.asarray(f(x - e))) / (2 * h))
    return np.stack(cols, axis=-1)


def random_rotation(rng: np.random.Generator) -> np.ndarray:
    """A random rotation matrix (QR of a Gaussian matrix, signs fixed, det +1)."""
    Q, Rr = np.linalg.qr(rng.normal(size=(3, 3)))
    Q = Q * np.sign(np.diag(Rr))
    if np.linalg.det(Q) < 0:
        Q[:, 0] = -Q[:, 0]
    return Q
