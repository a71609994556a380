"""The benchmarks' records: per-call tails, and what every results file must carry.

A per-call timing keeps the tail of single calls (p95, p99, max), not of batch means;
every committed results JSON records the commit, the CPU and the two yardsticks measured
in its own run (a DAQP solve of a tiny QP, a Pinocchio ABA of a Panda), so that figures
from machines of different speeds can be put on one scale; a "closest approach" state is
a true minimum, not the last sample of a window still closing in.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest

BENCH = Path(__file__).resolve().parents[1] / "benchmarks"
RESULTS = sorted((BENCH / "results").glob("*.json"))
PER_CALL = ("median_us", "p95_us", "p99_us", "max_us", "n")


@pytest.fixture(scope="module")
def timing() -> Any:
    sys.path.insert(0, str(BENCH))
    try:
        import _timing
    finally:
        sys.path.remove(str(BENCH))
    return _timing


def test_one_slow_call_shows_in_the_tail(timing: Any) -> None:
    # 980 calls of 1 us and 20 of 1 ms (2 %): means of batches of 50 would be 1-40 us;
    # single calls put p99 and max at 1 ms
    samples = np.r_[np.full(980, 1_000), np.full(20, 1_000_000)]
    s = timing.stats_ns(samples)
    assert s["median_us"] == pytest.approx(1.0)
    assert s["p95_us"] == pytest.approx(1.0)
    assert s["p99_us"] == pytest.approx(1000.0)
    assert s["max_us"] == pytest.approx(1000.0)
    assert s["n"] == 1000


def test_time_calls_times_each_call_on_its_own(timing: Any) -> None:
    calls = iter(range(10_000))

    def fn() -> None:
        if next(calls) == 150:  # one call of the timed ones sleeps 20 ms
            time.sleep(0.02)

    s = timing.time_calls(fn, 200, warmup=100)
    assert s["n"] == 200
    assert s["max_us"] >= 20_000.0
    assert s["median_us"] < 1_000.0


def test_closest_approach_refuses_a_window_still_closing_in(timing: Any) -> None:
    t = np.linspace(0.0, 1.0, 11)
    closing = SimpleNamespace(t=t, phi=np.linspace(1.0, 0.5, 11)[:, None])
    with pytest.raises(RuntimeError, match="no closest approach"):
        timing.closest_approach(closing)
    dip = SimpleNamespace(t=t, phi=(0.5 + (t - 0.4) ** 2)[:, None])
    assert timing.closest_approach(dip) == 4


def _per_call_records(obj: Any, path: str = "") -> list[tuple[str, dict[str, Any]]]:
    out: list[tuple[str, dict[str, Any]]] = []
    if isinstance(obj, dict):
        if "median_us" in obj:
            out.append((path, obj))
        for key, value in obj.items():
            out += _per_call_records(value, f"{path}/{key}")
    elif isinstance(obj, list):
        for i, value in enumerate(obj):
            out += _per_call_records(value, f"{path}[{i}]")
    return out


def test_there_are_results_files() -> None:
    assert len(RESULTS) >= 10


@pytest.mark.parametrize("path", RESULTS, ids=lambda p: p.name)
def test_every_results_file_records_its_machine(path: Path) -> None:
    data = json.loads(path.read_text())
    rec = data["machine"] if isinstance(data.get("machine"), dict) else data
    assert isinstance(rec.get("commit"), str) and len(rec["commit"]) >= 40, "commit"
    assert rec.get("cpu"), "cpu"
    sticks = rec.get("yardsticks", {})
    for name in ("daqp_tiny_qp", "pinocchio_aba_panda"):
        assert sticks.get(name, {}).get("median_ns", 0) > 0, f"yardstick {name}"
    for where, record in _per_call_records(data):
        missing = [key for key in PER_CALL if key not in record]
        assert not missing, f"{where}: per-call timing without {missing}"
        assert record["median_us"] <= record["p95_us"] <= record["p99_us"] <= record["max_us"]
