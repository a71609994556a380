"""Timing helpers shared by the benchmark scripts: median and p95 after a warm-up."""

from __future__ import annotations

import json
import platform
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np


def cpu_name() -> str:
    """The CPU model (from /proc/cpuinfo on Linux), for the benchmark records."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def stats(samples_s: list[float]) -> dict[str, float]:
    """Median, p95 and minimum of samples given in seconds, reported in microseconds."""
    us = np.asarray(samples_s) * 1e6
    return {"median_us": float(np.median(us)), "p95_us": float(np.percentile(us, 95)),
            "min_us": float(us.min()), "n": int(us.size)}


def time_calls(fn: Callable[[], object], n: int, *, batch: int, warmup: int
               ) -> dict[str, float]:
    """Time ``n`` calls of ``fn`` in batches of ``batch`` (one sample per batch, the mean
    call time in it) after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    samples = []
    for _ in range(max(1, n // batch)):
        t0 = time.perf_counter()
        for _ in range(batch):
            fn()
        samples.append((time.perf_counter() - t0) / batch)
    return stats(samples)


def report(results: dict[str, Any], out: Path | None) -> None:
    """Print the results as JSON and, when ``out`` is given, write them there."""
    text = json.dumps(results, indent=2)
    print(text)
    if out:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")
