"""Real-time factor of the simulators (issue 14, item 1): simulated seconds per wall second.

For each scenario, both engines of :func:`coavoid.sim.simulate.simulate` in one run:
``compiled`` (:mod:`coavoid.sim.engine`) and ``reference`` (the Python RK4 loop).  A run is
``Setup.simulate(engine=...)``, the log included (every sample of the RunLog fields), the
metrics not; compilation is excluded (one short warm-up run per engine first).  The
factor of one run is ``duration / wall``; median and p95 (of the per-run wall time, so
the p95 factor is the slow end) over ``--repeats`` runs.  The reference runs a shorter
window (``--reference-duration``; its cost per simulated second is flat) so that the
script stays within a couple of minutes.

Targets: two-pandas-crossing >= 20, three-arms-mixed >= 10, paper-dual-2dof >= 200 (the
compiled engine, logging included).  The machine is shared: the load average is recorded
at the start and the end, and the yardsticks of ``_timing.machine`` let runs be compared.

    python benchmarks/bench_realtime.py --out benchmarks/results/realtime.json
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import numpy as np

from _timing import machine, report
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build

TARGETS = {"paper-dual-2dof": 200.0, "two-pandas-crossing": 20.0, "three-arms-mixed": 10.0}


def _factor(setup: Any, engine: str, duration: float, repeats: int) -> dict[str, Any]:
    """Median and p95 real-time factor of ``repeats`` runs of ``duration`` seconds."""
    setup.simulate(engine=engine, duration=min(duration, 0.05))  # compile / load caches
    walls = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        res = setup.simulate(engine=engine, duration=duration)
        walls.append(time.perf_counter() - t0)
    assert res.simulator == engine
    w = np.asarray(walls)
    return {"duration_s": duration, "repeats": repeats, "status": res.status,
            "wall_s_median": float(np.median(w)), "wall_s_p95": float(np.percentile(w, 95)),
            "rtf_median": duration / float(np.median(w)),
            "rtf_p95_slow": duration / float(np.percentile(w, 95)),
            "us_per_step_median": float(np.median(w)) / round(duration / setup.scenario.dt)
            * 1e6}


def main() -> None:
    """Measure and write the JSON record."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, help="write the JSON record here")
    ap.add_argument("--repeats", type=int, default=3, help="runs per engine and scenario")
    ap.add_argument("--duration", type=float, default=None,
                    help="simulated seconds of a compiled run (default: the scenario's)")
    ap.add_argument("--reference-duration", type=float, default=0.5,
                    help="simulated seconds of a reference run (default 0.5)")
    ap.add_argument("--scenarios", nargs="+", default=list(TARGETS))
    args = ap.parse_args()
    results: dict[str, Any] = {"machine": machine(), "benchmark": "realtime factor",
                               "scenarios": {}}
    for name in args.scenarios:
        setup = build(load_scenario(name))
        duration = args.duration or setup.scenario.duration
        row = {"compiled": _factor(setup, "compiled", duration, args.repeats),
               "reference": _factor(setup, "reference", min(args.reference_duration,
                                                            duration), args.repeats)}
        row["speedup_median"] = row["compiled"]["rtf_median"] / row["reference"]["rtf_median"]
        row["target_rtf"] = TARGETS.get(name)
        row["target_met_median"] = name in TARGETS and \
            row["compiled"]["rtf_median"] >= TARGETS[name]
        results["scenarios"][name] = row
        print(f"{name}: compiled RTF {row['compiled']['rtf_median']:.3g} (p95 "
              f"{row['compiled']['rtf_p95_slow']:.3g}), reference "
              f"{row['reference']['rtf_median']:.3g}", flush=True)
    report(results, args.out)


if __name__ == "__main__":
    main()
