"""Point-pair distance: the paper's end-effector distance (section 3.2).

For witness points ``p_i`` (arm i) and ``p_j`` (arm j) with Jacobians ``J_i``, ``J_j``:

.. math::

    phi = |p_i - p_j|,   n = (p_j - p_i)/phi   (unit vector from i towards j)
    g_i = dphi/dq_i = -n^T J_i,   g_j = dphi/dq_j = n^T J_j
    phidot = g_i qd_i + g_j qd_j       (docs/math.md, Correction 1)

The deadlock tie-break needs each arm's "own right" of the separation direction:
in the plane ``right(n) = (n_y, -n_x, 0)`` (n turned by -90 degrees about z), in space
``right(n) = n x z`` (with x as up-vector fallback when n is vertical).  Arm i's
tangent torque is ``t_i = J_i^T right(n)`` and arm j's is ``t_j = J_j^T right(-n) =
-J_j^T right(n)``, so the two witness points are deflected in opposite directions
and a mirror-symmetric head-on pair passes like traffic keeping to one side.
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def right_of(n: np.ndarray) -> np.ndarray:
    """Return the right-hand side direction of a unit separation vector ``n``.

    In the plane (``n_z = 0``) ``right(n) = (n_y, -n_x, 0)``; in space
    ``right(n) = n x z / |n x z|``, with x as up-vector when ``|n_z| > 0.99``.

    Args:
        n: Unit separation vector, shape ``(3,)``.

    Returns:
        The unit right-hand direction, shape ``(3,)``.
    """
    out = np.zeros(3)
    out[0], out[1], out[2] = right_xyz(n[0], n[1], n[2])
    return out


@njit(cache=True, inline="always")
def right_xyz(n0: float, n1: float, n2: float
              ) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """Return :func:`right_of` of ``n = (n0, n1, n2)`` as three scalars (no allocation).

    Args:
        n0: ``n[0]``.
        n1: ``n[1]``.
        n2: ``n[2]``.

    Returns:
        ``(r0, r1, r2)``: the unit right-hand direction.
    """
    if abs(n2) < 1e-12:
        return n1, -n0, 0.0
    # spatial: n x z, with x as fallback up-vector when n is (nearly) vertical
    u0, u1, u2 = 0.0, 0.0, 1.0
    if abs(n2) > 0.99:
        u0, u1, u2 = 1.0, 0.0, 0.0
    o0 = n1 * u2 - n2 * u1
    o1 = n2 * u0 - n0 * u2
    o2 = n0 * u1 - n1 * u0
    acc = 0.0
    acc += o0 * o0
    acc += o1 * o1
    acc += o2 * o2
    nr = np.sqrt(acc)
    return o0 / nr, o1 / nr, o2 / nr


@njit(cache=True)
def point_pair(
    p_i: np.ndarray, J_i: np.ndarray, p_j: np.ndarray, J_j: np.ndarray
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return the distance, its gradients and the tangent torques of a point pair.

    See the module docstring for the formulas; for coincident points
    (``phi <= 1e-12``) the separation direction is taken as ``n = (1, 0, 0)``.

    Args:
        p_i: Witness point of arm i [m], shape ``(3,)``.
        J_i: Its Jacobian ``dp_i/dq_i`` [m/rad], shape ``(3, n_i)``.
        p_j: Witness point of arm j [m], shape ``(3,)``.
        J_j: Its Jacobian ``dp_j/dq_j`` [m/rad], shape ``(3, n_j)``.

    Returns:
        ``(phi, g_i, g_j, t_i, t_j)``: the distance ``phi`` [m], the gradients
            ``dphi/dq_i`` ``(n_i,)`` and ``dphi/dq_j`` ``(n_j,)`` [m/rad], and the tangent
            directions ``t_i`` ``(n_i,)`` and ``t_j`` ``(n_j,)`` [m/rad].
    """
    d = p_j - p_i
    phi = np.sqrt(np.sum(d * d))
    if phi > 1e-12:
        n = d / phi
    else:
        n = np.array([1.0, 0.0, 0.0])
    g_i = -(n @ J_i)
    g_j = n @ J_j
    rt = right_of(n)
    t_i = rt @ J_i
    t_j = -(rt @ J_j)
    return phi, g_i, g_j, t_i, t_j
