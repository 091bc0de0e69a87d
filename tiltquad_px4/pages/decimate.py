"""Decimation of long traces for a page, keeping every peak (min/max envelope)."""

from __future__ import annotations

import math

import numpy as np

#: points per trace on a page (the full data stays in the MCAP/CSV export)
MAX_POINTS = 2000

__all__ = ["MAX_POINTS", "envelope"]


def envelope(t: np.ndarray, y: np.ndarray, n: int = MAX_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """Reduce a series to a min/max envelope of about ``n`` points.

    The samples are cut into ``n / 2`` equal buckets and each bucket keeps its minimum and
    its maximum in time order, so every extreme of the series survives (NaNs are ignored
    unless a bucket holds nothing else).

    Parameters
    ----------
    t, y : ndarray
        Sample times and values, same length.
    n : int
        Largest number of points returned.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.size <= n:
        return t, y
    k = int(math.ceil(t.size / (n // 2)))
    m = (t.size // k) * k
    yb = y[:m].reshape(-1, k)
    tb = t[:m].reshape(-1, k)
    lo = np.argmin(np.where(np.isnan(yb), np.inf, yb), axis=1)
    hi = np.argmax(np.where(np.isnan(yb), -np.inf, yb), axis=1)
    rows = np.arange(yb.shape[0])
    first, second = np.minimum(lo, hi), np.maximum(lo, hi)
    tt = np.column_stack([tb[rows, first], tb[rows, second]]).ravel()
    yy = np.column_stack([yb[rows, first], yb[rows, second]]).ravel()
    if m < t.size:                       # the tail that fills no whole bucket
        rest_t, rest_y = t[m:], y[m:]
        ok = ~np.isnan(rest_y)
        if ok.any():
            i, j = np.nanargmin(rest_y), np.nanargmax(rest_y)
            idx = sorted({int(i), int(j)})
            tt, yy = np.append(tt, rest_t[idx]), np.append(yy, rest_y[idx])
    return tt, yy
