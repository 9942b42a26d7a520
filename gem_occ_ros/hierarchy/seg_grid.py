"""Compiled passes over the room segmentation's voxel grid (``segmentation.segment_rooms``).

Each voxel's 6 neighbours are visited in one fixed order (-x, +x, -y, +y, -z, +z), so the walks label
the grid the same way on every run. A face between a voxel and its +axis neighbour is stored at the lower
voxel (``faces[axis, i, j, k]``).
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = ["bfs", "core_mask", "footprint_columns", "index_bounds", "label_components", "wall_voxels"]


def core_mask(open_: np.ndarray, wall: np.ndarray, *, voxel: float, radius: float) -> np.ndarray:
    """Open voxels farther than ``radius`` (m) from every wall voxel of their own z-slice: the voxels whose
    horizontal Euclidean distance transform to the walls, times ``voxel``, exceeds ``radius`` (the same
    comparison on the same float64 distances, so the same set), found by marking the disk of offsets
    within reach around each wall voxel."""
    reach = int(np.floor(radius / voxel)) + 2
    d = np.arange(-reach, reach + 1)
    dx, dy = np.meshgrid(d, d, indexing="ij")
    near = ~(np.sqrt((dx * dx + dy * dy).astype(np.float64)) * voxel > radius)
    offsets = np.stack([dx[near], dy[near]], axis=1).astype(np.int64)
    return _core_kernel(open_, wall, offsets)


@nb.njit(cache=True, nogil=True)
def _core_kernel(open_: np.ndarray, wall: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    nx, ny, nz = open_.shape
    out = open_.copy()
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                if not wall[i, j, k]:
                    continue
                for o in range(offsets.shape[0]):
                    a, b = i + offsets[o, 0], j + offsets[o, 1]
                    if 0 <= a < nx and 0 <= b < ny:
                        out[a, b, k] = False
    return out


@nb.njit(cache=True, nogil=True)
def footprint_columns(lab: np.ndarray, n_lab: int) -> np.ndarray:
    """Per label 0..n_lab, the (x, y) columns holding at least one of its voxels (label 0 counts none)."""
    nx, ny, nz = lab.shape
    per = np.zeros(n_lab + 1, dtype=np.int64)
    seen = np.full(n_lab + 1, -1, dtype=np.int64)
    for i in range(nx):
        for j in range(ny):
            col = i * ny + j
            for k in range(nz):
                v = lab[i, j, k]
                if v > 0 and seen[v] != col:
                    seen[v] = col
                    per[v] += 1
    return per


@nb.njit(cache=True, inline="always")
def _step(c: int, d: int, i: int, j: int, k: int, nx: int, ny: int, nz: int, faces: np.ndarray, use_faces: bool) -> int:
    """Flat index of neighbour ``d`` of voxel ``c`` = (i, j, k), -1 when off the grid or (with ``use_faces``)
    behind a closed face."""
    syz = ny * nz
    if d == 0:
        if i == 0 or (use_faces and not faces[0, i - 1, j, k]):
            return -1
        return c - syz
    if d == 1:
        if i == nx - 1 or (use_faces and not faces[0, i, j, k]):
            return -1
        return c + syz
    if d == 2:
        if j == 0 or (use_faces and not faces[1, i, j - 1, k]):
            return -1
        return c - nz
    if d == 3:
        if j == ny - 1 or (use_faces and not faces[1, i, j, k]):
            return -1
        return c + nz
    if d == 4:
        if k == 0 or (use_faces and not faces[2, i, j, k - 1]):
            return -1
        return c - 1
    if k == nz - 1 or (use_faces and not faces[2, i, j, k]):
        return -1
    return c + 1


@nb.njit(cache=True, nogil=True)
def label_components(mask: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, int]:
    """6-connected components of ``mask`` through passable faces, numbered 1.. in raster order of their first
    voxel (as ``scipy.ndimage.label`` numbers them); returns (int32 labels, count)."""
    nx, ny, nz = mask.shape
    n = nx * ny * nz
    lab = np.zeros(mask.shape, dtype=np.int32)
    flat = lab.reshape(n)
    m = mask.reshape(n)
    queue = np.empty(n, dtype=np.int64)
    count = 0
    for s in range(n):
        if not m[s] or flat[s]:
            continue
        count += 1
        flat[s] = count
        head, tail = 0, 1
        queue[0] = s
        while head < tail:
            c = queue[head]
            head += 1
            i, j, k = c // (ny * nz), (c // nz) % ny, c % nz
            for d in range(6):
                q = _step(c, d, i, j, k, nx, ny, nz, faces, True)
                if q >= 0 and m[q] and flat[q] == 0:
                    flat[q] = count
                    queue[tail] = q
                    tail += 1
    return lab, count


@nb.njit(cache=True, nogil=True)
def bfs(labels: np.ndarray, passable: np.ndarray, faces: np.ndarray, use_faces: bool) -> None:
    """Multi-source breadth-first label growth, 6-connected, through ``passable`` voxels (in place), and
    with ``use_faces`` only through passable faces; sources are the labelled voxels, in raster order."""
    nx, ny, nz = labels.shape
    n = nx * ny * nz
    flat = labels.reshape(n)
    pas = passable.reshape(n)
    queue = np.empty(n, dtype=np.int64)
    head = 0
    tail = 0
    for c in range(n):
        if flat[c] > 0:
            queue[tail] = c
            tail += 1
    while head < tail:
        c = queue[head]
        head += 1
        lab = flat[c]
        i, j, k = c // (ny * nz), (c // nz) % ny, c % nz
        for d in range(6):
            q = _step(c, d, i, j, k, nx, ny, nz, faces, use_faces)
            if q >= 0 and flat[q] == 0 and pas[q]:
                flat[q] = lab
                queue[tail] = q
                tail += 1


@nb.njit(cache=True, nogil=True)
def index_bounds(a: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
    """Fold the per-column min / max of int (N, 3) ``a`` into ``lo`` and ``hi`` (in place, one pass)."""
    for r in range(a.shape[0]):
        for d in range(3):
            v = np.int64(a[r, d])
            if v < lo[d]:
                lo[d] = v
            if v > hi[d]:
                hi[d] = v


def wall_voxels(mu: np.ndarray, logodds: np.ndarray, threshold: float, voxel: float) -> np.ndarray:
    """(W, 3) int64 voxel indices ``floor(mu / voxel)`` of the centres whose log-odds exceed ``threshold``,
    one row per such centre (the comparison in the log-odds' own precision, as numpy makes it)."""
    return _wall_kernel(mu, logodds, logodds.dtype.type(threshold), float(voxel))


@nb.njit(cache=True, nogil=True)
def _wall_kernel(mu: np.ndarray, logodds: np.ndarray, threshold: np.floating, voxel: float) -> np.ndarray:
    n = 0
    for i in range(logodds.shape[0]):
        if logodds[i] > threshold:
            n += 1
    out = np.empty((n, 3), dtype=np.int64)
    m = 0
    for i in range(logodds.shape[0]):
        if logodds[i] > threshold:
            for d in range(3):
                out[m, d] = np.int64(np.floor(np.float64(mu[i, d]) / voxel))
            m += 1
    return out
