"""Kinematics and gravity of a whole logged path at once (numpy, vectorised over samples).

A run logs tens of thousands of samples; its metrics (``path_length``) and figures need
the end-effector position at every one.  Calling :meth:`Arm.end_effector
<coavoid.model.arms.base.Arm.end_effector>` per sample costs a few microseconds of
interpreter overhead each (tens of microseconds through Pinocchio), which made the
metrics of a 20 s two-Panda run cost seconds.  These functions compute the same
positions (and the gravity torques of the ``max_torque_ratio`` metric) for all samples
with a handful of array operations per joint.

They follow the conventions of :mod:`coavoid.model.arms.planar` and of
:func:`~coavoid.model.arms.serial_kernels.serial_frames` exactly (the same products in
the same order per sample, for the positions), so they agree with the per-sample kernels
to rounding; ``tests/model/test_arm_contract.py`` checks that on random paths.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator

import numpy as np

__all__ = ["planar_gravity_path", "planar_tip_path", "serial_gravity_path", "serial_point_path"]


def planar_tip_path(q_path: np.ndarray, lengths: np.ndarray, base: np.ndarray) -> np.ndarray:
    """Return the tip of the last link of a planar arm at every sample.

    .. math::

        p = (x_b, y_b) + sum_l L_l (cos theta_l, sin theta_l),
        theta_l = psi + q_0 + ... + q_l

    Args:
        q_path: Joint angles, ``(T, n)`` [rad].
        lengths: Link lengths ``(n,)`` [m].
        base: Base pose ``(x [m], y [m], yaw [rad])``.

    Returns:
        Tip positions ``(T, 3)`` [m] (z = 0).
    """
    q_path = np.asarray(q_path, dtype=float)
    th = base[2] + np.cumsum(q_path, axis=1)
    out = np.zeros((q_path.shape[0], 3))
    out[:, 0] = base[0] + np.cos(th) @ lengths
    out[:, 1] = base[1] + np.sin(th) @ lengths
    return out


def planar_gravity_path(q_path: np.ndarray, lengths: np.ndarray, masses: np.ndarray,
                        com: np.ndarray, base: np.ndarray, gravity: np.ndarray) -> np.ndarray:
    """Return the gravity torques of a planar arm at every sample.

    :func:`coavoid.model.arms.planar.gravity_vector` with the sums over the links taken
    as suffix sums: with ``p_i`` the position of joint ``i``, ``c_l`` the centre of mass
    of link ``l`` and ``perp(x, y) = (-y, x)``,

    .. math::

        G_i = -g . perp(S_i - m_i^+ p_i),   S_i = sum_{l >= i} m_l c_l,
        m_i^+ = sum_{l >= i} m_l

    Args:
        q_path: Joint angles, ``(T, n)`` [rad].
        lengths: Link lengths ``(n,)`` [m].
        masses: Link masses ``(n,)`` [kg].
        com: Centre-of-mass distances from the joints ``(n,)`` [m].
        base: Base pose ``(x [m], y [m], yaw [rad])``.
        gravity: In-plane gravity ``(2,)`` [m/s^2].

    Returns:
        ``G`` at each sample, ``(T, n)`` [N m].
    """
    q_path = np.asarray(q_path, dtype=float)
    th = base[2] + np.cumsum(q_path, axis=1)
    c, s = np.cos(th), np.sin(th)
    # joint positions p_0 .. p_{n-1}: the base, then the cumulated links
    px = base[0] + np.concatenate([np.zeros((q_path.shape[0], 1)),
                                   np.cumsum(c * lengths, axis=1)[:, :-1]], axis=1)
    py = base[1] + np.concatenate([np.zeros((q_path.shape[0], 1)),
                                   np.cumsum(s * lengths, axis=1)[:, :-1]], axis=1)
    mcx = masses * (px + com * c)
    mcy = masses * (py + com * s)
    sx = np.cumsum(mcx[:, ::-1], axis=1)[:, ::-1]
    sy = np.cumsum(mcy[:, ::-1], axis=1)[:, ::-1]
    m_plus = np.cumsum(masses[::-1])[::-1]
    rx = sx - m_plus * px
    ry = sy - m_plus * py
    out: np.ndarray = gravity[0] * ry - gravity[1] * rx
    return out


def serial_gravity_path(q_path: np.ndarray, placements: np.ndarray, axes: np.ndarray,
                        base: np.ndarray, masses: np.ndarray, levers: np.ndarray,
                        gravity: np.ndarray) -> np.ndarray:
    """Return the gravity torques of a serial revolute chain at every sample.

    ``G = -sum_b m_b Jc_b^T g`` of
    :func:`~coavoid.model.arms.serial_kernels.serial_dynamics_from_frames`, column ``j``
    of ``Jc_b`` being ``w_j x (c_b - o_{j+1})`` (world axis ``w_j`` and origin ``o_{j+1}``
    of joint ``j``, centre of mass ``c_b`` of body ``b``), summed over the bodies first:

    .. math::

        G_j = -w_j . ((S_j - m_j^+ o_{j+1}) x g),   S_j = sum_{b > j} m_b c_b,
        m_j^+ = sum_{b > j} m_b

    Args:
        q_path: Joint angles, ``(T, n)`` [rad].
        placements: Joint placements ``(n, 4, 4)``
            (:class:`~coavoid.model.arms.serial_kernels.SerialChain`).
        axes: Joint axes ``(n, 3)``, unit, in their joints' frames.
        base: Base placement ``(4, 4)`` (unused: joint 0's placement includes it).
        masses: Body masses ``(n,)`` [kg] (body ``k + 1``).
        levers: Centres of mass in the body frames ``(n, 3)`` [m].
        gravity: World gravity ``(3,)`` [m/s^2].

    Returns:
        ``G`` at each sample, ``(T, n)`` [N m].
    """
    del base  # placements[0] places joint 0 in the world
    q_path = np.asarray(q_path, dtype=float)
    n_t, n = q_path.shape
    w = np.empty((n, n_t, 3))  # world axis of each joint
    o = np.empty((n, n_t, 3))  # origin of each joint (of body k + 1)
    mc = np.empty((n, n_t, 3))  # m_b c_b of body k + 1
    for k, pos, rot_j, rot_p in _serial_frames_path(q_path, placements, axes, n):
        w[k] = rot_j @ axes[k]
        o[k] = pos
        mc[k] = masses[k] * (pos + rot_p @ levers[k])
    s_j = np.cumsum(mc[::-1], axis=0)[::-1]
    m_plus = np.cumsum(masses[::-1])[::-1]
    r = s_j - m_plus[:, None, None] * o
    out: np.ndarray = -np.einsum("ktx,ktx->tk", w, np.cross(r, gravity))
    return out


def serial_point_path(q_path: np.ndarray, placements: np.ndarray, axes: np.ndarray,
                      base: np.ndarray, body: int, local: np.ndarray) -> np.ndarray:
    """Return a point fixed to ``body`` of a serial revolute chain at every sample.

    Body 0 is the base frame ``base``; body ``k + 1`` is joint ``k``'s frame after its
    rotation, ``F_{k+1} = F_k P_k Rot(a_k, q_k)`` from the identity (``placements[0]``
    places joint 0 in the world), Rodrigues' ``c I + s [a]x + (1 - c) a a^T``.

    Args:
        q_path: Joint angles, ``(T, n)`` [rad].
        placements: Joint placements ``(n, 4, 4)``
            (:class:`~coavoid.model.arms.serial_kernels.SerialChain`).
        axes: Joint axes ``(n, 3)``, unit, in their joints' frames.
        base: Base placement ``(4, 4)``.
        body: Body index, 0 (base) to ``n``.
        local: The point in the body's frame ``(3,)`` [m].

    Returns:
        Positions ``(T, 3)`` [m] in the world frame.
    """
    q_path = np.asarray(q_path, dtype=float)
    n_t = q_path.shape[0]
    local = np.asarray(local, dtype=float)
    if body == 0:
        return np.broadcast_to(base[:3, 3] + base[:3, :3] @ local, (n_t, 3)).copy()
    _, pos, _, rot_p = deque(_serial_frames_path(q_path, placements, axes, body), maxlen=1)[0]
    return pos + rot_p @ local


def _serial_frames_path(q_path: np.ndarray, placements: np.ndarray, axes: np.ndarray,
                        bodies: int) -> Iterator[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
    """Yield, for joints ``k = 0 .. bodies - 1``, the frame of body ``k + 1`` at every sample.

    ``F_{k+1} = F_k P_k Rot(a_k, q_k)`` (see :func:`serial_point_path`): ``(k, o, R_j,
    R)`` with the origin ``o`` ``(T, 3)``, the rotation before the joint's own ``R_j``
    and after it ``R`` ``(T, 3, 3)``.
    """
    n_t = q_path.shape[0]
    rot_p = np.broadcast_to(np.eye(3), (n_t, 3, 3))
    pos = np.zeros((n_t, 3))
    for k in range(bodies):
        P = placements[k]
        pos = pos + rot_p @ P[:3, 3]
        rot_j = rot_p @ P[:3, :3]
        a = axes[k]
        c = np.cos(q_path[:, k])[:, None, None]
        s = np.sin(q_path[:, k])[:, None, None]
        cross = np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])
        rot = c * np.eye(3) + s * cross + (1.0 - c) * np.outer(a, a)
        rot_p = rot_j @ rot
        yield k, pos, rot_j, rot_p
