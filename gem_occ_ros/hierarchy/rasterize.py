"""Dense box queries of the hierarchy's parts, read in place: free-space voxels and compact Gaussians.

Free space: a free-cache voxel holds a 4x4x4 bit mask of sub-cells crossed by free rays; a query cell is
FREE when its centre lies in a marked sub-cell of a voxel with enough rays (``FreeSpaceCache.is_free``).
Scattering each marked sub-cell onto the cell centres it contains costs O(voxels in the box x 64) instead
of a hash lookup per cell, and the voxels never need to be in one table: the active cache and every
inactive submap's sorted compact voxels (an x-range of them found by binary search) are rasterized one
after the other into the same grid.

Gaussians: an inactive submap's compact arrays (int16 centres sorted by x, float16 covariances, uint8
class distributions) are splatted without decoding them into a store first. Each x-slab of the box binary
searches the centres that can reach it and decodes those one at a time with the arithmetic of
``CompactGaussians.to_arrays`` (so dense and point queries see the same Gaussians); the per-cell work is
``core.query.splat_gaussian``, the one copy every splat kernel shares.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from gem_occ_ros.core.gaussian_math import inv6
from gem_occ_ros.core.query import reach_cells, splat_gaussian, splat_slabs
from gem_occ_ros.core.spatial_hash import cell_key, unpack_key

__all__ = ["HALF_TO_FLOAT32", "rasterize_free", "splat_compact"]

HALF_TO_FLOAT32 = np.arange(1 << 16, dtype=np.uint16).view(np.float16).astype(np.float32)
"""float32 value of every float16 bit pattern (numba reads float16 arrays as uint16 through this table)."""


@nb.njit(cache=True)
def _raster(keys, counts, masks, start, stop, min_count, vox, lo, res, nx, ny, nz, out):
    inv = 1.0 / vox
    # Voxel index range that can hold a cell centre of the grid (one voxel of slack each side).
    vx0 = int(np.floor((lo[0] + 0.5 * res) * inv)) - 1
    vx1 = int(np.floor((lo[0] + (nx - 0.5) * res) * inv)) + 1
    vy0 = int(np.floor((lo[1] + 0.5 * res) * inv)) - 1
    vy1 = int(np.floor((lo[1] + (ny - 0.5) * res) * inv)) + 1
    vz0 = int(np.floor((lo[2] + 0.5 * res) * inv)) - 1
    vz1 = int(np.floor((lo[2] + (nz - 0.5) * res) * inv)) + 1
    for v in range(start, stop):
        key = keys[v]
        if key < 0 or counts[v] < min_count or masks[v] == 0:
            continue
        ix, iy, iz = unpack_key(key)
        if ix < vx0 or ix > vx1 or iy < vy0 or iy > vy1 or iz < vz0 or iz > vz1:
            continue
        m = masks[v]
        # Candidate cells around the voxel (one cell of slack); each is then tested with the very
        # arithmetic of FreeSpaceCache.is_free on its centre lo + (i + 0.5) res (as core.query.box_centres
        # computes it), so that cells on sub-cell boundaries fall on the same side as a point lookup.
        i0 = max(int(np.floor((ix * vox - lo[0]) / res - 0.5)), 0)
        i1 = min(int(np.ceil(((ix + 1) * vox - lo[0]) / res - 0.5)) + 1, nx)
        j0 = max(int(np.floor((iy * vox - lo[1]) / res - 0.5)), 0)
        j1 = min(int(np.ceil(((iy + 1) * vox - lo[1]) / res - 0.5)) + 1, ny)
        k0 = max(int(np.floor((iz * vox - lo[2]) / res - 0.5)), 0)
        k1 = min(int(np.ceil(((iz + 1) * vox - lo[2]) / res - 0.5)) + 1, nz)
        for i in range(i0, i1):
            fx = (lo[0] + (i + 0.5) * res) * inv
            if int(np.floor(fx)) != ix:
                continue
            bx = min(int((fx - ix) * 4.0), 3)
            for j in range(j0, j1):
                fy = (lo[1] + (j + 0.5) * res) * inv
                if int(np.floor(fy)) != iy:
                    continue
                by = min(int((fy - iy) * 4.0), 3)
                for k in range(k0, k1):
                    fz = (lo[2] + (k + 0.5) * res) * inv
                    if int(np.floor(fz)) != iz:
                        continue
                    bz = min(int((fz - iz) * 4.0), 3)
                    if (m >> np.int64(bx * 16 + by * 4 + bz)) & np.int64(1):
                        out[(i * ny + j) * nz + k] = True


def rasterize_free(
    keys: np.ndarray,
    counts: np.ndarray,
    masks: np.ndarray,
    *,
    voxel: float,
    bbox_min: np.ndarray,
    shape: tuple[int, int, int],
    resolution: float,
    min_count: int,
    out: np.ndarray,
    sorted_keys: bool = False,
) -> None:
    """OR the free cells of one set of free voxels into ``out``, the flat (i*ny + j)*nz + k bool grid of
    cells ``bbox_min + (i, j, k) + 0.5`` times ``resolution``.

    Args:
        keys: Packed ``spatial_hash.cell_key`` keys; empty hash slots (negative) are skipped, so a
            ``FreeSpaceCache`` table can be passed as it is.
        counts: Ray counts (same length).
        masks: Sub-cell bit masks (same length).
        voxel: Their voxel size (m).
        bbox_min: (3,) minimum corner of the grid.
        shape: Its shape.
        resolution: Cell size (m).
        min_count: Rays a voxel needs (``free_min_count``).
        out: Flat bool grid, updated in place.
        sorted_keys: ``keys`` are sorted (``CompactFree``): only the x-range of the grid is visited.
    """
    n = len(keys)
    if n == 0:
        return
    lo = np.asarray(bbox_min, dtype=np.float64).reshape(3)
    res = float(resolution)
    nx, ny, nz = (int(v) for v in shape)
    start, stop = 0, n
    if sorted_keys:
        # x is the key's most significant field: voxels of the x-range [a, b] are one run of sorted keys.
        a = int(np.floor((lo[0] + 0.5 * res) / voxel)) - 1
        b = int(np.floor((lo[0] + (nx - 0.5) * res) / voxel)) + 1
        # cell_key(x, -2^20, -2^20) is the smallest key of x-column x.
        low = -(1 << 20)
        start, stop = (int(v) for v in np.searchsorted(keys, [cell_key(a, low, low), cell_key(b + 1, low, low)]))
        if start >= stop:
            return
    _raster(keys, counts, masks, start, stop, int(min_count), float(voxel), lo, res, nx, ny, nz, out)


@nb.njit(cache=True)
def _first_at_least(qx, v):
    lo, hi = 0, qx.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if qx[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@nb.njit(cache=True, parallel=True)
def _splat_compact(q, cov_h, lo_h, prob8, half, anchor, mu_step, cov_scale, max_ex, bmin, res, i_first, i_last, ny,
                   nz, cutoff, n_slabs, logp, wsum, sem):  # fmt: skip
    cutoff2 = cutoff * cutoff
    n_c = prob8.shape[1]
    slab = (i_last - i_first + n_slabs - 1) // n_slabs
    qx = q[:, 0]
    for t in nb.prange(n_slabs):
        i_lo = i_first + t * slab
        i_hi = min(i_last, i_lo + slab)
        if i_lo >= i_hi:
            continue
        # Centres (int16 steps) that can reach a cell centre of this slab.
        x0 = (bmin[0] + (i_lo + 0.5) * res - max_ex - anchor[0]) / mu_step
        x1 = (bmin[0] + (i_hi - 0.5) * res + max_ex - anchor[0]) / mu_step
        g = _first_at_least(qx, int(np.floor(x0)) - 1)
        s_hi = int(np.ceil(x1)) + 1
        prob = np.empty(n_c, dtype=np.float32)
        while g < q.shape[0] and qx[g] <= s_hi:
            # Decoded as CompactGaussians.to_arrays decodes (float32 fields), then promoted as a store's are.
            mx = np.float32(np.float64(q[g, 0]) * mu_step + anchor[0])
            my = np.float32(np.float64(q[g, 1]) * mu_step + anchor[1])
            mz = np.float32(np.float64(q[g, 2]) * mu_step + anchor[2])
            c0 = half[cov_h[g, 0]] * cov_scale
            c3 = half[cov_h[g, 3]] * cov_scale
            c5 = half[cov_h[g, 5]] * cov_scale
            ex = cutoff * math.sqrt(max(c0, 0.0))
            ey = cutoff * math.sqrt(max(c3, 0.0))
            ez = cutoff * math.sqrt(max(c5, 0.0))
            p = inv6(
                np.float64(c0), np.float64(half[cov_h[g, 1]] * cov_scale), np.float64(half[cov_h[g, 2]] * cov_scale),
                np.float64(c3), np.float64(half[cov_h[g, 4]] * cov_scale), np.float64(c5),
            )  # fmt: skip
            pi_g = 1.0 / (1.0 + math.exp(-np.float64(half[lo_h[g]])))
            s = np.float32(0.0)
            for c in range(n_c):
                s += np.float32(prob8[g, c])
            for c in range(n_c):
                prob[c] = np.float32(prob8[g, c]) / s if s > 0 else np.float32(1.0 / n_c)
            splat_gaussian(mx, my, mz, ex, ey, ez, p, pi_g, prob, bmin, res, i_lo, i_hi, ny, nz, cutoff2, logp, wsum,
                           sem)  # fmt: skip
            g += 1


def splat_compact(
    arrays: dict[str, np.ndarray],
    *,
    anchor: np.ndarray,
    mu_step: float,
    cov_scale: float,
    max_sigma_x: float,
    bbox_min: np.ndarray,
    shape: tuple[int, int, int],
    resolution: float,
    cutoff: float,
    sums: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> None:
    """Add compact Gaussians (``CompactGaussians`` float16 encoding, centres sorted by x) into box sums.

    Args:
        arrays: ``mu`` (N, 3) int16, ``cov`` (N, 6) float16, ``logodds`` (N,) float16, ``prob`` (N, C) uint8.
        anchor: (3,) origin of the centres (m).
        mu_step: Metres per centre step.
        cov_scale: m^2 per covariance unit.
        max_sigma_x: Largest x standard deviation among them (m), bounds the slab search.
        bbox_min: (3,) minimum corner of the grid.
        shape: Its shape.
        resolution: Cell size (m).
        cutoff: ``query_cutoff`` (sigmas).
        sums: ``core.query.box_sums`` accumulators, updated in place.
    """
    q = arrays["mu"]
    if len(q) == 0:
        return
    nx, ny, nz = shape
    bmin = np.asarray(bbox_min, np.float64).reshape(3)
    anchor = np.asarray(anchor, np.float64).reshape(3)
    max_ex = float(cutoff * max_sigma_x)
    # Centres are sorted by x: the first and last bound the x cells these Gaussians reach, and the slabs
    # split only those (a submap meeting a corner of the box still keeps every thread busy).
    x0 = float(q[0, 0]) * mu_step + anchor[0] - max_ex
    x1 = float(q[-1, 0]) * mu_step + anchor[0] + max_ex
    first, last = reach_cells(x0 - mu_step, x1 + mu_step, bmin[0], float(resolution), nx)
    if first >= last:
        return
    _splat_compact(
        q, arrays["cov"].view(np.uint16), arrays["logodds"].view(np.uint16), arrays["prob"], HALF_TO_FLOAT32,
        anchor, float(mu_step), np.float32(cov_scale), max_ex, bmin, float(resolution), first, last, ny, nz,
        float(cutoff), splat_slabs(last - first), *sums,
    )  # fmt: skip
