"""Running a campaign: tasks, the one function that runs one of them, and one execution path.

The same execution path serves a local process pool and a Dask cluster (see
``docs/campaigns.md``).

A task is (scenario index, controller, sweep point), keyed ``"000123/cooperative/000"``.
Tasks are sent to the workers in small batches (consecutive tasks, so a batch usually
shares its scenario, generated once); every batch returns its rows; the parent writes
the rows as Parquet parts (:mod:`coavoid.campaign.store`) and skips, when run again, every
key already written.  The executor is anything with ``submit(fn, *args)`` returning a
future with ``add_done_callback`` and ``result`` -- a
:class:`concurrent.futures.ProcessPoolExecutor`, a ``distributed.Client`` or, for tests,
an in-process serial executor -- and :func:`execute` is the same code for all of them.
"""

from __future__ import annotations

import collections
import concurrent.futures
import contextlib
import ctypes
import dataclasses
import math
import multiprocessing
import os
import platform
import queue
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from coavoid._version import __version__
from coavoid.campaign import store
from coavoid.campaign.generate import Generated, generate
from coavoid.campaign.spec import GROWABLE, CampaignSpec
from coavoid.errors import InputError, ScenarioError
from coavoid.scenarios.build import build
from coavoid.scenarios.schema import Scenario
from coavoid.scenarios.variants import controller_variant
from coavoid.sim.batch import refusal, run_compiled
from coavoid.sim.metrics import compute_metrics
from coavoid.sim.metrics import final_drift as _drift
from coavoid.sim.result import FINISHED

__all__ = ["DEADLOCK_DRIFT", "DEADLOCK_ERROR", "CampaignRun", "Task", "campaign_variant",
           "classify", "compiled_applies", "execute", "plan", "run_batch", "run_campaign",
           "run_one", "run_one_reference"]

RunOne = Callable[[Scenario, str], dict[str, Any]]

#: A run that did not converge is a deadlock when its arms are this far from the goal
#: (rad, ``final_error``; the stall detector's default ``stall_error``) ...
DEADLOCK_ERROR = 0.05
#: ... and moved less than this over the last second of the run (rad, ``final_drift``).
DEADLOCK_DRIFT = 0.01
#: The window of ``final_drift`` (s), at most half the run.
DRIFT_WINDOW = 1.0


@dataclasses.dataclass(frozen=True, order=True)
class Task:
    """One run of a campaign: scenario ``scenario`` under ``controller`` at sweep point ``point``.

    Attributes:
        scenario: Index of the generated scenario.
        point: Index of the sweep point (0 without a sweep).
        controller: The campaign controller (a kind, or ``cooperative-noperturb``).
    """

    scenario: int
    point: int
    controller: str

    @property
    def key(self) -> str:
        """The run key ``"SSSSSS/controller/PPP"``, e.g. ``"000123/cooperative/000"``."""
        return f"{self.scenario:06d}/{self.controller}/{self.point:03d}"


def plan(spec: CampaignSpec) -> list[Task]:
    """Return every task of the campaign.

    Scenario by scenario, then point by point, then in the order of ``controllers``
    (each on its first ``scenarios_for(controller)`` scenarios).

    Args:
        spec: The campaign.

    Returns:
        The tasks in that order.
    """
    n_points = len(spec.sweep_points())
    limit = {c: spec.scenarios_for(c) for c in spec.controllers}
    return [Task(i, p, c) for i in range(spec.n_scenarios) for p in range(n_points)
            for c in spec.controllers if i < limit[c]]


# --------------------------------------------------------------------------- one run


def campaign_variant(scenario: Scenario, controller: str, *, resolve: bool = True
                     ) -> Scenario | str:
    """Return ``scenario`` under the campaign controller ``controller``, or why it does not apply.

    Each kind is configured as ``coavoid compare`` configures it
    (:func:`coavoid.scenarios.variants.controller_variant`).  ``cooperative-noperturb`` is
    the cooperative law with the deadlock perturbation and the detours off;
    ``cooperative-nodetour`` the cooperative law with its perturbation and without the
    detour supervisor (under ``deadlock = "auto"``: the default handling as
    :func:`coavoid.scenarios.build.build` fills it in, with ``detour_step = 0``).

    Args:
        scenario: The generated scenario.
        controller: A controller kind, ``cooperative-noperturb`` or
            ``cooperative-nodetour``.
        resolve: ``False`` skips the build that fills in the default handling for
            ``cooperative-nodetour`` (its deadlock keys then stay as given; the gains and
            the rest are the same).

    Returns:
        The variant scenario, or a string starting with ``"not applicable"``.

    Raises:
        ScenarioError: ``cooperative-nodetour`` under ``deadlock = "auto"`` on a scenario
            that the build refuses.
    """
    # "given": the keys as written, no default deadlock handling filled in (its keys at 0)
    off = {"cooperative-noperturb": dict(mu_eps=0.0, detour_step=0.0, deadlock="given"),
           "cooperative-nodetour": dict(detour_step=0.0, deadlock="given")}.get(controller)
    if off is not None:
        variant = controller_variant(scenario, "cooperative")
        assert not isinstance(variant, str)
        if (resolve and controller == "cooperative-nodetour"
                and variant.controller.deadlock == "auto"):
            # the default handling as it would run (its perturbation, per arm, and its
            # detector), with the supervisor off
            variant = build(variant).scenario
        return variant.replace(controller=off)
    return controller_variant(scenario, controller)


def final_drift(q: np.ndarray, t: np.ndarray, duration: float) -> float:
    """Return how far the arms still moved at the end of the run [rad].

    :func:`coavoid.sim.metrics.final_drift` over the window
    ``w = min(DRIFT_WINDOW, duration / 2)``.

    Args:
        q: Stacked joint angles [rad], shape ``(T, n)``.
        t: Sample times [s], shape ``(T,)``.
        duration: The run's duration [s].

    Returns:
        The drift over the last ``w`` seconds [rad].
    """
    return _drift(q, t, min(DRIFT_WINDOW, 0.5 * duration))


ENGINES = ("auto", "reference")


def run_one(scenario: Scenario, controller: str, engine: str = "auto") -> dict[str, Any]:
    """Run ``scenario`` under the campaign controller ``controller`` and return its metrics.

    This is the one place that turns a campaign run into numbers.  ``engine="auto"`` runs
    the closed-form kinds on planar end-effector cells (fixed-step RK4, no detours, no
    held torque) in the compiled campaign core, :func:`coavoid.sim.batch.run_compiled`
    (``engine`` ``"compiled"``; no log, metrics on the fly), and everything else through
    ``build(...).simulate(engine="auto")`` and
    :func:`coavoid.sim.metrics.compute_metrics`: the compiled simulation engine
    (:mod:`coavoid.sim.engine`, ``engine`` ``"compiled"``) where it applies (compiled
    chains with capsule pairs under the closed-form law, detours included), else the
    reference simulator (``engine`` ``"reference"``).  They agree to the tolerances stated
    in ``docs/batch.md``; rows of the campaign core have no ``step_time_us`` (it does not
    time single controller evaluations).  ``engine="reference"`` uses the reference
    simulator for every run.

    Args:
        scenario: The generated scenario.
        controller: A controller kind or ``cooperative-noperturb``.
        engine: ``"auto"`` or ``"reference"``.

    Returns:
        Every contract key of ``docs/formats.md`` (metrics.json) plus ``final_drift``
            (for :func:`classify`) and ``engine``; or only ``status`` and ``message`` when
            the controller does not apply (``not applicable``) or the build refuses the
            scenario (``refused``).

    Raises:
        InputError: An unknown ``engine``.
    """
    if engine not in ENGINES:
        raise InputError(f"unknown engine {engine!r}; valid: {', '.join(ENGINES)}")
    try:
        variant = campaign_variant(scenario, controller)
        if isinstance(variant, str):
            return {"status": "not applicable", "message": variant}
        setup = build(variant)
    except ScenarioError as exc:
        return {"status": "refused", "message": str(exc)}
    ran_mu_eps = setup.scenario.controller.mu_eps  # after the default handling's fill
    if engine == "auto" and compiled_applies(setup):
        m = run_compiled(setup, drift_window=DRIFT_WINDOW)
        m["engine"] = "compiled"
    else:
        res = setup.simulate(engine=engine)
        m = compute_metrics(res)
        m["final_drift"] = final_drift(res.q, res.t, variant.duration)
        m["engine"] = res.simulator
    m["mu_eps"] = ran_mu_eps
    return m


def run_one_reference(scenario: Scenario, controller: str) -> dict[str, Any]:
    """Run :func:`run_one` on the reference path only (``--engine reference``).

    Args:
        scenario: The generated scenario.
        controller: A controller kind or ``cooperative-noperturb``.

    Returns:
        The metrics, as :func:`run_one` returns them.
    """
    return run_one(scenario, controller, engine="reference")


def compiled_applies(setup: Any) -> bool:
    """Return whether :func:`coavoid.sim.batch.run_compiled` runs ``setup`` (else it refuses).

    Args:
        setup: A built scenario (``coavoid.scenarios.build.build``).

    Returns:
        ``True`` when the compiled core accepts it.
    """
    return refusal(setup) is None


def classify(m: dict[str, Any]) -> str:
    """Return the outcome of a run from its metrics.

    Args:
        m: The run's metrics (as :func:`run_one` returns them).

    Returns:
        ``converged``; ``collision``; ``deadlock`` (finished, a status of
            :data:`~coavoid.sim.status.FINISHED`, without collision or convergence,
            still ``DEADLOCK_ERROR`` rad or more from the goal, and moved less than
            ``DEADLOCK_DRIFT`` rad in the last second); ``unsettled`` (any other run
            that finished without converging); else its status (``diverged``, ``timeout``,
            ``infeasible``, ``not applicable``, ``refused``, ``error``).
    """
    status = m.get("status")
    if m.get("collided"):
        return "collision"
    if status not in FINISHED:  # an uncertified or stalled run: by what it reached
        return str(status)
    if m.get("converged"):
        return "converged"
    err, drift = m.get("final_error"), m.get("final_drift")
    if err is not None and drift is not None and err >= DEADLOCK_ERROR \
            and drift < DEADLOCK_DRIFT:
        return "deadlock"
    return "unsettled"


def _one_line(text: str, limit: int = 400) -> str:
    text = " ".join(str(text).split())
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _row(spec: CampaignSpec, task: Task, gen: Generated | None, scenario: Scenario | None,
         m: dict[str, Any], wall: float) -> dict[str, Any]:
    row: dict[str, Any] = {"run_key": task.key, "campaign": spec.name, "seed": spec.seed,
                           "scenario": task.scenario, "controller": task.controller,
                           "sweep_point": task.point}
    if gen is not None:
        row.update(gen.params)
    if scenario is not None:
        # the gains only: the deadlock amplitude that ran comes from m (no second build)
        variant = campaign_variant(scenario, task.controller, resolve=False)
        ctl = (scenario if isinstance(variant, str) else variant).controller
        row.update(kp=ctl.kp, kv=ctl.kv, ka=ctl.ka, delta=ctl.delta, mu_eps=ctl.mu_eps)
    if "mu_eps" in m:  # the amplitude that ran (the default handling may have chosen it)
        row["mu_eps"] = m["mu_eps"]
    for key, value in m.items():
        if key in _COLUMN_NAMES and key not in row:
            row[key] = value
    row["message"] = _one_line(m.get("message", "") or "")
    row["outcome"] = classify(m)
    row["wall_time_s"] = wall
    return row


_COLUMN_NAMES = frozenset(name for name, _ in store.COLUMNS)


def run_batch(spec: CampaignSpec, tasks: Sequence[Task], run_one_fn: RunOne | None = None
              ) -> list[dict[str, Any]]:
    """Run ``tasks`` one after the other and return their rows (the worker function).

    A run that raises gives a row with status ``error`` and the exception as its
    message; a scenario that cannot be generated gives ``refused`` rows.

    Args:
        spec: The campaign.
        tasks: The tasks of this batch.
        run_one_fn: The function that runs one scenario under one controller; default
            :func:`run_one`.

    Returns:
        One row per task, with the columns of :mod:`coavoid.campaign.store`.
    """
    fn = run_one if run_one_fn is None else run_one_fn
    points = spec.sweep_points()
    cache: dict[int, Generated | ScenarioError] = {}
    rows = []
    for task in tasks:
        t0 = time.perf_counter()
        gen = cache.get(task.scenario)
        if gen is None:
            try:
                gen = generate(spec, task.scenario)
            except ScenarioError as exc:
                gen = exc
            cache = {task.scenario: gen}
        if isinstance(gen, ScenarioError):
            rows.append(_row(spec, task, None, None, {"status": "refused",
                                                      "message": str(gen)}, 0.0))
            continue
        scenario = gen.scenario
        if points[task.point]:
            scenario = scenario.replace(controller=points[task.point])
        try:
            m = fn(scenario, task.controller)
        except Exception as exc:  # noqa: BLE001 - recorded, the campaign goes on
            m = {"status": "error", "message": f"{type(exc).__name__}: {exc}"}
        rows.append(_row(spec, task, gen, scenario, m, time.perf_counter() - t0))
    return rows


# --------------------------------------------------------------------------- executors


class _Future(Protocol):
    def add_done_callback(self, fn: Callable[[Any], object], /) -> None: ...

    def result(self) -> Any: ...


class _Executor(Protocol):
    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Any: ...


class SerialExecutor:
    """An executor that runs every submission at once in this process (tests, debugging)."""

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any
               ) -> concurrent.futures.Future[Any]:
        """Run ``fn(*args, **kwargs)`` now and return its finished future.

        Args:
            fn: The function to run.
            *args: Its positional arguments.
            **kwargs: Its keyword arguments.

        Returns:
            A future holding the result, or the exception ``fn`` raised.
        """
        fut: concurrent.futures.Future[Any] = concurrent.futures.Future()
        try:
            fut.set_result(fn(*args, **kwargs))
        except Exception as exc:  # noqa: BLE001
            fut.set_exception(exc)
        return fut


#: ``prctl`` option: the signal this process gets when its parent dies (Linux).
_PR_SET_PDEATHSIG = 1
#: How often a worker's watchdog checks that its parent is alive [s].
PARENT_POLL_SECONDS = 1.0


def die_with_parent(parent: int, *, kernel: bool = True) -> None:
    """Make this worker process end when the campaign process ``parent`` dies.

    The initializer of every pool worker: a worker whose parent was killed (SIGKILL, an
    out-of-memory kill) would otherwise run on, holding its memory and the pipe that keeps
    the multiprocessing resource tracker alive.  On Linux the kernel sends SIGKILL when
    the parent dies (``prctl(PR_SET_PDEATHSIG)``); everywhere a daemon thread polls
    ``os.getppid()`` every :data:`PARENT_POLL_SECONDS` and exits the process when the
    parent changed.  A worker whose parent is already gone exits at once.  (The kernel's
    signal follows the thread that started the worker: the pool is started, and shut
    down, by the thread that runs the campaign.)

    Args:
        parent: The process id of the campaign process.
        kernel: Ask the kernel too (Linux); ``False`` leaves only the watchdog (tests).
    """
    if kernel and sys.platform.startswith("linux"):
        with contextlib.suppress(OSError, AttributeError):
            libc = ctypes.CDLL(None, use_errno=True)
            libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    if os.getppid() != parent:
        os._exit(1)
    threading.Thread(target=_watch_parent, args=(parent,), daemon=True,
                     name="coavoid-parent-watch").start()


def _watch_parent(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(PARENT_POLL_SECONDS)
    os._exit(1)


class WorkerPool:
    """A local process pool (spawned workers that die with this process), rebuilt on demand.

    Attributes:
        workers: Number of worker processes.
        executor: The current :class:`concurrent.futures.ProcessPoolExecutor`.
        builds: How many pools were started (1 + the rebuilds after a worker died).
    """

    def __init__(self, workers: int) -> None:
        """Start a pool of ``workers`` processes.

        Args:
            workers: Number of worker processes, >= 1.
        """
        self.workers = workers
        self.builds = 0
        self.executor = self._start()

    def _start(self) -> concurrent.futures.ProcessPoolExecutor:
        self.builds += 1
        return concurrent.futures.ProcessPoolExecutor(
            max_workers=self.workers, mp_context=multiprocessing.get_context("spawn"),
            initializer=die_with_parent, initargs=(os.getpid(),))

    def rebuild(self) -> concurrent.futures.ProcessPoolExecutor:
        """Shut the (broken) pool down and start a fresh one.

        Returns:
            The new executor.
        """
        self.executor.shutdown(wait=False, cancel_futures=True)
        self.executor = self._start()
        return self.executor

    def shutdown(self, *, wait: bool) -> None:
        """Shut the pool down, cancelling what has not started.

        Args:
            wait: Wait for the workers to finish their current batch and exit.
        """
        self.executor.shutdown(wait=wait, cancel_futures=True)


def batches(tasks: Sequence[Task], size: int) -> Iterator[list[Task]]:
    """Yield consecutive runs of at most ``size`` tasks.

    A batch does not straddle two scenarios unless a scenario has fewer tasks than
    ``size``: a new scenario starts a new batch once the batch holds at least
    ``max(1, size // 2)`` tasks.

    Args:
        tasks: The tasks, in plan order.
        size: The largest batch.

    Yields:
        The batches, in order.
    """
    batch: list[Task] = []
    for task in tasks:
        if batch and (len(batch) >= size or (task.scenario != batch[-1].scenario
                                             and len(batch) >= max(1, size // 2))):
            yield batch
            batch = []
        batch.append(task)
    if batch:
        yield batch


#: A run whose worker process died while it was in flight is run again this many times at
#: most (its last retry alone in the pool, so that it is known to be the one that kills its
#: worker); then it is written as a failed run (status ``error``, :data:`WORKER_DIED`).
MAX_RETRIES = 2
#: The message of a run given up because its worker process died every time it ran.
WORKER_DIED = "worker process died while running this run"
#: A pool that breaks this many times in a row without finishing a batch is given up.
MAX_BREAKS = 20


def _worker_lost(exc: BaseException) -> bool:
    """Whether ``exc`` says the worker process running a batch died (not that the batch raised).

    A :class:`concurrent.futures.BrokenExecutor` (a process pool that lost a worker) or
    Dask's ``KilledWorker`` (the scheduler gave up after its own retries).
    """
    return isinstance(exc, concurrent.futures.BrokenExecutor) or \
        type(exc).__name__ == "KilledWorker"


def failed_rows(spec: CampaignSpec, tasks: Sequence[Task], message: str) -> list[dict[str, Any]]:
    """Return the rows of runs given up without running them (status ``error``).

    The scenario is not generated again (its parameters are null): the parent process
    must not run what killed a worker.

    Args:
        spec: The campaign.
        tasks: The runs given up.
        message: Why.

    Returns:
        One row per task.
    """
    m = {"status": "error", "message": message}
    return [_row(spec, task, None, None, m, 0.0) for task in tasks]


def execute(spec: CampaignSpec, work: Iterable[list[Task]], executor: _Executor, *,
            on_rows: Callable[[list[dict[str, Any]]], None], max_pending: int,
            run_one_fn: RunOne | None = None, dask: bool = False,
            rebuild: Callable[[], _Executor] | None = None,
            max_retries: int = MAX_RETRIES) -> None:
    """Submit every batch of ``work`` to ``executor`` and hand the rows to ``on_rows``.

    At most ``max_pending`` batches are pending at a time; the rows of each finished
    batch go to ``on_rows`` in completion order.  The same loop serves a process pool,
    a Dask client and the serial executor.  On KeyboardInterrupt the batches that have
    finished are handed over, the pending ones cancelled, and the interrupt re-raised.

    A worker process that dies (killed, out of memory, a crash in compiled code) breaks a
    process pool: every batch then in flight fails, and which run killed the worker is
    not known.  With ``rebuild`` the loop hands over the batches that had finished, gets
    a fresh executor from ``rebuild()`` and runs the runs of the failed batches again,
    one run per batch.  Each run counts the breaks it was in flight at; at
    ``max_retries`` breaks it runs once more alone in the pool (so that a break then is
    its own), and a run that breaks the pool then too is handed over as a failed row
    (:func:`failed_rows`) instead of being retried for ever.  On Dask the scheduler
    retries a task on other workers itself; a batch it gives up (``KilledWorker``) is
    split into single runs, and a single run it gives up is a failed row.

    Args:
        spec: The campaign.
        work: The batches of tasks.
        executor: Anything with ``submit(fn, *args)`` returning a future with
            ``add_done_callback`` and ``result``.
        on_rows: Receives the rows of each finished batch.
        max_pending: Most batches submitted and not yet finished.
        run_one_fn: Passed to :func:`run_batch`.
        dask: Submit with ``pure=False`` (a ``distributed.Client``).
        rebuild: Returns a fresh executor after ``executor`` broke (shutting the broken
            one down); without it a broken executor's error propagates.
        max_retries: Most times a run is run again after its worker died, >= 0.
    """
    done: queue.Queue[Any] = queue.Queue()
    todo = iter(work)
    pending: dict[Any, list[Task]] = {}
    again: collections.deque[list[Task]] = collections.deque()  # runs of failed batches
    alone: collections.deque[Task] = collections.deque()  # their last retry, alone
    strikes: dict[str, int] = {}
    extra = {"pure": False} if dask else {}
    state = {"solo": False, "broken": False, "breaks": 0}
    lost: list[list[Task]] = []

    def next_batch() -> list[Task] | None:
        if alone:
            if pending:
                return None  # wait until the pool is empty
            state["solo"] = True
            return [alone.popleft()]
        if again:
            return again.popleft()
        return next(todo, None)

    def fill() -> None:
        while len(pending) < max_pending and not state["solo"]:
            batch = next_batch()
            if batch is None:
                return
            try:
                fut = executor.submit(run_batch, spec, batch, run_one_fn, **extra)
            except concurrent.futures.BrokenExecutor:
                if rebuild is None:
                    raise
                if state["solo"]:  # not run: no strike
                    alone.appendleft(batch[0])
                    state["solo"] = False
                else:
                    again.appendleft(batch)
                state["broken"] = True
                return
            pending[fut] = batch
            fut.add_done_callback(done.put)

    def finished(fut: Any, batch: list[Task]) -> None:
        """Hand over the rows of a finished batch, or note the batch as lost."""
        try:
            rows = fut.result()
        except Exception as exc:
            if not _worker_lost(exc):
                raise
            if rebuild is None and not dask:
                raise
            lost.append(batch)
            state["broken"] = state["broken"] or not dask
            return
        state["breaks"] = 0
        on_rows(rows)

    def recover() -> None:
        """Collect the fate of every batch in flight, rebuild, and queue the lost runs."""
        nonlocal executor
        if state["broken"]:
            waiting = list(pending)
            with contextlib.suppress(Exception):
                concurrent.futures.wait(waiting, timeout=60)
            for fut in waiting:
                batch = pending.pop(fut)
                if fut.done():
                    finished(fut, batch)
                else:  # pragma: no cover - a broken pool fails every future at once
                    lost.append(batch)
            state["breaks"] += 1
            if state["breaks"] > MAX_BREAKS:
                raise concurrent.futures.BrokenExecutor(
                    f"the worker pool broke {MAX_BREAKS} times in a row without finishing "
                    "a batch; giving up")
            assert rebuild is not None
            executor = rebuild()
            state["broken"] = False
        state["solo"] = False
        for batch in lost:
            if dask and len(batch) > 1:
                again.extend([t] for t in batch)
                continue
            for task in batch:
                n = strikes[task.key] = strikes.get(task.key, 0) + 1
                if dask or n > max_retries:
                    why = ("the scheduler gave up after its retries" if dask else
                           f"{n} times" if n > 1 else "once")
                    on_rows(failed_rows(spec, [task], f"{WORKER_DIED} ({why}); given up"))
                elif n == max_retries:
                    alone.append(task)
                else:
                    again.append([task])
        lost.clear()

    try:
        while True:
            if state["broken"] or lost:
                recover()
            fill()
            if state["broken"]:
                continue
            if not pending:
                break
            try:
                fut = done.get(timeout=0.2)
            except queue.Empty:
                continue
            batch = pending.pop(fut, None)
            if batch is None:  # a future of a pool already replaced
                continue
            state["solo"] = False
            finished(fut, batch)
    except KeyboardInterrupt:  # hand over the batches that have finished, then stop
        while True:
            try:
                fut = done.get_nowait()
            except queue.Empty:
                break
            batch = pending.pop(fut, None)
            if batch is None:
                continue
            try:
                rows = fut.result()
            except BaseException:  # noqa: BLE001 - interrupted or failed: not written
                continue
            on_rows(rows)
        raise
    finally:
        for fut in pending:
            cancel = getattr(fut, "cancel", None)
            if cancel is not None:
                cancel()


# --------------------------------------------------------------------------- a campaign


@dataclasses.dataclass
class CampaignRun:
    """What one call of :func:`run_campaign` did.

    Attributes:
        out: The campaign directory.
        total: Number of tasks of the campaign.
        done_before: Tasks already written before this call.
        new: Rows written by this call.
        seconds: Wall time of this call [s].
        workers: Number of workers.
        backend: ``"serial"``, ``"process pool (N workers)"`` or ``"dask ADDRESS"``.
        parts: The Parquet parts written.
        interrupted: Whether a KeyboardInterrupt ended the call.
    """

    out: Path
    total: int
    done_before: int
    new: int
    seconds: float
    workers: int
    backend: str
    parts: list[Path]
    interrupted: bool = False

    @property
    def throughput(self) -> float:
        """New runs per second of wall time (all workers together); NaN for no time."""
        return self.new / self.seconds if self.seconds > 0 else math.nan


def _check_meta(spec: CampaignSpec, out: Path) -> dict[str, Any]:
    meta = store.read_meta(out)
    if meta is None:
        if store.part_paths(out):
            raise InputError(f"{out}: has run parts but no {store.META}; not a campaign "
                             "directory this version wrote")
        return {"name": spec.name, "identity": spec.identity(), "coavoid": __version__,
                "created": store.now(), "source": spec.source, "spec": spec.to_dict(),
                "sessions": []}
    if meta.get("identity") != spec.identity():
        old = meta.get("spec", {})
        new = spec.to_dict()
        diff = _first_difference(old, new)
        raise InputError(f"{out} holds campaign {meta.get('name')!r} with a different spec "
                         f"({diff}); only n_scenarios, controllers, max_scenarios and "
                         "description may change between runs into one directory; use a new "
                         "--out")
    meta["spec"] = spec.to_dict()  # n_scenarios or controllers may have grown
    meta["source"] = spec.source
    return meta


def _first_difference(old: Any, new: Any, path: str = "") -> str:
    if isinstance(old, dict) and isinstance(new, dict):
        for key in sorted(set(old) | set(new)):
            if key in GROWABLE:
                continue
            if old.get(key) != new.get(key):
                return _first_difference(old.get(key), new.get(key), f"{path}.{key}"
                                         if path else key)
        return "no visible difference"
    return f"{path}: {old!r} before, {new!r} now"


def run_campaign(spec: CampaignSpec, out: Path, *, scheduler: str | Any | None = None,
                 workers: int | None = None, serial: bool = False,
                 max_runs: int | None = None, batch_size: int = 4, part_size: int = 500,
                 flush_seconds: float = 60.0, progress: bool = True,
                 retry_errors: bool = False, run_one_fn: RunOne | None = None,
                 spec_text: str | None = None, engine: str = "auto",
                 max_retries: int = MAX_RETRIES) -> CampaignRun:
    """Run every task of ``spec`` not yet in ``out`` and write the rows there.

    An interruption (KeyboardInterrupt) writes every finished row before it propagates.

    Args:
        spec: The campaign.
        out: The campaign directory (see ``docs/campaigns.md``).
        scheduler: A Dask scheduler address (or a ``distributed.Client``); otherwise a
            local process pool.
        workers: Processes of the local pool (default ``os.cpu_count()``).
        serial: Run in this process.
        max_runs: Caps the runs of this call (the first ones not yet done), >= 0.
        batch_size: Tasks per submission, >= 1.
        part_size: Rows per Parquet part, >= 1.
        flush_seconds: Rows are written at least this often [s].
        progress: Show a progress bar on stderr.
        retry_errors: Run again the tasks whose row says ``error``.
        run_one_fn: The function that runs one scenario under one controller; default
            :func:`run_one` (or :func:`run_one_reference` with ``engine="reference"``).
        spec_text: The spec's TOML text, written as ``campaign.toml``.
        engine: ``"auto"`` or ``"reference"`` (see :func:`run_one`).
        max_retries: Most times a run is run again after its worker process died, >= 0
            (see :func:`execute`); then it is written with status ``error``.

    Returns:
        The :class:`CampaignRun` of this call.

    Raises:
        InputError: A bad ``batch_size``, ``part_size``, ``engine`` or ``max_runs``; an
            unreachable scheduler; a directory that holds another campaign or run parts
            without metadata; a directory another process is writing to.
    """
    if batch_size < 1 or part_size < 1:
        raise InputError("--batch-size and --part-size must be >= 1")
    if engine not in ENGINES:
        raise InputError(f"--engine: unknown engine {engine!r}; valid: {', '.join(ENGINES)}")
    if run_one_fn is None and engine == "reference":
        run_one_fn = run_one_reference
    if max_runs is not None and max_runs < 0:
        raise InputError(f"--max-runs must be >= 0, got {max_runs}")
    if max_retries < 0:
        raise InputError(f"max_retries must be >= 0, got {max_retries}")
    out = Path(out)
    client = _connect(scheduler) if scheduler is not None else None
    try:
        with store.campaign_lock(out):
            return _run_locked(spec, out, client=client, workers=workers, serial=serial,
                               max_runs=max_runs, batch_size=batch_size, part_size=part_size,
                               flush_seconds=flush_seconds, progress=progress,
                               retry_errors=retry_errors, run_one_fn=run_one_fn,
                               spec_text=spec_text, max_retries=max_retries)
    finally:
        if client is not None and client is not scheduler:
            client.close()


def _connect(scheduler: Any) -> Any:
    """Return a ``distributed.Client`` for a scheduler address (or the client given)."""
    from distributed import Client

    if isinstance(scheduler, Client):
        return scheduler
    try:
        return Client(scheduler)
    except (OSError, ValueError, TypeError) as exc:  # no scheduler there, a bad address
        text = " ".join(str(exc).split())
        raise InputError(f"--scheduler {scheduler}: {text}") from None


def _run_locked(spec: CampaignSpec, out: Path, *, client: Any, workers: int | None,
                serial: bool, max_runs: int | None, batch_size: int, part_size: int,
                flush_seconds: float, progress: bool, retry_errors: bool,
                run_one_fn: RunOne | None, spec_text: str | None,
                max_retries: int) -> CampaignRun:
    """Run the body of :func:`run_campaign`, with the directory locked."""
    meta = _check_meta(spec, out)
    store.write_meta(out, meta)
    if spec_text is not None:
        (out / "campaign.toml").write_text(spec_text)
    tasks = plan(spec)
    done = store.done_keys(out, retry_errors=retry_errors)
    todo = [t for t in tasks if t.key not in done]
    if max_runs is not None:
        todo = todo[:max_runs]
    writer = store.PartWriter(out, part_size=part_size)
    pool: WorkerPool | None = None
    executor: Any
    if client is not None:
        executor = client
        n_workers = max(1, sum(client.nthreads().values()))
        backend = f"dask {client.scheduler.address}" if client.scheduler else "dask"
    elif serial:
        executor, n_workers, backend = SerialExecutor(), 1, "serial"
    else:
        n_workers = workers or os.cpu_count() or 1
        pool = WorkerPool(n_workers)
        executor, backend = pool.executor, f"process pool ({n_workers} workers)"
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=len(todo), unit="run", desc=spec.name, file=sys.stderr,
                   dynamic_ncols=True, smoothing=0.05)
    counts = {"new": 0, "errors": 0}
    last_flush = [time.monotonic()]

    def on_rows(rows: list[dict[str, Any]]) -> None:
        writer.add(rows)
        counts["new"] += len(rows)
        counts["errors"] += sum(r["status"] == "error" for r in rows)
        if time.monotonic() - last_flush[0] > flush_seconds:
            writer.flush()
            last_flush[0] = time.monotonic()
        if bar is not None:
            bar.update(len(rows))
            if counts["errors"]:
                bar.set_postfix(errors=counts["errors"], refresh=False)

    t0 = time.perf_counter()
    started = store.now()
    interrupted = False
    try:
        execute(spec, batches(todo, batch_size), executor, on_rows=on_rows,
                max_pending=2 * n_workers, run_one_fn=run_one_fn,
                dask=client is not None, rebuild=pool.rebuild if pool else None,
                max_retries=max_retries)
    except KeyboardInterrupt:
        interrupted = True
        raise
    finally:
        writer.flush()
        seconds = time.perf_counter() - t0
        if bar is not None:
            bar.close()
        if pool is not None:
            pool.shutdown(wait=not interrupted)
        run = CampaignRun(out=out, total=len(tasks), done_before=len(tasks) -
                          len([t for t in tasks if t.key not in done]),
                          new=counts["new"], seconds=seconds, workers=n_workers,
                          backend=backend, parts=writer.written,
                          interrupted=interrupted)
        meta["sessions"].append({
            "started": started, "seconds": round(seconds, 3), "new_runs": run.new,
            "runs_per_second": round(run.throughput, 4) if run.new else None,
            "workers": n_workers, "backend": backend, "interrupted": interrupted,
            "engine": ("auto" if run_one_fn is None else "reference"
                       if run_one_fn is run_one_reference else "custom"),
            "errors": counts["errors"], "host": platform.node(),
            "pool_restarts": pool.builds - 1 if pool is not None else 0,
            "cpu": platform.processor() or platform.machine(),
            "coavoid": __version__})
        store.write_meta(out, meta)
    return run
