"""Small array helpers shared by the core and the hierarchy."""

from __future__ import annotations

import numpy as np

__all__ = ["column_minmax"]


def column_minmax(p: np.ndarray, *, dtype: type = np.float64) -> tuple[np.ndarray, np.ndarray]:
    """Per-column (min, max) of an (N, 3) array, as ``dtype``.

    Three 1-D reductions: numpy's ``min(axis=0)`` of an (N, 3) array is ~15x slower (it walks the rows).
    """
    return (
        np.array([p[:, 0].min(), p[:, 1].min(), p[:, 2].min()], dtype=dtype),
        np.array([p[:, 0].max(), p[:, 1].max(), p[:, 2].max()], dtype=dtype),
    )
