"""CooperativeController.step (the call of a user's 1 kHz loop): compiled and reference path.

``step`` = the default, compiled path (``fast_step=True``: one numba call for the checks,
z, State, collision-set check, law, supervisor trigger, then the StepResult);
``step_reference`` = the same controller with ``fast_step=False`` (validate in Python,
advance z, State, law, supervisor, StepResult), both timed in this run;
``raw`` = ``cell.state(q, qd)`` + ``controller(state, z)``.  Both on the paper example and
on the two Pandas (59 link-capsule pairs), at the state of the run's closest approach
(the smallest distance over a window that extends past it: the run is checked to move away
again afterwards, so the state is not merely the last sample of a window still closing
in).  The budget of a 1 kHz loop is 1000 us per call; every call timed on its own after
warm-up (p50, p95, p99, max), JSON output with the commit, machine and yardsticks.

    python benchmarks/bench_step_api.py --out benchmarks/results/step_api.json

``step_kernel_only`` times the compiled kernel called directly (no Python around it), so
the Python share of ``step`` is ``step - step_kernel_only``.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
from pathlib import Path

from _timing import closest_approach, machine, report, time_calls
from coavoid import from_scenario

BUDGET_US = 1000.0


def measure(name: str, calls: int, duration: float) -> dict[str, object]:
    setup = from_scenario(name)
    res = setup.simulate(duration=duration)
    k = closest_approach(res)
    q, qd = res.q[k].copy(), res.qd[k].copy()
    cell, ctrl = setup.cell, setup.controller
    z = ctrl.initial_internal(qd)
    ctrl.reset()
    ref = dataclasses.replace(ctrl, fast_step=False)
    ref.reset()
    raw = time_calls(lambda: ctrl(cell.state(q, qd), z), calls, warmup=100)
    step = time_calls(lambda: ctrl.step(q, qd, dt=1e-3), calls, warmup=300)
    reference = time_calls(lambda: ref.step(q, qd, dt=1e-3), calls, warmup=100)
    fast = ctrl._fast
    assert fast is not None, "the compiled step does not serve this cell"
    from coavoid.control.cooperative.fast_step import step_kernel

    kernel = time_calls(lambda: step_kernel(q, qd, 1e-3, fast.F, fast.I), calls, warmup=100)
    gc.collect()
    gc.freeze()  # the pinning of docs/api.md (Real-time loops), as far as a benchmark can
    gc.disable()
    try:
        gc_off = time_calls(lambda: ctrl.step(q, qd, dt=1e-3), calls, warmup=100)
    finally:
        gc.enable()
        gc.unfreeze()
    return {"t": float(res.t[k]), "phi_min": float(res.phi[k].min()), "pairs": cell.n_pairs,
            "joints": cell.n_dof, "raw_state_and_law": raw, "step": step,
            "step_reference": reference, "step_kernel_only": kernel,
            "step_gc_frozen_disabled": gc_off,
            "speedup_median": reference["median_us"] / step["median_us"],
            "ratio_step_p99_to_median": step["p99_us"] / step["median_us"],
            "python_share_us": step["median_us"] - kernel["median_us"],
            "budget_fraction_p95": step["p95_us"] / BUDGET_US,
            "budget_fraction_p99": step["p99_us"] / BUDGET_US,
            "budget_fraction_max": step["max_us"] / BUDGET_US,
            "ratio_step_p95_to_median": step["p95_us"] / step["median_us"]}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="write the JSON results here")
    ap.add_argument("--calls", type=int, default=4000, help="calls per measurement")
    args = ap.parse_args()
    results: dict[str, object] = {
        **machine(), "budget_us": BUDGET_US,
        "paper-dual-2dof": measure("paper-dual-2dof", args.calls, 0.3),
        "two-pandas-crossing": measure("two-pandas-crossing", args.calls // 2, 3.2),
    }
    report(results, args.out)


if __name__ == "__main__":
    main()
