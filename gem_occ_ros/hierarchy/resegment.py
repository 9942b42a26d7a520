"""Re-segmentation of the hierarchical memory into rooms, and the identity of submaps across segmentations.

The explored free space (cache and submaps) and the wall evidence are segmented into rooms
(``segmentation.segment_rooms``); submap ids are carried over between segmentations by the overlap of their
free space, which also detects splits and merges (rule in ``docs/hierarchy.md``). Every Gaussian then moves
to the submap that owns it.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from gem_occ_ros.core.arrays import column_minmax
from gem_occ_ros.core.maintenance import maintain
from gem_occ_ros.core.spatial_hash import pack_keys, unpack_keys
from gem_occ_ros.core.store import FIELDS, GaussianStore
from gem_occ_ros.hierarchy.compact import CompactFree
from gem_occ_ros.hierarchy.config import HierarchyConfig
from gem_occ_ros.hierarchy.graph import GraphEdge
from gem_occ_ros.hierarchy.paging import activate, compact_config, put_inactive, store_inactive
from gem_occ_ros.hierarchy.seg_grid import index_bounds
from gem_occ_ros.hierarchy.segmentation import Segmentation, SegmentInfo, segment_rooms
from gem_occ_ros.hierarchy.state import HierarchyState, OwnerChanges
from gem_occ_ros.hierarchy.submap import Submap
from gem_occ_ros.hierarchy.topology import update_edges, update_levels

__all__ = [
    "OwnerChanges",
    "SegmentInput",
    "apply_segmentation",
    "explored_more",
    "file_into",
    "finish_reassign",
    "match_ids",
    "merge_submap",
    "move_out",
    "new_submap",
    "owner_changes",
    "reassign",
    "resegment",
    "segment",
    "segment_from",
    "segment_input",
]


def resegment(s: HierarchyState) -> None:
    """Re-segment the explored space into rooms; carry ids over, split / merge, move Gaussians."""
    apply_segmentation(s, segment(s))


def explored_more(s: HierarchyState) -> bool:
    """Whether the cache's free space grew by ``segment_min_growth`` since the last segmentation."""
    share = s.hcfg.segment_min_growth
    return share <= 0 or (s.new_free > 0 and s.new_free >= share * len(s.free))


@dataclass(frozen=True)
class SegmentInput:
    """What a segmentation reads of the map, taken on one observation (``segment_input``): arrays the
    following observations change are copies, the others (the inactive submaps' free sets and wall voxels,
    which are replaced, never changed in place) references.

    Attributes:
        cache_keys: Packed keys of the active free cache's voxels.
        cache_counts: Their ray counts.
        submap_free: The free sets of the submaps that have one.
        walls: Wall voxel indices of the cache (one per wall Gaussian) and of each inactive submap.
        min_count: Rays a free voxel needs (``mapper.free_min_count``).
        voxel: Free-cache voxel (m).
        hcfg: The ``hierarchy`` section.
    """

    cache_keys: np.ndarray
    cache_counts: np.ndarray
    submap_free: tuple[CompactFree, ...]
    walls: tuple[np.ndarray, ...]
    min_count: int
    voxel: float
    hcfg: HierarchyConfig


def segment(s: HierarchyState) -> Segmentation | None:
    """The room segmentation of the current evidence (first half of :func:`resegment`, changes nothing
    but the count of free voxels new since the last one)."""
    return segment_from(segment_input(s))


def segment_input(s: HierarchyState) -> SegmentInput:
    """Take what the segmentation of the current evidence reads (resets the count of free voxels new since
    the last segmentation)."""
    s.new_free = 0
    mc = s.cfg.free_min_count
    fa = s.free.arrays()
    # The grid only marks wall voxels: the cache's need no de-duplication (a sort of the whole cache).
    walls = [s.wall_ijk(s.cache.mu, s.cache.logodds, unique=False)]
    walls += [sm.wall_ijk for sm in s.submaps.values() if not sm.active]
    return SegmentInput(
        cache_keys=fa["keys"], cache_counts=fa["counts"],
        submap_free=tuple(sm.free for sm in s.submaps.values() if sm.free is not None),
        walls=tuple(walls), min_count=mc, voxel=s.free.voxel, hcfg=s.hcfg,
    )  # fmt: skip


def segment_from(inp: SegmentInput) -> Segmentation | None:
    """The room segmentation of ``inp`` (reads nothing else: safe on another thread)."""
    h = inp.hcfg
    cache_free = unpack_keys(inp.cache_keys[inp.cache_counts >= inp.min_count])
    free_ijk = np.concatenate([cache_free] + [f.ijk(inp.min_count) for f in inp.submap_free])
    wall_ijk = np.concatenate([w.astype(np.int64) for w in inp.walls])
    voxel = inp.voxel
    f = max(1, round(h.segment_voxel / voxel))
    bounds = None
    if len(free_ijk):
        e_lo, e_hi = np.full(3, np.iinfo(np.int64).max), np.full(3, np.iinfo(np.int64).min)
        index_bounds(free_ijk, e_lo, e_hi)
        index_bounds(wall_ijk, e_lo, e_hi)
        bounds = (e_lo, e_hi)
        cells = float(np.prod(e_hi - e_lo + 3)) / f**3
        if cells > h.max_grid_voxels:
            # A map too large for the grid is segmented on coarser voxels (bounded time and memory).
            f = int(np.ceil(f * (cells / h.max_grid_voxels) ** (1 / 3)))
    return segment_rooms(
        free_ijk, wall_ijk, voxel=voxel * f, door_width=h.door_width,
        min_room_area=h.min_room_area, min_opening_voxels=h.min_opening_voxels,
        free_factor=f, bounds=bounds,
    )  # fmt: skip


def apply_segmentation(s: HierarchyState, seg: Segmentation | None, *, defer_reassign: bool = False) -> None:
    """Second half of :func:`resegment`: match ids, move Gaussians, update edges and levels.

    ``defer_reassign``: leave moving the Gaussians (:func:`reassign`) to :func:`finish_reassign`, on a later
    observation; until then some stay where the previous segmentation put them (queries read every submap
    near a point, so they answer alike).
    """
    if seg is None:
        return
    finish_reassign(s)
    ijk, labels = seg.open_voxels()
    keys = pack_keys(ijk)
    old_seg, old_ids = s.seg, s.seg_ids
    label_to_id = match_ids(s, keys, labels, seg)
    # A new object: the one given may be shared (a pending segmentation of read views of this memory).
    seg = dataclasses.replace(
        seg,
        owner=seg.owner.astype(np.int16) if len(label_to_id) < 32767 else seg.owner,
        open_labels=np.zeros((0, 0, 0), np.int16),  # not needed past this point
    )
    s.seg = seg
    s.seg_ids = label_to_id
    order = np.argsort(keys)
    s.region_keys = keys[order]
    s.region_ids = label_to_id[labels[order]].astype(np.int32)
    _update_submaps(s, seg, label_to_id)
    s.reassign_due = True
    s.owner_changed = owner_changes(old_seg, old_ids, seg, label_to_id)
    if not defer_reassign:
        finish_reassign(s)
    update_edges(s, seg, label_to_id)
    update_levels(s)


def finish_reassign(s: HierarchyState) -> None:
    """The :func:`reassign` an applied segmentation left for later, if any."""
    if s.reassign_due:
        changed, s.owner_changed, s.reassign_due = s.owner_changed, None, False
        reassign(s, changed=changed)


def match_ids(s: HierarchyState, keys: np.ndarray, labels: np.ndarray, seg: Segmentation) -> np.ndarray:
    """Submap id of every new segment label: the old submap it overlaps most; merges and splits logged."""
    n_lab = max(seg.segments) if seg.segments else 0
    out = np.zeros(n_lab + 1, dtype=np.int32)
    overlap: dict[tuple[int, int], int] = {}
    if len(s.region_keys):
        pos = np.searchsorted(s.region_keys, keys)
        pos = np.minimum(pos, len(s.region_keys) - 1)
        hit = s.region_keys[pos] == keys
        packed = labels[hit].astype(np.int64) << 32 | s.region_ids[pos[hit]].astype(np.int64)
        if len(packed):
            u, c = np.unique(packed, return_counts=True)
            overlap = {(int(a >> 32), int(a & 0xFFFFFFFF)): int(n) for a, n in zip(u, c)}
    used: set[int] = set()
    for (lab, old), _n in sorted(overlap.items(), key=lambda kv: -kv[1]):
        if out[lab] == 0 and old not in used and old in s.submaps:
            out[lab] = old
            used.add(old)
    for lab in seg.segments:
        if out[lab] == 0:
            out[lab] = new_submap(s, seg.segments[lab])
            split_from = [old for (la, old), _ in overlap.items() if la == lab and old in used]
            if split_from:
                s.events.append(("split", int(out[lab]), tuple(split_from)))
    # Old submaps that lost their region to another segment were merged into it.
    for (lab, old), _n in sorted(overlap.items(), key=lambda kv: -kv[1]):
        if old not in used and old in s.submaps and out[lab] != old:
            merge_submap(s, old, int(out[lab]))
            used.add(old)
    return out


def new_submap(s: HierarchyState, info: SegmentInfo) -> int:
    """A new (active, empty) submap for segment ``info``; returns its id."""
    sid = s.next_id
    s.next_id += 1
    s.submaps[sid] = Submap(
        sid, info.lo.copy(), info.hi.copy(), floor_z=info.floor_z, area=info.area,
        last_touch=s.frames, created=s.frames,
    )  # fmt: skip
    return sid


def merge_submap(s: HierarchyState, old: int, into: int) -> None:
    """Fold submap ``old`` into ``into``: its Gaussians go to the cache (re-assigned by ownership)."""
    sm = s.submaps[old]
    if not sm.active:
        activate(s, old)
    dst = s.submaps[into]
    dst.lo = np.minimum(dst.lo, sm.lo)
    dst.hi = np.maximum(dst.hi, sm.hi)
    dst.last_touch = max(dst.last_touch, sm.last_touch)
    del s.submaps[old]
    for (a, b), e in list(s.edges.items()):
        if old in (a, b):
            del s.edges[(a, b)]
            other = b if a == old else a
            if other != into:
                key = (min(other, into), max(other, into))
                s.edges.setdefault(key, GraphEdge(key[0], key[1], e.doorway)).traversals += e.traversals
    if s.current == old:
        s.current = into
    s.events.append(("merge", into, (old,)))


def _update_submaps(s: HierarchyState, seg: Segmentation, label_to_id: np.ndarray) -> None:
    for lab, info in seg.segments.items():
        sm = s.submaps[int(label_to_id[lab])]
        sm.area = info.area
        sm.floor_z = info.floor_z
        if sm.active:
            sm.lo, sm.hi = info.lo.copy(), info.hi.copy()
        else:
            sm.lo = np.minimum(sm.lo, info.lo)
            sm.hi = np.maximum(sm.hi, info.hi)


def owner_changes(
    old: Segmentation | None, old_ids: np.ndarray, new: Segmentation, new_ids: np.ndarray
) -> OwnerChanges | None:
    """The voxels whose owning submap differs between segmentations ``old`` and ``new`` (with their label ->
    submap id maps); None when they cannot be compared voxel by voxel (no old one, another voxel)."""
    if old is None or old.voxel != new.voxel or old.owner.ndim != 3:
        return None
    ids_new = new_ids[np.minimum(new.owner, len(new_ids) - 1)]
    ids_old = np.zeros_like(ids_new)
    off = np.asarray(old.origin, np.int64) - np.asarray(new.origin, np.int64)
    lo = np.maximum(off, 0)
    hi = np.minimum(off + old.owner.shape, ids_new.shape)
    if np.any(off < 0) or np.any(off + old.owner.shape > ids_new.shape):
        return None  # the new grid does not cover the old one: the old owners outside it changed
    if np.all(hi > lo):
        src = tuple(slice(int(a - o), int(b - o)) for a, b, o in zip(lo, hi, off))
        dst = tuple(slice(int(a), int(b)) for a, b in zip(lo, hi))
        ids_old[dst] = old_ids[np.minimum(old.owner[src], len(old_ids) - 1)]
    return OwnerChanges(new, ids_new != ids_old)


def reassign(s: HierarchyState, *, changed: OwnerChanges | None = None) -> None:
    """Put every Gaussian where its owner is: cache Gaussians of inactive owners re-activate them,
    inactive submaps' Gaussians owned by another submap move there.

    ``changed``: where ownership changed since the last re-segmentation. An inactive submap whose bounds
    meet none of it and whose Gaussians are the ones the last check left (not in ``s.recheck``; free-space
    carving changes no centre) is skipped: its Gaussians have the owners they had then, when at most the
    flicker allowance had another, so checking it would move nothing. None: every inactive submap is checked.
    """
    # Owners of the cache rows, computed once: the ones staying are counted from it below.
    stay = s.owner(s.cache.mu) if s.cache.n else np.zeros(0, np.int32)
    if len(stay):
        idle = np.zeros(max(int(stay.max()), max(s.submaps, default=0)) + 1, dtype=bool)
        idle[[i for i, sm in s.submaps.items() if not sm.active]] = True
        idle[0] = False
        out = idle[stay]
        if out.any():
            arrays = {k: getattr(s.cache, k)[out] for k in FIELDS}
            own_out = stay[out]
            for o in np.flatnonzero(np.bincount(own_out)).tolist():
                file_into(s, s.submaps[o], {k: v[own_out == o] for k, v in arrays.items()})
            s.cache.remove(out)
            stay = stay[~out]
    n_stay = s.cache.n
    for sid in [i for i, sm in s.submaps.items() if not sm.active]:
        sm = s.submaps[sid]
        g = sm.gaussians
        if g is None or g.n == 0:
            continue
        if g.offloaded:
            s.recheck.add(sid)  # checked once paged in
            continue
        if changed is not None and sid not in s.recheck and not changed.meets(sm.lo, sm.hi):
            continue
        s.recheck.discard(sid)
        own = s.owner(g.centres())
        moved = (own != sid) & (own > 0) & np.isin(own, list(s.submaps))
        # A few Gaussians on a boundary that flickers between segmentations stay where they are (queries
        # see both sides anyway); a real change of ownership (split, merge, a grown room) moves them.
        if moved.sum() > max(50, 0.02 * g.n):
            move_out(s, sid, own, moved)
    # Rows appended to the cache since (moved into active submaps) follow the ones that stayed.
    own_all = np.concatenate([stay, s.owner(s.cache.mu[n_stay:])]) if s.cache.n > n_stay else stay
    counts = np.bincount(own_all, minlength=s.next_id) if s.cache.n else None
    for sid, sm in s.submaps.items():
        if sm.active:
            sm.num_gaussians = int(counts[sid]) if counts is not None and sid < len(counts) else 0
        elif sm.gaussians is not None:
            sm.num_gaussians = sm.gaussians.n
    # Empty submaps with no region left disappear.
    alive = set(np.flatnonzero(np.bincount(s.region_ids)).tolist()) if len(s.region_ids) else set()
    for sid in [i for i, sm in s.submaps.items() if i not in alive and sm.num_gaussians == 0]:
        del s.submaps[sid]
        s.edges = {k: e for k, e in s.edges.items() if sid not in k}


def move_out(s: HierarchyState, sid: int, own: np.ndarray, moved: np.ndarray) -> None:
    """Move the Gaussians of inactive submap ``sid`` whose owner (``own``) changed (``moved``) to that owner."""
    sm = s.submaps[sid]
    if sm.gaussians is None:
        raise ValueError(f"submap {sid} is active: its Gaussians are in the cache")
    rows = np.flatnonzero(moved)
    # Only the rows that leave are decoded; the ones that stay keep their encoding.
    arrays = sm.gaussians.decode_fields(tuple(FIELDS), rows)
    for o in np.unique(own[rows]):
        file_into(s, s.submaps[int(o)], {k: v[own[rows] == o] for k, v in arrays.items()})
    changed = column_minmax(arrays["mu"].astype(np.float64))
    g = sm.gaussians.spliced(rows, {k: v[:0] for k, v in arrays.items()})
    if g is None:  # unreachable: nothing new to encode
        raise ValueError(f"submap {sid}: removal failed to encode")
    walls = g.decode_fields(("mu", "logodds"))
    put_inactive(s, sm, g, sm.gaussians, changed=changed, wall_ijk=s.wall_ijk(walls["mu"], walls["logodds"]))


def file_into(s: HierarchyState, dst: Submap, part: dict[str, np.ndarray]) -> None:
    """Add Gaussians to submap ``dst`` (the cache when active, else its compact store)."""
    if dst.active:
        s.cache.append(**part)
        return
    if dst.gaussians is not None and dst.gaussians.offloaded:
        dst.gaussians.page_in()
    n_new = len(part["mu"])
    if n_new == 0:
        return
    c_lo, c_hi = column_minmax(np.asarray(part["mu"], np.float64))
    reach = compact_config(s).merge_radius
    changed = (c_lo - reach, c_hi + reach)
    prev = dst.gaussians
    # Handed over by a moved boundary, the newcomers may cover surfaces the submap saw too (from the other
    # side of the old boundary): merge them with what it holds, so a surface seen from both sides of the
    # old boundary is one layer of Gaussians, not two. A newcomer merges within the merge radius only, so
    # just the submap's Gaussians within that reach of the newcomers are decoded and re-encoded.
    rows = prev.rows_in(*changed) if prev is not None else np.zeros(0, np.int64)
    near = prev.decode_fields(tuple(FIELDS), rows) if prev is not None else {k: v[:0] for k, v in part.items()}
    store = GaussianStore.from_arrays(
        {k: np.concatenate([near[k], np.asarray(part[k], dtype=FIELDS[k][1])]) for k in FIELDS},
        cell_size=s.cfg.hash_cell,
    )
    if s.hcfg.compact_on_deactivate:
        # The merge pass visits the newcomers only: what changed lies within a merge radius of them.
        maintain(store, compact_config(s), cursor=store.n - n_new, budget=n_new)
    g = prev.spliced(rows, store.arrays()) if prev is not None else None
    if g is None:
        # The submap's first Gaussians, or newcomers beyond the int16 range of its anchor: encode all of it.
        if prev is not None:
            keep = np.ones(prev.n, dtype=bool)
            keep[rows] = False
            whole, fused = prev.to_arrays(), store.arrays()
            store = GaussianStore.from_arrays(
                {k: np.concatenate([whole[k][keep], fused[k]]) for k in FIELDS}, cell_size=s.cfg.hash_cell
            )
        store_inactive(s, dst, store, changed=changed)
        return
    walls = s.wall_ijk(store.mu, store.logodds)
    if len(walls):
        walls = unpack_keys(np.unique(pack_keys(np.concatenate([dst.wall_ijk, walls]).astype(np.int64))))
    else:
        walls = dst.wall_ijk
    b = store.bounds(sigmas=s.cfg.query_cutoff)
    if b is not None:
        dst.lo, dst.hi = np.minimum(dst.lo, b[0]), np.maximum(dst.hi, b[1])
    put_inactive(s, dst, g, prev, changed=changed, wall_ijk=walls.astype(np.int32))
