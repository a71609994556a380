"""Bring your own arms: a Franka Panda and a UR5 from example-robot-data, facing each
other, with link capsules fitted to their URDF collision meshes.

    python examples/own_urdf_arms.py [OUTDIR]

A URDF file works the same way: ``coavoid.urdf_arm("/path/to/robot.urdf", base=[...])``.
The run is 4 s of the cooperative law with gentle gains (the paper's stiffness 10^4 is
for its 1 kg planar links); with OUTDIR, metrics.json is written there.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

import coavoid


def main(outdir: Path | None = None) -> dict[str, object]:
    panda = coavoid.urdf_arm("panda", base=[0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    ur5 = coavoid.urdf_arm("ur5", base=[1.0, 0.0, 0.0, 0.0, 0.0, np.pi])
    cell = coavoid.make_cell([panda, ur5], r=0.04, R=0.2, geometry="capsules")
    print(f"{panda.name}: {panda.n_dof} joints, {ur5.name}: {ur5.n_dof} joints; "
          f"{cell.n_pairs} capsule pairs")
    q0 = np.array([0.8, 0.3, 0.0, -1.8, 0.0, 2.1, 0.8,      # panda
                   0.7, -1.6, 1.6, -1.9, -1.57, 0.0])       # ur5
    q_goal = np.array([-0.8, 0.3, 0.0, -1.8, 0.0, 2.1, 0.8,
                       -0.7, -1.6, 1.6, -1.9, -1.57, 0.0])
    ctrl = coavoid.make_controller(cell, q_goal=q_goal, k_p=6.0, k_v=5.0, mu_eps=10.0,
                                   detour_step=0.6)
    res = coavoid.simulate(cell, ctrl, q0, duration=4.0, dt=1e-3)
    m = res.metrics()
    print(f"status {m['status']}: closest approach {m['min_distance']:.4f} m (r = 0.04 m), "
          f"final error {m['final_error']:.3g} rad")
    print(f"largest rise of V between goal switches "
          f"{m['lyapunov_max_increase_between_switches']:.2g}")
    if outdir is not None:
        outdir.mkdir(parents=True, exist_ok=True)
        (outdir / "metrics.json").write_text(json.dumps(m, indent=2) + "\n")
    return m


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else None)
