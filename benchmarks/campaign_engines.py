"""The two engines of a campaign run on the same generated scenarios: agreement and cost.

For the first ``--scenarios`` scenarios of the built-in ``swaps-10k`` campaign, every
closed-form kind (cooperative, distance-only, cooperative-noperturb, apf, none) runs
through ``coavoid.campaign.runner.run_one`` twice: ``engine="auto"`` (the compiled core)
and ``engine="reference"`` (the reference simulator).  Reported per group (mirror swaps,
whose symmetric saddle amplifies round-off, and the others): how many runs end with the
same status and outcome, the worst relative difference of each metric (absolute, in
seconds, for the convergence time), and the median and p95 wall time of one run (scenario
build included) on each engine, measured interleaved in one process.

    python benchmarks/campaign_engines.py --out benchmarks/results/campaign_engines.json
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from _timing import machine, report
from coavoid.campaign.generate import generate
from coavoid.campaign.runner import classify, run_one
from coavoid.campaign.spec import load_campaign

KINDS = ("cooperative", "distance-only", "cooperative-noperturb", "apf", "none")
METRICS = ("min_distance", "control_energy", "final_error", "final_drift", "max_torque",
           "avoidance_active_fraction", "convergence_time")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, default=40)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    spec = load_campaign("swaps-10k")
    groups: dict[str, dict[str, Any]] = {
        g: {"runs": 0, "same_status_and_outcome": 0, "worst_difference": {}}
        for g in ("mirror", "other")}
    wall: dict[str, list[float]] = {"compiled": [], "reference": []}
    run_one(generate(spec, 0).scenario, "cooperative")  # load the compiled core
    for i in range(args.scenarios):
        gen = generate(spec, i)
        group = groups["mirror" if gen.params["swap_kind"] == "mirror" else "other"]
        for kind in KINDS:
            t0 = time.perf_counter()
            a = run_one(gen.scenario, kind)
            t1 = time.perf_counter()
            b = run_one(gen.scenario, kind, engine="reference")
            t2 = time.perf_counter()
            assert a["engine"] == "compiled" and b["engine"] == "reference"
            wall["compiled"].append(t1 - t0)
            wall["reference"].append(t2 - t1)
            group["runs"] += 1
            group["same_status_and_outcome"] += (a["status"], classify(a)) == (
                b["status"], classify(b))
            worst = group["worst_difference"]
            for key in METRICS:
                x, y = a.get(key), b.get(key)
                if x is None or y is None:
                    continue
                d = abs(x - y) if key == "convergence_time" else \
                    abs(x - y) / max(abs(y), 1e-12)
                worst[key] = max(worst.get(key, 0.0), float(d))
    timing = {name: {"median_s": float(np.median(v)), "p95_s": float(np.percentile(v, 95)),
                     "n": len(v)} for name, v in wall.items()}
    timing["ratio_of_medians"] = timing["reference"]["median_s"] / timing["compiled"]["median_s"]
    report({"benchmark": "campaign_engines", **machine(),
            "scenarios": args.scenarios, "kinds": list(KINDS), "groups": groups,
            "wall_per_run": timing}, args.out)


if __name__ == "__main__":
    main()
