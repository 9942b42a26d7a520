"""Room segmentation of the explored space from the map itself.

Input: the voxels the free-space cache marks as crossed by free rays, and wall evidence (voxels holding an
occupied memory Gaussian). On a voxel grid covering both:

1. ``open`` = free and not wall. The horizontal distance of every voxel to the nearest wall voxel of its
   own z-slice is computed (walls, door frames and tall furniture are what bounds free space sideways).
2. Room cores = open voxels farther than ``door_width / 2`` from wall evidence: every opening narrower
   than ``door_width`` (a door) is closed, wide free space (rooms, corridors) survives. Cores are the
   6-connected components of that set; a core whose floor footprint is below ``min_room_area`` is dropped
   (gaps between furniture), and its voxels are absorbed in step 3.
3. Every open voxel takes the label of the core it reaches first by a breadth-first walk through open
   voxels (geodesic, so the boundary between two rooms falls in their doorway), then every other voxel of
   the grid (walls, unknown) the label of the nearest labelled voxel. Wall Gaussians thus belong to the
   room they were seen from.
4. Openings: pairs of 6-neighbouring open voxels with different labels; each label pair sharing at least
   ``min_opening_voxels`` of them is an opening (a graph edge) located at their centroid. Two segments can
   only touch through free space, so an edge never goes through a wall.

The grid's voxel (``segment_voxel``) is coarser than the free-cache voxel: a grid voxel is free / wall when
any of its free-cache voxels is, and two open neighbours connect (in steps 2-4) only through a face that
free space crosses at the free-cache voxel. A wall thinner than a grid voxel otherwise joins the rooms on
its two sides wherever its evidence is missing (both grid voxels around it are partly free).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numba as nb
import numpy as np
from scipy import ndimage

from gem_occ_ros.core.arrays import column_minmax
from gem_occ_ros.core.spatial_hash import EMPTY_KEY, unpack_key
from gem_occ_ros.hierarchy.seg_grid import bfs, core_mask, footprint_columns, label_components

__all__ = ["Opening", "SegmentInfo", "Segmentation", "segment_rooms"]


@dataclass
class SegmentInfo:
    """One segment (room candidate) of a segmentation.

    Attributes:
        label: Label in the segmentation grid (1..).
        voxels: Open voxels it holds.
        area: Floor footprint (m^2) of its open voxels.
        floor_z: Lowest open voxel (m), the room's floor height.
        lo: (3,) minimum corner of its open voxels (m).
        hi: (3,) maximum corner.
    """

    label: int
    voxels: int
    area: float
    floor_z: float
    lo: np.ndarray
    hi: np.ndarray


@dataclass
class Opening:
    """Free space shared by two segments: a doorway (or a stair opening)."""

    labels: tuple[int, int]
    voxels: int
    center: np.ndarray


@dataclass
class Segmentation:
    """Result of :func:`segment_rooms` on a voxel grid.

    Attributes:
        origin: (3,) int64 index of the grid's first voxel.
        voxel: Voxel edge (m).
        owner: Nearest-segment label of every voxel (0 where the grid has no segment at all).
        open_labels: Label of every open voxel (0 elsewhere).
        segments: Per label, its summary.
        openings: Openings between segments.
    """

    origin: np.ndarray
    voxel: float
    owner: np.ndarray
    open_labels: np.ndarray
    segments: dict[int, SegmentInfo] = field(default_factory=dict)
    openings: list[Opening] = field(default_factory=list)

    def lookup(self, points: np.ndarray) -> np.ndarray:
        """Segment label (0 = none, outside the grid) of each (N, 3) point."""
        pts = np.ascontiguousarray(np.asarray(points).reshape(-1, 3))
        if pts.dtype not in (np.float32, np.float64):
            pts = pts.astype(np.float64)
        # One compiled pass (floor, bounds, gather) instead of a numpy pass per step (~10 ms per 250k points).
        return _lookup_kernel(pts, self.owner, np.asarray(self.origin, np.int64), 1.0 / self.voxel)

    def lookup_keys(self, keys: np.ndarray, voxel: float) -> np.ndarray:
        """``lookup`` of the centres of the voxels of edge ``voxel`` with packed ``keys`` (same arithmetic,
        without an (N, 3) array of centres)."""
        k = np.ascontiguousarray(keys, dtype=np.int64).reshape(-1)
        return _lookup_keys_kernel(k, float(voxel), self.owner, np.asarray(self.origin, np.int64), 1.0 / self.voxel)

    def split_table(
        self, table_keys: np.ndarray, voxel: float, seg_ids: np.ndarray, wanted: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """One pass over a free-cache table (``FreeSpaceCache.table_keys``): (slots whose voxel's submap,
        ``seg_ids`` of its ``lookup_keys`` label, is ``wanted`` (bool per submap id), their submap ids,
        min and max (3,) voxel index of the other voxels (lo > hi when none))."""
        return _split_table_kernel(
            np.asarray(table_keys, np.int64), float(voxel), self.owner, np.asarray(self.origin, np.int64),
            1.0 / self.voxel, np.asarray(seg_ids, np.int32), np.asarray(wanted, np.bool_),
        )  # fmt: skip

    def open_voxels(self) -> tuple[np.ndarray, np.ndarray]:
        """(flat keys of the labelled open voxels in world indices (M, 3) int64, their labels (M,))."""
        ijk = np.argwhere(self.open_labels > 0)
        return ijk + self.origin, self.open_labels[ijk[:, 0], ijk[:, 1], ijk[:, 2]]

    def memory_bytes(self) -> int:
        return int(self.owner.nbytes + self.open_labels.nbytes)


@nb.njit(cache=True, nogil=True)
def _lookup_kernel(pts: np.ndarray, owner: np.ndarray, origin: np.ndarray, inv_voxel: float) -> np.ndarray:
    n = pts.shape[0]
    nx, ny, nz = owner.shape
    out = np.zeros(n, dtype=np.int32)
    for i in range(n):
        a = np.int64(np.floor(np.float64(pts[i, 0]) * inv_voxel)) - origin[0]
        b = np.int64(np.floor(np.float64(pts[i, 1]) * inv_voxel)) - origin[1]
        c = np.int64(np.floor(np.float64(pts[i, 2]) * inv_voxel)) - origin[2]
        if 0 <= a < nx and 0 <= b < ny and 0 <= c < nz:
            out[i] = owner[a, b, c]
    return out


@nb.njit(cache=True, nogil=True)
def _lookup_keys_kernel(
    keys: np.ndarray, voxel: float, owner: np.ndarray, origin: np.ndarray, inv_voxel: float
) -> np.ndarray:
    n = keys.shape[0]
    nx, ny, nz = owner.shape
    out = np.zeros(n, dtype=np.int32)
    for i in range(n):
        ix, iy, iz = unpack_key(keys[i])
        # (index + 0.5) * voxel in float64, as the centres ``lookup`` would be given.
        a = np.int64(np.floor((np.float64(ix) + 0.5) * voxel * inv_voxel)) - origin[0]
        b = np.int64(np.floor((np.float64(iy) + 0.5) * voxel * inv_voxel)) - origin[1]
        c = np.int64(np.floor((np.float64(iz) + 0.5) * voxel * inv_voxel)) - origin[2]
        if 0 <= a < nx and 0 <= b < ny and 0 <= c < nz:
            out[i] = owner[a, b, c]
    return out


@nb.njit(cache=True, nogil=True)
def _split_table_kernel(
    keys: np.ndarray, voxel: float, owner: np.ndarray, origin: np.ndarray, inv_voxel: float, seg_ids: np.ndarray,
    wanted: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    nx, ny, nz = owner.shape
    slots = np.empty(keys.shape[0], dtype=np.int64)
    ids = np.empty(keys.shape[0], dtype=np.int32)
    lo = np.full(3, np.iinfo(np.int64).max, dtype=np.int64)
    hi = np.full(3, np.iinfo(np.int64).min, dtype=np.int64)
    m = 0
    for s in range(keys.shape[0]):
        if keys[s] == EMPTY_KEY:
            continue
        ix, iy, iz = unpack_key(keys[s])
        # The arithmetic of ``_lookup_keys_kernel``.
        a = np.int64(np.floor((np.float64(ix) + 0.5) * voxel * inv_voxel)) - origin[0]
        b = np.int64(np.floor((np.float64(iy) + 0.5) * voxel * inv_voxel)) - origin[1]
        c = np.int64(np.floor((np.float64(iz) + 0.5) * voxel * inv_voxel)) - origin[2]
        lab = owner[a, b, c] if 0 <= a < nx and 0 <= b < ny and 0 <= c < nz else 0
        sid = seg_ids[min(lab, seg_ids.shape[0] - 1)]
        if sid < wanted.shape[0] and wanted[sid]:
            slots[m] = s
            ids[m] = sid
            m += 1
        else:
            lo[0], lo[1], lo[2] = min(lo[0], ix), min(lo[1], iy), min(lo[2], iz)
            hi[0], hi[1], hi[2] = max(hi[0], ix), max(hi[1], iy), max(hi[2], iz)
    return slots[:m], ids[:m], lo, hi


_MAX_BITS_FACTOR = 4
"""Up to 4^3 = 64 fine voxels per segmentation voxel are told apart (one bit each); coarser grids (very
large maps) treat a segmentation voxel as one fine voxel: any free fine voxel in it makes it free and
connected to its free neighbours."""


def _free_bits(fine: np.ndarray, bit_factor: int, fac: int, origin: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """Per segmentation voxel, one bit per fine free voxel inside it (sub-index (sx f + sy) f + sz)."""
    dtype = np.uint8 if bit_factor <= 2 else (np.uint32 if bit_factor == 3 else np.uint64)
    return _free_bits_kernel(fine, bit_factor, fac, np.asarray(origin, np.int64), shape, dtype)


@nb.njit(cache=True, nogil=True)
def _free_bits_kernel(
    fine: np.ndarray,
    bit_factor: int,
    fac: int,
    origin: np.ndarray,
    shape: tuple[int, ...],
    dtype: type[np.unsignedinteger[Any]],
) -> np.ndarray:
    # A fine voxel listed twice (the active cache and a submap both hold it) sets its bit once.
    bits = np.zeros(shape, dtype=dtype)
    one = dtype(1)
    for r in range(fine.shape[0]):
        i = fine[r, 0] // fac - origin[0]
        j = fine[r, 1] // fac - origin[1]
        k = fine[r, 2] // fac - origin[2]
        if bit_factor == fac:
            b = ((fine[r, 0] % fac) * fac + fine[r, 1] % fac) * fac + fine[r, 2] % fac
        else:
            b = 0
        bits[i, j, k] |= one << dtype(b)
    return bits


def _passable_faces(bits: np.ndarray, open_: np.ndarray, fac: int) -> np.ndarray:
    """(3, nx, ny, nz) bool: the face between open voxels v and v + e_axis (stored at v) is crossed by free
    space at the fine voxel: some fine free voxel of v's last layer along the axis has its neighbour in the
    first layer of v + e_axis free too.

    A wall thinner than a segmentation voxel, whose evidence is missing where two rooms' free space ends on
    either side of it, leaves both voxels around it free and 6-adjacent; rays never cross the wall, so at the
    fine voxel the gap shows and the rooms stay apart.
    """
    strides = (fac * fac, fac, 1)
    last = []
    for d in range(3):
        m = 0
        for b in range(fac**3):
            if (b // strides[d]) % fac == fac - 1:
                m |= 1 << b
        last.append(m)
    shifts = np.array([(fac - 1) * s for s in strides], dtype=np.int64)
    return _faces_kernel(bits, open_, np.array(last, dtype=np.uint64), shifts)


@nb.njit(cache=True, nogil=True)
def _faces_kernel(bits: np.ndarray, open_: np.ndarray, last: np.ndarray, shifts: np.ndarray) -> np.ndarray:
    nx, ny, nz = open_.shape
    faces = np.zeros((3, nx, ny, nz), dtype=np.bool_)
    for i in range(nx):
        for j in range(ny):
            for k in range(nz):
                if not open_[i, j, k]:
                    continue
                u = np.uint64(bits[i, j, k])
                for d in range(3):
                    a, b, c = i + (d == 0), j + (d == 1), k + (d == 2)
                    if a >= nx or b >= ny or c >= nz or not open_[a, b, c]:
                        continue
                    v = np.uint64(bits[a, b, c])
                    if ((u & last[d]) >> np.uint64(shifts[d])) & v:
                        faces[d, i, j, k] = True
    return faces


def _footprint_areas(lab: np.ndarray, n_lab: int, voxel: float) -> np.ndarray:
    return footprint_columns(lab, n_lab).astype(np.float64) * voxel * voxel


def segment_rooms(
    free_ijk: np.ndarray,
    wall_ijk: np.ndarray,
    *,
    voxel: float,
    door_width: float,
    min_room_area: float,
    min_opening_voxels: int = 4,
    free_factor: int = 1,
    bounds: tuple[np.ndarray, np.ndarray] | None = None,
) -> Segmentation | None:
    """Segment free space into rooms (rule in the module docstring); None when there is no free space.

    Args:
        free_ijk: (F, 3) int indices of voxels crossed by free rays, ``free_factor`` times finer than
            ``voxel`` on each axis.
        wall_ijk: (W, 3) int indices of voxels with wall evidence (the same fine voxels).
        voxel: Voxel edge (m) of the segmentation grid.
        door_width: Openings narrower than this (m) separate rooms.
        min_room_area: Smallest core footprint (m^2) that makes a room.
        min_opening_voxels: Shared open voxels needed for an opening.
        free_factor: Fine voxels per segmentation voxel and axis. A segmentation voxel is free / wall when
            any of its fine voxels is; two 6-adjacent open voxels are connected only where free space is
            continuous at the fine voxel across their shared face (see ``_passable_faces``).
        bounds: The (3,) int min and max of ``free_ijk`` and ``wall_ijk`` together, when the caller has
            them (None: computed here).
    """
    free_ijk = np.asarray(free_ijk, dtype=np.int64).reshape(-1, 3)
    wall_ijk = np.asarray(wall_ijk, dtype=np.int64).reshape(-1, 3)
    if len(free_ijk) == 0:
        return None
    fac = int(free_factor)
    if bounds is not None:
        a_lo, a_hi = np.asarray(bounds[0], np.int64), np.asarray(bounds[1], np.int64)
    else:
        a_lo, a_hi = column_minmax(free_ijk, dtype=np.int64)
        if len(wall_ijk):
            w_lo, w_hi = column_minmax(wall_ijk, dtype=np.int64)
            a_lo, a_hi = np.minimum(a_lo, w_lo), np.maximum(a_hi, w_hi)
    # One voxel of margin so the walk and the shifts never wrap.
    origin = a_lo // fac - 1
    shape = tuple(int(v) for v in a_hi // fac - origin + 2)
    bit_factor = fac if fac <= _MAX_BITS_FACTOR else 1
    bits = _free_bits(free_ijk, bit_factor, fac, origin, shape)
    wall = np.zeros(shape, dtype=bool)
    if len(wall_ijk):
        w = wall_ijk // fac - origin
        wall[w[:, 0], w[:, 1], w[:, 2]] = True
    open_ = (bits != 0) & ~wall
    faces = _passable_faces(bits, open_, bit_factor)

    core = core_mask(open_, wall, voxel=voxel, radius=0.5 * door_width)
    lab, n_lab = label_components(core, faces)
    if n_lab:
        areas = _footprint_areas(lab, n_lab, voxel)
        small = np.flatnonzero(areas < min_room_area)
        keep = np.ones(n_lab + 1, dtype=bool)
        keep[small] = False
        keep[0] = False
        relabel = np.zeros(n_lab + 1, dtype=np.int32)
        relabel[keep] = np.arange(1, int(keep.sum()) + 1, dtype=np.int32)
        lab = relabel[lab]
        n_lab = int(keep.sum())
    if n_lab == 0:
        # Nothing room-sized yet (a first frame in a small space): all open space is one room.
        lab = open_.astype(np.int32)
        n_lab = 1 if open_.any() else 0
        if n_lab == 0:
            return None
    bfs(lab, open_, faces, True)
    open_labels = np.where(open_, lab, 0).astype(np.int32)
    owner = lab.copy()
    bfs(owner, np.ones(shape, dtype=bool), faces, False)

    seg = Segmentation(origin=origin, voxel=float(voxel), owner=owner, open_labels=open_labels)
    areas = _footprint_areas(open_labels, n_lab, voxel)
    counts = np.bincount(open_labels.ravel(), minlength=n_lab + 1)
    for label, box in enumerate(ndimage.find_objects(open_labels, max_label=n_lab), start=1):
        if box is None:
            continue
        lo = (np.array([b.start for b in box]) + origin) * voxel
        hi = (np.array([b.stop for b in box]) + origin) * voxel
        seg.segments[label] = SegmentInfo(label, int(counts[label]), float(areas[label]), float(lo[2]), lo, hi)
    seg.openings = _openings(open_labels, faces, origin, voxel, min_opening_voxels)
    return seg


def _openings(
    open_labels: np.ndarray, faces: np.ndarray, origin: np.ndarray, voxel: float, min_voxels: int
) -> list[Opening]:
    pairs = []
    cents = []
    for axis in range(3):
        a = np.moveaxis(open_labels, axis, 0)
        la, lb = a[:-1], a[1:]
        m = (la > 0) & (lb > 0) & (la != lb) & np.moveaxis(faces[axis], axis, 0)[:-1]
        if not m.any():
            continue
        idx = np.argwhere(m)
        x = la[m].astype(np.int64)
        y = lb[m].astype(np.int64)
        pairs.append(np.stack([np.minimum(x, y), np.maximum(x, y)], axis=1))
        # Back to (i, j, k) order; the centre of the shared face is half a voxel along the axis.
        order = [axis] + [d for d in range(3) if d != axis]
        ijk = idx[:, [order.index(d) for d in range(3)]].astype(np.float64)
        ijk[:, axis] += 0.5
        cents.append(ijk)
    if not pairs:
        return []
    p = np.concatenate(pairs)
    c = np.concatenate(cents)
    uniq, inv, cnt = np.unique(p[:, 0] << 32 | p[:, 1], return_inverse=True, return_counts=True)
    inv = inv.reshape(-1)
    sums = np.stack([np.bincount(inv, weights=c[:, d], minlength=len(uniq)) for d in range(3)], axis=1)
    out = []
    for u in range(len(uniq)):
        if cnt[u] < min_voxels:
            continue
        centre = (sums[u] / cnt[u] + origin + 0.5) * voxel
        out.append(Opening((int(uniq[u] >> 32), int(uniq[u] & 0xFFFFFFFF)), int(cnt[u]), centre))
    return out
