"""The arms' limits read off a run: position-limit status, torque and velocity ratios.

Nothing in the model or the plants enforces an arm's limits (:mod:`coavoid.model.arms.base`,
Limits); a run is measured against them afterwards, from its log:

* **position limits** (``lower``, ``upper``, finite ones only): the first logged sample
  where a joint is outside ``[lower - tol, upper + tol]``, ``tol`` =
  :data:`JOINT_LIMIT_TOL`, gives the run the status ``joint_limit``
  (:func:`joint_limit_status`; the run itself is not cut short, so its other metrics
  cover the whole run);
* **effort limits**: :func:`torque_ratio`, ``max |τ_j| / effort_limit_j`` over the joints
  with a finite limit and all samples, ``τ = u + G(q)`` the torque the actuators apply
  (the plants compensate gravity always: ``u* = u + G``, ``docs/math.md``, Plant);
* **velocity limits**: the same ratio of ``|qd_j|`` to ``velocity_limit_j``.

A ratio is ``None`` when no joint has a finite limit (and when it is not finite: a
diverged run's log).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from coavoid.model.cell import Cell
from coavoid.sim.status import FINISHED

__all__ = ["JOINT_LIMIT_TOL", "first_joint_limit", "gravity_torques",
           "joint_limit_message", "joint_limit_outcome", "joint_limit_status",
           "torque_ratio"]

JOINT_LIMIT_TOL = 1e-9
"""How far [rad] a joint may be outside its position range before it counts as outside
(the rounding of a run that starts or ends on a limit)."""

def first_joint_limit(q: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                      tol: float = JOINT_LIMIT_TOL) -> tuple[int, int] | None:
    """Return the first sample and joint outside its position range.

    .. math::

        k* = min { k : ∃ j, q_kj < lower_j − tol  or  q_kj > upper_j + tol }

    (infinite limits never count; a non-finite ``q`` is not outside: that is a diverged
    run).  The joint is the first (lowest index) one outside at that sample.

    Args:
        q: Joint angles [rad], ``(T, N)``.
        lower: Lower limits [rad], ``(N,)`` (``-inf``: none).
        upper: Upper limits [rad], ``(N,)`` (``inf``: none).
        tol: Tolerance [rad].

    Returns:
        ``(sample, joint)``, or ``None`` when every sample is within the limits.
    """
    q = np.asarray(q, dtype=float)
    if q.size == 0 or not (np.any(np.isfinite(lower)) or np.any(np.isfinite(upper))):
        return None
    with np.errstate(invalid="ignore"):
        out = (q < lower - tol) | (q > upper + tol)
    rows = np.flatnonzero(out.any(axis=1))
    if not rows.size:
        return None
    k = int(rows[0])
    return k, int(np.flatnonzero(out[k])[0])


def joint_limit_message(cell: Cell, t: float, joint: int, value: float) -> str:
    """Return the message of a ``joint_limit`` run.

    Args:
        cell: The cell.
        t: The time of the first sample outside [s].
        joint: The stacked joint index.
        value: Its angle there [rad].

    Returns:
        One line naming the joint, its angle, its range and the time.
    """
    lo, hi = cell.stacked_limits("lower")[joint], cell.stacked_limits("upper")[joint]
    return (f"joint {cell.joint_labels()[joint]} reached q = {value:.6g} rad outside its "
            f"range [{lo:.6g}, {hi:.6g}] rad at t = {t:.4f} s")


def _end_time(status: str, events: Sequence[tuple[float, str]], t_last: float) -> float:
    """The time of the event that ended a run with ``status`` (its last sample if none)."""
    times = [t_ev for t_ev, lab in events if lab == status]
    return float(times[0]) if times else t_last


def joint_limit_status(cell: Cell, t: np.ndarray, q: np.ndarray, status: str,
                       message: str, events: list[tuple[float, str]]
                       ) -> tuple[str, str, list[tuple[float, str]]]:
    """Return a run's status, message and events with its position limits applied.

    With ``t_j`` the first sample outside a position range (:func:`first_joint_limit`)
    and ``t_e`` the time of the event that ended the run (its ``(t, status)`` event, else
    its last sample), the status becomes ``joint_limit`` as :func:`joint_limit_outcome`
    decides, and a ``(t_j, "joint_limit")`` event is added in time order.

    Args:
        cell: The cell (its arms' ``lower`` and ``upper``).
        t: Sample times [s], ``(T,)``.
        q: Joint angles [rad], ``(T, N)``.
        status: The run's status without position limits.
        message: Its message.
        events: Its events.

    Returns:
        ``(status, message, events)``, unchanged when no joint left its range (or the
            event that ended the run wins).
    """
    hit = first_joint_limit(q, cell.stacked_limits("lower"), cell.stacked_limits("upper"))
    if hit is None:
        return status, message, events
    k, j = hit
    t_j = float(t[k])
    t_e = _end_time(status, events, float(t[-1]))
    out = joint_limit_outcome(cell, status, t_j, j, float(q[k, j]), t_e)
    if out is None:
        return status, message, events
    new = sorted([*events, (t_j, "joint_limit")], key=lambda e: e[0])
    return out[0], out[1], new


def joint_limit_outcome(cell: Cell, status: str, t_j: float, joint: int, value: float,
                        t_end: float) -> tuple[str, str] | None:
    """Return the status and message of a run whose joint left its range, or ``None``.

    The precedence (``sim/status.py``, ``joint_limit``): the status becomes
    ``joint_limit`` when the run finished (``ok``, ``uncertified``, ``stalled``: the
    statuses of :data:`~coavoid.sim.status.FINISHED`), and otherwise when
    the limit came strictly before the event that ended the run, ``t_j < t_end``: a
    ``collision`` at or before the limit wins (it is the more severe), and of
    ``diverged``, ``timeout`` and ``infeasible`` the earlier event wins (at the same
    sample, the status that ended the run).

    Args:
        cell: The cell.
        status: The run's status without position limits.
        t_j: The first sample outside [s].
        joint: Its joint (stacked index).
        value: Its angle there [rad].
        t_end: The time of the event that ended the run [s] (unused when it finished).

    Returns:
        ``("joint_limit", message)``, or ``None`` when the status stays.
    """
    text = joint_limit_message(cell, t_j, joint, value)
    if status in FINISHED:
        return "joint_limit", text
    if not t_j < t_end:
        return None
    return "joint_limit", f"{text}; then {status} at t = {t_end:.4f} s"


def gravity_torques(cell: Cell, q: np.ndarray) -> np.ndarray:
    """Return ``G(q)`` of every arm of ``cell`` at every sample, stacked.

    Args:
        cell: The cell whose arms' :meth:`~coavoid.model.arms.base.Arm.gravity_path`
            give it (the controller's: the compensation the run applied).
        q: Joint angles [rad], ``(T, N)``; rows that are not finite give NaN.

    Returns:
        ``G`` [N m], ``(T, N)``.
    """
    q = np.asarray(q, dtype=float)
    out = np.full(q.shape, np.nan)
    good = np.all(np.isfinite(q), axis=1)
    if not good.any():
        return out
    for arm, sl in zip(cell.arms, cell.slices, strict=True):
        out[good, sl] = arm.gravity_path(np.ascontiguousarray(q[good, sl]))
    return out


def torque_ratio(values: np.ndarray, limits: np.ndarray) -> float | None:
    """Return ``max_{k, j} |values_kj| / limits_j`` over the joints with a finite limit.

    Args:
        values: Torques [N m] or speeds [rad/s], ``(T, N)``.
        limits: The limits, ``(N,)``, ``> 0`` (``inf``: none).

    Returns:
        The ratio, or ``None`` when no joint has a finite limit, there are no samples,
            or the ratio is not finite (a NaN in the log).
    """
    values = np.asarray(values, dtype=float)
    finite = np.isfinite(limits)
    if not finite.any() or values.shape[0] == 0:
        return None
    r = float(np.max(np.abs(values[:, finite]) / limits[finite]))
    return r if math.isfinite(r) else None
