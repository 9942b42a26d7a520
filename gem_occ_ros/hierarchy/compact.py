"""Compact storage of an inactive submap's Gaussians, and its offload to disk.

An inactive submap needs no hash links and little precision: centres become int16 steps of ``MU_STEP``
relative to the submap's anchor (±32 m), covariances float16 in units of ``COV_SCALE`` m² (their entries
are 1e-5..1e-3 m², a range float16 holds to 1e-3 relative), log-odds and weight float16, the class
distribution uint8 (its shape, renormalized on decode) with its labelled share uint8 (``share``: 255 for a
Gaussian always labelled, 0 for one never labelled; the decoded row sums to it, see ``core.fusion``),
counts saturate, stamps stay float64. 45 bytes instead of 114 (+ 48 of cached precision and the hash
links) per Gaussian. Arrays written without ``share`` (map files of versions 1 and 2) decode as labelled.
Without ``float16`` the arrays are kept as they are (only the hash is dropped).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gem_occ_ros.core.arrays import in_box
from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.core.free_raster import rasterize_free
from gem_occ_ros.core.gaussian_math import precisions
from gem_occ_ros.core.query import BoxSums, accumulate_box_sums
from gem_occ_ros.core.spatial_hash import pack_keys, unpack_keys
from gem_occ_ros.core.store import FIELDS, GaussianStore
from gem_occ_ros.errors import MapFormatError
from gem_occ_ros.hierarchy.rasterize import splat_compact

__all__ = ["COMPACT_EXTRA", "COV_SCALE", "MU_STEP", "SHARE_SCALE", "CompactFree", "CompactGaussians"]

MU_STEP = 1e-3
COV_SCALE = 1e-4
SHARE_SCALE = 255.0
"""uint8 units of a whole labelled share."""
COMPACT_EXTRA = ("share",)
"""Arrays of the float16 encoding beyond the store's ``FIELDS``."""


class CompactGaussians:
    """The Gaussians of one submap at rest: compact arrays in RAM, or a file on disk when offloaded.

    Args:
        arrays: Field arrays (compact or full, see ``float16``).
        anchor: (3,) origin of the int16 centres.
        float16: Whether ``arrays`` are in the compact encoding.
    """

    def __init__(self, arrays: dict[str, np.ndarray], *, anchor: np.ndarray, float16: bool) -> None:
        mu = arrays["mu"]
        if len(mu) > 1 and not np.all(mu[1:, 0] >= mu[:-1, 0]):
            # Sorted by x centre, so a dense query's x-slab finds its Gaussians by binary search.
            order = np.argsort(mu[:, 0], kind="stable")
            arrays = {k: v[order] for k, v in arrays.items()}
        if float16 and "share" not in arrays:
            arrays = {**arrays, "share": np.full(len(arrays["logodds"]), SHARE_SCALE, np.uint8)}
        self._arrays: dict[str, np.ndarray] | None = arrays
        self.anchor = np.asarray(anchor, dtype=np.float64).reshape(3)
        self.float16 = bool(float16)
        self.n = len(arrays["logodds"])
        self.path: Path | None = None
        cov = arrays["cov"]
        scale = COV_SCALE if self.float16 else 1.0
        diag = cov[:, [0, 3, 5]].astype(np.float64) * scale if len(cov) else np.zeros((0, 3))
        # Largest standard deviation per axis (m): how far beyond its centres' box a Gaussian reaches.
        self.max_sigma = np.sqrt(np.maximum(diag.max(axis=0), 0.0)) if len(diag) else np.zeros(3)

    # ------------------------------------------------------------------ encode / decode
    @classmethod
    def from_store(cls, store: GaussianStore, *, anchor: np.ndarray, float16: bool) -> CompactGaussians:
        """Encode the live Gaussians of ``store``, in the order of their x centre."""
        # Views of the live rows: ``from_arrays`` gathers them in x order into arrays of its own.
        return cls.from_arrays({k: store.raw(k)[: store.n] for k in FIELDS}, anchor=anchor, float16=float16)

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], *, anchor: np.ndarray, float16: bool) -> CompactGaussians:
        """Encode full-precision field arrays (as ``GaussianStore.arrays``), in the order of their x centre."""
        order = np.argsort(arrays["mu"][:, 0], kind="stable")
        a: dict[str, np.ndarray] = {k: np.asarray(arrays[k], dtype=FIELDS[k][1])[order] for k in FIELDS}
        anchor = np.asarray(anchor, dtype=np.float64).reshape(3)
        encoded = _encode(a, anchor) if float16 else None
        if encoded is None:
            return cls(a, anchor=anchor, float16=False)
        return cls(encoded, anchor=anchor, float16=True)

    def replaced(self, rows: np.ndarray, arrays: dict[str, np.ndarray], new: dict[str, np.ndarray]) -> CompactGaussians:
        """These Gaussians with ``rows`` replaced by ``arrays`` and ``new`` appended (full-precision arrays);
        only those are encoded, and rows are re-sorted by x centre."""
        if self.float16:
            a = _encode({k: np.asarray(arrays[k], dtype=FIELDS[k][1]) for k in FIELDS}, self.anchor)
            b = _encode({k: np.asarray(new[k], dtype=FIELDS[k][1]) for k in FIELDS}, self.anchor)
            if a is None or b is None:  # beyond the int16 range of this anchor: re-encode all of it
                full = self.to_arrays()
                for k in FIELDS:
                    full[k][rows] = arrays[k]
                both = {k: np.concatenate([full[k], np.asarray(new[k], dtype=FIELDS[k][1])]) for k in FIELDS}
                return CompactGaussians.from_arrays(both, anchor=self.anchor, float16=True)
        else:
            a = {k: np.asarray(arrays[k], dtype=FIELDS[k][1]) for k in FIELDS}
            b = {k: np.asarray(new[k], dtype=FIELDS[k][1]) for k in FIELDS}
        old = self._load()
        out = {}
        for k, v in old.items():
            v = v.copy()
            v[rows] = a[k]
            out[k] = np.concatenate([v, b[k]])
        return CompactGaussians(out, anchor=self.anchor, float16=self.float16)

    def spliced(self, rows: np.ndarray, new: dict[str, np.ndarray]) -> CompactGaussians | None:
        """These Gaussians without ``rows``, with the full-precision ``new`` added: only those are encoded,
        the rest keep their encoded values exactly; rows re-sorted by x centre. None when ``new`` lies beyond
        the int16 range of this anchor (the caller re-encodes all of it)."""
        keep = np.ones(self.n, dtype=bool)
        keep[rows] = False
        b: dict[str, np.ndarray] = {k: np.asarray(new[k], dtype=FIELDS[k][1]) for k in FIELDS}
        if self.float16:
            enc = _encode(b, self.anchor)
            if enc is None:
                return None
            b = enc
        old = self._load()
        return CompactGaussians(
            {k: np.concatenate([v[keep], b[k]]) for k, v in old.items()}, anchor=self.anchor, float16=self.float16
        )

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Full-precision field arrays (as ``GaussianStore.arrays``)."""
        a = self._load()
        if not self.float16:
            return {k: np.asarray(v, dtype=FIELDS[k][1]) for k, v in a.items()}
        return self._decode(a)

    def decode_fields(self, names: tuple[str, ...], rows: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Full-precision arrays of some fields only (e.g. what free-space evidence reads), of all rows or
        of ``rows``."""
        a = self._load()
        pick = (lambda v: v) if rows is None else (lambda v: v[rows])
        if not self.float16:
            return {k: np.asarray(pick(a[k]), dtype=FIELDS[k][1]) for k in names}
        extra = ("share",) if "prob" in names else ()
        return self._decode({k: pick(a[k]) for k in (*names, *extra)})

    def rows_in(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Indices of the Gaussians whose centre lies in [lo, hi] (compared in int16 steps: nothing decoded)."""
        mu = self._load()["mu"]
        if self.float16:
            lo = np.floor((np.asarray(lo, float) - self.anchor) / MU_STEP)
            hi = np.ceil((np.asarray(hi, float) - self.anchor) / MU_STEP)
        return np.flatnonzero(in_box(mu, lo, hi))

    def _decode(self, a: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
        out = {}
        for k, v in a.items():
            if k == "share":
                continue
            if k == "prob":
                p = v.astype(np.float32)
                s = p.sum(axis=1, keepdims=True)
                share = (a["share"].astype(np.float32) / np.float32(SHARE_SCALE))[:, None]
                out[k] = np.where(s > 0, p / np.maximum(s, 1e-12) * share, np.float32(0.0)).astype(np.float32)
            elif k == "mu":
                out[k] = (v.astype(np.float64) * MU_STEP + self.anchor).astype(np.float32)
            elif k == "cov":
                out[k] = v.astype(np.float32) * np.float32(COV_SCALE)
            else:
                out[k] = v.astype(FIELDS[k][1])
        return out

    def select(self, lo: np.ndarray, hi: np.ndarray, fields: tuple[str, ...] | None = None) -> dict[str, np.ndarray]:
        """Full-precision arrays (``fields``, default all) of the Gaussians whose centre lies in [lo, hi];
        only those are decoded."""
        return self.decode_fields(fields or tuple(FIELDS), self.rows_in(lo, hi))

    def update_evidence(self, logodds: np.ndarray, free_count: np.ndarray, rows: np.ndarray | None = None) -> None:
        """Replace log-odds and free-space counts (free-space evidence on an inactive submap) of all rows or
        of ``rows``, re-encoded."""
        a = self._load()
        at = slice(None) if rows is None else rows
        lo, fc = a["logodds"].copy(), a["free_count"].copy()
        if self.float16:
            lo[at] = np.asarray(logodds).astype(np.float16)
            fc[at] = np.minimum(free_count, 255).astype(np.uint8)
        else:
            lo[at] = np.asarray(logodds, dtype=FIELDS["logodds"][1])
            fc[at] = np.asarray(free_count, dtype=FIELDS["free_count"][1])
        a["logodds"], a["free_count"] = lo, fc
        self._arrays = a

    def splat_box(
        self,
        bbox_min: np.ndarray,
        shape: tuple[int, int, int],
        resolution: float,
        cfg: CoreConfig,
        sums: BoxSums,
    ) -> None:
        """Add these Gaussians into the dense sums of a box grid (``core.query.box_sums``), read in place."""
        if self.n == 0:
            return
        if self.float16:
            splat_compact(
                self._load(), anchor=self.anchor, mu_step=MU_STEP, cov_scale=COV_SCALE, share_scale=SHARE_SCALE,
                max_sigma=self.max_sigma, bbox_min=bbox_min, shape=shape, resolution=resolution,
                cutoff=cfg.query_cutoff, sums=sums,
            )  # fmt: skip
            return
        lo = np.asarray(bbox_min, np.float64).reshape(3)
        reach = cfg.query_cutoff * self.max_sigma + resolution
        part = self.select(lo - reach, lo + np.asarray(shape) * resolution + reach, _SPLAT_FIELDS)
        accumulate_box_sums(_SplatArrays(**part), lo, shape, resolution, cfg, sums)

    def to_store(self, cell_size: float) -> GaussianStore:
        """A live GaussianStore (hash rebuilt)."""
        return GaussianStore.from_arrays(self.to_arrays(), cell_size=cell_size)

    def centres(self) -> np.ndarray:
        """(n, 3) float64 centres (decoded without the other fields)."""
        mu = self._load()["mu"]
        return mu.astype(np.float64) * MU_STEP + self.anchor if self.float16 else mu.astype(np.float64)

    def centre_bounds(self) -> tuple[np.ndarray, np.ndarray] | None:
        """(3,) float64 min and max corners of the centres (from the stored arrays: nothing decoded), None
        when empty."""
        if self.n == 0:
            return None
        mu = self._load()["mu"]
        lo, hi = mu.min(axis=0).astype(np.float64), mu.max(axis=0).astype(np.float64)
        if self.float16:
            return lo * MU_STEP + self.anchor, hi * MU_STEP + self.anchor
        return lo, hi

    def logodds(self) -> np.ndarray:
        return self._load()["logodds"].astype(np.float32)

    # ------------------------------------------------------------------ disk
    @property
    def offloaded(self) -> bool:
        return self._arrays is None

    def offload(self, path: Path) -> None:
        """Write the arrays to ``path`` (.npz) and drop them from RAM."""
        if self._arrays is None:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "wb") as fh:
            np.savez(fh, **self._arrays)  # type: ignore[arg-type]  # field names only: none is allow_pickle (a bool)
        self.path = path
        self._arrays = None

    def _load(self) -> dict[str, np.ndarray]:
        if self._arrays is not None:
            return self._arrays
        try:
            with np.load(self.path, allow_pickle=False) as z:  # type: ignore[arg-type]  # offload sets path whenever it drops _arrays
                return {k: z[k] for k in z.files}
        except (OSError, ValueError) as exc:
            raise MapFormatError(f"{self.path}: cannot page in an offloaded submap: {exc}") from exc

    def page_in(self) -> None:
        """Bring offloaded arrays back into RAM."""
        if self._arrays is None:
            self._arrays = self._load()

    def arrays(self) -> dict[str, np.ndarray]:
        """The stored (possibly compact) arrays, paging in if needed (for saving)."""
        return self._load()

    def memory_bytes(self) -> int:
        """Bytes resident in RAM (0 when offloaded)."""
        if self._arrays is None:
            return 0
        return int(sum(v.nbytes for v in self._arrays.values()))


def _encode(a: dict[str, np.ndarray], anchor: np.ndarray) -> dict[str, np.ndarray] | None:
    """The float16 encoding of full-precision arrays relative to ``anchor``; None when a centre is farther
    than int16 steps reach (±32 m)."""
    rel = np.round((a["mu"].astype(np.float64) - anchor) / MU_STEP)
    if len(rel) and np.abs(rel).max() > 32767:
        return None
    prob = a["prob"]
    pmax = np.maximum(prob.max(axis=1, keepdims=True), 1e-12) if len(prob) else prob
    share = prob.astype(np.float64).sum(axis=1)
    return {
        "mu": rel.astype(np.int16),
        "cov": (a["cov"] / COV_SCALE).astype(np.float16),
        "logodds": a["logodds"].astype(np.float16),
        # Scaled to the row maximum so the dominant class keeps full resolution.
        "prob": np.round(prob / pmax * 255.0).astype(np.uint8),
        "share": np.round(np.clip(share, 0.0, 1.0) * SHARE_SCALE).astype(np.uint8),
        "weight": a["weight"].astype(np.float16),
        "count": np.minimum(a["count"], 65535).astype(np.uint16),
        "free_count": np.minimum(a["free_count"], 255).astype(np.uint8),
        # float64: a float32 stamp is 128 s coarse at ROS epoch times.
        "stamp": a["stamp"].astype(np.float64),
    }


_SPLAT_FIELDS = ("mu", "cov", "logodds", "prob")


class _SplatArrays:
    """The fields ``core.query.accumulate_box_sums`` reads (it splats without the hash), nothing else."""

    def __init__(self, mu: np.ndarray, cov: np.ndarray, logodds: np.ndarray, prob: np.ndarray) -> None:
        self.mu, self.cov, self.logodds, self.prob = mu, cov, logodds, prob
        self.n = len(mu)
        self.prec = precisions(cov)


class CompactFree:
    """The free-space voxels of one inactive submap: sorted keys (binary search instead of a hash).

    18 bytes per voxel (key, saturated ray count, 4x4x4 sub-cell mask) instead of a hash table's slots.

    Args:
        keys: Packed cell keys of ``FreeSpaceCache`` (any order).
        counts: Ray counts.
        masks: Sub-cell bit masks.
        voxel: Voxel size (m).
    """

    def __init__(self, keys: np.ndarray, counts: np.ndarray, masks: np.ndarray, *, voxel: float) -> None:
        order = np.argsort(keys, kind="stable")
        self.keys = np.asarray(keys, dtype=np.int64)[order]
        self.counts = np.minimum(np.asarray(counts)[order], 65535).astype(np.uint16)
        self.masks = np.asarray(masks, dtype=np.int64)[order]
        self.voxel = float(voxel)

    def __len__(self) -> int:
        return len(self.keys)

    def ijk(self, min_count: int = 1) -> np.ndarray:
        """(M, 3) int64 indices of the voxels with at least ``min_count`` rays."""
        return unpack_keys(self.keys[self.counts >= min_count])

    def rasterize(
        self, bbox_min: np.ndarray, shape: tuple[int, int, int], resolution: float, *, min_count: int, out: np.ndarray
    ) -> None:
        """OR the free cells of these voxels into the flat bool grid ``out`` (see ``rasterize_free``)."""
        rasterize_free(
            self.keys, self.counts, self.masks, voxel=self.voxel, bbox_min=bbox_min, shape=shape,
            resolution=resolution, min_count=min_count, out=out, sorted_keys=True,
        )  # fmt: skip

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Arrays in the form of ``FreeSpaceCache.arrays``."""
        return {"keys": self.keys, "counts": self.counts.astype(np.int64), "masks": self.masks}

    def is_free(self, points: np.ndarray, *, min_count: int = 1) -> np.ndarray:
        """Same answer as ``FreeSpaceCache.is_free`` on these voxels."""
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        out = np.zeros(len(pts), dtype=bool)
        if len(self.keys) == 0 or len(pts) == 0:
            return out
        f = pts * (1.0 / self.voxel)  # as FreeSpaceCache does: same rounding on sub-cell boundaries
        ijk = np.floor(f).astype(np.int64)
        sub = np.minimum(((f - ijk) * 4.0).astype(np.int64), 3)
        key = pack_keys(ijk)
        pos = np.minimum(np.searchsorted(self.keys, key), len(self.keys) - 1)
        hit = (self.keys[pos] == key) & (self.counts[pos] >= min_count)
        bit = sub[:, 0] * 16 + sub[:, 1] * 4 + sub[:, 2]
        out[hit] = ((self.masks[pos[hit]] >> bit[hit]) & 1) == 1
        return out

    def memory_bytes(self) -> int:
        return int(self.keys.nbytes + self.counts.nbytes + self.masks.nbytes)
