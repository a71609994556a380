"""One campaign-style closed-loop MPC run per backend, interleaved in one process.

The scenario is ``generate(load_campaign("swaps-10k"), index).scenario`` (index 2: 3 arms,
3+3+2 joints; index 3: 2 arms) under ``campaign_variant(..., "mpc")``, cut to
``--duration`` seconds.  For every repetition, each backend of ``MpcController.codegen``
(``inlined``: the earlier single-expression program; ``never``: the per-arm blocks in
CasADi's virtual machine; ``auto``: the blocks compiled) builds its controller from the
same arguments and runs the same closed loop.  Recorded: the controller's build time
(``build_first_s`` in the first repetition, ``build_cached_s`` after it, when the blocks
are cached in the process), the run's wall time, the per-solve p50 (median), p95, p99 and
max, IPOPT iterations, and the largest
difference of the trajectories and torques from the first backend's (they solve the same
program, so only round-off).  The libraries of the compiled backend are built first if
they are not in the cache, and that compile time is recorded separately.

    python benchmarks/bench_mpc_backends.py --index 2 --duration 1 --reps 3
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import casadi
import numpy as np

from _timing import machine, report
from coavoid.campaign.generate import generate
from coavoid.campaign.runner import campaign_variant
from coavoid.campaign.spec import load_campaign
from coavoid.control.mpc.blocks import arm_blocks
from coavoid.control.mpc.controller import MpcController
from coavoid.scenarios.build import build


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--campaign", default="swaps-10k")
    ap.add_argument("--index", type=int, default=2, help="scenario index in the campaign")
    ap.add_argument("--duration", type=float, default=1.0, help="run length (s)")
    ap.add_argument("--reps", type=int, default=1, help="interleaved repetitions")
    ap.add_argument("--backends", default="inlined,never,auto",
                    help="comma-separated MpcController.codegen values; the first is the "
                         "reference")
    ap.add_argument("--out", type=Path, help="write the JSON results here")
    args = ap.parse_args()

    scenario = generate(load_campaign(args.campaign), args.index).scenario
    setup = build(campaign_variant(scenario.replace(duration=args.duration), "mpc"))
    base = setup.controller
    assert isinstance(base, MpcController)
    cell = base.cell
    compile_s = {}
    for n in sorted({arm.n_dof for arm in cell.arms}):
        blocks = arm_blocks(n, base.substeps)
        compile_s[f"{n}_links"] = {"backend": blocks.backend, "compile_s": blocks.compile_s}
    results: dict[str, object] = {
        **machine(casadi=casadi.__version__),
        "campaign": args.campaign, "index": args.index, "duration": args.duration,
        "joints": [arm.n_dof for arm in cell.arms], "pairs": cell.n_pairs,
        "compile": compile_s,
    }
    backends = args.backends.split(",")
    runs: dict[str, list[dict[str, object]]] = {b: [] for b in backends}
    reference = None
    for rep in range(args.reps):
        for codegen in backends:
            t0 = time.perf_counter()
            ctrl = dataclasses.replace(base, codegen=codegen)
            build_s = time.perf_counter() - t0
            t0 = time.perf_counter()
            res = dataclasses.replace(setup, controller=ctrl).simulate()
            wall = time.perf_counter() - t0
            ms = np.array([h[2] for h in ctrl.history])
            row: dict[str, object] = {
                "backend": ctrl.backend, "run_s": wall,
                "status": res.status, "solves": int(ms.size),
                "solve_median_ms": float(np.median(ms)),
                "solve_p95_ms": float(np.percentile(ms, 95)),
                "solve_p99_ms": float(np.percentile(ms, 99)), "solve_max_ms": float(ms.max()),
                "iterations": int(sum(h[1] for h in ctrl.history)),
            }
            # the setup's own backend (base.codegen) was built with the setup: cached
            cached = rep > 0 or codegen == base.codegen
            row["build_cached_s" if cached else "build_first_s"] = build_s
            if reference is None:
                reference = res
            else:
                row["max_abs_dq"] = float(np.max(np.abs(res.q - reference.q)))
                row["max_abs_du"] = float(np.max(np.abs(res.u - reference.u)))
            runs[codegen].append(row)
            print(f"{codegen:8s} {ctrl.backend:9s} build {build_s:6.2f} s  run {wall:7.2f} s  "
                  f"median {row['solve_median_ms']:7.2f} ms  iterations {row['iterations']}",
                  flush=True)
    results["runs"] = runs
    ref = backends[0]

    def med(b: str, key: str) -> float:
        return float(np.median([float(r[key]) for r in runs[b]]))  # type: ignore[arg-type]

    def med_build(b: str) -> float:
        return float(np.median([float(r.get("build_first_s", r.get("build_cached_s", 0.0)))
                                for r in runs[b]]))  # type: ignore[arg-type]

    results["speedup_vs_" + ref] = {
        b: {"run": med(ref, "run_s") / med(b, "run_s"),
            "run_with_build": (med(ref, "run_s") + med_build(ref))
            / (med(b, "run_s") + med_build(b)),
            "solve_median": med(ref, "solve_median_ms") / med(b, "solve_median_ms")}
        for b in backends[1:]}
    report(results, args.out)


if __name__ == "__main__":
    main()
