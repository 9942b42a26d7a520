"""How well a map's surfaces agree with measured depth of frames it did not integrate (held-out views).

For sampled pixels of a held-out frame, the pixel's ray is marched through the map from the camera in equal
steps of depth; the first sample the map calls OCCUPIED is where the map puts the surface. Its depth is
compared with the measured depth of the pixel. A map that is right where the sensor looked, and not
cluttered in front of it, has most rays within a few centimetres. This needs no ground-truth scene, only
posed RGB-D frames, so it scores maps of real recordings.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from gem_occ_ros.errors import InputError
from gem_occ_ros.labels import STATE_OCCUPIED
from gem_occ_ros.types import Observation, QueryResult

__all__ = ["DepthConsistency", "PointQuery", "depth_consistency", "first_occupied_depth", "sample_pixels"]

_MAX_POINTS_PER_QUERY = 1_000_000  # bounds the memory of one query call (points x 3 float64 plus answers)


class PointQuery(Protocol):
    """What the metric reads of a map: point queries (a Mapper)."""

    def query(self, points: np.ndarray) -> QueryResult:
        """Answers at (N, 3) world points."""
        ...


@dataclass(frozen=True)
class DepthConsistency:
    """Held-out depth agreement of a map.

    Attributes:
        rays: Rays cast (pixels with a measured depth inside the marched range).
        hits: Rays that met an OCCUPIED sample.
        within: Hits whose depth lies within ``tolerance`` of the measured depth.
        median_error: Median absolute depth error of the hits (m); NaN without hits.
        tolerance: The tolerance of ``within`` (m).
    """

    rays: int
    hits: int
    within: int
    median_error: float
    tolerance: float

    @property
    def share_within(self) -> float:
        """Share of all rays (hits or not) within the tolerance."""
        return self.within / self.rays if self.rays else 0.0

    @property
    def hit_share(self) -> float:
        """Share of rays that met an occupied sample."""
        return self.hits / self.rays if self.rays else 0.0

    def to_dict(self) -> dict[str, float | int]:
        """Plain numbers, for a summary file or a test message."""
        return {
            "rays": self.rays,
            "hits": self.hits,
            "within": self.within,
            "share_within": self.share_within,
            "hit_share": self.hit_share,
            "median_error": self.median_error,
            "tolerance": self.tolerance,
        }


def sample_pixels(
    depth: np.ndarray, *, count: int, min_depth: float, max_depth: float, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Up to ``count`` distinct pixels (u, v) whose depth is finite and inside [min_depth, max_depth]."""
    d = np.asarray(depth)
    valid = np.isfinite(d) & (d >= min_depth) & (d <= max_depth)
    flat = np.flatnonzero(valid)
    if flat.size > count:
        flat = np.sort(rng.choice(flat, size=count, replace=False))
    v, u = np.divmod(flat, d.shape[1])
    return u, v


def first_occupied_depth(
    mapper: PointQuery,
    K: np.ndarray,
    T_world_cam: np.ndarray,
    u: np.ndarray,
    v: np.ndarray,
    *,
    step: float = 0.01,
    max_depth: float = 4.0,
) -> np.ndarray:
    """Depth (optical z, m) of the first OCCUPIED sample along each pixel's ray; NaN where none up to max_depth.

    Samples lie at z = step, 2 step, ... <= max_depth on the ray through pixel centre (u, v).
    """
    if step <= 0 or max_depth <= step:
        raise InputError(f"step {step} and max_depth {max_depth}: need 0 < step < max_depth")
    K = np.asarray(K, dtype=np.float64)
    T = np.asarray(T_world_cam, dtype=np.float64)
    z = step * np.arange(1, int(np.floor(max_depth / step + 1e-9)) + 1)
    rays = np.stack(
        [(np.asarray(u, dtype=np.float64) - K[0, 2]) / K[0, 0], (np.asarray(v, dtype=np.float64) - K[1, 2]) / K[1, 1]],
        axis=1,
    )
    out = np.full(rays.shape[0], np.nan)
    per_chunk = max(1, _MAX_POINTS_PER_QUERY // z.size)
    for s in range(0, rays.shape[0], per_chunk):
        r = rays[s : s + per_chunk]
        cam = np.empty((r.shape[0], z.size, 3))
        cam[..., 0] = r[:, :1] * z
        cam[..., 1] = r[:, 1:] * z
        cam[..., 2] = z
        world = cam.reshape(-1, 3) @ T[:3, :3].T + T[:3, 3]
        occ = (mapper.query(world).state == STATE_OCCUPIED).reshape(r.shape[0], z.size)
        hit = occ.any(axis=1)
        out[s : s + per_chunk][hit] = z[occ[hit].argmax(axis=1)]
    return out


def depth_consistency(
    mapper: PointQuery,
    frames: Iterable[Observation],
    *,
    rays_per_frame: int = 1000,
    step: float = 0.01,
    max_depth: float = 4.0,
    min_depth: float = 0.1,
    tolerance: float = 0.05,
    seed: int = 0,
) -> DepthConsistency:
    """Held-out depth agreement of ``mapper`` over ``frames`` (each with depth), pixels drawn with ``seed``.

    Raises:
        InputError: a frame has no depth.
    """
    rng = np.random.default_rng(seed)
    errors: list[np.ndarray] = []
    rays = 0
    for o in frames:
        if o.depth is None:
            raise InputError(f"t={o.stamp}: a held-out frame needs depth")
        u, v = sample_pixels(o.depth, count=rays_per_frame, min_depth=min_depth, max_depth=max_depth, rng=rng)
        hit = first_occupied_depth(mapper, o.K, o.T_world_cam, u, v, step=step, max_depth=max_depth)
        measured = np.asarray(o.depth, dtype=np.float64)[v, u]
        rays += u.size
        errors.append(np.abs(hit - measured))
    err = np.concatenate(errors) if errors else np.empty(0)
    hits = err[np.isfinite(err)]
    return DepthConsistency(
        rays=rays,
        hits=int(hits.size),
        within=int(np.count_nonzero(hits <= tolerance)),
        median_error=float(np.median(hits)) if hits.size else float("nan"),
        tolerance=tolerance,
    )
