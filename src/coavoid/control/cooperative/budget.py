r"""The torque budget of the bounded-torque law: the level of ``V`` whose torques fit.

See ``docs/math.md``, Bounded torques.  Along the closed loop of the cooperative law with
its tracking reference frozen, ``V`` never increases; every term of the law is bounded by
a function of ``V`` alone.  With ``V <= Γ`` (tracking potential ``P_i`` relative to the
reference, kinetic energy ``K_i``, barrier energies ``B_k = δ_k k_a,k V_a(φ_k)``), for
stacked joint ``j`` of arm ``i``:

.. math::

    |q̇_j|            ≤ sqrt(2Γ m_j)                         m_j = max (M^-1)_jj
    |K_v q̇|_j         ≤ k_v,j sqrt(2Γ m_j)
    |u_o,i|_j          ≤ min(k_p,i sqrt(2Γ), k_p,i μ_o,i)     (eq. 11 reading)
    |u_d + u_ε|_j      ≤ ρ_i + μ_ε,i
    |φ̇_k|             ≤ v_k = sqrt(2Γ) s̄_k                  s̄_k: the pair's mobility bound
    |u_a|_j            ≤ Σ_k a_kj (s_k + 2 s_k² + s_k³),      s_k = sqrt(V_a(φ_k))
                         a_kj = 2 k_a,k (δ_k + v_k) c_kj / (R_k − r_k),  c_kj ≥ |g_kj|

(``|V_a'| = 2 s (1 + s)^2 / (R - r)`` on the barrier, ``|W_k| <= δ_k + |φ̇_k|``), and with
``w_k = δ_k k_a,k`` and ``Σ_k w_k s_k² <= Γ``, by Cauchy–Schwarz and the
superadditivity of ``x^{3/2}``:

.. math::

    Σ a s   ≤ sqrt(Σ a²/w) sqrt(Γ),   Σ a s² ≤ max(a/w) Γ,   Σ a s³ ≤ max(a/w^{3/2}) Γ^{3/2}

The sum ``U_j(Γ)`` of these bounds grows with ``Γ`` from ``ρ_i + μ_ε,i`` at ``Γ = 0``;
the budget level ``Γ*`` is the largest ``Γ`` with ``U_j(Γ) <= τ̄_j - Ḡ_j`` on every
joint with a finite effort limit ``τ̄_j`` (``Ḡ_j`` the gravity bound).  The velocity
level ``Γ_v = min_j v̄_j^2 / (2 m_j)`` is the largest ``Γ`` whose kinetic energy keeps
every joint within its velocity limit ``v̄_j``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from coavoid.model.bounds import CellBounds

__all__ = ["BudgetInputs", "budget_level", "clearance", "start_level_radius",
           "torque_bound", "velocity_level"]


@dataclass(frozen=True)
class BudgetInputs:
    """What the budget depends on, stacked (see the module docstring).

    Attributes:
        effort: Effort limits ``τ̄`` [N m], ``(N,)`` (``inf``: none).
        velocity: Velocity limits ``v̄`` [rad/s], ``(N,)`` (``inf``: none).
        k_v: Damping per joint [N m s/rad], ``(N,)``.
        k_p: Tracking gain of each joint's arm, ``(N,)``.
        mu_o: Tracking saturation of each joint's arm, ``(N,)`` (``inf``: none).
        const: ``ρ + μ_ε`` of each joint's arm [N m], ``(N,)``.
        r: Collision radii [m], ``(P,)``.
        R: Detection radii [m], ``(P,)``.
        k_a: Avoidance gains, ``(P,)``.
        delta: ``δ`` [m/s], ``(P,)``.
        bounds: The cell's sampled bounds.
    """

    effort: np.ndarray
    velocity: np.ndarray
    k_v: np.ndarray
    k_p: np.ndarray
    mu_o: np.ndarray
    const: np.ndarray
    r: np.ndarray
    R: np.ndarray
    k_a: np.ndarray
    delta: np.ndarray
    bounds: CellBounds

    @property
    def headroom(self) -> np.ndarray:
        """``τ̄_j - Ḡ_j``: what the law may use on each joint [N m], ``(N,)``."""
        return self.effort - self.bounds.gravity


def torque_bound(gamma: float, inp: BudgetInputs) -> np.ndarray:
    """Return ``U_j(Γ)``, the bound on ``|u_j|`` of every joint while ``V <= Γ``.

    Args:
        gamma: The level ``Γ`` [J], >= 0.
        inp: The budget's inputs.

    Returns:
        The bound per stacked joint [N m], ``(N,)``.
    """
    b = inp.bounds
    root = math.sqrt(2.0 * gamma)
    out = inp.k_v * root * np.sqrt(b.inv_mass)
    out = out + np.minimum(inp.k_p * root, inp.k_p * inp.mu_o) + inp.const
    c = b.pair_row  # (P, N)
    if c.shape[0]:
        v = root * b.pair_speed  # (P,) bound on |phidot_k|
        a = (2.0 * inp.k_a * (inp.delta + v) / (inp.R - inp.r))[:, None] * c
        w = (inp.delta * inp.k_a)[:, None]
        out = out + (np.sqrt(np.sum(a * a / w, axis=0) * gamma)
                     + np.max(a / w, axis=0) * gamma + np.max(a / w**1.5, axis=0) * gamma**1.5)
    return np.asarray(out, dtype=float)


def budget_level(inp: BudgetInputs, *, hi: float = 1e9) -> float:
    """Return the budget level ``Γ*``: the largest ``Γ`` whose torque bound fits.

    Args:
        inp: The budget's inputs.
        hi: The largest level considered [J].

    Returns:
        ``Γ*`` [J]: ``0`` when even ``Γ = 0`` does not fit (gravity or ``ρ + μ_ε`` use
            up a joint's limit), ``inf`` when no joint has a finite effort limit.
    """
    limited = np.isfinite(inp.effort)
    if not limited.any():
        return math.inf
    room = inp.headroom[limited]

    def fits(g: float) -> bool:
        return bool(np.all(torque_bound(g, inp)[limited] <= room))

    if not fits(0.0):
        return 0.0
    if fits(hi):
        return hi
    lo_, hi_ = 0.0, hi
    # bisection in the logarithm: the level spans many decades between robots
    lo_ = 1e-12 if fits(1e-12) else 0.0
    if lo_ == 0.0:
        return 0.0
    for _ in range(80):
        mid = math.sqrt(lo_ * hi_)
        if fits(mid):
            lo_ = mid
        else:
            hi_ = mid
        if hi_ / lo_ < 1.0 + 1e-6:
            break
    return lo_


def velocity_level(inp: BudgetInputs) -> float:
    """Return ``Γ_v = min_j v̄_j^2 / (2 m_j)`` [J] (``inf``: no finite velocity limit).

    Args:
        inp: The budget's inputs.

    Returns:
        The velocity level.
    """
    lim = np.isfinite(inp.velocity)
    if not lim.any():
        return math.inf
    return float(np.min(inp.velocity[lim] ** 2 / (2.0 * inp.bounds.inv_mass[lim])))


def clearance(gamma: float, r: np.ndarray, R: np.ndarray, k_a: np.ndarray,
              delta: np.ndarray) -> np.ndarray:
    """Return the smallest ``φ_k`` a barrier energy ``δ k_a V_a(φ) <= Γ`` allows.

    ``V_a(φ) = s^2`` at ``φ = r + (R - r)/(1 + s)``.

    Args:
        gamma: The level ``Γ`` [J].
        r: The pairs' collision radii [m], ``(P,)``.
        R: Their detection radii [m], ``(P,)``.
        k_a: Their avoidance gains, ``(P,)``.
        delta: Their ``δ`` [m/s], ``(P,)``.

    Returns:
        The guaranteed clearance of every pair [m], ``(P,)``.
    """
    s = np.sqrt(gamma / (delta * k_a))
    return np.asarray(r + (R - r) / (1.0 + s), dtype=float)


def start_level_radius(phi0: float, r: float, k_a: float, delta: float, R: float,
                       level_of_R: object) -> float | None:
    """Return the largest ``R' <= R`` whose barrier energy at ``φ0`` fits its own level.

    ``level_of_R(R')`` is the operating level with the pair's detection radius at ``R'``
    (it falls with ``R'``, and so does the barrier energy at a start ``φ0 < R'``).

    Args:
        phi0: The pair's starting distance [m], ``r < phi0 < R``.
        r: The pair's collision radius [m].
        k_a: Its avoidance gain.
        delta: Its ``δ`` [m/s].
        R: Its detection radius [m], the largest considered.
        level_of_R: ``R' -> Γ(R')`` [J].

    Returns:
        ``R'`` [m], or ``None`` when none above ``phi0`` fits.
    """
    def ok(Rp: float) -> bool:
        energy = delta * k_a * ((Rp - phi0) / (phi0 - r)) ** 2 if Rp > phi0 else 0.0
        return energy < float(level_of_R(Rp))  # type: ignore[operator]

    lo, hi = phi0, R
    if not ok(lo + 1e-9 * max(1.0, phi0)):
        return None
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if ok(mid):
            lo = mid
        else:
            hi = mid
    return lo
