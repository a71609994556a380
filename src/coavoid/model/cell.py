r"""A cell: several arms, their collision pairs, and the per-step :class:`State`.

Primitives.  Every collision primitive is a capsule fixed to one body of one arm: a
segment ``a``-``b`` in the body's frame and a radius.  The paper's end-effector point is
the degenerate capsule ``a = b`` = tip, radius 0 (primitive index ``-1`` of an arm).  A
pair joins two primitives of different arms, or of one arm (self-collision).

Joint vectors of all arms are stacked: arm ``a`` owns the columns
``offsets[a]:offsets[a+1]`` of ``q``.  A collision pair ``k`` between arms ``i`` and
``j`` has one row ``grad[k]`` of length ``N`` (all joints) holding ``g_ki`` in arm
i's columns and ``g_kj`` in arm j's, so that ``phidot = grad @ qd`` and the
avoidance torque of every arm is ``-grad.T @ (k_a W V_a')``: no term can land in
the wrong joint columns.  For end-effector points (see ``docs/math.md``, Pairs, distance
and its rate, and Correction 1 there for the true rate):

.. math::

    \phi_k = |p_i - p_j|,\quad n = (p_j - p_i)/\phi_k,\quad
    g_{ki} = -n^T J_i,\quad g_{kj} = n^T J_j,\quad
    \dot\phi_k = g_{ki} \dot q_i + g_{kj} \dot q_j

Convex meshes.  Optionally each capsule has a convex hull of its body's collision geometry
(``Cell(..., meshes=...)``), which the capsule encloses.  A pair whose two primitives both
have a hull takes the exact convex-mesh distance (coal; signed, ``-(penetration depth)``
under overlap) as ``phi``, with its witness points and the rows from the body Jacobians
at them.  The capsules stay the broad phase: a hull inside a capsule is at least as far
from anything as the capsule, so the capsule ``phi`` is a lower bound of the mesh ``phi``
and a pair whose capsule ``phi`` (or bounding-sphere bound) is above its R cannot act;
only pairs whose capsule ``phi <= R`` are refined with coal.

The State is computed once per evaluation from ``(q, qd)`` and is read-only to
the controller, the integrator and the recorder.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from coavoid.errors import InputError
from coavoid.model.arms.base import Arm
from coavoid.model.cell_kernels import (
    capsule_pairs,
    capsule_rates,
    chain_cell_state,
    mesh_rows,
    place_capsules,
    place_rates,
    planar_cell_state,
)
from coavoid.model.geometry.meshes import ConvexShape, make_request

#: the code of each compiled kernel in :func:`~coavoid.model.cell_kernels.chain_cell_state`
_KERNEL_CODES = {"planar": 0, "serial": 1}


@dataclass(frozen=True, kw_only=True)
class Capsule:
    """A capsule fixed to one body of an arm.

    Attributes:
        body: The body: 0 = the fixed base, k = the body moved by joint k.
        a: One end of the capsule's segment, in that body's frame (3 values) [m].
        b: The other end, in that body's frame (3 values) [m].
        radius: The capsule's radius [m], ``>= 0``.
        name: Label of the capsule (messages, drawings).
    """

    body: int
    a: tuple[float, ...]
    b: tuple[float, ...]
    radius: float
    name: str = ""


@dataclass(frozen=True, kw_only=True)
class Pair:
    """Collision pair ``k`` between a primitive of arm ``arm_i`` and one of arm ``arm_j``.

    For capsules ``phi`` is the surface distance (segment distance minus both radii).

    Attributes:
        arm_i: Index of the first arm in the cell.
        arm_j: Index of the second arm (equal to ``arm_i`` for self-collision).
        r: The collision distance [m]: the collision set is ``phi <= r``; ``0 < r < R``.
        R: The avoidance distance [m]: avoidance acts for ``phi <= R``.
        k_a: The pair's avoidance gain (``k_a`` of the law, see ``docs/math.md``).
        delta: The pair's weight constant ``delta`` [m/s] (``W = delta - phidot``).
        name: Label of the pair (default ``"<arm_i>-<arm_j>"`` in :meth:`Cell.pair_names`).
        prim_i: Primitive of arm ``arm_i``: ``-1`` the end-effector point, ``c >= 0`` the
            arm's capsule ``c``.
        prim_j: Primitive of arm ``arm_j``, as ``prim_i``.
    """

    arm_i: int
    arm_j: int
    r: float
    R: float
    k_a: float
    delta: float
    name: str = ""
    prim_i: int = -1
    prim_j: int = -1


@dataclass(frozen=True, slots=True)
class State:
    """Everything computed from ``(q, qd)`` of all arms at one instant.

    Shapes: ``N`` stacked joints, ``P`` pairs.  Pairs that the broad phase skipped have
    ``phi`` = a lower bound above their R and zero rows.  Mesh pairs whose capsule
    ``phi`` is above R keep the capsule values (``phi`` a lower bound above R, the
    capsule's rows); ``phi <= R`` holds exactly where the mesh distance is ``<= R``.

    Attributes:
        q: Stacked joint angles ``(N,)`` [rad].
        qd: Stacked joint velocities ``(N,)`` [rad/s].
        M: Inertia matrix ``(N, N)`` [kg m^2], block diagonal.
        h: ``C qd``, Coriolis and centrifugal torques ``(N,)`` [N m].
        G: Gravity torques ``(N,)`` [N m].
        phi: Pair distances ``(P,)`` [m].
        grad: Pair rows ``(P, N)`` [m/rad], ``phidot = grad @ qd``.
        phidot: Pair distance rates ``(P,)`` [m/s].
        tangent: Pair tangent rows ``(P, N)`` [m/rad] (the deadlock perturbation's
            direction, ``right(n)`` mapped through the Jacobians).
        witness: Witness points ``(P, 2, 3)`` [m] of each pair (on primitive i, then j).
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
    narrow: np.ndarray | None = None
    """Pairs that passed the broad phase (``None``: no broad phase, all exact)."""
    refined: np.ndarray | None = None
    """Pairs whose ``phi`` is the exact convex-mesh distance (coal) at this instant
    (``None``: the cell has no mesh pairs)."""


class Cell:
    """Arms sharing a workspace and the collision pairs between them.

    ``capsules`` gives each arm's capsules (a sequence per arm, may be empty); pairs refer
    to them by index.  Arms may have different joint counts and kinds (anything with the
    protocol :class:`~coavoid.model.arms.base.Arm`).

    ``meshes`` (optional) gives, per arm, one entry per capsule (same indexing): the
    :class:`~coavoid.model.geometry.meshes.ConvexShape` of that capsule's body in the body frame,
    which the capsule must enclose, or ``None``.  A pair whose two primitives both have a
    hull gets the exact convex-mesh distance as ``phi`` (coal: GJK, EPA under
    penetration), the witness points coal returns, and the rows from the body Jacobians
    at them (``grad = n^T (J(w_b) - J(w_a))``, ``tangent = right(n)^T (J(w_a) - J(w_b))``,
    ``phidot = grad qd``).  The capsules are its broad phase: since each capsule encloses
    its hull, the capsule ``phi`` is a lower bound of the mesh ``phi`` (separated, and
    under overlap while the capsule axes do not cross), so a pair whose capsule ``phi`` or
    bounding-sphere bound is above its R is left exactly as without meshes, and only pairs
    with capsule ``phi <= R`` are refined (all mesh pairs with ``broad_phase=False``).
    ``State.refined`` marks them.  Primitives without a hull (the end-effector point, or
    ``None``) keep their capsule results.  The cell keeps the hulls alive: coal's distance
    functors hold raw references to them.

    ``compiled`` (default): when every arm is a compiled chain (planar, or a plain
    revolute URDF chain), the whole State (dynamics, frames, primitives, pairs) comes from
    one compiled call, :func:`~coavoid.model.cell_kernels.chain_cell_state`; ``False``
    keeps the per-arm Python path (Pinocchio's CRBA and RNEA for URDF arms), which it
    equals to rounding.

    Args:
        arms: The arms, at least one (anything with the protocol
            :class:`~coavoid.model.arms.base.Arm`).
        pairs: The collision pairs.
        capsules: Per arm, its capsules (``None``: no capsules on any arm).
        broad_phase: Skip the exact distance of pairs whose bounding spheres are farther
            apart than R.
        meshes: Per arm, one :class:`~coavoid.model.geometry.meshes.ConvexShape` or
            ``None`` per capsule (``None``: capsules only).
        compiled: Use the fused compiled cell kernel when every arm has one.

    Attributes:
        arms: The arms, in order.
        pairs: The collision pairs, in order.
        capsules: Per arm, its capsules.
        offsets: Column offsets of the arms in the stacked joint vector, ``(n_arms + 1,)``.
        n_dof: Number of stacked joints ``N``.
        slices: Per arm, the slice of its columns.
        pair_arms: ``(P, 2)`` the two arm indices of each pair.
        r: ``(P,)`` collision distances [m].
        R: ``(P,)`` avoidance distances [m].
        k_a: ``(P,)`` avoidance gains.
        delta: ``(P,)`` weight constants [m/s].
        pair_prims: ``(P, 2)`` the two primitives of each pair in the cell's primitive
            table (per arm its end-effector point first, then its capsules).
        fast: True when the fused planar kernel serves the whole cell (planar arms,
            end-effector pairs between distinct arms only).

    Raises:
        InputError: If there is no arm, ``capsules`` or ``meshes`` does not have one
            entry per arm (and per capsule), a capsule's body or radius is invalid, a
            pair refers to a missing arm or primitive, joins a primitive to itself or has
            not ``0 < r < R``, or the arms of a fast cell have different gravity vectors.
    """

    def __init__(self, arms: Sequence[Arm], pairs: Sequence[Pair],
                 capsules: Sequence[Sequence[Capsule]] | None = None, *,
                 broad_phase: bool = True,
                 meshes: Sequence[Sequence[ConvexShape | None]] | None = None,
                 compiled: bool = True) -> None:
        if len(arms) < 1:
            raise InputError("a cell needs at least one arm")
        #: the arms (``Any``: the cell's kernels and its users read model-specific members,
        #: e.g. the ``lengths`` of ``compiled_kernel == "planar"`` arms)
        self.arms: tuple[Any, ...] = tuple(arms)
        self.pairs: tuple[Pair, ...] = tuple(pairs)
        caps = [tuple(c) for c in capsules] if capsules is not None else [()] * len(arms)
        if len(caps) != len(arms):
            raise InputError("capsules: need one sequence per arm")
        self.capsules: tuple[tuple[Capsule, ...], ...] = tuple(caps)
        #: skip the exact distance of pairs whose bounding spheres are farther apart than R
        self.broad_phase = bool(broad_phase)
        names = [a.name for a in self.arms]
        #: unique labels of the arms (their names, with the index appended when repeated)
        self.labels: tuple[str, ...] = tuple(
            nm if names.count(nm) == 1 else f"{nm}{i}" for i, nm in enumerate(names))
        for arm, cs in zip(self.arms, self.capsules, strict=True):
            for c in cs:
                if not 0 <= c.body <= arm.n_dof or not c.radius >= 0:
                    raise InputError(f"capsule {c.name!r} of arm {arm.name}: body must be in "
                                     f"0..{arm.n_dof} and radius >= 0")
        for p in self.pairs:
            label = p.name or (p.arm_i, p.arm_j)
            if not (0 <= p.arm_i < len(arms) and 0 <= p.arm_j < len(arms)):
                raise InputError(f"pair {label}: arm index out of range")
            for arm_idx, prim in ((p.arm_i, p.prim_i), (p.arm_j, p.prim_j)):
                if not -1 <= prim < len(self.capsules[arm_idx]):
                    raise InputError(f"pair {label}: no primitive {prim} on arm {arm_idx}")
            if p.arm_i == p.arm_j and p.prim_i == p.prim_j:
                raise InputError(f"pair {label}: a pair within one arm needs two distinct "
                                 "primitives")
            if not 0 < p.r < p.R:
                raise InputError(f"pair {label}: need 0 < r < R")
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
        # primitive table: per arm its end-effector point first, then its capsules
        self._prim0 = np.cumsum([0] + [1 + len(c) for c in self.capsules]).astype(np.int64)
        self.pair_prims = np.array(
            [[self._prim0[p.arm_i] + 1 + p.prim_i, self._prim0[p.arm_j] + 1 + p.prim_j]
             for p in self.pairs], dtype=np.int64).reshape(-1, 2)
        self._cap_arrays = [
            (np.array([c.body for c in cs], dtype=np.int64),
             np.array([c.a for c in cs], dtype=float).reshape(-1, 3),
             np.array([c.b for c in cs], dtype=float).reshape(-1, 3),
             np.array([c.radius for c in cs], dtype=float))
            for cs in self.capsules]
        self._radii = np.zeros(int(self._prim0[-1]))
        for a, (_, _, _, radii) in enumerate(self._cap_arrays):
            self._radii[self._prim0[a] + 1:self._prim0[a + 1]] = radii
        self._ee_used = [any((p.arm_i == a and p.prim_i == -1) or (p.arm_j == a and p.prim_j == -1)
                             for p in self.pairs) for a in range(len(self.arms))]
        self._setup_meshes(meshes)
        self._chain: tuple | None = None
        if compiled:
            self._setup_chain_kernel()
        self.fast = (all(a.compiled_kernel == "planar" for a in self.arms)
                     and all(p.prim_i == -1 and p.prim_j == -1 and p.arm_i != p.arm_j
                             for p in self.pairs))
        if self.fast:
            self._lengths = np.concatenate([a.lengths for a in self.arms])
            self._masses = np.concatenate([a.masses for a in self.arms])
            self._com = np.concatenate([a.com for a in self.arms])
            self._inertias = np.concatenate([a.inertias for a in self.arms])
            self._bases = np.array([a.base for a in self.arms], dtype=float)
            self._gravity = np.asarray(self.arms[0].gravity, dtype=float)
            if any(not np.array_equal(a.gravity, self._gravity) for a in self.arms):
                raise InputError("all arms of a cell share one gravity vector")

    def _setup_chain_kernel(self) -> None:
        """Build the flat parameter tables for :func:`chain_cell_state`.

        Only when every arm is a compiled chain (planar, or a plain revolute URDF chain);
        else ``_chain`` stays ``None``.
        """
        kinds = []
        for arm in self.arms:
            if arm.compiled_kernel not in _KERNEL_CODES:
                return
            kinds.append(_KERNEL_CODES[arm.compiled_kernel])
        n, A = self.n_dof, len(self.arms)
        lengths, masses, com, inertias = (np.zeros(n) for _ in range(4))
        p_bases, p_gravity = np.zeros((A, 3)), np.zeros((A, 2))
        place, axes = np.zeros((n, 4, 4)), np.zeros((n, 3))
        s_bases, s_masses = np.zeros((A, 4, 4)), np.zeros(n)
        levers, s_inertias, s_gravity = np.zeros((n, 3)), np.zeros((n, 3, 3)), np.zeros((A, 3))
        bodies: list[int] = []
        a_loc: list[tuple[float, ...]] = []
        b_loc: list[tuple[float, ...]] = []
        for a, (arm, sl, kind) in enumerate(zip(self.arms, self.slices, kinds, strict=True)):
            if kind == 0:
                lengths[sl], masses[sl], com[sl] = arm.lengths, arm.masses, arm.com
                inertias[sl], p_bases[a] = arm.inertias, arm.base
                p_gravity[a] = np.asarray(arm.gravity, dtype=float)[:2]
            else:
                ch = arm.serial_chain
                place[sl], axes[sl], s_bases[a] = ch.placements, ch.axes, ch.base
                s_masses[sl], levers[sl], s_inertias[sl] = ch.masses, ch.levers, ch.inertias
                s_gravity[a] = arm.gravity
            # the end-effector point is the degenerate capsule of primitive 0 of the arm
            ee_local = tuple(float(x) for x in arm.ee_local)
            bodies.append(int(arm.ee_body))
            a_loc.append(ee_local)
            b_loc.append(ee_local)
            for c in self.capsules[a]:
                bodies.append(c.body)
                a_loc.append(c.a)
                b_loc.append(c.b)
        body0 = np.cumsum([0] + [arm.n_dof + 1 for arm in self.arms]).astype(np.int64)
        self._chain = (
            self.offsets, np.array(kinds, dtype=np.int64), self._prim0, body0,
            (lengths, masses, com, inertias, p_bases, p_gravity),
            (place, axes, s_bases, s_masses, levers, s_inertias, s_gravity),
            np.array(bodies, dtype=np.int64), np.array(a_loc, dtype=float).reshape(-1, 3),
            np.array(b_loc, dtype=float).reshape(-1, 3), self._radii, self.pair_prims)

    def _setup_meshes(self, meshes: Sequence[Sequence[ConvexShape | None]] | None) -> None:
        """Validate ``meshes`` and prepare one coal distance functor per mesh pair."""
        self._needs_frames = [len(c) > 0 for c in self.capsules]
        #: per arm, the hull of each capsule's body (``None``: capsules only)
        self.meshes: tuple[tuple[ConvexShape | None, ...], ...] | None = None
        self._mesh_k = np.zeros(0, dtype=np.int64)  # pairs with a hull on both sides
        if meshes is None:
            return
        ms = [tuple(m) for m in meshes]
        if len(ms) != len(self.arms):
            raise InputError("meshes: need one sequence per arm")
        for a, (arm, m, cs) in enumerate(zip(self.arms, ms, self.capsules, strict=True)):
            if len(m) != len(cs):
                raise InputError(f"meshes of arm {a} ({arm.name}): need one entry per capsule "
                                 f"({len(cs)}), got {len(m)}")
            for c, shape in enumerate(m):
                if shape is not None and not isinstance(shape, ConvexShape):
                    raise InputError(f"meshes of arm {a} ({arm.name}), entry {c}: expected a "
                                     f"ConvexShape or None, got {type(shape).__name__}")
        self.meshes = tuple(ms)
        # stacked bodies of all arms: arm a's body b is row body0[a] + b
        self._body0 = np.cumsum([0] + [arm.n_dof + 1 for arm in self.arms]).astype(np.int64)
        import coal  # here, not at import: coal loads only for mesh geometry

        ks, rows, funcs = [], [], []
        for k, p in enumerate(self.pairs):
            if p.prim_i < 0 or p.prim_j < 0:
                continue
            sa, sb = ms[p.arm_i][p.prim_i], ms[p.arm_j][p.prim_j]
            if sa is None or sb is None:
                continue
            ba = int(self._body0[p.arm_i]) + self.capsules[p.arm_i][p.prim_i].body
            bb = int(self._body0[p.arm_j]) + self.capsules[p.arm_j][p.prim_j].body
            ks.append(k)
            rows.append((ba, bb))
            # the functor references the two geometries, which self.meshes keeps alive
            funcs.append(coal.ComputeDistance(sa.geometry, sb.geometry))
        self._mesh_k = np.array(ks, dtype=np.int64)
        self._mesh_bodies = np.array(rows, dtype=np.int64).reshape(-1, 2)
        self._mesh_calls = [(f, ba, bb) for f, (ba, bb) in zip(funcs, rows, strict=True)]
        self._mesh_slot = -np.ones(self.n_pairs, dtype=np.int64)
        self._mesh_slot[self._mesh_k] = np.arange(len(ks))
        n_bodies = int(self._body0[-1])
        self._transforms = [coal.Transform3s() for _ in range(n_bodies)]
        self._coal_request = make_request()
        self._coal_result = coal.DistanceResult()
        arm_of = np.repeat(np.arange(len(self.arms)), np.diff(self._body0))
        used = sorted({b for pair in rows for b in pair})
        #: arms with mesh pairs, and per arm the bodies (local index) whose hulls are used
        self._mesh_arms = sorted({int(arm_of[b]) for b in used})
        self._mesh_locals = {a: [b - int(self._body0[a]) for b in used if arm_of[b] == a]
                             for a in self._mesh_arms}

    @property
    def n_arms(self) -> int:
        """Number of arms."""
        return len(self.arms)

    @property
    def n_pairs(self) -> int:
        """Number of collision pairs ``P``."""
        return len(self.pairs)

    @property
    def n_primitives(self) -> int:
        """Number of collision primitives ``C``, the rows of :meth:`primitives`.

        Per arm its end-effector point, then its capsules.
        """
        return int(self._prim0[-1])

    def pair_names(self) -> list[str]:
        """Return the label of every pair.

        Returns:
            Per pair its ``name``, or ``"<label_i>-<label_j>"`` from the arms'
                :attr:`labels` when it has none.
        """
        return [p.name or f"{self.labels[p.arm_i]}-{self.labels[p.arm_j]}" for p in self.pairs]

    def joint_labels(self) -> list[str]:
        """Return the label of every stacked joint: ``"ARM/JOINT"``.

        ``ARM`` is the arm's label (:attr:`labels`), ``JOINT`` the joint's name in the
        model, or ``j<k>`` (``k`` from 1) when the model names none.

        Returns:
            One label per stacked joint.
        """
        out = []
        for label, arm in zip(self.labels, self.arms, strict=True):
            names = tuple(getattr(arm, "joint_names", ()) or ())
            for k in range(arm.n_dof):
                name = names[k] if k < len(names) and names[k] else f"j{k + 1}"
                out.append(f"{label}/{name}")
        return out

    def stacked_limits(self, name: str) -> np.ndarray:
        """Return one limit of every arm, stacked in the cell's joint order.

        Args:
            name: ``"lower"``, ``"upper"``, ``"effort_limit"`` or ``"velocity_limit"``.

        Returns:
            The values, ``(N,)`` (``±inf`` where there is none).
        """
        if not self.arms:
            return np.zeros(0)
        return np.concatenate([np.asarray(getattr(arm, name), dtype=float).reshape(arm.n_dof)
                               for arm in self.arms])

    def split(self, x: np.ndarray) -> list[np.ndarray]:
        """Return per-arm views of a stacked joint vector.

        Args:
            x: A stacked joint vector ``(N,)``.

        Returns:
            One view per arm, ``x[offsets[a]:offsets[a+1]]``.
        """
        return [x[s] for s in self.slices]

    def kernel_args(self) -> tuple:
        """Return the parameters of the compiled planar state kernel after ``(q, qd)``.

        Returns:
            ``(offsets, lengths, masses, com, inertias, bases, gravity, pair_arms)``, the
                arguments of :func:`~coavoid.model.cell_kernels.planar_cell_state` after
                ``q`` and ``qd``.

        Raises:
            InputError: If the cell is not :attr:`fast`.
        """
        if not self.fast:
            raise InputError("this cell has no fused planar kernel")
        return (self.offsets, self._lengths, self._masses, self._com, self._inertias,
                self._bases, self._gravity, self.pair_arms)

    def state(self, q: np.ndarray, qd: np.ndarray) -> State:
        """Compute the :class:`State` at ``(q, qd)`` (stacked over arms).

        Args:
            q: Stacked joint angles ``(N,)`` [rad].
            qd: Stacked joint velocities ``(N,)`` [rad/s].

        Returns:
            The state: dynamics, pair distances, rows, rates and witness points.

        Raises:
            InputError: If ``q`` or ``qd`` does not have shape ``(N,)``.
        """
        q = np.ascontiguousarray(q, dtype=float)
        qd = np.ascontiguousarray(qd, dtype=float)
        if q.shape != (self.n_dof,) or qd.shape != (self.n_dof,):
            raise InputError(f"q and qd: expected {self.n_dof} stacked joint values each, got "
                             f"shapes {q.shape} and {qd.shape}")
        if self.fast:
            M, h, G, phi, grad, phidot, tangent, witness = planar_cell_state(
                q, qd, self.offsets, self._lengths, self._masses, self._com, self._inertias,
                self._bases, self._gravity, self.pair_arms,
            )
            return State(q, qd, M, h, G, phi, grad, phidot, tangent, witness)
        return self._generic_state(q, qd)

    def _frames(self, q: np.ndarray) -> list[tuple[np.ndarray, ...] | None]:
        """Return ``arm.link_frames`` of every arm that has capsules (``None`` for others).

        Computed once per evaluation and shared by the capsules and the meshes.
        """
        return [arm.link_frames(q[sl]) if need else None
                for arm, sl, need in zip(self.arms, self.slices, self._needs_frames, strict=True)]

    def primitives(self, q: np.ndarray) -> tuple[np.ndarray, ...]:
        """Return world end points, radii and end-point Jacobians of every primitive.

        End-effector points that no pair uses are left at zero.

        Args:
            q: Stacked joint angles ``(N,)`` [rad].

        Returns:
            ``(p0, p1, radius, J0, J1)`` over the ``C`` primitives of the cell: end
                points ``(C, 3)`` [m], radii ``(C,)`` [m] and the end points' linear
                Jacobians ``(C, 3, N)`` [m/rad].
        """
        q = np.ascontiguousarray(q, dtype=float)
        return self._place(q, self._frames(q))

    def _place(self, q: np.ndarray, frames: list[tuple[np.ndarray, ...] | None]
               ) -> tuple[np.ndarray, ...]:
        n = self.n_dof
        n_prim = int(self._prim0[-1])
        p0 = np.zeros((n_prim, 3))
        p1 = np.zeros((n_prim, 3))
        J0 = np.zeros((n_prim, 3, n))
        J1 = np.zeros((n_prim, 3, n))
        for a, arm in enumerate(self.arms):
            sl = self.slices[a]
            i0 = int(self._prim0[a])
            if self._ee_used[a]:
                pe, Je = arm.end_effector(q[sl])
                p0[i0] = pe
                p1[i0] = pe
                J0[i0, :, sl] = Je
                J1[i0, :, sl] = Je
            fr = frames[a]
            if fr is not None:
                bodies, a_loc, b_loc, _ = self._cap_arrays[a]
                Rm, o, Jv, Jw = fr
                place_capsules(Rm, o, Jv, Jw, bodies, a_loc, b_loc, sl.start, i0 + 1,
                                p0, p1, J0, J1)
        return p0, p1, self._radii, J0, J1

    def _refine_meshes(self, frames: list[tuple[np.ndarray, ...] | None], qd: np.ndarray,
                       cull: np.ndarray, phi: np.ndarray, grad: np.ndarray,
                       phidot: np.ndarray, tangent: np.ndarray, witness: np.ndarray
                       ) -> np.ndarray:
        """Replace capsule results of mesh pairs with ``phi <= cull`` by mesh results.

        In place; return the mask of refined pairs.
        """
        refined = np.zeros(self.n_pairs, dtype=bool)
        cand = self._mesh_k[phi[self._mesh_k] <= cull[self._mesh_k]]
        if cand.shape[0] == 0:
            return refined
        refined[cand] = True
        slots = self._mesh_slot[cand]
        bodies = self._mesh_bodies[slots]
        n_bodies = int(self._body0[-1])
        O = np.zeros((n_bodies, 3))
        JV = np.zeros((n_bodies, 3, self.n_dof))
        JW = np.zeros((n_bodies, 3, self.n_dof))
        tfs = self._transforms
        for a in self._mesh_arms:
            fr = frames[a]
            assert fr is not None  # an arm with hulls has capsules, hence frames
            Rm, o, Jv, Jw = fr
            b0, b1, sl = int(self._body0[a]), int(self._body0[a + 1]), self.slices[a]
            O[b0:b1] = o
            JV[b0:b1, :, sl] = Jv
            JW[b0:b1, :, sl] = Jw
            for local in self._mesh_locals[a]:  # place every body of this arm with a hull
                tfs[b0 + local].setTransform(Rm[local], o[local])
        req, res = self._coal_request, self._coal_result
        dist: list[float] = []
        points: list[np.ndarray] = []  # w_a, w_b, coal's normal per pair, converted once
        for slot in slots.tolist():
            func, ba, bb = self._mesh_calls[slot]
            res.clear()  # a DistanceResult keeps the minimum over calls unless cleared
            dist.append(func(tfs[ba], tfs[bb], req, res))
            points += (res.getNearestPoint1(), res.getNearestPoint2(), res.normal)
        mesh_rows(cand, np.array(dist), np.array(points).reshape(-1, 3, 3), bodies, O, JV, JW,
                   qd, phi, grad, phidot, tangent, witness)
        return refined

    def _generic_state(self, q: np.ndarray, qd: np.ndarray) -> State:
        cull = self.R if self.broad_phase else np.full(self.n_pairs, np.inf)
        if self._chain is not None:
            (offsets, kinds, prim0, body0, planar, serial, bodies, a_loc, b_loc, rad,
             pair_prims) = self._chain
            meshes = bool(self._mesh_k.size)
            M, h, G, phi, grad, phidot, tangent, witness, narrow, FR, FO, FJv, FJw = \
                chain_cell_state(q, qd, offsets, kinds, prim0, body0, planar, serial, bodies,
                                  a_loc, b_loc, rad, pair_prims, cull, meshes)
            refined = None
            if meshes:
                frames: list[tuple[np.ndarray, ...] | None] = []
                for a, arm in enumerate(self.arms):
                    b0, b1, m = int(body0[a]), int(body0[a + 1]), arm.n_dof
                    frames.append((FR[b0:b1], FO[b0:b1], FJv[b0:b1, :, :m], FJw[b0:b1, :, :m]))
                refined = self._refine_meshes(frames, qd, cull, phi, grad, phidot, tangent,
                                              witness)
            return State(q, qd, M, h, G, phi, grad, phidot, tangent, witness, narrow, refined)
        n = self.n_dof
        M = np.zeros((n, n))
        h = np.zeros(n)
        G = np.zeros(n)
        for arm, sl in zip(self.arms, self.slices, strict=True):
            Ma, ha, Ga = arm.dynamics(q[sl], qd[sl])
            M[sl, sl] = Ma
            h[sl] = ha
            G[sl] = Ga
        frames = self._frames(q)
        p0, p1, rad, J0, J1 = self._place(q, frames)
        phi, grad, phidot, tangent, witness, narrow = capsule_pairs(
            p0, p1, rad, J0, J1, self.pair_prims, cull, qd)
        refined = None
        if self._mesh_k.size:
            refined = self._refine_meshes(frames, qd, cull, phi, grad, phidot, tangent,
                                          witness)
        return State(q, qd, M, h, G, phi, grad, phidot, tangent, witness, narrow, refined)

    def pair_rates(self, q: np.ndarray, qd: np.ndarray, pairs: np.ndarray
                   ) -> tuple[np.ndarray, np.ndarray]:
        """Return ``(phi, phidot)`` of the selected pairs at ``(q, qd)``.

        Without the dynamics (M, C, G) and without the broad phase for those pairs, so
        every selected pair gets its exact distance and rate (mesh pairs their
        convex-mesh values).

        For pairs with ``phi <= R`` this agrees with :meth:`state` (there the broad phase
        never culls them and mesh pairs are refined).  It is the cheap kernel for finite
        differences of ``phidot`` along a motion: only the kinematics and the selected
        pairs are evaluated.

        Args:
            q: Stacked joint angles ``(N,)`` [rad].
            qd: Stacked joint velocities ``(N,)`` [rad/s].
            pairs: Indices of the selected pairs, ``(S,)``.

        Returns:
            ``(phi, phidot)``, each ``(S,)``: distances [m] and rates [m/s].
        """
        q = np.ascontiguousarray(q, dtype=float)
        qd = np.ascontiguousarray(qd, dtype=float)
        sel = np.asarray(pairs, dtype=np.int64)
        if self.fast:  # the fused planar kernel is already cheaper than any selection
            st = self.state(q, qd)
            return st.phi[sel], st.phidot[sel]
        frames = self._frames(q)
        if not (self._mesh_k.size and np.any(self._mesh_slot[sel] >= 0)):
            return self._capsule_rates(q, qd, frames, sel)
        p0, p1, rad, J0, J1 = self._place(q, frames)
        phi_s, grad_s, phidot_s, tangent_s, witness_s, _ = capsule_pairs(
            p0, p1, rad, J0, J1, self.pair_prims[sel], np.full(sel.shape[0], np.inf), qd)
        n_pairs = self.n_pairs
        phi = np.full(n_pairs, np.inf)
        grad = np.zeros((n_pairs, self.n_dof))
        phidot = np.zeros(n_pairs)
        tangent = np.zeros((n_pairs, self.n_dof))
        witness = np.zeros((n_pairs, 2, 3))
        phi[sel], grad[sel], phidot[sel] = phi_s, grad_s, phidot_s
        tangent[sel], witness[sel] = tangent_s, witness_s
        cull = np.full(n_pairs, -np.inf)
        cull[sel] = np.inf  # refine exactly the selected mesh pairs
        self._refine_meshes(frames, qd, cull, phi, grad, phidot, tangent, witness)
        return phi[sel], phidot[sel]

    def _capsule_rates(self, q: np.ndarray, qd: np.ndarray,
                       frames: list[tuple[np.ndarray, ...] | None], sel: np.ndarray
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Compute :meth:`pair_rates` of capsule (and end-effector) pairs.

        End points and their velocities only, no Jacobian rows.
        """
        n_prim = int(self._prim0[-1])
        p0 = np.zeros((n_prim, 3))
        p1 = np.zeros((n_prim, 3))
        v0 = np.zeros((n_prim, 3))
        v1 = np.zeros((n_prim, 3))
        for a, arm in enumerate(self.arms):
            sl = self.slices[a]
            i0 = int(self._prim0[a])
            if self._ee_used[a]:
                pe, Je = arm.end_effector(q[sl])
                p0[i0] = p1[i0] = pe
                v0[i0] = v1[i0] = Je @ qd[sl]
            fr = frames[a]
            if fr is not None:
                bodies, a_loc, b_loc, _ = self._cap_arrays[a]
                Rm, o, Jv, Jw = fr
                place_rates(Rm, o, Jv, Jw, bodies, a_loc, b_loc, qd[sl], i0 + 1, p0, p1, v0, v1)
        return capsule_rates(p0, p1, v0, v1, self._radii, self.pair_prims[sel])

    def distances(self, q: np.ndarray) -> np.ndarray:
        """Return the pair distances at configuration ``q``.

        Args:
            q: Stacked joint angles ``(N,)`` [rad].

        Returns:
            ``phi``, ``(P,)`` [m] (the :class:`State` at ``qd = 0``).
        """
        return self.state(q, np.zeros_like(np.asarray(q, dtype=float))).phi

    def end_effectors(self, q: np.ndarray) -> np.ndarray:
        """Return the end-effector positions of every arm.

        Args:
            q: Stacked joint angles ``(N,)`` [rad].

        Returns:
            The positions, ``(n_arms, 3)`` [m].
        """
        return np.array([arm.end_effector(qa)[0]
                         for arm, qa in zip(self.arms, self.split(q), strict=True)])
