"""Throughput of two-Panda campaign runs: runs of 10 s per hour on a pool of 2 workers.

Until the seeded generator of 3-D tasks exists, the tasks are the built-in
``two-pandas-crossing`` with its start and goal configurations moved by a seeded uniform
offset (``--spread`` rad per joint, clipped to the joint limits), ``--duration`` seconds
each, under the cooperative law as the scenario sets it.  Every task goes through
``coavoid.campaign.runner.run_one`` (the one function that turns a campaign run into
numbers: the engine it picks, the metrics), on a process pool of ``--workers`` workers
(the campaign runner's own).  Reported: runs per hour of wall time (warm-up and compile
excluded: every worker first runs one short task), the wall time per run (median and p95,
as measured inside the workers), the engines used and the statuses.

    python benchmarks/bench_campaign3d.py --out benchmarks/results/campaign3d.json
"""

from __future__ import annotations

import argparse
import collections
import dataclasses
import functools
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numpy as np

from _timing import machine, report
from coavoid.campaign.runner import run_one
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build

BASE = "two-pandas-crossing"


@functools.cache
def _limits() -> list[tuple[Any, Any]]:
    """The joint limits of the base scenario's arms (built once per process)."""
    return [(getattr(arm, "lower", None), getattr(arm, "upper", None))
            for arm in build(load_scenario(BASE)).cell.arms]


def task(seed: int, spread: float, duration: float) -> Any:
    """The base scenario with its starts and goals moved by a seeded offset."""
    s = load_scenario(BASE)
    rng = np.random.default_rng(seed)
    arms = []
    for spec, (lo, hi) in zip(s.arms, _limits(), strict=True):
        moved = {}
        for key in ("q0", "q_goal"):
            q = np.asarray(getattr(spec, key), dtype=float)
            q = q + rng.uniform(-spread, spread, q.shape)
            if lo is not None and hi is not None:
                q = np.clip(q, lo, hi)
            moved[key] = tuple(float(v) for v in q)
        arms.append(dataclasses.replace(spec, **moved))
    return s.replace(arms=tuple(arms), duration=duration)


def _one(seed: int, spread: float, duration: float) -> dict[str, Any]:
    s = task(seed, spread, duration)
    t0 = time.perf_counter()
    m = run_one(s, s.controller.kind)
    return {"seed": seed, "wall_s": time.perf_counter() - t0, "status": m.get("status"),
            "engine": m.get("engine"), "converged": m.get("converged")}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=40)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--duration", type=float, default=10.0)
    ap.add_argument("--spread", type=float, default=0.15)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    with ProcessPoolExecutor(max_workers=args.workers) as pool:
        # warm-up: every worker loads the kernels on a short task
        list(pool.map(_one, range(10**6, 10**6 + args.workers), [args.spread] * args.workers,
                      [0.05] * args.workers))
        t0 = time.perf_counter()
        rows = list(pool.map(_one, range(args.runs), [args.spread] * args.runs,
                             [args.duration] * args.runs))
        wall = time.perf_counter() - t0
    per_run = np.array([r["wall_s"] for r in rows])
    report({"benchmark": "campaign3d", **machine(), "base": BASE, "runs": args.runs,
            "workers": args.workers, "duration_s": args.duration, "spread_rad": args.spread,
            "wall_s": wall, "runs_per_hour": args.runs / wall * 3600.0,
            "target_runs_per_hour": 3000,
            "wall_per_run_s": {"median": float(np.median(per_run)),
                               "p95": float(np.percentile(per_run, 95))},
            "engines": dict(collections.Counter(str(r["engine"]) for r in rows)),
            "statuses": dict(collections.Counter(str(r["status"]) for r in rows)),
            "converged": int(sum(bool(r["converged"]) for r in rows))}, args.out)


if __name__ == "__main__":
    main()
