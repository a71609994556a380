"""The log of a run, as every simulator returns it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from coavoid.control.base import Controller
from coavoid.model.cell import Cell
from coavoid.sim.status import DEFAULT_RTOL, FINISHED, STATUSES

__all__ = ["DEFAULT_RTOL", "FINISHED", "STATUSES", "SimulationResult"]


@dataclass
class SimulationResult:
    """The log of a run: one row per sample (every ``dt``), plus the status.

    Arrays: ``t`` (T,), ``q``, ``qd``, ``u`` (T, N), ``u_a``, ``u_eps`` (T, N),
    ``phi``, ``phidot``, ``W`` (T, P), ``V``, ``Vdot`` (T,), ``eps_amp`` (T, A).
    ``step_times_us`` holds the wall time of the logged controller evaluations.
    Here T is the number of samples, N the stacked joint count of the cell, P its pair
    count and A its arm count.

    Attributes:
        cell: The simulated cell.
        controller: The controller that ran (its ``q_goal`` is the goal of the metrics).
        t: Sample times [s], ``(T,)``.
        q: Joint angles [rad], ``(T, N)``.
        qd: Joint rates [rad/s], ``(T, N)``.
        u: Commanded torque without gravity compensation [N m], ``(T, N)``.
        u_o: Tracking torque [N m], ``(T, N)``.
        u_a: Avoidance torque [N m], ``(T, N)``.
        u_eps: Deadlock perturbation torque [N m], ``(T, N)``.
        phi: Pair distances [m], ``(T, P)``.
        phidot: Pair distance rates [m/s], ``(T, P)``.
        W: Avoidance weights per pair, ``(T, P)``.
        V: Lyapunov certificate ``V`` (see ``docs/math.md``, Certificate), ``(T,)``.
        Vdot: Its exact time derivative, ``(T,)``.
        eps_amp: Perturbation amplitude per arm, ``(T, A)``.
        status: One of :data:`STATUSES`.
        message: A one-line human-readable account of how the run ended.
        integrator: ``"rk4"`` or ``"adaptive"``.
        dt: The log interval (and the RK4 step) [s].
        duration: The requested duration [s] (``t[-1]`` is smaller when the run stopped
            early).
        step_times_us: Wall time of each logged controller evaluation [us].
        wall_time_s: Wall time of the whole run [s].
        events: ``(t, label)`` of the events of the run: goal switches of the
            supervisor (``detour...``, ``yield...``), switches of the event-locating
            integrator (``switch...``), the status that ended the run.
        n_rhs: Number of right-hand-side evaluations of the closed loop.
        located_min: ``(P, 2)``: per pair, the smallest ``phi`` located between samples
            [m] and its time [s] (``nan``: none located; see ``docs/math.md``,
            Integration); ``None``: the simulator locates nothing between samples.
        rtol: The run's relative integration tolerance (that of the certificate check).
        simulator: The engine that ran it: ``"reference"`` (the Python loop of
            :func:`coavoid.sim.simulate.simulate`, or the MuJoCo plant) or ``"compiled"``
            (:mod:`coavoid.sim.engine`).
    """

    cell: Cell
    controller: Controller
    t: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    u: np.ndarray
    u_o: np.ndarray
    u_a: np.ndarray
    u_eps: np.ndarray
    phi: np.ndarray
    phidot: np.ndarray
    W: np.ndarray
    V: np.ndarray
    Vdot: np.ndarray
    eps_amp: np.ndarray
    status: str
    message: str
    integrator: str
    dt: float
    duration: float
    step_times_us: np.ndarray
    wall_time_s: float
    events: list[tuple[float, str]] = field(default_factory=list)
    n_rhs: int = 0
    located_min: np.ndarray | None = None
    rtol: float = DEFAULT_RTOL
    simulator: str = "reference"

    def metrics(self) -> dict[str, Any]:
        """Return the run's metrics, the contract keys of ``docs/formats.md`` first.

        Returns:
            :func:`coavoid.sim.metrics.compute_metrics` of this result.
        """
        from coavoid.sim.metrics import compute_metrics

        return compute_metrics(self)
