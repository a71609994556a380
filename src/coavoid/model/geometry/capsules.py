"""Capsule-pair distance: link-level collision geometry.

The pairs and their distance are described in ``docs/math.md`` (Pairs, distance and its
rate).

A capsule is a segment ``[a0, a1]`` swept by a ball of radius ``r``.  For capsules
``A = ([a0, a1], ra)`` (arm i) and ``B = ([b0, b1], rb)`` (arm j):

.. math::

    phi = |c_q - c_p| - ra - rb          (negative when the capsules overlap)
    n   = (c_q - c_p) / |c_q - c_p|      (unit vector from A towards B)
    w_a = c_p + ra n,   w_b = c_q - rb n (witness points on the capsule surfaces)

where ``c_p = (1-s) a0 + s a1`` and ``c_q = (1-t) b0 + t b1`` are the closest points of
the two axis segments.  With the end-point Jacobians ``Ja0, Ja1, Jb0, Jb1`` (each (3, N),
over the stacked joint vector) the envelope theorem gives, at the optimal ``(s, t)``,

.. math::

    g_a = -n^T ((1-s) Ja0 + s Ja1),   g_b = n^T ((1-t) Jb0 + t Jb1)

(the variation of ``s, t`` does not contribute since they minimise the distance; the
radial offsets do not contribute since ``n^T dn = 0``).  Tangent rows follow
``points.py``: ``t_a = J(c_p)^T right(n)``, ``t_b = -J(c_q)^T right(n)``.

Differentiability.  ``phi`` is differentiable wherever the closest pair is unique and
the axes do not intersect.  At *exactly* parallel axes with an overlapping projection the
closest pair is a whole family; ``phi`` then is differentiable only for motions that
move every optimal pair alike (e.g. translations).  A relative rotation in the common
plane gives a kink ``phi ~ h - (L/2)|alpha|``; the returned rows are then one valid
one-sided gradient (that of the chosen witness pair), exactly as for a point pair at
``phi = 0``.  Near-parallel (not exactly parallel) configurations are smooth.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from coavoid.model.geometry.points import right_of

__all__ = [
    "capsule_distance",
    "capsule_pair_gradients",
    "fit_capsule",
    "segment_params",
    "segment_segment",
]


@njit(cache=True, inline="always")
def _clamp01(x: float) -> float:
    if not x > 0.0:  # also maps NaN to 0
        return 0.0
    if x > 1.0:
        return 1.0
    return x


@njit(cache=True)
def _project01(p: np.ndarray, q0: np.ndarray, q1: np.ndarray) -> float:
    """Parameter in [0, 1] of the point of segment [q0, q1] closest to p."""
    num = 0.0
    den = 0.0
    for k in range(3):
        d = q1[k] - q0[k]
        num += (p[k] - q0[k]) * d
        den += d * d
    if not den > 0.0:
        return 0.0
    return _clamp01(num / den)


@njit(cache=True)
def _gap2(p0: np.ndarray, p1: np.ndarray, s: float,
          q0: np.ndarray, q1: np.ndarray, t: float) -> float:
    acc = 0.0
    for k in range(3):
        e = ((1.0 - t) * q0[k] + t * q1[k]) - ((1.0 - s) * p0[k] + s * p1[k])
        acc += e * e
    return acc


@njit(cache=True)
def segment_segment(
    p0: np.ndarray, p1: np.ndarray, q0: np.ndarray, q1: np.ndarray
) -> tuple[float, float, float, np.ndarray, np.ndarray]:
    """Return the closest points of segments ``[p0, p1]`` and ``[q0, q1]`` in 3-D.

    Method.  ``f(s, t) = |c_q(t) - c_p(s)|^2`` is a convex quadratic on the unit square,
    so its minimum is either the unconstrained minimiser (if that lies in the square) or
    lies on one of the four edges.  Every candidate is evaluated and the smallest
    distance wins (first one on ties, in the order below):

    1. the interior stationary point of the two *lines*, computed from triple products
       with ``m = d1 x d2``: ``s = ((q0-p0) x d2).m / |m|^2``,
       ``t = ((q0-p0) x d1).m / |m|^2``; it is used only when ``|m| > 0`` and it falls
       inside the square (the triple-product form avoids the ``a e - b^2`` cancellation
       of the normal equations, so for nearly parallel segments the *distance* error
       stays at the rounding level even though ``s, t`` themselves are ill-conditioned);
    2. the four edges ``s = 0``, ``s = 1``, ``t = 0``, ``t = 1``: each is a point-segment
       problem solved exactly by a clamped projection.

    Because the edges always contain a minimiser when the interior point is absent or
    outside, the result is exact (to rounding) in every degenerate case: parallel and
    collinear segments (any optimal pair is valid; the first edge candidate reached is
    returned, e.g. ``s = 0`` for collinear overlap), touching or crossing segments
    (distance 0), zero-length segments (point-segment and point-point; the
    parameter of a zero-length segment is 0).

    Args:
        p0: First end of segment P [m], shape ``(3,)``.
        p1: Second end of segment P [m], shape ``(3,)``.
        q0: First end of segment Q [m], shape ``(3,)``.
        q1: Second end of segment Q [m], shape ``(3,)``.

    Returns:
        ``(dist, s, t, c_p, c_q)`` with ``c_p = (1-s) p0 + s p1``,
            ``c_q = (1-t) q0 + t q1`` (each ``(3,)`` [m]), ``s, t`` in [0, 1] and
            ``dist = |c_q - c_p|`` [m].
    """
    bs, bt = segment_params(p0[0], p0[1], p0[2], p1[0], p1[1], p1[2], q0[0], q0[1], q0[2],
                            q1[0], q1[1], q1[2])
    c_p = (1.0 - bs) * p0 + bs * p1
    c_q = (1.0 - bt) * q0 + bt * q1
    e = c_q - c_p
    dist = np.sqrt(np.sum(e * e))
    return dist, bs, bt, c_p, c_q


@njit(cache=True, inline="always")
def _project01_s(p0, p1, p2, a0, a1, a2, b0, b1, b2):  # pragma: no cover - compiled
    """:func:`_project01` of the point ``p`` on the segment ``[a, b]``, on scalars."""
    d0, d1, d2 = b0 - a0, b1 - a1, b2 - a2
    num = 0.0
    den = 0.0
    num += (p0 - a0) * d0
    den += d0 * d0
    num += (p1 - a1) * d1
    den += d1 * d1
    num += (p2 - a2) * d2
    den += d2 * d2
    if not den > 0.0:
        return 0.0
    return _clamp01(num / den)


@njit(cache=True, inline="always")
def _gap2_s(a0, a1, a2, b0, b1, b2, s, c0, c1, c2, e0, e1, e2, t):  # pragma: no cover
    """:func:`_gap2` of ``[a, b]`` at ``s`` and ``[c, e]`` at ``t``, on scalars."""
    acc = 0.0
    g = ((1.0 - t) * c0 + t * e0) - ((1.0 - s) * a0 + s * b0)
    acc += g * g
    g = ((1.0 - t) * c1 + t * e1) - ((1.0 - s) * a1 + s * b1)
    acc += g * g
    g = ((1.0 - t) * c2 + t * e2) - ((1.0 - s) * a2 + s * b2)
    acc += g * g
    return acc


@njit(cache=True, inline="always")
def segment_params(p00: float, p01: float, p02: float, p10: float, p11: float, p12: float,
                   q00: float, q01: float, q02: float, q10: float, q11: float, q12: float
                   ) -> tuple[float, float]:  # pragma: no cover - compiled
    """Return the parameters ``(s, t)`` of :func:`segment_segment`'s closest points.

    On the twelve coordinates of ``p0, p1, q0, q1`` (no arrays: the compiled State
    calls it per pair without allocation); the method is :func:`segment_segment`'s.

    Args:
        p00: ``p0[0]`` [m] (then ``p0[1]``, ``p0[2]``, ``p1``, ``q0``, ``q1`` likewise).
        p01: ``p0[1]``.
        p02: ``p0[2]``.
        p10: ``p1[0]``.
        p11: ``p1[1]``.
        p12: ``p1[2]``.
        q00: ``q0[0]``.
        q01: ``q0[1]``.
        q02: ``q0[2]``.
        q10: ``q1[0]``.
        q11: ``q1[1]``.
        q12: ``q1[2]``.

    Returns:
        ``(s, t)``, each in [0, 1].
    """
    d10, d11, d12 = p10 - p00, p11 - p01, p12 - p02
    d20, d21, d22 = q10 - q00, q11 - q01, q12 - q02
    w0, w1, w2 = q00 - p00, q01 - p01, q02 - p02
    best = np.inf
    bs = 0.0
    bt = 0.0
    # 1. interior stationary point
    m0 = d11 * d22 - d12 * d21
    m1 = d12 * d20 - d10 * d22
    m2 = d10 * d21 - d11 * d20
    mm = m0 * m0 + m1 * m1 + m2 * m2
    if mm > 0.0:
        # (w x d2) . m
        u0 = w1 * d22 - w2 * d21
        u1 = w2 * d20 - w0 * d22
        u2 = w0 * d21 - w1 * d20
        v0 = w1 * d12 - w2 * d11
        v1 = w2 * d10 - w0 * d12
        v2 = w0 * d11 - w1 * d10
        s = (u0 * m0 + u1 * m1 + u2 * m2) / mm
        t = (v0 * m0 + v1 * m1 + v2 * m2) / mm
        if 0.0 <= s <= 1.0 and 0.0 <= t <= 1.0:
            best = _gap2_s(p00, p01, p02, p10, p11, p12, s, q00, q01, q02, q10, q11, q12, t)
            bs = s
            bt = t
    # 2. the four edges of the parameter square
    t = _project01_s(p00, p01, p02, q00, q01, q02, q10, q11, q12)
    g = _gap2_s(p00, p01, p02, p10, p11, p12, 0.0, q00, q01, q02, q10, q11, q12, t)
    if g < best:
        best, bs, bt = g, 0.0, t
    t = _project01_s(p10, p11, p12, q00, q01, q02, q10, q11, q12)
    g = _gap2_s(p00, p01, p02, p10, p11, p12, 1.0, q00, q01, q02, q10, q11, q12, t)
    if g < best:
        best, bs, bt = g, 1.0, t
    s = _project01_s(q00, q01, q02, p00, p01, p02, p10, p11, p12)
    g = _gap2_s(p00, p01, p02, p10, p11, p12, s, q00, q01, q02, q10, q11, q12, 0.0)
    if g < best:
        best, bs, bt = g, s, 0.0
    s = _project01_s(q10, q11, q12, p00, p01, p02, p10, p11, p12)
    g = _gap2_s(p00, p01, p02, p10, p11, p12, s, q00, q01, q02, q10, q11, q12, 1.0)
    if g < best:
        best, bs, bt = g, s, 1.0
    return bs, bt


@njit(cache=True)
def _any_perpendicular(u: np.ndarray) -> np.ndarray:
    """A unit vector perpendicular to the non-zero vector u (deterministic)."""
    # cross with the coordinate axis least aligned with u
    ax = np.zeros(3)
    k = 0
    if abs(u[1]) < abs(u[k]):
        k = 1
    if abs(u[2]) < abs(u[k]):
        k = 2
    ax[k] = 1.0
    out = np.empty(3)
    out[0] = u[1] * ax[2] - u[2] * ax[1]
    out[1] = u[2] * ax[0] - u[0] * ax[2]
    out[2] = u[0] * ax[1] - u[1] * ax[0]
    return out / np.sqrt(np.sum(out * out))


@njit(cache=True)
def _separation_normal(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray,
                       c_p: np.ndarray, c_q: np.ndarray, dist: float) -> np.ndarray:
    """Unit normal from A to B; deterministic fallback when the axes intersect.

    ``dist > 1e-12``: ``(c_q - c_p)/dist``.  Otherwise (intersecting axes):
    (i) non-parallel axes: ``d1 x d2`` normalised, signed so that it has a non-negative
    component along ``mid_b - mid_a`` (the axis midpoints); (ii) parallel axes or a
    zero-length one: the component of ``mid_b - mid_a`` perpendicular to the axis, if
    non-zero, else a fixed perpendicular of the axis; (iii) both segments points:
    ``(mid_b - mid_a)`` normalised if non-zero, else ``(1, 0, 0)``.
    """
    if dist > 1e-12:
        return (c_q - c_p) / dist
    d1 = a1 - a0
    d2 = b1 - b0
    e = 0.5 * (b0 + b1) - 0.5 * (a0 + a1)
    m = np.empty(3)
    m[0] = d1[1] * d2[2] - d1[2] * d2[1]
    m[1] = d1[2] * d2[0] - d1[0] * d2[2]
    m[2] = d1[0] * d2[1] - d1[1] * d2[0]
    mn = np.sqrt(np.sum(m * m))
    l1 = np.sqrt(np.sum(d1 * d1))
    l2 = np.sqrt(np.sum(d2 * d2))
    if mn > 1e-12 * l1 * l2 and mn > 0.0:
        n = m / mn
        if np.sum(n * e) < 0.0:
            n = -n
        return n
    if l1 > 0.0 or l2 > 0.0:
        u = d1 / l1 if l1 >= l2 else d2 / l2
        perp = e - np.sum(e * u) * u
        pn = np.sqrt(np.sum(perp * perp))
        if pn > 1e-12:
            return perp / pn
        return _any_perpendicular(u)
    en = np.sqrt(np.sum(e * e))
    if en > 1e-12:
        return e / en
    n = np.zeros(3)
    n[0] = 1.0
    return n


@njit(cache=True)
def capsule_distance(
    a0: np.ndarray, a1: np.ndarray, ra: float, b0: np.ndarray, b1: np.ndarray, rb: float
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray]:
    """Return the distance, witness points and normal of two capsules.

    The capsules are ``([a0, a1], ra)`` and ``([b0, b1], rb)``;
    ``phi = segment distance - ra - rb`` (negative when they overlap), ``n`` the unit
    vector from A to B, ``w_a = c_p + ra n`` and ``w_b = c_q - rb n`` on the capsule
    surfaces (so ``w_b - w_a = phi n`` also under overlap).  When the axis segments
    intersect (distance <= 1e-12) ``n`` is the fallback of ``_separation_normal``:
    the normalised ``(a1-a0) x (b1-b0)`` pointing towards B's axis midpoint, or for
    parallel/point axes the direction between the axis midpoints perpendicular to the
    axis (a fixed perpendicular if that vanishes, ``(1, 0, 0)`` for coincident points).

    Args:
        a0: First axis end of capsule A [m], shape ``(3,)``.
        a1: Second axis end of capsule A [m], shape ``(3,)``.
        ra: Radius of A [m].
        b0: First axis end of capsule B [m], shape ``(3,)``.
        b1: Second axis end of capsule B [m], shape ``(3,)``.
        rb: Radius of B [m].

    Returns:
        ``(phi, w_a, w_b, n)``: the signed distance [m], the witness points on the
            surfaces of A and B (each ``(3,)`` [m]) and the unit normal from A to B ``(3,)``.
    """
    dist, s, t, c_p, c_q = segment_segment(a0, a1, b0, b1)
    n = _separation_normal(a0, a1, b0, b1, c_p, c_q, dist)
    phi = dist - ra - rb
    return phi, c_p + ra * n, c_q - rb * n, n


@njit(cache=True)
def capsule_pair_gradients(
    a0: np.ndarray, a1: np.ndarray, ra: float, b0: np.ndarray, b1: np.ndarray, rb: float,
    Ja0: np.ndarray, Ja1: np.ndarray, Jb0: np.ndarray, Jb1: np.ndarray,
) -> tuple[float, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Return the distance, its gradients and the tangent rows of a capsule pair.

    See the module docstring.  ``Ja0, Ja1`` (3, N) are the Jacobians of A's axis end
    points with respect to the stacked joint vector, ``Jb0, Jb1`` those of B.
    ``g_a = -n^T J(c_p)``, ``g_b = n^T J(c_q)`` with ``J(c_p) = (1-s) Ja0 + s Ja1``,
    ``J(c_q) = (1-t) Jb0 + t Jb1``; ``t_a = J(c_p)^T right(n)``,
    ``t_b = -J(c_q)^T right(n)``.  The rows have the full width N, so
    ``phidot = (g_a + g_b) qdot``:

    .. math::

        g_a = -n^T ((1-s) Ja0 + s Ja1),   g_b = n^T ((1-t) Jb0 + t Jb1)

    Args:
        a0: First axis end of capsule A [m], shape ``(3,)``.
        a1: Second axis end of capsule A [m], shape ``(3,)``.
        ra: Radius of A [m].
        b0: First axis end of capsule B [m], shape ``(3,)``.
        b1: Second axis end of capsule B [m], shape ``(3,)``.
        rb: Radius of B [m].
        Ja0: Jacobian of ``a0`` over the stacked joint vector [m/rad], shape ``(3, N)``.
        Ja1: Jacobian of ``a1`` [m/rad], shape ``(3, N)``.
        Jb0: Jacobian of ``b0`` [m/rad], shape ``(3, N)``.
        Jb1: Jacobian of ``b1`` [m/rad], shape ``(3, N)``.

    Returns:
        ``(phi, g_a, g_b, t_a, t_b)``: the signed distance [m] and four rows of shape
            ``(N,)`` [m/rad]: the gradient contributions of A and B and their tangent rows.
    """
    dist, s, t, c_p, c_q = segment_segment(a0, a1, b0, b1)
    n = _separation_normal(a0, a1, b0, b1, c_p, c_q, dist)
    phi = dist - ra - rb
    rt = right_of(n)
    N = Ja0.shape[1]
    g_a = np.empty(N)
    g_b = np.empty(N)
    t_a = np.empty(N)
    t_b = np.empty(N)
    sa = 1.0 - s
    tb = 1.0 - t
    for c in range(N):
        ga = 0.0
        gb = 0.0
        ta = 0.0
        tt = 0.0
        for k in range(3):
            jp = sa * Ja0[k, c] + s * Ja1[k, c]
            jq = tb * Jb0[k, c] + t * Jb1[k, c]
            ga -= n[k] * jp
            gb += n[k] * jq
            ta += rt[k] * jp
            tt -= rt[k] * jq
        g_a[c] = ga
        g_b[c] = gb
        t_a[c] = ta
        t_b[c] = tt
    return phi, g_a, g_b, t_a, t_b


# ---------------------------------------------------------------------------------------
# enclosing capsule of a vertex set


@njit(cache=True)
def _min_enclosing_circle_centre(P: np.ndarray) -> np.ndarray:
    """Centre of (approximately) the smallest circle enclosing the 2-D points P (m, 2).

    Welzl's incremental algorithm (points in the given order, which the caller shuffles);
    the caller recomputes the radius as the largest distance from this centre, so the
    enclosure never depends on the accuracy of this routine.
    """
    m = P.shape[0]
    cx = P[0, 0]
    cy = P[0, 1]
    r2 = 0.0
    for i in range(1, m):
        if (P[i, 0] - cx) ** 2 + (P[i, 1] - cy) ** 2 <= r2 * (1.0 + 1e-12):
            continue
        cx = P[i, 0]
        cy = P[i, 1]
        r2 = 0.0
        for j in range(i):
            if (P[j, 0] - cx) ** 2 + (P[j, 1] - cy) ** 2 <= r2 * (1.0 + 1e-12):
                continue
            cx = 0.5 * (P[i, 0] + P[j, 0])
            cy = 0.5 * (P[i, 1] + P[j, 1])
            r2 = (P[i, 0] - cx) ** 2 + (P[i, 1] - cy) ** 2
            for k in range(j):
                if (P[k, 0] - cx) ** 2 + (P[k, 1] - cy) ** 2 <= r2 * (1.0 + 1e-12):
                    continue
                # circumcircle of i, j, k
                ax = P[j, 0] - P[i, 0]
                ay = P[j, 1] - P[i, 1]
                bx = P[k, 0] - P[i, 0]
                by = P[k, 1] - P[i, 1]
                den = 2.0 * (ax * by - ay * bx)
                if abs(den) <= 1e-14 * (ax * ax + ay * ay + bx * bx + by * by):
                    # (nearly) collinear: circle on the farthest pair's diameter
                    dij = ax * ax + ay * ay
                    dik = bx * bx + by * by
                    djk = (P[k, 0] - P[j, 0]) ** 2 + (P[k, 1] - P[j, 1]) ** 2
                    if dij >= dik and dij >= djk:
                        cx, cy = 0.5 * (P[i, 0] + P[j, 0]), 0.5 * (P[i, 1] + P[j, 1])
                    elif dik >= djk:
                        cx, cy = 0.5 * (P[i, 0] + P[k, 0]), 0.5 * (P[i, 1] + P[k, 1])
                    else:
                        cx, cy = 0.5 * (P[j, 0] + P[k, 0]), 0.5 * (P[j, 1] + P[k, 1])
                else:
                    a2 = ax * ax + ay * ay
                    b2 = bx * bx + by * by
                    ux = (by * a2 - ay * b2) / den
                    uy = (ax * b2 - bx * a2) / den
                    cx = P[i, 0] + ux
                    cy = P[i, 1] + uy
                r2 = max((P[i, 0] - cx) ** 2 + (P[i, 1] - cy) ** 2,
                         (P[j, 0] - cx) ** 2 + (P[j, 1] - cy) ** 2,
                         (P[k, 0] - cx) ** 2 + (P[k, 1] - cy) ** 2)
    out = np.empty(2)
    out[0] = cx
    out[1] = cy
    return out


def _capsule_about_axis(V: np.ndarray, centre: np.ndarray, u: np.ndarray,
                        margin: float) -> tuple[np.ndarray, np.ndarray, float]:
    """Tightest enclosing capsule whose axis is parallel to the unit vector u."""
    # orthonormal basis (e1, e2) of the plane perpendicular to u
    e1 = _any_perpendicular(u)
    e2 = np.cross(u, e1)
    X = V - centre
    P = np.column_stack((X @ e1, X @ e2))
    order = np.random.default_rng(12345).permutation(P.shape[0])
    c2 = _min_enclosing_circle_centre(np.ascontiguousarray(P[order]))
    line = centre + c2[0] * e1 + c2[1] * e2  # a point on the axis line
    X = V - line
    tk = X @ u
    radial = X - np.outer(tk, u)
    rho = np.sqrt(np.sum(radial * radial, axis=1))
    radius = float(rho.max()) + margin
    # vertex k is inside iff rho_k <= radius and its axial coordinate is within
    # h_k = sqrt(radius^2 - rho_k^2) of the segment [t_lo, t_hi]
    h = np.sqrt(np.maximum(radius * radius - rho * rho, 0.0))
    t_hi = float(np.max(tk - h))  # smallest admissible upper end
    t_lo = float(np.min(tk + h))  # largest admissible lower end
    if t_lo > t_hi:
        # the caps alone suffice: a sphere; any centre in [t_hi, t_lo] is admissible
        t_lo = t_hi = 0.5 * (t_lo + t_hi)
    return line + t_lo * u, line + t_hi * u, radius


def fit_capsule(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
    """Return an enclosing capsule ``(a, b, radius)`` of the vertices.

    Method.  The axis direction is taken from the principal axes (PCA) of the vertices.
    For a given direction ``u`` the axis line passes through the centre of the smallest
    circle enclosing the vertices projected on the plane perpendicular to ``u`` (Welzl),
    ``radius = max_k rho_k`` is the largest radial distance from that line (plus a
    relative margin of 1e-9 of the cloud's size, against rounding), and, with axial
    coordinates ``t_k``, vertex k lies inside the capsule iff its axial distance to the
    segment ``[t_lo, t_hi]`` is at most ``h_k = sqrt(radius^2 - rho_k^2)``; the shortest
    such segment is ``t_hi = max_k (t_k - h_k)``, ``t_lo = min_k (t_k + h_k)``.  If
    ``t_lo > t_hi`` the hemispherical caps alone contain everything and the capsule is
    the sphere centred at ``(t_lo + t_hi)/2`` (``a == b``).  This is done for each of
    the three principal axes and the capsule of least volume is returned (``a`` at the
    lower axial end; the axis sign makes its largest component positive).  Finally the
    direction of the best one is refined by a Nelder-Mead search over small tilts
    (least volume; PCA alone is off by O(1/sqrt(K)) on thin clouds, which inflates the
    radius by ``half-length x tilt``).  Every candidate is an exact enclosure.

    Args:
        vertices: The points to enclose, shape ``(K, 3)``, ``K >= 1`` [m].

    Returns:
        ``(a, b, radius)``: the axis end points (each ``(3,)`` [m], ``a == b`` for a
            sphere) and the radius [m].

    Raises:
        ValueError: ``vertices`` is not ``(K, 3)`` with ``K >= 1``, or not finite.
    """
    V = np.asarray(vertices, dtype=np.float64)
    if V.ndim != 2 or V.shape[1] != 3 or V.shape[0] == 0:
        raise ValueError(f"vertices must have shape (K, 3) with K >= 1, got {V.shape}")
    if not np.all(np.isfinite(V)):
        raise ValueError("vertices must be finite")
    centre = V.mean(axis=0)
    X = V - centre
    scale = float(np.sqrt(np.max(np.sum(X * X, axis=1)))) if V.shape[0] > 1 else 0.0
    scale = max(scale, float(np.max(np.abs(V))) * 1e-6)
    margin = 1e-9 * scale
    cov = X.T @ X
    _, vecs = np.linalg.eigh(cov)
    best: tuple[np.ndarray, np.ndarray, float] | None = None
    best_vol = np.inf
    for k in (2, 1, 0):  # largest principal axis first (wins ties)
        u = vecs[:, k] / np.linalg.norm(vecs[:, k])
        if u[np.argmax(np.abs(u))] < 0.0:
            u = -u
        a, b, r = _capsule_about_axis(V, centre, u, margin)
        vol = np.pi * r * r * (float(np.linalg.norm(b - a)) + 4.0 * r / 3.0)
        if vol < best_vol * (1.0 - 1e-12):
            best, best_vol = (a, b, r), vol
    assert best is not None
    if V.shape[0] < 3 or scale == 0.0:
        return best
    # refine the direction: least volume over tilts of the best principal axis
    a, b, r = best
    u0 = b - a
    if np.linalg.norm(u0) == 0.0:
        return best  # a ball: the direction does not matter
    u0 = u0 / np.linalg.norm(u0)
    e1 = _any_perpendicular(u0)
    e2 = np.cross(u0, e1)

    def fit(x: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        u = u0 + x[0] * e1 + x[1] * e2
        return _capsule_about_axis(V, centre, u / np.linalg.norm(u), margin)

    def volume(x: np.ndarray) -> float:
        a, b, r = fit(x)
        return float(np.pi * r * r * (np.linalg.norm(b - a) + 4.0 * r / 3.0))

    from scipy.optimize import minimize  # here, not at import: scipy.optimize loads slowly

    opt = minimize(volume, np.zeros(2), method="Nelder-Mead",
                   options={"initial_simplex": np.array([[0.0, 0.0], [0.02, 0.0],
                                                         [0.0, 0.02]]),
                            "xatol": 1e-7, "fatol": 1e-12 * best_vol, "maxiter": 400})
    if opt.fun < best_vol:
        return fit(opt.x)
    return best
