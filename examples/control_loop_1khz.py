"""Your own 1 kHz control loop: read (q, qd), call CooperativeController.step, send the torque.

    python examples/control_loop_1khz.py [OUTDIR]

The "robot" here is a fixed-step plant written in this script (one RK4 step of
M qdd + C qd + G = tau per millisecond, the torque held in between), standing in for a
real torque interface.  ``step`` carries the controller's own states (the deadlock
detector's filters) between calls, runs the detour supervisor if it is on, and returns
``tau = u + G`` with the certificate: V, V-dot, the closest pair and the avoidance
weights.  With OUTDIR, the certificate log is written to OUTDIR/certificate.csv.

For real time the loop is prepared as docs/api.md (Real-time loops) describes: warm-up
calls first (the first call compiles or loads the kernels), then the garbage collector
frozen and disabled, the process pinned to one core and, where the privilege allows it
(root, CAP_SYS_NICE or an rtprio limit), moved to SCHED_FIFO; whatever is not permitted
is reported and skipped.  Each step is timed with time.perf_counter_ns and the median,
p95, p99 and max are printed (the plant's own cost is not included).
"""

from __future__ import annotations

import gc
import os
import sys
import time
from pathlib import Path

import numpy as np

import coavoid


def plant_step(cell: coavoid.Cell, q: np.ndarray, qd: np.ndarray, tau: np.ndarray,
               dt: float) -> tuple[np.ndarray, np.ndarray]:
    """The robot: one RK4 step of its dynamics under the held joint torque ``tau``."""
    def f(q: np.ndarray, qd: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        st = cell.state(q, qd)
        qdd = np.empty_like(q)
        for sl in cell.slices:  # one block per arm
            qdd[sl] = np.linalg.solve(st.M[sl, sl], (tau - st.h - st.G)[sl])
        return qd, qdd

    k1 = f(q, qd)
    k2 = f(q + dt / 2 * k1[0], qd + dt / 2 * k1[1])
    k3 = f(q + dt / 2 * k2[0], qd + dt / 2 * k2[1])
    k4 = f(q + dt * k3[0], qd + dt * k3[1])
    return (q + dt / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0]),
            qd + dt / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1]))


def pin_for_real_time() -> list[str]:
    """Pin this process to its last allowed core and ask for SCHED_FIFO; what was done."""
    done = []
    if hasattr(os, "sched_setaffinity"):
        core = max(os.sched_getaffinity(0))
        os.sched_setaffinity(0, {core})
        done.append(f"pinned to core {core}")
    if hasattr(os, "sched_setscheduler"):
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))
            done.append("SCHED_FIFO priority 10")
        except PermissionError:
            done.append("SCHED_FIFO not permitted (needs root, CAP_SYS_NICE or an rtprio "
                        "limit): normal scheduling")
    return done


def main(outdir: Path | None = None) -> dict[str, object]:
    setup = coavoid.paper_example()
    cell, ctrl = setup.cell, setup.controller
    dt = 1e-3                      # 1 kHz
    q, qd = setup.q0.copy(), setup.qd0.copy()
    for _ in range(200):           # warm-up: the first call compiles or loads the kernels
        ctrl.step(q, qd, dt=dt)
    ctrl.reset()                   # start the controller's clock and states afresh
    notes = pin_for_real_time()
    gc.collect()
    gc.freeze()                    # what exists now is never scanned again
    gc.disable()                   # no collector pause inside the loop
    steps = 3000                   # 3 s
    rows, compute = [], np.zeros(steps, dtype=np.int64)
    clock = time.perf_counter_ns
    for k in range(steps):
        t0 = clock()
        res = ctrl.step(q, qd, dt=dt)
        compute[k] = clock() - t0
        if k % 250 == 0:
            print(f"t = {res.t:5.3f} s  V = {res.V:10.4g}  Vdot = {res.Vdot:10.4g}  "
                  f"phi_min = {res.phi_min:.4f} m (r = {res.r} m, {res.pair})  "
                  f"W = {res.W[0]:.3f}")
        rows.append((res.t, res.V, res.Vdot, res.phi_min, float(res.W[0])))
        q, qd = plant_step(cell, q, qd, res.tau, dt)   # send tau = u + G to the robot
    gc.enable()
    if hasattr(os, "sched_setscheduler"):  # back to normal scheduling for the rest
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    log = np.array(rows)
    closest = float(log[:, 3].min())
    ok = bool(np.all(log[:, 2] <= 1e-9 * (1 + np.abs(log[:, 1]))))
    us = compute * 1e-3
    print(f"closest approach {closest:.4f} m, V-dot <= 0 at every step: {ok}, "
          f"final error {np.linalg.norm(q - setup.q_goal):.2e} rad")
    p50, p95, p99 = np.percentile(us, [50, 95, 99])
    print(f"step compute time: median {p50:.0f} us, p95 {p95:.0f} us, p99 {p99:.0f} us, "
          f"max {us.max():.0f} us (budget 1000 us; {', '.join(notes) or 'no pinning'})")
    if outdir is not None:
        outdir.mkdir(parents=True, exist_ok=True)
        np.savetxt(outdir / "certificate.csv", log, delimiter=",",
                   header="t,V,Vdot,phi_min,W", comments="")
    return {"min_distance": closest, "vdot_ok": ok,
            "final_error": float(np.linalg.norm(q - setup.q_goal))}


if __name__ == "__main__":
    main(Path(sys.argv[1]) if len(sys.argv) > 1 else None)
