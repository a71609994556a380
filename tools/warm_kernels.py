"""Compile coavoid's numba kernels once, before the test suite runs them on several workers.

numba compiles a ``cache=True`` kernel on its first call on a machine and keeps it in its
cache; later processes load it.  On a fresh clone the test suite's workers (pytest-xdist)
and the process pools its tests start would otherwise compile the same kernels at the
same time, each on its own.  ``make test`` runs this first, in two processes that compile
disjoint groups (``planar``: the paper example's paths; ``chain``: the URDF cells'),
through the public entry points, so that every kernel the suite uses is compiled once.

    python tools/warm_kernels.py planar & python tools/warm_kernels.py chain; wait

It changes nothing but numba's cache, and the suite would pass without it.
"""

from __future__ import annotations

import sys
import time

import numpy as np

RUN = 0.005  # simulated seconds per warm-up run


def _paths(name: str, engines: tuple[str, ...]) -> None:
    from coavoid.api import from_scenario

    setup = from_scenario(name)
    for engine in engines:
        setup.simulate(duration=RUN, engine=engine)
    ctrl = setup.controller
    q, qd = setup.q0, setup.qd0 if setup.qd0 is not None else np.zeros_like(setup.q0)
    for _ in range(3):
        ctrl.step(q, qd, dt=1e-3)
    ctrl.reset()


def planar() -> None:
    """The paper example: both engines, the adaptive integrator, the campaign core, the
    compiled step, the CBF-QP filter."""
    from coavoid.api import from_scenario
    from coavoid.sim.batch import run_compiled

    _paths("paper-dual-2dof", ("compiled", "reference"))
    setup = from_scenario("paper-dual-2dof")
    setup.simulate(duration=RUN, integrator="adaptive")
    run_compiled(setup, duration=RUN)
    qp = from_scenario("paper-dual-2dof").scenario.replace(controller={"kind": "cbf-qp"})
    from coavoid.scenarios.build import build

    build(qp).simulate(duration=RUN)


def chain() -> None:
    """The URDF cells: both engines and the compiled step on two Pandas, the CBF-QP filter,
    and a mixed cell."""
    from coavoid.api import from_scenario
    from coavoid.scenarios.build import build

    _paths("two-pandas-crossing", ("compiled", "reference"))
    qp = from_scenario("two-pandas-crossing").scenario.replace(controller={"kind": "cbf-qp"})
    build(qp).simulate(duration=RUN)
    from_scenario("three-arms-mixed").simulate(duration=RUN)


GROUPS = {"planar": planar, "chain": chain}


def main(argv: list[str]) -> int:
    names = argv or list(GROUPS)
    unknown = [n for n in names if n not in GROUPS]
    if unknown:
        print(f"warm_kernels: unknown group {unknown[0]!r}; valid: {', '.join(GROUPS)}",
              file=sys.stderr)
        return 2
    for name in names:
        t0 = time.perf_counter()
        GROUPS[name]()
        print(f"warm_kernels: {name} ready in {time.perf_counter() - t0:.1f} s", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
