"""Shared fixtures: scenario files written to a temporary folder, and a CLI runner."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from coavoid.scenarios import builtin_scenarios

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture
def paper_text() -> str:
    return builtin_scenarios()["paper-dual-2dof"].read_text()


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    """Run ``python -m coavoid.cli ARGS`` in a subprocess (as a user would)."""
    return subprocess.run([sys.executable, "-m", "coavoid.cli", *args], capture_output=True,
                          text=True, cwd=cwd, timeout=600)
