"""The level-of-detail summary of an inactive submap: a coarse voxel grid of its exact dense answer.

Each coarse voxel (``hierarchy.lod_voxel``, aligned to the world grid) keeps, of the ``sub``^3 fine samples
(``lod_voxel / sub``) the exact box query of the submap alone evaluates in it: a bit mask of the OCCUPIED
samples (bit ``(a * sub + b) * sub + c`` for sub-cell (a, b, c); ``sub`` <= 4, so 64 bits), how many are FREE,
and P_occ, label and label probability of its most probable sample (the first in sub-cell order among
equals, as ``core.query`` reduces a coarse cell). 14 bytes per coarse voxel. The occupied bits let a box
query at any offset and any resolution >= ``lod_voxel`` pool the samples that fall in each of its cells.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass
from typing import Any

import numpy as np

from gem_occ_ros.errors import MapFormatError
from gem_occ_ros.labels import STATE_FREE, STATE_OCCUPIED

__all__ = ["MAX_SUB", "LodShelf", "LodSummary", "sub_cells"]

MAX_SUB = 4
"""Most fine samples per axis of a coarse voxel (4^3 = 64 bits of the occupied mask)."""

_FIELDS = ("occ", "free", "p_occ", "label", "label_prob")
_DTYPES = {"occ": np.int64, "free": np.uint8, "p_occ": np.float16, "label": np.uint8, "label_prob": np.float16}


def sub_cells(voxel: float, sample_resolution: float) -> int:
    """Fine samples per axis of a coarse voxel: as many as the dense query's sample resolution needs, at
    most ``MAX_SUB``."""
    return int(min(MAX_SUB, max(1, np.ceil(voxel / sample_resolution - 1e-6))))


@dataclass
class LodSummary:
    """A dense coarse grid over what a submap holds (its Gaussians' reach and its free voxels).

    Attributes:
        voxel: Coarse voxel (m).
        sub: Fine samples per axis of a coarse voxel.
        origin: (3,) int64 index of the grid's first voxel (its corner is ``origin * voxel``).
        shape: (3,) voxels per axis.
        occ: (n,) int64 bit masks of the OCCUPIED fine samples, flat index (i * ny + j) * nz + k.
        free: (n,) uint8 count of FREE fine samples.
        p_occ: (n,) float16 P_occ of the most probable sample.
        label: (n,) uint8 its label (0 unless OCCUPIED).
        label_prob: (n,) float16 its label probability.
    """

    voxel: float
    sub: int
    origin: np.ndarray
    shape: tuple[int, int, int]
    occ: np.ndarray
    free: np.ndarray
    p_occ: np.ndarray
    label: np.ndarray
    label_prob: np.ndarray

    @classmethod
    def empty(cls, voxel: float, sub: int, origin: np.ndarray, shape: tuple[int, int, int]) -> LodSummary:
        """An all-UNKNOWN grid."""
        n = int(np.prod(shape))
        arrays = {k: np.zeros(n, _DTYPES[k]) for k in _FIELDS}
        return cls(voxel, sub, np.asarray(origin, np.int64).reshape(3), shape, **arrays)

    def __deepcopy__(self, memo: dict[int, object]) -> LodSummary:
        # A summary is never changed once built (a refresh builds a new one): copies of a memory share it.
        return self

    def copy(self) -> LodSummary:
        """A summary with arrays of its own (to be written into)."""
        arrays = {k: getattr(self, k).copy() for k in _FIELDS}
        return LodSummary(self.voxel, self.sub, self.origin.copy(), self.shape, **arrays)

    @property
    def lo(self) -> np.ndarray:
        """(3,) world corner of the grid (m)."""
        return self.origin * self.voxel

    @property
    def hi(self) -> np.ndarray:
        """(3,) far world corner of the grid (m)."""
        return (self.origin + np.asarray(self.shape)) * self.voxel

    def contains(self, origin: np.ndarray, shape: tuple[int, int, int]) -> bool:
        """Whether the voxel range [origin, origin + shape) lies inside this grid."""
        o = np.asarray(origin)
        return bool(np.all(o >= self.origin) and np.all(o + np.asarray(shape) <= self.origin + np.asarray(self.shape)))

    def write(
        self,
        at: np.ndarray,
        n: tuple[int, int, int],
        *,
        state: np.ndarray,
        label: np.ndarray,
        p_occ: np.ndarray,
        label_prob: np.ndarray,
    ) -> None:
        """Reduce a fine answer (flat arrays over (n0 sub, n1 sub, n2 sub) samples, the contract's order) into
        the ``n`` coarse voxels from index ``at`` (absolute) on."""
        s = self.sub
        a = np.asarray(at, np.int64) - self.origin
        sl = tuple(slice(int(a[d]), int(a[d]) + n[d]) for d in range(3))

        def blocks(v: np.ndarray) -> np.ndarray:
            return v.reshape(n[0], s, n[1], s, n[2], s).transpose(0, 2, 4, 1, 3, 5).reshape(*n, s**3)

        st = blocks(state)
        bits = np.left_shift(np.uint64(1), np.arange(s**3, dtype=np.uint64))
        occ = ((st == STATE_OCCUPIED).astype(np.uint64) * bits).sum(axis=-1, dtype=np.uint64)
        p = blocks(p_occ)
        best = np.argmax(p, axis=-1)[..., None]
        grid = {k: getattr(self, k).reshape(self.shape) for k in _FIELDS}
        grid["occ"][sl] = occ.view(np.int64)
        grid["free"][sl] = (st == STATE_FREE).sum(axis=-1)
        grid["p_occ"][sl] = np.take_along_axis(p, best, axis=-1)[..., 0]
        grid["label"][sl] = np.take_along_axis(blocks(label), best, axis=-1)[..., 0]
        grid["label_prob"][sl] = np.take_along_axis(blocks(label_prob), best, axis=-1)[..., 0]

    def arrays(self) -> dict[str, np.ndarray]:
        """The grid's arrays (for the map file)."""
        return {k: getattr(self, k) for k in _FIELDS}

    def header(self) -> dict[str, Any]:
        """The grid's geometry (plain JSON, for the map file)."""
        return {"voxel": self.voxel, "sub": self.sub, "origin": self.origin.tolist(), "shape": list(self.shape)}

    @classmethod
    def from_file(cls, header: dict[str, Any], arrays: dict[str, np.ndarray]) -> LodSummary:
        """Inverse of :meth:`header` and :meth:`arrays`; MapFormatError when they do not fit together."""
        try:
            origin = np.asarray(header["origin"], np.int64).reshape(3)
            shape_list = [int(v) for v in header["shape"]]
            voxel, sub = float(header["voxel"]), int(header["sub"])
        except (KeyError, TypeError, ValueError) as exc:
            raise MapFormatError(f"level-of-detail summary: malformed header: {exc}") from exc
        if len(shape_list) != 3 or min(shape_list) < 0 or not 1 <= sub <= MAX_SUB or not voxel > 0:
            raise MapFormatError(f"level-of-detail summary: bad geometry {header}")
        shape = (shape_list[0], shape_list[1], shape_list[2])
        n = int(np.prod(shape, dtype=np.int64))
        out = {}
        for k in _FIELDS:
            v = np.asarray(arrays[k])
            if v.shape != (n,) or v.dtype != _DTYPES[k]:
                raise MapFormatError(f"level-of-detail summary: {k} is {v.dtype}{v.shape}, expected {n} values")
            out[k] = v
        return cls(voxel, sub, origin, shape, **out)

    def memory_bytes(self) -> int:
        return int(sum(getattr(self, k).nbytes for k in _FIELDS))


class LodShelf:
    """Summaries computed by a memory or by any copy of it (the node's read views), by (submap id, token of
    the submap's content): a summary a read view computed is taken by the memory it was copied from.
    Copies of a memory share one shelf (thread-safe)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._items: dict[tuple[int, int], LodSummary] = {}

    def __deepcopy__(self, memo: dict[int, object]) -> LodShelf:
        return self

    def get(self, key: tuple[int, int]) -> LodSummary | None:
        with self._lock:
            return self._items.get(key)

    def put(self, key: tuple[int, int], summary: LodSummary) -> None:
        with self._lock:
            self._items[key] = summary

    def keep(self, keys: set[tuple[int, int]]) -> None:
        """Drop every summary but those of ``keys``."""
        with self._lock:
            self._items = {k: v for k, v in self._items.items() if k in keys}

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)
