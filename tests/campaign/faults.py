"""A campaign process for the fault tests, started as a subprocess by ``test_faults.py``.

``python faults.py MODE OUT [WORKERS [MAX_RETRIES]]`` runs the tiny campaign of the tests
into ``OUT`` on a local pool of ``WORKERS`` processes (default 2), one run per batch and one
row per part (every finished run is on disk at once), and exits 0.  ``MODE``:

* ``slow``: every run sleeps :data:`SLOW` seconds first (time to kill something);
* ``poison``: the run :data:`POISON` kills its own worker process (SIGKILL) every time;
* ``dask``: as ``slow``, on a Dask ``LocalCluster`` of ``WORKERS`` worker processes that
  this process starts (as a user's script would).

The run functions live here, in a module the spawned workers import by name.
"""

from __future__ import annotations

import os
import signal
import sys
import time
from pathlib import Path
from typing import Any

from coavoid.campaign.runner import run_campaign, run_one
from coavoid.campaign.spec import loads_campaign

TINY = """
[campaign]
name = "tiny"
seed = 11
n_scenarios = 4
controllers = ["cooperative", "cooperative-noperturb", "none"]
duration = 0.3

[controller]
mu_eps = 50.0
"""
#: Seconds each run of ``slow`` waits before it runs.
SLOW = 0.4
#: The (scenario name, controller) of the run that kills its worker in ``poison``.
POISON = ("tiny-000001", "none")


def slow(scenario: Any, controller: str) -> dict[str, Any]:
    """Run :func:`run_one` after :data:`SLOW` seconds."""
    time.sleep(SLOW)
    return run_one(scenario, controller)


def poison(scenario: Any, controller: str) -> dict[str, Any]:
    """Run :func:`run_one`, except that the run :data:`POISON` kills its worker."""
    if (scenario.name, controller) == POISON:
        os.kill(os.getpid(), signal.SIGKILL)
    return run_one(scenario, controller)


def main(argv: list[str]) -> int:
    mode, out = argv[0], Path(argv[1])
    workers = int(argv[2]) if len(argv) > 2 else 2
    retries = int(argv[3]) if len(argv) > 3 else 2
    spec = loads_campaign(TINY)
    if mode == "dask":
        from distributed import LocalCluster

        with LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster:
            run = run_campaign(spec, out, scheduler=cluster.scheduler_address,
                               progress=False, batch_size=1, part_size=1, run_one_fn=slow)
    else:
        fn = {"slow": slow, "poison": poison}[mode]
        run = run_campaign(spec, out, workers=workers, progress=False, batch_size=1,
                           part_size=1, run_one_fn=fn, max_retries=retries)
    print(f"{run.new} new", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
