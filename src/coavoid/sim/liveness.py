"""Liveness: whether a run that finished reached its goals, or stopped short of them.

One rule for every simulator (the reference, the compiled engine, the MuJoCo plant and
the compiled campaign core of :mod:`coavoid.sim.batch`), on the goal error of the logged
samples, ``e(t) = |q(t) - q_goal|`` over all arms' joints (:func:`goal_error`, the
quantity of ``final_error``):

* **progress records**, online over the samples: the record starts at ``e(0)`` at
  ``t = 0``; at a sample where ``e(t) <= (1 - PROGRESS) record`` (5 % closer than the
  last record) the record becomes ``e(t)`` and its time ``t_rec = t``
  (:func:`progress_record`);
* the run is **stuck** at its end ``T`` (its last sample) when ``e(T) > goal_tol`` and
  ``T - t_rec >= STALL_WINDOW``: no 5 % progress for the last second or more
  (:func:`is_stuck`; the times within :data:`TIME_TOL`, the rounding of ``i dt``).

A stuck run that finished ``ok`` is ``stalled`` (:func:`stall_outcome`); every other
status wins (``uncertified``, and the failures that ended the run), and ``joint_limit``,
decided afterwards (:func:`coavoid.sim.limits.joint_limit_status`), replaces ``stalled``
as it replaces ``ok``.  The stall's metrics (:func:`stall_metrics`) are given whenever
the run is stuck, whatever its status, so that an ``uncertified`` run still says where
it stopped (:class:`Stall`, :func:`find_stall`).  ``stall_pair`` is where the arms block
each other: of the pairs between two different arms (any pair in a cell of one arm) with
``phi < R`` at the end, the one with the smallest ``phi``; ``None`` when none is within
its ``R`` (a gravity offset, a goal out of reach).

.. math::

    e(t) = |q(t) − q_goal|,   record ← e(t_k), t_rec ← t_k   if e(t_k) ≤ (1 − p) record,
    stuck  ⇔  e(T) > goal_tol  and  T − t_rec ≥ w

with ``p =`` :data:`PROGRESS` and ``w =`` :data:`STALL_WINDOW`.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np
from numba import njit

from coavoid.control.base import Controller
from coavoid.model.cell import Cell

__all__ = ["PROGRESS", "STALL_KEYS", "STALL_WINDOW", "TIME_TOL", "Stall", "find_stall",
           "goal_error", "is_stuck", "last_record", "progress_record", "run_stall",
           "stall_message", "stall_metrics", "stall_outcome", "stall_pair", "stalled_status"]

PROGRESS = 0.05
"""The progress that counts: a sample 5 % closer to the goals than the last record."""

STALL_WINDOW = 1.0
"""A run is stuck when its last record is this long before its end [s]."""

TIME_TOL = 1e-9
"""Rounding allowed in ``T - t_rec >= STALL_WINDOW`` [s] (sample times are ``i dt``)."""

STALL_KEYS = ("stall_time", "stall_error", "stall_pair", "stall_phi")
"""The metrics of a stuck run (:func:`stall_metrics`), ``None`` when it is not stuck."""


def goal_error(q: np.ndarray, q_goal: np.ndarray) -> np.ndarray:
    """Return the goal error ``e = |q - q_goal|`` over all arms' joints at every sample.

    Args:
        q: Stacked joint angles [rad], ``(T, N)``.
        q_goal: The stacked goal [rad], ``(N,)``.

    Returns:
        The Euclidean norm over the joints [rad], ``(T,)``.
    """
    return np.linalg.norm(np.asarray(q, dtype=float) - q_goal, axis=1)


@njit(cache=True)
def progress_record(record, t_rec, t, e):  # pragma: no cover - compiled
    """Return the record and its time after the sample ``(t, e)``.

    The record becomes ``e`` (at ``t``) when ``e <= (1 - PROGRESS) record``, else it
    stays (a NaN error never makes one).  The one definition of the step: the compiled
    campaign core calls it at every sample, :func:`last_record` over a log.

    Args:
        record: The record so far [rad].
        t_rec: Its time [s].
        t: The sample's time [s].
        e: The sample's goal error [rad].

    Returns:
        ``(record, t_rec)``.
    """
    if e <= (1.0 - PROGRESS) * record:
        return e, t
    return record, t_rec


@njit(cache=True)
def _record_scan(t, e):  # pragma: no cover - compiled
    """The loop of :func:`last_record` (at least one sample)."""
    record = e[0]
    t_rec = t[0]
    for k in range(1, e.shape[0]):
        record, t_rec = progress_record(record, t_rec, t[k], e[k])
    return record, t_rec


def last_record(t: np.ndarray, e: np.ndarray) -> tuple[float, float]:
    """Return the last progress record of a run and its time.

    Args:
        t: Sample times [s], ``(T,)``, from ``t = 0``.
        e: Goal errors [rad], ``(T,)``.

    Returns:
        ``(record, t_rec)`` [rad, s]; ``(nan, 0)`` without samples.
    """
    if not len(e):
        return math.nan, 0.0
    record, t_rec = _record_scan(np.ascontiguousarray(t, dtype=float),
                                 np.ascontiguousarray(e, dtype=float))
    return float(record), float(t_rec)


def is_stuck(e_end: float, t_end: float, t_rec: float, goal_tol: float) -> bool:
    """Return whether a run is stuck at its end: away from its goals, no progress lately.

    Args:
        e_end: The goal error at the last sample ``e(T)`` [rad].
        t_end: The last sample's time ``T`` [s].
        t_rec: The time of the last progress record [s].
        goal_tol: The goal tolerance [rad].

    Returns:
        ``e(T) > goal_tol`` and ``T - t_rec >= STALL_WINDOW`` (within :data:`TIME_TOL`).
    """
    return bool(e_end > goal_tol and t_end - t_rec >= STALL_WINDOW - TIME_TOL)


def stall_pair(cell: Cell, phi_end: np.ndarray) -> int | None:
    """Return the pair where the arms block each other at the end of a run.

    Args:
        cell: The cell (its pairs' arms and ``R``).
        phi_end: Every pair's ``phi`` at the last sample [m], ``(P,)``.

    Returns:
        The index of the pair with the smallest ``phi`` among those between two different
            arms (all pairs in a cell of one arm) with ``phi < R``; ``None`` when none is.
    """
    phi = np.asarray(phi_end, dtype=float)
    if not phi.size:
        return None
    arms = cell.pair_arms
    candidates = arms[:, 0] != arms[:, 1] if cell.n_arms > 1 else np.ones(phi.size, bool)
    with np.errstate(invalid="ignore"):
        within = candidates & (phi < cell.R)
    if not within.any():
        return None
    return int(np.flatnonzero(within)[np.argmin(phi[within])])


class Stall(NamedTuple):
    """Where a stuck run stopped (:func:`find_stall`).

    Attributes:
        time: ``t_rec``, since when the arms made no 5 % progress [s].
        error: ``e(T)``, how far from the goals they stopped [rad].
        pair: The index of the pair where they block each other (:func:`stall_pair`),
            ``None`` when no pair is within its ``R``.
        phi: That pair's ``phi`` at the end [m] (``None`` without a pair).
    """

    time: float
    error: float
    pair: int | None
    phi: float | None


def find_stall(cell: Cell, e_end: float, t_end: float, t_rec: float, phi_end: np.ndarray,
               goal_tol: float) -> Stall | None:
    """Return where a run stopped when it is stuck at its end (:func:`is_stuck`), else ``None``.

    Args:
        cell: The cell.
        e_end: The goal error at the last sample [rad].
        t_end: The last sample's time [s].
        t_rec: The time of the last progress record [s].
        phi_end: Every pair's ``phi`` at the last sample [m], ``(P,)``.
        goal_tol: The goal tolerance [rad].

    Returns:
        The :class:`Stall`, or ``None`` when the run is not stuck.
    """
    if not is_stuck(e_end, t_end, t_rec, goal_tol):
        return None
    k = stall_pair(cell, phi_end)
    return Stall(float(t_rec), float(e_end), k, None if k is None else float(phi_end[k]))


def run_stall(cell: Cell, t: np.ndarray, e: np.ndarray, phi: np.ndarray,
              goal_tol: float) -> Stall | None:
    """Return :func:`find_stall` of a logged run.

    Args:
        cell: The cell.
        t: Sample times [s], ``(T,)``.
        e: Goal errors [rad], ``(T,)`` (:func:`goal_error`).
        phi: Pair distances [m], ``(T, P)``.
        goal_tol: The goal tolerance [rad].

    Returns:
        The :class:`Stall`, or ``None`` (also without samples).
    """
    if not len(t):
        return None
    _, t_rec = last_record(t, e)
    phi_end = phi[-1] if len(phi) else np.zeros(0)
    return find_stall(cell, float(e[-1]), float(t[-1]), t_rec, phi_end, goal_tol)


def stall_metrics(cell: Cell, stall: Stall | None) -> dict[str, Any]:
    """Return the stall's metrics of a run (:data:`STALL_KEYS`).

    Args:
        cell: The cell.
        stall: Where the run stopped (:func:`find_stall`), ``None`` when it is not stuck.

    Returns:
        ``stall_time`` [s] (``t_rec``, since when the arms made no 5 % progress),
            ``stall_error`` [rad] (``e(T)``), ``stall_pair`` (the pair's name,
            :func:`stall_pair`; ``None``: no pair within its ``R``) and ``stall_phi`` [m]
            (its ``phi`` at the end); all ``None`` when the run is not stuck.
    """
    if stall is None:
        return dict.fromkeys(STALL_KEYS)
    return {"stall_time": stall.time, "stall_error": stall.error,
            "stall_pair": None if stall.pair is None else cell.pair_names()[stall.pair],
            "stall_phi": stall.phi}


def stall_message(cell: Cell, stall: Stall, goal_tol: float) -> str:
    """Return the message of a ``stalled`` run.

    Args:
        cell: The cell.
        stall: Where it stopped (:func:`find_stall`).
        goal_tol: The goal tolerance [rad].

    Returns:
        One line: how far from the goals, since when, and the closest pair within ``R``.
    """
    text = (f"stalled: the arms stopped {stall.error:.3g} rad short of their goals "
            f"(goal_tol {goal_tol:g} rad), no progress since t = {stall.time:.4g} s")
    if stall.pair is None:
        return f"{text}; no pair within its R"
    return (f"{text}; closest pair {cell.pair_names()[stall.pair]} at {stall.phi:.3g} m "
            f"(R {cell.R[stall.pair]:g} m)")


def stall_outcome(cell: Cell, status: str, message: str, stall: Stall | None,
                  goal_tol: float) -> tuple[str, str]:
    """Return a run's status and message with the stall applied.

    ``ok`` becomes ``stalled`` when the run is stuck (``stall`` is not ``None``); every
    other status stays (``sim/status.py``, ``stalled``).

    Args:
        cell: The cell.
        status: The run's status so far.
        message: Its message.
        stall: Where it stopped (:func:`find_stall`), ``None`` when it is not stuck.
        goal_tol: The goal tolerance [rad].

    Returns:
        ``(status, message)``.
    """
    if status != "ok" or stall is None:
        return status, message
    return "stalled", stall_message(cell, stall, goal_tol)


def stalled_status(cell: Cell, controller: Controller, t: np.ndarray, q: np.ndarray,
                   phi: np.ndarray, status: str, message: str) -> tuple[str, str]:
    """Return a logged run's status and message with the stall applied.

    What the simulators call beside :func:`coavoid.sim.limits.joint_limit_status`
    (before it: ``joint_limit`` wins).

    Args:
        cell: The cell.
        controller: The controller that ran (its ``q_goal`` and ``goal_tol``).
        t: Sample times [s], ``(T,)``.
        q: Joint angles [rad], ``(T, N)``.
        phi: Pair distances [m], ``(T, P)``.
        status: The run's status so far.
        message: Its message.

    Returns:
        ``(status, message)`` (:func:`stall_outcome`).
    """
    if status != "ok":
        return status, message
    tol = controller.goal_tol
    stall = run_stall(cell, t, goal_error(q, controller.q_goal), phi, tol)
    return stall_outcome(cell, status, message, stall, tol)
