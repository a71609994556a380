"""Every choice and default of the controllers, defined once.

The scenario schema, the scripting API, the controllers and the generated documentation
read the enumerations and defaults from here; nothing else spells them.  The defaults of
the law are the paper's section 5.1 values (``k_p = 100``, ``k_v = 1000``, ``k_a = 0.5``,
``delta = 0.1`` m/s); see ``docs/math.md`` for the law and ``docs/scenarios.md`` for the
keys that set them in a scenario file.
"""

from __future__ import annotations

import math
from typing import NamedTuple

# --------------------------------------------------------------------------- enumerations

CLOSED_FORM_KINDS: tuple[str, ...] = ("cooperative", "none", "distance-only", "apf")
"""The kinds of the closed-form law
(:class:`~coavoid.control.cooperative.controller.CooperativeController`): the paper's
relative-velocity weight, no avoidance, the fixed weight ``W = delta`` (the ablation) and
Khatib's artificial potential field."""

CBF_QP_KIND = "cbf-qp"
"""The CBF-QP safety filter (:mod:`coavoid.control.cbf_qp`)."""

MPC_KIND = "mpc"
"""The receding-horizon baseline (:mod:`coavoid.control.mpc`)."""

CONTROLLER_KINDS: tuple[str, ...] = (*CLOSED_FORM_KINDS, CBF_QP_KIND, MPC_KIND)
"""Every controller kind this version builds (the registry holds one builder for each)."""

OPTIMISATION_KINDS: tuple[str, ...] = (CBF_QP_KIND, MPC_KIND)
"""The optimisation-based baselines (a QP or an NLP at every control instant)."""

COMPARISON_KINDS: tuple[str, ...] = tuple(k for k in CONTROLLER_KINDS if k != "none")
"""The kinds ``coavoid compare`` runs by default: every kind that avoids."""

PLANNED_CONTROLLER_KINDS: tuple[str, ...] = ()
"""Controller kinds named in the specification but not implemented yet (refused with a
clear message)."""

KP_READINGS: tuple[str, ...] = ("eq11", "section5")
"""Readings of the tracking gain: ``"eq11"`` (the quadratic zone has stiffness ``k_p^2``,
the paper's eq. 11) or ``"section5"`` (stiffness ``k_p``, as its section 5 writes it).
See ``docs/math.md``."""

PHIDOT_FORMS: tuple[str, ...] = ("true", "paper")
"""The distance rate the cooperative weight ``W`` reads: ``"true"`` (SPEC correction 1,
``phidot = g_i qd_i + g_j qd_j``, the same ``W`` for both arms of a pair) or ``"paper"``
(the paper's own ``dphi/dq_i (qd_i - qd_j)``, one ``W`` per arm of the pair; arms of equal
joint count only, fixed-step integration only).  ``"paper"`` exists to measure what the
correction changes (``coavoid reproduce paper``); see ``docs/math.md``."""

DEADLOCK_DETECTORS: tuple[str, ...] = ("stall", "paper")
"""Deadlock detectors: ``"stall"`` (filtered low speed away from the goal, with a dwell
time) or ``"paper"`` (the paper's activation test)."""

DETOUR_MODES: tuple[str, ...] = ("deflect", "yield", "escalate")
"""Detour supervisor modes: ``"deflect"`` (move the stalled arm's goal to its own right),
``"yield"`` (priority yielding: the arms without way back off) or ``"escalate"`` (each
stall of an arm that made no progress since its last one takes the next stage: deflect,
then yield, then a planned joint waypoint)."""

QP_SOLVERS: tuple[str, ...] = ("daqp", "proxqp", "osqp")
"""QP solvers of the CBF-QP filter; the first is the default."""

DEADLOCK_MODES: tuple[str, ...] = ("auto", "given")
"""Where the deadlock keys come from: ``"auto"``, the default handling of a cell of two or
more arms for the keys not given (:mod:`coavoid.control.cooperative.deadlock`), or
``"given"``, the keys as written (the paper's: off)."""

GAIN_MODES: tuple[str, ...] = ("given", "auto")
"""Where the closed-form law's gains come from: the values given (the paper's by default)
or ``"auto"``, chosen from the robot (:mod:`coavoid.control.cooperative.tuning`)."""

LIMIT_MODES: tuple[str, ...] = ("none", "urdf")
"""``"none"``: the paper's unbounded law; ``"urdf"``: the bounded-torque law within the
arms' effort and velocity limits (:mod:`coavoid.control.cooperative.bounded`)."""

BOUNDED_KINDS: tuple[str, ...] = ("cooperative", "distance-only", "none")
"""The kinds ``limits = "urdf"`` serves with the bounded law (their barrier is the paper's
``V_a``)."""

CBF_WEIGHTS: tuple[str, ...] = ("identity", "inverse-inertia")
"""Weights of the CBF-QP objective: ``|u - u_nom|^2`` or ``(u - u_nom)^T M^-1 (u - u_nom)``."""

CBF_CURVATURES: tuple[str, ...] = ("auto", "central", "analytic")
"""How the CBF-QP filter gets the curvature term of ``phi``-double-dot: ``"analytic"``
(closed form: planar end-effector points, or capsules on compiled chains), ``"central"``
(a central difference of ``phidot``) or ``"auto"`` (analytic where it exists)."""

GEOMETRIES: tuple[str, ...] = ("end-effector", "capsules", "meshes")
"""Collision geometries: end-effector points (the paper), link capsules, or the convex
hulls of URDF collision meshes."""

PLANNED_GEOMETRIES: tuple[str, ...] = ()
"""Collision geometries named in the specification but not implemented yet (none left)."""

ARM_MODELS: tuple[str, ...] = ("planar", "urdf:NAME", "urdf:PATH")
"""Arm models of a scenario file: ``"planar"``, ``"urdf:NAME"`` (a robot shipped by
example-robot-data) or ``"urdf:PATH"`` (any URDF file)."""

INTEGRATORS: tuple[str, ...] = ("rk4", "adaptive")
"""Integrators of coavoid's own plant: fixed-step RK4 at ``dt``, or adaptive with events."""

PLANT_ENGINES: tuple[str, ...] = ("coavoid", "mujoco")
"""Plants: coavoid's own integrator of the controller's model, or MuJoCo."""

MUJOCO_INTEGRATORS: tuple[str, ...] = ("rk4", "implicitfast", "implicit", "euler")
"""MuJoCo's integrators; RK4 for agreement with the reference plant."""

GRAVITY_COMPENSATIONS: tuple[str, ...] = ("continuous", "held")
"""Gravity compensation on the MuJoCo plant: ``G(q)`` at every integrator stage, or held
over a control period."""

PERTURBATIONS: tuple[str, ...] = ("mass_factor", "inertia_factor", "disturbance",
                                  "torque_limit", "noise_q", "noise_qd", "delay_periods")
"""The ``[plant]`` keys that make the plant differ from the controller's ideal model."""

# --------------------------------------------------------------------------- defaults

CONTROLLER_KIND = "cooperative"
"""Default controller kind (one of :data:`CONTROLLER_KINDS`): the paper's law."""
GEOMETRY = "end-effector"
"""Default collision geometry (one of :data:`GEOMETRIES`): the paper's end-effector points."""
LINK_RADIUS = 0.05
"""Radius [m] of the capsules along planar links (geometry ``"capsules"``)."""
CAPSULE_MARGIN = 0.0
"""Inflation [m] of every capsule."""
INTEGRATOR = "rk4"
"""Default integrator of coavoid's own plant (one of :data:`INTEGRATORS`)."""
PLANT_ENGINE = "coavoid"
"""Default plant (one of :data:`PLANT_ENGINES`)."""
MUJOCO_INTEGRATOR = "rk4"
"""Default MuJoCo integrator (one of :data:`MUJOCO_INTEGRATORS`)."""
GRAVITY_COMPENSATION = "continuous"
"""Default gravity compensation on the MuJoCo plant (one of :data:`GRAVITY_COMPENSATIONS`)."""

K_P = 100.0
"""Tracking gain ``k_p`` (paper section 5.1); stiffness ``k_p^2`` [N m/rad] under ``eq11``."""
K_V = 1000.0
"""Damping ``k_v`` [N m s/rad] (paper section 5.1)."""
K_A = 0.5
"""Avoidance gain ``k_a`` of every pair (paper section 5.1)."""
DELTA = 0.1
"""Approach offset ``delta`` [m/s] of the velocity weight ``W`` (paper section 5.1)."""
R_COLLISION = 0.1
"""Collision radius ``r`` [m] (paper section 5.1)."""
R_DETECTION = 0.6
"""Detection radius ``R`` [m] (paper section 5.1)."""
MU_O = math.inf
"""Tracking saturation ``mu_o`` (``inf``: none)."""
RHO = 0.0
"""Robust-term bound ``rho`` [N m] (0: off)."""
RHO_EPS = 0.0
"""Boundary layer ``rho_eps`` [rad/s] of the robust term (0: the discontinuous term)."""
MU_EPS = 0.0
"""Deadlock perturbation amplitude ``mu_eps`` [N m] (0: off)."""
K_EPS = 0.0
"""Activation threshold ``k_eps`` of the paper's deadlock detector."""
KP_READING = "eq11"
"""Default reading of ``k_p`` (one of :data:`KP_READINGS`)."""
PHIDOT_FORM = "true"
"""Default distance rate of ``W`` (one of :data:`PHIDOT_FORMS`): the true one."""
DEADLOCK_DETECTOR = "stall"
"""Default deadlock detector (one of :data:`DEADLOCK_DETECTORS`)."""
STALL_SPEED = 0.05
"""``stall`` detector: filtered joint-speed threshold [rad/s]."""
STALL_ERROR = 0.05
"""``stall`` detector: joint-error threshold [rad]."""
STALL_DWELL = 0.3
"""``stall`` detector: dwell time [s]."""
STALL_FILTER = 0.05
"""``stall`` detector: time constant of the joint-speed filter [s]."""
DETOUR_STEP = 0.0
"""Detour supervisor step [rad] (0: off)."""
DETOUR_TIMEOUT = 2.0
"""Longest detour [s]."""
DETOUR_TOL = 0.05
"""A detour ends within this joint distance of its waypoint [rad]."""
DETOUR_MODE = "deflect"
"""Default detour mode (one of :data:`DETOUR_MODES`)."""
ESCALATION_PROGRESS = 0.05
"""``detour_mode = "escalate"``: a stall after the goal error fell by this fraction since
the arm's last stall repeats that stall's remedy (it helped) instead of taking the next."""
DEADLOCK_MODE = "auto"
"""Default deadlock mode (one of :data:`DEADLOCK_MODES`)."""
GAIN_MODE = "given"
"""Default gain mode (one of :data:`GAIN_MODES`)."""
GRAVITY_OBSERVER = 0.0
"""Share of every joint's gravity bound the bounded law's gravity observer may
compensate (0: no observer; :mod:`coavoid.control.cooperative.bounded`)."""
LIMIT_MODE = "none"
"""Default limit mode of a cell without a URDF arm (one of :data:`LIMIT_MODES`); a cell
with one gets ``"urdf"`` for the kinds of :data:`BOUNDED_KINDS`."""
MPC_HORIZON = 15
"""MPC horizon, in control periods."""
MPC_TORQUE_WEIGHT = 0.1
"""MPC weight of ``|u|^2`` against the tracking potential and kinetic energy."""
MPC_MARGIN = 0.01
"""MPC clearance [m] added to ``r`` in its distance constraints."""
MPC_CONTROL_PERIOD = 0.01
"""Control period [s] a comparison or campaign gives ``mpc`` when the scenario sets none."""
CBF_ALPHA1 = 40.0
"""First gain ``alpha1`` of the CBF-QP's exponential barrier [1/s].

In the paper example the pair enters R = 0.6 m at 12.7 m/s, and the nominal motion
reaches 16 m/s; ``psi1 >= 0`` at entry needs ``alpha1 >= 16/(R - r) = 32``.  40 leaves a
quarter of margin; the braking time scale ``1/alpha1 = 25 ms`` is shorter than the 60 ms
from entry to the closest approach.
"""
CBF_ALPHA2 = 40.0
"""Second gain ``alpha2`` of the CBF-QP's exponential barrier [1/s], equal to ``alpha1``.

The boundary motion ``psi2 = 0`` is then critically damped, without overshoot:

.. math::

    h(t) = e^(−α t) (h₀ + ψ₁(0) t)

(``h(t) = e^(-alpha t) (h0 + psi1(0) t)``).
"""
CBF_MARGIN = 0.0
"""CBF-QP clearance [m] added to ``r`` in the barrier."""
CBF_WEIGHT = "identity"
"""Default CBF-QP objective weight (one of :data:`CBF_WEIGHTS`)."""
CBF_CURVATURE = "auto"
"""Default curvature term of the CBF-QP filter (one of :data:`CBF_CURVATURES`)."""
QP_SOLVER = "daqp"
"""Default QP solver of the CBF-QP filter (one of :data:`QP_SOLVERS`).

The fastest of the three on both benchmark cells (``benchmarks/results/qp.json``): a
solve over neighbouring samples takes 5.7 / 9.1 us (paper / two Pandas) against 18 / 92
for warm-started ProxQP and 32 / 227 for OSQP."""
TORQUE_LIMIT = math.inf
"""Joint torque bound [N m] of the optimisation-based kinds (``inf``: none)."""
GOAL_TOL = 1e-3
"""Goal tolerance ``goal_tol`` [rad] of every controller: a run has converged when its
joint error ``|q - q_goal|`` reaches it and stays within it to the end, and it is
``stalled`` when it ends above it with no progress (:mod:`coavoid.sim.liveness`)."""

# --------------------------------------------------------------------------- valid ranges


class Bound(NamedTuple):
    """The valid range of a number: ``x > low`` (``strict``) or ``x >= low``.

    NaN is never in range, and ``+inf`` only with ``inf``.

    Attributes:
        low: The lower bound.
        strict: ``x > low`` (else ``x >= low``).
        inf: ``+inf`` is valid (it means "none", e.g. no saturation).
    """

    low: float = 0.0
    strict: bool = True
    inf: bool = False

    def admits(self, x: float) -> bool:
        """Return whether ``x`` is in range (False for NaN).

        Args:
            x: The value.

        Returns:
            ``low < x`` (or ``<=``), and ``x`` finite unless :attr:`inf`.
        """
        above = x > self.low if self.strict else x >= self.low
        return bool(above and (self.inf or math.isfinite(x)))

    def __str__(self) -> str:
        """Return the range as a message reads it (``finite and > 0``, ``> 0 (inf: none)``)."""
        rel = f"{'>' if self.strict else '>='} {self.low:g}"
        return f"{rel} (inf: none)" if self.inf else f"finite and {rel}"


POSITIVE = Bound()
"""Finite and > 0."""
NONNEGATIVE = Bound(strict=False)
"""Finite and >= 0."""
POSITIVE_OR_INF = Bound(inf=True)
"""> 0, or ``inf`` for "none"."""

ARM_GAIN_BOUNDS: dict[str, Bound] = {
    "k_p": POSITIVE, "mu_o": POSITIVE_OR_INF, "k_v": POSITIVE, "k_v_joints": POSITIVE,
    "rho": NONNEGATIVE, "rho_eps": NONNEGATIVE, "mu_eps": NONNEGATIVE, "k_eps": NONNEGATIVE,
    "stall_speed": POSITIVE, "stall_error": POSITIVE, "stall_dwell": POSITIVE,
    "stall_filter": POSITIVE,
}
"""Field of :class:`~coavoid.control.gains.ArmGains` -> its valid range (``k_v_joints``:
each value).  ``k_p > 0`` and ``k_v > 0`` make the goal the unique equilibrium of the
tracking part (paper section 4); ``mu_o`` bounds the tracking torque; the robust and
perturbation gains are off at 0 and inject energy below it; the ``stall`` detector divides
by its dwell time and filter time constant."""

PAIR_GAIN_BOUNDS: dict[str, Bound] = {"r": POSITIVE, "R": POSITIVE, "k_a": POSITIVE,
                                      "delta": POSITIVE}
"""Value of a pair (:class:`~coavoid.model.cell.Pair`) -> its valid range, with ``r < R``
besides: the collision radius inside the detection radius, a barrier that repels
(``k_a > 0``) and a weight ``W`` that stays > 0 while a pair approaches (``delta > 0``,
paper eq. 12)."""

# --------------------------------------------------------------------------- gain names

GAIN_KEYS: dict[str, str] = {
    "kp": "k_p", "mu_o": "mu_o", "kv": "k_v", "kv_joints": "k_v_joints", "rho": "rho",
    "rho_eps": "rho_eps", "mu_eps": "mu_eps", "k_eps": "k_eps",
    "stall_speed": "stall_speed", "stall_error": "stall_error",
    "stall_dwell": "stall_dwell", "stall_filter": "stall_filter",
}
"""Scenario key (``[controller]`` or a per-arm override of ``[[arms]]``) -> field of
:class:`~coavoid.control.gains.ArmGains`: the scenario file keeps its short names
(``kp``), the API and the controllers the paper's (``k_p``)."""
