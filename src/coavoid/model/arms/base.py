r"""The :class:`Arm` protocol.

What every arm model gives the cell, the controllers, the plants and the drawings.

An arm is a serial chain of ``n_dof`` revolute joints with the dynamics (the paper's
eq. 1 without the disturbance)

.. math::

    M(q)\,\ddot q + C(q, \dot q)\,\dot q + G(q) = \tau,

``M`` symmetric positive definite, ``C`` the Christoffel Coriolis matrix (so that
``Mdot - 2 C`` is skew-symmetric) and ``G = dU/dq`` the gravity torques.  Everything is in
SI units (m, rad, kg, N m) and in the world frame.

Bodies.  An arm has ``B = n_dof + 1`` rigid bodies: body 0 is the part fixed to the base
(its frame is the base placement, its Jacobians are zero) and body ``k`` (1..n_dof) is the
body moved by joint ``k`` (1-based, from the root), with the joint's frame as body frame.
For a planar arm body ``k`` is link ``k - 1`` (0-based), its origin at joint ``k - 1`` and
its x axis along the link.  Capsules (:class:`~coavoid.model.cell.Capsule`), convex
hulls, :meth:`Arm.link_frames` and :meth:`Arm.point` all use this numbering.

The point contract.  ``arm.point(q, body, local_point)`` is the world position (3,) and
the linear Jacobian (3, n_dof) of the point fixed to ``body`` whose coordinates in that
body's frame are ``local_point`` (3 values, m).  It equals
``o_b + R_b x`` and ``Jv_b + Jw_b x (p - o_b)`` with ``(R_b, o_b, Jv_b, Jw_b)`` from
:meth:`Arm.link_frames`, and the end effector is ``point(q, ee_body, ee_local)``.

Capabilities, so that no code needs to ask for a class:

* ``planar``: the arm moves in the world xy plane (joint axes along z, positions with
  ``z = 0``): it is drawn in 2-D, its gravity is the in-plane 2-vector and its collision
  geometry is capsules along its links (it has no collision meshes of its own).
* ``compiled_kernel``: which fused, compiled cell kernel serves the arm: ``"planar"``
  (its ``lengths``, ``masses``, ``com``, ``inertias``, ``base`` and ``gravity`` are the
  parameters of :mod:`coavoid.model.arms.planar`'s kernels), ``"serial"`` (its
  ``serial_chain`` is the :class:`~coavoid.model.arms.serial_kernels.SerialChain` of the
  compiled serial kernels) or ``None`` (only the Python methods below).
* ``urdf_path``: the URDF file the model was read from (``None`` for an analytic model).

Limits.  ``lower`` / ``upper`` bound each joint's angle [rad], ``effort_limit`` its torque
``|u + G|`` [N m] and ``velocity_limit`` its speed ``|qd|`` [rad/s]; ``inf`` (``-inf`` for
``lower``) where there is none.  A URDF arm reads them from its file, a planar arm has
none unless given; :meth:`Arm.with_limits` returns a copy with per-joint overrides of the
effort and velocity limits (:func:`limit_vector` checks them).  Nothing in the model
enforces them: the scenario's plant, its controller and its metrics read them
(``docs/scenarios.md``, ``docs/formats.md``).

A new arm model is one module with a class that has these members; it is then tested by
adding it to the list of arms in ``tests/model/test_arm_contract.py``.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path
from typing import Literal, Protocol, runtime_checkable

import numpy as np

from coavoid.errors import InputError

__all__ = ["Arm", "Kernel", "joint_vector", "limit_vector"]

Kernel = Literal["planar", "serial"]
"""Names of the fused compiled cell kernels an arm can be served by."""


@runtime_checkable
class Arm(Protocol):
    """A serial arm of revolute joints (see the module docstring for the conventions).

    ``isinstance(x, Arm)`` checks that every member is present (not their signatures).
    """

    @property
    def name(self) -> str:
        """The arm's name (labels, file names)."""
        ...

    @property
    def n_dof(self) -> int:
        """Number of joints ``n``."""
        ...

    @property
    def base(self) -> np.ndarray:
        """Base placement [m, rad].

        ``(x, y, yaw)`` for planar arms, ``(x, y, z, roll, pitch, yaw)`` otherwise.
        """
        ...

    @property
    def gravity(self) -> np.ndarray:
        """World gravity vector [m/s^2]: 2 values for planar arms, 3 otherwise."""
        ...

    @property
    def joint_names(self) -> tuple[str, ...]:
        """Names of the ``n`` joints, root first."""
        ...

    @property
    def lower(self) -> np.ndarray:
        """Lower joint limits (n,) [rad]; ``-inf`` where unlimited."""
        ...

    @property
    def upper(self) -> np.ndarray:
        """Upper joint limits (n,) [rad]; ``inf`` where unlimited."""
        ...

    @property
    def effort_limit(self) -> np.ndarray:
        """Largest joint torque ``|u + G|`` (n,) [N m]; ``inf`` where none."""
        ...

    @property
    def velocity_limit(self) -> np.ndarray:
        """Largest joint speed ``|qd|`` (n,) [rad/s]; ``inf`` where none."""
        ...

    @property
    def planar(self) -> bool:
        """True when the arm moves in the world xy plane (see the module docstring)."""
        ...

    @property
    def compiled_kernel(self) -> Kernel | None:
        """The fused cell kernel that serves this arm, or ``None``."""
        ...

    @property
    def urdf_path(self) -> Path | None:
        """The URDF file the arm was read from, ``None`` for an analytic model."""
        ...

    @property
    def ee_body(self) -> int:
        """Body (0..n) the end-effector point is fixed to."""
        ...

    @property
    def ee_local(self) -> np.ndarray:
        """The end-effector point (3,) in the frame of body :attr:`ee_body` [m]."""
        ...

    # --- kinematics ----------------------------------------------------------------------
    def point(self, q: np.ndarray, body: int, local_point: Sequence[float] | np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
        """Return the world position and linear Jacobian of a point fixed to a body.

        Args:
            q: Joint angles, shape ``(n,)`` [rad].
            body: Body index, 0 (base) to ``n`` (see the module docstring).
            local_point: The point's coordinates in that body's frame, 3 values [m].

        Returns:
            ``(p, J)``: the position ``(3,)`` [m] and the linear Jacobian ``(3, n)``
                [m/rad], ``o_b + R_b x`` and ``Jv_b + Jw_b x (p - o_b)``.
        """
        ...

    def end_effector(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return the world position and linear Jacobian of the end effector.

        Args:
            q: Joint angles, shape ``(n,)`` [rad].

        Returns:
            ``(p, J)``: ``point(q, ee_body, ee_local)``, the position ``(3,)`` [m] and
                the linear Jacobian ``(3, n)`` [m/rad].
        """
        ...

    def end_effector_path(self, q_path: np.ndarray) -> np.ndarray:
        """Return the end-effector position at every sample of a joint path.

        The positions of :meth:`end_effector` for each row, computed at once
        (:mod:`coavoid.model.arms.paths`).

        Args:
            q_path: Joint angles, shape ``(T, n)`` [rad].

        Returns:
            The positions, shape ``(T, 3)`` [m].
        """
        ...

    def joint_positions(self, q: np.ndarray) -> np.ndarray:
        """Return the world positions of the joints and, last, the end effector.

        Args:
            q: Joint angles, shape ``(n,)`` [rad].

        Returns:
            The positions, shape ``(n + 1, 3)`` [m].
        """
        ...

    def link_frames(self, q: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Return the frames and world-aligned Jacobians of the ``B = n + 1`` bodies.

        Args:
            q: Joint angles, shape ``(n,)`` [rad].

        Returns:
            ``(R, o, Jv, Jw)``: rotation ``(B, 3, 3)`` and origin ``(B, 3)`` [m] of each
                body frame, the world-aligned linear Jacobian of its origin ``(B, 3, n)``
                [m/rad] and its angular Jacobian ``(B, 3, n)``.
        """
        ...

    # --- dynamics ------------------------------------------------------------------------
    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """Return the joint-space inertia matrix ``M(q)``.

        Args:
            q: Joint angles, shape ``(n,)`` [rad].

        Returns:
            ``M``, shape ``(n, n)`` [kg m^2], symmetric positive definite.
        """
        ...

    def mass_matrix_derivative(self, q: np.ndarray) -> np.ndarray:
        """Return the derivative ``dM/dq`` of the inertia matrix.

        Args:
            q: Joint angles, shape ``(n,)`` [rad].

        Returns:
            ``dM``, shape ``(n, n, n)`` [kg m^2/rad], with ``dM[i, j, k] = dM_ij / dq_k``.
        """
        ...

    def coriolis_matrix(self, q: np.ndarray, qd: np.ndarray) -> np.ndarray:
        r"""Return the Christoffel Coriolis matrix ``C(q, qd)``.

        .. math::

            C_{ij} = \sum_k \tfrac12 (\partial_k M_{ij} + \partial_j M_{ik}
                     - \partial_i M_{jk})\,\dot q_k

        (``C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k``), so that
        ``Mdot - 2 C`` is skew-symmetric.

        Args:
            q: Joint angles, shape ``(n,)`` [rad].
            qd: Joint velocities, shape ``(n,)`` [rad/s].

        Returns:
            ``C``, shape ``(n, n)`` [kg m^2/s].
        """
        ...

    def gravity_vector(self, q: np.ndarray) -> np.ndarray:
        """Return the gravity torques ``G(q) = dU/dq``.

        Args:
            q: Joint angles, shape ``(n,)`` [rad].

        Returns:
            ``G``, shape ``(n,)`` [N m].
        """
        ...

    def dynamics(self, q: np.ndarray, qd: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return ``(M(q), C(q, qd) qd, G(q))`` in one call.

        Args:
            q: Joint angles, shape ``(n,)`` [rad].
            qd: Joint velocities, shape ``(n,)`` [rad/s].

        Returns:
            ``(M, Cqd, G)``: ``(n, n)`` [kg m^2], ``(n,)`` [N m] and ``(n,)`` [N m].
        """
        ...

    def gravity_path(self, q_path: np.ndarray) -> np.ndarray:
        """Return the gravity torques at every sample of a joint path.

        The rows of :meth:`gravity_vector`, computed at once where the model allows
        (:mod:`coavoid.model.arms.paths`).

        Args:
            q_path: Joint angles, shape ``(T, n)`` [rad].

        Returns:
            ``G`` at each sample, shape ``(T, n)`` [N m].
        """
        ...

    def with_limits(self, *, effort: float | Sequence[float] | np.ndarray | None = None,
                    velocity: float | Sequence[float] | np.ndarray | None = None) -> Arm:
        """Return a copy whose effort and velocity limits are overridden.

        Args:
            effort: New :attr:`effort_limit` [N m]: one value for every joint or one per
                joint, each > 0 (``inf``: none); ``None`` keeps the current ones.
            velocity: New :attr:`velocity_limit` [rad/s], the same forms.

        Returns:
            The copy, of the same kind, sharing nothing mutable with this arm.

        Raises:
            InputError: A value is not > 0, NaN, or the list has the wrong length.
        """
        ...

    def scaled(self, *, mass_factor: float = 1.0, inertia_factor: float = 1.0) -> Arm:
        """Return a copy with scaled masses and inertias (a controller's model with errors).

        Args:
            mass_factor: Factor on every link mass [1].
            inertia_factor: Factor on every rotational inertia about the link's centre
                of mass [1].

        Returns:
            The scaled arm, of the same kind.
        """
        ...


def joint_vector(q: object, n_dof: int, arm_name: str, name: str = "q") -> np.ndarray:
    """Return ``q`` as a contiguous float vector of ``n_dof`` finite joint values.

    Every arm model checks its joint arguments here: compiled kernels do no bounds checks.

    Args:
        q: The joint values [rad].
        n_dof: The arm's number of joints.
        arm_name: The arm's name, for the message.
        name: The argument's name, for the message.

    Returns:
        The joint values, shape ``(n_dof,)``.

    Raises:
        InputError: ``q`` has another shape or a non-finite entry.
    """
    arr = np.ascontiguousarray(q, dtype=float)
    if arr.shape != (n_dof,):
        raise InputError(f"{name}: expected {n_dof} joint values for arm {arm_name!r}, "
                         f"got shape {arr.shape}")
    # one dot product is much cheaper than np.isfinite on small vectors; it is non-finite
    # iff an entry is (or on overflow, which the full test then clears)
    if not math.isfinite(arr.dot(arr)) and not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: joint values of arm {arm_name!r} must be finite")
    return arr


def limit_vector(value: object, n_dof: int, arm_name: str, name: str) -> np.ndarray:
    """Return an effort or velocity limit as ``n_dof`` values, each > 0 or ``inf``.

    Args:
        value: One number for every joint, or one per joint.
        n_dof: The arm's number of joints.
        arm_name: The arm's name, for the message.
        name: The argument's name, for the message.

    Returns:
        The limits, shape ``(n_dof,)``, a new array.

    Raises:
        InputError: ``value`` is not numbers, has another length, or a value is not > 0
            (NaN included).
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise InputError(f"{name}: expected a number or {n_dof} numbers for arm "
                         f"{arm_name!r}, got {value!r}") from None
    if arr.ndim == 0:
        arr = np.full(n_dof, float(arr))
    if arr.shape != (n_dof,):
        raise InputError(f"{name}: expected a number or {n_dof} values (one per joint) for "
                         f"arm {arm_name!r}, got shape {arr.shape}")
    if not np.all(arr > 0.0):  # NaN fails too
        raise InputError(f"{name}: every limit of arm {arm_name!r} must be > 0 (inf: none), "
                         f"got {arr.tolist()}")
    return arr


def joint_path(q_path: object, n_dof: int, arm_name: str) -> np.ndarray:
    """Return a joint path as a float array of ``T`` rows of ``n_dof`` finite values.

    Args:
        q_path: The joint values at each sample [rad].
        n_dof: The arm's number of joints.
        arm_name: The arm's name, for the message.

    Returns:
        The path, shape ``(T, n_dof)``.

    Raises:
        InputError: ``q_path`` has another shape or a non-finite entry.
    """
    arr = np.asarray(q_path, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != n_dof:
        raise InputError(f"q_path: expected rows of {n_dof} joint values for arm "
                         f"{arm_name!r}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"q_path: joint values of arm {arm_name!r} must be finite")
    return arr
