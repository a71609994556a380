r"""Whether a scenario meets the bounded-torque theorem's assumptions, and what would.

See ``docs/math.md``, Bounded torques.  The theorem holds when

1. every joint with a finite effort limit has room above gravity for the law's constant
   terms: ``Ḡ_j + ρ_i + μ_ε,i + b_j < τ̄_j`` (``b_j``: the velocity brake's share), so
   that the budget level ``Γ*`` is positive;
2. the run starts inside the level: ``V(0) < Γ`` with ``V(0) = ½ q̇0ᵀ M q̇0 +
   Σ_k δ_k k_a,k V_a(φ_k(q0))`` (the reference starts at ``q0``, so the tracking
   potential is 0).

Where (2) fails, the pair with the largest barrier energy at the start is named with the
largest detection radius ``R' <= R`` that would meet it
(:func:`~coavoid.control.cooperative.budget.start_level_radius`); a smaller ``R`` lowers
the barrier energy at the start faster than it lowers the level.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass

import numpy as np

from coavoid.control.cooperative import terms
from coavoid.control.cooperative.bounded import MARGIN, BoundedCooperativeController
from coavoid.control.cooperative.budget import budget_level, start_level_radius, torque_bound

__all__ = ["JointCheck", "LimitsReport", "PairCheck", "limits_report"]


@dataclass(frozen=True)
class JointCheck:
    """One joint with a finite effort limit: its budget (assumption 1).

    Attributes:
        name: ``arm/joint``.
        effort: Its effort limit ``τ̄_j`` [N m].
        gravity: Its gravity bound ``Ḡ_j`` [N m].
        fixed: The law's torque that does not shrink with ``V``: ``ρ + μ_ε`` and the
            brake's share [N m].
        bound: The law's torque bound ``U_j(Γ)`` at the operating level [N m].
    """

    name: str
    effort: float
    gravity: float
    fixed: float
    bound: float

    @property
    def ok(self) -> bool:
        """Whether gravity and the constant terms leave room: ``Ḡ + fixed < τ̄``."""
        return self.gravity + self.fixed < self.effort


@dataclass(frozen=True)
class PairCheck:
    """One pair at the start (assumption 2) and its guaranteed clearance.

    Attributes:
        name: The pair's label.
        phi0: Its distance at the start [m].
        energy0: Its barrier energy ``δ k_a V_a(φ0)`` at the start [J].
        r: Its collision radius [m].
        R: Its detection radius [m].
        clearance: The distance ``V <= Γ`` guarantees it keeps [m].
        needed_R: Where the start is outside the level and this pair holds the largest
            barrier energy: the largest detection radius that would fit (``None``: none
            would, or nothing needed).
    """

    name: str
    phi0: float
    energy0: float
    r: float
    R: float
    clearance: float
    needed_R: float | None = None


@dataclass(frozen=True)
class LimitsReport:
    """The bounded law's assumptions checked on one scenario (module docstring).

    Attributes:
        level_torque: The budget level ``Γ*`` [J].
        level_velocity: The level ``Γ_v`` below which the speeds are guaranteed too [J].
        level: The operating level ``Γ`` [J].
        V0: ``V`` at the start [J].
        joints: The joints with a finite effort limit.
        pairs: Every pair.
    """

    level_torque: float
    level_velocity: float
    level: float
    V0: float
    joints: tuple[JointCheck, ...]
    pairs: tuple[PairCheck, ...]

    @property
    def budget_ok(self) -> bool:
        """Assumption 1: every joint has room (the level is positive)."""
        return all(j.ok for j in self.joints) and self.level > 0.0

    @property
    def start_ok(self) -> bool:
        """Assumption 2: ``V(0) < Γ``."""
        return self.V0 < self.level

    @property
    def met(self) -> bool:
        """Whether the theorem's assumptions hold."""
        return self.budget_ok and self.start_ok

    @property
    def velocity_guaranteed(self) -> bool:
        """Whether ``V <= Γ`` also keeps every joint within its velocity limit."""
        return self.level <= self.level_velocity

    def failure(self) -> str | None:
        """Return one line saying which assumption fails and what would meet it.

        Returns:
            The line, or ``None`` when the assumptions hold.
        """
        for j in self.joints:
            if not j.ok:
                return (f"joint {j.name}: gravity ({j.gravity:.4g} N m) and the law's "
                        f"constant terms ({j.fixed:.4g} N m) need {j.gravity + j.fixed:.4g} "
                        f"N m, above its effort limit {j.effort:.4g} N m")
        if self.level <= 0.0:
            return "no torque budget: the limits leave the law no room above gravity"
        if not self.start_ok:
            worst = max(self.pairs, key=lambda p: p.energy0, default=None)
            if worst is None or worst.energy0 <= 0.0:
                return (f"the start's kinetic energy {self.V0:.4g} J is above the level "
                        f"{self.level:.4g} J: start slower")
            need = (f"R <= {worst.needed_R:.4g} m would fit" if worst.needed_R is not None
                    else "no R fits: start the pair farther apart")
            return (f"pair {worst.name}: V(0) = {self.V0:.4g} J (its barrier energy "
                    f"{worst.energy0:.4g} J at phi0 = {worst.phi0:.4g} m) is not below the "
                    f"level {self.level:.4g} J; {need} (R = {worst.R:.4g} m now)")
        return None

    def lines(self) -> list[str]:
        """Return the report as lines for ``coavoid validate``.

        Returns:
            One line for the levels, one per joint with a limit, one per pair.
        """
        out = [f"bounded law: level {self.level:.4g} J (torque budget {self.level_torque:.4g} "
               f"J, margin {MARGIN:g}), V(0) = {self.V0:.4g} J; torque guarantee "
               f"{'met' if self.met else 'NOT met'}; velocity limits "
               f"{'guaranteed' if self.velocity_guaranteed else 'enforced by the brake'} "
               f"(velocity level {self.level_velocity:.4g} J)"]
        for j in self.joints:
            out.append(f"  joint {j.name}: limit {j.effort:.4g} N m, gravity <= "
                       f"{j.gravity:.4g}, constant terms {j.fixed:.4g}, law <= {j.bound:.4g}"
                       f" -> {'ok' if j.ok else 'NO ROOM'}")
        for p in self.pairs:
            extra = f", needs R <= {p.needed_R:.4g} m" if p.needed_R is not None else ""
            out.append(f"  pair {p.name}: phi0 {p.phi0:.4g} m, start energy {p.energy0:.3g} "
                       f"J, clearance >= {p.clearance:.4g} m (r {p.r:.4g}, R {p.R:.4g})"
                       f"{extra}")
        return out


def limits_report(ctl: BoundedCooperativeController, q0: np.ndarray,
                  qd0: np.ndarray | None = None) -> LimitsReport:
    """Check the theorem's assumptions for ``ctl`` started at ``(q0, qd0)``.

    Args:
        ctl: The bounded law.
        q0: Start configuration [rad].
        qd0: Start velocity [rad/s] (``None``: at rest).

    Returns:
        The report.
    """
    c = ctl.cell
    q0 = np.asarray(q0, dtype=float)
    qd0 = np.zeros(c.n_dof) if qd0 is None else np.asarray(qd0, dtype=float)
    inp = ctl.budget
    assert ctl.effort_limit is not None
    bound = torque_bound(ctl.level, inp) if math.isfinite(ctl.level) else \
        np.full(c.n_dof, math.inf)
    names = c.joint_labels()
    joints = tuple(JointCheck(names[j], float(inp.effort[j]), float(inp.bounds.gravity[j]),
                              float(inp.const[j]), float(bound[j]))
                   for j in range(c.n_dof) if math.isfinite(inp.effort[j]))
    state = c.state(q0, qd0)
    kinetic = 0.0
    for arm, s in zip(c.arms, c.slices, strict=True):
        kinetic += 0.5 * float(qd0[s] @ np.asarray(arm.mass_matrix(q0[s])) @ qd0[s])
    phi = np.asarray(state.phi, dtype=float)
    r, R = np.asarray(c.r, float), np.asarray(c.R, float)
    w = np.asarray(c.delta, float) * np.asarray(c.k_a, float)
    energy = np.array([w[k] * terms.avoidance_potential(float(phi[k]), float(r[k]),
                                                         float(R[k]))
                       for k in range(c.n_pairs)])
    V0 = kinetic + float(np.sum(energy))
    clear = ctl.guaranteed_clearance() if math.isfinite(ctl.level) else r.copy()
    pair_names = c.pair_names()
    pairs = [PairCheck(pair_names[k], float(phi[k]), float(energy[k]), float(r[k]),
                       float(R[k]), float(clear[k])) for k in range(c.n_pairs)]
    if V0 >= ctl.level and c.n_pairs and float(np.max(energy)) > 0.0:
        k = int(np.argmax(energy))

        def level_of(Rp: float) -> float:
            b = dataclasses.replace(inp, R=np.where(np.arange(c.n_pairs) == k, Rp, R))
            return (1.0 - MARGIN) * budget_level(b) - (V0 - energy[k])

        need = start_level_radius(float(phi[k]), float(r[k]), float(c.k_a[k]),
                                  float(c.delta[k]), float(R[k]), level_of)
        pairs[k] = dataclasses.replace(pairs[k], needed_R=need)
    return LimitsReport(level_torque=ctl.level_torque, level_velocity=ctl.level_velocity,
                        level=ctl.level, V0=V0, joints=joints, pairs=tuple(pairs))
