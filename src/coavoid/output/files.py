"""Writing a run to disk: ``metrics.json``, ``trajectory.csv``, ``scenario.json``, figures.

The files and their columns and keys are described in ``docs/formats.md``.
"""

from __future__ import annotations

import json
import os
import secrets
import shutil
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

from coavoid.errors import InputError
from coavoid.sim.metrics import compute_metrics
from coavoid.sim.simulate import SimulationResult

RUN_FILES = frozenset({
    "metrics.json", "trajectory.csv", "scenario.json", "report.html",
    "joint_angles.png", "paths.png", "lyapunov.png", "distance.png", "snapshots.png",
    "weight.png", "animation.gif", "animation.mp4", "animation.png",
})
"""The files a run directory may hold (:func:`write_run`, its figures, ``coavoid report``
and ``coavoid animate``): a rerun into the directory replaces or removes every one of
them, so that no file of an older run stays beside the new one."""


def _describe_out(path: Path) -> str:
    return repr(str(path))


def check_out_dir(out: str | os.PathLike[str], option: str = "--out") -> Path:
    """Refuse an output directory that cannot be written, before any work is done.

    Args:
        out: The directory (it may not exist yet).
        option: How the message names it (the command-line option).

    Returns:
        ``out`` as a path.

    Raises:
        InputError: If ``out`` is empty, an existing file (or other non-directory),
            lies under a file, or it or the directory it would be created in is not
            writable.
    """
    text = os.fspath(out)
    if not isinstance(text, str) or not text.strip():
        raise InputError(f"{option}: the output directory must not be empty")
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise InputError(f"{option} {_describe_out(path)} is an existing file, not a directory")
    probe = path
    while not probe.exists():
        if probe.is_symlink():  # a dangling link: mkdir would fail
            raise InputError(f"{option}: {_describe_out(probe)} is a broken symbolic link")
        probe = probe.parent
    if not probe.is_dir():
        raise InputError(f"{option} {_describe_out(path)} lies under {_describe_out(probe)}, "
                         "which is a file, not a directory")
    if not os.access(probe, os.W_OK | os.X_OK):
        what = "the output directory" if probe == path else "the directory it is created in"
        raise InputError(f"{option} {_describe_out(path)}: {what} {_describe_out(probe)} is "
                         "not writable")
    return path


def check_out_file(out: str | os.PathLike[str], option: str = "--out") -> Path:
    """Refuse an output file that cannot be written, before any work is done.

    Args:
        out: The file (it may not exist yet; its folder is created if needed).
        option: How the message names it (the command-line option).

    Returns:
        ``out`` as a path.

    Raises:
        InputError: If ``out`` is empty or an existing directory, or its folder cannot
            be created or written (see :func:`check_out_dir`).
    """
    text = os.fspath(out)
    if not isinstance(text, str) or not text.strip():
        raise InputError(f"{option}: the output file must not be empty")
    path = Path(text)
    if path.is_dir():
        raise InputError(f"{option} {_describe_out(path)} is an existing directory, not a file")
    if path.exists() and not os.access(path, os.W_OK):
        raise InputError(f"{option} {_describe_out(path)} is not writable")
    check_out_dir(path.parent, option=f"{option} {_describe_out(path)}: its folder")
    return path


def _stage_dir(path: Path) -> Path:
    """Create the temporary directory of :func:`staged_output`.

    Beside ``path`` when its parent is writable, else inside ``path`` (an existing
    writable directory).
    """
    parent = path.parent
    if path.is_dir() and not os.access(parent, os.W_OK | os.X_OK):
        parent = path
    parent.mkdir(parents=True, exist_ok=True)
    while True:  # os.mkdir (unlike mkdtemp) gives the directory the user's usual mode
        tmp = parent / f".{path.name}.{secrets.token_hex(4)}.partial"
        try:
            tmp.mkdir()
            return tmp
        except FileExistsError:  # pragma: no cover - 32 random bits collided
            continue


def _remove(path: Path) -> None:
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    else:
        path.unlink(missing_ok=True)


@contextmanager
def staged_output(out: str | os.PathLike[str], owned: Callable[[str], bool] | None = None,
                  *, marker: str | None = None, option: str = "--out") -> Iterator[Path]:
    """Write an output directory in a fresh sibling directory and move it into place.

    The body writes into the yielded temporary directory (beside ``out``).  When it
    succeeds, ``out`` is that directory (renamed) if it did not exist or was empty;
    otherwise every entry of ``out`` that the new output also has, or that ``owned``
    claims as a file of an older output of the same kind (when ``out`` holds
    ``marker``, the file that shows such an output), is removed and the new entries are
    moved in.  Other files of ``out`` are kept.  When the body fails the
    temporary directory is removed and ``out`` is left as it was.

    Args:
        out: The output directory (checked with :func:`check_out_dir`).
        owned: Whether a name in ``out`` belongs to an older output of the same kind
            (removed even when the new output lacks it); ``None``: none.
        marker: The name of a file that every output of this kind has; ``owned`` is
            applied only when ``out`` holds it (``None``: always).
        option: How messages name the directory.

    Yields:
        The temporary directory to write into.

    Raises:
        InputError: If :func:`check_out_dir` refuses ``out``.
    """
    path = check_out_dir(out, option)
    tmp = _stage_dir(path)
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    try:
        if path.is_dir() and not path.is_symlink() and not any(path.iterdir()):
            path.rmdir()
        if not path.exists():
            os.replace(tmp, path)
            return
        new = {entry.name for entry in tmp.iterdir()}
        if marker is not None and not (path / marker).is_file():
            owned = None  # not an older output of this kind: replace only what is new
        for entry in list(path.iterdir()):
            if entry == tmp:
                continue
            if entry.name in new or (owned is not None and owned(entry.name)):
                _remove(entry)
        for entry in tmp.iterdir():
            os.replace(entry, path / entry.name)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def trajectory_columns(res: SimulationResult) -> tuple[list[str], np.ndarray]:
    """Return the column names and data of the time series of ``trajectory.csv``.

    The columns: ``t``; ``q``, ``qd``, ``u``, ``u_a``, ``u_eps`` per joint
    (``q_<arm>_<j>``, ``j`` from 1); ``phi``, ``phidot``, ``W`` per pair
    (``phi_<pair>``); ``V``, ``Vdot``; the perturbation amplitude per arm
    (``eps_amp_<arm>``); for a MuJoCo run also MuJoCo's distance per pair
    (``plant_phi_*``), its inter-arm contacts at each sample (``plant_contacts``) and
    the actuators' joint torque (``plant_torque_*``).

    Args:
        res: A run (a MuJoCo run adds the ``plant_*`` columns).

    Returns:
        The column names and the data, ``(T, len(names))``.
    """
    cell = res.cell
    names = ["t"]
    cols = [res.t[:, None]]
    joint = [f"{label}_{j + 1}" for label, arm in zip(cell.labels, cell.arms, strict=True)
             for j in range(arm.n_dof)]
    for key, arr in (("q", res.q), ("qd", res.qd), ("u", res.u), ("u_a", res.u_a),
                     ("u_eps", res.u_eps)):
        names += [f"{key}_{j}" for j in joint]
        cols.append(arr)
    pairs = cell.pair_names()
    for key, arr in (("phi", res.phi), ("phidot", res.phidot), ("W", res.W)):
        names += [f"{key}_{p}" for p in pairs]
        cols.append(arr)
    names += ["V", "Vdot"]
    cols += [res.V[:, None], res.Vdot[:, None]]
    names += [f"eps_amp_{label}" for label in cell.labels]
    cols.append(res.eps_amp)
    plant_phi = getattr(res, "plant_phi", None)
    if plant_phi is not None:  # a MuJoCo run: the plant's own measurements beside phi
        names += [f"plant_phi_{p}" for p in pairs] + ["plant_contacts"]
        cols += [plant_phi, res.plant_ncontacts[:, None]]  # type: ignore[attr-defined]
        names += [f"plant_torque_{j}" for j in joint]
        cols.append(res.plant_torque)  # type: ignore[attr-defined]
    return names, np.hstack(cols)


def run_metrics(res: SimulationResult) -> dict[str, Any]:
    """Return the metrics of ``metrics.json``.

    Args:
        res: A run.

    Returns:
        The contract keys of ``docs/formats.md`` and the extra keys
            (:func:`~coavoid.sim.metrics.compute_metrics`), and for a MuJoCo run the
            plant's (``plant_contacts``, ``plant_min_distance``, ...).
    """
    metrics = compute_metrics(res)
    plant_metrics = getattr(res, "plant_metrics", None)
    if plant_metrics is not None:
        metrics.update(plant_metrics())
    return metrics


def write_trajectory(res: SimulationResult, path: Path) -> Path:
    """Write the time series of a run as CSV (see :func:`trajectory_columns`).

    One header line with the column names, then one row per sample, ``%.10g``.

    Args:
        res: A run.
        path: The file to write (usually ``trajectory.csv``).

    Returns:
        ``path``.
    """
    names, data = trajectory_columns(res)
    np.savetxt(path, data, delimiter=",", header=",".join(names), comments="", fmt="%.10g")
    return path


def write_json(data: Any, path: Path) -> Path:
    """Write ``data`` as indented JSON with a final newline.

    Args:
        data: JSON-serialisable data without non-finite floats.
        path: The file to write.

    Returns:
        ``path``.

    Raises:
        ValueError: If ``data`` holds a NaN or infinity (``allow_nan=False``).
    """
    path.write_text(json.dumps(data, indent=2, allow_nan=False) + "\n")
    return path


def write_run(res: SimulationResult, out: Path, *, scenario: dict[str, Any] | None = None,
              figures: bool = True, label: str = "") -> dict[str, Any]:
    """Write the run into directory ``out`` and return its metrics.

    The directory gets ``metrics.json`` (:func:`run_metrics`), ``trajectory.csv``
    (:func:`write_trajectory`), ``scenario.json`` when a scenario is given, and the
    run's figures unless ``figures=False``.  The files are written beside ``out`` and
    moved into place (:func:`staged_output`): every file of an older run in ``out``
    (:data:`RUN_FILES`) is replaced or removed, and a failed write leaves ``out`` as it
    was.

    Args:
        res: A run.
        out: The directory, created if needed.
        scenario: The scenario as a JSON-ready dict, written to ``scenario.json``.
        figures: Whether to draw the run's figures
            (:func:`~coavoid.output.plots.run_figures`).
        label: A label for the figures' titles (default: the controller's kind).

    Returns:
        The metrics written to ``metrics.json``.

    Raises:
        InputError: If ``out`` cannot be a directory or is not writable
            (:func:`check_out_dir`).
    """
    metrics = run_metrics(res)
    with staged_output(out, RUN_FILES.__contains__, marker="metrics.json") as tmp:
        write_json(metrics, tmp / "metrics.json")
        write_trajectory(res, tmp / "trajectory.csv")
        if scenario is not None:
            write_json(scenario, tmp / "scenario.json")
        if figures:
            from coavoid.output.plots import run_figures

            run_figures(res, tmp, label)
    return metrics
