"""OctoMap (``pyoctomap``) on the same frames, with per-voxel majority labels from the same label images.

The tree integrates each frame's points with ``insertPointCloud`` from the camera centre (OctoMap's
defaults: hit 0.7, miss 0.4, clamps 0.12 / 0.97). Labels are votes per leaf voxel: every labelled point
votes for its class in the voxel it falls in, and an occupied voxel answers its most-voted class. Queries
read the tree's leaves once per change, expanded to the finest resolution, into a sorted key table.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np
import pyoctomap

from gem_occ_ros.eval.peers.base import camera_points
from gem_occ_ros.eval.peers.voxel_table import VoxelTable, voxel_codes
from gem_occ_ros.labels import STATE_FREE, STATE_OCCUPIED, STATE_UNKNOWN
from gem_occ_ros.types import Observation, QueryResult

__all__ = ["OctoMapPeer"]


class OctoMapPeer:
    """OctoMap with labels.

    Args:
        resolution: Leaf size (m).
        max_range: Depth beyond this is dropped (as GEM-Occ's ``max_range``).
        pixel_stride: Every n-th pixel in u and v is inserted.
        discretize: OctoMap's option to bin points to keys before ray casting (faster, coarser; off by default).
    """

    name = "OctoMap"

    def __init__(
        self, *, resolution: float = 0.05, max_range: float = 5.0, pixel_stride: int = 1, discretize: bool = False
    ) -> None:
        self.resolution = float(resolution)
        self.max_range = float(max_range)
        self.pixel_stride = int(pixel_stride)
        self.discretize = bool(discretize)
        self.tree = pyoctomap.OcTree(self.resolution)
        self.labels = VoxelTable(self.resolution)
        self.insert_ms: list[float] = []
        self._leaves: tuple[np.ndarray, np.ndarray] | None = None

    def insert_points(self, points: np.ndarray, origin: np.ndarray) -> float:
        """Insert one scan (world points, sensor origin); returns its ms."""
        t = time.perf_counter()
        self.tree.insertPointCloud(
            np.ascontiguousarray(points, dtype=np.float64),
            np.asarray(origin, dtype=np.float64),
            max_range=self.max_range,
            discretize=self.discretize,
        )
        ms = (time.perf_counter() - t) * 1e3
        self._leaves = None
        return ms

    def integrate(self, views: Sequence[Observation]) -> None:
        """Insert each view's points and count their labels."""
        ms = 0.0
        for o in views:
            pts, lab = camera_points(o, stride=self.pixel_stride, max_range=self.max_range)
            ms += self.insert_points(pts, np.asarray(o.T_world_cam)[:3, 3])
            self.labels.add_labels(voxel_codes(pts, self.resolution), lab)
        self.insert_ms.append(ms)

    def _leaf_table(self) -> tuple[np.ndarray, np.ndarray]:
        """(sorted voxel codes, states) of every leaf, bigger leaves expanded to the finest voxels."""
        if self._leaves is not None:
            return self._leaves
        res = self.resolution
        centres: list[np.ndarray] = []
        sizes: list[float] = []
        occupied: list[bool] = []
        for it in self.tree.begin_leafs():
            centres.append(np.asarray(it.getCoordinate(), dtype=np.float64))
            sizes.append(float(it.getSize()))
            occupied.append(bool(self.tree.isNodeOccupied(it)))
        codes: list[np.ndarray] = []
        states: list[np.ndarray] = []
        if centres:
            c = np.asarray(centres)
            s = np.asarray(sizes)
            occ = np.asarray(occupied)
            cells = np.rint(s / res).astype(np.int64)
            for n in np.unique(cells):
                sel = cells == n
                lo = c[sel] - 0.5 * n * res
                off = (np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3) + 0.5) * res
                pts = (lo[:, None, :] + off[None]).reshape(-1, 3)
                codes.append(voxel_codes(pts, res))
                states.append(np.repeat(np.where(occ[sel], STATE_OCCUPIED, STATE_FREE).astype(np.uint8), n**3))
        k = np.concatenate(codes) if codes else np.zeros(0, np.int64)
        st = np.concatenate(states) if states else np.zeros(0, np.uint8)
        order = np.argsort(k)
        self._leaves = (k[order], st[order])
        return self._leaves

    def query(self, points: np.ndarray) -> QueryResult:
        """State and majority label at world points (UNKNOWN where the tree has no leaf)."""
        keys, st = self._leaf_table()
        codes = voxel_codes(np.asarray(points, dtype=np.float64).reshape(-1, 3), self.resolution)
        state = np.full(len(codes), STATE_UNKNOWN, dtype=np.uint8)
        if len(keys):
            pos = np.clip(np.searchsorted(keys, codes), 0, len(keys) - 1)
            hit = keys[pos] == codes
            state[hit] = st[pos[hit]]
        occ = state == STATE_OCCUPIED
        label = np.where(occ, self.labels.majority_label(codes), 0).astype(np.uint8)
        p = np.where(occ, 1.0, np.where(state == STATE_FREE, 0.0, 0.5)).astype(np.float32)
        return QueryResult(state=state, label=label, p_occ=p, label_prob=occ.astype(np.float32))

    def memory_bytes(self) -> int:
        """OctoMap's own estimate of the tree's memory plus the label table."""
        return int(self.tree.memoryUsage()) + self.labels.memory_bytes()
