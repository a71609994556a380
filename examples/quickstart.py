"""Quickstart: a cell of two planar arms in a few lines, the paper's law, a run, metrics.

    python examples/quickstart.py [OUTDIR]

The arms and gains are those of the paper's example (section 5.1): two 2-link arms with
bases 0.3 m apart swap their end-effector positions.  With OUTDIR, metrics.json is
written there.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

import coavoid


def main(outdir: Path | None = None) -> dict[str, object]:
    arm = dict(lengths=[1.0, 1.0], masses=[1.0, 1.0], com=[0.5, 0.5], inertias=[1.0, 1.0],
               gravity=[0.0, -9.81])
    cell = coavoid.make_cell([coavoid.PlanarArm(**arm, name="left"),
                              coavoid.PlanarArm(**arm, base=[0.3, 0.0], name="right")],
                             r=0.1, R=0.6, k_a=0.5, delta=0.1)
    q0 = np.array([2 * np.pi / 3, np.pi / 2, np.pi / 3, 3 * np.pi / 4])
    q_goal = np.array([np.pi / 3, 3 * np.pi / 4, 2 * np.pi / 3, np.pi / 2])
    ctrl = coavoid.make_controller(cell, "cooperative", q_goal=q_goal, k_p=100.0, k_v=1000.0)
    res = coavoid.simulate(cell, ctrl, q0, duration=8.0, dt=1e-3)
    m = res.metrics()
    print(f"status {m['status']}: closest approach {m['min_distance']:.4f} m "
          f"(r = 0.1 m) at t = {m['t_min_distance']:.3f} s")
    print(f"converged {m['converged']} at t = {m['convergence_time']} s, "
          f"largest rise of V {m['lyapunov_max_increase']:.2g} (<= 0: certified)")
    if outdir is not None:
        outdir.mkdir(parents=True, exist_ok=True)
        (outdir / "metrics.json").write_text(json.dumps(m, indent=2) + "\n")
        print(f"wrote {outdir / 'metrics.json'}")
    return m


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else None)
