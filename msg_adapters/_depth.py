"""Integer depth units <-> metres: the one home of the 16-bit depth quantization of raw and compressed images."""

from __future__ import annotations

import math

import numpy as np

from msg_adapters.errors import AdapterError

__all__ = ["UINT16_MAX", "check_depth_scale", "metres_to_units", "units_to_metres"]

UINT16_MAX = 65535


def check_depth_scale(depth_scale: float, *, field: str = "depth_scale") -> float:
    """Return ``depth_scale`` (units per metre) as a float; AdapterError on ``field`` unless it is finite and > 0."""
    if isinstance(depth_scale, bool) or not isinstance(depth_scale, (int, float, np.integer, np.floating)):
        raise AdapterError(field, f"expected a number, got {type(depth_scale).__name__}")
    scale = float(depth_scale)
    if not (math.isfinite(scale) and scale > 0):
        raise AdapterError(field, f"must be finite and > 0, got {depth_scale}")
    return scale


def units_to_metres(units: np.ndarray, depth_scale: float) -> np.ndarray:
    """(H, W) float32 metres from integer depth units; 0 (invalid) stays 0."""
    scale = check_depth_scale(depth_scale)
    # Division (not multiplication by 0.001) keeps whole metres exact: 1000 mm -> 1.0 m.
    return np.divide(units, np.float32(scale), dtype=np.float32)


def metres_to_units(depth: np.ndarray, depth_scale: float, *, field: str = "depth_scale") -> np.ndarray:
    """(H, W) uint16 depth rounded to ``1 / depth_scale`` m; invalid depth (non-finite or <= 0) becomes 0.

    Raises:
        AdapterError: depth beyond 65535 units, or a bad ``depth_scale`` (named ``field`` in the error).
    """
    scale = check_depth_scale(depth_scale, field=field)
    d = depth.astype(np.float64)
    valid = np.isfinite(d) & (d > 0)
    units = np.where(valid, np.rint(np.where(valid, d, 0.0) * scale), 0.0)
    if units.max(initial=0.0) > UINT16_MAX:
        raise AdapterError("depth", f"{d[valid].max():.3f} m exceeds the 16UC1 range ({UINT16_MAX / scale} m)")
    return units.astype(np.uint16)
