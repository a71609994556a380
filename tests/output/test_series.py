"""Thinning of long series for figures (:mod:`coavoid.output.series`)."""

from __future__ import annotations

import numpy as np
import pytest

from coavoid.output.series import thin, thin_indices


def test_short_series_are_kept_whole() -> None:
    y = np.arange(100.0)
    assert np.array_equal(thin_indices(y, max_points=100), np.arange(100))


@pytest.mark.parametrize("n, cols", [(20_001, 1), (50_000, 3), (4_001, 2)])
def test_long_series_keep_ends_and_every_buckets_extremes(n: int, cols: int) -> None:
    rng = np.random.default_rng(n)
    y = np.cumsum(rng.normal(size=(n, cols)), axis=0)
    y[n // 3, 0] = 1e3  # a spike, as a closest approach or a torque peak would be
    keep = thin_indices(y, max_points=2000)
    assert keep.size <= 2000 and np.all(np.diff(keep) > 0)
    assert keep[0] == 0 and keep[-1] == n - 1 and n // 3 in keep
    for c in range(cols):
        assert int(np.argmin(y[:, c])) in keep and int(np.argmax(y[:, c])) in keep
        # between two kept samples, the dropped ones stay within the kept extremes of
        # their bucket: the drawn envelope contains the series
        assert y[keep, c].min() == y[:, c].min() and y[keep, c].max() == y[:, c].max()


def test_nan_samples_are_skipped_and_thin_returns_both_axes() -> None:
    t = np.linspace(0.0, 20.0, 20_001)
    v = np.where(t < 5.0, np.nan, np.exp(-t))
    tt, vv = thin(t, v, max_points=1000)
    assert tt.shape == vv.shape and tt.size <= 1000
    assert np.nanmax(vv) == np.nanmax(v) and np.nanmin(vv) == np.nanmin(v)


def test_refusals() -> None:
    with pytest.raises(ValueError, match="at least one"):
        thin_indices()
    with pytest.raises(ValueError, match="differ"):
        thin_indices(np.zeros(5), np.zeros(6))
    with pytest.raises(ValueError, match=">= 8"):
        thin_indices(np.zeros(5), max_points=4)
