"""Compile coavoid's numba kernels once, before the test suite runs them on several workers.

numba compiles a ``cache=True`` kernel on its first call on a machine and keeps it in its
cache; later processes load it.  On a fresh clone the test suite's workers (pytest-xdist)
and the process pools its tests start would otherwise compile the same kernels at the
same time, each on its own.  ``make test`` runs this first: the kernels are compiled
through the public entry points, as :data:`TASKS`, on ``--jobs`` processes (default 2)
that take a group of tasks each (:data:`GROUPS`: the planar cells' kernels, the
chains'), so that every kernel the suite uses is compiled once, with few compiled on
both processes.

    python tools/warm_kernels.py            # every task, on 2 processes
    python tools/warm_kernels.py campaign   # some tasks, in this process

It changes nothing but numba's cache, and the suite would pass without it.
"""

from __future__ import annotations

import multiprocessing
import sys
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np

RUN = 0.005  # simulated seconds per warm-up run


_SETUPS: dict[str, Any] = {}


def _setup(name: str) -> Any:
    from coavoid.api import from_scenario

    if name not in _SETUPS:
        _SETUPS[name] = from_scenario(name)
    return _SETUPS[name]


PAPER, PANDAS, MIXED = "paper-dual-2dof", "two-pandas-crossing", "three-arms-mixed"


def engine_paper() -> None:
    """The compiled engine (:mod:`coavoid.sim.engine`) on a planar cell."""
    _setup(PAPER).simulate(duration=RUN, engine="compiled")


def engine_chains() -> None:
    """The compiled engine on cells of chains (two Pandas; three arms of mixed models)."""
    _setup(PANDAS).simulate(duration=RUN, engine="compiled")
    _setup(MIXED).simulate(duration=RUN)  # the compiled engine where it applies


def campaign() -> None:
    """The planar campaign core (:mod:`coavoid.sim.batch`)."""
    from coavoid.sim.batch import run_compiled

    run_compiled(_setup(PAPER), duration=RUN)


def adaptive() -> None:
    """The event-locating integrator's compiled right-hand side."""
    _setup(PAPER).simulate(duration=RUN, integrator="adaptive")


def _step(name: str) -> None:
    setup = _setup(name)
    ctrl = setup.controller
    q = setup.q0
    qd = setup.qd0 if setup.qd0 is not None else np.zeros_like(q)
    for _ in range(3):
        ctrl.step(q, qd, dt=1e-3)
    ctrl.reset()


def _qp(name: str) -> None:
    from coavoid.scenarios.build import build

    build(_setup(name).scenario.replace(controller={"kind": "cbf-qp"})).simulate(duration=RUN)


TASKS: dict[str, Callable[[], None]] = {
    "engine-paper": engine_paper,
    "campaign": campaign,
    "adaptive": adaptive,
    "step-paper": lambda: _step(PAPER),
    "reference-paper": lambda: _setup(PAPER).simulate(duration=RUN, engine="reference"),
    "cbfqp-paper": lambda: _qp(PAPER),
    "engine-chains": engine_chains,
    "step-pandas": lambda: _step(PANDAS),
    "reference-pandas": lambda: _setup(PANDAS).simulate(duration=RUN, engine="reference"),
    "cbfqp-pandas": lambda: _qp(PANDAS),
}
"""The warm-up tasks."""

GROUPS: dict[str, tuple[str, ...]] = {
    "planar": ("engine-paper", "campaign", "adaptive", "step-paper", "reference-paper",
               "cbfqp-paper"),
    "chain": ("engine-chains", "step-pandas", "reference-pandas", "cbfqp-pandas"),
}
"""The tasks by the kernels they compile: planar cells, cells of chains.  The two sets
share few kernels, so two processes compile little twice (tasks dealt one by one to
free processes compiled the same kernels at the same time on both)."""


def _run(names: tuple[str, ...]) -> tuple[tuple[str, ...], float]:
    t0 = time.perf_counter()
    for name in names:
        TASKS[name]()
    return names, time.perf_counter() - t0


def main(argv: list[str]) -> int:
    """Run the tasks named in ``argv`` here, or all of them on ``--jobs`` processes."""
    jobs = 2
    if argv[:1] == ["--jobs"] and len(argv) >= 2 and argv[1].isdigit() and int(argv[1]) > 0:
        jobs, argv = int(argv[1]), argv[2:]
    unknown = [n for n in argv if n not in TASKS]
    if unknown or argv[:1] == ["--jobs"]:
        bad = unknown[0] if unknown else " ".join(argv[:2])
        print(f"warm_kernels: unknown task or option {bad!r}; valid: --jobs N, "
              f"{', '.join(TASKS)}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    if argv:
        for name in argv:
            print(f"warm_kernels: {name} ready in {_run((name,))[1]:.1f} s", flush=True)
        return 0
    ctx = multiprocessing.get_context("spawn")
    groups = list(GROUPS.values())
    if jobs == 1:
        groups = [sum(groups, ())]
    with ProcessPoolExecutor(max_workers=min(jobs, len(groups)), mp_context=ctx) as pool:
        for names, took in pool.map(_run, groups, chunksize=1):
            print(f"warm_kernels: {', '.join(names)} ready in {took:.1f} s", flush=True)
    print(f"warm_kernels: all ready in {time.perf_counter() - t0:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
