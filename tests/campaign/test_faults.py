"""Campaigns under faults (issue 13, items 7, 8, 9 and the lock of item 13).

The process tests start a real campaign process (``faults.py``, a tiny campaign on a pool of
spawned workers), send real signals, and kill every process they started or found even
when they fail.
"""

from __future__ import annotations

import concurrent.futures
import json
import os
import queue
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from concurrent.futures.process import BrokenProcessPool
from pathlib import Path
from typing import Any

import psutil
import pyarrow.parquet as pq
import pytest
from faults import POISON, TINY

from coavoid.campaign.runner import (
    WORKER_DIED,
    Task,
    batches,
    execute,
    plan,
    run_batch,
    run_campaign,
)
from coavoid.campaign.spec import loads_campaign
from coavoid.campaign.store import TIMING_COLUMNS, campaign_lock, read_runs
from coavoid.errors import InputError
from conftest import run_cli

HERE = Path(__file__).resolve().parent
FAULTS = HERE / "faults.py"

#: Seconds to wait for a campaign process to start its workers or finish (a loaded machine,
#: and numba's cache loaded by every fresh worker).
SLOW_START = 240.0


def _env() -> dict[str, str]:
    src = str(Path(__file__).resolve().parents[2] / "src")
    path = os.pathsep.join(p for p in (src, str(HERE), os.environ.get("PYTHONPATH")) if p)
    return {**os.environ, "PYTHONPATH": path}


def _wait(what: str, check: Callable[[], Any], timeout: float = SLOW_START) -> Any:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        value = check()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


def _alive(p: psutil.Process) -> bool:
    try:
        return p.is_running() and p.status() != psutil.STATUS_ZOMBIE
    except psutil.NoSuchProcess:
        return False


@pytest.fixture(scope="module", autouse=True)
def compiled_kernels() -> None:
    """Run the tiny campaign's runs once here, so that numba's disk cache holds the kernels.

    Every spawned worker then loads them instead of compiling them itself, which on a
    cold checkout (CI) costs minutes per worker generation.
    """
    spec = loads_campaign(TINY)
    run_batch(spec, plan(spec)[:3])


@pytest.fixture
def processes() -> Iterator[list[psutil.Process]]:
    """The processes a test started or found; all killed at the end, pass or fail."""
    found: list[psutil.Process] = []
    yield found
    for p in found:
        try:
            p.kill()
        except psutil.NoSuchProcess:
            pass


def _start(processes: list[psutil.Process], *args: str) -> subprocess.Popen[str]:
    proc = subprocess.Popen([sys.executable, str(FAULTS), *args], env=_env(), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    processes.append(psutil.Process(proc.pid))
    return proc


def _children(proc: subprocess.Popen[str], processes: list[psutil.Process], workers: int
              ) -> list[psutil.Process]:
    """Wait until ``proc`` has its pool workers and the resource tracker; return them."""
    def found() -> list[psutil.Process]:
        kids = psutil.Process(proc.pid).children()
        workers_now = [k for k in kids if "spawn_main" in " ".join(k.cmdline())]
        return kids if len(workers_now) == workers and len(kids) == workers + 1 else []

    kids = _wait("the pool workers", found)
    processes.extend(kids)
    return kids


def _first_part(out: Path) -> None:
    _wait("the first run written", lambda: list((out / "runs").glob("part-*.parquet")))


def _finish(proc: subprocess.Popen[str]) -> str:
    stdout, stderr = proc.communicate(timeout=SLOW_START)
    assert proc.returncode == 0, stderr
    return stdout


def _table(out: Path) -> Any:
    return read_runs(out).drop_columns([*TIMING_COLUMNS, "engine"]).sort_by("run_key")


# --------------------------------------------------------------------------- item 7


def test_sigkill_of_the_campaign_ends_its_workers_and_resource_tracker(
        tmp_path: Path, processes: list[psutil.Process]) -> None:
    out = tmp_path / "c"
    proc = _start(processes, "slow", str(out))
    kids = _children(proc, processes, workers=2)
    assert any("resource_tracker" in " ".join(k.cmdline()) for k in kids)
    _first_part(out)  # the workers are running runs
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    _wait("the workers and the tracker to end", lambda: not any(map(_alive, kids)),
          timeout=15)


def test_sigkill_of_a_script_with_a_dask_local_cluster_ends_its_workers(
        tmp_path: Path, processes: list[psutil.Process]) -> None:
    """The Dask path starts no process of its own; a ``LocalCluster`` that the campaign's
    script starts ends with it (distributed's nanny watches its parent)."""
    pytest.importorskip("distributed")
    out = tmp_path / "d"
    proc = _start(processes, "dask", str(out), "1")
    _first_part(out)  # the worker process is running runs
    kids = psutil.Process(proc.pid).children(recursive=True)
    processes.extend(kids)
    assert any("spawn_main" in " ".join(k.cmdline()) for k in kids)
    os.kill(proc.pid, signal.SIGKILL)
    proc.communicate(timeout=30)
    _wait("the Dask worker to end", lambda: not any(map(_alive, kids)), timeout=20)


def test_a_worker_whose_parent_dies_ends_without_the_kernel_signal(
        tmp_path: Path, processes: list[psutil.Process]) -> None:
    """The portable fallback of :func:`die_with_parent`: the watchdog thread alone."""
    child = ("import os, time; from coavoid.campaign.runner import die_with_parent; "
             "die_with_parent(os.getppid(), kernel=False); print('ready', flush=True); "
             "time.sleep(120)")
    parent = ("import subprocess, sys, time; "
              f"p = subprocess.Popen([sys.executable, '-c', {child!r}], stdout=sys.stdout); "
              "print(p.pid, flush=True); time.sleep(120)")
    proc = subprocess.Popen([sys.executable, "-c", parent], env=_env(), text=True,
                            stdout=subprocess.PIPE)
    processes.append(psutil.Process(proc.pid))
    assert proc.stdout is not None
    worker = psutil.Process(int(proc.stdout.readline()))
    processes.append(worker)
    assert proc.stdout.readline().strip() == "ready"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait(timeout=30)
    _wait("the orphan to notice", lambda: not _alive(worker), timeout=15)
    # and a worker whose parent is already gone when it starts exits at once
    gone = subprocess.run([sys.executable, "-c", "from coavoid.campaign.runner import "
                           "die_with_parent; die_with_parent(-1); print('still here')"],
                          env=_env(), capture_output=True, text=True, timeout=SLOW_START)
    assert gone.returncode == 1 and "still here" not in gone.stdout


# --------------------------------------------------------------------------- item 8


def test_a_killed_worker_is_replaced_and_its_runs_run_again(
        tmp_path: Path, processes: list[psutil.Process]) -> None:
    out = tmp_path / "k"
    proc = _start(processes, "slow", str(out))
    kids = _children(proc, processes, workers=2)
    _first_part(out)
    before = {r["run_key"]: r for r in read_runs(out).to_pylist()}
    victim = next(k for k in kids if "spawn_main" in " ".join(k.cmdline()))
    victim.kill()
    assert "12 new" in _finish(proc)
    rows = read_runs(out).to_pylist()
    assert sorted(r["run_key"] for r in rows) == sorted(t.key for t in plan(
        loads_campaign(TINY)))
    assert {r["status"] for r in rows} <= {"ok", "collision"}  # no run lost or failed
    raw = sum(pq.read_table(p).num_rows for p in (out / "runs").glob("part-*.parquet"))
    assert raw == 12  # a run written before the kill was neither lost nor run twice
    after = {r["run_key"]: r for r in rows}
    assert all(after[k] == r for k, r in before.items())
    session = json.loads((out / "campaign.json").read_text())["sessions"][-1]
    assert session["pool_restarts"] == 1 and session["errors"] == 0
    run_campaign(loads_campaign(TINY), tmp_path / "serial", serial=True, progress=False)
    assert _table(out).equals(_table(tmp_path / "serial"))


def test_a_run_that_kills_its_worker_every_time_is_a_failed_row(
        tmp_path: Path, processes: list[psutil.Process]) -> None:
    out = tmp_path / "p"
    proc = _start(processes, "poison", str(out), "1", "1")  # one worker, one retry
    assert "12 new" in _finish(proc)
    rows = {r["run_key"]: r for r in read_runs(out).to_pylist()}
    assert len(rows) == 12
    scenario, controller = POISON
    bad = rows[f"{int(scenario.split('-')[-1]):06d}/{controller}/000"]
    assert bad["status"] == bad["outcome"] == "error"
    assert bad["message"] == f"{WORKER_DIED} (2 times); given up"
    assert {r["status"] for k, r in rows.items() if k != bad["run_key"]} <= {"ok",
                                                                             "collision"}
    session = json.loads((out / "campaign.json").read_text())["sessions"][-1]
    assert session["pool_restarts"] == 2 and session["errors"] == 1


class _FlakyPool:
    """A pool of one worker thread that dies on a poison run, as a process pool does: the
    batch running and every batch queued behind it fail with BrokenProcessPool, and the
    pool refuses new work.  An idle worker thread blocks (no polling)."""

    def __init__(self, poison: Callable[[str], bool]) -> None:
        self.poison, self.lock = poison, threading.Lock()
        self.jobs: queue.Queue[tuple[concurrent.futures.Future[Any], Any, tuple[Any, ...]]] \
            = queue.Queue()
        self.broken = False
        self.ran: list[str] = []
        threading.Thread(target=self._work, daemon=True).start()

    def submit(self, fn: Any, *args: Any) -> concurrent.futures.Future[Any]:
        with self.lock:
            if self.broken:
                raise BrokenProcessPool("the pool is broken")
            fut: concurrent.futures.Future[Any] = concurrent.futures.Future()
            self.jobs.put((fut, fn, args))
            return fut

    def _work(self) -> None:
        while True:
            fut, fn, args = self.jobs.get()
            keys = [t.key for t in args[1]]
            if any(map(self.poison, keys)):
                with self.lock:
                    self.broken = True
                    fut.set_exception(BrokenProcessPool("a worker died"))
                    while not self.jobs.empty():
                        queued, _, _ = self.jobs.get()
                        queued.set_exception(BrokenProcessPool("a worker died"))
                return
            self.ran.extend(keys)
            fut.set_result(fn(*args))


def _fake_run(scenario: Any, controller: str) -> dict[str, Any]:
    return {"status": "ok", "collided": False, "converged": True}


@pytest.mark.parametrize("always", [True, False])
def test_retries_are_bounded_and_only_the_culprit_fails(always: bool) -> None:
    """With ``max_retries = 2`` a run that kills its worker every time breaks the pool
    three times (its last time alone) and becomes the only failed row; the runs that were
    in flight with it are run again and succeed.  A run that killed its worker once (a
    worker killed from outside) just runs again."""
    spec = loads_campaign(TINY)
    tasks = plan(spec)
    culprit = "000001/none/000"
    pools: list[_FlakyPool] = []
    killed = [0]

    def poison(key: str) -> bool:
        if key == culprit and (always or not killed[0]):
            killed[0] += 1
            return True
        return False

    def new_pool() -> _FlakyPool:
        pools.append(_FlakyPool(poison))
        return pools[-1]

    rows: list[dict[str, Any]] = []
    execute(spec, batches(tasks, 2), new_pool(), on_rows=rows.extend, max_pending=4,
            run_one_fn=_fake_run, rebuild=new_pool, max_retries=2)
    keys = [r["run_key"] for r in rows]
    assert sorted(keys) == sorted(t.key for t in tasks)  # each run handed over once
    failed = {r["run_key"]: r["message"] for r in rows if r["status"] != "ok"}
    ran = [k for p in pools for k in p.ran]
    if always:
        assert failed == {culprit: f"{WORKER_DIED} (3 times); given up"}
        assert len(pools) == 4 and killed[0] == 3 and culprit not in ran
    else:
        assert failed == {} and len(pools) == 2 and ran.count(culprit) == 1
    assert all(isinstance(t, Task) for t in tasks)


def test_without_a_rebuild_a_broken_pool_still_raises() -> None:
    spec = loads_campaign(TINY)
    with pytest.raises(BrokenProcessPool):
        execute(spec, batches(plan(spec), 2), _FlakyPool(lambda k: True),
                on_rows=lambda rows: None, max_pending=2, run_one_fn=_fake_run)


def test_a_batch_dask_gives_up_is_split_and_only_its_culprit_fails() -> None:
    """On Dask the scheduler retries a task on other workers itself; a batch it gives up
    (``KilledWorker``) is run again run by run, and the single run it gives up is a
    failed row."""
    distributed = pytest.importorskip("distributed")
    spec = loads_campaign(TINY)
    tasks = plan(spec)
    culprit = "000001/none/000"
    submitted: list[list[str]] = []

    class Client:
        def submit(self, fn: Any, *args: Any, pure: bool = True
                   ) -> concurrent.futures.Future[Any]:
            assert pure is False
            keys = [t.key for t in args[1]]
            submitted.append(keys)
            fut: concurrent.futures.Future[Any] = concurrent.futures.Future()
            if culprit in keys:
                fut.set_exception(distributed.scheduler.KilledWorker(
                    task="run_batch", last_worker="tcp://w", allowed_failures=3))
            else:
                fut.set_result(fn(*args))
            return fut

    rows: list[dict[str, Any]] = []
    execute(spec, batches(tasks, 3), Client(), on_rows=rows.extend, max_pending=2,
            run_one_fn=_fake_run, dask=True)
    assert sorted(r["run_key"] for r in rows) == sorted(t.key for t in tasks)
    failed = {r["run_key"]: r["message"] for r in rows if r["status"] != "ok"}
    assert failed == {culprit: f"{WORKER_DIED} (the scheduler gave up after its retries); "
                      "given up"}
    first = next(b for b in submitted if culprit in b)
    assert len(first) == 3 and [culprit] in submitted  # split, then alone
    assert all([k] in submitted for k in first)


# --------------------------------------------------------------------------- item 9


def _one_warning(stderr: str, part: Path) -> None:
    lines = [ln for ln in stderr.splitlines() if ln.startswith("coavoid: warning:")]
    assert len(lines) == 1, stderr
    assert str(part) in lines[0] and "unreadable run part" in lines[0]
    assert "Traceback" not in stderr


def test_unreadable_parts_are_set_aside_and_their_runs_rerun(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    spec_file = tmp_path / "tiny.toml"
    spec_file.write_text(TINY)
    spec = loads_campaign(TINY)
    out = tmp_path / "c"
    run_campaign(spec, out, serial=True, progress=False, part_size=4)
    parts = sorted((out / "runs").glob("part-*.parquet"))
    assert len(parts) == 3
    truncated, emptied, last = parts
    data = truncated.read_bytes()
    truncated.write_bytes(data[: len(data) // 2])  # a copy cut short
    proc = run_cli("summarize", str(out))
    assert proc.returncode == 0, proc.stderr
    _one_warning(proc.stderr, truncated)
    assert json.loads((out / "summary.json").read_text())["rows"] == 8
    assert (out / "runs" / "corrupt" / truncated.name).read_bytes() == data[: len(data) // 2]
    emptied.write_bytes(b"")
    proc = run_cli("campaign", str(spec_file), "--out", str(out), "--dry-run")
    assert proc.returncode == 0, proc.stderr
    _one_warning(proc.stderr, emptied)
    assert "12 runs" in proc.stdout and "4 already" in proc.stdout
    assert not truncated.exists() and not emptied.exists()
    capsys.readouterr()
    last.write_bytes(last.read_bytes()[:-8])  # the footer's end lost: found by the resume
    again = run_campaign(spec, out, serial=True, progress=False, part_size=4)
    _one_warning(capsys.readouterr().err, last)
    assert again.done_before == 0 and again.new == 12
    assert [p.name for p in again.parts] == [f"part-{i:05d}.parquet" for i in (3, 4, 5)]
    assert sorted(p.name for p in (out / "runs" / "corrupt").iterdir()) == [
        p.name for p in parts]
    run_campaign(spec, tmp_path / "whole", serial=True, progress=False)
    assert _table(out).equals(_table(tmp_path / "whole"))
    assert run_campaign(spec, out, serial=True, progress=False).new == 0


def test_a_part_without_run_keys_is_set_aside(tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    import pyarrow as pa

    out = tmp_path / "c"
    run_campaign(loads_campaign(TINY), out, serial=True, progress=False, part_size=6)
    stray = out / "runs" / "part-00007.parquet"
    pq.write_table(pa.table({"x": [1, 2]}), stray)  # a Parquet file, not a part of ours
    assert read_runs(out).num_rows == 12
    _one_warning(capsys.readouterr().err, stray)
    assert (out / "runs" / "corrupt" / stray.name).is_file()


# --------------------------------------------------------------------------- the lock


def test_a_second_campaign_into_the_same_directory_is_refused(
        tmp_path: Path, processes: list[psutil.Process]) -> None:
    spec_file = tmp_path / "tiny.toml"
    spec_file.write_text(TINY)
    out = tmp_path / "c"
    hold = ("import sys, time; from pathlib import Path; "
            "from coavoid.campaign.store import campaign_lock\n"
            "with campaign_lock(Path(sys.argv[1])):\n"
            "    print('locked', flush=True); time.sleep(120)")
    holder = subprocess.Popen([sys.executable, "-c", hold, str(out)], env=_env(), text=True,
                              stdout=subprocess.PIPE)
    processes.append(psutil.Process(holder.pid))
    assert holder.stdout is not None and holder.stdout.readline().strip() == "locked"
    proc = run_cli("campaign", str(spec_file), "--out", str(out), "--serial", "--quiet")
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr
    assert f"another campaign process (pid {holder.pid}) is writing" in proc.stderr
    assert not (out / "runs").exists() and not (out / "campaign.json").exists()
    assert (out / ".lock").read_text().strip() == str(holder.pid)  # not erased
    # the holder is killed: its lock file (naming a dead process) is stale and does not
    # stop the next campaign, which takes the lock and names itself
    os.kill(holder.pid, signal.SIGKILL)
    holder.wait(timeout=30)
    assert (out / ".lock").read_text().strip() == str(holder.pid)
    run = run_campaign(loads_campaign(TINY), out, serial=True, progress=False)
    assert run.new == 12
    assert (out / ".lock").read_text().strip() == str(os.getpid())
    with campaign_lock(out), pytest.raises(InputError, match="another campaign process"):
        with campaign_lock(out):
            pass
