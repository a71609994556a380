"""Per-step cost of the MPC baseline against the closed-form law, on the paper example.

* the cooperative law: one evaluation at a state 5 ms before its closest approach;
* the MPC (T = 0.01 s, horizon 15): a cold solve at that state, and the warm-started
  solves of a whole closed-loop run, split into the moving phase (t < 1 s; the MPC
  reaches its goal at 0.72 s) and the rest (the arms at their goals);
* the ratio of the MPC's moving-phase median to the cooperative median, measured in the
  same run.

``--codegen`` picks how the MPC's program is evaluated (``auto``: the compiled per-arm
blocks when a C compiler is there; ``never``: the same blocks in CasADi's virtual
machine; ``inlined``: the earlier single-expression program); the backend used and the
times to build the controller are recorded: ``mpc_build_first_s``, the scenario's first
build in the process (the per-arm blocks derived; their C library compiled only if it is
not in the on-disk cache, that part is ``mpc_compile_s``) and ``mpc_build_cached_s``, the
controller built again with the blocks cached in the process.

Every call (law evaluation, MPC solve, closed-loop step) timed on its own: p50 (median),
p95, p99, max; JSON output with the commit, machine and yardsticks
(benchmarks/_timing.py).  The machine is shared and noisy: compare ratios measured in one
run, not absolute numbers across runs.

    python benchmarks/bench_mpc.py --out benchmarks/results/mpc.json
"""

from __future__ import annotations

import argparse
import dataclasses
import time
from pathlib import Path

import casadi
import numpy as np

from _timing import machine, report, stats, time_calls
from coavoid.control.mpc.controller import MpcController
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="write the JSON results here")
    ap.add_argument("--cold", type=int, default=20, help="cold MPC solves")
    ap.add_argument("--period", type=float, default=0.01, help="control_period (s)")
    ap.add_argument("--horizon", type=int, default=15, help="mpc_horizon")
    ap.add_argument("--codegen", choices=("auto", "never", "inlined"), default="auto",
                    help="how the MPC's program is evaluated (MpcController.codegen)")
    args = ap.parse_args()

    paper = load_scenario("paper-dual-2dof")
    coop = build(paper)
    res = coop.simulate()
    k = int(np.argmin(res.phi[:, 0]))
    q, qd = res.q[k - 5].copy(), res.qd[k - 5].copy()
    st = coop.cell.state(q, qd)
    z = coop.controller.initial_internal()
    results: dict[str, object] = {
        **machine(casadi=casadi.__version__),
        "state": {"t": float(res.t[k - 5]), "phi": float(st.phi[0]),
                  "phidot": float(st.phidot[0])},
        "control_period": args.period, "horizon": args.horizon,
    }
    results["cooperative_evaluation"] = time_calls(lambda: coop.controller(st, z), 20000,
                                                   warmup=200)

    scen = paper.replace(control_period=args.period,
                         controller={"kind": "mpc", "mpc_horizon": args.horizon})
    t0 = time.perf_counter()
    setup = build(scen)
    results["mpc_build_first_s"] = time.perf_counter() - t0
    ctrl = setup.controller
    assert isinstance(ctrl, MpcController)
    results["mpc_compile_s"] = ctrl.compile_s
    t0 = time.perf_counter()
    first_codegen = ctrl.codegen
    ctrl = dataclasses.replace(ctrl, codegen=args.codegen)
    # the same backend again is a cached build; another backend is a first build of it
    key = "cached" if args.codegen == first_codegen else f"first_{args.codegen}"
    results[f"mpc_build_{key}_s"] = time.perf_counter() - t0
    results["mpc_backend"] = ctrl.backend
    setup = dataclasses.replace(setup, controller=ctrl)
    cold = []
    for _ in range(args.cold + 2):
        ctrl.reset()
        t0 = time.perf_counter()
        sol = ctrl.solve(st)
        cold.append(time.perf_counter() - t0)
        assert sol.feasible
    results["mpc_cold_solve"] = {**stats(cold[2:]), "iterations": sol.iterations,
                                 "status": sol.status}
    t0 = time.perf_counter()
    run = setup.simulate()
    wall = time.perf_counter() - t0
    assert run.status == "ok"
    hist = ctrl.history
    t = np.arange(len(hist)) * args.period
    steps = run.step_times_us * 1e-6
    iters = np.array([h[1] for h in hist])
    for label, sel in (("mpc_run_moving", t < 1.0), ("mpc_run_rest", t >= 1.0),
                       ("mpc_run_all", t >= 0.0)):
        results[label] = {**stats(list(steps[sel])),
                          "iterations_median": float(np.median(iters[sel])),
                          "iterations_max": int(iters[sel].max()),
                          "warm_fraction": float(np.mean([h[3] for h, s in zip(hist, sel,
                                                                              strict=True)
                                                          if s]))}
    results["mpc_run_wall_s"] = wall
    coop_med = results["cooperative_evaluation"]["median_us"]  # type: ignore[index]
    results["ratio_mpc_moving_to_cooperative"] = (
        results["mpc_run_moving"]["median_us"] / coop_med)  # type: ignore[index]
    report(results, args.out)


if __name__ == "__main__":
    main()
