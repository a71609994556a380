"""A campaign directory on disk: the results and the campaign's description.

The results are Parquet parts, written atomically; the description is
``campaign.json`` (see ``docs/campaigns.md``).  Layout::

    DIR/campaign.json            the normalized spec, its identity hash, the sessions
    DIR/campaign.toml            a copy of the spec file as given (when it came from one)
    DIR/runs/part-00000.parquet  one row per run (COLUMNS), in parts of a few hundred rows
    DIR/runs/corrupt/            parts found unreadable, set aside (never read again)
    DIR/.lock                    held (flock) while a campaign process writes here

A part is written to a hidden temporary file, synced and renamed into place, so a part is
either complete or absent: an interrupted campaign loses only the runs not yet written.
Reading takes every part in order and keeps the last row of each ``run_key``.  A part that
cannot be read all the same (truncated or emptied by a disk or a copy, not by this code) is
moved to ``runs/corrupt/`` with a one-line warning on stderr, and its runs count as not
done: the next run of the campaign runs them again.
"""

from __future__ import annotations

import contextlib
import datetime
import json
import os
import sys
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from coavoid.campaign.generate import param_columns
from coavoid.errors import InputError
from coavoid.sim.metrics import SPEC_KEYS

__all__ = ["COLUMNS", "SCHEMA", "PartWriter", "campaign_lock", "done_keys", "read_meta",
           "read_runs", "set_aside", "write_meta"]

_TYPES = {"int": pa.int64(), "float": pa.float64(), "bool": pa.bool_(), "str": pa.string()}

_SPEC_TYPES = {"collided": "bool", "converged": "bool", "status": "str"}

#: Every column of a run row, with its type, in order: the run's identity, the scenario's
#: parameters, the effective gains, the contract metrics of ``docs/formats.md``, then extras.
COLUMNS: list[tuple[str, str]] = [
    ("run_key", "str"), ("campaign", "str"), ("seed", "int"), ("scenario", "int"),
    ("controller", "str"), ("sweep_point", "int"),
    *param_columns(),
    ("kp", "float"), ("kv", "float"), ("ka", "float"), ("delta", "float"),
    ("mu_eps", "float"),
    *((k, _SPEC_TYPES.get(k, "float")) for k in SPEC_KEYS),
    ("outcome", "str"), ("final_drift", "float"), ("message", "str"), ("engine", "str"),
    ("wall_time_s", "float"), ("t_end", "float"), ("smoothness", "float"),
    ("avoidance_energy", "float"), ("step_time_p95_us", "float"), ("goal_switches", "int"),
    ("lyapunov_max_increase_between_switches", "float"), ("vdot_max", "float"),
    ("perturbation_active_fraction", "float"),
    # the arms' limits (coavoid.sim.limits): null where no joint has a finite limit, or
    # where no joint left its position range
    ("max_torque_ratio", "float"), ("max_velocity_ratio", "float"),
    ("joint_limit_time", "float"), ("joint_limit_joint", "str"),
    ("limits_guaranteed", "bool"),
    # liveness (coavoid.sim.liveness): the goal tolerance of converged, and the stall's
    # metrics, null unless the run was stuck at its end
    ("goal_tol", "float"), ("stall_time", "float"), ("stall_error", "float"),
    ("stall_pair", "str"), ("stall_phi", "float"),
]
SCHEMA = pa.schema([pa.field(name, _TYPES[kind]) for name, kind in COLUMNS])
#: Columns that measure this machine rather than the run (left out of determinism checks).
TIMING_COLUMNS = ("wall_time_s", "step_time_us", "step_time_p95_us")

#: The statuses of rows that are not simulated runs: the controller does not apply, the
#: build refused the scenario, the run raised or its worker process died.  Any other status
#: (those of :data:`coavoid.sim.result.STATUSES` and any a newer simulator adds) is a run.
NOT_SIMULATED = ("not applicable", "refused", "error")

RUNS = "runs"
META = "campaign.json"
#: The folder of ``runs`` where unreadable parts are set aside.
CORRUPT = "corrupt"


def _clean(value: Any, kind: str) -> Any:
    if value is None:
        return None
    if kind == "int":
        return int(value)
    if kind == "float":
        return float(value)
    if kind == "bool":
        return bool(value)
    return str(value)


def _table(rows: Sequence[dict[str, Any]]) -> pa.Table:
    data = {name: [_clean(r.get(name), kind) for r in rows] for name, kind in COLUMNS}
    return pa.Table.from_pydict(data, schema=SCHEMA)


def _fsync_dir(path: Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _atomic_write(path: Path, write: Any) -> None:
    tmp = path.with_name(f".{path.name}.tmp")
    with open(tmp, "wb") as f:
        write(f)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


def part_paths(out: Path | str) -> list[Path]:
    """Return the complete parts of a campaign directory, in the order they were written.

    Args:
        out: The campaign directory.

    Returns:
        The paths of ``DIR/runs/part-*.parquet`` (empty without a ``runs`` folder).
    """
    folder = Path(out) / RUNS
    return sorted(folder.glob("part-*.parquet")) if folder.is_dir() else []


class PartWriter:
    """Buffer rows and write them as numbered parts; a part holds at most ``part_size`` rows.

    Full parts are written as rows are added, the rest on :meth:`flush`.  Numbering goes
    on after the parts already in the directory; temporary files of a write cut short
    earlier are removed on construction.

    Attributes:
        folder: The ``runs`` folder.
        next: The number of the next part.
        part_size: The number of rows of a full part.
        buffer: Rows added but not yet written.
        written: The parts this writer wrote, in order.
        rows_written: The number of rows in them.
    """

    def __init__(self, out: Path, *, part_size: int = 500) -> None:
        """Open the ``runs`` folder of ``out`` for writing.

        Args:
            out: The campaign directory (its ``runs`` folder is created).
            part_size: The number of rows of a full part.
        """
        self.folder = out / RUNS
        self.folder.mkdir(parents=True, exist_ok=True)
        for stale in self.folder.glob(".part-*.tmp"):  # a write cut short earlier
            stale.unlink()
        # parts set aside keep their numbers: a new part never takes the name of an old one
        numbers = [_part_number(p) for p in [*part_paths(out), *_set_aside_paths(out)]]
        self.next = max(numbers, default=-1) + 1
        self.part_size = part_size
        self.buffer: list[dict[str, Any]] = []
        self.written: list[Path] = []
        self.rows_written = 0

    def add(self, rows: Sequence[dict[str, Any]]) -> None:
        """Add run rows, writing a part for every ``part_size`` rows buffered.

        Args:
            rows: Run rows keyed by the names of :data:`COLUMNS` (missing keys are null).
        """
        self.buffer.extend(rows)
        while len(self.buffer) >= self.part_size:
            self._write(self.buffer[: self.part_size])
            self.buffer = self.buffer[self.part_size:]

    def flush(self) -> None:
        """Write the buffered rows as one (short) part, if there are any."""
        if self.buffer:
            self._write(self.buffer)
            self.buffer = []

    def _write(self, rows: Sequence[dict[str, Any]]) -> None:
        table = _table(rows)
        path = self.folder / f"part-{self.next:05d}.parquet"
        _atomic_write(path, lambda f: pq.write_table(table, f, compression="zstd"))
        self.next += 1
        self.written.append(path)
        self.rows_written += len(rows)


def _part_number(path: Path) -> int:
    try:
        return int(path.name.split(".")[0].split("-")[1])
    except (IndexError, ValueError):
        return -1


def _set_aside_paths(out: Path | str) -> list[Path]:
    folder = Path(out) / RUNS / CORRUPT
    return sorted(folder.glob("part-*")) if folder.is_dir() else []


def _read_part(path: Path) -> pa.Table:
    """Read one part into the columns of :data:`SCHEMA` (missing columns are null).

    Raises:
        pyarrow.ArrowException: The file is not a readable Parquet part of a campaign.
        OSError: The file cannot be read.
    """
    t = pq.read_table(path)
    if "run_key" not in t.column_names or t.column("run_key").null_count:
        raise pa.ArrowInvalid("no run_key column, or a row without one")
    for f in SCHEMA:
        if f.name not in t.column_names:
            t = t.append_column(f, pa.nulls(t.num_rows, type=f.type))
    return t.select(SCHEMA.names).cast(SCHEMA)


def set_aside(path: Path, reason: str) -> Path | None:
    """Move an unreadable part to ``runs/corrupt/`` and warn on stderr (one line).

    Args:
        path: The part.
        reason: Why it cannot be read.

    Returns:
        Where it went, or ``None`` when it could not be moved (a read-only directory: it
            is only left out) or was already moved by another process.
    """
    reason = " ".join(reason.split())
    dest = path.parent / CORRUPT / path.name
    n = 0
    while dest.exists():
        n += 1
        dest = path.parent / CORRUPT / f"{path.name}.{n}"
    try:
        dest.parent.mkdir(exist_ok=True)
        os.replace(path, dest)
    except FileNotFoundError:
        return None  # set aside meanwhile by another reader
    except OSError as exc:
        print(f"coavoid: warning: {path}: unreadable run part ({reason}); left out, and "
              f"not moved aside ({exc.strerror or exc})", file=sys.stderr)
        return None
    print(f"coavoid: warning: {path}: unreadable run part ({reason}); moved to {dest}, its "
          "runs will be run again", file=sys.stderr)
    return dest


def read_runs(out: Path | str, *, columns: Sequence[str] | None = None) -> pa.Table:
    """Return every run of a campaign directory, one row per ``run_key``.

    The last row written of a ``run_key`` wins.  A part that cannot be read is set aside
    (:func:`set_aside`) and its rows are left out.

    Args:
        out: The campaign directory.
        columns: The columns to return (default: all of :data:`SCHEMA`).

    Returns:
        A table in the columns of :data:`SCHEMA` (columns missing from older parts are
            null); empty without parts.
    """
    tables = []
    for path in part_paths(out):
        try:
            tables.append(_read_part(path))
        except (pa.ArrowException, OSError) as exc:
            set_aside(path, f"{type(exc).__name__}: {exc}")
    if not tables:
        table = SCHEMA.empty_table()
    else:
        table = pa.concat_tables(tables)
        keys = table.column("run_key").to_pylist()
        last = {k: i for i, k in enumerate(keys)}
        if len(last) != len(keys):
            table = table.take(sorted(last.values()))
    return table.select(list(columns)) if columns is not None else table


def done_keys(out: Path, *, retry_errors: bool = False) -> set[str]:
    """Return the run keys already written.

    Args:
        out: The campaign directory.
        retry_errors: Leave out the keys of rows with status ``error`` (so they run
            again).

    Returns:
        The set of ``run_key`` values.
    """
    table = read_runs(out, columns=["run_key", "status"])
    keys = table.column("run_key").to_pylist()
    if not retry_errors:
        return set(keys)
    status = table.column("status").to_pylist()
    return {k for k, s in zip(keys, status, strict=True) if s != "error"}


def read_meta(out: Path) -> dict[str, Any] | None:
    """Return the campaign description ``DIR/campaign.json``.

    Args:
        out: The campaign directory.

    Returns:
        The parsed description, or ``None`` when the file does not exist.

    Raises:
        InputError: If the file cannot be read or is not valid JSON.
    """
    path = out / META
    if not path.is_file():
        return None
    try:
        data: dict[str, Any] = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise InputError(f"{path}: cannot read the campaign description: {exc}") from None
    return data


def write_meta(out: Path, meta: dict[str, Any]) -> None:
    """Write the campaign description ``DIR/campaign.json`` atomically.

    Args:
        out: The campaign directory.
        meta: The description, JSON-ready without non-finite floats.
    """
    text = json.dumps(meta, indent=2, allow_nan=False) + "\n"
    _atomic_write(out / META, lambda f: f.write(text.encode()))


def now() -> str:
    """Return the current UTC time in ISO 8601 to the second (for session records)."""
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds")


@contextlib.contextmanager
def campaign_lock(out: Path) -> Iterator[None]:
    """Hold ``DIR/.lock`` while writing; refuse a second campaign process on the directory.

    The lock is an ``flock`` on ``DIR/.lock``, which holds the process id of its holder
    (for the refusal's message).  The kernel releases the lock when its process ends, so
    a lock file left by a killed campaign (a stale lock, naming a dead process) does not
    stop the next one: it takes the lock and writes its own process id.  On a system
    without ``fcntl`` there is no locking.

    Args:
        out: The campaign directory, created if needed.

    Yields:
        Nothing; the lock is held inside the ``with`` block.

    Raises:
        InputError: If another process holds the lock.
    """
    out.mkdir(parents=True, exist_ok=True)
    try:
        import fcntl
    except ImportError:  # pragma: no cover - not POSIX: no locking
        yield
        return
    with open(out / ".lock", "a+") as f:  # "a+": a refused process must not erase the pid
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            holder = f.read().strip()
            who = f" (pid {holder})" if holder.isdigit() else ""
            raise InputError(f"{out}: another campaign process{who} is writing to this "
                             "directory; wait for it to finish or stop it") from None
        try:
            f.seek(0)
            f.truncate()
            f.write(f"{os.getpid()}\n")
            f.flush()
            yield
        finally:
            fcntl.flock(f, fcntl.LOCK_UN)
