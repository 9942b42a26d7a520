"""Sensor depth cleaning: invalid values, range limits, depth edges and flying pixels."""

from __future__ import annotations

import numpy as np

__all__ = ["clean_depth", "valid_depth"]

# The 8-neighbour offsets (dv, du).
_NEIGHBOURS = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))


def valid_depth(depth: np.ndarray) -> np.ndarray:
    """Pixels with a finite, positive depth."""
    depth = np.asarray(depth)
    return np.isfinite(depth) & (depth > 0)


def clean_depth(
    depth: np.ndarray,
    *,
    min_depth: float,
    max_depth: float,
    edge_threshold: float,
    min_support: int,
) -> tuple[np.ndarray, np.ndarray]:
    """Mask out invalid, out-of-range, edge and flying pixels of a sensor depth image.

    Edges: a pixel whose 8-neighbours differ from it by more than ``edge_threshold * depth`` lies
    on a depth discontinuity, where sensors mix foreground and background; both sides are dropped
    because the mixing pixel cannot be told from either. Flying pixels: fewer than ``min_support``
    neighbours that are valid and consistent with it (isolated specks, ragged borders).

    Args:
        depth: (H, W) metres; 0 or non-finite is invalid.
        min_depth: Lower range limit (m).
        max_depth: Upper range limit (m).
        edge_threshold: Relative jump that marks an edge; 0 disables edges and support.
        min_support: Consistent neighbours needed.

    Returns:
        depth (H, W) float32 with 0 where invalid, and the valid mask (H, W) bool.
    """
    d = np.asarray(depth, dtype=np.float32)
    ok = valid_depth(d) & (d >= min_depth) & (d <= max_depth)
    if edge_threshold > 0 and d.shape[0] >= 3 and d.shape[1] >= 3:
        z = np.where(ok, d, np.float32(0.0))
        pad = np.pad(z, 1, mode="constant")
        okp = np.pad(ok, 1, mode="constant")
        h, w = d.shape
        tol = edge_threshold * z
        edge = np.zeros_like(ok)
        support = np.zeros(d.shape, dtype=np.int8)
        for dv, du in _NEIGHBOURS:
            nz = pad[1 + dv : 1 + dv + h, 1 + du : 1 + du + w]
            nok = okp[1 + dv : 1 + dv + h, 1 + du : 1 + du + w]
            close = np.abs(nz - z) <= tol
            edge |= nok & ~close
            support += nok & close
        ok &= ~edge & (support >= min_support)
    return np.where(ok, d, np.float32(0.0)).astype(np.float32, copy=False), ok
