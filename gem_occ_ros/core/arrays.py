"""Small array helpers shared by the core and the hierarchy."""

from __future__ import annotations

import numpy as np

__all__ = ["column_minmax", "in_box"]


def column_minmax(p: np.ndarray, *, dtype: type = np.float64) -> tuple[np.ndarray, np.ndarray]:
    """Per-column (min, max) of an (N, 3) array, as ``dtype``.

    Three 1-D reductions: numpy's ``min(axis=0)`` of an (N, 3) array is ~15x slower (it walks the rows).
    """
    return (
        np.array([p[:, 0].min(), p[:, 1].min(), p[:, 2].min()], dtype=dtype),
        np.array([p[:, 0].max(), p[:, 1].max(), p[:, 2].max()], dtype=dtype),
    )


def in_box(p: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(N,) bool: rows of (N, 3) ``p`` inside [lo, hi] (per-axis compares: much faster than np.all(axis=1))."""
    return (
        (p[:, 0] >= lo[0]) & (p[:, 0] <= hi[0]) & (p[:, 1] >= lo[1]) & (p[:, 1] <= hi[1])
        & (p[:, 2] >= lo[2]) & (p[:, 2] <= hi[2])
    )  # fmt: skip
