"""Open3D's TSDF (``open3d-cpu`` 0.20, ``t.geometry.VoxelBlockGrid``) on the same depth frames.

A TSDF stores signed distances to the nearest surface within a truncation band and no semantics. Read as
occupancy at a point (the nearest voxel sample): OCCUPIED where the voxel was observed and its signed
distance lies in [-resolution, resolution / 2] (at the surface, up to one voxel behind it), FREE where it
is observed and further in front, UNKNOWN elsewhere (never observed, or deeper behind a surface, which the
TSDF does not describe). Labels are always 0. The legacy ``ScalableTSDFVolume`` is not used: it returns an
empty cloud in 0.20.
"""

from __future__ import annotations

import importlib
import time
from collections.abc import Sequence

import numpy as np

from gem_occ_ros.eval.peers.voxel_table import voxel_codes
from gem_occ_ros.labels import STATE_FREE, STATE_OCCUPIED, STATE_UNKNOWN
from gem_occ_ros.types import Observation, QueryResult

__all__ = ["Open3DTSDFPeer"]

# Loaded by name: open3d is an optional extra, absent from a plain `make venv` (and from the type checker's view).
o3d = importlib.import_module("open3d")
o3c = importlib.import_module("open3d.core")

BLOCK_RESOLUTION = 8  # voxels per block edge (Open3D's usual choice)
TRUNC_VOXELS = 4.0  # truncation band in voxels


class Open3DTSDFPeer:
    """Open3D VoxelBlockGrid TSDF.

    Args:
        resolution: Voxel edge (m).
        max_range: Depth beyond this is dropped.
        pixel_stride: Accepted for a common signature; the TSDF integrates every pixel (as Open3D does).
        block_count: Initial hash capacity (blocks); the grid grows past it.
    """

    name = "Open3D TSDF"

    def __init__(
        self, *, resolution: float = 0.05, max_range: float = 5.0, pixel_stride: int = 1, block_count: int = 20000
    ) -> None:
        del pixel_stride
        self.resolution = float(resolution)
        self.max_range = float(max_range)
        self._device = o3c.Device("CPU:0")
        self.grid = o3d.t.geometry.VoxelBlockGrid(
            attr_names=("tsdf", "weight"),
            attr_dtypes=(o3c.float32, o3c.float32),
            attr_channels=((1), (1)),
            voxel_size=self.resolution,
            block_resolution=BLOCK_RESOLUTION,
            block_count=block_count,
            device=self._device,
        )
        self.insert_ms: list[float] = []
        self._table: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None

    def integrate(self, views: Sequence[Observation]) -> None:
        """Integrate each view's depth (world-to-camera extrinsic, depth in metres)."""
        ms = 0.0
        for o in views:
            if o.depth is None:
                continue
            d = np.asarray(o.depth, dtype=np.float32)
            d = np.where(np.isfinite(d) & (d > 0) & (d <= self.max_range), d, 0.0).astype(np.float32)
            t = time.perf_counter()
            depth = o3d.t.geometry.Image(o3c.Tensor(np.ascontiguousarray(d)))
            intr = o3c.Tensor(np.asarray(o.K, dtype=np.float64))
            extr = o3c.Tensor(np.linalg.inv(np.asarray(o.T_world_cam, dtype=np.float64)))
            blocks = self.grid.compute_unique_block_coordinates(
                depth, intr, extr, 1.0, self.max_range, trunc_voxel_multiplier=TRUNC_VOXELS
            )
            self.grid.integrate(blocks, depth, intr, extr, 1.0, self.max_range, trunc_voxel_multiplier=TRUNC_VOXELS)
            ms += (time.perf_counter() - t) * 1e3
        self.insert_ms.append(ms)
        self._table = None

    def _voxels(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(sorted voxel codes, signed distance m, weight) of every allocated voxel sample."""
        if self._table is None:
            coords, idx = self.grid.voxel_coordinates_and_flattened_indices()
            c = coords.numpy().astype(np.float64)
            i = idx.numpy()
            tsdf = self.grid.attribute("tsdf").numpy().reshape(-1)[i]
            weight = self.grid.attribute("weight").numpy().reshape(-1)[i]
            # A voxel's sample sits at index * resolution: the code of the cell centred on it.
            codes = voxel_codes(c + 0.5 * self.resolution, self.resolution)
            order = np.argsort(codes)
            self._table = (codes[order], tsdf[order] * TRUNC_VOXELS * self.resolution, weight[order])
        return self._table

    def query(self, points: np.ndarray) -> QueryResult:
        """State at world points from the nearest voxel sample (labels 0)."""
        keys, sdf, weight = self._voxels()
        p = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        codes = voxel_codes(p + 0.5 * self.resolution, self.resolution)
        state = np.full(len(codes), STATE_UNKNOWN, dtype=np.uint8)
        if len(keys):
            pos = np.clip(np.searchsorted(keys, codes), 0, len(keys) - 1)
            hit = (keys[pos] == codes) & (weight[pos] > 0)
            s = sdf[pos[hit]]
            res = self.resolution
            state[hit] = np.where(
                (s >= -res) & (s <= 0.5 * res), STATE_OCCUPIED, np.where(s > 0.5 * res, STATE_FREE, STATE_UNKNOWN)
            )
        occ = state == STATE_OCCUPIED
        p_occ = np.where(occ, 1.0, np.where(state == STATE_FREE, 0.0, 0.5)).astype(np.float32)
        return QueryResult(
            state=state, label=np.zeros(len(codes), np.uint8), p_occ=p_occ, label_prob=np.zeros(len(codes), np.float32)
        )

    def memory_bytes(self) -> int:
        """Bytes of the allocated blocks (tsdf and weight, float32 each) and their keys."""
        blocks = int(self.grid.hashmap().size())
        return blocks * (BLOCK_RESOLUTION**3 * 8 + 3 * 4 + 8)
