"""Every script in examples/ runs and produces what it claims."""

from __future__ import annotations

import runpy
from pathlib import Path

import pytest

EXAMPLES = sorted((Path(__file__).resolve().parents[1] / "examples").glob("*.py"))


def test_there_are_examples() -> None:
    assert len(EXAMPLES) >= 2


@pytest.mark.parametrize("path", EXAMPLES, ids=[p.stem for p in EXAMPLES])
def test_example_runs(path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    module = runpy.run_path(str(path))
    metrics = module["main"]()
    out = capsys.readouterr().out
    assert "status ok" in out
    assert metrics["status"] == "ok" and not metrics["collided"]
    assert metrics["converged"]
