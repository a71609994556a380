"""Benchmarks of link-level avoidance (issue 3 targets).

* one cooperative controller step for two Pandas with capsule pairs, kinematics included
  (State computation + law), at the crossing's closest approach (2.85 s, found over a 3.2 s
  run and checked to be a minimum) (target: median <= 100 us);
* how the step grows with the number of planar 3-link arms (2, 4, 8) with and without
  the bounding-sphere broad phase, all link pairs between arms, in one run;
* one State evaluation for the same two Pandas at the same state with
  ``geometry = "meshes"`` (coal on the convex hulls, capsules as the broad phase) against
  ``"capsules"``, and the time to build each cell from the scenario: the first build in
  the process (``build_first_s``: imports done, compiled code loaded from numba's on-disk
  cache when it is there, so not a cold build on a fresh machine) and a second build of the
  same scenario (``build_cached_s``: everything cached in the process).

Every call timed on its own after warm-up (p50, p95, p99, max); the JSON records the
commit, the machine and its yardsticks (benchmarks/_timing.py).

    python benchmarks/bench_spatial.py --out benchmarks/results/spatial.json
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import time
from pathlib import Path

import numpy as np

from _timing import closest_approach, machine, report, time_calls
from coavoid import ArmGains, CooperativeController, PlanarArm
from coavoid.model.cell import Capsule, Cell, Pair
from coavoid.scenarios import load_scenario
from coavoid.scenarios.build import build


def _time(fn, n: int) -> dict[str, float]:  # noqa: ANN001
    return time_calls(fn, n, warmup=50)


def _ring(n_arms: int, broad_phase: bool
          ) -> tuple[Cell, CooperativeController, np.ndarray, np.ndarray]:
    radius = 0.55 * n_arms / math.pi + 0.6  # bases on a circle, neighbours can touch
    arms, caps = [], []
    for k in range(n_arms):
        a = 2 * math.pi * k / n_arms
        arm = PlanarArm(lengths=[0.5, 0.4, 0.3], base=[radius * math.cos(a), radius * math.sin(a),
                                                       a + math.pi], name=f"a{k}")
        arms.append(arm)
        caps.append([Capsule(body=b, a=tuple(p), b=tuple(e), radius=r, name=f"l{b}")
                     for b, p, e, r in arm.link_capsules(0.04)])
    pairs = [Pair(arm_i=i, arm_j=j, prim_i=ci, prim_j=cj, r=0.02, R=0.2, k_a=0.5, delta=0.1)
             for i in range(n_arms) for j in range(i + 1, n_arms) for ci in range(3)
             for cj in range(3)]
    cell = Cell(arms, pairs, caps, broad_phase=broad_phase)
    q = np.tile([0.5, 0.4, 0.3], n_arms)
    ctrl = CooperativeController(cell=cell, kind="cooperative", q_goal=-q,
                      gains=tuple(ArmGains(k_p=10.0, k_v=5.0) for _ in arms))
    return cell, ctrl, q, np.full(cell.n_dof, 0.2)


def _meshes_vs_capsules(q: np.ndarray, qd: np.ndarray, calls: int) -> dict[str, object]:
    """State evaluation (kinematics, dynamics, distances) in both geometries at ``q, qd``;
    each cell is built twice, both builds timed (first in the process, then cached)."""
    base = load_scenario("two-pandas-crossing")
    out: dict[str, object] = {}
    states = {}
    for geometry in ("capsules", "meshes"):
        scenario = base.replace(safety=dataclasses.replace(base.safety, geometry=geometry))
        t0 = time.perf_counter()
        build(scenario)
        build_first_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        cell = build(scenario).cell
        build_cached_s = time.perf_counter() - t0
        st = cell.state(q, qd)
        states[geometry] = st
        out[geometry] = {
            "build_first_s": build_first_s, "build_cached_s": build_cached_s,
            "pairs": cell.n_pairs, "narrow_pairs": int(st.narrow.sum()),
            "refined_pairs": 0 if st.refined is None else int(st.refined.sum()),
            "min_phi": float(st.phi.min()),
            "state": _time(lambda cell=cell: cell.state(q, qd), calls),
        }
    out["build_note"] = ("build_first_s: the first build of that geometry in this process "
                         "(the capsule cell was built once before, for the state: its first "
                         "build is two_pandas.build_first_in_process_s); build_cached_s: "
                         "the same build again")
    caps, mesh = out["capsules"], out["meshes"]
    out["state_median_ratio_meshes_over_capsules"] = (
        mesh["state"]["median_us"] / caps["state"]["median_us"])  # type: ignore[index]
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path)
    ap.add_argument("--calls", type=int, default=2000)
    args = ap.parse_args()
    results: dict[str, object] = machine()
    t0 = time.perf_counter()
    setup = build(load_scenario("two-pandas-crossing"))
    build_first = time.perf_counter() - t0
    res = setup.simulate(duration=3.2)  # past the closest approach (2.85 s)
    k = closest_approach(res)
    q, qd = res.q[k].copy(), res.qd[k].copy()
    cell, ctrl = setup.cell, setup.controller
    z = ctrl.initial_internal(qd)
    st = cell.state(q, qd)
    results["two_pandas"] = {
        "t": float(res.t[k]), "build_first_in_process_s": build_first, "pairs": cell.n_pairs,
        "narrow_pairs": int(st.narrow.sum()),
        "min_phi": float(st.phi.min()),
        "state": _time(lambda: cell.state(q, qd), args.calls),
        "law": _time(lambda: ctrl(st, z), args.calls),
        "step": _time(lambda: ctrl(cell.state(q, qd), z), args.calls),
    }
    results["two_pandas_meshes"] = _meshes_vs_capsules(q, qd, args.calls)
    scaling = []
    for n_arms in (2, 4, 8):
        row: dict[str, object] = {"arms": n_arms}
        for bp in (True, False):
            c, ct, qq, vv = _ring(n_arms, bp)
            zz = ct.initial_internal()
            s0 = c.state(qq, vv)
            row["pairs"] = c.n_pairs
            row["narrow_pairs" if bp else "all_pairs"] = int(s0.narrow.sum())
            row["broad_phase" if bp else "no_broad_phase"] = _time(
                lambda c=c, ct=ct, qq=qq, vv=vv, zz=zz: ct(c.state(qq, vv), zz), args.calls // 2)
        scaling.append(row)
    results["scaling_planar_3link"] = scaling
    results["targets"] = {"two_pandas_step_median_us<=100":
                          results["two_pandas"]["step"]["median_us"] <= 100.0}  # type: ignore
    report(results, args.out)


if __name__ == "__main__":
    main()
