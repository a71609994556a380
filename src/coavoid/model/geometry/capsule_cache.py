"""Capsules fitted to a robot's collision geometry, kept in coavoid's cache folder.

:func:`~coavoid.model.geometry.capsules.fit_capsule` takes about 0.2-0.5 s per body (a
Nelder-Mead search over axis tilts), several seconds for a 7-joint arm: most of the time
``coavoid validate`` of a URDF scenario took.  :func:`fit_capsules` fits them once and
keeps them in the ``capsules`` subfolder of the cache folder (:mod:`coavoid.model.cache`).

Key.  An entry is named by a hash of the content the fit reads: every body's index and
vertex array (float64 bytes, after Pinocchio has read the URDF and its meshes, applied
mesh scales, geometry placements and the locked joints), the source text of the fitting
module (the fit's parameters and method) and coavoid's version.  A changed URDF, mesh,
locked joint or fit misses the cache; the same geometry under another file name hits it.
Floats are stored exactly (JSON's shortest repr), so a hit returns the very capsules the
fit returned.  A missing, corrupt or malformed entry is ignored, refitted and rewritten.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from functools import lru_cache
from pathlib import Path

import numpy as np

from coavoid._version import __version__
from coavoid.model.cache import content_hash, read_entry, write_entry

KIND = "capsules"
"""The cache subfolder of the fitted capsules."""

FitResult = tuple[np.ndarray, np.ndarray, float]

__all__ = ["KIND", "fit_capsules", "fit_key"]


@lru_cache(maxsize=1)
def _fit_source() -> bytes:
    return Path(__file__).with_name("capsules.py").read_bytes()


def fit_key(bodies: Mapping[int, np.ndarray]) -> str:
    """Return the cache key of the capsules of ``bodies``.

    Args:
        bodies: Body index -> the body's collision vertices, ``(K, 3)`` [m].

    Returns:
        A hex digest of the vertices, the fitting code and coavoid's version.
    """
    parts: list[bytes | str] = [f"coavoid {__version__}", _fit_source()]
    for body in sorted(bodies):
        verts = np.ascontiguousarray(bodies[body], dtype="<f8")
        parts += [f"body {int(body)} {verts.shape}", verts.tobytes()]
    return content_hash(*parts)


def _decode(entry: object, bodies: Mapping[int, np.ndarray]) -> dict[int, FitResult] | None:
    """The capsules of a cache entry, ``None`` unless it is well formed for ``bodies``."""
    if not isinstance(entry, dict) or not isinstance(entry.get("capsules"), list):
        return None
    out: dict[int, FitResult] = {}
    for item in entry["capsules"]:
        try:
            body, a, b, radius = item
            a_arr = np.array([float(x) for x in a])
            b_arr = np.array([float(x) for x in b])
            r = float(radius)
        except (TypeError, ValueError):
            return None
        if (not isinstance(body, int) or a_arr.shape != (3,) or b_arr.shape != (3,)
                or not (np.all(np.isfinite(a_arr)) and np.all(np.isfinite(b_arr)))
                or not (math.isfinite(r) and r >= 0.0)):
            return None
        out[body] = (a_arr, b_arr, r)
    return out if sorted(out) == sorted(int(k) for k in bodies) else None


def fit_capsules(bodies: Mapping[int, np.ndarray], *, use_cache: bool = True
                 ) -> dict[int, FitResult]:
    """Return an enclosing capsule per body, from the cache when it holds them.

    Each capsule is that of :func:`~coavoid.model.geometry.capsules.fit_capsule` on the
    body's vertices (no margin added here).

    Args:
        bodies: Body index -> the body's collision vertices, ``(K, 3)`` [m].
        use_cache: Read and write the cache; ``False`` always fits.

    Returns:
        Body index -> ``(a, b, radius)``: axis end points ``(3,)`` [m] and radius [m].

    Raises:
        ValueError: If a body's vertices are not ``(K, 3)`` with ``K >= 1`` and finite.
    """
    key = fit_key(bodies) if use_cache else ""
    if use_cache:
        hit = _decode(read_entry(KIND, key), bodies)
        if hit is not None:
            return hit
    from coavoid.model.geometry.capsules import fit_capsule

    fitted: dict[int, FitResult] = {}
    for body in sorted(bodies):
        a, b, radius = fit_capsule(bodies[body])
        fitted[int(body)] = (np.asarray(a, dtype=float), np.asarray(b, dtype=float),
                             float(radius))
    if use_cache:
        write_entry(KIND, key, {
            "coavoid": __version__,
            "capsules": [[body, [float(x) for x in a], [float(x) for x in b], r]
                         for body, (a, b, r) in fitted.items()]})
    return fitted
