"""Axis-aligned voxel grids: the geometry shared by targets, scene ground truth and metrics.

Convention (the same as the ``QueryOccupancy`` box query of the contract): a grid has an ``origin``
(world coordinates of its minimum corner, metres), a cubic ``voxel_size`` and a ``shape`` ``(nx, ny, nz)``
along the world (map) axes x, y, z; voxel ``(i, j, k)`` has centre ``origin + (i + 0.5, j + 0.5, k + 0.5) * voxel_size``
and arrays are indexed ``[i, j, k]`` (C order, so the flat index is ``(i * ny + j) * nz + k``).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import numpy.typing as npt

from gem_occ_ros.errors import DataError
from gem_occ_ros.labels import IGNORE, NUM_CLASSES

__all__ = ["GridSpec", "SceneGT", "downsample_labels"]


@dataclass(frozen=True)
class GridSpec:
    """Geometry of an axis-aligned voxel grid.

    Attributes:
        origin: (3,) world coordinates of the grid's minimum corner (m).
        voxel_size: Edge length of a voxel (m).
        shape: Number of voxels along x, y, z.
    """

    origin: tuple[float, float, float]
    voxel_size: float
    shape: tuple[int, int, int]

    @classmethod
    def make(cls, origin: npt.ArrayLike, voxel_size: float, shape: npt.ArrayLike) -> GridSpec:
        """Build a spec from array-likes (checks sizes)."""
        ox, oy, oz = (float(v) for v in np.asarray(origin, dtype=np.float64).reshape(3))
        sx, sy, sz = (int(v) for v in np.asarray(shape).reshape(3))
        s = (sx, sy, sz)
        if voxel_size <= 0 or min(s) <= 0:
            raise DataError(f"grid: voxel_size {voxel_size} and shape {s} must be positive")
        return cls((ox, oy, oz), float(voxel_size), s)

    @classmethod
    def covering(cls, lo: npt.ArrayLike, hi: npt.ArrayLike, voxel_size: float) -> GridSpec:
        """The grid with minimum corner ``lo`` and enough voxels to cover ``hi``."""
        lo = np.asarray(lo, dtype=np.float64)
        n = np.maximum(1, np.ceil((np.asarray(hi, dtype=np.float64) - lo) / voxel_size - 1e-6)).astype(int)
        return cls.make(lo, voxel_size, n)

    @property
    def origin_array(self) -> np.ndarray:
        """Origin as a float64 array."""
        return np.asarray(self.origin, dtype=np.float64)

    @property
    def extent(self) -> np.ndarray:
        """(3,) size of the grid in metres."""
        return np.asarray(self.shape, dtype=np.float64) * self.voxel_size

    @property
    def num_voxels(self) -> int:
        """Number of voxels."""
        return int(np.prod(self.shape))

    def centers(self) -> np.ndarray:
        """(nx, ny, nz, 3) float64 voxel centres (large: use on small grids)."""
        axes = [self.origin[a] + (np.arange(self.shape[a]) + 0.5) * self.voxel_size for a in range(3)]
        return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)

    def index_of(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Voxel indices ``(N, 3)`` of world points and a mask of those inside the grid."""
        idx = np.floor((np.asarray(points, dtype=np.float64) - self.origin_array) / self.voxel_size).astype(np.int64)
        inside = np.all((idx >= 0) & (idx < np.asarray(self.shape)), axis=-1)
        return idx, inside

    def coarsen(self, factor: int) -> GridSpec:
        """The grid with ``factor`` times larger voxels and the same origin (shape rounded up)."""
        sx, sy, sz = (-(-s // factor) for s in self.shape)
        return GridSpec(self.origin, self.voxel_size * factor, (sx, sy, sz))

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {"origin": list(self.origin), "voxel_size": self.voxel_size, "shape": list(self.shape), "axes": "xyz"}

    @classmethod
    def from_dict(cls, d: dict) -> GridSpec:
        """Inverse of :meth:`to_dict`."""
        try:
            return cls.make(d["origin"], float(d["voxel_size"]), d["shape"])
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"grid metadata is malformed: {exc}") from exc


def downsample_labels(labels: np.ndarray, factor: int) -> np.ndarray:
    """Majority-vote downsampling of a label grid (0 empty, 1..11 classes, 255 unknown).

    Each coarse voxel takes the most frequent label among its known (non-255) children; it is 255 only
    when all children are unknown. Ties go to the occupied class with the most votes, so that thin
    structure split evenly against free space survives (as in the SSC target pyramids).

    Args:
        labels: (nx, ny, nz) uint8 label grid.
        factor: Integer downsampling factor (2 for 0.02 -> 0.04 m, 4 for 0.02 -> 0.08 m).

    Returns:
        (ceil(nx/f), ceil(ny/f), ceil(nz/f)) uint8 grid.
    """
    if factor == 1:
        return np.asarray(labels, dtype=np.uint8).copy()
    labels = np.asarray(labels, dtype=np.uint8)
    pad = [(0, (-s) % factor) for s in labels.shape]
    lab = np.pad(labels, pad, constant_values=IGNORE)
    cx, cy, cz = (s // factor for s in lab.shape)
    blocks = lab.reshape(cx, factor, cy, factor, cz, factor).transpose(0, 2, 4, 1, 3, 5).reshape(cx, cy, cz, -1)
    # Votes per label 0..11: a small fixed label set, so counting is cheaper than a generic mode.
    votes = np.stack([(blocks == c).sum(axis=-1) for c in range(NUM_CLASSES + 1)], axis=-1).astype(np.int32)
    # Occupied classes win ties against empty: scale and add a tie-break bias.
    bias = np.zeros(NUM_CLASSES + 1, dtype=np.int32)
    bias[1:] = 1
    score = votes * 2 + bias
    out = np.argmax(score, axis=-1).astype(np.uint8)
    out[votes.sum(axis=-1) == 0] = IGNORE
    return out


@dataclass
class SceneGT:
    """Scene-level ground truth: the whole scene's semantic voxels plus room ids.

    Attributes:
        labels: (nx, ny, nz) uint8: 0 empty (inside the building), 1..11 classes, 255 outside / unknown.
        grid: Geometry of ``labels`` and ``room_ids``.
        room_ids: (nx, ny, nz) uint16: id of the room whose interior holds the voxel centre, 0 for none
            (walls, slabs, outside).
    """

    labels: np.ndarray
    grid: GridSpec
    room_ids: np.ndarray

    def occupied(self) -> np.ndarray:
        """Boolean grid of occupied voxels."""
        return (self.labels >= 1) & (self.labels <= NUM_CLASSES)

    def known(self) -> np.ndarray:
        """Boolean grid of voxels with a defined state (not 255)."""
        return self.labels != IGNORE

    def lookup(self, points: np.ndarray) -> np.ndarray:
        """Labels at world points (255 outside the grid)."""
        idx, inside = self.grid.index_of(points)
        out = np.full(len(idx), IGNORE, dtype=np.uint8)
        i = idx[inside]
        out[inside] = self.labels[i[:, 0], i[:, 1], i[:, 2]]
        return out

    def downsample(self, factor: int) -> SceneGT:
        """Majority-vote downsampled copy (room ids by the centre child)."""
        lab = downsample_labels(self.labels, factor)
        g = self.grid.coarsen(factor)
        off = factor // 2
        rid = self.room_ids[off::factor, off::factor, off::factor]
        pad = [(0, g.shape[a] - rid.shape[a]) for a in range(3)]
        rid = np.pad(rid, pad)
        return SceneGT(lab, g, rid)

    def save(self, path: str | Path) -> None:
        """Write as a compressed npz."""
        np.savez_compressed(
            path,
            labels=self.labels,
            room_ids=self.room_ids,
            origin=np.asarray(self.grid.origin),
            voxel_size=np.float64(self.grid.voxel_size),
        )

    @classmethod
    def load(cls, path: str | Path) -> SceneGT:
        """Read a file written by :meth:`save`."""
        try:
            with np.load(path, allow_pickle=False) as z:
                labels = z["labels"].astype(np.uint8, copy=False)
                grid = GridSpec.make(z["origin"], float(z["voxel_size"]), labels.shape)
                return cls(labels, grid, z["room_ids"].astype(np.uint16, copy=False))
        except (OSError, KeyError, ValueError) as exc:
            raise DataError(f"{path}: cannot read scene ground truth: {exc}") from exc
