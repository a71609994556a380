"""Bounds of a cell's dynamics and pair rows over the arms' joint ranges.

The bounded-torque law (:mod:`coavoid.control.cooperative.budget`, ``docs/math.md``,
Bounded torques) needs, for every stacked joint ``j``, bounds that hold at every
configuration the arms can take:

* ``gravity[j]``: ``max |G_j(q)|`` [N m], the part of the joint's effort limit that the
  gravity compensation may use;
* ``inv_mass[j]``: ``max (M(q)^-1)_jj`` [1/(kg m^2)], so that a kinetic energy ``K``
  bounds the joint's speed, ``|q̇_j| <= sqrt(2 K (M^-1)_jj)``;
* ``mass[j]``: ``max M(q)_jj`` [kg m^2], the largest inertia the joint presents on its
  own, and ``inv_mass_samples``, every arm's ``M(q)^-1`` at the samples (the gains rule
  damps the first and checks its damping's stability on the second,
  :mod:`coavoid.control.cooperative.tuning`);
* ``row[c, j]``: for every collision primitive ``c`` of the cell (an end-effector point
  or a capsule), ``max |∂p/∂q_j|`` over the points ``p`` of the primitive [m/rad]; a
  pair row ``g_k = n^T (J_i(p_i) - J_j(p_j))`` then has ``|g_kj| <= row[c_i, j] +
  row[c_j, j]``;
* ``mobility[c]``: ``max λ_max(J_c M^-1 J_c^T)`` over the points of primitive ``c``
  [1/kg], its largest inverse effective mass, so that a pair's distance rate is bounded by
  the kinetic energy ``K`` of the arms: ``|φ̇_k| <= sqrt(2 K) (sqrt(mobility[c_i]) +
  sqrt(mobility[c_j]))`` (``|g q̇| <= |M^-1/2 g^T| |M^1/2 q̇|``).

They are found by sampling: ``samples`` configurations drawn uniformly within every arm's
joint limits (``[-pi, pi]`` where a joint has none) from a fixed seed, the largest value
seen multiplied by ``1 + margin``.  This is an estimate of the maximum, not a proof of
it; ``docs/math.md`` says so where the theorem uses it.  For a capsule the bound of a
point of the capsule (within its radius of the segment) is that of the segment's end
points plus the radius (a revolute joint's angular Jacobian column has norm 1), which
also covers a convex hull inside the capsule.  ``λ_max(J M^-1 J^T)`` is convex in ``J``,
which is affine along a segment, so its largest value on a segment is at an end point;
the points off the segment (within the radius) are left to the margin.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from coavoid.model.cell import Cell

__all__ = ["SAMPLES", "MARGIN", "CellBounds", "cell_bounds", "joint_box", "tightest_room"]

SAMPLES = 1500
"""Configurations sampled by default."""
MARGIN = 0.1
"""Relative margin applied to every sampled maximum."""


@dataclass(frozen=True)
class CellBounds:
    """Sampled bounds of one cell (see the module docstring).

    Attributes:
        gravity: ``max |G_j|`` over the samples, times ``1 + margin`` [N m], ``(N,)``.
        inv_mass: ``max (M^-1)_jj``, times ``1 + margin`` [1/(kg m^2)], ``(N,)``.
        mass: ``max M_jj``, times ``1 + margin`` [kg m^2], ``(N,)``.
        inv_mass_samples: Per arm, ``M^-1`` at every sample [1/(kg m^2)],
            ``(samples, n_i, n_i)``.
        row: ``max |dp/dq_j|`` of every primitive's points, times ``1 + margin``
            [m/rad], ``(C, N)`` (0 for the joints of other arms).
        pair_row: ``row[c_i] + row[c_j]`` of every pair [m/rad], ``(P, N)``.
        mobility: ``max λ_max(J M^-1 J^T)`` of every primitive, times ``(1 + margin)^2``
            [1/kg], ``(C,)``.
        pair_speed: ``sqrt(mobility[c_i]) + sqrt(mobility[c_j])`` of every pair
            [m/s per sqrt(J)]: ``|φ̇_k| <= pair_speed[k] sqrt(2 K)``, ``(P,)``.
        samples: Configurations sampled.
        margin: The relative margin.
    """

    gravity: np.ndarray
    inv_mass: np.ndarray
    mass: np.ndarray
    inv_mass_samples: tuple[np.ndarray, ...]
    row: np.ndarray
    pair_row: np.ndarray
    mobility: np.ndarray
    pair_speed: np.ndarray
    samples: int
    margin: float


def joint_box(arm: Any) -> tuple[np.ndarray, np.ndarray]:
    """Return the box the joints are sampled in: the limits, ``[-pi, pi]`` where none.

    Args:
        arm: An arm (its ``lower`` and ``upper`` limits).

    Returns:
        ``(lower, upper)`` [rad], finite.
    """
    lo = np.asarray(arm.lower, dtype=float)
    hi = np.asarray(arm.upper, dtype=float)
    return np.where(np.isfinite(lo), lo, -np.pi), np.where(np.isfinite(hi), hi, np.pi)


def tightest_room(effort: np.ndarray, gravity: np.ndarray | None = None) -> float:
    """Return the smallest room above gravity ``min_j (τ̄_j − Ḡ_j)`` over the limited joints.

    Args:
        effort: Effort limits ``τ̄_j`` [N m] (``inf``: none).
        gravity: Gravity bounds ``Ḡ_j`` [N m] of the same joints (``None``: 0).

    Returns:
        The room [N m] (negative where gravity exceeds a limit), ``inf`` when no joint has
            a finite limit.
    """
    room = np.asarray(effort, dtype=float)
    if gravity is not None:
        room = room - np.asarray(gravity, dtype=float)
    finite = np.isfinite(room)
    return float(np.min(room[finite])) if finite.any() else math.inf


def cell_bounds(cell: Cell, *, samples: int = SAMPLES, margin: float = MARGIN,
                seed: int = 0) -> CellBounds:
    """Return the sampled bounds of ``cell`` (see the module docstring).

    Args:
        cell: The cell.
        samples: Configurations to sample, >= 1.
        margin: Relative margin on every maximum, >= 0.
        seed: Seed of the sampler.

    Returns:
        The bounds.
    """
    rng = np.random.default_rng(seed)
    n = cell.n_dof
    boxes = [joint_box(arm) for arm in cell.arms]
    grav = np.zeros(n)
    inv = np.zeros(n)
    mass = np.zeros(n)
    minv = [np.zeros((samples, arm.n_dof, arm.n_dof)) for arm in cell.arms]
    n_prim = cell.n_primitives
    seg = np.zeros((n_prim, n))  # largest Jacobian column norm at a segment's end points
    radius = np.zeros(n_prim)
    mob = np.zeros(n_prim)
    for k in range(samples):
        q = np.concatenate([rng.uniform(lo, hi) for lo, hi in boxes])
        Minv = np.zeros((n, n))
        for a, (arm, sl) in enumerate(zip(cell.arms, cell.slices, strict=True)):
            qa = q[sl]
            M = np.asarray(arm.mass_matrix(qa), dtype=float)
            Mi = np.linalg.inv(M)
            Minv[sl, sl] = Mi
            minv[a][k] = Mi
            mass[sl] = np.maximum(mass[sl], np.diag(M))
            inv[sl] = np.maximum(inv[sl], np.diag(Mi))
            grav[sl] = np.maximum(grav[sl], np.abs(np.asarray(arm.gravity_vector(qa), float)))
        _, _, radius, J0, J1 = cell.primitives(q)
        for J in (J0, J1):  # (C, 3, N): the largest eigenvalue of J M^-1 J^T per primitive
            mob = np.maximum(mob, np.linalg.eigvalsh(J @ Minv @ J.transpose(0, 2, 1))[:, -1])
        seg = np.maximum(seg, np.maximum(np.linalg.norm(J0, axis=1),
                                         np.linalg.norm(J1, axis=1)))
    f = 1.0 + margin
    # a joint that moves a primitive (a non-zero column at some sample) moves every point
    # of it: within the radius of the segment, |dp/dq_j| grows by at most the radius
    row = f * np.where(seg > 0.0, seg + radius[:, None], 0.0)
    prims = np.asarray(cell.pair_prims, dtype=np.int64).reshape(-1, 2)
    pair_row = row[prims[:, 0]] + row[prims[:, 1]] if prims.size else np.zeros((0, n))
    mob = f * f * mob
    speed = (np.sqrt(mob[prims[:, 0]]) + np.sqrt(mob[prims[:, 1]]) if prims.size
             else np.zeros(0))
    return CellBounds(gravity=f * grav, inv_mass=f * inv, mass=f * mass,
                      inv_mass_samples=tuple(minv),
                      row=row, pair_row=pair_row,
                      mobility=mob, pair_speed=speed, samples=samples, margin=margin)
