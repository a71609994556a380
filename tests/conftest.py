"""Shared fixtures: scenario files written to a temporary folder, and a CLI runner; the
hypothesis profiles.

Hypothesis runs under the ``ci`` profile unless ``HYPOTHESIS_PROFILE`` (or
``--hypothesis-profile``) names another: a fixed seed (``HYPOTHESIS_SEED``, so two runs
try the same examples), no deadline (a shared machine's pauses are not failures), the
reproduction blob printed with a failure (``@reproduce_failure``), and a database under
``.hypothesis/examples`` at the repository root that keeps every failing example, replayed
first by the next run.  ``HYPOTHESIS_PROFILE=dev`` explores with a fresh seed each run,
with the same database.  ``--hypothesis-seed N`` picks another seed.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import settings
from hypothesis.database import DirectoryBasedExampleDatabase

from coavoid.scenarios import builtin_scenarios

ROOT = Path(__file__).resolve().parents[1]

HYPOTHESIS_DB = DirectoryBasedExampleDatabase(str(ROOT / ".hypothesis" / "examples"))
HYPOTHESIS_SEED = int(os.environ.get("HYPOTHESIS_SEED", "13"))
# Both profiles start from hypothesis's own "default" profile, not from whatever is loaded:
# where hypothesis sees a CI server (the CI environment variable) it loads its built-in "ci"
# profile, whose derandomize=True would otherwise be inherited and would ignore the seed.
_DEFAULT = settings.get_profile("default")
settings.register_profile("ci", parent=_DEFAULT, derandomize=False, deadline=None,
                          print_blob=True, database=HYPOTHESIS_DB)
settings.register_profile("dev", parent=_DEFAULT, derandomize=False, deadline=None,
                          print_blob=True, database=HYPOTHESIS_DB)
settings.load_profile(os.environ.get("HYPOTHESIS_PROFILE", "ci"))


@pytest.hookimpl(tryfirst=True)
def pytest_configure(config: pytest.Config) -> None:
    """Under the ``ci`` profile, fix hypothesis's seed unless ``--hypothesis-seed`` is given
    (runs before hypothesis's own plugin reads the option)."""
    profile = config.getoption("hypothesis_profile", None) or settings.get_current_profile_name()
    if profile == "ci" and config.getoption("hypothesis_seed", None) is None:
        config.option.hypothesis_seed = str(HYPOTHESIS_SEED)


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
