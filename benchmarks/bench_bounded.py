"""Step time of the bounded-torque law against the unbounded law it wraps (issue 15).

One controller evaluation, State given, every call timed on its own after warm-up (p50,
p95, p99, max), for the bounded law (``limits = "urdf"``) and the paper's law with the
same auto gains (``limits = "none"``), on the built-in ``two-pandas-limits`` (two Pandas,
59 capsule pairs) and on the built-in ``paper-limits`` (the paper's swap with limits),
at a state near the closest approach of a bounded run.  The bounded law has no compiled
form yet: it is the Python reference law plus the governor, so the ratio is what the
compiled cores would have to win back.  JSON output with the commit, the machine and its yardsticks
(benchmarks/_timing.py); a 1 kHz loop needs the median well below 1000 us.

    python benchmarks/bench_bounded.py --out benchmarks/results/bounded.json
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numba
import numpy as np

from _timing import machine, report, time_calls
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build


def _case(scenario, duration: float, calls: int) -> dict[str, object]:  # noqa: ANN001
    s = dataclasses.replace(scenario, duration=duration,
                            plant=dataclasses.replace(scenario.plant, engine="coavoid",
                                                      torque_limit=float("inf")))
    bounded = build(s)
    res = bounded.simulate(control_period=1e-3)
    k = int(np.argmin(np.min(res.phi, axis=1)))
    q, qd = res.q[k].copy(), res.qd[k].copy()
    cell = bounded.cell
    st = cell.state(q, qd)
    ctl = bounded.controller
    z = ctl.initial_internal(q0=q)
    free = build(s.replace(controller={"limits": "none"}))
    ctl_free = free.controller
    z_free = ctl_free.initial_internal()
    out: dict[str, object] = {
        "pairs": cell.n_pairs, "joints": cell.n_dof,
        "state": {"t": float(res.t[k]), "min_phi": float(np.min(st.phi))},
        "bounded": time_calls(lambda: ctl(st, z), calls, warmup=200),
        "unbounded": time_calls(lambda: ctl_free(st, z_free), calls, warmup=200),
        "state_computation": time_calls(lambda: cell.state(q, qd), calls, warmup=200),
    }
    b, u = out["bounded"], out["unbounded"]
    out["ratio_bounded_to_unbounded"] = b["median_us"] / u["median_us"]  # type: ignore[index]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, help="write the JSON results here")
    ap.add_argument("--calls", type=int, default=3000, help="controller calls per case")
    args = ap.parse_args()
    results: dict[str, object] = {**machine(numba=numba.__version__)}
    results["planar"] = _case(load_scenario("paper-limits"), 6.0, args.calls)
    results["two_pandas"] = _case(load_scenario("two-pandas-limits"), 36.0, args.calls // 3)
    pandas = results["two_pandas"]
    results["targets"] = {  # a 1 kHz loop, the evaluation alone
        "two_pandas_bounded_median_us<1000":
            pandas["bounded"]["median_us"] < 1000.0,  # type: ignore[index]
    }
    report(results, args.out)


if __name__ == "__main__":
    main()
