"""A sparse voxel table keyed by ``floor(p / resolution)``: log-odds, a last state, per-class label counts.

Shared by the voxel baselines and by the label layer of the OctoMap peer (OctoMap's keys are the same
``floor(p / resolution)`` cells, so its voxels and the table's rows coincide).
"""

from __future__ import annotations

import numpy as np

from gem_occ_ros.labels import NUM_CLASSES, STATE_FREE, STATE_OCCUPIED, STATE_UNKNOWN

__all__ = ["VoxelTable", "ray_samples", "voxel_codes"]

_BIAS = 1 << 20  # voxel indices in [-2^20, 2^20) per axis: +-52 km at 5 cm
_BITS = 21


def voxel_codes(points: np.ndarray, resolution: float) -> np.ndarray:
    """One int64 code per point: its voxel ``floor(p / resolution)`` packed into 3 x 21 bits."""
    ijk = np.floor(np.asarray(points, dtype=np.float64) / resolution).astype(np.int64) + _BIAS
    return (ijk[:, 0] << (2 * _BITS)) | (ijk[:, 1] << _BITS) | ijk[:, 2]


def ray_samples(origin: np.ndarray, ends: np.ndarray, *, step: float, stop_short: float) -> np.ndarray:
    """Points every ``step`` metres from ``origin`` towards each end, stopping ``stop_short`` before it."""
    d = ends - origin
    length = np.linalg.norm(d, axis=1)
    n = np.maximum(np.floor((length - stop_short) / step).astype(np.int64), 0)
    total = int(n.sum())
    if total == 0:
        return np.zeros((0, 3))
    ray = np.repeat(np.arange(len(n)), n)
    first = np.cumsum(n) - n
    k = np.arange(total) - np.repeat(first, n) + 0.5
    frac = (k * step / np.maximum(length[ray], 1e-9))[:, None]
    return np.asarray(origin + d[ray] * frac)


class VoxelTable:
    """Rows of voxels: log-odds (clamped), the last state written, and label counts 1..11.

    Args:
        resolution: Voxel edge (m).
        logodds_min: Lower clamp.
        logodds_max: Upper clamp.
        threshold: OCCUPIED when the log-odds exceed this, FREE when below (log-odds mode).
    """

    def __init__(
        self, resolution: float, *, logodds_min: float = -2.0, logodds_max: float = 3.5, threshold: float = 0.0
    ) -> None:
        self.resolution = float(resolution)
        self.logodds_min = float(logodds_min)
        self.logodds_max = float(logodds_max)
        self.threshold = float(threshold)
        self._rows: dict[int, int] = {}
        self._logodds = np.zeros(1024, dtype=np.float32)
        self._state = np.zeros(1024, dtype=np.uint8)
        self._counts = np.zeros((1024, NUM_CLASSES + 1), dtype=np.uint16)
        self._sorted: tuple[np.ndarray, np.ndarray] | None = None

    def __len__(self) -> int:
        return len(self._rows)

    def rows(self, codes: np.ndarray) -> np.ndarray:
        """Row of each code, adding rows for codes not seen before."""
        table = self._rows
        out = np.fromiter((table.setdefault(c, len(table)) for c in codes.tolist()), dtype=np.int64, count=len(codes))
        n = len(table)
        if n > len(self._state):
            grow = max(n, 2 * len(self._state)) - len(self._state)
            self._logodds = np.concatenate([self._logodds, np.zeros(grow, np.float32)])
            self._state = np.concatenate([self._state, np.zeros(grow, np.uint8)])
            self._counts = np.concatenate([self._counts, np.zeros((grow, NUM_CLASSES + 1), np.uint16)])
        self._sorted = None
        return out

    def add_logodds(self, codes: np.ndarray, delta: float) -> None:
        """Add ``delta`` once to each distinct code (clamped)."""
        r = self.rows(np.unique(codes))
        self._logodds[r] = np.clip(self._logodds[r] + delta, self.logodds_min, self.logodds_max)

    def set_state(self, codes: np.ndarray, state: int) -> None:
        """Overwrite the last state of each code."""
        r = self.rows(np.unique(codes))
        self._state[r] = state

    def add_labels(self, codes: np.ndarray, labels: np.ndarray) -> None:
        """Count one vote per (code, label) pair for labels 1..11 (others are ignored)."""
        ok = (labels >= 1) & (labels <= NUM_CLASSES)
        if not np.any(ok):
            return
        r = self.rows(codes[ok])
        counts = self._counts
        np.add.at(counts, (r, labels[ok].astype(np.int64)), 1)
        np.minimum(counts, np.iinfo(np.uint16).max - 1, out=counts)

    def set_labels(self, codes: np.ndarray, labels: np.ndarray) -> None:
        """Make each code's label ``labels`` alone (the last write wins)."""
        ok = (labels >= 1) & (labels <= NUM_CLASSES)
        r = self.rows(codes[ok])
        self._counts[r] = 0
        self._counts[r, labels[ok].astype(np.int64)] = 1

    def _lookup(self, codes: np.ndarray) -> np.ndarray:
        """Row of each code, -1 where absent."""
        if self._sorted is None:
            keys = np.fromiter(self._rows.keys(), dtype=np.int64, count=len(self._rows))
            vals = np.fromiter(self._rows.values(), dtype=np.int64, count=len(self._rows))
            order = np.argsort(keys)
            self._sorted = (keys[order], vals[order])
        keys, vals = self._sorted
        if len(keys) == 0:
            return np.full(len(codes), -1, dtype=np.int64)
        pos = np.clip(np.searchsorted(keys, codes), 0, len(keys) - 1)
        return np.where(keys[pos] == codes, vals[pos], -1)

    def majority_label(self, codes: np.ndarray) -> np.ndarray:
        """Most-voted label 1..11 of each code; 0 where it has no votes."""
        r = self._lookup(codes)
        out = np.zeros(len(codes), dtype=np.uint8)
        has = r >= 0
        c = self._counts[r[has], 1:]
        out[has] = np.where(c.max(axis=1) > 0, c.argmax(axis=1) + 1, 0)
        return out

    def states(self, codes: np.ndarray, *, from_logodds: bool) -> np.ndarray:
        """UNKNOWN / FREE / OCCUPIED of each code, from its log-odds or its last written state."""
        r = self._lookup(codes)
        out = np.full(len(codes), STATE_UNKNOWN, dtype=np.uint8)
        has = r >= 0
        if from_logodds:
            lo = self._logodds[r[has]]
            out[has] = np.where(lo > self.threshold, STATE_OCCUPIED, np.where(lo < self.threshold, STATE_FREE, 0))
        else:
            out[has] = self._state[r[has]]
        return out

    def probabilities(self, codes: np.ndarray) -> np.ndarray:
        """Occupancy probability of each code (0.5 where absent)."""
        r = self._lookup(codes)
        lo = np.where(r >= 0, self._logodds[np.maximum(r, 0)], 0.0)
        return (1.0 / (1.0 + np.exp(-lo))).astype(np.float32)

    def memory_bytes(self) -> int:
        """Bytes of the rows in use (arrays plus an estimate of the key index, 100 B per key)."""
        n = len(self._rows)
        return int(n * (4 + 1 + 2 * (NUM_CLASSES + 1) + 100))
