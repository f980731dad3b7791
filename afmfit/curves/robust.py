"""Robust statistics of a curve's arrays: the median (np.median's value, without its
wrappers) and the noise width from point-to-point differences."""

from __future__ import annotations

import math

import numpy as np


def median(a: np.ndarray, overwrite: bool = False) -> float:
    """``float(np.median(a))`` of a non-empty 1-D float array, bit for bit, at a third of its
    cost on a curve (np.median's wrappers, not its partition, are most of it).

    The same order statistics of a partition (NaN when `a` holds one, as np.median gives);
    then np.mean's ``(0 + x + y) / 2`` (or ``0 + x``: a -0.0 median is +0.0, as there).
    `overwrite`: partition `a` in place (a temporary). Checked against np.median in
    tests/test_fast_paths.py.
    """
    n = a.size
    h = n // 2
    kth = [h - 1, h, n - 1] if n % 2 == 0 else [h, n - 1]
    if overwrite:
        a.partition(kth)
        part = a
    else:
        part = np.partition(a, kth)
    if math.isnan(part[-1]):  # NaNs sort last: np.median's check
        return math.nan
    # np.mean's sum starts from +0.0: a -0.0 median comes out +0.0 there, and here
    return float(0.0 + part[h]) if n % 2 else float((0.0 + part[h - 1] + part[h]) / 2)


def robust_noise(force: np.ndarray) -> float:
    """Noise σ from the median absolute point-to-point difference (insensitive to slopes)."""
    if force.size < 3:
        return 0.0
    return float(1.4826 * median(np.abs(np.diff(force)), overwrite=True) / np.sqrt(2.0))
