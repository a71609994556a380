"""Timing helpers shared by the benchmark scripts.

* :func:`time_calls` times every call on its own (``perf_counter_ns``) after a warm-up, so
  that the tail (p95, p99, max) is the tail of single calls, not of batch means;
* :func:`stats` / :func:`stats_ns` summarise such samples: p50 (``median_us``), p95, p99,
  max, min and their number;
* :func:`machine` records what a result depends on: the commit, the CPU (model and core
  count), the Python and numpy versions, the machine's load, the timer's own cost and two
  yardsticks measured in the same run (one DAQP solve of a tiny QP and one Pinocchio ABA
  of a Panda, both from Python), so that results of two runs can be put on one scale;
* :func:`report` prints the results as JSON and writes them.
"""

from __future__ import annotations

import importlib.metadata
import json
import os
import platform
import subprocess
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def cpu_name() -> str:
    """The CPU model (from /proc/cpuinfo on Linux), for the benchmark records."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def commit() -> str:
    """The checked-out commit (``git rev-parse HEAD``), ``+dirty`` when src/ or benchmarks/
    have uncommitted changes,
    ``"unknown"`` outside a git repository."""
    try:
        sha = subprocess.run(["git", "rev-parse", "HEAD"], cwd=ROOT, capture_output=True,
                             text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--untracked-files=no", "--",
                                "src", "benchmarks", ":(exclude)benchmarks/results"],
                               cwd=ROOT, capture_output=True, text=True, timeout=10,
                               check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    return sha + ("+dirty" if dirty else "") if sha else "unknown"


def stats_ns(samples_ns: Any) -> dict[str, float]:
    """p50 (``median_us``), p95, p99, max and min of per-call samples in nanoseconds,
    reported in microseconds."""
    us = np.asarray(samples_ns, dtype=float) * 1e-3
    p50, p95, p99 = np.percentile(us, [50, 95, 99])
    return {"median_us": float(p50), "p95_us": float(p95), "p99_us": float(p99),
            "max_us": float(us.max()), "min_us": float(us.min()), "n": int(us.size)}


def stats(samples_s: Any) -> dict[str, float]:
    """:func:`stats_ns` of per-call samples given in seconds."""
    return stats_ns(np.asarray(samples_s, dtype=float) * 1e9)


def time_ns(fn: Callable[[], object], n: int, *, warmup: int) -> np.ndarray:
    """``n`` per-call times of ``fn`` in nanoseconds, after ``warmup`` untimed calls."""
    for _ in range(warmup):
        fn()
    out = np.empty(n, dtype=np.int64)
    clock = time.perf_counter_ns
    for i in range(n):
        t0 = clock()
        fn()
        out[i] = clock() - t0
    return out


def time_calls(fn: Callable[[], object], n: int, *, warmup: int) -> dict[str, float]:
    """:func:`stats_ns` of ``n`` calls of ``fn``, each timed on its own, after ``warmup``
    untimed calls."""
    return stats_ns(time_ns(fn, n, warmup=warmup))


def timer_overhead_ns(n: int = 20000) -> dict[str, float]:
    """The cost of one timed empty call (two clock reads and a no-op), median and p95 [ns]:
    what every per-call sample includes."""
    s = time_ns(lambda: None, n, warmup=100)
    return {"median_ns": float(np.median(s)), "p95_ns": float(np.percentile(s, 95))}


def _dist_version(name: str) -> str:
    try:
        return importlib.metadata.version(name)
    except importlib.metadata.PackageNotFoundError:
        return "unknown"


def _ns(samples: np.ndarray) -> dict[str, float]:
    return {"median_ns": float(np.median(samples)), "p95_ns": float(np.percentile(samples, 95)),
            "n": int(samples.size)}


def yardsticks(n: int = 5000) -> dict[str, Any]:
    """Two fixed computations measured in this run, per call in ns (median, p95).

    * ``daqp_tiny_qp``: ``daqp.solve`` of min ½‖x‖² − 2·1ᵀx s.t. x₁ + x₂ ≤ 1 (2 variables,
      1 constraint, active at the solution x = (½, ½));
    * ``pinocchio_aba_panda``: ``pinocchio.aba`` of the Panda of example-robot-data (9
      joints, fingers included) at a fixed non-zero state.
    """
    import daqp
    import pinocchio as pin

    from coavoid.model.arms.robots import ROBOTS, robots_folder

    H = np.array([[2.0, 0.0], [0.0, 2.0]])
    f = np.array([-2.0, -2.0])
    A = np.array([[1.0, 1.0]])
    bu, bl = np.array([1.0]), np.array([-1e30])
    x, _, flag, _ = daqp.solve(H, f, A, bu, bl)
    assert flag == 1 and np.allclose(x, 0.5), (x, flag)
    qp = time_ns(lambda: daqp.solve(H, f, A, bu, bl), n, warmup=200)

    model = pin.buildModelFromUrdf(str(robots_folder() / ROBOTS["panda"].urdf))
    data = model.createData()
    q = np.linspace(-0.5, 0.5, model.nq)
    v = np.linspace(0.2, -0.2, model.nv)
    tau = np.linspace(1.0, -1.0, model.nv)
    aba = time_ns(lambda: pin.aba(model, data, q, v, tau), n, warmup=200)
    return {"daqp_tiny_qp": {**_ns(qp), "daqp": _dist_version("daqp")},
            "pinocchio_aba_panda": {**_ns(aba), "pinocchio": pin.__version__,
                                    "nv": int(model.nv)}}


def machine(**versions: str) -> dict[str, Any]:
    """The record every results file starts with: commit, CPU, versions, load, timer cost
    and the yardsticks (measured now, in this process)."""
    try:
        load = list(os.getloadavg())
    except OSError:
        load = []
    from coavoid import __version__

    return {"coavoid": __version__, "commit": commit(), "cpu": cpu_name(),
            "cpu_count": os.cpu_count() or 0, "machine": platform.machine(),
            "python": platform.python_version(), "numpy": np.__version__, **versions,
            "load_average_1_5_15min_at_start": load,
            "timer_overhead": timer_overhead_ns(), "yardsticks": yardsticks(),
            "timing": "per call: each call timed on its own with time.perf_counter_ns "
                      "after a warm-up; median_us is the p50"}


def closest_approach(res: Any) -> int:
    """The sample of a run's smallest distance (over all pairs), checked to be a true
    closest approach: the distance is larger again at the end of the run, so the sample is
    not the last one of a window that is still closing in."""
    phi = res.phi.min(axis=1)
    k = int(np.argmin(phi))
    if not (k < len(phi) - 1 and phi[-1] > phi[k] + 1e-4):
        raise RuntimeError(f"no closest approach in the window: the smallest distance "
                           f"{phi[k]:.6g} m is at t = {res.t[k]:.4g} s, the end is "
                           f"{phi[-1]:.6g} m at t = {res.t[-1]:.4g} s; lengthen the run")
    return k


def report(results: dict[str, Any], out: Path | None) -> None:
    """Print the results as JSON and, when ``out`` is given, write them there (with the
    load average at the end of the run added)."""
    try:
        results["load_average_1_5_15min_at_end"] = list(os.getloadavg())
    except OSError:
        pass
    text = json.dumps(results, indent=2)
    print(text)
    if out:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text + "\n")
