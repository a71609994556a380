r"""The bounded-torque cooperative law: the paper's law behind an explicit reference governor.

See ``docs/math.md``, Bounded torques.  The law is the cooperative law of
:class:`~coavoid.control.cooperative.controller.CooperativeController` with its tracking
term aimed at a reference ``q_r`` (one more controller state per joint) instead of the
goal, and the reference moved toward the goal only while the certificate has room below
the budget level:

.. math::

    u      = u_o(q − q_r) + u_a − K_v q̇ + u_d + u_ε
    V      = Σ_i [P_i(q_i − q_r,i) + ½ q̇_iᵀ M_i q̇_i] + Σ_k δ_k k_a,k V_a(φ_k)
    q̇_r,i = κ_i f (q^d_i − q_r,i) / max(|q^d_i − q_r,i|, η)     f = clip(Δ/Γ, 0, 1),  Δ = Γ − V
    q̇_r,i = κ_i |f| (q_i − q_r,i) / max(|q_i − q_r,i|, η)       when Δ < 0, f = max(Δ/Γ, −1)

with ``Γ`` the operating level: ``(1 - margin)`` times the budget level ``Γ*``
(:mod:`coavoid.control.cooperative.budget`), which reserves a share of every joint's
headroom for a dissipative velocity brake ``u_b`` (it acts above 80 % of a joint's
velocity limit and only lowers ``V``).  With
the reference frozen ``V̇`` is the cooperative law's (``<= 0``); the reference adds
``u_oᵀ q̇_r``, and ``Δ >= 0`` is invariant because ``q̇_r`` vanishes with ``Δ``.  (Should
``V`` pass ``Γ`` all the same, by integration error or a disturbance, the reference moves
back toward ``q``: then ``u_oᵀ q̇_r <= 0`` and ``V`` falls.)  So
``V <= Γ`` for all time when it holds at the start: every torque stays within its bound
``U_j(Γ) <= τ̄_j − Ḡ_j``, so ``|u + G| <= τ̄``; every joint speed within its limit when
``Γ <= Γ_v`` (else the brake holds it, without a proof); every pair at least at its
guaranteed clearance ``r + (R − r)/(1 + sqrt(Γ/(δ k_a)))``.

The torque sent is ``clip(u, −τ̄ − G, τ̄ − G)`` per joint: under the theorem's assumptions
the clip never acts; when it does (a run allowed without them) ``V̇`` carries its work
``q̇ᵀ(u_clipped − u)``, so the certificate stays the truth.

With ``gravity_observer = c > 0`` a momentum observer estimates the torque the model
misses (a gravity compensation off by a mass error, say) and the law adds it, within
``|ĝ_j| <= c Ḡ_j``, a share of the joint's gravity bound that the budget reserves (``docs/math.md``,
Bounded torques, A model error).  With the generalized momentum ``p = M q̇`` of the
controller's model, one state ``s`` per joint and ``u_s`` the torque sent (the estimate
included; the model's gravity compensation aside),

.. math::

    ṡ = u_s + r,   r = λ (p − s),   ĝ = clip(−r, −c Ḡ, c Ḡ)

so that ``ṙ = −λ (r + d)`` for a torque ``d`` the model misses: the estimate follows it
with the time constant ``1/λ`` (:data:`OBSERVER_RATE`).  (The exact observer adds
``Cᵀq̇`` to ``ṡ``; it is quadratic in the speeds, which the level keeps small, and is left
out.)  ``V̇`` carries the estimate's work ``q̇ᵀĝ``.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from coavoid.control.base import ControlOutput
from coavoid.control.cooperative import terms
from coavoid.control.cooperative.budget import (
    BudgetInputs,
    budget_level,
    clearance,
    velocity_level,
)
from coavoid.control.cooperative.controller import CooperativeController
from coavoid.control.cooperative.tuning import DEFAULT_PERIOD
from coavoid.control.gains import joint_damping
from coavoid.control.options import BOUNDED_KINDS
from coavoid.errors import InputError
from coavoid.model.bounds import CellBounds, cell_bounds
from coavoid.model.cell import State

__all__ = ["MARGIN", "REFERENCE_SMOOTHING", "BoundedCooperativeController"]

MARGIN = 0.1
"""The operating level is ``1 - MARGIN`` times the budget level (room for sampling)."""
REFERENCE_SMOOTHING = 0.01
"""``η`` [rad]: within it of its goal the reference slows in proportion to the distance."""
REFERENCE_SPEED = 1.0
"""Largest reference speed [rad/s] (halved velocity limits cap it further)."""
LEASH = 20.0
"""Rate [1/s] at which the reference is pulled toward the arm (it follows the arm within
about 50 ms where the arm is pushed aside)."""
BRAKE_SHARE = 0.2
"""Share of each joint's headroom above gravity reserved for the velocity brake."""
BRAKE_ONSET = 0.8
"""The brake acts on a joint above this fraction of its velocity limit."""
BRAKE_RATE = 0.3
"""Largest brake gain times the control period over the joint's smallest inertia."""
OBSERVER_RATE = 10.0
"""``λ`` [1/s]: the rate at which the gravity observer's estimate follows the missed torque."""


@dataclass(eq=False)
class BoundedCooperativeController(CooperativeController):
    """The cooperative law within the robot's torque and speed limits (module docstring).

    Its fields are those of
    :class:`~coavoid.control.cooperative.controller.CooperativeController` and:

    Attributes:
        q_start: The stacked start configuration [rad], where the reference starts.
        effort_limit: Per stacked joint effort limit ``τ̄`` [N m] (``None``: the arms').
        velocity_limit: Per stacked joint velocity limit ``v̄`` [rad/s] (``None``: the
            arms').
        reference_speed: Largest reference speed per arm [rad/s] (``None``: 1 rad/s
            capped at half the arm's smallest velocity limit).
        bounds: The cell's sampled bounds (``None``: sampled here,
            :func:`~coavoid.model.bounds.cell_bounds`).
        gravity_observer: The share ``c`` of every joint's gravity bound that the
            observer's estimate may take, in ``[0, 1)`` (0: no observer).

    Raises:
        InputError: For a kind other than :data:`BOUNDED_KINDS`, the section-5 reading, a
            ``q_start`` or limit of the wrong shape, or what the base class refuses.
    """

    q_start: np.ndarray | None = None
    effort_limit: np.ndarray | None = None
    velocity_limit: np.ndarray | None = None
    reference_speed: np.ndarray | None = None
    bounds: CellBounds | None = None
    gravity_observer: float = 0.0
    budget: BudgetInputs = field(init=False, repr=False)
    level_torque: float = field(init=False)
    level_velocity: float = field(init=False)
    level: float = field(init=False)
    _brake_gain: np.ndarray = field(init=False, repr=False)
    _brake_cap: np.ndarray = field(init=False, repr=False)
    _observer_cap: np.ndarray = field(init=False, repr=False)

    def __post_init__(self) -> None:
        """Check the options, then find the budget and the operating level."""
        if self.kind not in BOUNDED_KINDS:
            raise InputError(f"limits = 'urdf' needs kind {', '.join(BOUNDED_KINDS)}, not "
                             f"{self.kind!r} (set limits = 'none' to run it unbounded)")
        if self.kp_reading != "eq11":
            raise InputError("limits = 'urdf' needs kp_reading = 'eq11' (its torque bound "
                             "reads kp as the eq. 11 gain)")
        self.fast_step = False  # the compiled step runs the unbounded law only
        self._with_reference = False  # the base packs the cooperative law's states only
        super().__post_init__()
        self._with_reference = True
        c = self.cell
        n = c.n_dof
        if self.q_start is None:
            raise InputError("q_start: the bounded law's reference starts at the start "
                             "configuration; give it")
        self.q_start = np.asarray(self.q_start, dtype=float)
        if self.q_start.shape != (n,) or not np.all(np.isfinite(self.q_start)):
            raise InputError(f"q_start: expected {n} finite values")
        self.effort_limit = _limits("effort_limit", self.effort_limit,
                                    c.stacked_limits("effort_limit"))
        self.velocity_limit = _limits("velocity_limit", self.velocity_limit,
                                      c.stacked_limits("velocity_limit"))
        if self.bounds is None:
            self.bounds = cell_bounds(c)
        share = self.gravity_observer
        if isinstance(share, bool) or not isinstance(share, (int, float)) \
                or not 0.0 <= share < 1.0:
            raise InputError(f"gravity_observer: expected a share in [0, 1), got {share!r}")
        self._observer_cap = float(share) * self.bounds.gravity
        arm_of = np.repeat(np.arange(c.n_arms), np.diff(c.offsets))
        g = self.gains
        base = BudgetInputs(
            effort=self.effort_limit, velocity=self.velocity_limit,
            k_v=joint_damping(g, c.arms),
            k_p=np.array([g[a].k_p for a in arm_of], dtype=float),
            mu_o=np.array([g[a].mu_o for a in arm_of], dtype=float),
            const=(np.array([g[a].rho + g[a].mu_eps for a in arm_of], dtype=float)
                   + self._observer_cap),
            r=np.asarray(c.r, float), R=np.asarray(c.R, float), k_a=np.asarray(c.k_a, float),
            delta=np.asarray(c.delta, float), bounds=self.bounds)
        self.level_velocity = velocity_level(base)
        # two ways to keep the speeds: (A) no brake, the level held at or below the velocity
        # level, so that V <= level bounds every speed; (B) a brake with its share of the
        # budget, and the whole budget level.  The larger operating level wins.
        star_a = budget_level(base)
        level_a = (1.0 - MARGIN) * min(star_a, self.level_velocity)
        brake_cap, brake_gain = self._brake()
        braked = dataclasses.replace(base, const=base.const + brake_cap)
        star_b = budget_level(braked)
        level_b = (1.0 - MARGIN) * star_b
        if level_b > level_a:
            self.budget, self.level_torque, self.level = braked, star_b, level_b
            self._brake_cap, self._brake_gain = brake_cap, brake_gain
        else:
            self.budget, self.level_torque, self.level = base, star_a, level_a
            self._brake_cap, self._brake_gain = np.zeros(n), np.zeros(n)
        if self.reference_speed is None:
            speeds = []
            for s in c.slices:
                v = self.velocity_limit[s]
                cap = 0.5 * float(np.min(v)) if np.isfinite(v).any() else math.inf
                speeds.append(min(REFERENCE_SPEED, cap))
            self.reference_speed = np.array(speeds, dtype=float)
        self.reference_speed = np.asarray(self.reference_speed, dtype=float).reshape(-1)
        if self.reference_speed.shape != (c.n_arms,) or np.any(self.reference_speed <= 0) \
                or not np.all(np.isfinite(self.reference_speed)):
            raise InputError(f"reference_speed: expected {c.n_arms} finite values > 0")

    def _brake(self) -> tuple[np.ndarray, np.ndarray]:
        """The brake's largest torque ``b_j`` [N m] and its gain ``k_b,j`` per joint.

        Both are 0 where a joint has no velocity limit.
        """
        assert self.effort_limit is not None and self.velocity_limit is not None
        assert self.bounds is not None
        room = np.maximum(self.effort_limit - self.bounds.gravity, 0.0)
        b = np.where(np.isfinite(self.velocity_limit), BRAKE_SHARE * room, 0.0)
        m = 1.0 / self.bounds.inv_mass
        onset = (1.0 - BRAKE_ONSET) * self.velocity_limit
        with np.errstate(invalid="ignore", divide="ignore"):
            gain = np.minimum(b / onset, BRAKE_RATE * m / DEFAULT_PERIOD)
        return (np.asarray(b, dtype=float),
                np.asarray(np.where(np.isfinite(self.velocity_limit), gain, 0.0), dtype=float))

    def brake_torque(self, qd: np.ndarray) -> np.ndarray:
        """Return the velocity brake ``u_b`` [N m] at joint speeds ``qd`` (dissipative).

        ``u_b,j = −sign(q̇_j) min(b_j, k_b,j (|q̇_j| − α v̄_j)⁺)``: zero below the onset
        ``α v̄_j``, so ``q̇ᵀ u_b <= 0`` and ``V̇`` only falls by it.

        Args:
            qd: Stacked joint speeds [rad/s].

        Returns:
            The brake torque, ``(N,)``.
        """
        assert self.velocity_limit is not None
        over = np.abs(qd) - BRAKE_ONSET * np.where(np.isfinite(self.velocity_limit),
                                                   self.velocity_limit, np.inf)
        mag = np.minimum(self._brake_cap, self._brake_gain * np.maximum(over, 0.0))
        return np.asarray(-np.sign(qd) * mag, dtype=float)

    @property
    def velocity_guaranteed(self) -> bool:
        """Whether ``V <= Γ`` alone keeps every joint within its velocity limit."""
        return self.level <= self.level_velocity

    @property
    def bounded(self) -> bool:
        """Whether a finite level governs the reference (some joint has a finite limit)."""
        return math.isfinite(self.level)

    @property
    def _n_inner(self) -> int:
        """The cooperative law's own states (the base class's count)."""
        return super().n_internal

    @property
    def observer(self) -> bool:
        """Whether the gravity observer is on."""
        return self.gravity_observer > 0.0

    @property
    def n_internal(self) -> int:
        """The law's states: the cooperative law's, ``q_r``, then the observer's ``s``.

        ``q_r`` and ``s`` take ``n_dof`` values each; ``s`` only with the observer on.
        """
        inner = self._n_inner
        if not getattr(self, "_with_reference", True):
            return inner
        return inner + self.cell.n_dof * (2 if self.observer else 1)

    def initial_internal(self, qd0: np.ndarray | None = None,
                         q0: np.ndarray | None = None) -> np.ndarray:
        """Return the controller states at the start: the reference at ``q0``.

        Args:
            qd0: Initial stacked joint velocities [rad/s]; ``None``: zeros.
            q0: Start configuration [rad]; ``None``: :attr:`q_start`.

        Returns:
            The states ``z``, ``(n_internal,)``.
        """
        # the base fills the cooperative law's states (the first of n_internal) and zeros
        inner = CooperativeController.initial_internal(self, qd0)[:self._n_inner]
        start = np.asarray(self.q_start if q0 is None else q0, dtype=float)
        parts = [inner, start]
        if self.observer:  # s = p at the start: the estimate starts at 0
            qd = np.zeros(self.cell.n_dof) if qd0 is None else np.asarray(qd0, dtype=float)
            parts.append(self.cell.state(start, qd).M @ qd if np.any(qd) else np.zeros_like(qd))
        return np.concatenate(parts)

    def compiled_law(self) -> None:  # type: ignore[override]
        """The bounded law has no compiled form (yet): ``None``, the reference path runs."""
        return None

    def guaranteed_clearance(self) -> np.ndarray:
        """Return every pair's clearance that ``V <= Γ`` guarantees [m], ``(P,)``."""
        c = self.cell
        return clearance(self.level, c.r, c.R, c.k_a, c.delta)

    def __call__(
        self, state: State, z: np.ndarray | None = None, *, branch: np.ndarray | None = None,
        d: np.ndarray | None = None, w_given: np.ndarray | None = None,
    ) -> ControlOutput:
        """Evaluate the bounded law (arguments as the base class's ``__call__``).

        Returns:
            The torques (clipped to the limits), diagnostics, ``V`` and ``Vdot`` of the
            bounded law, and ``zdot`` (the reference's rate last).
        """
        c = self.cell
        n = c.n_dof
        if z is None:
            z = self.initial_internal(q0=state.q)
        z = np.ascontiguousarray(z, dtype=float)
        if z.shape != (self.n_internal,):
            raise InputError(f"z: expected {self.n_internal} controller states, got "
                             f"shape {z.shape}")
        zin, qr = z[:self._n_inner], z[self._n_inner:self._n_inner + n]
        out = CooperativeController.__call__(self, state, zin, branch=branch, d=d,
                                             w_given=w_given)
        goal = self.q_goal + self.goal_offsets(zin)
        u_o = np.zeros(n)
        V = out.V
        qr_dot = np.zeros(n)
        reading = terms.READING_EQ11
        for a, s in enumerate(c.slices):
            g = self.gains[a]
            e_goal = state.q[s] - goal[s]
            e_ref = state.q[s] - qr[s]
            V += (terms.tracking_potential(e_ref, g.k_p, g.mu_o, reading)
                  - terms.tracking_potential(e_goal, g.k_p, g.mu_o, reading))
            u_o[s] = terms.tracking_torque(e_ref, g.k_p, g.mu_o, reading)
        if not self.bounded:
            frac = 1.0
        elif self.level > 0.0:
            frac = min(max((self.level - V) / self.level, -1.0), 1.0)
        else:  # no budget at all (a run allowed without the assumptions): hold still
            frac = -1.0
        assert self.reference_speed is not None
        for a, s in enumerate(c.slices):
            # room left (frac > 0): toward the goal; none (frac < 0, reachable only by
            # integration error or a disturbance): back toward q, which lowers V
            err = goal[s] - qr[s] if frac >= 0.0 else state.q[s] - qr[s]
            norm = float(np.sqrt(err @ err))
            qr_dot[s] = (self.reference_speed[a] * abs(frac) * err
                         / max(norm, REFERENCE_SMOOTHING))
            # the leash: the reference follows the arm where the arm is pushed aside, so
            # that its way to the goal bends with the arm's.  Only the part of the lag
            # across the way to the goal: along it the lag is what pulls the arm on.  It
            # only lowers V (u_o is -k e for the radial potential, and e . e_perp >= 0).
            lag = state.q[s] - qr[s]
            to_goal = goal[s] - qr[s]
            dist = float(np.sqrt(to_goal @ to_goal))
            if dist > 0.0:
                way = to_goal / dist
                lag = lag - (lag @ way) * way
            qr_dot[s] += LEASH * lag
        u_b = self.brake_torque(state.qd)
        u = out.u - out.u_o + u_o + u_b
        Vdot = out.Vdot + float(u_o @ qr_dot) + float(state.qd @ u_b)
        resid = None  # the observer's residual r, with the observer on
        if self.observer:  # the momentum observer (module docstring)
            s_obs = z[self._n_inner + n:]
            resid = OBSERVER_RATE * (state.M @ state.qd - s_obs)
            g_hat = np.clip(-resid, -self._observer_cap, self._observer_cap)
            u = u + g_hat
            Vdot += float(state.qd @ g_hat)
        assert self.effort_limit is not None
        u_sent = np.clip(u, -self.effort_limit - state.G, self.effort_limit - state.G)
        clipped = u_sent != u
        if clipped.any():  # the work the clip takes out (0 under the theorem's assumptions)
            Vdot += float(state.qd[clipped] @ (u_sent - u)[clipped])
        # s follows the torque the arm gets, beside the model's gravity
        zdot = np.concatenate((out.zdot, qr_dot) if resid is None
                              else (out.zdot, qr_dot, u_sent + resid))
        return ControlOutput(u_sent, u_o, out.u_a, out.u_d, out.u_eps, out.W, out.Va, out.dVa,
                             float(V), float(Vdot), zdot, out.eps_amp)


def _limits(name: str, given: Any, default: np.ndarray) -> np.ndarray:
    if given is None:
        return np.asarray(default, dtype=float)
    x = np.asarray(given, dtype=float)
    x = np.broadcast_to(x, default.shape).astype(float) if x.ndim == 0 else x
    if x.shape != default.shape or np.any(np.isnan(x)) or np.any(x <= 0):
        raise InputError(f"{name}: expected {default.shape[0]} values > 0 (inf: none)")
    return x
