r"""Gains that fit the robot: the ``gains = "auto"`` rule of the cooperative law.

See ``docs/math.md``, Gains that fit the robot.  From the cell's sampled bounds
(:func:`~coavoid.model.bounds.cell_bounds`: ``m_j = 1 / max (M^-1)_jj``, the smallest
inertia joint ``j`` ever presents, ``M̄_j = max M_jj``, its largest, and the gravity
bound ``Ḡ_j``), the control period ``T`` (1 ms for a continuous-time run) and the effort
limits ``τ̄``, per arm ``i``:

.. math::

    k_p,i   = (c_ω / T) / sqrt(Σ_j 1/m_j)                     (eq. 11: stiffness k_p,i²)
    d_j     = 2 ζ k_p,i sqrt(M̄_j)                             (critical on the largest inertia)
    k_v,j   = s_i d_j,   s_i = min(1, c_v / (T λ̄_i)),  λ̄_i = (1 + margin) max_q λ_max(D M(q)^-1)
    μ_o,i   = c_τ min_j (τ̄_j − Ḡ_j) / k_p,i                   (inf when no finite τ̄)
    ρ_i = 0,  μ_ε,i = 0

with ``c_ω = 0.1``, ``c_v = 0.35``, ``ζ = 0.5`` and ``c_τ = 0.25``.  For the bounded-torque
law (``bounded=True``) the damping is instead

.. math::

    k_v,j   = min(c_j m_j / T,  2 ζ_b k_p,i sqrt(m_j))          c_j = 0.05, ζ_b = 1

Why.  Sampled at period ``T`` with a delay of ``d`` periods, the damping loop
``M q̈ = −K_v q̇(t − τ)`` (``τ ≈ (d + ½) T`` with the zero-order hold) is stable when
``λ_max(K_v M^-1) τ < π/2``.  The factor ``s_i`` keeps ``λ_max(K_v M^-1)`` at most
``c_v / T`` at every sampled configuration (``D = diag(d_j)``; the bounds' samples and
margin: an estimate of the maximum, like the other bounds): ``c_v (d + ½) < π/2`` up to
``d = 4`` periods, whatever the number of joints.  (The trace, ``Σ_j k_v,j / m_j``, would
be a proof but about twice the sampled eigenvalue on the shipped robots, which halves the
damping.)  The
stiffness keeps every mode's frequency ``ω <= sqrt(k_p² λ_max(M^-1)) <= k_p sqrt(Σ
1/m_j) = c_ω / T`` (100 rad/s at 1 kHz), far below the sampling rate (``c_ω = 0.2``
already fails the two-period-delay test on the xArm7 and the z1).  The damping aims at
critical damping of each joint's *largest* inertia: a heavy joint whose smallest inertia
is tiny (a shoulder, light when the arm is folded, light in ``M^-1`` through the
coupling) is otherwise left with a damping ratio ``sqrt(m_j / M̄_j)`` (0.1 on the
Panda's first joint) and swings back out past its goal; at the smaller inertias it is
overdamped, which is slow, not oscillating.  Where the stability budget does not allow
critical damping everywhere, every joint of the arm gives up the same share, so that
they keep one damping ratio ``ζ s_i``.  The saturation keeps the saturated tracking
torque (norm ``k_p μ_o``) to a quarter of the tightest joint's headroom above gravity.
``ρ`` and ``μ_ε`` are left at 0 (they take a constant share of every joint's budget); a
scenario may set them.

Explicit gains win: the rule fills only what the caller did not give.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from coavoid.control.gains import ArmGains
from coavoid.model.bounds import CellBounds, cell_bounds, tightest_room

__all__ = ["C_OMEGA", "C_TAU", "C_V", "C_V_JOINT", "DEFAULT_PERIOD", "ZETA", "ZETA_BOUNDED",
           "auto_gains"]

C_OMEGA = 0.1
"""Largest mode frequency times the control period."""
C_V = 0.35
"""Largest ``λ_max(K_v M^-1)`` over the sampled configurations times the control period."""
ZETA = 0.5
"""Damping ratio, on each joint's largest inertia, that the damping aims at."""
C_V_JOINT = 0.05
"""Bounded law: the largest damping rate ``k_v,j / m_j`` of one joint times the period."""
ZETA_BOUNDED = 1.0
"""Bounded law: the damping ratio, on each joint's smallest inertia, at which it stops."""
C_TAU = 0.25
"""Share of the tightest joint's headroom above gravity the saturated tracking may use."""
DEFAULT_PERIOD = 1e-3
"""The period [s] the rule assumes for a continuous-time run."""


def auto_gains(cell: Any, *, control_period: float = 0.0, bounds: CellBounds | None = None,
               effort_limit: np.ndarray | None = None, bounded: bool = False,
               **given: Any) -> tuple[ArmGains, ...]:
    """Return one :class:`~coavoid.control.gains.ArmGains` per arm by the rule above.

    Args:
        cell: The cell.
        control_period: The control period [s]; ``0``: :data:`DEFAULT_PERIOD`.
        bounds: The cell's sampled bounds (``None``: sampled here).
        effort_limit: Stacked effort limits [N m] (``None``: the arms').
        bounded: Gains for the bounded-torque law (its damping rule, above).
        **given: ArmGains fields given explicitly (the same for every arm); they win
            over the rule (``k_v`` given replaces the per-joint damping).

    Returns:
        The gains, one per arm.
    """
    T = control_period if control_period > 0.0 else DEFAULT_PERIOD
    b = cell_bounds(cell) if bounds is None else bounds
    eff = (cell.stacked_limits("effort_limit") if effort_limit is None
           else np.asarray(effort_limit, dtype=float))
    out = []
    for s, minv in zip(cell.slices, b.inv_mass_samples, strict=True):
        k_p = float(given.get("k_p", (C_OMEGA / T) / math.sqrt(float(np.sum(b.inv_mass[s])))))
        if bounded:
            m = 1.0 / b.inv_mass[s]
            k_v = np.minimum(C_V_JOINT * m / T, 2.0 * ZETA_BOUNDED * k_p * np.sqrt(m))
        else:
            d = 2.0 * ZETA * k_p * np.sqrt(b.mass[s])
            root = np.sqrt(d)
            lam = (1.0 + b.margin) * float(np.max(np.linalg.eigvalsh(
                root[None, :, None] * minv * root[None, None, :])[:, -1]))
            k_v = d * min(1.0, C_V / (T * lam))
        room = tightest_room(eff[s], b.gravity[s])
        # no room above gravity leaves the budget infeasible (the validator says so): the
        # saturation is then kept small rather than absent
        mu_o = C_TAU * max(room, 1e-3) / k_p if math.isfinite(room) else math.inf
        fields: dict[str, Any] = dict(k_p=k_p, mu_o=mu_o, rho=0.0, mu_eps=0.0,
                                      k_v=float(np.max(k_v)),
                                      k_v_joints=tuple(float(x) for x in k_v))
        fields.update(given)
        if "k_v" in given and "k_v_joints" not in given:
            fields["k_v_joints"] = None
        out.append(ArmGains(**fields))
    return tuple(out)
