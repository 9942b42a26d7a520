"""Free space of a dense box query, rasterized from free-space voxels instead of one lookup per cell.

A free-cache voxel holds a 4x4x4 bit mask of sub-cells crossed by free rays; a query cell is FREE when its
centre lies in a marked sub-cell of a voxel with enough rays (``FreeSpaceCache.is_free``). Here each such
voxel is visited once and scatters its marked sub-cells onto the cell centres it contains, with the very
arithmetic of ``is_free`` on the centre ``lo + (i + 0.5) res`` (as ``core.query.box_centres`` computes it),
so cells on sub-cell boundaries fall on the same side as a point lookup. The voxels come from

- a hash table (``FreeSpaceCache.rasterize``): either every slot is scanned, or the voxels of the box are
  looked up one by one, whichever visits fewer (a small box in a large map looks up);
- sorted keys (the hierarchy's compact submaps): only the x-range of the box is visited.

Every cell centre lies in exactly one voxel, so voxels write disjoint cells and the result does not depend
on the visiting order.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba as nb
import numpy as np

from gem_occ_ros.core.spatial_hash import cell_key, find_slot, unpack_key

__all__ = ["free_octants", "rasterize_free"]


@nb.njit(cache=True, nogil=True)
def _voxel_range(lo: float, res: float, n: int, inv: float) -> tuple[int, int]:
    """Voxel indices [v0, v1] that can hold a cell centre of one axis (one voxel of slack each side)."""
    return int(np.floor((lo + 0.5 * res) * inv)) - 1, int(np.floor((lo + (n - 0.5) * res) * inv)) + 1


@nb.njit(cache=True, inline="always")
def _scatter_voxel(
    ix: int, iy: int, iz: int, m: int, vox: float, inv: float, lo: np.ndarray, res: float, nx: int, ny: int, nz: int,
    out: np.ndarray,
) -> None:  # fmt: skip
    # Candidate cells around the voxel (one cell of slack), each tested on its own centre.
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


@nb.njit(cache=True, nogil=True)
def _raster_scan(
    keys: np.ndarray, counts: np.ndarray, masks: np.ndarray, start: int, stop: int, min_count: int, vox: float,
    lo: np.ndarray, res: float, nx: int, ny: int, nz: int, out: np.ndarray,
) -> None:  # fmt: skip
    inv = 1.0 / vox
    vx0, vx1 = _voxel_range(lo[0], res, nx, inv)
    vy0, vy1 = _voxel_range(lo[1], res, ny, inv)
    vz0, vz1 = _voxel_range(lo[2], res, nz, inv)
    for v in range(start, stop):
        key = keys[v]
        if key < 0 or counts[v] < min_count or masks[v] == 0:
            continue
        ix, iy, iz = unpack_key(key)
        if ix < vx0 or ix > vx1 or iy < vy0 or iy > vy1 or iz < vz0 or iz > vz1:
            continue
        _scatter_voxel(ix, iy, iz, masks[v], vox, inv, lo, res, nx, ny, nz, out)


@nb.njit(cache=True, parallel=True, nogil=True)
def _raster_lookup(
    keys: np.ndarray, counts: np.ndarray, masks: np.ndarray, min_count: int, vox: float, lo: np.ndarray, res: float,
    nx: int, ny: int, nz: int, out: np.ndarray,
) -> None:  # fmt: skip
    inv = 1.0 / vox
    vx0, vx1 = _voxel_range(lo[0], res, nx, inv)
    vy0, vy1 = _voxel_range(lo[1], res, ny, inv)
    vz0, vz1 = _voxel_range(lo[2], res, nz, inv)
    # Voxels of different x write different cells: the x-columns can run in parallel.
    for ix in nb.prange(vx0, vx1 + 1):
        for iy in range(vy0, vy1 + 1):
            for iz in range(vz0, vz1 + 1):
                s = find_slot(keys, cell_key(ix, iy, iz))
                if s < 0 or counts[s] < min_count or masks[s] == 0:
                    continue
                _scatter_voxel(ix, iy, iz, masks[s], vox, inv, lo, res, nx, ny, nz, out)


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
        keys: Packed ``spatial_hash.cell_key`` keys: a hash table as it is (empty slots, negative, are
            skipped) or, with ``sorted_keys``, sorted voxels.
        counts: Ray counts (same length).
        masks: Sub-cell bit masks (same length).
        voxel: Their voxel size (m).
        bbox_min: (3,) minimum corner of the grid.
        shape: Its shape.
        resolution: Cell size (m).
        min_count: Rays a voxel needs (``free_min_count``).
        out: Flat bool grid, updated in place.
        sorted_keys: ``keys`` are sorted: only the x-range of the grid is visited. Otherwise they are a
            hash table, scanned whole or probed voxel by voxel over the box, whichever is less work.
    """
    n = len(keys)
    if n == 0:
        return
    lo = np.asarray(bbox_min, dtype=np.float64).reshape(3)
    res = float(resolution)
    nx, ny, nz = (int(v) for v in shape)
    start, stop = 0, n
    inv = 1.0 / float(voxel)
    if sorted_keys:
        # x is the key's most significant field: voxels of the x-range [a, b] are one run of sorted keys.
        a, b = _voxel_range(lo[0], res, nx, inv)
        # cell_key(x, -2^20, -2^20) is the smallest key of x-column x.
        low = -(1 << 20)
        start, stop = (int(v) for v in np.searchsorted(keys, [cell_key(a, low, low), cell_key(b + 1, low, low)]))
        if start >= stop:
            return
    # A probe costs a few slot reads where a scan reads one slot: probe when the box has far fewer voxels.
    elif 4 * math.prod(b - a + 1 for a, b in map(_voxel_range, lo, (res,) * 3, (nx, ny, nz), (inv,) * 3)) < n:
        _raster_lookup(keys, counts, masks, int(min_count), float(voxel), lo, res, nx, ny, nz, out)
        return
    _raster_scan(keys, counts, masks, start, stop, int(min_count), float(voxel), lo, res, nx, ny, nz, out)


# Bound on the free-space sample points rasterized at once (2^3 per cell).
_FREE_CHUNK_POINTS = 16_000_000


def free_octants(
    free_cells: Callable[[np.ndarray, tuple[int, int, int], float], np.ndarray],
    bmin: np.ndarray,
    shape: tuple[int, int, int],
    res: float,
) -> np.ndarray:
    """Flat uint8 grid: how many of each cell's 2^3 points (i + 1/4 or 3/4) res are free (0..8).

    The points sit at the centres of the cell's octants, clear of the free cache's sub-cell faces that a
    cell centre of an aligned grid lies on, so the answer says how much of the cell is free.
    """
    nx, ny, nz = shape
    out = np.empty((nx, ny, nz), dtype=np.uint8)
    step = max(1, _FREE_CHUNK_POINTS // (8 * ny * nz))
    for i0 in range(0, nx, step):
        i1 = min(nx, i0 + step)
        lo = bmin + np.array([i0 * res, 0.0, 0.0])
        fine = free_cells(lo, (2 * (i1 - i0), 2 * ny, 2 * nz), 0.5 * res)
        _count_octants(fine, i1 - i0, ny, nz, out[i0:i1])
    return out.ravel()


@nb.njit(cache=True, parallel=True, nogil=True)
def _count_octants(fine: np.ndarray, n0: int, n1: int, n2: int, out: np.ndarray) -> None:
    f1, f2 = 2 * n1, 2 * n2
    for i in nb.prange(n0):
        for j in range(n1):
            for k in range(n2):
                n = 0
                for a in range(2):
                    for b in range(2):
                        row = ((2 * i + a) * f1 + 2 * j + b) * f2 + 2 * k
                        n += int(fine[row]) + int(fine[row + 1])
                out[i, j, k] = n
