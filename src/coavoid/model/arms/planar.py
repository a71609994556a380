"""Analytic planar n-link serial arm with revolute joints.

Geometry.  The base sits at ``(x_b, y_b)`` with yaw ``psi``.  Link ``l`` (0-based)
has length ``L_l``, mass ``m_l``, centre of mass at distance ``c_l`` from joint
``l`` along the link and moment of inertia ``I_l`` about its centre of mass.  With
absolute link angles ``theta_l = psi + q_0 + ... + q_l`` the joint positions are

.. math::

    p_0 = (x_b, y_b),   p_{l+1} = p_l + L_l (cos theta_l, sin theta_l)

and the end effector is ``p_n``.  A point at distance ``s`` along link ``l`` is
``p = p_l + s (cos theta_l, sin theta_l)``; its Jacobian has the columns
``J[:, k] = perp(p - p_k)`` for ``k <= l`` and 0 otherwise, with
``perp(v) = (-v_y, v_x)``.

Dynamics.  ``M(q) qdd + C(q, qd) qd + G(q) = tau`` (the paper's eq. 1 without the
disturbance) with

.. math::

    M_ij = sum_{l >= max(i, j)} [ m_l sum_{s=i..l} sum_{t=j..l} a^l_s a^l_t
                                  cos(theta_s - theta_t) + I_l ]

where ``a^l_s = L_s`` for ``s < l`` and ``a^l_l = c_l``, the Christoffel Coriolis
matrix

.. math::

    C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k

(so that ``Mdot - 2C`` is skew-symmetric), and ``G_i = dU/dq_i`` with
``U = -sum_l m_l g . p_{c,l}`` for a gravity vector ``g`` in the plane (world frame).

For two links this is exactly the paper's model (section 5.1):
``M = [[alpha + 2 beta cos q2, gamma + beta cos q2], [gamma + beta cos q2, gamma]]``,
``alpha = I1 + I2 + m1 c1^2 + m2 (L1^2 + c2^2)``, ``beta = m2 L1 c2``,
``gamma = I2 + m2 c2^2``.

Positions are returned as 3-vectors (z = 0) and Jacobians as ``3 x n`` so that
planar and spatial arms share one interface, :class:`coavoid.model.arms.base.Arm`.
Units: lengths [m], angles [rad], masses [kg], inertias [kg m^2], torques [N m].

Bodies.  Body 0 is the base, body ``k`` (1..n) is link ``k - 1`` with its origin at joint
``k - 1`` and its x axis along the link, so the point ``s`` metres along link ``l`` is
``point(q, l + 1, (s, 0, 0))`` (or ``link_point(q, l, s)``).
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar

import numpy as np
from numba import njit

from coavoid.errors import InputError
from coavoid.model.arms.base import Kernel, joint_path, joint_vector, limit_vector
from coavoid.model.arms.paths import planar_gravity_path, planar_tip_path

FloatArray = np.ndarray


@njit(cache=True)
def _angles(q: FloatArray, yaw: float) -> FloatArray:
    n = q.shape[0]
    th = np.empty(n)
    acc = yaw
    for k in range(n):
        acc += q[k]
        th[k] = acc
    return th


@njit(cache=True)
def _joint_points(q: FloatArray, lengths: FloatArray, base: FloatArray) -> FloatArray:
    """Joint positions ``p_0 .. p_n`` as an ``(n+1, 2)`` array [m]."""
    n = q.shape[0]
    th = _angles(q, base[2])
    pts = np.empty((n + 1, 2))
    pts[0, 0] = base[0]
    pts[0, 1] = base[1]
    for k in range(n):
        pts[k + 1, 0] = pts[k, 0] + lengths[k] * np.cos(th[k])
        pts[k + 1, 1] = pts[k, 1] + lengths[k] * np.sin(th[k])
    return pts


@njit(cache=True)
def point_kinematics(
    q: FloatArray, lengths: FloatArray, base: FloatArray, link: int, s: float
) -> tuple[FloatArray, FloatArray]:
    """Return the position and Jacobian of the point at distance ``s`` along ``link``.

    Compiled kernel without bounds checks (:meth:`PlanarArm.point` checks its input).

    .. math::

        p = p_link + s (cos theta_link, sin theta_link),
        J[:, k] = perp(p - p_k) for k <= link, 0 otherwise

    Args:
        q: Joint angles [rad], shape ``(n,)``.
        lengths: Link lengths [m], shape ``(n,)``.
        base: Base pose ``(x [m], y [m], yaw [rad])``, shape ``(3,)``.
        link: Link index, ``0 <= link < n``.
        s: Distance along the link from joint ``link`` [m].

    Returns:
        ``(p, J)``: the position ``(3,)`` [m] (z = 0) and the Jacobian ``dp/dq``
            ``(3, n)`` [m/rad].
    """
    n = q.shape[0]
    th = _angles(q, base[2])
    pts = _joint_points(q, lengths, base)
    p = np.zeros(3)
    p[0] = pts[link, 0] + s * np.cos(th[link])
    p[1] = pts[link, 1] + s * np.sin(th[link])
    jac = np.zeros((3, n))
    for k in range(link + 1):
        jac[0, k] = -(p[1] - pts[k, 1])
        jac[1, k] = p[0] - pts[k, 0]
    return p, jac


@njit(cache=True)
def body_point_kinematics(
    q: FloatArray, lengths: FloatArray, base: FloatArray, body: int, local: FloatArray
) -> tuple[FloatArray, FloatArray]:
    """Return the position (3,) and Jacobian (3, n) of a point fixed to a body.

    The point is fixed to ``body`` (0: the base, k: link k-1) with coordinates ``local``
    (3,) in that body's frame.  For ``local = (s, 0, 0)`` and ``body = link + 1`` it is
    :func:`point_kinematics` to the last bit.
    """
    n = q.shape[0]
    p = np.zeros(3)
    jac = np.zeros((3, n))
    if body == 0:
        c, sn = np.cos(base[2]), np.sin(base[2])
        p[0] = base[0] + c * local[0] - sn * local[1]
        p[1] = base[1] + sn * local[0] + c * local[1]
        p[2] = local[2]
        return p, jac
    link = body - 1
    th = _angles(q, base[2])
    pts = _joint_points(q, lengths, base)
    c, sn = np.cos(th[link]), np.sin(th[link])
    p[0] = pts[link, 0] + c * local[0] - sn * local[1]
    p[1] = pts[link, 1] + sn * local[0] + c * local[1]
    p[2] = local[2]
    for k in range(link + 1):
        jac[0, k] = -(p[1] - pts[k, 1])
        jac[1, k] = p[0] - pts[k, 0]
    return p, jac


@njit(cache=True)
def link_frames_kernel(
    q: FloatArray, lengths: FloatArray, base: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """Return the body frames of the base and of every link, with their Jacobians.

    There are ``B = n + 1`` bodies: body 0 is the base (fixed), body ``k`` is link ``k-1``
    with its origin at joint ``k-1`` and its x axis along the link.  Jacobians are
    world-aligned.

    Args:
        q: Joint angles [rad], shape ``(n,)``.
        lengths: Link lengths [m], shape ``(n,)``.
        base: Base pose ``(x [m], y [m], yaw [rad])``, shape ``(3,)``.

    Returns:
        ``(R, o, Jv, Jw)``: rotations ``(B, 3, 3)``, origins ``(B, 3)`` [m], linear
            Jacobians of the origins ``(B, 3, n)`` [m/rad] and angular Jacobians
            ``(B, 3, n)`` [1].
    """
    n = q.shape[0]
    th = _angles(q, base[2])
    pts = _joint_points(q, lengths, base)
    Rm = np.zeros((n + 1, 3, 3))
    o = np.zeros((n + 1, 3))
    Jv = np.zeros((n + 1, 3, n))
    Jw = np.zeros((n + 1, 3, n))
    c0, s0 = np.cos(base[2]), np.sin(base[2])
    Rm[0, 0, 0], Rm[0, 0, 1], Rm[0, 1, 0], Rm[0, 1, 1], Rm[0, 2, 2] = c0, -s0, s0, c0, 1.0
    o[0, 0], o[0, 1] = base[0], base[1]
    for k in range(1, n + 1):
        link = k - 1
        c, s = np.cos(th[link]), np.sin(th[link])
        Rm[k, 0, 0], Rm[k, 0, 1], Rm[k, 1, 0], Rm[k, 1, 1], Rm[k, 2, 2] = c, -s, s, c, 1.0
        o[k, 0], o[k, 1] = pts[link, 0], pts[link, 1]
        for j in range(link):
            Jv[k, 0, j] = -(o[k, 1] - pts[j, 1])
            Jv[k, 1, j] = o[k, 0] - pts[j, 0]
        for j in range(link + 1):
            Jw[k, 2, j] = 1.0
    return Rm, o, Jv, Jw


@njit(cache=True)
def _segment_lengths(lengths: FloatArray, com: FloatArray, link: int) -> FloatArray:
    a = np.empty(link + 1)
    for s in range(link):
        a[s] = lengths[s]
    a[link] = com[link]
    return a


@njit(cache=True)
def mass_matrix(
    q: FloatArray, lengths: FloatArray, masses: FloatArray, com: FloatArray, inertias: FloatArray
) -> FloatArray:
    """Return the joint-space inertia matrix ``M(q)``.

    .. math::

        M_ij = sum_{l >= max(i, j)} [ m_l sum_{s=i..l} sum_{t=j..l} a^l_s a^l_t
                                      cos(theta_s - theta_t) + I_l ]

    Args:
        q: Joint angles [rad], shape ``(n,)``.
        lengths: Link lengths ``L_l`` [m], shape ``(n,)``.
        masses: Link masses ``m_l`` [kg], shape ``(n,)``.
        com: Centre-of-mass distances ``c_l`` from joint ``l`` [m], shape ``(n,)``.
        inertias: Link inertias ``I_l`` about the centre of mass [kg m^2], shape ``(n,)``.

    Returns:
        ``M(q)``, symmetric positive definite, shape ``(n, n)`` [kg m^2].
    """
    n = q.shape[0]
    th = _angles(q, 0.0)
    M = np.zeros((n, n))
    for link in range(n):
        a = _segment_lengths(lengths, com, link)
        for i in range(link + 1):
            for j in range(i, link + 1):
                acc = 0.0
                for s in range(i, link + 1):
                    for t in range(j, link + 1):
                        acc += a[s] * a[t] * np.cos(th[s] - th[t])
                M[i, j] += masses[link] * acc + inertias[link]
    for i in range(n):
        for j in range(i):
            M[i, j] = M[j, i]
    return M


@njit(cache=True)
def mass_matrix_derivative(
    q: FloatArray, lengths: FloatArray, masses: FloatArray, com: FloatArray
) -> FloatArray:
    """Return the derivative of the inertia matrix, ``dM[i, j, k] = dM_ij / dq_k``.

    The inertias ``I_l`` are constant and drop out.

    Args:
        q: Joint angles [rad], shape ``(n,)``.
        lengths: Link lengths ``L_l`` [m], shape ``(n,)``.
        masses: Link masses ``m_l`` [kg], shape ``(n,)``.
        com: Centre-of-mass distances ``c_l`` from joint ``l`` [m], shape ``(n,)``.

    Returns:
        ``dM/dq``, shape ``(n, n, n)`` [kg m^2/rad].
    """
    n = q.shape[0]
    th = _angles(q, 0.0)
    dM = np.zeros((n, n, n))
    for link in range(n):
        a = _segment_lengths(lengths, com, link)
        for i in range(link + 1):
            for j in range(link + 1):
                for s in range(i, link + 1):
                    for t in range(j, link + 1):
                        w = -masses[link] * a[s] * a[t] * np.sin(th[s] - th[t])
                        if w == 0.0:
                            continue
                        # d(theta_s - theta_t)/dq_k = [k <= s] - [k <= t]
                        lo = min(s, t)
                        hi = max(s, t)
                        sign = 1.0 if s > t else -1.0
                        for k in range(lo + 1, hi + 1):
                            dM[i, j, k] += w * sign
    return dM


@njit(cache=True)
def coriolis_matrix(
    q: FloatArray, qd: FloatArray, lengths: FloatArray, masses: FloatArray, com: FloatArray
) -> FloatArray:
    """Return the Christoffel Coriolis matrix ``C(q, qd)``.

    .. math::

        C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) qd_k

    so that ``Mdot - 2C`` is skew-symmetric.

    Args:
        q: Joint angles [rad], shape ``(n,)``.
        qd: Joint velocities [rad/s], shape ``(n,)``.
        lengths: Link lengths ``L_l`` [m], shape ``(n,)``.
        masses: Link masses ``m_l`` [kg], shape ``(n,)``.
        com: Centre-of-mass distances ``c_l`` from joint ``l`` [m], shape ``(n,)``.

    Returns:
        ``C(q, qd)``, shape ``(n, n)`` [kg m^2/s].
    """
    n = q.shape[0]
    dM = mass_matrix_derivative(q, lengths, masses, com)
    C = np.zeros((n, n))
    for i in range(n):
        for j in range(n):
            acc = 0.0
            for k in range(n):
                acc += 0.5 * (dM[i, j, k] + dM[i, k, j] - dM[j, k, i]) * qd[k]
            C[i, j] = acc
    return C


@njit(cache=True)
def gravity_vector(
    q: FloatArray, lengths: FloatArray, masses: FloatArray, com: FloatArray,
    base: FloatArray, gravity: FloatArray,
) -> FloatArray:
    """Return the gravity torques ``G(q) = dU/dq``.

    .. math::

        U = -sum_l m_l g . p_{c,l},   G_i = dU/dq_i

    Args:
        q: Joint angles [rad], shape ``(n,)``.
        lengths: Link lengths ``L_l`` [m], shape ``(n,)``.
        masses: Link masses ``m_l`` [kg], shape ``(n,)``.
        com: Centre-of-mass distances ``c_l`` from joint ``l`` [m], shape ``(n,)``.
        base: Base pose ``(x [m], y [m], yaw [rad])``, shape ``(3,)``.
        gravity: In-plane gravity vector ``g`` in the world frame [m/s^2], shape ``(2,)``.

    Returns:
        ``G(q)``, shape ``(n,)`` [N m].
    """
    n = q.shape[0]
    th = _angles(q, base[2])
    pts = _joint_points(q, lengths, base)
    G = np.zeros(n)
    for link in range(n):
        cx = pts[link, 0] + com[link] * np.cos(th[link])
        cy = pts[link, 1] + com[link] * np.sin(th[link])
        for i in range(link + 1):
            # dp_c/dq_i = perp(p_c - p_i); U = -m g.p_c
            dx = -(cy - pts[i, 1])
            dy = cx - pts[i, 0]
            G[i] -= masses[link] * (gravity[0] * dx + gravity[1] * dy)
    return G


@njit(cache=True)
def dynamics_terms(
    q: FloatArray, qd: FloatArray, lengths: FloatArray, masses: FloatArray, com: FloatArray,
    inertias: FloatArray, base: FloatArray, gravity: FloatArray,
) -> tuple[FloatArray, FloatArray, FloatArray]:
    """Return ``M(q)``, the Coriolis vector ``C(q, qd) qd`` and ``G(q)`` in one call.

    Args:
        q: Joint angles [rad], shape ``(n,)``.
        qd: Joint velocities [rad/s], shape ``(n,)``.
        lengths: Link lengths ``L_l`` [m], shape ``(n,)``.
        masses: Link masses ``m_l`` [kg], shape ``(n,)``.
        com: Centre-of-mass distances ``c_l`` from joint ``l`` [m], shape ``(n,)``.
        inertias: Link inertias about the centre of mass [kg m^2], shape ``(n,)``.
        base: Base pose ``(x [m], y [m], yaw [rad])``, shape ``(3,)``.
        gravity: In-plane gravity vector [m/s^2], shape ``(2,)``.

    Returns:
        ``(M, c, G)``: ``M`` ``(n, n)`` [kg m^2], ``c = C qd`` ``(n,)`` [N m] and ``G``
            ``(n,)`` [N m].
    """
    M = mass_matrix(q, lengths, masses, com, inertias)
    C = coriolis_matrix(q, qd, lengths, masses, com)
    G = gravity_vector(q, lengths, masses, com, base, gravity)
    return M, C @ qd, G


def _vec(name: str, values: Sequence[float] | FloatArray, n: int | None = None) -> FloatArray:
    arr = np.asarray(values, dtype=float).reshape(-1)
    if n is not None and arr.shape[0] != n:
        raise InputError(f"{name}: expected {n} values, got {arr.shape[0]}")
    if not np.all(np.isfinite(arr)):
        raise InputError(f"{name}: values must be finite")
    return arr


@dataclass(frozen=True, eq=False)
class PlanarArm:
    """A planar serial arm with ``n_dof`` revolute joints (see the module docstring).

    All arguments are keyword-only.  ``base`` is ``(x, y)`` or ``(x, y, yaw)`` in
    metres and radians; ``gravity`` is the in-plane gravity vector in m/s^2.

    Args:
        lengths: Link lengths [m], at least one, each > 0.
        masses: Link masses [kg], each > 0; default 1 kg per link.
        com: Distance of each link's centre of mass from its joint [m], in
            ``[0, length]``; default the link's midpoint.
        inertias: Rotational inertia of each link about its centre of mass [kg m^2],
            each > 0; default ``m L^2 / 12`` (a thin rod).
        base: ``(x, y)`` [m] or ``(x, y, yaw)`` [m, m, rad]; default the origin.
        gravity: In-plane gravity vector [m/s^2]; default ``(0, 0)``.
        name: Name of the arm in messages and reports.
        effort_limit: Largest joint torque ``|u + G|`` [N m], one value or one per
            joint, each > 0; default ``inf`` (none).
        velocity_limit: Largest joint speed [rad/s], the same forms; default ``inf``.

    Attributes:
        lengths: Link lengths [m], shape ``(n_dof,)``.
        masses: Link masses [kg], shape ``(n_dof,)``.
        com: Centre-of-mass distances from the joints [m], shape ``(n_dof,)``.
        inertias: Link inertias about the centres of mass [kg m^2], shape ``(n_dof,)``.
        base: Base pose ``(x, y, yaw)`` [m, m, rad], shape ``(3,)``.
        gravity: In-plane gravity vector [m/s^2], shape ``(2,)``.
        name: Name of the arm.
        n_dof: Number of joints (links).
        effort_limit: Joint torque limits [N m], shape ``(n_dof,)`` (``inf``: none).
        velocity_limit: Joint speed limits [rad/s], shape ``(n_dof,)`` (``inf``: none).

    Raises:
        InputError: A vector has the wrong length or a non-finite entry; no link, or a
            length, mass or inertia <= 0; a centre of mass off its link; a base that is
            neither ``[x, y]`` nor ``[x, y, yaw]``; a limit that is not > 0.
    """

    lengths: FloatArray
    masses: FloatArray
    com: FloatArray
    inertias: FloatArray
    base: FloatArray
    gravity: FloatArray
    name: str = "arm"
    n_dof: int = field(init=False)
    #: joint names ``joint1..n`` (the names of the MuJoCo plant's hinges)
    joint_names: tuple[str, ...] = field(init=False, repr=False)
    #: joint limits: none (``-inf`` / ``inf``)
    lower: FloatArray = field(init=False, repr=False)
    upper: FloatArray = field(init=False, repr=False)
    #: effort and velocity limits: none unless given (``inf``)
    effort_limit: FloatArray = field(init=False, repr=False)
    velocity_limit: FloatArray = field(init=False, repr=False)
    #: the end effector is the tip of the last link: body n, ``(L_n, 0, 0)`` in its frame
    ee_body: int = field(init=False, repr=False)
    ee_local: FloatArray = field(init=False, repr=False)

    #: capabilities (see :mod:`coavoid.model.arms.base`)
    planar: ClassVar[bool] = True
    compiled_kernel: ClassVar[Kernel | None] = "planar"
    urdf_path: ClassVar[None] = None

    def __init__(
        self,
        *,
        lengths: Sequence[float],
        masses: Sequence[float] | None = None,
        com: Sequence[float] | None = None,
        inertias: Sequence[float] | None = None,
        base: Sequence[float] = (0.0, 0.0, 0.0),
        gravity: Sequence[float] = (0.0, 0.0),
        name: str = "arm",
        effort_limit: float | Sequence[float] = np.inf,
        velocity_limit: float | Sequence[float] = np.inf,
    ) -> None:
        L = _vec("lengths", lengths)
        n = L.shape[0]
        if n < 1 or np.any(L <= 0):
            raise InputError("lengths: need at least one link, every length > 0")
        m = _vec("masses", masses if masses is not None else np.ones(n), n)
        c = _vec("com", com if com is not None else 0.5 * L, n)
        inertia = _vec("inertias", inertias if inertias is not None else m * L**2 / 12.0, n)
        if np.any(m <= 0) or np.any(inertia <= 0):
            raise InputError("masses and inertias must be > 0")
        if np.any(c < 0) or np.any(c > L):
            raise InputError("com: every centre-of-mass distance must lie on its link")
        b = _vec("base", base)
        if b.shape[0] == 2:
            b = np.array([b[0], b[1], 0.0])
        if b.shape[0] != 3:
            raise InputError("base: a planar base is [x, y] or [x, y, yaw]")
        g = _vec("gravity", gravity, 2)
        for key, val in (
            ("lengths", L), ("masses", m), ("com", c), ("inertias", inertia),
            ("base", b), ("gravity", g), ("name", name), ("n_dof", n),
            ("joint_names", tuple(f"joint{k + 1}" for k in range(n))),
            ("lower", np.full(n, -np.inf)), ("upper", np.full(n, np.inf)),
            ("ee_body", n), ("ee_local", np.array([L[-1], 0.0, 0.0])),
            ("effort_limit", limit_vector(effort_limit, n, name, "effort_limit")),
            ("velocity_limit", limit_vector(velocity_limit, n, name, "velocity_limit")),
        ):
            object.__setattr__(self, key, val)

    def _q(self, q: FloatArray, name: str = "q") -> FloatArray:
        """Return ``q`` as a contiguous float vector of this arm's length.

        Compiled kernels do no bounds checks, so every entry point checks here.
        """
        return joint_vector(q, self.n_dof, self.name, name)

    # --- kinematics -----------------------------------------------------------------
    def joint_positions(self, q: FloatArray) -> FloatArray:
        """Return the positions of the joints and the end effector.

        Args:
            q: Joint angles [rad], shape ``(n_dof,)``.

        Returns:
            Positions ``p_0 .. p_n`` [m], shape ``(n_dof + 1, 3)`` (z = 0).

        Raises:
            InputError: ``q`` has the wrong shape.
        """
        pts = _joint_points(self._q(q), self.lengths, self.base)
        return np.column_stack([pts, np.zeros(pts.shape[0])])

    def point(self, q: FloatArray, body: int, local_point: Sequence[float] | FloatArray
              ) -> tuple[FloatArray, FloatArray]:
        """Return the position and Jacobian of a point fixed to ``body``.

        The contract of :meth:`coavoid.model.arms.base.Arm.point`. The old call ``point(q,
        link, s)`` (a number as third argument: the point ``s`` metres along the 0-based
        ``link``) still works for one version, with a :class:`DeprecationWarning`; it is
        :meth:`link_point` now.

        Args:
            q: Joint angles [rad], shape ``(n_dof,)``.
            body: Body index: 0 the base, ``k`` (1..n_dof) link ``k - 1``.
            local_point: Coordinates of the point in that body's frame [m], 3 values.

        Returns:
            ``(p, J)``: world position ``(3,)`` [m] and linear Jacobian ``(3, n_dof)``
                [m/rad].

        Raises:
            InputError: ``body`` is not a body of this arm, or ``q`` or ``local_point``
                has the wrong shape or is not finite.
        """
        if np.ndim(local_point) == 0:
            warnings.warn("PlanarArm.point(q, link, s) is renamed PlanarArm.link_point; "
                          "point(q, body, local_point) takes a body index and a point in "
                          "its frame (the old form goes in 0.3)", DeprecationWarning,
                          stacklevel=2)
            return self.link_point(q, body, float(np.asarray(local_point)))
        if not (isinstance(body, int | np.integer) and 0 <= body <= self.n_dof):
            raise InputError(f"body: expected an index in 0..{self.n_dof}, got {body!r}")
        x = _vec("local_point", local_point, 3)
        return body_point_kinematics(self._q(q), self.lengths, self.base, int(body), x)

    def link_point(self, q: FloatArray, link: int, s: float) -> tuple[FloatArray, FloatArray]:
        """Return the position and Jacobian of the point ``s`` metres along ``link``.

        The same as ``point(q, link + 1, (s, 0, 0))``.

        Args:
            q: Joint angles [rad], shape ``(n_dof,)``.
            link: Link index, ``0 <= link < n_dof``.
            s: Distance from joint ``link`` along the link [m].

        Returns:
            ``(p, J)``: position ``(3,)`` [m] and Jacobian ``(3, n_dof)`` [m/rad] (see
                :func:`point_kinematics`).

        Raises:
            InputError: ``link`` is not an index of this arm, or ``q`` has the wrong shape.
        """
        if not (isinstance(link, int | np.integer) and 0 <= link < self.n_dof):
            raise InputError(f"link: expected an index in 0..{self.n_dof - 1}, got {link!r}")
        return point_kinematics(self._q(q), self.lengths, self.base, int(link), float(s))

    def link_frames(self, q: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """Return the body frames: body 0 the base, body k link k-1.

        Args:
            q: Joint angles [rad], shape ``(n_dof,)``.

        Returns:
            ``(R, o, Jv, Jw)`` as in :func:`link_frames_kernel`, for ``n_dof + 1`` bodies.

        Raises:
            InputError: ``q`` has the wrong shape.
        """
        return link_frames_kernel(self._q(q), self.lengths, self.base)

    def link_capsules(self, radius: float) -> list[tuple[int, FloatArray, FloatArray, float]]:
        """Return one capsule per link along its segment.

        Args:
            radius: Capsule radius [m].

        Returns:
            One ``(body, a, b, radius)`` per link: body index ``k + 1`` of link ``k``,
                segment end points ``a`` and ``b`` ``(3,)`` in the body frame [m], radius [m].
        """
        return [(k + 1, np.zeros(3), np.array([float(self.lengths[k]), 0.0, 0.0]), radius)
                for k in range(self.n_dof)]

    def end_effector(self, q: FloatArray) -> tuple[FloatArray, FloatArray]:
        """Return the position and Jacobian of the end effector (tip of the last link).

        Args:
            q: Joint angles [rad], shape ``(n_dof,)``.

        Returns:
            ``(p, J)``: position ``(3,)`` [m] and Jacobian ``(3, n_dof)`` [m/rad].

        Raises:
            InputError: ``q`` has the wrong shape.
        """
        last = self.n_dof - 1
        return self.link_point(q, last, float(self.lengths[last]))

    def end_effector_path(self, q_path: FloatArray) -> FloatArray:
        """Return the end-effector position at every sample of a joint path.

        Args:
            q_path: Joint angles [rad], shape ``(T, n_dof)``.

        Returns:
            The positions of :meth:`end_effector`, ``(T, 3)`` [m]
                (:func:`~coavoid.model.arms.paths.planar_tip_path`).

        Raises:
            InputError: ``q_path`` has the wrong shape.
        """
        return planar_tip_path(joint_path(q_path, self.n_dof, self.name), self.lengths, self.base)

    # --- dynamics -------------------------------------------------------------------
    def mass_matrix(self, q: FloatArray) -> FloatArray:
        """Return the inertia matrix ``M(q)`` (see :func:`mass_matrix`).

        Args:
            q: Joint angles [rad], shape ``(n_dof,)``.

        Returns:
            ``M(q)`` [kg m^2], shape ``(n_dof, n_dof)``.

        Raises:
            InputError: ``q`` has the wrong shape.
        """
        return mass_matrix(self._q(q), self.lengths, self.masses, self.com,
                           self.inertias)

    def mass_matrix_derivative(self, q: FloatArray) -> FloatArray:
        """Return ``dM/dq`` with ``dM[i, j, k] = dM_ij / dq_k``.

        Args:
            q: Joint angles [rad], shape ``(n_dof,)``.

        Returns:
            ``dM/dq`` [kg m^2/rad], shape ``(n_dof, n_dof, n_dof)``.

        Raises:
            InputError: ``q`` has the wrong shape.
        """
        return mass_matrix_derivative(self._q(q), self.lengths, self.masses,
                                      self.com)

    def coriolis_matrix(self, q: FloatArray, qd: FloatArray) -> FloatArray:
        """Return the Christoffel Coriolis matrix ``C(q, qd)`` (see :func:`coriolis_matrix`).

        Args:
            q: Joint angles [rad], shape ``(n_dof,)``.
            qd: Joint velocities [rad/s], shape ``(n_dof,)``.

        Returns:
            ``C(q, qd)`` [kg m^2/s], shape ``(n_dof, n_dof)``.

        Raises:
            InputError: ``q`` or ``qd`` has the wrong shape.
        """
        return coriolis_matrix(self._q(q), self._q(qd, "qd"),
                               self.lengths, self.masses, self.com)

    def gravity_vector(self, q: FloatArray) -> FloatArray:
        """Return the gravity torques ``G(q)`` for this arm's ``gravity``.

        Args:
            q: Joint angles [rad], shape ``(n_dof,)``.

        Returns:
            ``G(q)`` [N m], shape ``(n_dof,)``.

        Raises:
            InputError: ``q`` has the wrong shape.
        """
        return gravity_vector(self._q(q), self.lengths, self.masses, self.com,
                              self.base, self.gravity)

    def gravity_path(self, q_path: FloatArray) -> FloatArray:
        """Return the gravity torques at every sample of a joint path.

        Args:
            q_path: Joint angles [rad], shape ``(T, n_dof)``.

        Returns:
            The rows of :meth:`gravity_vector`, ``(T, n_dof)`` [N m]
                (:func:`~coavoid.model.arms.paths.planar_gravity_path`).

        Raises:
            InputError: ``q_path`` has the wrong shape.
        """
        return planar_gravity_path(joint_path(q_path, self.n_dof, self.name), self.lengths,
                                   self.masses, self.com, self.base, self.gravity)

    def dynamics(self, q: FloatArray, qd: FloatArray) -> tuple[FloatArray, FloatArray, FloatArray]:
        """Return ``(M(q), C(q, qd) qd, G(q))``.

        Args:
            q: Joint angles [rad], shape ``(n_dof,)``.
            qd: Joint velocities [rad/s], shape ``(n_dof,)``.

        Returns:
            ``M`` ``(n_dof, n_dof)`` [kg m^2], the Coriolis vector ``(n_dof,)`` [N m] and
                ``G`` ``(n_dof,)`` [N m].

        Raises:
            InputError: ``q`` or ``qd`` has the wrong shape.
        """
        return dynamics_terms(self._q(q), self._q(qd, "qd"),
                              self.lengths, self.masses, self.com, self.inertias, self.base,
                              self.gravity)

    def scaled(self, *, mass_factor: float = 1.0, inertia_factor: float = 1.0) -> PlanarArm:
        """Return a copy with scaled link masses and inertias.

        The link masses are multiplied by ``mass_factor`` and the rotational inertias
        about the centres of mass by ``inertia_factor`` (lengths and centres of mass
        kept): a controller's model with mass and inertia errors.

        Args:
            mass_factor: Factor on every link mass, finite and > 0.
            inertia_factor: Factor on every link inertia, finite and > 0.

        Returns:
            The scaled arm, with the same name, base and gravity.

        Raises:
            InputError: A factor is not finite or not > 0.
        """
        if not (mass_factor > 0 and inertia_factor > 0 and np.isfinite(mass_factor)
                and np.isfinite(inertia_factor)):
            raise InputError("mass_factor and inertia_factor must be finite and > 0")
        return self._copy(masses=self.masses * mass_factor,
                          inertias=self.inertias * inertia_factor)

    def _copy(self, **changes: object) -> PlanarArm:
        """Return a new arm with this one's parameters but ``changes`` (constructor keys)."""
        kwargs: dict[str, object] = {  # copies: the new arm shares no array with this one
            key: getattr(self, key).copy() for key in (
                "lengths", "masses", "com", "inertias", "base", "gravity", "effort_limit",
                "velocity_limit")}
        kwargs.update(changes)
        return PlanarArm(name=self.name, **kwargs)  # type: ignore[arg-type]

    def with_limits(self, *, effort: float | Sequence[float] | FloatArray | None = None,
                    velocity: float | Sequence[float] | FloatArray | None = None
                    ) -> PlanarArm:
        """Return a copy with other effort and velocity limits.

        Args:
            effort: The copy's :attr:`effort_limit` [N m]: one value or one per joint,
                each > 0 (``inf``: none); ``None`` keeps this arm's.
            velocity: The copy's :attr:`velocity_limit` [rad/s], the same forms.

        Returns:
            The copy (every other parameter the same).

        Raises:
            InputError: A limit is not > 0 or the list has the wrong length.
        """
        return self._copy(effort_limit=self.effort_limit if effort is None else effort,
                          velocity_limit=self.velocity_limit if velocity is None else velocity)

    def paper_parameters(self) -> tuple[float, float, float]:
        """Return ``(alpha, beta, gamma)`` of the paper's 2-link model (section 5.1).

        .. math::

            alpha = I1 + I2 + m1 c1^2 + m2 (L1^2 + c2^2),
            beta = m2 L1 c2,   gamma = I2 + m2 c2^2

        Returns:
            ``(alpha, beta, gamma)`` [kg m^2].

        Raises:
            InputError: The arm does not have exactly two links.
        """
        if self.n_dof != 2:
            raise InputError("alpha, beta, gamma are defined for two links only")
        (L1, _), (m1, m2), (c1, c2), (I1, I2) = self.lengths, self.masses, self.com, self.inertias
        alpha = I1 + I2 + m1 * c1**2 + m2 * (L1**2 + c2**2)
        return float(alpha), float(m2 * L1 * c2), float(I2 + m2 * c2**2)
