"""The test suite's own configuration (issue 13 item 14): hypothesis runs reproducibly and
keeps its failures, and a hanging test fails under its own name."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.database import DirectoryBasedExampleDatabase

from hypothesis_profiles import HYPOTHESIS_SEED, ROOT

SEEN: list[list[int]] = []


def test_hypothesis_profile_is_reproducible_and_keeps_failures(request: pytest.FixtureRequest
                                                                ) -> None:
    if os.environ.get("HYPOTHESIS_PROFILE", "ci") != "ci":
        pytest.skip("another hypothesis profile was chosen")
    s = settings()
    assert settings.get_current_profile_name() == "ci"
    assert s.deadline is None and s.print_blob and not s.derandomize
    assert isinstance(s.database, DirectoryBasedExampleDatabase)
    assert Path(s.database.path) == ROOT / ".hypothesis" / "examples"
    if "--hypothesis-seed" not in " ".join(request.config.invocation_params.args):
        assert request.config.getoption("hypothesis_seed") == str(HYPOTHESIS_SEED)


def test_the_seed_fixes_the_examples(tmp_path: Path) -> None:
    """Two runs of the same property under the ci profile draw the same examples; under the
    dev profile (a fresh seed) a third draws others."""
    script = tmp_path / "test_draws.py"
    script.write_text(
        "from hypothesis import given, settings, strategies as st\n"
        "@settings(database=None, max_examples=20)\n"
        "@given(st.integers())\n"
        "def test_draw(n):\n"
        "    print('DRAW', n)\n")
    env = {**os.environ, "PYTHONPATH": str(ROOT / "tests")}
    outs = []
    for profile in ("ci", "ci", "dev"):
        env["HYPOTHESIS_PROFILE"] = profile
        proc = subprocess.run(
            [sys.executable, "-m", "pytest", "-q", "-s", "-p", "no:cacheprovider",
             "-p", "hypothesis_profiles", "--rootdir", str(tmp_path), str(script)],
            capture_output=True, text=True, cwd=tmp_path, env=env, timeout=300)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        outs.append([line for line in proc.stdout.splitlines() if line.startswith("DRAW")])
    assert len(outs[0]) == 20 and outs[0] == outs[1] != outs[2]


def test_timeout_is_configured() -> None:
    import tomllib

    opts = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["pytest"][
        "ini_options"]
    assert opts["timeout"] >= 60 and opts["timeout_method"] == "signal"
    dev = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"][
        "optional-dependencies"]["dev"]
    assert any(d.startswith("pytest-timeout") for d in dev)  # make test installs it


def test_a_hanging_test_fails_under_its_name(tmp_path: Path) -> None:
    script = tmp_path / "test_hang.py"
    script.write_text("import time\n\ndef test_hangs_forever():\n    time.sleep(60)\n\n"
                      "def test_after_it():\n    pass\n")
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "-c",
         str(ROOT / "pyproject.toml"), "--rootdir", str(tmp_path), "-o", "timeout=2",
         str(script)], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    assert "FAILED" in proc.stdout and "test_hang.py::test_hangs_forever" in proc.stdout
    assert "Timeout (>2.0s) from pytest-timeout" in proc.stdout
    assert "1 failed, 1 passed" in proc.stdout  # the run went on


@given(st.integers(min_value=0, max_value=10))
def test_a_property_runs_under_the_profile(n: int) -> None:
    assert 0 <= n <= 10
