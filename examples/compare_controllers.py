"""Several controllers on one scenario: the paper's example under the cooperative law,
distance-only avoidance, APF, a CBF-QP safety filter and no avoidance at all.

    python examples/compare_controllers.py [OUTDIR]

With OUTDIR, a CSV of the table is written there.
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

import coavoid


def main(outdir: Path | None = None) -> dict[str, dict[str, object]]:
    setup = coavoid.paper_example()
    cell, q0, q_goal = setup.cell, setup.q0, setup.q_goal
    table: dict[str, dict[str, object]] = {}
    print(f"{'controller':<14} {'status':<10} {'min dist [m]':>12} {'conv. [s]':>9} "
          f"{'energy':>10} {'step [us]':>9}")
    for kind in ("cooperative", "distance-only", "apf", "cbf-qp", "none"):
        ctrl = coavoid.make_controller(cell, kind, q_goal=q_goal)   # the paper's gains
        m = coavoid.simulate(cell, ctrl, q0, duration=3.0, dt=1e-3).metrics()
        table[kind] = m
        conv = "-" if m["convergence_time"] is None else f"{m['convergence_time']:.3f}"
        print(f"{kind:<14} {m['status']:<10} {m['min_distance']:>12.4f} {conv:>9} "
              f"{m['control_energy']:>10.4g} {m['step_time_us']:>9.1f}")
    if outdir is not None:
        outdir.mkdir(parents=True, exist_ok=True)
        keys = ["status", "min_distance", "convergence_time", "control_energy",
                "step_time_us"]
        with open(outdir / "compare.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["controller", *keys])
            for kind, m in table.items():
                w.writerow([kind, *(m[k] for k in keys)])
    return table


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else None)
