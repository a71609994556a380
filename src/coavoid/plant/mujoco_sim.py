"""A run of a coavoid controller on the MuJoCo plant of its cell (see ``docs/mujoco.md``).

The loop mirrors the fixed-step RK4 loop of :func:`coavoid.sim.simulate.simulate` with a
control period, with MuJoCo as the plant:

1. read MuJoCo's ``qpos``/``qvel`` and map them to coavoid's stacked ``(q, qd)``;
2. compute the :class:`~coavoid.model.cell.State` from the controller's own cell (its
   Pinocchio or analytic model: ``M``, ``G``, kinematics, ``phi``) and, at a control
   instant, evaluate the controller and its supervisor (detours), exactly as the
   reference does; between instants the output is held;
3. measure the plant at that state: MuJoCo's contacts between different arms and
   MuJoCo's own distance between the two primitives of every cell pair;
4. log, check the status (the reference's rule: ``collision`` when the controller's
   ``phi <= r``, ``diverged``, ``infeasible``, ``timeout``; MuJoCo contacts are counted,
   they do not stop the run);
5. apply the joint torque ``u + G`` through ``qfrc_applied`` and take one ``mj_step`` of
   ``dt``.  ``u`` is held over the control period (zero-order hold).  ``G`` comes from
   the *controller's* model, never from MuJoCo's, so that a model mismatch shows:

   * ``gravity_compensation = "continuous"`` (default): ``G(q)`` at the state of every
     stage of MuJoCo's integrator (through ``mjcb_control``), the plant convention of
     the reference simulator (``docs/math.md``, Plant: ``u* = u + G(q)``, so that with a perfect
     model gravity cancels exactly and only ``u`` is held);
   * ``"held"``: ``G(q)`` of the control instant, held with ``u``, as a digital
     controller that sends ``u + G`` once per period would.

The controller's internal states advance by ``dt * zdot`` per step with ``zdot`` held,
as under the reference's held torque.  A control period of 0 means ``dt``: MuJoCo cannot
evaluate a controller with internal states inside its own integrator stages, so the
continuous-time controller of the reference has no MuJoCo counterpart.

Robustness (``docs/mujoco.md``; see :func:`simulate_mujoco`): the controller's model may differ
from the plant's (pass the true plant as ``plant=``), a vanishing :class:`Disturbance`
torque acts at the plant, the actuators saturate (``torque_limit``), the controller reads
a noisy state (``noise_q``, ``noise_qd``, seeded) and its torque may arrive whole control
periods late (``delay_periods``).

Logging: one sample per MuJoCo step ``dt``, as the reference.  The result is a
:class:`MujocoResult`, a :class:`~coavoid.sim.simulate.SimulationResult` (so
:func:`coavoid.sim.metrics.compute_metrics` and the plots work unchanged) with the plant's
measurements added (see there).
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import mujoco
import numpy as np

from coavoid.control.base import Controller, ControlOutput, supervisor_changed
from coavoid.control.options import GRAVITY_COMPENSATIONS
from coavoid.errors import InputError
from coavoid.model.cell import Cell, State
from coavoid.plant.mujoco_model import JointMap, compose, mujoco_warnings
from coavoid.sim.limits import joint_limit_status, torque_ratio
from coavoid.sim.liveness import stalled_status
from coavoid.sim.result import DEFAULT_RTOL
from coavoid.sim.simulate import (
    RunLog,
    SimulationResult,
    between_message,
    between_samples,
    check_run,
    check_step,
    period_steps,
)

__all__ = ["GRAVITY_COMPENSATIONS", "MUJOCO_INTEGRATORS", "Disturbance", "MujocoResult",
           "PlantProbe", "simulate_mujoco"]

MUJOCO_INTEGRATORS: dict[str, Any] = {
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
}
"""MuJoCo integrators by name (case-insensitive); RK4 for agreement with the reference."""


_STAGES = {"rk4": 4}
"""Dynamics evaluations per MuJoCo step (1 for the others)."""

_BAD = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
        mujoco.mjtWarning.mjWARN_BADQACC)
"""MuJoCo warnings after which it resets the state: the run has diverged."""

CONTACT_LOG_LIMIT = 1000
"""At most this many contact events are kept in :attr:`MujocoResult.plant_contact_log`."""


@dataclass
class MujocoResult(SimulationResult):
    """A :class:`~coavoid.sim.simulate.SimulationResult` of a MuJoCo run, with plant measurements.

    ``T`` samples, ``P`` cell pairs, ``n`` stacked joints.  The controller's own ``u``
    (what it commanded from what it measured) stays in ``u``.  :meth:`plant_metrics`
    returns the totals as a JSON-ready dict.

    Attributes:
        plant_gap: ``(T, P)`` MuJoCo's signed surface distance (``mj_geomDistance``)
            [m] between the geoms of the two primitives of each pair, the minimum over
            their geom pairs (negative: penetration).
        plant_phi: ``(T, P)`` ``plant_gap + pair_offset`` [m], MuJoCo's measurement of
            the controller's ``phi``.  End-effector pairs: the spheres of radius ``r/2``
            make ``plant_gap = phi - r``, so ``plant_phi`` is MuJoCo's end-effector
            distance; planar capsules are the controller's own capsules, so
            ``plant_phi`` is their distance; URDF bodies are MuJoCo's collision meshes
            (convex hulls), which the controller's capsules enclose, so there
            ``plant_phi >= phi`` up to the sampling of curved primitives.  Values are
            exact up to ``plant_distance_cutoff`` (per pair, on the ``phi`` scale) and
            above it only a lower bound that is itself above the cutoff (bounding
            spheres, and MuJoCo's ``distmax``).
        plant_ncontacts: ``(T,)`` MuJoCo contacts between different arms at that state,
            counted as distinct geom pairs in contact (a mesh pair touching at several
            points counts once).
        plant_contacts: Number of (step, geom pair) contacts between different arms over
            the run (the sum of ``plant_ncontacts``).
        plant_contact_steps: Number of samples with any such contact.
        plant_first_contact: Time of the first contact [s] (``None``: none).
        plant_self_contacts: The same count as ``plant_contacts`` within one arm (only
            with ``self_collision``).
        plant_min_distance: Smallest ``plant_phi`` over the run and pairs [m]
            (comparable with the ``min_distance`` metric).
        plant_t_min_distance: Time of ``plant_min_distance`` [s].
        plant_min_gap: Smallest ``plant_gap`` [m].
        plant_contact_log: The first contact events (at most ``CONTACT_LOG_LIMIT``) as
            ``(t, geom 1, geom 2, dist)``.
        plant_warnings: What MuJoCo warned about during the run (collected, not printed).
        plant_distance_cutoff: ``(P,)`` the cutoff on the ``phi`` scale [m] above which
            ``plant_phi`` is a lower bound.
        control_period: The controller's period [s] (0: ``dt``).
        gravity_compensation: ``"continuous"`` or ``"held"``.
        mujoco_integrator: MuJoCo's integrator by name.
        plant_torque: ``(T, n)`` the joint torque [N m] applied over the step that
            starts at each sample, evaluated at the sample's state (``u + G`` after the
            delay and the saturation, without the disturbance).
        plant_torque_limit: ``(n,)`` the saturation limits [N m] (``inf``: none).
        plant_saturated: ``(T, n)`` marks the joints at their limit.
        model: The ``mujoco.MjModel`` of the run.
        joint_map: Its :class:`~coavoid.plant.mujoco_model.JointMap`.
    """

    plant_gap: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    plant_phi: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    plant_ncontacts: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    plant_contacts: int = 0
    plant_contact_steps: int = 0
    plant_first_contact: float | None = None
    plant_self_contacts: int = 0
    plant_min_distance: float | None = None
    plant_t_min_distance: float | None = None
    plant_min_gap: float | None = None
    plant_contact_log: list[tuple[float, str, str, float]] = field(default_factory=list)
    plant_warnings: list[str] = field(default_factory=list)
    plant_distance_cutoff: np.ndarray = field(default_factory=lambda: np.zeros(0))
    control_period: float = 0.0
    gravity_compensation: str = "continuous"
    mujoco_integrator: str = "rk4"
    plant_torque: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    plant_torque_limit: np.ndarray = field(default_factory=lambda: np.zeros(0))
    plant_saturated: np.ndarray = field(default_factory=lambda: np.zeros((0, 0), dtype=bool))
    model: Any = field(default=None, repr=False)
    joint_map: JointMap | None = field(default=None, repr=False)

    def plant_metrics(self) -> dict[str, Any]:
        """Return the plant's totals, keys prefixed ``plant_`` (to merge into ``metrics.json``).

        Returns:
            A JSON-ready dict: ``plant`` (``"mujoco"``), the contact counts, the minimum
                distance and gap [m] and their time [s], the integrator, control period [s]
                and gravity compensation, ``plant_max_torque`` [N m] (``None`` if not
                finite), ``plant_max_torque_ratio`` (``max |plant_torque_j| /
                effort_limit_j`` over the joints with a finite effort limit of the plant's
                cell and the samples: the torque actually applied, after the delay and
                the saturation; ``None`` without such a joint or when not finite),
                ``plant_saturation_fraction`` (share of samples with a saturated joint) and
                ``plant_warnings``.
        """
        return {
            "plant": "mujoco",
            "plant_contacts": int(self.plant_contacts),
            "plant_contact_steps": int(self.plant_contact_steps),
            "plant_first_contact": self.plant_first_contact,
            "plant_self_contacts": int(self.plant_self_contacts),
            "plant_min_distance": self.plant_min_distance,
            "plant_t_min_distance": self.plant_t_min_distance,
            "plant_min_gap": self.plant_min_gap,
            "plant_integrator": self.mujoco_integrator,
            "plant_control_period": self.control_period,
            "plant_gravity_compensation": self.gravity_compensation,
            "plant_max_torque": float(np.max(np.abs(self.plant_torque)))
            if self.plant_torque.size and np.all(np.isfinite(self.plant_torque)) else None,
            "plant_max_torque_ratio": torque_ratio(
                self.plant_torque, self.cell.stacked_limits("effort_limit"))
            if self.plant_torque.size else None,
            "plant_saturation_fraction": float(np.mean(np.any(self.plant_saturated, axis=1)))
            if self.plant_saturated.size else 0.0,
            "plant_warnings": list(self.plant_warnings),
        }


class PlantProbe:
    """MuJoCo's contacts and pair distances at the current state of ``data``.

    Call :meth:`measure` after the position stage (``mj_fwdPosition``).  Distances use a
    bounding-sphere broad phase: a geom pair whose bounding spheres are farther apart
    than the cutoff gets that lower bound instead of a call to ``mj_geomDistance``.

    Args:
        model: The composed ``mujoco.MjModel``.
        jmap: Its :class:`~coavoid.plant.mujoco_model.JointMap`.
        cutoff: Per pair, the distance on the ``phi`` scale [m] up to which distances are
            exact, shape ``(n_pairs,)``.
    """

    def __init__(self, model: mujoco.MjModel, jmap: JointMap, cutoff: np.ndarray) -> None:
        self.model = model
        self.jmap = jmap
        rows, g1, g2 = [], [], []
        for k, (gi, gj) in enumerate(jmap.pair_geoms):
            for a in gi:
                for b in gj:
                    rows.append(k)
                    g1.append(int(a))
                    g2.append(int(b))
        self.rows = np.array(rows, dtype=np.int64)
        self.g1 = np.array(g1, dtype=np.int64)
        self.g2 = np.array(g2, dtype=np.int64)
        self.n_pairs = len(jmap.pair_geoms)
        self.cutoff_gap = np.asarray(cutoff, dtype=float) - jmap.pair_offset
        self.entry_cut = self.cutoff_gap[self.rows] if self.rows.size else np.zeros(0)
        self.rb = model.geom_rbound[self.g1] + model.geom_rbound[self.g2] if self.rows.size \
            else np.zeros(0)
        self.geom_arm = jmap.geom_arm

    def gaps(self, data: mujoco.MjData) -> np.ndarray:
        """Return, per pair, MuJoCo's surface distance (exact up to the cutoff).

        Args:
            data: The ``mujoco.MjData`` after the position stage.

        Returns:
            The minimum surface distance over each pair's geom pairs [m], shape
                ``(n_pairs,)`` (``inf`` for a pair without geoms).
        """
        out = np.full(self.n_pairs, np.inf)
        if not self.rows.size:
            return out
        xpos = data.geom_xpos
        lb = np.linalg.norm(xpos[self.g1] - xpos[self.g2], axis=1) - self.rb
        val = lb.copy()
        near = np.nonzero(lb <= self.entry_cut)[0]
        m, g1, g2, cut = self.model, self.g1, self.g2, self.entry_cut
        for e in near.tolist():
            distmax = float(cut[e]) if math.isfinite(cut[e]) else 1e9
            val[e] = mujoco.mj_geomDistance(m, data, int(g1[e]), int(g2[e]), distmax, None)
        np.minimum.at(out, self.rows, val)
        return out

    def contacts(self, data: mujoco.MjData) -> tuple[list[tuple[int, int, float]], int]:
        """Return the geom pairs in contact between arms, and the count within one arm.

        Args:
            data: The ``mujoco.MjData`` after collision detection.

        Returns:
            ``(inter, n_self)``: the distinct geom pairs in contact between different arms
                as ``(g1, g2, dist)`` (``dist`` [m], the smallest over their contacts), and
                the number of distinct geom pairs in contact within one arm.
        """
        n = data.ncon
        if n == 0:
            return [], 0
        geoms = data.contact.geom[:n]
        dist = data.contact.dist[:n]
        arm1 = self.geom_arm[geoms[:, 0]]
        arm2 = self.geom_arm[geoms[:, 1]]
        inter: dict[tuple[int, int], float] = {}
        same: set[tuple[int, int]] = set()
        for c in range(n):
            a, b = int(arm1[c]), int(arm2[c])
            key = (int(min(geoms[c])), int(max(geoms[c])))
            if a >= 0 and b >= 0 and a != b:
                inter[key] = min(inter.get(key, np.inf), float(dist[c]))
            elif a >= 0 and a == b:
                same.add(key)
        return [(g1, g2, d) for (g1, g2), d in inter.items()], len(same)


def _gravity_function(cell: Cell) -> Callable[[np.ndarray], np.ndarray]:
    """Return ``q -> G(q)`` (stacked) from the arms of the controller's cell."""
    arms = cell.arms
    slices = cell.slices
    n = cell.n_dof

    def gravity(q: np.ndarray) -> np.ndarray:
        G = np.empty(n)
        for arm, sl in zip(arms, slices, strict=True):
            G[sl] = arm.gravity_vector(q[sl])
        return G

    return gravity


def _period_steps(control_period: float, dt: float) -> int:
    return period_steps(control_period, dt) if control_period else 1


@dataclass(frozen=True)
class Disturbance:
    """A bounded joint torque [N m] that vanishes in time, added at the plant.

    .. math::

        d_j(t) = A exp(-t/tau) sin(2 pi f t + 2 pi j/n)

    on stacked joint ``j`` of ``n`` (the phases spread the joints apart), so
    ``|d_j(t)| <= A exp(-t/tau)`` and the norm over the ``m_i`` joints of arm ``i`` is at
    most ``A sqrt(m_i)``: the robust term's ``rho_i >= A sqrt(m_i)`` dominates it (see
    ``docs/math.md``, Certificate).  ``tau = inf`` is a persistent disturbance.  It does
    not vanish at ``qd = 0`` (``docs/math.md``, Plant, asks that of ``d``, as the
    paper's eq. 1 does); it vanishes as ``t`` grows.

    Attributes:
        amplitude: ``A`` [N m], finite and >= 0.
        tau: Decay time [s], > 0 (``inf``: persistent).
        freq: Frequency ``f`` [Hz], finite and > 0.

    Raises:
        InputError: An attribute out of range (at construction).
    """

    amplitude: float
    tau: float = math.inf
    freq: float = 1.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.amplitude) and self.amplitude >= 0 and self.tau > 0
                and math.isfinite(self.freq) and self.freq > 0):
            raise InputError("disturbance: amplitude must be finite and >= 0, tau > 0 "
                             "(inf: persistent), freq finite and > 0")

    def __call__(self, t: float, n: int) -> np.ndarray:
        """Return ``d(t)``, stacked over ``n`` joints.

        Args:
            t: Time [s].
            n: Number of stacked joints.

        Returns:
            The disturbance torques [N m], shape ``(n,)``.
        """
        decay = math.exp(-t / self.tau) if math.isfinite(self.tau) else 1.0
        phase = 2.0 * math.pi * (self.freq * t + np.arange(n) / n)
        return self.amplitude * decay * np.sin(phase)


@dataclass(frozen=True)
class _Robust:
    """The plant's departures from the ideal, as :func:`simulate_mujoco` applies them."""

    disturbance: Disturbance | None
    limit: np.ndarray  # (n,), inf: none
    noise_q: float
    noise_qd: float
    noise_seed: int
    delay: int
    grace: float  # continue this long after the controller's first phi <= r

    @property
    def limited(self) -> bool:
        return bool(np.any(np.isfinite(self.limit)))

    @property
    def noisy(self) -> bool:
        return self.noise_q > 0.0 or self.noise_qd > 0.0


def simulate_mujoco(
    cell: Cell,
    controller: Controller,
    q0: np.ndarray,
    qd0: np.ndarray | None = None,
    *,
    duration: float,
    dt: float,
    control_period: float = 0.0,
    integrator: str = "rk4",
    gravity_compensation: str = "continuous",
    stop_on_collision: bool = True,
    continue_after_collision: float = 0.0,
    wall_time_limit: float = 600.0,
    distance_cutoff: float | Sequence[float] | None = None,
    plant: tuple[mujoco.MjModel, JointMap] | None = None,
    r_spheres: float | Sequence[float] | None = None,
    joint_limits: bool = False,
    self_collision: bool = False,
    disturbance: Disturbance | None = None,
    torque_limit: float | Sequence[float] | np.ndarray = math.inf,
    noise_q: float = 0.0,
    noise_qd: float = 0.0,
    noise_seed: int = 0,
    delay_periods: int = 0,
    lyapunov_divergence: bool = True,
) -> MujocoResult:
    """Run ``controller`` (built for ``cell``) on the MuJoCo plant of ``cell``.

    The robustness settings (``disturbance``, ``torque_limit``, ``noise_q``,
    ``noise_qd``, ``delay_periods``) are all off by default.

    The log's controller quantities (``u``, ``W``, ``V``, ...) are the controller's own
    output at its latest instant, computed from what it measured; what the actuators
    applied (after delay and saturation, before the disturbance) is ``plant_torque``.

    Args:
        cell: The controller's cell (its model of the arms and pairs).
        controller: The controller, built for ``cell``.
        q0: Initial stacked joint angles [rad], shape ``(n,)``.
        qd0: Initial stacked joint velocities [rad/s], shape ``(n,)``; ``None``: zero.
        duration: Simulated time [s].
        dt: MuJoCo's time step and the log interval [s].
        control_period: The controller's period [s], a multiple of ``dt`` (0: ``dt``);
            its torque is held in between.
        integrator: MuJoCo's integrator: ``"rk4"``, ``"implicitfast"``, ``"implicit"``
            or ``"euler"`` (case-insensitive).
        gravity_compensation: ``"continuous"`` or ``"held"`` (see the module docstring).
        stop_on_collision: ``False`` is ``continue_after_collision = inf`` (run to the
            end).
        continue_after_collision: Keep running this long [s] after the controller's
            first ``phi <= r`` (the status is still ``collision``), so that MuJoCo's
            contacts show what happens next.
        wall_time_limit: Wall-clock budget [s]; beyond it the status is ``timeout``.
        distance_cutoff: On the ``phi`` scale [m], one value or one per pair (``None``:
            each pair's ``R``; ``inf``: always exact): plant distances above it are lower
            bounds.
        plant: A prebuilt ``(MjModel, JointMap)`` (e.g. of a cell with the true masses
            when ``cell`` is the controller's wrong model; its ``opt.timestep`` and
            ``opt.integrator`` are overwritten); otherwise
            :func:`~coavoid.plant.mujoco_model.compose` builds it from ``cell`` with
            ``r_spheres``, ``joint_limits`` and ``self_collision``.
        r_spheres: End-effector sphere radii [m] for
            :func:`~coavoid.plant.mujoco_model.compose`.
        joint_limits: Keep URDF joint ranges as MuJoCo limits (for ``compose``).
        self_collision: Make the cell's self-collision pairs contact pairs (for
            ``compose``).
        disturbance: A :class:`Disturbance` torque added at the plant.
        torque_limit: Actuator saturation [N m], one value or one per stacked joint
            (``inf``: none): the joint torque ``u + G`` is clipped to
            ``[-limit, limit]`` (at every integrator stage under continuous gravity
            compensation) before the disturbance is added.
        noise_q: Standard deviation [rad] of Gaussian noise on the joint angles the
            controller reads at each control instant (its cell's ``State``, its
            supervisor); the log, the status checks and MuJoCo's measurements keep the
            true state.
        noise_qd: The same for the joint velocities [rad/s].
        noise_seed: Seed of ``numpy.random.default_rng`` for the noise.
        delay_periods: The torque computed at a control instant is applied this many
            control periods later; until the first one arrives the plant gets ``u = 0``
            (gravity compensation only).  Continuous gravity compensation stays at the
            current true state (a local loop of the plant, like the robot's own); with
            ``"held"`` the whole command ``u + G`` of the measured state is delayed.
        lyapunov_divergence: ``False`` drops the reference's test "V grew tenfold: the
            integration is unstable".  V never rises on the ideal plant, but under the
            robustness settings it may rise for real (the certificate assumes the
            controller's model, no disturbance beyond ``rho``, unlimited torque, the
            true state, no delay), so a perturbed run is stopped as diverged only when
            MuJoCo's own state blows up (non-finite, or its bad qpos/qvel/qacc
            warnings).

    Returns:
        The :class:`MujocoResult` of the run, one sample per ``dt``.

    Raises:
        InputError: An unknown integrator or gravity compensation; a prebuilt ``plant``
            whose joints or pairs do not match ``cell``; a robustness argument out of
            range (``continue_after_collision < 0``, ``torque_limit <= 0`` or of the
            wrong length, negative or non-finite noise, a negative or non-integer seed
            or delay); or, as in :func:`~coavoid.sim.simulate.simulate`, a bad initial
            state, duration, step or control period, or a controller built for another
            cell.
    """
    key = integrator.lower()
    if key not in MUJOCO_INTEGRATORS:
        raise InputError(f"unknown MuJoCo integrator {integrator!r}; valid: "
                         f"{', '.join(MUJOCO_INTEGRATORS)}")
    if gravity_compensation not in GRAVITY_COMPENSATIONS:
        raise InputError(f"unknown gravity_compensation {gravity_compensation!r}; valid: "
                         f"{', '.join(GRAVITY_COMPENSATIONS)}")
    q0, qd0 = check_run(cell, controller, q0, qd0, duration, dt)
    n = cell.n_dof
    hold = _period_steps(control_period, dt)
    robust = _robust_settings(n, stop_on_collision, continue_after_collision, disturbance,
                              torque_limit, noise_q, noise_qd, noise_seed, delay_periods)
    if plant is None:
        model, jmap = compose(cell, r_spheres=r_spheres, joint_limits=joint_limits,
                              self_collision=self_collision)
    else:
        model, jmap = plant
        if jmap.n_dof != n or len(jmap.pair_geoms) != cell.n_pairs:
            raise InputError(f"plant: its joint map has {jmap.n_dof} joints and "
                             f"{len(jmap.pair_geoms)} pairs, the cell {n} and {cell.n_pairs}")
    model.opt.timestep = dt
    model.opt.integrator = MUJOCO_INTEGRATORS[key]
    cutoff = (cell.R.copy() if distance_cutoff is None
              else np.broadcast_to(np.asarray(distance_cutoff, dtype=float),
                                   (cell.n_pairs,)).copy())
    probe = PlantProbe(model, jmap, cutoff)
    data = mujoco.MjData(model)
    jmap.set_state(data, q0, qd0)
    jmap.prepare(data)
    gravity = _gravity_function(cell)
    n_steps = int(round(duration / dt))
    log = RunLog(n_steps + 1, n, cell.n_pairs, cell.n_arms)
    located = np.full((cell.n_pairs, 2), np.nan)  # minima between samples (per pair)
    gap_log = np.empty((n_steps + 1, cell.n_pairs))
    ncon_log = np.zeros(n_steps + 1, dtype=np.int64)
    torque_log = np.empty((n_steps + 1, n))
    contact_log: list[tuple[float, str, str, float]] = []
    counters = {"self": 0}
    step_times: list[float] = []
    torque = np.zeros(n)  # the applied u (continuous) or u + G (held), before saturation
    failure: list[BaseException] = []
    continuous = gravity_compensation == "continuous"
    limit = robust.limit
    limited = robust.limited
    dist = robust.disturbance

    def control_callback(m: mujoco.MjModel, d: mujoco.MjData) -> None:
        try:
            f = torque + gravity(d.qpos[jmap.qpos]) if continuous else torque.copy()
            if limited:
                np.clip(f, -limit, limit, out=f)
            if dist is not None:
                f += dist(float(d.time), n)
            d.qfrc_applied[jmap.dof] = f
        except Exception as exc:  # noqa: BLE001 - reported after the step
            failure.append(exc)
            d.qfrc_applied[jmap.dof] = np.nan

    use_callback = continuous or dist is not None
    previous = mujoco.get_mjcb_control()
    if use_callback:
        mujoco.set_mjcb_control(control_callback)
    start = time.perf_counter()
    try:
        with mujoco_warnings() as warned:
            status, message, events, n_done = _loop(
                cell, controller, model, data, jmap, probe, log, gap_log, ncon_log,
                torque_log, contact_log, counters, step_times, torque, continuous,
                use_callback, robust, hold, dt, n_steps, start, wall_time_limit, failure, qd0,
                lyapunov_divergence, located, q0)
    finally:
        mujoco.set_mjcb_control(previous)
    if warned and status == "diverged":
        message = f"{message}: {warned[0]}"
    wall = time.perf_counter() - start
    arrs: dict[str, Any] = log.arrays()
    status, message = stalled_status(cell, controller, arrs["t"], arrs["q"], arrs["phi"], status,
                                     message)
    status, message, events = joint_limit_status(cell, arrs["t"], arrs["q"], status, message,
                                                 events)
    k = log.k
    gap = gap_log[:k]
    ncon = ncon_log[:k]
    applied = torque_log[:k]
    phi_plant = gap + jmap.pair_offset
    total = int(ncon.sum())
    first = np.nonzero(ncon)[0]
    min_phi = t_min = min_gap = None
    if phi_plant.size and np.isfinite(phi_plant).any():
        flat = int(np.nanargmin(phi_plant.min(axis=1)))
        min_phi = float(phi_plant[flat].min())
        t_min = float(arrs["t"][flat])
        min_gap = float(np.nanmin(gap))
    return MujocoResult(
        cell=cell, controller=controller, status=status, message=message,
        integrator=f"mujoco-{key}", dt=dt, duration=duration,
        step_times_us=np.asarray(step_times) * 1e6, wall_time_s=wall, events=events,
        n_rhs=n_done * _STAGES.get(key, 1), located_min=located, rtol=DEFAULT_RTOL, **arrs,
        plant_gap=gap, plant_phi=phi_plant, plant_ncontacts=ncon, plant_contacts=total,
        plant_contact_steps=int(np.count_nonzero(ncon)),
        plant_first_contact=float(arrs["t"][first[0]]) if first.size else None,
        plant_self_contacts=counters["self"], plant_min_distance=min_phi,
        plant_t_min_distance=t_min, plant_min_gap=min_gap, plant_contact_log=contact_log,
        plant_warnings=list(dict.fromkeys(warned)),
        plant_distance_cutoff=cutoff, control_period=hold * dt,
        gravity_compensation=gravity_compensation, mujoco_integrator=key,
        plant_torque=applied, plant_torque_limit=limit,
        plant_saturated=(np.abs(applied) >= limit * (1.0 - 1e-12)) if limited
        else np.zeros(applied.shape, dtype=bool),
        model=model, joint_map=jmap,
    )


def _robust_settings(n: int, stop_on_collision: bool, continue_after_collision: float,
                     disturbance: Disturbance | None,
                     torque_limit: float | Sequence[float] | np.ndarray, noise_q: float,
                     noise_qd: float, noise_seed: int, delay_periods: int) -> _Robust:
    """Check and gather the robustness arguments of :func:`simulate_mujoco`."""
    grace = float(continue_after_collision)
    if not grace >= 0.0:
        raise InputError(f"continue_after_collision must be >= 0 (s), got {grace!r}")
    if not stop_on_collision:
        grace = math.inf
    if disturbance is not None and not isinstance(disturbance, Disturbance):
        raise InputError("disturbance: expected a Disturbance")
    if disturbance is not None and disturbance.amplitude == 0.0:
        disturbance = None
    try:
        limit = np.broadcast_to(np.asarray(torque_limit, dtype=float), (n,)).copy()
    except ValueError:
        raise InputError(f"torque_limit: one value or one per joint ({n})") from None
    if np.any(np.isnan(limit)) or np.any(limit <= 0):
        raise InputError("torque_limit must be > 0 (inf: none)")
    for name, value in (("noise_q", noise_q), ("noise_qd", noise_qd)):
        if not (math.isfinite(value) and value >= 0):
            raise InputError(f"{name} must be finite and >= 0, got {value!r}")
    for name, count in (("noise_seed", noise_seed), ("delay_periods", delay_periods)):
        if isinstance(count, bool) or not isinstance(count, int | np.integer) or count < 0:
            raise InputError(f"{name} must be an integer >= 0, got {count!r}")
    return _Robust(disturbance=disturbance, limit=limit, noise_q=float(noise_q),
                   noise_qd=float(noise_qd), noise_seed=int(noise_seed),
                   delay=int(delay_periods), grace=grace)


def _loop(cell: Cell, controller: Controller, model: mujoco.MjModel, data: mujoco.MjData,
          jmap: JointMap, probe: PlantProbe, log: RunLog, gap_log: np.ndarray,
          ncon_log: np.ndarray, torque_log: np.ndarray,
          contact_log: list[tuple[float, str, str, float]], counters: dict[str, int],
          step_times: list[float], torque: np.ndarray, continuous: bool, use_callback: bool,
          robust: _Robust, hold: int, dt: float, n_steps: int, start: float,
          wall_limit: float, failure: list[BaseException], qd0: np.ndarray,
          lyapunov_divergence: bool, located: np.ndarray, q0: np.ndarray
          ) -> tuple[str, str, list[tuple[float, str]], int]:
    """Run the stepping loop of :func:`simulate_mujoco`.

    Returns the status, its message, the events and the number of MuJoCo steps taken.
    Crossings of ``phi = r`` between samples are located as the reference's
    (:func:`~coavoid.sim.simulate.between_samples`, minima into ``located``).
    """
    events: list[tuple[float, str]] = []
    z = controller.initial_internal(qd0, q0=q0)
    held: ControlOutput | None = None
    v0: float | None = None
    first_hit: tuple[str, str] | None = None
    t_hit = math.inf
    names = [model.geom(g).name for g in range(model.ngeom)]
    n = cell.n_dof
    rng = np.random.default_rng(robust.noise_seed) if robust.noisy else None
    queue: deque[np.ndarray] = deque()
    limit = robust.limit
    st_ctrl: State | None = None
    st_prev: State | None = None
    with np.errstate(all="ignore"):
        for i in range(n_steps + 1):
            t = i * dt
            q, qd = jmap.get_state(data)
            st: State = cell.state(q, qd)
            instant = i % hold == 0
            if instant or held is None:
                if rng is not None:  # what the controller measures
                    q_m = q + robust.noise_q * rng.standard_normal(n) if robust.noise_q > 0 \
                        else q
                    qd_m = qd + robust.noise_qd * rng.standard_normal(n) \
                        if robust.noise_qd > 0 else qd
                    st_ctrl = cell.state(q_m, qd_m)
                else:
                    st_ctrl = st
                t0 = time.perf_counter()
                out = controller(st_ctrl, z)
                step_times.append(time.perf_counter() - t0)
                held = out
            else:
                out = held
            assert st_ctrl is not None
            mujoco.mj_fwdPosition(model, data)
            gap_log[i] = probe.gaps(data)
            touching, same = probe.contacts(data)
            ncon_log[i] = len(touching)
            counters["self"] += same
            for g1, g2, dist in touching:
                if len(contact_log) < CONTACT_LOG_LIMIT:
                    contact_log.append((t, names[g1], names[g2], dist))
            log.add(t, st, out)
            if v0 is None:
                v0 = float(out.V)
            hit = None if st_prev is None else between_samples(cell, st_prev, st, dt, t - dt,
                                                                located)
            st_prev = st
            if hit is not None and first_hit is None:  # before the sample: it came first
                events.append((hit[0], "collision"))
                first_hit = ("collision", between_message(cell, hit, located))
                t_hit = hit[0]
            bad = check_step(st, out, cell, v0 if lyapunov_divergence else None)
            if bad is not None and bad[0] == "diverged" and not np.all(np.isfinite(out.u)) \
                    and np.all(np.isfinite(q)) and np.all(np.isfinite(qd)):
                bad = ("diverged", _nonfinite_torque(st, st_ctrl, cell))
            if bad is not None:
                if bad[0] != "collision":
                    torque_log[i] = _applied(torque, st, continuous, limit)
                    events.append((t, bad[0]))
                    return bad[0], f"{bad[1]} at t = {t:.4f} s", events, i
                if first_hit is None:
                    events.append((t, bad[0]))
                    first_hit = (bad[0], f"{bad[1]} at t = {t:.4f} s")
                    t_hit = t
            if first_hit is not None and t - t_hit >= robust.grace - 1e-9:
                torque_log[i] = _applied(torque, st, continuous, limit)
                more = f" (run continued for {t - t_hit:.4g} s)" if t > t_hit else ""
                return first_hit[0], first_hit[1] + more, events, i
            if not np.all(np.isfinite(out.u)):  # reachable past a collision: check_step said so
                torque_log[i] = _applied(torque, st, continuous, limit)
                events.append((t, "diverged"))
                return "diverged", f"{_nonfinite_torque(st, st_ctrl, cell)} at t = {t:.4f} s", \
                    events, i
            if i == n_steps:
                torque_log[i] = _applied(torque, st, continuous, limit)
                break
            if time.perf_counter() - start > wall_limit:
                torque_log[i] = _applied(torque, st, continuous, limit)
                return "timeout", f"wall-time limit of {wall_limit:g} s reached at " \
                    f"t = {t:.3f} s", events, i
            if instant:
                z_new, labels = controller.supervise(t, st_ctrl, out, z)
                if labels or supervisor_changed(z, z_new):
                    z = z_new
                    events.extend((t, lab) for lab in labels)
                    held = out = controller(st_ctrl, z)
                queue.append(out.u.copy() if continuous else out.u + st_ctrl.G)
                if len(queue) > robust.delay:
                    torque[:] = queue.popleft()
                else:  # nothing has arrived yet: gravity compensation only
                    torque[:] = 0.0 if continuous else st_ctrl.G
            torque_log[i] = _applied(torque, st, continuous, limit)
            if not use_callback:
                jmap.set_force(data, np.clip(torque, -limit, limit))
            mujoco.mj_step(model, data)
            z = z + dt * held.zdot
            t_next = (i + 1) * dt
            if failure:
                events.append((t_next, "diverged"))
                return "diverged", f"the gravity model failed at t = {t_next:.4f} s: " \
                    f"{failure[0]}", events, i + 1
            warned = [w for w in _BAD if data.warning[int(w)].number > 0]
            if warned or not (np.all(np.isfinite(data.qpos)) and np.all(np.isfinite(data.qvel))):
                events.append((t_next, "diverged"))
                what = ", ".join(w.name for w in warned) or "non-finite state"
                hint = f"step {dt:g} s too large for this stiff loop?" if not robust.delay \
                    else f"the loop is unstable with a delay of {robust.delay} control periods?"
                return "diverged", f"MuJoCo: {what} at t = {t_next:.4f} s ({hint})", events, \
                    i + 1
    if first_hit is not None:
        return first_hit[0], first_hit[1] + " (run continued)", events, n_steps
    return "ok", "finished", events, n_steps


def _nonfinite_torque(st: State, measured: State, cell: Cell) -> str:
    """Why the controller's torque is not finite, as far as the states tell."""
    text = "the controller returned a non-finite torque"
    if np.any(st.phi <= cell.r):
        return f"{text} inside the collision set, where the law is undefined"
    if measured is not st and np.any(measured.phi <= cell.r):
        return (f"{text}: the state it measured (with noise) lies inside the collision set, "
                "where the law is undefined")
    return text


def _applied(torque: np.ndarray, st: State, continuous: bool, limit: np.ndarray) -> np.ndarray:
    """Return the actuators' joint torque at the sample's state, saturated.

    ``u + G`` (continuous gravity compensation, G of the controller's model at the true
    state) or the held command.
    """
    return np.clip(torque + st.G if continuous else torque, -limit, limit)
