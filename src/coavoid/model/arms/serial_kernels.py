"""Compiled kinematics and dynamics of a serial chain of revolute joints.

The kernels take the chain as constant arrays (a :class:`SerialChain`): per joint ``k``
its placement in its parent's frame and its rotation axis, per body its mass, centre of
mass and rotational inertia.  :class:`~coavoid.model.arms.urdf.UrdfArm` builds that table
from its Pinocchio model when the reduced model is a plain revolute chain (its
``compiled_kernel`` is then ``"serial"``), and the fused cell kernel of
:mod:`coavoid.model.cell_kernels` calls these functions for such arms.  Bodies follow the
convention of :mod:`coavoid.model.arms.base`: body 0 the base, body ``k`` the body moved
by joint ``k``; Jacobians are world-aligned.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

__all__ = ["SerialChain", "dynamics_rows", "serial_dynamics", "serial_dynamics_from_frames",
           "serial_dynamics_into", "serial_frames", "serial_frames_into",
           "serial_point"]


@dataclass(frozen=True, eq=False)
class SerialChain:
    """The constant parameters of the compiled serial kernels for an ``n``-joint chain.

    Attributes:
        placements: Shape ``(n, 4, 4)``: joint ``k``'s placement in its parent's frame
            (joint 0 in the world, the base placement included), homogeneous [m].
        axes: Shape ``(n, 3)``: each rotation axis in its own joint frame (unit).
        base: Shape ``(4, 4)``: the base placement (body 0's frame), homogeneous [m].
        masses: Shape ``(n,)`` [kg]: mass of body ``k + 1``.
        levers: Shape ``(n, 3)`` [m]: centre of mass of body ``k + 1``, in its frame.
        inertias: Shape ``(n, 3, 3)`` [kg m^2]: rotational inertia of body ``k + 1``
            about its centre of mass, in its frame.
    """

    placements: np.ndarray
    axes: np.ndarray
    base: np.ndarray
    masses: np.ndarray
    levers: np.ndarray
    inertias: np.ndarray


@njit(cache=True)
def serial_frames(q, placements, axes, base):  # pragma: no cover - compiled
    r"""Compute the body frames and world-aligned Jacobians of a serial revolute chain.

    ``placements[k]`` (4x4) places joint k in its parent's frame (joint 0 in the world,
    the base placement included); ``axes[k]`` is its rotation axis in its own frame.
    Body 0 is the base frame ``base``; body k+1 the frame of joint k after its rotation
    (Rodrigues: ``c I + s [a]x + (1 - c) a a^T``).  Column j of body b's Jacobians
    (j < b), with ``w_j`` the world axis of joint j and ``o_b`` the origin of body b:

    .. math::

        Jw_b[:, j] = w_j,   Jv_b[:, j] = w_j \times (o_b - o_{j+1})

    and 0 for ``j >= b``.  :func:`serial_frames_into` without allocation.

    Args:
        q: Joint angles, shape ``(n,)`` [rad].
        placements: Joint placements, shape ``(n, 4, 4)`` (:class:`SerialChain`).
        axes: Joint axes, shape ``(n, 3)``.
        base: Base placement, shape ``(4, 4)``.

    Returns:
        ``(R, o, Jv, Jw)``: body rotations ``(n + 1, 3, 3)``, body origins
            ``(n + 1, 3)`` [m], linear Jacobians of the origins ``(n + 1, 3, n)`` [m/rad]
            and angular Jacobians ``(n + 1, 3, n)`` [1], all in world axes.
    """
    n = q.shape[0]
    R = np.zeros((n + 1, 3, 3))
    o = np.zeros((n + 1, 3))
    Jv = np.zeros((n + 1, 3, n))
    Jw = np.zeros((n + 1, 3, n))
    serial_frames_into(q, 0, n, placements, axes, base, 0, R, o, Jv, Jw, np.zeros((n, 3)),
                       np.zeros((4, 3, 3)))
    return R, o, Jv, Jw


@njit(cache=True)
def serial_frames_into(q, s, e, placements, axes, base, b0, R, o, Jv, Jw, w, sc
                       ):  # pragma: no cover - compiled
    """Write the frames of :func:`serial_frames` for joints ``s:e`` of stacked arrays.

    The chain's joints are ``q[s:e]`` (rows ``s:e`` of ``placements``, ``axes`` and of
    the world axes ``w``); its bodies are rows ``b0:b0 + e - s + 1`` of ``R``, ``o``,
    ``Jv`` and ``Jw`` (columns ``0:e - s`` of the Jacobians).  The Jacobian entries of
    columns ``j >= b`` are not written (they stay zero).

    Args:
        q: Stacked joint angles ``(N,)`` [rad].
        s: The chain's first joint.
        e: One past its last joint.
        placements: Stacked joint placements ``(N, 4, 4)``.
        axes: Stacked joint axes ``(N, 3)``.
        base: The chain's base placement ``(4, 4)``.
        b0: The row of its body 0.
        R: Body rotations ``(B, 3, 3)``, written.
        o: Body origins ``(B, 3)`` [m], written.
        Jv: Linear Jacobians ``(B, 3, m)`` [m/rad], written.
        Jw: Angular Jacobians ``(B, 3, m)``, written.
        w: Stacked world joint axes ``(N, 3)``, written.
        sc: Scratch ``(4, 3, 3)``.
    """
    n = e - s
    for i in range(3):
        o[b0, i] = base[i, 3]
        for j in range(3):
            R[b0, i, j] = base[i, j]
    Rp = sc[0]
    Rj = sc[1]
    rot = sc[2]
    pp = sc[3, 0]
    for i in range(3):
        pp[i] = 0.0
        for j in range(3):
            Rp[i, j] = 1.0 if i == j else 0.0
    for k in range(n):
        P = placements[s + k]
        for i in range(3):  # Rj = Rp P_R, pj = Rp P_p + pp
            acc = pp[i]
            for m in range(3):
                acc += Rp[i, m] * P[m, 3]
            o[b0 + k + 1, i] = acc
            for j in range(3):
                acc = 0.0
                for m in range(3):
                    acc += Rp[i, m] * P[m, j]
                Rj[i, j] = acc
        ax, ay, az = axes[s + k, 0], axes[s + k, 1], axes[s + k, 2]
        c, sn = np.cos(q[s + k]), np.sin(q[s + k])
        t = 1.0 - c  # Rodrigues: c I + s [a]x + (1 - c) a a^T
        rot[0, 0] = c + t * ax * ax
        rot[0, 1] = t * ax * ay - sn * az
        rot[0, 2] = t * ax * az + sn * ay
        rot[1, 0] = t * ay * ax + sn * az
        rot[1, 1] = c + t * ay * ay
        rot[1, 2] = t * ay * az - sn * ax
        rot[2, 0] = t * az * ax - sn * ay
        rot[2, 1] = t * az * ay + sn * ax
        rot[2, 2] = c + t * az * az
        for i in range(3):
            w[s + k, i] = Rj[i, 0] * ax + Rj[i, 1] * ay + Rj[i, 2] * az
            for j in range(3):
                R[b0 + k + 1, i, j] = Rj[i, 0] * rot[0, j] + Rj[i, 1] * rot[1, j] \
                    + Rj[i, 2] * rot[2, j]
        for i in range(3):
            pp[i] = o[b0 + k + 1, i]
            for j in range(3):
                Rp[i, j] = R[b0 + k + 1, i, j]
    for b in range(1, n + 1):
        for j in range(b):
            d0 = o[b0 + b, 0] - o[b0 + j + 1, 0]
            d1 = o[b0 + b, 1] - o[b0 + j + 1, 1]
            d2 = o[b0 + b, 2] - o[b0 + j + 1, 2]
            w0, w1, w2 = w[s + j, 0], w[s + j, 1], w[s + j, 2]
            Jw[b0 + b, 0, j], Jw[b0 + b, 1, j], Jw[b0 + b, 2, j] = w0, w1, w2
            Jv[b0 + b, 0, j] = w1 * d2 - w2 * d1
            Jv[b0 + b, 1, j] = w2 * d0 - w0 * d2
            Jv[b0 + b, 2, j] = w0 * d1 - w1 * d0


@njit(cache=True)
def serial_point(q, placements, axes, base, body, local):  # pragma: no cover - compiled
    """Return the world position and linear Jacobian of a point fixed to ``body``.

    Args:
        q: Joint angles, shape ``(n,)`` [rad].
        placements: Joint placements, shape ``(n, 4, 4)`` (:class:`SerialChain`).
        axes: Joint axes, shape ``(n, 3)``.
        base: Base placement, shape ``(4, 4)``.
        body: Body index, 0 (base) to ``n``.
        local: The point in the body's frame, shape ``(3,)`` [m].

    Returns:
        ``(p, J)``: the position ``(3,)`` [m] and its Jacobian ``(3, n)`` [m/rad]
            (``v = v_o + w x d`` per column).
    """
    R, o, Jv, Jw = serial_frames(q, placements, axes, base)
    n = q.shape[0]
    p = np.zeros(3)
    for i in range(3):
        p[i] = o[body, i] + R[body, i, 0] * local[0] + R[body, i, 1] * local[1] \
            + R[body, i, 2] * local[2]
    d0, d1, d2 = p[0] - o[body, 0], p[1] - o[body, 1], p[2] - o[body, 2]
    J = np.zeros((3, n))
    for j in range(n):  # v = v_o + w x d
        wx, wy, wz = Jw[body, 0, j], Jw[body, 1, j], Jw[body, 2, j]
        J[0, j] = Jv[body, 0, j] + wy * d2 - wz * d1
        J[1, j] = Jv[body, 1, j] + wz * d0 - wx * d2
        J[2, j] = Jv[body, 2, j] + wx * d1 - wy * d0
    return p, J


@njit(cache=True)
def serial_dynamics(q, qd, placements, axes, base, masses, levers, inertias, gravity
                     ):  # pragma: no cover - compiled
    """Return ``(M, C qd, G)`` of a serial revolute chain.

    :func:`serial_frames` followed by :func:`serial_dynamics_from_frames` (see there for
    the formulas).

    Args:
        q: Joint angles, shape ``(n,)`` [rad].
        qd: Joint velocities, shape ``(n,)`` [rad/s].
        placements: Joint placements, shape ``(n, 4, 4)`` (:class:`SerialChain`).
        axes: Joint axes, shape ``(n, 3)``.
        base: Base placement, shape ``(4, 4)``.
        masses: Body masses, shape ``(n,)`` [kg].
        levers: Centres of mass in the body frames, shape ``(n, 3)`` [m].
        inertias: Rotational inertias about the centres of mass, shape ``(n, 3, 3)``
            [kg m^2].
        gravity: Gravity vector in the world, shape ``(3,)`` [m/s^2].

    Returns:
        ``(M, Cqd, G)``: the inertia matrix ``(n, n)`` [kg m^2], the Coriolis and
            centrifugal torques ``(n,)`` [N m] and the gravity torques ``(n,)`` [N m].
    """
    R, o, Jv, Jw = serial_frames(q, placements, axes, base)
    return serial_dynamics_from_frames(qd, R, o, Jv, Jw, masses, levers, inertias, gravity)


@njit(cache=True)
def serial_dynamics_from_frames(qd, R, o, Jv, Jw, masses, levers, inertias, gravity
                                ):  # pragma: no cover - compiled
    r"""Return ``(M, C qd, G)`` of a serial revolute chain from its frames and Jacobians.

    The frames and Jacobians are in world axes, as :func:`serial_frames` returns them.
    Body b (1..n) has mass ``masses[b-1]``, centre of mass ``levers[b-1]`` and rotational
    inertia about it ``inertias[b-1]`` (both in the body frame).  With ``Jc_b``/``Jw_b`` the
    linear Jacobian of its centre of mass and its angular Jacobian (``I_b`` in world
    axes, ``R_b I R_b^T``):

    .. math::

        M = \sum_b m_b Jc_b^T Jc_b + Jw_b^T I_b Jw_b,   G = -\sum_b m_b Jc_b^T g

        C\dot q = \sum_b m_b Jc_b^T a_b + Jw_b^T (I_b \alpha_b + \omega_b \times I_b \omega_b)

    Plain text::

        M  = sum_b m_b Jc_b^T Jc_b + Jw_b^T I_b Jw_b,        G = -sum_b m_b Jc_b^T g
        Cqd = sum_b m_b Jc_b^T a_b + Jw_b^T (I_b alpha_b + w_b x I_b w_b)

    where ``a_b = dJc_b/dt qd`` and ``alpha_b = dJw_b/dt qd`` are the velocity-product
    accelerations.  Axis j is fixed in body j+1, so ``d w_j/dt = omega_{j+1} x w_j``, and
    column j of ``Jc_b`` is ``w_j x (c_b - o_{j+1})``.

    Args:
        qd: Joint velocities, shape ``(n,)`` [rad/s].
        R: Body rotations, shape ``(n + 1, 3, 3)``.
        o: Body origins, shape ``(n + 1, 3)`` [m].
        Jv: Linear Jacobians of the body origins, shape ``(n + 1, 3, n)`` [m/rad].
        Jw: Angular Jacobians, shape ``(n + 1, 3, n)``.
        masses: Body masses, shape ``(n,)`` [kg].
        levers: Centres of mass in the body frames, shape ``(n, 3)`` [m].
        inertias: Rotational inertias about the centres of mass, shape ``(n, 3, 3)``
            [kg m^2].
        gravity: Gravity vector in the world, shape ``(3,)`` [m/s^2].

    Returns:
        ``(M, Cqd, G)``: the inertia matrix ``(n, n)`` [kg m^2] (symmetric), the
            Coriolis and centrifugal torques ``(n,)`` [N m] and the gravity torques ``(n,)``
            [N m].
    """
    n = qd.shape[0]
    M = np.zeros((n, n))
    h = np.zeros(n)
    G = np.zeros(n)
    serial_dynamics_into(qd, 0, n, 0, R, o, Jv, Jw, masses, levers, inertias, gravity, M, h,
                         G, np.zeros((dynamics_rows(n), 3)))
    return M, h, G


@njit(cache=True)
def dynamics_rows(m):  # pragma: no cover - compiled
    """Return the rows of the scratch of :func:`serial_dynamics_into` for ``m`` joints.

    Args:
        m: The largest chain's joints.

    Returns:
        The rows (the scratch is ``(rows, 3)``).
    """
    return 6 * m + 12


@njit(cache=True)
def serial_dynamics_into(qd, s, e, b0, R, o, Jv, Jw, masses, levers, inertias, gravity, M, h,
                         G, dw):  # pragma: no cover - compiled
    """Write :func:`serial_dynamics_from_frames` of joints ``s:e`` into stacked arrays.

    The chain's bodies are rows ``b0:b0 + e - s + 1`` of the frames (as
    :func:`serial_frames_into` writes them), its joints rows and columns ``s:e`` of
    ``qd``, ``masses``, ``levers``, ``inertias``, ``M``, ``h`` and ``G`` (the block of
    ``M`` and the rows of ``h``, ``G`` are overwritten).

    Args:
        qd: Stacked joint velocities ``(N,)`` [rad/s].
        s: The chain's first joint.
        e: One past its last joint.
        b0: The row of its body 0.
        R: Body rotations ``(B, 3, 3)``.
        o: Body origins ``(B, 3)`` [m].
        Jv: Linear Jacobians of the origins ``(B, 3, m)`` [m/rad].
        Jw: Angular Jacobians ``(B, 3, m)``.
        masses: Stacked body masses ``(N,)`` [kg].
        levers: Stacked centres of mass ``(N, 3)`` [m].
        inertias: Stacked rotational inertias ``(N, 3, 3)`` [kg m^2].
        gravity: Gravity in the world ``(3,)`` [m/s^2].
        M: Inertia matrix ``(N, N)`` [kg m^2], block written.
        h: Coriolis and centrifugal torques ``(N,)`` [N m], rows written.
        G: Gravity torques ``(N,)`` [N m], rows written.
        dw: Scratch ``(dynamics_rows(m), 3)``, ``m >= e - s``.
    """
    n = e - s
    mw = (dw.shape[0] - 12) // 6
    OM = mw  # rows of dw: world axes, body angular velocities, origin velocities, Jc^T,
    VO = 2 * mw + 1  # Iw w_j, the axes' rates d w_j / dt / qd_j
    JC = 3 * mw + 2
    IWW = 4 * mw + 2
    EE = 5 * mw + 2
    IW = 6 * mw + 2
    TMP = IW + 3
    CC, VC, AA, AL = TMP + 3, TMP + 4, TMP + 5, TMP + 6
    for i in range(n):
        h[s + i] = 0.0
        G[s + i] = 0.0
        for j in range(n):
            M[s + i, s + j] = 0.0
    for i in range(3):
        dw[OM, i] = 0.0
        dw[VO, i] = 0.0
    for b in range(1, n + 1):
        for i in range(3):
            dw[b - 1, i] = Jw[b0 + b, i, b - 1]
            acc_w = 0.0
            acc_v = 0.0
            for j in range(b):
                acc_w += Jw[b0 + b, i, j] * qd[s + j]
                acc_v += Jv[b0 + b, i, j] * qd[s + j]
            dw[OM + b, i] = acc_w
            dw[VO + b, i] = acc_v
    for j in range(n):  # d w_j / dt = omega_{j+1} x w_j (per unit qd_j), once per joint
        o10, o11, o12 = dw[OM + j + 1, 0], dw[OM + j + 1, 1], dw[OM + j + 1, 2]
        w0, w1, w2 = dw[j, 0], dw[j, 1], dw[j, 2]
        dw[EE + j, 0] = o11 * w2 - o12 * w1
        dw[EE + j, 1] = o12 * w0 - o10 * w2
        dw[EE + j, 2] = o10 * w1 - o11 * w0
    for i in range(3):
        dw[AL, i] = 0.0  # alpha_b = sum_{j < b} (d w_j / dt) qd_j, a running sum over b
    for b in range(1, n + 1):
        mb = masses[s + b - 1]
        rb = b0 + b
        for i in range(3):
            dw[CC, i] = o[rb, i] + R[rb, i, 0] * levers[s + b - 1, 0] \
                + R[rb, i, 1] * levers[s + b - 1, 1] + R[rb, i, 2] * levers[s + b - 1, 2]
        for i in range(3):  # Iw = R I R^T
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    acc += R[rb, i, k] * inertias[s + b - 1, k, j]
                dw[TMP + i, j] = acc
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for k in range(3):
                    acc += dw[TMP + i, k] * R[rb, j, k]
                dw[IW + i, j] = acc
        c0, c1, c2 = dw[CC, 0], dw[CC, 1], dw[CC, 2]
        for j in range(b):
            d0, d1, d2 = c0 - o[b0 + j + 1, 0], c1 - o[b0 + j + 1, 1], c2 - o[b0 + j + 1, 2]
            dw[JC + j, 0] = dw[j, 1] * d2 - dw[j, 2] * d1
            dw[JC + j, 1] = dw[j, 2] * d0 - dw[j, 0] * d2
            dw[JC + j, 2] = dw[j, 0] * d1 - dw[j, 1] * d0
        for i in range(3):
            acc = 0.0
            for j in range(b):
                acc += dw[JC + j, i] * qd[s + j]
            dw[VC, i] = acc
        for i in range(3):
            dw[AA, i] = 0.0
        qj = qd[s + b - 1]
        if qj != 0.0:
            dw[AL, 0] += dw[EE + b - 1, 0] * qj
            dw[AL, 1] += dw[EE + b - 1, 1] * qj
            dw[AL, 2] += dw[EE + b - 1, 2] * qj
        for j in range(b):
            qj = qd[s + j]
            if qj == 0.0:
                continue
            w0, w1, w2 = dw[j, 0], dw[j, 1], dw[j, 2]
            e0, e1, e2 = dw[EE + j, 0], dw[EE + j, 1], dw[EE + j, 2]
            d0, d1, d2 = c0 - o[b0 + j + 1, 0], c1 - o[b0 + j + 1, 1], c2 - o[b0 + j + 1, 2]
            u0 = dw[VC, 0] - dw[VO + j + 1, 0]
            u1 = dw[VC, 1] - dw[VO + j + 1, 1]
            u2 = dw[VC, 2] - dw[VO + j + 1, 2]
            dw[AA, 0] += qj * (e1 * d2 - e2 * d1 + w1 * u2 - w2 * u1)
            dw[AA, 1] += qj * (e2 * d0 - e0 * d2 + w2 * u0 - w0 * u2)
            dw[AA, 2] += qj * (e0 * d1 - e1 * d0 + w0 * u1 - w1 * u0)
        ob0, ob1, ob2 = dw[OM + b, 0], dw[OM + b, 1], dw[OM + b, 2]
        al0, al1, al2 = dw[AL, 0], dw[AL, 1], dw[AL, 2]
        Io0 = dw[IW, 0] * ob0 + dw[IW, 1] * ob1 + dw[IW, 2] * ob2
        Io1 = dw[IW + 1, 0] * ob0 + dw[IW + 1, 1] * ob1 + dw[IW + 1, 2] * ob2
        Io2 = dw[IW + 2, 0] * ob0 + dw[IW + 2, 1] * ob1 + dw[IW + 2, 2] * ob2
        tq0 = dw[IW, 0] * al0 + dw[IW, 1] * al1 + dw[IW, 2] * al2 + ob1 * Io2 - ob2 * Io1
        tq1 = dw[IW + 1, 0] * al0 + dw[IW + 1, 1] * al1 + dw[IW + 1, 2] * al2 + ob2 * Io0 \
            - ob0 * Io2
        tq2 = dw[IW + 2, 0] * al0 + dw[IW + 2, 1] * al1 + dw[IW + 2, 2] * al2 + ob0 * Io1 \
            - ob1 * Io0
        a0, a1, a2 = dw[AA, 0], dw[AA, 1], dw[AA, 2]
        for j in range(b):  # Iw w_j, once per body (read by every row i <= j below)
            for k in range(3):
                dw[IWW + j, k] = dw[IW + k, 0] * dw[j, 0] + dw[IW + k, 1] * dw[j, 1] \
                    + dw[IW + k, 2] * dw[j, 2]
        for i in range(b):
            ji0, ji1, ji2 = dw[JC + i, 0], dw[JC + i, 1], dw[JC + i, 2]
            h[s + i] += mb * (ji0 * a0 + ji1 * a1 + ji2 * a2) \
                + dw[i, 0] * tq0 + dw[i, 1] * tq1 + dw[i, 2] * tq2
            G[s + i] -= mb * (ji0 * gravity[0] + ji1 * gravity[1] + ji2 * gravity[2])
            for j in range(i, b):
                acc = mb * (ji0 * dw[JC + j, 0] + ji1 * dw[JC + j, 1] + ji2 * dw[JC + j, 2])
                for k in range(3):
                    acc += dw[i, k] * dw[IWW + j, k]
                M[s + i, s + j] += acc
    for i in range(n):
        for j in range(i):
            M[s + i, s + j] = M[s + j, s + i]
