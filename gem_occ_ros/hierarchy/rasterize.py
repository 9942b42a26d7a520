"""Dense box queries of the hierarchy's compact submaps, read in place (their free space is rasterized by
``core.free_raster``, one submap after the other into the same grid).

An inactive submap's compact arrays (int16 centres sorted by x, float16 covariances, uint8 class
distributions) are splatted without decoding them into a store first. Each x-slab of the box binary
searches the centres that can reach it and decodes those one at a time with the arithmetic of
``CompactGaussians.to_arrays`` (so dense and point queries see the same Gaussians); the per-cell work is
``core.query.splat_gaussian``, the one copy every splat kernel shares.
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

from gem_occ_ros.core.gaussian_math import inv6
from gem_occ_ros.core.query import BoxSums, cell_variance, reach_cells, splat_gaussian, splat_slabs

__all__ = ["HALF_TO_FLOAT32", "splat_compact"]

HALF_TO_FLOAT32 = np.arange(1 << 16, dtype=np.uint16).view(np.float16).astype(np.float32)
"""float32 value of every float16 bit pattern (numba reads float16 arrays as uint16 through this table)."""


@nb.njit(cache=True, nogil=True)
def _first_at_least(qx: np.ndarray, v: int) -> int:
    lo, hi = 0, qx.shape[0]
    while lo < hi:
        mid = (lo + hi) // 2
        if qx[mid] < v:
            lo = mid + 1
        else:
            hi = mid
    return lo


@nb.njit(cache=True, parallel=True, nogil=True)
def _splat_compact(
    q: np.ndarray, cov_h: np.ndarray, lo_h: np.ndarray, prob8: np.ndarray, share8: np.ndarray, share_scale: np.float32,
    half: np.ndarray, anchor: np.ndarray, mu_step: float, cov_scale: np.float32, max_ext: np.ndarray, bmin: np.ndarray,
    res: float, i_first: int, i_last: int, ny: int, nz: int, cutoff: float, n_slabs: int, logp: np.ndarray,
    wsum: np.ndarray, sem: np.ndarray, logp_c: np.ndarray,
) -> None:  # fmt: skip
    cutoff2 = cutoff * cutoff
    w = cell_variance(res)
    n_c = prob8.shape[1]
    slab = (i_last - i_first + n_slabs - 1) // n_slabs
    qx = q[:, 0]
    max_ex = max_ext[0]
    # y and z centre ranges (int16 steps) that can reach the grid: a Gaussian beside the box in y or z is
    # skipped before it is decoded (a submap's x-range often spans storeys and other rows of rooms).
    y_lo = int(np.floor((bmin[1] + 0.5 * res - max_ext[1] - anchor[1]) / mu_step)) - 1
    y_hi = int(np.ceil((bmin[1] + (ny - 0.5) * res + max_ext[1] - anchor[1]) / mu_step)) + 1
    z_lo = int(np.floor((bmin[2] + 0.5 * res - max_ext[2] - anchor[2]) / mu_step)) - 1
    z_hi = int(np.ceil((bmin[2] + (nz - 0.5) * res + max_ext[2] - anchor[2]) / mu_step)) + 1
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
            if q[g, 1] < y_lo or q[g, 1] > y_hi or q[g, 2] < z_lo or q[g, 2] > z_hi:
                g += 1
                continue
            # Decoded as CompactGaussians.to_arrays decodes (float32 fields), then promoted as a store's are.
            mx = np.float32(np.float64(q[g, 0]) * mu_step + anchor[0])
            my = np.float32(np.float64(q[g, 1]) * mu_step + anchor[1])
            mz = np.float32(np.float64(q[g, 2]) * mu_step + anchor[2])
            c0 = half[cov_h[g, 0]] * cov_scale
            c1 = np.float64(half[cov_h[g, 1]] * cov_scale)
            c2 = np.float64(half[cov_h[g, 2]] * cov_scale)
            c3 = half[cov_h[g, 3]] * cov_scale
            c4 = np.float64(half[cov_h[g, 4]] * cov_scale)
            c5 = half[cov_h[g, 5]] * cov_scale
            w0 = max(c0, 0.0) + w
            w3 = max(c3, 0.0) + w
            w5 = max(c5, 0.0) + w
            ex = cutoff * math.sqrt(w0)
            ey = cutoff * math.sqrt(w3)
            ez = cutoff * math.sqrt(w5)
            p = inv6(np.float64(c0), c1, c2, np.float64(c3), c4, np.float64(c5))
            pw = inv6(np.float64(w0), c1, c2, np.float64(w3), c4, np.float64(w5))
            pi_g = 1.0 / (1.0 + math.exp(-np.float64(half[lo_h[g]])))
            s = np.float32(0.0)
            for c in range(n_c):
                s += np.float32(prob8[g, c])
            sh = np.float32(share8[g]) / share_scale
            for c in range(n_c):
                prob[c] = np.float32(prob8[g, c]) / s * sh if s > 0 else np.float32(0.0)
            splat_gaussian(mx, my, mz, ex, ey, ez, p, pw, pi_g, prob, bmin, res, i_lo, i_hi, ny, nz, cutoff2, logp,
                           wsum, sem, logp_c)  # fmt: skip
            g += 1


def splat_compact(
    arrays: dict[str, np.ndarray],
    *,
    anchor: np.ndarray,
    mu_step: float,
    cov_scale: float,
    share_scale: float,
    max_sigma: np.ndarray,
    bbox_min: np.ndarray,
    shape: tuple[int, int, int],
    resolution: float,
    cutoff: float,
    sums: BoxSums,
) -> None:
    """Add compact Gaussians (``CompactGaussians`` float16 encoding, centres sorted by x) into box sums.

    Args:
        arrays: ``mu`` (N, 3) int16, ``cov`` (N, 6) float16, ``logodds`` (N,) float16, ``prob`` (N, C) uint8,
            ``share`` (N,) uint8 labelled share in units of 1 / ``share_scale``.
        anchor: (3,) origin of the centres (m).
        mu_step: Metres per centre step.
        cov_scale: m^2 per covariance unit.
        share_scale: uint8 units of a whole labelled share.
        max_sigma: (3,) largest standard deviation per axis among them (m), bounds the search.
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
    # Cutoff half-extents of the cell-widened covariances (see core.query.splat_gaussian).
    max_ext = cutoff * np.sqrt(np.asarray(max_sigma, np.float64).reshape(3) ** 2 + cell_variance(float(resolution)))
    max_ex = float(max_ext[0])
    # Centres are sorted by x: the first and last bound the x cells these Gaussians reach, and the slabs
    # split only those (a submap meeting a corner of the box still keeps every thread busy).
    x0 = float(q[0, 0]) * mu_step + anchor[0] - max_ex
    x1 = float(q[-1, 0]) * mu_step + anchor[0] + max_ex
    first, last = reach_cells(x0 - mu_step, x1 + mu_step, bmin[0], float(resolution), nx)
    if first >= last:
        return
    _splat_compact(
        q, arrays["cov"].view(np.uint16), arrays["logodds"].view(np.uint16), arrays["prob"], arrays["share"],
        np.float32(share_scale), HALF_TO_FLOAT32,
        anchor, float(mu_step), np.float32(cov_scale), max_ext, bmin, float(resolution), first, last, ny, nz,
        float(cutoff), splat_slabs(last - first), *sums,
    )  # fmt: skip
