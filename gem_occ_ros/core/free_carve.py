"""Projective free-space carving: which sub-cells of the free cache one depth image proves empty.

Each candidate cell of the frustum is projected into the image, as TSDF integrators do, instead of marching
rays from sampled pixels, so every cell the sensor saw through is reached whatever its distance. A cell is
free when all of it lies in front of the free limit E = D - ``free_carve_margin`` * sigma (z-depth) of every
pixel its footprint covers: its farthest z-depth is below the smallest E over that footprint. Invalid pixels
have E = 0, so a footprint touching one is never free, and a cell behind a hit is never free.

The cells form an octree over the frustum's bounding box: blocks of 4x4x4 free voxels, voxels, their 2x2x2
octants, and the 4x4x4 sub-cells of ``FreeSpaceCache``. A cell wholly free is marked whole; a cell wholly
behind the limit, outside the image or behind the camera is skipped; only cells straddling a surface or the
image border go down a level. Footprint minima and maxima of E come from a min / max image pyramid, read
over at most 5x5 blocks at the level where a block is at most half the footprint (a superset of the
footprint, so the test only errs towards not free).

Blocks are carved in parallel into a dense per-frame grid of voxel masks, each block writing its own voxels,
then the masks are merged into the cache's hash table in grid order by one thread: the result does not depend
on thread scheduling.
"""

from __future__ import annotations

import math
from collections.abc import Iterator

import numba as nb
import numpy as np

from gem_occ_ros.core.spatial_hash import cell_key, insert_slot

__all__ = ["carve_frame", "free_limit_pyramid", "merge_masks"]

_ZMIN = 1e-3
"""Cells whose nearest z-depth is below this (m) are not projected (at the camera centre)."""
_MAX_CHUNK_VOXELS = 1 << 21
"""Voxels of one dense mask grid (16 MB); larger frusta are carved in slabs along x."""
_OUTSIDE, _FREE, _MIXED = 0, 1, 2


@nb.njit(cache=True, nogil=True)
def _octant_bits() -> np.ndarray:
    out = np.zeros(8, dtype=np.int64)
    for o in range(8):
        ox, oy, oz = o >> 2, (o >> 1) & 1, o & 1
        m = np.int64(0)
        for s in range(8):
            bx, by, bz = 2 * ox + (s >> 2), 2 * oy + ((s >> 1) & 1), 2 * oz + (s & 1)
            m |= np.int64(1) << np.int64(bx * 16 + by * 4 + bz)
        out[o] = m
    return out


@nb.njit(cache=True, nogil=True)
def _pyramid(
    depth: np.ndarray, sig: np.ndarray, k_margin: np.float32
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    h, w = depth.shape
    nlev, hh, ww, total = 1, h, w, h * w
    while hh > 1 or ww > 1:
        hh, ww = (hh + 1) // 2, (ww + 1) // 2
        total += hh * ww
        nlev += 1
    lo = np.empty(total, dtype=np.float32)
    lov = np.empty(h * w, dtype=np.float32)
    hi = np.empty(total, dtype=np.float32)
    offs = np.zeros(nlev, dtype=np.int64)
    ws = np.zeros(nlev, dtype=np.int64)
    hs = np.zeros(nlev, dtype=np.int64)
    ws[0], hs[0] = w, h
    zero = np.float32(0.0)
    for v in range(h):
        for u in range(w):
            # float32 throughout, as the limit E = max(d - k sig, 0) (0 where d is invalid) is defined.
            d = depth[v, u]
            e = d - k_margin * sig[v, u] if d > zero else zero
            if e < zero:
                e = zero
            lo[v * w + u] = e
            lov[v * w + u] = e if e > 0 else np.float32(np.inf)
            hi[v * w + u] = e
    for L in range(1, nlev):
        pw, ph, po = ws[L - 1], hs[L - 1], offs[L - 1]
        ww, hh = (pw + 1) // 2, (ph + 1) // 2
        o = po + pw * ph
        offs[L], ws[L], hs[L] = o, ww, hh
        for v in range(hh):
            for u in range(ww):
                a = np.float32(np.inf)
                b = np.float32(-np.inf)
                for dv in range(2):
                    vv = 2 * v + dv
                    if vv >= ph:
                        continue
                    for du in range(2):
                        uu = 2 * u + du
                        if uu >= pw:
                            continue
                        i = po + vv * pw + uu
                        a = min(a, lo[i])
                        b = max(b, hi[i])
                lo[o + v * ww + u] = a
                hi[o + v * ww + u] = b
    return lo, lov, hi, offs, ws, hs


def free_limit_pyramid(
    depth: np.ndarray, sig: np.ndarray, k_margin: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Min / max pyramid of the free limit E = depth - k_margin * sig (0 where depth is invalid or E < 0).

    Returns:
        (mins, valid, maxs, offsets, widths, heights): levels of the min and max pyramids stored one after
        another, level L at ``offsets[L]`` with ``widths[L]`` x ``heights[L]`` blocks of 2^L x 2^L pixels;
        ``valid`` is the image itself (flat) with +inf at invalid pixels.
    """
    d = np.ascontiguousarray(depth, dtype=np.float32)
    s = np.ascontiguousarray(sig, dtype=np.float32)
    return _pyramid(d, s, np.float32(k_margin))


@nb.njit(cache=True, inline="always")
def _range(
    lo: np.ndarray, hi: np.ndarray, offs: np.ndarray, ws: np.ndarray, u0: int, u1: int, v0: int, v1: int
) -> tuple[float, float]:
    """(min E, max E) over a superset of the pixel rectangle [u0, u1] x [v0, v1]: the blocks it touches at the
    level where a block is at most half its side (at most 4 x 4 blocks)."""
    s = max(u1 - u0, v1 - v0) + 1
    L = 0
    while s >= (4 << L) and offs.shape[0] > L + 1:
        L += 1
    o, w = offs[L], ws[L]
    a = np.float32(np.inf)
    b = np.float32(-np.inf)
    for v in range(v0 >> L, (v1 >> L) + 1):
        for u in range(u0 >> L, (u1 >> L) + 1):
            a = min(a, lo[o + v * w + u])
            b = max(b, hi[o + v * w + u])
    return float(a), float(b)


@nb.njit(cache=True, inline="always")
def _cube(
    x: float, y: float, z: float, half: float, P: np.ndarray, w: int, h: int, lo: np.ndarray, hi: np.ndarray,
    offs: np.ndarray, ws: np.ndarray,
) -> int:  # fmt: skip
    """_FREE (all of the world cube of centre (x, y, z) and half side ``half`` lies in front of the limit and
    inside the image), _OUTSIDE (no part of it can be free) or _MIXED."""
    pz = P[6] * x + P[7] * y + P[8] * z + P[11]
    # Half extents of the cube along the camera axes.
    hz = half * P[18]
    zn, zf = pz - hz, pz + hz
    if zf <= _ZMIN or zn >= hi[hi.shape[0] - 1]:
        return _OUTSIDE
    if zn <= _ZMIN:
        return _MIXED
    px = P[0] * x + P[1] * y + P[2] * z + P[9]
    py = P[3] * x + P[4] * y + P[5] * z + P[10]
    hx, hy = half * P[16], half * P[17]
    izn, izf = 1.0 / zn, 1.0 / zf
    # Bounding rectangle of the projection (pixel i covers [i - 0.5, i + 0.5)), kept in [-2, w + 1] for int().
    a, b = px - hx, px + hx
    umin = min(max(P[12] * a * (izf if a >= 0 else izn) + P[14], -2.0), w + 1.0)
    umax = min(max(P[12] * b * (izn if b >= 0 else izf) + P[14], -2.0), w + 1.0)
    a, b = py - hy, py + hy
    vmin = min(max(P[13] * a * (izf if a >= 0 else izn) + P[15], -2.0), h + 1.0)
    vmax = min(max(P[13] * b * (izn if b >= 0 else izf) + P[15], -2.0), h + 1.0)
    u0, u1 = int(np.floor(umin + 0.5)), int(np.floor(umax + 0.5))
    v0, v1 = int(np.floor(vmin + 0.5)), int(np.floor(vmax + 0.5))
    if u1 < 0 or v1 < 0 or u0 >= w or v0 >= h:
        return _OUTSIDE
    inside = u0 >= 0 and v0 >= 0 and u1 < w and v1 < h
    emin, emax = _range(lo, hi, offs, ws, max(u0, 0), min(u1, w - 1), max(v0, 0), min(v1, h - 1))
    if zn >= emax:
        return _OUTSIDE
    if inside and zf < emin:
        return _FREE
    return _MIXED


@nb.njit(cache=True, inline="always")
def _subcell_free(
    x: float, y: float, z: float, half: float, P: np.ndarray, w: int, h: int, lo: np.ndarray, lov: np.ndarray
) -> bool:  # fmt: skip
    """A sub-cell is free when its centre is seen (it projects into the image, onto a valid pixel) and lies in
    front of the limit of the valid ones among the 4 pixels around its projection (the pixel rays the centre
    lies between)."""
    px = P[0] * x + P[1] * y + P[2] * z + P[9]
    py = P[3] * x + P[4] * y + P[5] * z + P[10]
    pz = P[6] * x + P[7] * y + P[8] * z + P[11]
    if pz - half * P[18] <= _ZMIN:
        return False
    iz = 1.0 / pz
    u = P[12] * px * iz + P[14]
    v = P[13] * py * iz + P[15]
    if not (u >= -0.5 and v >= -0.5 and u < w - 0.5 and v < h - 0.5):
        return False
    u = min(max(u, 0.0), w - 1.0)
    v = min(max(v, 0.0), h - 1.0)
    if not lo[int(np.floor(v + 0.5)) * w + int(np.floor(u + 0.5))] > pz:
        return False
    u0 = int(np.floor(u))
    v0 = int(np.floor(v))
    u1 = min(u0 + 1, w - 1)
    v1 = min(v0 + 1, h - 1)
    e = min(min(lov[v0 * w + u0], lov[v0 * w + u1]), min(lov[v1 * w + u0], lov[v1 * w + u1]))
    return pz < e


@nb.njit(cache=True, nogil=True)
def _coprime_step(n: int) -> int:
    s = max(1, int(0.618 * n))
    while math.gcd(s, n) != 1:
        s += 1
    return s


@nb.njit(cache=True, parallel=True, nogil=True)
def _carve(
    P: np.ndarray, w: int, h: int, lo: np.ndarray, lov: np.ndarray, hi: np.ndarray, offs: np.ndarray,
    ws: np.ndarray, vox: float, b0: np.ndarray, nbx: int, nby: int, nbz: int, out: np.ndarray,
) -> None:  # fmt: skip
    oct_bits = _octant_bits()
    all_bits = np.int64(-1)
    sub = 0.25 * vox
    n = nbx * nby * nbz
    # Work gathers where surfaces are: a stride coprime with n spreads neighbouring blocks over the threads.
    step = _coprime_step(n)
    for q in nb.prange(n):
        bi = (q * step) % n
        bx = bi // (nby * nbz)
        by = (bi // nbz) % nby
        bz = bi % nbz
        ox, oy, oz = (b0[0] + bx) * 4, (b0[1] + by) * 4, (b0[2] + bz) * 4
        s = _cube((ox + 2) * vox, (oy + 2) * vox, (oz + 2) * vox, 2.0 * vox, P, w, h, lo, hi, offs, ws)
        if s == _OUTSIDE:
            continue
        for i in range(4):
            for j in range(4):
                for k in range(4):
                    if s == _FREE:
                        out[4 * bx + i, 4 * by + j, 4 * bz + k] = all_bits
                        continue
                    vx, vy, vz = (ox + i) * vox, (oy + j) * vox, (oz + k) * vox
                    sv = _cube(vx + 0.5 * vox, vy + 0.5 * vox, vz + 0.5 * vox, 0.5 * vox, P, w, h, lo, hi, offs, ws)
                    if sv == _OUTSIDE:
                        continue
                    if sv == _FREE:
                        out[4 * bx + i, 4 * by + j, 4 * bz + k] = all_bits
                        continue
                    m = np.int64(0)
                    for o in range(8):
                        qx, qy, qz = vx + (o >> 2) * 2 * sub, vy + ((o >> 1) & 1) * 2 * sub, vz + (o & 1) * 2 * sub
                        so = _cube(qx + sub, qy + sub, qz + sub, sub, P, w, h, lo, hi, offs, ws)
                        if so == _FREE:
                            m |= oct_bits[o]
                        elif so == _MIXED:
                            for c in range(8):
                                cx, cy, cz = (c >> 2) & 1, (c >> 1) & 1, c & 1
                                if _subcell_free(qx + (cx + 0.5) * sub, qy + (cy + 0.5) * sub, qz + (cz + 0.5) * sub,
                                                 0.5 * sub, P, w, h, lo, lov):  # fmt: skip
                                    bit = (2 * (o >> 2) + cx) * 16 + (2 * ((o >> 1) & 1) + cy) * 4 + 2 * (o & 1) + cz
                                    m |= np.int64(1) << np.int64(bit)
                    out[4 * bx + i, 4 * by + j, 4 * bz + k] = m


@nb.njit(cache=True, nogil=True)
def merge_masks(
    masks: np.ndarray, v0: np.ndarray, keys: np.ndarray, counts: np.ndarray, vmasks: np.ndarray, used: int
) -> tuple[int, int]:
    """OR a dense grid of voxel masks (voxel ``v0 + (i, j, k)``) into a free table, in grid order; every voxel
    with a marked sub-cell gets one more view. The table must have room. Returns (used slots, voxels marked)."""
    nx, ny, nz = masks.shape
    marked = 0
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                m = masks[i, j, k]
                if m == 0:
                    continue
                slot, new = insert_slot(keys, cell_key(v0[0] + i, v0[1] + j, v0[2] + k))
                if new:
                    used += 1
                counts[slot] += 1
                vmasks[slot] |= m
                marked += 1
    return used, marked


def carve_frame(
    pyramid: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray],
    K: np.ndarray,
    T_world_cam: np.ndarray,
    *,
    voxel: float,
) -> Iterator[tuple[np.ndarray, np.ndarray]]:
    """Dense voxel masks of the free sub-cells one image proves, slab by slab along x.

    Args:
        pyramid: ``free_limit_pyramid`` of the image.
        K: 3x3 intrinsics.
        T_world_cam: 4x4 camera pose.
        voxel: Free-cache voxel size (m); sub-cells are a quarter of it.

    Yields:
        (masks (nx, ny, nz) int64, v0 (3,) int64): sub-cell bit masks of voxels ``v0 + (i, j, k)``.
    """
    lo, lov, hi, offs, ws, hs = pyramid
    w, h = int(ws[0]), int(hs[0])
    zmax = float(hi[-1])
    if not zmax > _ZMIN:
        return
    T = np.asarray(T_world_cam, dtype=np.float64)
    Kd = np.asarray(K, dtype=np.float64)
    R_cw = T[:3, :3].T
    t_cw = -R_cw @ T[:3, 3]
    fx, fy, cx, cy = Kd[0, 0], Kd[1, 1], Kd[0, 2], Kd[1, 2]
    P = np.concatenate([R_cw.ravel(), t_cw, [fx, fy, cx, cy], np.abs(R_cw).sum(axis=1)]).astype(np.float64)
    # Frustum box: the camera centre and the image corners at the farthest free limit.
    us = np.array([-0.5, w - 0.5, -0.5, w - 0.5])
    vs = np.array([-0.5, -0.5, h - 0.5, h - 0.5])
    rays = np.stack([(us - cx) / fx * zmax, (vs - cy) / fy * zmax, np.full(4, zmax)], axis=1)
    pts = np.vstack([T[:3, 3], rays @ T[:3, :3].T + T[:3, 3]])
    block = 4.0 * voxel
    b_lo = np.floor(pts.min(axis=0) / block).astype(np.int64)
    b_hi = np.floor(pts.max(axis=0) / block).astype(np.int64)
    nb3 = b_hi - b_lo + 1
    per_x = max(1, _MAX_CHUNK_VOXELS // int(64 * nb3[1] * nb3[2]))
    for x0 in range(0, int(nb3[0]), per_x):
        nbx = min(per_x, int(nb3[0]) - x0)
        b0 = np.array([b_lo[0] + x0, b_lo[1], b_lo[2]], dtype=np.int64)
        out = np.zeros((4 * nbx, 4 * int(nb3[1]), 4 * int(nb3[2])), dtype=np.int64)
        _carve(P, w, h, lo, lov, hi, offs, ws, float(voxel), b0, nbx, int(nb3[1]), int(nb3[2]), out)
        yield out, 4 * b0
