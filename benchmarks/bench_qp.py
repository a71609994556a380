"""Cost of one CBF-QP filter step against one step of the closed-form law (issue 14 target:
the closed form at least 10x cheaper, law against filter, on the paper example and on two
Pandas).

Both ratios are measured in one run, median and p95 per call: ``law_against_filter`` (the
closed-form controller's call against the DAQP filter's call, given the same precomputed
State) and ``whole_step`` (State + law against State + filter).  The filter runs at its
best: exact curvature terms, the problem assembled by one compiled call into DAQP's arrays,
DAQP's C entry called directly (coavoid.control.cbf_qp.direct).  The breakdown times the
parts alone: the State; the law's compiled kernel (``control_law_packed``) and the rest of
its call (checks, output arrays, ``ControlOutput``); the filter's compiled assembly and
DAQP's direct solve.

Two engaged states, both taken from the filter's own trajectory (so that its rows are
active and the QP is really solved there):

* the paper example (paper-dual-2dof), the active sample nearest to the closest approach
  (about 0.1 s);
* two Pandas with capsules (two-pandas-crossing), the first active sample after 1 s of a
  filter run with a 1 mm barrier margin (without a margin the filter rides the barrier and
  the run ends in a rounding-level collision at 0.53 s, see docs/baselines.md).

Per solver (daqp, proxqp, osqp) and per state: the solve alone on the fixed problem
(warm-started solvers then restart from the identical problem's solution: their best
case), the solve over the ``--window`` active samples of the trajectory nearest to that
state, in time order and back (warm starts from the neighbouring 1 ms sample, as in a
run; the rows change between samples), the whole filter step
with the State given and with the State computed.  The closed-form controller of the same
scenario is timed on the same states in the same run, interleaved with the filter in
rounds, and the ratios are reported.
Every call timed on its own after warm-up: p50 (median), p95, p99 and max in
microseconds; JSON output with the commit, machine and yardsticks (benchmarks/_timing.py).
The machine is shared and noisy: compare the ratios, measured in one run, rather than
absolute numbers across runs.

    python benchmarks/bench_qp.py --out benchmarks/results/qp.json
"""

from __future__ import annotations

import argparse
import importlib.metadata
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numba
import numpy as np
import osqp
import proxsuite

from _timing import machine, report, stats_ns, time_ns
from coavoid.control.cbf_qp.controller import QP_SOLVERS, CbfQpController, QpProblem
from coavoid.control.cbf_qp.direct import filter_packed
from coavoid.control.cooperative.law import control_law_packed
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import Setup, build
from coavoid.sim.simulate import simulate


def _filter(setup: Setup, solver: str, margin: float) -> CbfQpController:
    return CbfQpController(cell=setup.cell, q_goal=setup.q_goal, gains=setup.controller.gains,
                           qp_solver=solver, margin=margin)


def _engaged(setup: Setup, margin: float, duration: float, after: float | None
             ) -> tuple[np.ndarray, np.ndarray, int, np.ndarray]:
    """A filter run; returns its q, qd, the chosen sample and the active samples."""
    ctrl = _filter(setup, "daqp", margin)
    res = simulate(setup.cell, ctrl, setup.q0, setup.qd0, duration=duration, dt=setup.scenario.dt)
    if res.status != "ok":
        raise RuntimeError(f"the filter run ended with {res.status}: {res.message}")
    active = np.nonzero(np.any(res.u_a != 0.0, axis=1))[0]
    if after is None:  # nearest to the closest approach
        closest = int(np.argmin(res.phi.min(axis=1)))
        k = int(active[np.argmin(np.abs(active - closest))])
    else:
        k = int(active[np.searchsorted(res.t[active], after)])
    return res.q, res.qd, k, active


def _interleaved(fns: dict[str, Callable[[], object]], calls: int, rounds: int
                 ) -> dict[str, dict[str, float]]:
    """Time every function of ``fns`` in ``rounds`` interleaved rounds (one round: each
    function in turn, ``calls // rounds`` calls, each timed on its own, after a warm-up), so
    that a change of the machine's load hits all of them alike; the statistics pool the
    rounds."""
    samples: dict[str, list[np.ndarray]] = {name: [] for name in fns}
    per_round = max(20, calls // rounds)
    for _ in range(rounds):
        for name, fn in fns.items():
            samples[name].append(time_ns(fn, per_round, warmup=20))
    return {name: stats_ns(np.concatenate(v)) for name, v in samples.items()}


def _sequence(ctrl: CbfQpController, problems: list[QpProblem], passes: int
              ) -> tuple[list[int], int]:
    """Solve ``problems`` in order and back, ``passes`` times: per-solve times [ns],
    iterations."""
    samples, iters = [], 0
    order = problems + problems[::-1]
    clock = time.perf_counter_ns
    for _ in range(passes):
        for pp in order:
            t0 = clock()
            r = ctrl.solve(pp)
            samples.append(clock() - t0)
            iters += r.iterations
    return samples, iters


def _case(setup: Setup, margin: float, duration: float, after: float | None, calls: int,
          window: int, rounds: int) -> dict[str, Any]:
    cell = setup.cell
    q_all, qd_all, k, active = _engaged(setup, margin, duration, after)
    q, qd = q_all[k].copy(), qd_all[k].copy()
    st = cell.state(q, qd)
    # the active samples nearest to k, in time order, then backwards
    run = np.sort(active[np.argsort(np.abs(active - k), kind="stable")[:window]])
    seq_states = [cell.state(q_all[i], qd_all[i]) for i in run]
    coop = setup.controller
    z = coop.initial_internal(qd)
    out: dict[str, Any] = {"t": float(k * setup.scenario.dt), "pairs": cell.n_pairs,
                           "min_phi": float(st.phi.min()), "sequence_samples": len(seq_states),
                           "sequence_t": [float(run[0] * setup.scenario.dt),
                                          float(run[-1] * setup.scenario.dt)]}
    fns: dict[str, Callable[[], object]] = {
        "cooperative.law": lambda: coop(st, z),
        "cooperative.step_with_state": lambda: coop(cell.state(q, qd), z),
        "state": lambda: cell.state(q, qd),
    }
    out0 = np.zeros(coop._n_out)
    law_args = (coop._ints, coop._floats, st.q, st.qd, st.M, st.phi, st.grad, st.phidot,
                st.tangent, z, coop._zero_d, coop._natural, coop._zero_w, out0)
    fns["cooperative.kernel"] = lambda: control_law_packed(*law_args)
    ctrls = {solver: _filter(setup, solver, margin) for solver in QP_SOLVERS}
    fd = ctrls["daqp"]
    dx = fd._direct
    assert dx is not None, "DAQP's direct entry failed its check"
    pi, pf = fd._packed
    no_solve = pi.copy()
    no_solve[7] = 0  # header entry 7, the solver's address: 0 times the assembly alone
    asm_args = (st.q, st.qd, st.M, st.h, st.grad, st.phi, st.phidot, fd._no_rows, no_solve,
                pf, dx.wf, dx.wi)
    both_args = (*asm_args[:8], pi, *asm_args[9:])
    filter_packed(*asm_args)
    filter_packed(*both_args)
    fns["daqp.assemble"] = lambda: filter_packed(*asm_args)
    fns["daqp.solve_direct"] = lambda: filter_packed(*both_args)
    solvers: dict[str, Any] = {}
    for solver, ctrl in ctrls.items():
        p = ctrl.problem(st)
        res = ctrl.solve(p)
        assert res.ok and res.delta is not None, (solver, res.status)
        solvers[solver] = {
            "rows": int(p.rows.size), "active_rows": int(np.sum(p.A @ res.delta - p.c < 1e-6)),
            "iterations_fixed": ctrl.solve(p).iterations,
            "correction_norm": float(np.linalg.norm(res.delta))}
        fns[f"{solver}.problem"] = lambda ctrl=ctrl: ctrl.problem(st)
        fns[f"{solver}.solve_fixed"] = lambda ctrl=ctrl, p=p: ctrl.solve(p)
        fns[f"{solver}.step"] = lambda ctrl=ctrl: ctrl(st)
        fns[f"{solver}.step_with_state"] = lambda ctrl=ctrl: ctrl(cell.state(q, qd))
    timing = _interleaved(fns, calls, rounds)
    out["state"] = timing["state"]
    out["cooperative"] = {"law": timing["cooperative.law"],
                          "step_with_state": timing["cooperative.step_with_state"],
                          "kernel": timing["cooperative.kernel"]}
    law, filt = timing["cooperative.law"], timing["daqp.step"]
    whole_law, whole_filt = timing["cooperative.step_with_state"], timing["daqp.step_with_state"]
    asm, asm_solve = timing["daqp.assemble"], timing["daqp.solve_direct"]
    out["ratios"] = {
        "law_against_filter": {"median": filt["median_us"] / law["median_us"],
                               "p95": filt["p95_us"] / law["p95_us"]},
        "whole_step": {"median": whole_filt["median_us"] / whole_law["median_us"],
                       "p95": whole_filt["p95_us"] / whole_law["p95_us"]},
        "kernel_against_assembly_and_solve": {
            "median": asm_solve["median_us"] / timing["cooperative.kernel"]["median_us"],
            "p95": asm_solve["p95_us"] / timing["cooperative.kernel"]["p95_us"]},
    }
    out["breakdown_median_us"] = {
        "state": timing["state"]["median_us"],
        "law_call": law["median_us"],
        "law_kernel (compiled law incl. dispatch)": timing["cooperative.kernel"]["median_us"],
        "law_rest (checks, output arrays, ControlOutput)":
            law["median_us"] - timing["cooperative.kernel"]["median_us"],
        "filter_call": filt["median_us"],
        "filter_assembly (compiled, incl. dispatch)": asm["median_us"],
        "filter_daqp_direct_solve (in the kernel)": asm_solve["median_us"] - asm["median_us"],
        "filter_rest (checks, copy, info, ControlOutput)":
            filt["median_us"] - asm_solve["median_us"],
    }
    # warm-started sequences, interleaved by rounds as well
    problems = {s: [c.problem(x) for x in seq_states] for s, c in ctrls.items()}
    seq: dict[str, list[int]] = {s: [] for s in ctrls}
    iters = dict.fromkeys(ctrls, 0)
    passes = max(1, calls // (2 * len(seq_states) * rounds))
    for _ in range(rounds):
        for s, c in ctrls.items():
            t, i = _sequence(c, problems[s], passes)
            seq[s] += t
            iters[s] += i
    c_law = out["cooperative"]["law"]["median_us"]
    c_step = out["cooperative"]["step_with_state"]["median_us"]
    for solver, entry in solvers.items():
        for name in ("problem", "solve_fixed", "step", "step_with_state"):
            entry[name] = timing[f"{solver}.{name}"]
        entry["solve_sequence"] = stats_ns(seq[solver])
        entry["iterations_sequence_mean"] = iters[solver] / len(seq[solver])
        entry["ratio_step_to_cooperative_law"] = entry["step"]["median_us"] / c_law
        entry["ratio_step_with_state_to_cooperative"] = (
            entry["step_with_state"]["median_us"] / c_step)
    out["cbf_qp"] = solvers
    out["fastest_solver_step"] = min(solvers, key=lambda s: solvers[s]["step"]["median_us"])
    out["fastest_solver_solve_sequence"] = min(
        solvers, key=lambda s: solvers[s]["solve_sequence"]["median_us"])
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="write the JSON results here")
    ap.add_argument("--calls", type=int, default=4000, help="calls per measurement")
    ap.add_argument("--window", type=int, default=40, help="consecutive samples per sequence")
    ap.add_argument("--rounds", type=int, default=5, help="interleaved rounds per measurement")
    args = ap.parse_args()
    results: dict[str, Any] = machine(
        numba=numba.__version__, daqp=importlib.metadata.version("daqp"),
        proxsuite=proxsuite.__version__, osqp=osqp.__version__)
    paper = build(load_scenario("paper-dual-2dof"))
    results["paper_dual_2dof"] = _case(paper, 0.0, 0.3, None, args.calls, args.window,
                                       args.rounds)
    pandas = build(load_scenario("two-pandas-crossing"))
    results["two_pandas_capsules"] = _case(pandas, 1e-3, 1.2, 1.0, args.calls // 2,
                                           args.window, args.rounds)
    p, w = results["paper_dual_2dof"], results["two_pandas_capsules"]
    best_p, best_w = p["fastest_solver_step"], w["fastest_solver_step"]
    results["law_against_filter"] = {
        "paper": p["ratios"]["law_against_filter"], "pandas": w["ratios"]["law_against_filter"]}
    results["whole_step"] = {"paper": p["ratios"]["whole_step"],
                             "pandas": w["ratios"]["whole_step"]}
    results["target_10x_law_against_filter"] = {
        "paper": p["ratios"]["law_against_filter"]["median"] >= 10.0,
        "pandas": w["ratios"]["law_against_filter"]["median"] >= 10.0}
    results["targets"] = {
        "paper_ratio_step_with_state (fastest solver)":
            p["cbf_qp"][best_p]["ratio_step_with_state_to_cooperative"],
        "paper_ratio_law (fastest solver)": p["cbf_qp"][best_p]["ratio_step_to_cooperative_law"],
        "pandas_ratio_step_with_state (fastest solver)":
            w["cbf_qp"][best_w]["ratio_step_with_state_to_cooperative"],
        "pandas_ratio_law (fastest solver)": w["cbf_qp"][best_w]["ratio_step_to_cooperative_law"],
        "paper_cooperative_10x_faster": p["cbf_qp"][best_p][
            "ratio_step_with_state_to_cooperative"] >= 10.0,
        "pandas_cooperative_20x_faster": w["cbf_qp"][best_w][
            "ratio_step_with_state_to_cooperative"] >= 20.0,
    }
    report(results, args.out)


if __name__ == "__main__":
    main()
