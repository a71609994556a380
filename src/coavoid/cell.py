"""A cell: several arms, their collision pairs, and the per-step :class:`State`.

Joint vectors of all arms are stacked: arm ``a`` owns the columns
``offsets[a]:offsets[a+1]`` of ``q``.  A collision pair ``k`` between arms ``i`` and
``j`` has one row ``grad[k]`` of length ``N`` (all joints) holding ``g_ki`` in arm
i's columns and ``g_kj`` in arm j's, so that ``phidot = grad @ qd`` and the
avoidance torque of every arm is ``-grad.T @ (k_a W V_a')``: no term can land in
the wrong joint columns.

The State is computed once per evaluation from ``(q, qd)`` and is read-only to
the controller, the integrator and the recorder.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit

from .arms.planar import PlanarArm, dynamics_terms, point_kinematics
from .errors import InputError
from .geometry.points import point_pair


@dataclass(frozen=True, kw_only=True)
class Pair:
    """Collision pair ``k``: the end-effector points of arms ``arm_i`` and ``arm_j``.

    ``r`` [m] bounds the collision set ``phi <= r``; avoidance acts for ``phi <= R``.
    ``k_a`` and ``delta`` are the pair's avoidance gain and weight constant.
    """

    arm_i: int
    arm_j: int
    r: float
    R: float
    k_a: float
    delta: float
    name: str = ""


@dataclass(frozen=True, slots=True)
class State:
    """Everything computed from ``(q, qd)`` of all arms at one instant.

    Shapes: ``N`` stacked joints, ``P`` pairs.  ``M`` is block diagonal (N, N);
    ``h = C qd`` and ``G`` are (N,); ``phi``, ``phidot`` (P,); ``grad`` and
    ``tangent`` (P, N); ``witness`` (P, 2, 3) the witness points of each pair.
    """

    q: np.ndarray
    qd: np.ndarray
    M: np.ndarray
    h: np.ndarray
    G: np.ndarray
    phi: np.ndarray
    grad: np.ndarray
    phidot: np.ndarray
    tangent: np.ndarray
    witness: np.ndarray


@njit(cache=True)
def _planar_cell_state(
    q, qd, offsets, lengths, masses, com, inertias, bases, gravity, pair_arms
):  # pragma: no cover - compiled
    n = q.shape[0]
    n_arms = offsets.shape[0] - 1
    n_pairs = pair_arms.shape[0]
    M = np.zeros((n, n))
    h = np.zeros(n)
    G = np.zeros(n)
    ee_p = np.zeros((n_arms, 3))
    ee_J = np.zeros((n_arms, 3, n))
    for a in range(n_arms):
        s, e = offsets[a], offsets[a + 1]
        Ma, ha, Ga = dynamics_terms(
            q[s:e], qd[s:e], lengths[s:e], masses[s:e], com[s:e], inertias[s:e],
            bases[a], gravity,
        )
        M[s:e, s:e] = Ma
        h[s:e] = ha
        G[s:e] = Ga
        p, J = point_kinematics(q[s:e], lengths[s:e], bases[a], e - s - 1, lengths[e - 1])
        ee_p[a] = p
        ee_J[a, :, s:e] = J
    phi = np.zeros(n_pairs)
    phidot = np.zeros(n_pairs)
    grad = np.zeros((n_pairs, n))
    tangent = np.zeros((n_pairs, n))
    witness = np.zeros((n_pairs, 2, 3))
    for k in range(n_pairs):
        i, j = pair_arms[k, 0], pair_arms[k, 1]
        f, g_i, g_j, t_i, t_j = point_pair(ee_p[i], ee_J[i], ee_p[j], ee_J[j])
        phi[k] = f
        grad[k] = g_i + g_j  # each is zero outside its own arm's columns
        tangent[k] = t_i + t_j
        phidot[k] = grad[k] @ qd
        witness[k, 0] = ee_p[i]
        witness[k, 1] = ee_p[j]
    return M, h, G, phi, grad, phidot, tangent, witness


class Cell:
    """Arms sharing a workspace and the collision pairs between them.

    ``pairs`` default to every pair of distinct arms with the given ``r``, ``R``,
    ``k_a``, ``delta``.  Arms may have different joint counts.
    """

    def __init__(self, arms: Sequence[PlanarArm], pairs: Sequence[Pair]) -> None:
        if len(arms) < 1:
            raise InputError("a cell needs at least one arm")
        self.arms: tuple[PlanarArm, ...] = tuple(arms)
        self.pairs: tuple[Pair, ...] = tuple(pairs)
        for p in self.pairs:
            if not (0 <= p.arm_i < len(arms) and 0 <= p.arm_j < len(arms)) or p.arm_i == p.arm_j:
                raise InputError(f"pair {p.name or (p.arm_i, p.arm_j)}: needs two distinct arms")
            if not 0 < p.r < p.R:
                raise InputError(f"pair {p.name}: need 0 < r < R")
        dofs = [a.n_dof for a in self.arms]
        self.offsets = np.concatenate([[0], np.cumsum(dofs)]).astype(np.int64)
        self.n_dof = int(self.offsets[-1])
        self.slices = tuple(slice(int(s), int(e)) for s, e in zip(self.offsets[:-1],
                                                                   self.offsets[1:], strict=True))
        self.pair_arms = np.array([[p.arm_i, p.arm_j] for p in self.pairs],
                                  dtype=np.int64).reshape(-1, 2)
        self.r = np.array([p.r for p in self.pairs], dtype=float)
        self.R = np.array([p.R for p in self.pairs], dtype=float)
        self.k_a = np.array([p.k_a for p in self.pairs], dtype=float)
        self.delta = np.array([p.delta for p in self.pairs], dtype=float)
        self._lengths = np.concatenate([a.lengths for a in self.arms])
        self._masses = np.concatenate([a.masses for a in self.arms])
        self._com = np.concatenate([a.com for a in self.arms])
        self._inertias = np.concatenate([a.inertias for a in self.arms])
        self._bases = np.array([a.base for a in self.arms], dtype=float)
        self._gravity = np.asarray(self.arms[0].gravity, dtype=float)
        if any(not np.array_equal(a.gravity, self._gravity) for a in self.arms):
            raise InputError("all arms of a cell share one gravity vector")

    @property
    def n_arms(self) -> int:
        return len(self.arms)

    @property
    def n_pairs(self) -> int:
        return len(self.pairs)

    def pair_names(self) -> list[str]:
        return [p.name or f"{self.arms[p.arm_i].name}-{self.arms[p.arm_j].name}"
                for p in self.pairs]

    def split(self, x: np.ndarray) -> list[np.ndarray]:
        """Per-arm views of a stacked joint vector."""
        return [x[s] for s in self.slices]

    def kernel_args(self) -> tuple:
        """Parameters of the compiled state kernel after ``(q, qd)``."""
        return (self.offsets, self._lengths, self._masses, self._com, self._inertias,
                self._bases, self._gravity, self.pair_arms)

    def state(self, q: np.ndarray, qd: np.ndarray) -> State:
        """Compute the :class:`State` at ``(q, qd)`` (stacked over arms)."""
        q = np.ascontiguousarray(q, dtype=float)
        qd = np.ascontiguousarray(qd, dtype=float)
        if q.shape != (self.n_dof,) or qd.shape != (self.n_dof,):
            raise InputError(f"q and qd: expected {self.n_dof} stacked joint values each, got "
                             f"shapes {q.shape} and {qd.shape}")
        M, h, G, phi, grad, phidot, tangent, witness = _planar_cell_state(
            q, qd, self.offsets, self._lengths, self._masses, self._com, self._inertias,
            self._bases, self._gravity, self.pair_arms,
        )
        return State(q, qd, M, h, G, phi, grad, phidot, tangent, witness)

    def distances(self, q: np.ndarray) -> np.ndarray:
        """Pair distances at configuration ``q`` (stacked)."""
        return self.state(q, np.zeros_like(np.asarray(q, dtype=float))).phi

    def end_effectors(self, q: np.ndarray) -> np.ndarray:
        """End-effector positions of every arm, (n_arms, 3)."""
        return np.array([arm.end_effector(qa)[0]
                         for arm, qa in zip(self.arms, self.split(q), strict=True)])
