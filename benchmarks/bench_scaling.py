"""Scaling study (issue 4): per-step controller time against the number of arms (2, 4,
8, 16 planar 3-link arms in a row) and of link pairs, for the closed-form cooperative
law and the CBF-QP filter, on a log-log plot with fitted slopes.

The arms stand in a row, all leaning towards their left neighbour, and the spacing is
chosen (by bisection) so that the closest link pair is 0.08 m apart (r = 0.02 m,
R = 0.2 m): every arm is engaged with its neighbours, as on a production line.
Every link of every arm is paired with every link of every other arm (9 pairs per arm
pair); the broad phase culls the far ones.  The step is one controller evaluation on a
given State, and, separately, State plus controller; every call timed on its own (p50,
p95, p99, max); the JSON records the commit, machine and yardsticks (benchmarks/_timing.py).

    python benchmarks/bench_scaling.py --out benchmarks/results/scaling.json \
        --plot docs/comparison/scaling.png
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Any

import numpy as np

from _timing import machine, report, time_calls
from coavoid import ArmGains, CooperativeController, PlanarArm
from coavoid.model.cell import Capsule, Cell, Pair

ARMS = (2, 4, 8, 16)
R_DETECT = 0.2
TARGET_GAP = 0.08
Q_ARM = (0.5, 0.5, 0.4)  # every arm leaning to its left, towards its neighbour


def row(n_arms: int, spacing: float) -> Cell:
    arms, caps = [], []
    for k in range(n_arms):
        arm = PlanarArm(lengths=[0.5, 0.4, 0.3], base=[k * spacing, 0.0, math.pi / 2],
                        gravity=(0.0, 0.0), name=f"a{k}")
        arms.append(arm)
        caps.append([Capsule(body=b, a=tuple(p), b=tuple(e), radius=r, name=f"l{b}")
                     for b, p, e, r in arm.link_capsules(0.04)])
    pairs = [Pair(arm_i=i, arm_j=j, prim_i=ci, prim_j=cj, r=0.02, R=R_DETECT, k_a=0.5,
                  delta=0.1)
             for i in range(n_arms) for j in range(i + 1, n_arms) for ci in range(3)
             for cj in range(3)]
    return Cell(arms, pairs, caps)


def engaged_row(n_arms: int) -> tuple[Cell, np.ndarray]:
    """The row whose closest pair is TARGET_GAP apart at the configuration Q_ARM."""
    q = np.tile(Q_ARM, n_arms)
    lo, hi = 0.05, 3.0
    for _ in range(40):
        mid = 0.5 * (lo + hi)
        gap = float(row(n_arms, mid).distances(q).min())
        lo, hi = (mid, hi) if gap < TARGET_GAP else (lo, mid)
    return row(n_arms, hi), q


def controller(kind: str, cell: Cell, q: np.ndarray) -> Any:
    gains = tuple(ArmGains(k_p=10.0, k_v=5.0) for _ in cell.arms)
    if kind == "cooperative":
        return CooperativeController(cell=cell, kind="cooperative", q_goal=-q, gains=gains)
    if kind == "cbf-qp":
        from coavoid.control.cbf_qp.controller import CbfQpController

        return CbfQpController(cell=cell, q_goal=-q, gains=gains)
    raise ValueError(kind)


def fit_slope(x: list[float], y: list[float]) -> float:
    return float(np.polyfit(np.log(x), np.log(y), 1)[0])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path)
    ap.add_argument("--plot", type=Path)
    ap.add_argument("--kinds", default="cooperative,cbf-qp")
    ap.add_argument("--calls", type=int, default=400)
    args = ap.parse_args()
    kinds = [k for k in args.kinds.split(",") if k]
    results: dict[str, Any] = {**machine(), "rows": []}
    rng = np.random.default_rng(0)
    for n in ARMS:
        cell, q = engaged_row(n)
        qd = 0.2 * rng.standard_normal(cell.n_dof)
        st = cell.state(q, qd)
        entry: dict[str, Any] = {"arms": n, "joints": cell.n_dof, "pairs": cell.n_pairs,
                               "engaged_pairs": int(np.sum(st.phi < cell.R)),
                               "narrow_pairs": int(st.narrow.sum()),
                               "min_phi": float(st.phi.min()),
                               "state": time_calls(lambda c=cell, q=q, qd=qd: c.state(q, qd),
                                                   args.calls, warmup=20)}
        for kind in kinds:
            ctrl = controller(kind, cell, q)
            z = ctrl.initial_internal(qd)
            entry[kind] = {
                "controller": time_calls(lambda c=ctrl, z=z, st=st: c(st, z), args.calls,
                                         warmup=20),
                "state_and_controller": time_calls(
                    lambda c=ctrl, z=z, cl=cell, q=q, qd=qd: c(cl.state(q, qd), z), args.calls,
                    warmup=20),
            }
        results["rows"].append(entry)
        print(f"{n} arms: {cell.n_pairs} pairs, {entry['engaged_pairs']} engaged, "
              + ", ".join(f"{k} {entry[k]['state_and_controller']['median_us']:.0f} us"
                          for k in kinds), flush=True)
    rows = results["rows"]
    results["slopes"] = {
        k: {"vs_arms": fit_slope([r["arms"] for r in rows],
                                 [r[k]["state_and_controller"]["median_us"] for r in rows]),
            "vs_pairs": fit_slope([r["pairs"] for r in rows],
                                  [r[k]["state_and_controller"]["median_us"] for r in rows])}
        for k in kinds}
    results["ratio_cbf_over_cooperative"] = (
        [r["cbf-qp"]["state_and_controller"]["median_us"]
         / r["cooperative"]["state_and_controller"]["median_us"] for r in rows]
        if {"cooperative", "cbf-qp"} <= set(kinds) else None)
    if args.plot:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(10, 4))
        for ax, xkey, xlabel in ((axes[0], "arms", "arms"),
                                 (axes[1], "pairs", "link pairs")):
            for k in kinds:
                x = [r[xkey] for r in rows]
                y = [r[k]["state_and_controller"]["median_us"] for r in rows]
                slope = results["slopes"][k][f"vs_{xkey}"]
                ax.loglog(x, y, "o-", label=f"{k} (slope {slope:.2f})")
            ax.set_xticks([r[xkey] for r in rows], [str(r[xkey]) for r in rows])
            ax.minorticks_off()
            ax.set_xlabel(xlabel)
            ax.set_ylabel("State + controller, median [µs]")
            ax.grid(True, which="both", alpha=0.3)
            ax.legend()
        fig.suptitle("Per-step cost against cell size (planar 3-link arms in a row)")
        fig.tight_layout()
        args.plot.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.plot, dpi=110)
    report(results, args.out)


if __name__ == "__main__":
    main()
