"""Independent runs of a study on a small process pool, results in the caller's order.

A study's runs (``coavoid reproduce paper`` has about 70) do not depend on each other:
only what is made of them afterwards does.  :func:`map_jobs` runs a picklable function
on each job, in ``workers`` spawned processes (``concurrent.futures`` with the ``spawn``
context: a worker starts from a clean interpreter, never a copy of the caller's
threads), and returns the results in the jobs' order.  A run computes the same numbers
in a worker as in the caller (the same code on the same inputs), so a study's report
does not depend on ``workers``; with ``workers <= 1`` everything runs in the calling
process.  The jobs are submitted the costliest first (``cost``), so the last job to
finish is a short one.

``warm`` splits a first-run cost between the workers: worker ``i`` (in the order the
workers start) runs ``warm[i]`` (e.g. compiling one group of numba kernels into numba's
cache), then every worker waits for the others before its first job.  So each kernel is
compiled once, by one worker, instead of by every worker at once, and no job's wall-time
budget pays for a compile.
"""

from __future__ import annotations

import concurrent.futures
import multiprocessing
import os
import threading
from collections.abc import Callable, Sequence
from typing import Any, TypeVar

J = TypeVar("J")
R = TypeVar("R")

DEFAULT_WORKERS = 2
"""Workers of a study's pool unless told otherwise (capped by the CPU count)."""

WARM_WAIT_S = 3600.0
"""Longest wait [s] of a worker for the others' ``warm`` before it takes jobs anyway."""

__all__ = ["DEFAULT_WORKERS", "WARM_WAIT_S", "default_workers", "map_jobs"]


class _Warm:
    """A worker's initializer: run this worker's share of ``warm``, then wait for all."""

    def __init__(self, warm: Sequence[Callable[[], Any]], counter: Any, barrier: Any,
                 initializer: Callable[[], Any] | None) -> None:
        self.warm = tuple(warm)
        self.counter = counter
        self.barrier = barrier
        self.initializer = initializer

    def __call__(self) -> None:
        if self.initializer is not None:
            self.initializer()
        with self.counter.get_lock():
            i = self.counter.value
            self.counter.value += 1
        if i < len(self.warm):
            self.warm[i]()
        try:
            self.barrier.wait(timeout=WARM_WAIT_S)
        except threading.BrokenBarrierError:  # another worker failed: go on anyway
            pass


def default_workers() -> int:
    """Return :data:`DEFAULT_WORKERS`, at most the number of CPUs this process may use.

    Returns:
        The number of workers, >= 1.
    """
    try:
        cpus = len(os.sched_getaffinity(0))
    except (AttributeError, OSError):  # pragma: no cover - not Linux
        cpus = os.cpu_count() or 1
    return max(1, min(DEFAULT_WORKERS, cpus))


def map_jobs(fn: Callable[[J], R], jobs: Sequence[J], *, workers: int,
             cost: Callable[[J], float] | None = None,
             done: Callable[[J, R], None] | None = None,
             initializer: Callable[[], Any] | None = None,
             warm: Sequence[Callable[[], Any]] = ()) -> list[R]:
    """Return ``[fn(job) for job in jobs]``, computed on ``workers`` processes.

    Args:
        fn: A module-level (picklable) function of one job.
        jobs: The jobs, picklable.
        workers: Number of worker processes; ``<= 1`` runs every job here, in order.
        cost: An estimate of a job's cost; the costliest are submitted first.
        done: Called in this process as each job finishes (in finishing order), e.g. to
            print progress.
        initializer: Run once in each worker before its first job (module-level).
        warm: Picklable functions run one per worker before any job (worker ``i`` runs
            ``warm[i]``; the workers wait for each other after it); not run with
            ``workers <= 1`` (the jobs then pay their first-run costs in order).

    Returns:
        The results, in the order of ``jobs``.
    """
    if workers <= 1 or len(jobs) <= 1:
        results = []
        for job in jobs:
            result = fn(job)
            if done is not None:
                done(job, result)
            results.append(result)
        return results
    order = sorted(range(len(jobs)), key=lambda i: -cost(jobs[i]) if cost else 0.0)
    out: dict[int, R] = {}
    ctx = multiprocessing.get_context("spawn")
    n_workers = min(workers, len(jobs))
    init = initializer
    if warm:
        init = _Warm(warm, ctx.Value("i", 0), ctx.Barrier(n_workers), initializer)
    with concurrent.futures.ProcessPoolExecutor(max_workers=n_workers, mp_context=ctx,
                                                initializer=init) as pool:
        futures = {pool.submit(fn, jobs[i]): i for i in order}
        try:
            for fut in concurrent.futures.as_completed(futures):
                i = futures[fut]
                out[i] = fut.result()
                if done is not None:
                    done(jobs[i], out[i])
        except BaseException:
            for fut in futures:
                fut.cancel()
            raise
    return [out[i] for i in range(len(jobs))]
