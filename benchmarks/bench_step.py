"""Step-time and run-time benchmarks of the paper example (issue 2 targets).

* one cooperative controller evaluation, State given (target: median <= 20 us);
* the State computation and one full closed-loop right-hand side, for context;
* the other controller kinds, as ratios to cooperative measured in the same run;
* the whole paper run, 8 s at 1 ms RK4, logging every step (target: < 1 s).

Every call timed on its own after warm-up (p50, p95, p99, max of single calls); JSON
output with the commit, the machine and its yardsticks recorded (benchmarks/_timing.py).
The machine is shared and noisy: compare ratios measured in one run, not absolute numbers
across runs.

    python benchmarks/bench_step.py --out benchmarks/results/step.json
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import numba
import numpy as np

from _timing import machine, report, time_calls
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build
from coavoid.sim.simulate import _Plant


def _time_calls(fn, n: int) -> dict[str, float]:  # noqa: ANN001
    return time_calls(fn, n, warmup=200)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="write the JSON results here")
    ap.add_argument("--calls", type=int, default=20000, help="controller calls per kind")
    ap.add_argument("--runs", type=int, default=7, help="whole paper runs")
    args = ap.parse_args()

    paper = load_scenario("paper-dual-2dof")
    setup = build(paper)
    res = setup.simulate()  # warm-up and a representative state near closest approach
    k = int(np.argmin(res.phi[:, 0]))
    q, qd = res.q[k - 5].copy(), res.qd[k - 5].copy()
    cell = setup.cell
    st = cell.state(q, qd)
    results: dict[str, object] = {
        **machine(numba=numba.__version__),
        "state": {"t": float(res.t[k - 5]), "phi": float(st.phi[0]),
                  "phidot": float(st.phidot[0])},
    }
    kinds: dict[str, dict[str, float]] = {}
    for kind in ("cooperative", "distance-only", "apf", "none"):
        s = dataclasses.replace(paper, controller=dataclasses.replace(paper.controller,
                                                                      kind=kind))
        ctrl = build(s).controller
        z = ctrl.initial_internal()
        kinds[kind] = _time_calls(lambda ctrl=ctrl, z=z: ctrl(st, z), args.calls)
    results["controller_evaluation"] = kinds
    results["ratio_to_cooperative"] = {k: v["median_us"] / kinds["cooperative"]["median_us"]
                                       for k, v in kinds.items()}
    results["state_computation"] = _time_calls(lambda: cell.state(q, qd), args.calls)
    plant = _Plant(cell, setup.controller)
    x = np.concatenate((q, qd, setup.controller.initial_internal(qd)))
    results["closed_loop_rhs_full"] = _time_calls(lambda: plant.evaluate(x), args.calls // 2)
    results["closed_loop_rhs_fused"] = _time_calls(lambda: plant.derivative(x), args.calls // 2)
    walls = []
    for _ in range(args.runs):
        t0 = time.perf_counter()
        r = setup.simulate()
        walls.append(time.perf_counter() - t0)
        assert r.status == "ok"
    results["paper_run_rk4_1ms"] = {"median_s": float(np.median(walls)),
                                    "p95_s": float(np.percentile(walls, 95)),
                                    "min_s": float(np.min(walls)), "n": len(walls),
                                    "steps": int(round(paper.duration / paper.dt))}
    results["targets"] = {
        "controller_evaluation_median_us<=20": kinds["cooperative"]["median_us"] <= 20.0,
        "paper_run_median_s<1": float(np.median(walls)) < 1.0,
    }
    report(results, args.out)


if __name__ == "__main__":
    main()
