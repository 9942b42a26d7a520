"""Free space of dense box queries by rasterizing free-space voxels into the box, not one lookup per cell.

A free-cache voxel holds a 4x4x4 bit mask of sub-cells crossed by free rays; a query cell is FREE when its
centre lies in a marked sub-cell of a voxel with enough rays (``FreeSpaceCache.is_free``). Scattering each
marked sub-cell onto the cell centres it contains costs O(voxels in the box x 64) instead of a hash lookup
per cell, and the same voxels never need to be in one table: the active cache and every inactive submap's
compact voxels are rasterized one after the other into the same grid.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from gem_occ_ros.hierarchy.segmentation import decode_keys

__all__ = ["rasterize_free"]


@nb.njit(cache=True)
def _raster(ijk, counts, masks, min_count, vox, bmin, off, res, nx, ny, nz, out):
    inv = 1.0 / vox
    for v in range(ijk.shape[0]):
        if counts[v] < min_count or masks[v] == 0:
            continue
        m = masks[v]
        ix, iy, iz = ijk[v, 0], ijk[v, 1], ijk[v, 2]
        # Candidate cells around the voxel (one cell of slack); each is then tested with the very
        # arithmetic of FreeSpaceCache.is_free on its centre bmin + (off + i + 0.5) res, so that cells on
        # sub-cell boundaries fall on the same side as a point lookup puts them.
        i0 = max(int(np.floor((ix * vox - bmin[0]) / res - 0.5)) - off[0], 0)
        i1 = min(int(np.ceil(((ix + 1) * vox - bmin[0]) / res - 0.5)) + 1 - off[0], nx)
        j0 = max(int(np.floor((iy * vox - bmin[1]) / res - 0.5)) - off[1], 0)
        j1 = min(int(np.ceil(((iy + 1) * vox - bmin[1]) / res - 0.5)) + 1 - off[1], ny)
        k0 = max(int(np.floor((iz * vox - bmin[2]) / res - 0.5)) - off[2], 0)
        k1 = min(int(np.ceil(((iz + 1) * vox - bmin[2]) / res - 0.5)) + 1 - off[2], nz)
        for i in range(i0, i1):
            fx = (bmin[0] + (off[0] + i + 0.5) * res) * inv
            if int(np.floor(fx)) != ix:
                continue
            bx = min(int((fx - ix) * 4.0), 3)
            for j in range(j0, j1):
                fy = (bmin[1] + (off[1] + j + 0.5) * res) * inv
                if int(np.floor(fy)) != iy:
                    continue
                by = min(int((fy - iy) * 4.0), 3)
                for k in range(k0, k1):
                    fz = (bmin[2] + (off[2] + k + 0.5) * res) * inv
                    if int(np.floor(fz)) != iz:
                        continue
                    bz = min(int((fz - iz) * 4.0), 3)
                    if (m >> np.int64(bx * 16 + by * 4 + bz)) & np.int64(1):
                        out[(i * ny + j) * nz + k] = True


def rasterize_free(
    arrays: dict[str, np.ndarray],
    *,
    voxel: float,
    bbox_min: np.ndarray,
    offset: np.ndarray,
    shape: tuple[int, int, int],
    resolution: float,
    min_count: int,
    out: np.ndarray,
) -> None:
    """OR the free cells of one set of free voxels into ``out``, the flat (i*ny + j)*nz + k bool grid of a
    chunk: cells ``offset + (i, j, k)`` of the box grid with minimum corner ``bbox_min``.

    Args:
        arrays: ``keys``, ``counts``, ``masks`` as ``FreeSpaceCache.arrays``.
        voxel: Their voxel size (m).
        bbox_min: (3,) minimum corner of the whole box.
        offset: (3,) int index of the chunk's first cell in the box grid.
        shape: Shape of the chunk.
        resolution: Cell size (m).
        min_count: Rays a voxel needs (``free_min_count``).
        out: Flat bool grid of the chunk, updated in place.
    """
    keys = np.asarray(arrays["keys"], dtype=np.int64)
    if len(keys) == 0:
        return
    ijk = decode_keys(keys)
    bmin = np.asarray(bbox_min, dtype=np.float64).reshape(3)
    off = np.asarray(offset, dtype=np.int64).reshape(3)
    lo = bmin + off * resolution
    hi = lo + np.asarray(shape) * resolution
    # Only voxels that meet the chunk.
    a = np.floor((lo - resolution) / voxel) - 1
    b = np.ceil((hi + resolution) / voxel)
    sel = (
        (ijk[:, 0] >= a[0]) & (ijk[:, 0] <= b[0]) & (ijk[:, 1] >= a[1]) & (ijk[:, 1] <= b[1])
        & (ijk[:, 2] >= a[2]) & (ijk[:, 2] <= b[2])
    )  # fmt: skip
    if not sel.any():
        return
    nx, ny, nz = (int(v) for v in shape)
    _raster(
        ijk[sel], np.asarray(arrays["counts"])[sel].astype(np.int64), np.asarray(arrays["masks"], np.int64)[sel],
        int(min_count), float(voxel), bmin, off, float(resolution), nx, ny, nz, out,
    )  # fmt: skip
