"""The terms of the cooperative law (paper eq. 11), each a small pure function.

For arm ``i`` the law is the sum of five terms (see ``docs/math.md``, The law):

.. math::

    u_i = u_o,i + u_a,i − k_v,i q̇_i + u_d,i + u_ε,i

Notation follows the paper and ``docs/math.md``: ``e = q - q^d`` the joint error [rad],
``phi`` a pair distance [m], ``phidot = g_i qd_i + g_j qd_j`` its true rate [m/s] (see
``docs/math.md``, Correction 1), ``r < R`` the collision and detection radii [m].  The
paper's equation numbers (as docs/math.md cites them): the objective ``V_o`` eq. 5, the
avoidance function ``V_a`` eq. 8 and its gradient eq. 9, the law eq. 11, the weight ``W``
eq. 12.  The text of the paper we have lost its numbering, so only eqs. 2 and 11, which
its prose names, are checked against it.  All functions are compiled with numba and are also
callable from Python with floats and numpy arrays.
"""

from __future__ import annotations

import numpy as np
from numba import njit

READING_EQ11 = 0
"""Paper eq. 11: ``u_o = -k_p dV_o/dq`` with ``V_o = k_p/2 |e|^2``: stiffness ``k_p^2``."""
READING_SECTION5 = 1
"""Paper section 5: ``u_o = -k_p (q - q^d)``: stiffness ``k_p``."""


@njit(cache=True)
def tracking_potential(e: np.ndarray, k_p: float, mu_o: float, reading: int) -> float:
    """Return the tracking potential ``P`` whose negative gradient is ``u_o`` (paper eq. 5).

    The objective (paper eq. 5, ``mu_o = inf``: no saturation) is

    .. math::

        V_o(e) = k_p/2 |e|²                   for |e| ≤ μ_o/k_p
        V_o(e) = μ_o |e| − μ_o²/(2 k_p)       beyond

        P = k_p V_o   (eq. 11 reading),       P = V_o   (section 5 reading)

    Eq. 11 reading (``reading = READING_EQ11``): ``u_o = -k_p dV_o/dq`` has stiffness
    ``k_p^2`` [N m/rad] and saturates at ``k_p mu_o`` [N m].  Section 5 reading: stiffness
    ``k_p``, saturation ``mu_o``.  This ``P`` is the tracking part of the Lyapunov function
    (see ``docs/math.md``, Certificate).

    Args:
        e: Joint error ``q - q^d`` of one arm, shape ``(m,)`` [rad].
        k_p: Tracking gain, ``> 0``.
        mu_o: Saturation level of the objective's gradient, ``> 0``; ``inf`` for none.
        reading: ``READING_EQ11`` or ``READING_SECTION5``.

    Returns:
        The potential ``P`` [J].
    """
    return tracking_potential_of_norm(np.sqrt(np.sum(e * e)), k_p, mu_o, reading)


@njit(cache=True)
def tracking_potential_of_norm(ne: float, k_p: float, mu_o: float, reading: int) -> float:
    """Return :func:`tracking_potential` as a function of ``|e| = ne`` (allocation-free).

    Args:
        ne: Norm of the joint error ``|e|`` [rad], ``>= 0``.
        k_p: Tracking gain, ``> 0``.
        mu_o: Saturation level, ``> 0``; ``inf`` for none.
        reading: ``READING_EQ11`` or ``READING_SECTION5``.

    Returns:
        The potential ``P`` [J].
    """
    if ne <= mu_o / k_p:
        v = 0.5 * k_p * ne * ne
    else:
        v = mu_o * ne - mu_o * mu_o / (2.0 * k_p)
    return k_p * v if reading == READING_EQ11 else v


@njit(cache=True)
def tracking_torque(e: np.ndarray, k_p: float, mu_o: float, reading: int) -> np.ndarray:
    """Return the tracking torque ``u_o = -dP/dq`` (paper eq. 11).

    With the gradient of the objective, in the eq. 11 reading:

    .. math::

        u_o = −k_p ∂V_o/∂q = −k_p² e            for |e| ≤ μ_o/k_p
        u_o = −k_p μ_o e/|e|                    when saturated

    The section-5 reading drops one factor ``k_p``.  Continuous at ``|e| = mu_o/k_p``.

    Args:
        e: Joint error ``q - q^d`` of one arm, shape ``(m,)`` [rad].
        k_p: Tracking gain, ``> 0``.
        mu_o: Saturation level, ``> 0``; ``inf`` for none.
        reading: ``READING_EQ11`` or ``READING_SECTION5``.

    Returns:
        The torque ``u_o``, shape ``(m,)`` [N m].
    """
    ne = np.sqrt(np.sum(e * e))
    out = np.empty_like(e)
    for j in range(e.shape[0]):
        out[j] = tracking_torque_component(e[j], ne, k_p, mu_o, reading)
    return out


@njit(cache=True)
def tracking_torque_component(e_j: float, ne: float, k_p: float, mu_o: float, reading: int
                              ) -> float:
    """Return component ``j`` of :func:`tracking_torque` from ``e_j`` and ``ne = |e|``.

    Args:
        e_j: Component ``j`` of the joint error [rad].
        ne: Norm of the whole joint error ``|e|`` [rad].
        k_p: Tracking gain, ``> 0``.
        mu_o: Saturation level, ``> 0``; ``inf`` for none.
        reading: ``READING_EQ11`` or ``READING_SECTION5``.

    Returns:
        The torque component ``u_o[j]`` [N m].
    """
    g = k_p * e_j if ne <= mu_o / k_p else mu_o * e_j / ne
    return -(k_p * g) if reading == READING_EQ11 else -g


@njit(cache=True)
def avoidance_potential(phi: float, r: float, R: float) -> float:
    """Return the avoidance function ``V_a(phi)`` (paper eq. 8).

    .. math::

        V_a(φ) = (min(0, (φ − R)/(φ − r)))²     for φ > r

    Zero beyond the detection radius ``R``, ``+inf`` at and below ``r``.

    Args:
        phi: Pair distance [m].
        r: Collision radius [m], ``0 <= r < R``.
        R: Detection radius [m].

    Returns:
        ``V_a`` (dimensionless), in ``[0, inf]``.
    """
    if phi <= r:
        return np.inf
    if phi >= R:
        return 0.0
    x = (phi - R) / (phi - r)
    return x * x


@njit(cache=True)
def avoidance_potential_derivative(phi: float, r: float, R: float) -> float:
    """Return the derivative ``V_a'(phi)`` of :func:`avoidance_potential` (paper eq. 9).

    .. math::

        V_a'(φ) = 2 (R − r)(φ − R)/(φ − r)³     for r < φ ≤ R,    0 beyond

    The paper's eq. 9 is the gradient ``∂V_a/∂q_i = V_a'(φ) ∂φ/∂q_i``.  Non-positive;
    ``-inf`` at and below ``r``.

    Args:
        phi: Pair distance [m].
        r: Collision radius [m], ``0 <= r < R``.
        R: Detection radius [m].

    Returns:
        ``V_a'`` [1/m], in ``[-inf, 0]``.
    """
    if phi <= r:
        return -np.inf
    if phi >= R:
        return 0.0
    d = phi - r
    return 2.0 * (R - r) * (phi - R) / (d * d * d)


@njit(cache=True)
def velocity_weight(phidot: float, delta: float, w_eps: float = 0.0) -> float:
    """Return the relative-velocity weight ``W`` (paper eq. 12 with Correction 1).

    With the true rate ``phidot`` (see ``docs/math.md``, Correction 1):

    .. math::

        W = δ − φ̇                      if φ̇ ≤ 0   (approaching)
        W = δ max(0, 1 − φ̇/w_ε)        if φ̇ > 0   (receding; 0 when w_ε = 0)

    so ``W >= delta`` whenever the pair approaches.  ``w_eps > 0`` adds this boundary
    layer on the receding side only.  W is then continuous and the certificate is
    untouched: ``(delta - W) phidot = delta min(1, phidot/w_eps) phidot >= 0`` on the
    receding side, so ``k_a (delta - W) V_a' phidot <= 0`` still holds everywhere.

    Args:
        phidot: Rate of the pair distance [m/s].
        delta: The weight's constant ``delta`` [m/s], ``> 0``.
        w_eps: Width of the receding-side boundary layer [m/s], ``>= 0`` (0: the
            paper's switch).

    Returns:
        The weight ``W`` [m/s], ``>= 0``.
    """
    if phidot <= 0.0:
        return delta - phidot
    if w_eps > 0.0 and phidot < w_eps:
        return delta * (1.0 - phidot / w_eps)
    return 0.0


@njit(cache=True)
def paper_distance_rate(grad: np.ndarray, qd: np.ndarray, k: int, s_i: int, s_j: int,
                        m: int) -> float:
    """Return the paper's distance rate for arm ``i`` of pair ``k`` (Correction 1 undone).

    .. math::

        φ̇_paper,i = ∂φ/∂q_i (q̇_i − q̇_j)

    It equals the true rate ``g_i qd_i + g_j qd_j`` only when ``g_j = -g_i`` (both arms
    with the same Jacobian at that instant); for arm ``j`` swap ``i`` and ``j``.  Only for
    measuring what the correction changes (option ``phidot_form = "paper"``, see
    ``docs/math.md``).

    Args:
        grad: Pair rows ``dphi_k/dq`` over all joints [m/rad], ``(P, N)``.
        qd: Stacked joint velocities [rad/s], ``(N,)``.
        k: The pair.
        s_i: First joint of arm ``i``.
        s_j: First joint of arm ``j``.
        m: Joints of each of the two arms (equal).

    Returns:
        The rate [m/s].
    """
    acc = 0.0
    for j in range(m):
        acc += grad[k, s_i + j] * (qd[s_i + j] - qd[s_j + j])
    return acc


@njit(cache=True)
def apf_potential(phi: float, r: float, R: float, eta: float) -> float:
    """Return Khatib's FIRAS potential ``U`` on the clearance (the ``apf`` baseline).

    On the clearance ``rho = phi - r`` with influence distance ``rho_0 = R - r``:

    .. math::

        U = η/2 (1/ρ − 1/ρ_0)²     for ρ ≤ ρ_0,    0 beyond

    ``+inf`` at and below ``r``.  With ``eta = 2 k_a delta (R - r)^2`` this is
    ``delta k_a V_a`` (see ``docs/math.md``, The law).

    Args:
        phi: Pair distance [m].
        r: Collision radius [m], ``0 <= r < R``.
        R: Detection radius [m].
        eta: Gain ``eta`` [J m^2], ``> 0``.

    Returns:
        The potential ``U`` [J].
    """
    if phi <= r:
        return np.inf
    if phi >= R:
        return 0.0
    x = 1.0 / (phi - r) - 1.0 / (R - r)
    return 0.5 * eta * x * x


@njit(cache=True)
def apf_potential_derivative(phi: float, r: float, R: float, eta: float) -> float:
    """Return the derivative of :func:`apf_potential` with respect to ``phi``.

    .. math::

        dU/dφ = −η (1/ρ − 1/ρ_0)/ρ²     for ρ ≤ ρ_0,    0 beyond

    Non-positive; ``-inf`` at and below ``r``.

    Args:
        phi: Pair distance [m].
        r: Collision radius [m], ``0 <= r < R``.
        R: Detection radius [m].
        eta: Gain ``eta`` [J m^2], ``> 0``.

    Returns:
        ``dU/dphi`` [N] (= [J/m]), ``<= 0``.
    """
    if phi <= r:
        return -np.inf
    if phi >= R:
        return 0.0
    rho = phi - r
    return -eta * (1.0 / rho - 1.0 / (R - r)) / (rho * rho)


@njit(cache=True)
def robust_term(qd: np.ndarray, rho: float, eps: float) -> np.ndarray:
    """Return the robust term ``u_d`` of the law (paper eq. 11).

    .. math::

        u_d = −ρ q̇/|q̇|   (0 at q̇ = 0);    with a boundary layer:  u_d = −ρ q̇/max(|q̇|, ε)

    Inside the layer ``qd^T (u_d + d) <= rho |qd| (1 - |qd|/eps)`` may be positive (at most
    ``rho eps/4``), so the guarantee becomes ultimate boundedness of ``|qd|`` instead of
    ``Vdot <= 0``.

    Args:
        qd: Joint velocities of one arm, shape ``(m,)`` [rad/s].
        rho: Bound ``rho`` of the disturbance [N m], ``>= 0`` (0: no robust term).
        eps: Boundary layer [rad/s], ``>= 0`` (0: the paper's switch).

    Returns:
        The torque ``u_d``, shape ``(m,)`` [N m].
    """
    n = np.sqrt(np.sum(qd * qd))
    out = np.empty_like(qd)
    for j in range(qd.shape[0]):
        out[j] = robust_term_component(qd[j], n, rho, eps)
    return out


@njit(cache=True)
def robust_term_component(qd_j: float, n: float, rho: float, eps: float) -> float:
    """Return component ``j`` of :func:`robust_term` from ``qd_j`` and ``n = |qd|``.

    Args:
        qd_j: Component ``j`` of the joint velocities [rad/s].
        n: Norm of the whole joint velocity ``|qd|`` [rad/s].
        rho: Bound ``rho`` of the disturbance [N m], ``>= 0``.
        eps: Boundary layer [rad/s], ``>= 0``.

    Returns:
        The torque component ``u_d[j]`` [N m].
    """
    if rho == 0.0 or n == 0.0:
        return 0.0
    return -rho * qd_j / max(n, eps)


@njit(inline="always")
def dot(a: np.ndarray, b: np.ndarray, blas: bool) -> float:
    """Return ``a^T b``: numpy's dot (BLAS) when ``blas``, else a plain sequential sum.

    The two differ in the last bits (BLAS reorders and fuses the products).  The
    reference controller has always used BLAS, the fused campaign core the plain sum
    (no call, no array view); :func:`~coavoid.control.cooperative.law.law_into` keeps
    each one's order through this flag, so both give the numbers they always gave.

    Args:
        a: First vector, shape ``(m,)``.
        b: Second vector, shape ``(m,)``.
        blas: ``True`` for numpy's dot, ``False`` for the sequential sum.

    Returns:
        The scalar product.
    """
    if blas:
        return np.dot(a, b)
    acc = 0.0
    for j in range(a.shape[0]):
        acc += a[j] * b[j]
    return acc


@njit(cache=True)
def orthogonal_direction(raw: np.ndarray, u_a: np.ndarray, qd: np.ndarray) -> np.ndarray:
    """Project ``raw`` onto the complement of ``span{u_a, qd}`` (the perturbation's direction).

    This generalises the paper's ``Phi(pi/2) u_a`` to any ``m`` (see
    ``docs/math.md``, The law).  Gram-Schmidt against ``u_a`` and ``qd``.  If that leaves
    (almost) nothing, which for ``m = 2`` happens unless ``u_a`` and ``qd`` are aligned
    (the paper's activation condition), only ``qd`` is projected out: ``qd^T u_eps = 0``,
    the one property the proof uses, always holds.  The result keeps the magnitude of the
    projection (no renormalisation), so it fades as ``qd`` turns towards ``raw``.
    (:func:`orthogonal_direction_into` with BLAS dot products, into a new array.)

    Args:
        raw: Direction to project, shape ``(m,)`` (a torque direction [N m]).
        u_a: Avoidance torque of the arm, shape ``(m,)`` [N m].
        qd: Joint velocities of the arm, shape ``(m,)`` [rad/s].

    Returns:
        The projected direction, shape ``(m,)``, in the units of ``raw``; zeros when
            ``raw`` is (almost) zero.
    """
    m = raw.shape[0]
    out = np.empty(m)
    work = np.empty((4, m))
    orthogonal_direction_into(raw, u_a, qd, out, work[0], work[1], work[2], work[3], True)
    return out


@njit(cache=True)
def orthogonal_direction_into(raw: np.ndarray, u_a: np.ndarray, qd: np.ndarray,
                              out: np.ndarray, basis_q: np.ndarray, only_q: np.ndarray,
                              b2: np.ndarray, b1: np.ndarray, blas: bool = False) -> None:
    """Compute :func:`orthogonal_direction` into ``out`` without allocation.

    Its projections' dot products are :func:`dot` with ``blas`` (BLAS, or a plain sum:
    the last bits differ).

    Args:
        raw: Direction to project, shape ``(m,)``.
        u_a: Avoidance torque of the arm, shape ``(m,)`` [N m].
        qd: Joint velocities of the arm, shape ``(m,)`` [rad/s].
        out: Output, shape ``(m,)``; overwritten with the projected direction.
        basis_q: Scratch of length ``m``.
        only_q: Scratch of length ``m``.
        b2: Scratch of length ``m``.
        b1: Scratch of length ``m``.
        blas: ``True`` for numpy's dot in the projections, ``False`` for a plain sum.
    """
    tiny = 1e-12
    m = raw.shape[0]
    nraw = np.sqrt(dot(raw, raw, False))
    if nraw < tiny:
        for j in range(m):
            out[j] = 0.0
        return
    for j in range(m):
        out[j] = raw[j]
        basis_q[j] = qd[j]
        only_q[j] = raw[j]
    # qd-only projection (always applied)
    nq = np.sqrt(dot(basis_q, basis_q, False))
    if nq > tiny:
        for j in range(m):
            basis_q[j] /= nq
        c = dot(only_q, basis_q, blas)
        for j in range(m):
            only_q[j] -= c * basis_q[j]
    na = np.sqrt(dot(u_a, u_a, False))
    if na > tiny:
        for j in range(m):
            b1[j] = u_a[j] / na
        c = dot(out, b1, blas)
        for j in range(m):
            out[j] -= c * b1[j]
        if nq > tiny:
            c = dot(basis_q, b1, blas)
            for j in range(m):
                b2[j] = basis_q[j] - c * b1[j]
            nb2 = np.sqrt(dot(b2, b2, False))
            if nb2 > 1e-9:
                for j in range(m):
                    b2[j] /= nb2
                c = dot(out, b2, blas)
                for j in range(m):
                    out[j] -= c * b2[j]
            # else qd is parallel to u_a and already removed
    else:
        for j in range(m):
            out[j] = only_q[j]
    if np.sqrt(dot(out, out, False)) < 1e-6 * nraw:
        for j in range(m):
            out[j] = only_q[j]
    # exact orthogonality to qd after round-off
    if nq > tiny:
        c = dot(out, basis_q, blas)
        for j in range(m):
            out[j] -= c * basis_q[j]


@njit(cache=True)
def planar_rotation_direction(u_a: np.ndarray) -> np.ndarray:
    """Return the paper's direction ``Phi(pi/2) u_a / |u_a|`` for ``m = 2``.

    .. math::

        Φ(π/2) u_a/|u_a| = (−u_a,2, u_a,1)/|u_a|

    a 90 degree rotation in joint space.

    Args:
        u_a: Avoidance torque of the arm, shape ``(m,)`` [N m].

    Returns:
        The unit direction, shape ``(m,)``; zeros when ``u_a = 0`` or ``m != 2``.
    """
    n = np.sqrt(np.sum(u_a * u_a))
    out = np.zeros_like(u_a)
    if n == 0.0 or u_a.shape[0] != 2:
        return out
    out[0] = -u_a[1] / n
    out[1] = u_a[0] / n
    return out
