"""How fast a command starts once the caches are warm (issue 14, quick starts).

``coavoid validate`` of URDF scenarios (target: <= 2 s once the cache is warm), each run
as a user runs it: a new process (``python -m coavoid.cli``), timed from start to exit,
after one untimed run that fills the capsule cache and numba's cache.  Beside the wall
time of each run, its CPU time (user + system of the child): on a loaded machine the wall
time measures the load, the CPU time much less so.  A built-in two-Panda scenario and a
two-UR5 scenario written here (the two UR5s 1.7 m apart).

    python benchmarks/bench_quickstart.py --out benchmarks/results/quickstart.json
"""

from __future__ import annotations

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _timing import machine, report, stats

TWO_UR5 = """name = "two-ur5"
description = "Two UR5s 1.7 m apart, facing each other"
duration = 5.0
dt = 0.001
integrator = "rk4"
[controller]
kind = "cooperative"
[safety]
r = 0.04
R = 0.2
geometry = "capsules"
[[arms]]
name = "a"
model = "urdf:ur5"
base = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
q0 = [0.6, -1.3, 1.6, -1.9, -1.57, 0.0]
q_goal = [-0.25, -1.3, 1.6, -1.9, -1.57, 0.0]
[[arms]]
name = "b"
model = "urdf:ur5"
base = [1.7, 0.0, 0.0, 0.0, 0.0, 3.141592653589793]
q0 = [0.6, -1.3, 1.6, -1.9, -1.57, 0.0]
q_goal = [-0.25, -1.3, 1.6, -1.9, -1.57, 0.0]
"""


def _once(args: list[str]) -> tuple[float, float]:
    """Wall and CPU seconds of one ``coavoid`` process."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "coavoid.cli", *args], check=True,
                   capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return wall, cpu


def main() -> None:
    """Time the commands and write the JSON."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None)
    parser.add_argument("--n", type=int, default=5, help="timed runs per command")
    args = parser.parse_args()
    results: dict = {"machine": machine(), "commands": {}}
    with tempfile.TemporaryDirectory() as tmp:
        ur5 = Path(tmp) / "two-ur5.toml"
        ur5.write_text(TWO_UR5)
        for label, argv in (("validate two-pandas-crossing", ["validate",
                                                              "two-pandas-crossing"]),
                            ("validate two-ur5", ["validate", str(ur5)])):
            _once(argv)  # fills the caches
            walls, cpus = zip(*(_once(argv) for _ in range(args.n)), strict=True)
            results["commands"][label] = {"wall": stats(walls), "cpu": stats(cpus),
                                          "cache_dir": os.environ.get("COAVOID_CACHE_DIR",
                                                                      "~/.cache/coavoid")}
    report(results, args.out)


if __name__ == "__main__":
    main()
