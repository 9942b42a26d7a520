"""Free-space evidence (Appendix B.2): the sparse free-space cache R_free and negative log-odds for Gaussians.

Projective formulation, chosen because its cost is one projection per memory Gaussian instead of a march per
ray through the Gaussians: every memory Gaussian j in front of the camera is projected into the depth
image; over the pixels its footprint covers (up to ``free_window`` px) the smallest valid measured depth D
is taken, so that a Gaussian near a depth edge counts as hit when any of its pixels sees it. With s_j the
Gaussian's std-dev along the viewing ray and s_m the measurement's sigma_par, the overlap of its support
with the visible free segment [0, D - k max(s_m, s_j)] is beta = Phi((D - k max(s_m, s_j) - z_j) / s_j)
(k = ``free_margin``), so a Gaussian centred at the hit gets beta <= Phi(-k) however wide it is along the ray.
Gaussians behind the hit get beta ~ 0 and are untouched; updates with beta < ``free_min_beta`` are dropped.
Then l_j -= beta Delta l_free (clamped) and the Gaussian's free-contradiction count goes up.

The cache is a hash of coarse voxels (``free_voxel``), each with a view count and a 4x4x4 bit mask of free
sub-cells; it is never a dense tensor. Each image marks the sub-cells it proves free by projection
(``core.free_carve``): a sub-cell is free when all of it lies in front of D - k s_m over every pixel it
covers (k = ``free_carve_margin``, s_m the measurement's own noise, not raised to ``min_sigma_par``), so a
marked sub-cell lies before the hit, and every such sub-cell of the frustum is marked whatever its distance.
A query point is FREE only where its sub-cell is marked and its voxel was marked by at least
``free_min_count`` views; everything never seen through, in particular space behind a first hit, stays
UNKNOWN.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.core.evidence import clean_depth, measurement_noise
from gem_occ_ros.core.free_carve import carve_frame, free_limit_pyramid, merge_masks
from gem_occ_ros.core.free_raster import rasterize_free
from gem_occ_ros.core.spatial_hash import EMPTY_KEY, cell_key, find_slot, grow_table, insert_slot, new_table
from gem_occ_ros.core.store_views import FreeBetaRows
from gem_occ_ros.types import LocalEvidence

__all__ = ["FreeSpaceCache", "apply_free_beta", "free_space_beta"]

_SQRT1_2 = 1.0 / math.sqrt(2.0)


@nb.njit(cache=True, parallel=True, nogil=True)
def _beta_kernel(
    mu: np.ndarray, cov: np.ndarray, depth: np.ndarray, sig: np.ndarray, K: np.ndarray, R_cw: np.ndarray,
    t_cw: np.ndarray, cam: np.ndarray, k_margin: float, window: int, beta: np.ndarray,
) -> None:  # fmt: skip
    n = mu.shape[0]
    h, w = depth.shape
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    f = 0.5 * (fx + fy)
    for j in nb.prange(n):
        x = R_cw[2, 0] * mu[j, 0] + R_cw[2, 1] * mu[j, 1] + R_cw[2, 2] * mu[j, 2] + t_cw[2]
        if x <= 1e-3:
            continue
        px = R_cw[0, 0] * mu[j, 0] + R_cw[0, 1] * mu[j, 1] + R_cw[0, 2] * mu[j, 2] + t_cw[0]
        py = R_cw[1, 0] * mu[j, 0] + R_cw[1, 1] * mu[j, 1] + R_cw[1, 2] * mu[j, 2] + t_cw[1]
        iu = int(np.floor(fx * px / x + cx + 0.5))
        iv = int(np.floor(fy * py / x + cy + 0.5))
        if iu < 0 or iv < 0 or iu >= w or iv >= h:
            continue
        # Viewing ray in the world and the Gaussian's spread along and across it.
        rx = mu[j, 0] - cam[0]
        ry = mu[j, 1] - cam[1]
        rz = mu[j, 2] - cam[2]
        rn = math.sqrt(rx * rx + ry * ry + rz * rz)
        rx /= rn
        ry /= rn
        rz /= rn
        c = cov[j]
        s_ray2 = (
            c[0] * rx * rx + c[3] * ry * ry + c[5] * rz * rz + 2.0 * (c[1] * rx * ry + c[2] * rx * rz + c[4] * ry * rz)
        )
        s_ray = math.sqrt(max(s_ray2, 1e-12))
        s_perp = math.sqrt(max(0.5 * (c[0] + c[3] + c[5] - s_ray2), 0.0))
        rad = min(window, int(2.0 * s_perp * f / x))
        dmin = 1e30
        smin = 0.0
        for v in range(max(iv - rad, 0), min(iv + rad + 1, h)):
            for u in range(max(iu - rad, 0), min(iu + rad + 1, w)):
                d = depth[v, u]
                if d > 0.0 and d < dmin:
                    dmin = d
                    smin = sig[v, u]
        if dmin >= 1e30:
            continue
        # z-depth of the Gaussian vs the measured z-depth; s_ray converted from range to z units.
        zr = x / rn
        s_z = s_ray * zr
        # The segment ends k sigma before the hit, sigma the wider of the measurement's and the Gaussian's own
        # spread along the ray: a Gaussian centred at the hit keeps beta <= Phi(-k) whatever its shape.
        arg = (dmin - k_margin * max(smin, s_z) - x) / s_z
        b = 0.5 * math.erfc(-arg * _SQRT1_2)
        if b > beta[j]:
            beta[j] = b


def free_space_beta(
    store: FreeBetaRows,
    ev: LocalEvidence,
    cfg: CoreConfig,
    *,
    beta: np.ndarray | None = None,
    cleaned: tuple[np.ndarray, np.ndarray] | None = None,
) -> np.ndarray:
    """Overlap beta (n,) of each memory Gaussian with the free segment of ``ev``'s rays (max into ``beta``).

    ``cleaned`` reuses ``evidence.clean_depth(ev, cfg)``.
    """
    if beta is None:
        beta = np.zeros(store.n, dtype=np.float64)
    if store.n == 0:
        return beta
    depth, sig = cleaned if cleaned is not None else clean_depth(ev, cfg)
    T = np.asarray(ev.T_world_cam, dtype=np.float64)
    R_cw = T[:3, :3].T.copy()
    t_cw = -R_cw @ T[:3, 3]
    _beta_kernel(
        store.mu, store.cov, depth, sig, np.asarray(ev.K, dtype=np.float64), R_cw, t_cw, T[:3, 3].copy(),
        float(cfg.free_margin), int(cfg.free_window), beta,
    )  # fmt: skip
    return beta


@nb.njit(cache=True, parallel=True, nogil=True)
def _apply_beta(
    beta: np.ndarray, logodds: np.ndarray, free_count: np.ndarray, min_beta: float, dl_free: float, lmin: float
) -> np.ndarray:
    n = beta.shape[0]
    hits = np.zeros(n, dtype=np.bool_)
    for j in nb.prange(n):
        b = beta[j]
        if b >= min_beta:
            logodds[j] = max(logodds[j] - b * dl_free, lmin)
            if free_count[j] < 65535:
                free_count[j] += 1
            hits[j] = True
    return hits


def apply_free_beta(store: FreeBetaRows, beta: np.ndarray, cfg: CoreConfig) -> int:
    """l -= beta Delta l_free (clamped at logodds_min) where beta >= free_min_beta; returns how many changed."""
    if store.n == 0:
        return 0
    hits = _apply_beta(beta, store.logodds, store.free_count, cfg.free_min_beta, cfg.dl_free, cfg.logodds_min)
    return int(hits.sum())


# ---------------------------------------------------------------------------------------- the free cache


@nb.njit(cache=True, parallel=True, nogil=True)
def _lookup(
    points: np.ndarray, keys: np.ndarray, counts: np.ndarray, masks: np.ndarray, vox: float, min_count: int
) -> np.ndarray:
    n = points.shape[0]
    out = np.zeros(n, dtype=np.bool_)
    inv_vox = 1.0 / vox
    for i in nb.prange(n):
        fxv = points[i, 0] * inv_vox
        fyv = points[i, 1] * inv_vox
        fzv = points[i, 2] * inv_vox
        ix = int(np.floor(fxv))
        iy = int(np.floor(fyv))
        iz = int(np.floor(fzv))
        s = find_slot(keys, cell_key(ix, iy, iz))
        if s < 0 or counts[s] < min_count:
            continue
        bx = min(int((fxv - ix) * 4.0), 3)
        by = min(int((fyv - iy) * 4.0), 3)
        bz = min(int((fzv - iz) * 4.0), 3)
        out[i] = (masks[s] >> np.int64(bx * 16 + by * 4 + bz)) & np.int64(1) == 1
    return out


class FreeSpaceCache:
    """Sparse free-space cache R_free: hashed coarse voxels with view counts and 4x4x4 free sub-cell masks.

    Self-contained like GaussianStore, so a submap can own one.

    Args:
        voxel: Coarse voxel size (m).
    """

    def __init__(self, voxel: float = 0.1) -> None:
        self.voxel = float(voxel)
        self.clear()

    def clear(self) -> None:
        """Forget all free space."""
        self._keys = new_table(1024)
        self._vals = np.zeros((self._keys.shape[0], 2), dtype=np.int64)  # (count, mask)
        self.used = 0

    def __len__(self) -> int:
        return self.used

    def integrate(
        self, ev: LocalEvidence, cfg: CoreConfig, *, cleaned: tuple[np.ndarray, np.ndarray] | None = None
    ) -> int:
        """Mark the sub-cells ``ev`` proves free (``core.free_carve``); returns how many voxels it marked."""
        depth = cleaned[0] if cleaned is not None else clean_depth(ev, cfg)[0]
        # The measurement's own noise: min_sigma_par bounds the Gaussians' support, and a margin raised to it
        # would leave the cells next to every surface UNKNOWN on precise depth.
        pyramid = free_limit_pyramid(depth, measurement_noise(ev, cfg, depth), float(cfg.free_carve_margin))
        marked = 0
        for masks, v0 in carve_frame(pyramid, ev.K, ev.T_world_cam, voxel=self.voxel):
            self._keys, self._vals = grow_table(self._keys, self._vals, self.used, int(np.count_nonzero(masks)))
            # Column views: the kernel writes through them into the table.
            self.used, m = merge_masks(masks, v0, self._keys, self._vals[:, 0], self._vals[:, 1], self.used)
            marked += m
        return int(marked)

    def is_free(self, points: np.ndarray, *, min_count: int = 1) -> np.ndarray:
        """(N,) bool: the point's sub-cell is marked free and its voxel was marked by >= ``min_count`` views."""
        pts = np.ascontiguousarray(points, dtype=np.float64).reshape(-1, 3)
        if self.used == 0 or pts.shape[0] == 0:
            return np.zeros(pts.shape[0], dtype=bool)
        return _lookup(pts, self._keys, self._vals[:, 0], self._vals[:, 1], self.voxel, int(min_count))

    def rasterize(
        self, bbox_min: np.ndarray, shape: tuple[int, int, int], resolution: float, *, min_count: int, out: np.ndarray
    ) -> None:
        """OR the cells of a box grid whose centre ``is_free`` into the flat bool grid ``out``
        (``core.free_raster.rasterize_free`` over the table)."""
        if self.used:
            rasterize_free(
                self._keys, self._vals[:, 0], self._vals[:, 1], voxel=self.voxel, bbox_min=bbox_min, shape=shape,
                resolution=resolution, min_count=min_count, out=out,
            )  # fmt: skip

    # ------------------------------------------------------------------ partitioning and persistence
    def arrays(self) -> dict[str, np.ndarray]:
        """Occupied entries only: keys (M,) int64, counts (M,) int64, masks (M,) int64 (table order)."""
        keys, counts, masks = _occupied_entries(self._keys, self._vals)
        return {"keys": keys, "counts": counts, "masks": masks}

    def table_keys(self) -> np.ndarray:
        """The key of every table slot (``EMPTY_KEY`` where empty), a read-only view: a scan that picks
        slots (``entries``) without extracting every voxel first."""
        view = self._keys.view()
        view.flags.writeable = False
        return view

    def entries(self, slots: np.ndarray) -> dict[str, np.ndarray]:
        """``arrays`` of the voxels in table ``slots`` (from ``table_keys``) only."""
        return {"keys": self._keys[slots], "counts": self._vals[slots, 0], "masks": self._vals[slots, 1]}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], *, voxel: float) -> FreeSpaceCache:
        """Inverse of ``arrays``; the table is sized for these voxels (at most half full), without the
        growth slack of incremental inserts."""
        cache = cls(voxel)
        keys = np.asarray(arrays["keys"], dtype=np.int64)
        vals = np.stack([np.asarray(arrays["counts"], np.int64), np.asarray(arrays["masks"], np.int64)], axis=1)
        cache._keys = new_table(2 * len(keys))
        cache._vals = np.zeros((cache._keys.shape[0], 2), dtype=np.int64)
        cache._insert(keys, vals)
        return cache

    def extend(self, other: FreeSpaceCache) -> None:
        """Union with ``other`` (same voxel size): counts add, masks OR."""
        if other.voxel != self.voxel:
            raise ValueError("FreeSpaceCache.extend: voxel sizes differ")
        self.extend_arrays(other.arrays())

    def extend_arrays(self, arrays: dict[str, np.ndarray]) -> None:
        """Union with voxels given as ``arrays`` gives them (keys, counts, masks): counts add, masks OR."""
        vals = np.stack([np.asarray(arrays["counts"], np.int64), np.asarray(arrays["masks"], np.int64)], axis=1)
        self._insert(np.asarray(arrays["keys"], dtype=np.int64), vals)

    def remove(self, keys: np.ndarray) -> int:
        """Forget the voxels with packed ``keys`` (absent ones ignored); returns how many were held.

        O(removed): each voxel's slot is emptied and the entries probed past it re-placed; a table left
        under 1/4 full is re-hashed to the size ``from_arrays`` gives.
        """
        gone = int(_delete_entries(self._keys, self._vals, np.asarray(keys, dtype=np.int64)))
        self.used -= gone
        if self._keys.shape[0] > 1024 and 4 * self.used < self._keys.shape[0]:
            a = self.arrays()
            self._keys = new_table(2 * max(self.used, 512))
            self._vals = np.zeros((self._keys.shape[0], 2), dtype=np.int64)
            self.used = 0
            self._insert(a["keys"], np.stack([a["counts"], a["masks"]], axis=1))
        return gone

    def _insert(self, keys: np.ndarray, vals: np.ndarray) -> None:
        self._keys, self._vals = grow_table(self._keys, self._vals, self.used, int(keys.size))
        self.used = int(_merge_entries(self._keys, self._vals, keys, vals, self.used))

    def memory_bytes(self) -> int:
        """Bytes of the table (keys and values, all slots)."""
        return int(self._keys.nbytes + self._vals.nbytes)


@nb.njit(cache=True, nogil=True)
def _occupied_entries(keys: np.ndarray, vals: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    # Two passes over the table (a boolean mask and three fancy-index copies took 10x longer).
    used = 0
    for s in range(keys.shape[0]):
        if keys[s] != EMPTY_KEY:
            used += 1
    out_k = np.empty(used, dtype=np.int64)
    out_c = np.empty(used, dtype=np.int64)
    out_m = np.empty(used, dtype=np.int64)
    n = 0
    for s in range(keys.shape[0]):
        if keys[s] != EMPTY_KEY:
            out_k[n] = keys[s]
            out_c[n] = vals[s, 0]
            out_m[n] = vals[s, 1]
            n += 1
    return out_k, out_c, out_m


@nb.njit(cache=True, nogil=True)
def _merge_entries(keys: np.ndarray, vals: np.ndarray, new_keys: np.ndarray, new_vals: np.ndarray, used: int) -> int:
    for i in range(new_keys.shape[0]):
        s, new = insert_slot(keys, new_keys[i])
        if new:
            used += 1
        vals[s, 0] += new_vals[i, 0]
        vals[s, 1] |= new_vals[i, 1]
    return used


@nb.njit(cache=True, nogil=True)
def _delete_entries(keys: np.ndarray, vals: np.ndarray, gone: np.ndarray) -> int:
    # Linear probing without tombstones: after a slot is emptied, every entry of the run after it is taken
    # out and inserted again, so none is left behind a hole its probe would stop at.
    mask = keys.shape[0] - 1
    removed = 0
    for t in range(gone.shape[0]):
        s = find_slot(keys, gone[t])
        if s < 0:
            continue
        keys[s] = EMPTY_KEY
        vals[s, 0] = 0
        vals[s, 1] = 0
        removed += 1
        j = (s + 1) & mask
        while keys[j] != EMPTY_KEY:
            k, c, m = keys[j], vals[j, 0], vals[j, 1]
            keys[j] = EMPTY_KEY
            vals[j, 0] = 0
            vals[j, 1] = 0
            i, _ = insert_slot(keys, k)
            vals[i, 0] = c
            vals[i, 1] = m
            j = (j + 1) & mask
    return removed
