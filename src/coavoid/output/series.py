"""Thinning long logged series for figures, keeping every extreme.

A 20 s run at 1 ms logs 20,001 samples per series; a figure is about 700 pixels wide.
Drawing every sample costs seconds per figure, most of it in matplotlib's legend
placement (``loc="best"`` tests every vertex against every candidate box) and in
clipping, and changes nothing a reader can see.  :func:`thin_indices` keeps, in each of
``max_points / 4`` consecutive buckets of samples, the first, the last and the samples
where each series is smallest and largest, so the drawn line passes through every local
extreme of the full series (its min/max envelope at the figure's resolution) and the
minima a reader looks for (the closest approach, the peak torque) are drawn exactly.
"""

from __future__ import annotations

import numpy as np

__all__ = ["MAX_POINTS", "thin", "thin_indices"]

MAX_POINTS = 4000
"""Samples kept per series at most (about 4 per pixel column of a default figure)."""


def thin_indices(*series: np.ndarray, max_points: int = MAX_POINTS) -> np.ndarray:
    """Return the sample indices to draw: all of them, or each bucket's extremes.

    Args:
        *series: Arrays of the same length ``T`` along their first axis (1-D, or 2-D
            with one column per series); NaN entries are ignored in a bucket.
        max_points: The most indices returned, at least 8.

    Returns:
        Sorted unique indices into ``0..T-1`` (all ``T`` when ``T <= max_points``).

    Raises:
        ValueError: If no series is given, their lengths differ or ``max_points < 8``.
    """
    if not series:
        raise ValueError("thin_indices: give at least one series")
    if max_points < 8:
        raise ValueError(f"thin_indices: max_points must be >= 8, got {max_points}")
    n = int(np.shape(series[0])[0])
    if any(int(np.shape(s)[0]) != n for s in series):
        raise ValueError("thin_indices: the series differ in length")
    if n <= max_points:
        return np.arange(n)
    cols = np.column_stack([np.asarray(s, dtype=float).reshape(n, -1) for s in series])
    n_buckets = max(1, max_points // (2 + 2 * cols.shape[1])) if cols.shape[1] > 1 \
        else max_points // 4
    edges = np.linspace(0, n, n_buckets + 1).astype(np.int64)
    keep = [edges[:-1], edges[1:] - 1]
    width = int(np.max(np.diff(edges)))
    # pad every bucket to the same width so that one argmin/argmax covers all of them
    idx = edges[:-1, None] + np.arange(width)[None, :]
    valid = idx < edges[1:, None]
    idx = np.minimum(idx, n - 1)
    for c in range(cols.shape[1]):
        v = cols[idx, c]
        lo = np.where(valid & ~np.isnan(v), v, np.inf)
        hi = np.where(valid & ~np.isnan(v), v, -np.inf)
        rows = np.arange(n_buckets)
        keep.append(idx[rows, np.argmin(lo, axis=1)])
        keep.append(idx[rows, np.argmax(hi, axis=1)])
    return np.unique(np.concatenate(keep))


def thin(t: np.ndarray, y: np.ndarray, max_points: int = MAX_POINTS
         ) -> tuple[np.ndarray, np.ndarray]:
    """Return ``(t, y)`` at :func:`thin_indices` of ``y``.

    Args:
        t: Sample times ``(T,)`` [s].
        y: One series ``(T,)``.
        max_points: The most samples kept.

    Returns:
        The kept times and values.
    """
    k = thin_indices(y, max_points=max_points)
    return np.asarray(t)[k], np.asarray(y)[k]
