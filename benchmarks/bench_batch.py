"""Throughput of the compiled simulation core (issue 6, item 3: >= 1000 paper-size runs
per minute on this 2-core machine) and its agreement with the reference simulator.

* paper-size runs: the paper example (two 2-link arms, cooperative, 8 s at 1 ms RK4), in
  runs per minute, median over repeats after a warm-up: ``run_compiled`` in one process,
  on a pool of 2 processes (``ProcessPoolExecutor``, workers warmed first) and on 2
  threads (``run_batch(workers=2)``: the core releases the GIL); the same with
  ``kernels="reference"``; random swaps (other trajectories, same size) in one process;
* the reference simulator (``simulate(engine="reference")`` + ``compute_metrics``, the
  per-run work of a campaign without the core) in one process, measured in the same run,
  and the ratios; the compiled simulation engine (``simulate(engine="compiled")`` +
  ``compute_metrics``: the whole log, then the metrics) likewise;
* agreement: the largest relative difference of each metric between the compiled core and
  the reference simulator over the paper example's four kinds, the mirror deadlock,
  Remark 1 and random swaps under ``cooperative`` and ``none``.

The machine is shared and noisy: the load average is recorded before and after, and the
ratios measured in one run are the figures to compare.

    python benchmarks/bench_batch.py --out benchmarks/results/batch.json
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any

import numba
import numpy as np

from _timing import machine, report
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build
from coavoid.scenarios.random import random_planar_swap
from coavoid.sim.batch import run_batch, run_compiled
from coavoid.sim.metrics import compute_metrics

_SETUP: Any = None


def _load() -> list[float]:
    try:
        return [round(v, 2) for v in os.getloadavg()]
    except OSError:
        return []


def _warm_worker() -> None:
    """Pool initializer: build the paper setup and load the compiled core once."""
    global _SETUP
    _SETUP = build(load_scenario("paper-dual-2dof"))
    run_compiled(_SETUP, duration=0.01)


def _pool_run(_: int) -> dict[str, Any]:
    return run_compiled(_SETUP)


def _rate(n_runs: int, wall: float) -> float:
    return 60.0 * n_runs / wall


def _summary(rates: list[float]) -> dict[str, Any]:
    return {"runs_per_min_median": float(np.median(rates)), "runs_per_min_min": float(min(rates)),
            "runs_per_min_max": float(max(rates)), "repeats": [round(r, 1) for r in rates]}


def _single(setup: Any, n: int, repeats: int, kernels: str = "fast") -> dict[str, Any]:
    """Runs per minute of wall time, and per minute of this process's CPU time (what one
    free core would give: other jobs on the machine take wall time, not CPU time)."""
    run_compiled(setup, kernels=kernels)  # warm-up (compiles or loads the cache)
    rates = []
    cpu_rates = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        c0 = time.process_time()
        for _ in range(n):
            m = run_compiled(setup, kernels=kernels)
            assert m["status"] == "ok"
        cpu_rates.append(_rate(n, time.process_time() - c0))
        rates.append(_rate(n, time.perf_counter() - t0))
    return {**_summary(rates), "runs_per_cpu_min_median": float(np.median(cpu_rates)),
            "runs_per_repeat": n}


def _agreement(n_random: int) -> dict[str, Any]:
    paper = load_scenario("paper-dual-2dof")

    def kind(sc: Any, k: str) -> Any:
        return dataclasses.replace(sc, controller=dataclasses.replace(sc.controller, kind=k))

    cases = {f"paper-{k}": kind(paper, k) for k in ("cooperative", "none", "distance-only",
                                                      "apf")}
    cases["mirror-deadlock"] = load_scenario("mirror-deadlock")
    cases["remark1-goals-inside"] = load_scenario("remark1-goals-inside")
    for seed in range(n_random):
        cases[f"random-{seed}"] = random_planar_swap(seed)
        cases[f"random-{seed}-none"] = kind(random_planar_swap(seed), "none")
    exact = ("status", "message", "collided", "converged", "convergence_time",
             "t_min_distance", "t_end", "avoidance_active_fraction",
             "perturbation_active_fraction", "n_rhs_evaluations")
    # V-type keys are compared relative to V(0): at convergence V and its rises are
    # rounding noise around 0 (1e-24), where a relative difference means nothing
    v_keys = ("lyapunov_final", "lyapunov_max_increase",
              "lyapunov_max_increase_between_switches", "vdot_max")
    worst: dict[str, float] = {}
    worst_abs: dict[str, float] = {}
    mismatches: list[str] = []
    statuses: dict[str, str] = {}
    for name, sc in cases.items():
        setup = build(sc)
        ref = compute_metrics(setup.simulate(engine="reference"))
        got = run_compiled(setup)
        statuses[name] = ref["status"]
        mismatches += [f"{name}:{k}" for k in exact if got[k] != ref[k]]
        for key, a in ref.items():
            b = got[key]
            pairs = zip(a.values(), b.values(), strict=True) if isinstance(a, dict) \
                else [(a, b)]
            for x, y in pairs:
                if isinstance(x, bool | str) or not isinstance(x, float) or key in (
                        "wall_time_s", "step_time_us", "step_time_p95_us"):
                    continue
                if y is None:
                    mismatches.append(f"{name}:{key}")
                    continue
                scale = abs(ref["lyapunov_initial"]) if key in v_keys else abs(x)
                rel = abs(x - y) / scale if x != y else 0.0
                worst[key] = max(worst.get(key, 0.0), rel)
                worst_abs[key] = max(worst_abs.get(key, 0.0), abs(x - y))
    return {"cases": statuses, "exact_keys_identical": not mismatches,
            "mismatches": mismatches,
            "worst_relative_difference": dict(sorted(worst.items())),
            "relative_to_V0": list(v_keys),
            "worst_absolute_difference": dict(sorted(worst_abs.items()))}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="write the JSON results here")
    ap.add_argument("--runs", type=int, default=40, help="runs per repeat (one process)")
    ap.add_argument("--repeats", type=int, default=5, help="repeats of each measurement")
    ap.add_argument("--reference-runs", type=int, default=3,
                    help="reference simulator runs per repeat")
    ap.add_argument("--random", type=int, default=10,
                    help="random swaps in the agreement study (0: skip the study)")
    args = ap.parse_args()

    results: dict[str, Any] = {
        **machine(numba=numba.__version__), "load_average_before": _load(),
        "run": {"scenario": "paper-dual-2dof", "controller": "cooperative", "duration_s": 8.0,
                "dt_s": 1e-3, "steps": 8000},
    }
    setup = build(load_scenario("paper-dual-2dof"))
    import coavoid.sim.batch as batch_module

    cached = any(Path(batch_module.__file__).parent.glob("__pycache__/batch*.nbi"))
    t0 = time.perf_counter()
    run_compiled(setup, duration=0.01)
    # with numba's on-disk cache present this is a cached load, not a cold compile
    results["first_call_cached_s" if cached else "first_call_cold_compile_s"] = (
        time.perf_counter() - t0)
    single = _single(setup, args.runs, args.repeats)
    results["compiled_one_process"] = single

    with ProcessPoolExecutor(max_workers=2, initializer=_warm_worker) as pool:
        list(pool.map(_pool_run, range(4)))  # every worker warm
        rates = []
        n_pool = 2 * args.runs
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            out = list(pool.map(_pool_run, range(n_pool)))
            rates.append(_rate(n_pool, time.perf_counter() - t0))
            assert all(m["status"] == "ok" for m in out)
    results["compiled_two_processes"] = {**_summary(rates), "runs_per_repeat": n_pool}

    run_batch([setup, setup])
    rates = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        out = run_batch([setup] * (2 * args.runs), workers=2)
        rates.append(_rate(len(out), time.perf_counter() - t0))
    results["compiled_two_threads"] = {**_summary(rates), "runs_per_repeat": 2 * args.runs}

    results["compiled_reference_kernels_one_process"] = _single(
        setup, max(2, args.runs // 8), args.repeats, kernels="reference")

    swaps = [build(random_planar_swap(seed)) for seed in range(args.runs)]
    run_batch(swaps[:1])
    rates = []
    for _ in range(args.repeats):
        t0 = time.perf_counter()
        out = run_batch(swaps)
        rates.append(_rate(len(out), time.perf_counter() - t0))
    results["compiled_random_swaps_one_process"] = {
        **_summary(rates), "runs_per_repeat": len(swaps),
        "statuses": sorted({m["status"] for m in out})}

    def whole_runs(engine: str, runs: int) -> dict[str, Any]:
        """``simulate`` (the whole log) + ``compute_metrics`` of ``runs`` runs per repeat."""
        setup.simulate(duration=0.01, engine=engine)
        rates = []
        cpu_rates = []
        for _ in range(args.repeats):
            t0 = time.perf_counter()
            c0 = time.process_time()
            for _ in range(runs):
                m = compute_metrics(setup.simulate(engine=engine))
                assert m["status"] == "ok"
            cpu_rates.append(_rate(runs, time.process_time() - c0))
            rates.append(_rate(runs, time.perf_counter() - t0))
        return {**_summary(rates), "runs_per_cpu_min_median": float(np.median(cpu_rates)),
                "runs_per_repeat": runs}

    # the compiled simulation engine (coavoid.sim.engine): the whole log and the metrics
    results["engine_one_process"] = whole_runs("compiled", args.runs)
    reference = whole_runs("reference", args.reference_runs)
    results["reference_simulator_one_process"] = reference
    ref_rate = reference["runs_per_min_median"]
    results["ratios_to_reference_one_process"] = {
        key: results[key]["runs_per_min_median"] / ref_rate
        for key in ("compiled_one_process", "compiled_two_processes", "compiled_two_threads",
                    "compiled_reference_kernels_one_process",
                    "compiled_random_swaps_one_process", "engine_one_process")}
    results["cpu_time_ratio_to_reference"] = \
        single["runs_per_cpu_min_median"] / reference["runs_per_cpu_min_median"]
    results["time_per_step_us_one_process"] = 60e6 / single["runs_per_min_median"] / 8000
    results["cpu_time_per_step_us_one_process"] = \
        60e6 / single["runs_per_cpu_min_median"] / 8000
    results["target_runs_per_min"] = 1000
    results["target_met_two_processes"] = \
        results["compiled_two_processes"]["runs_per_min_median"] >= 1000
    results["target_met_one_process"] = single["runs_per_min_median"] >= 1000
    if args.random:
        results["agreement"] = _agreement(args.random)
    results["load_average_after"] = _load()
    report(results, args.out)


if __name__ == "__main__":
    main()
