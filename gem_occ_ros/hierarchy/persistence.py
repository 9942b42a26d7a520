"""Persistence of the hierarchical memory: its (header, arrays) for a map file, the inverse, and a flat view.

Arrays are named ``hier_c_*`` (cache store), ``hier_f_*`` (active free cache), ``hier_s<id>_*`` (an inactive
submap's compact Gaussians and wall voxels), ``hier_sf<id>_*`` (a submap's compact free voxels) and
``hier_region_* / hier_seg_ids / hier_owner*`` (the segmentation), so ids survive a reload; ``hier_l<id>_*``
an inactive submap's level-of-detail summary (rebuilt on load when absent or of another ``lod_voxel``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from gem_occ_ros.core.freespace import FreeSpaceCache
from gem_occ_ros.core.spatial_hash import unpack_keys
from gem_occ_ros.core.store import FIELDS, GaussianStore
from gem_occ_ros.errors import MapFormatError
from gem_occ_ros.hierarchy import lod
from gem_occ_ros.hierarchy.compact import COMPACT_EXTRA, CompactFree, CompactGaussians
from gem_occ_ros.hierarchy.graph import GraphEdge
from gem_occ_ros.hierarchy.segmentation import Segmentation
from gem_occ_ros.hierarchy.state import HierarchyState
from gem_occ_ros.hierarchy.submap import Submap
from gem_occ_ros.hierarchy.summary import LodSummary
from gem_occ_ros.hierarchy.topology import submap_graph

__all__ = ["dump", "flat_arrays", "restore"]


def dump(s: HierarchyState) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """(header, arrays) for the map file: cache, compact submaps, free cache, graph, segmentation."""
    lod.refresh(s)
    arrays: dict[str, np.ndarray] = {f"hier_c_{k}": v for k, v in s.cache.arrays().items()}
    arrays.update({f"hier_f_{k}": v for k, v in s.free.arrays().items()})
    subs = []
    for sid, sm in sorted(s.submaps.items()):
        d = {
            "id": sid, "lo": sm.lo.tolist(), "hi": sm.hi.tolist(), "floor_z": sm.floor_z, "area": sm.area,
            "last_touch": sm.last_touch, "last_update_ns": sm.last_update_ns, "floor_level": sm.floor_level,
            "created": sm.created, "num_gaussians": sm.num_gaussians, "active": sm.active,
            # None until compacted: the header is plain JSON (no -Infinity).
            "compacted_stamp": sm.compacted_stamp if np.isfinite(sm.compacted_stamp) else None,
            "linger": sm.linger, "left_at": sm.left_at,
        }  # fmt: skip
        if sm.gaussians is not None:
            d["float16"] = sm.gaussians.float16
            d["anchor"] = sm.gaussians.anchor.tolist()
            for k, v in sm.gaussians.arrays().items():
                arrays[f"hier_s{sid}_{k}"] = v
            arrays[f"hier_s{sid}_wall"] = sm.wall_ijk
        if sm.free is not None:
            for k, v in sm.free.to_arrays().items():
                arrays[f"hier_sf{sid}_{k}"] = v
        if sm.lod is not None:
            d["lod"] = sm.lod.header()
            for k, v in sm.lod.arrays().items():
                arrays[f"hier_l{sid}_{k}"] = v
        subs.append(d)
    arrays["hier_region_keys"] = s.region_keys
    arrays["hier_region_ids"] = s.region_ids
    arrays["hier_seg_ids"] = s.seg_ids
    if s.seg is not None:
        arrays["hier_owner"] = s.seg.owner
        arrays["hier_owner_origin"] = np.asarray(s.seg.origin, np.int64)
    header = {
        "submaps": subs,
        "graph": submap_graph(s).to_dict(),
        "edges": [e.to_dict() for _, e in sorted(s.edges.items())],
        "seg_voxel": s.seg.voxel if s.seg is not None else s.free.voxel,
        "frames": s.frames, "current": s.current, "cursor": s.cursor, "next_id": s.next_id,
        "recheck": sorted(s.recheck), "unfiled": s.unfiled,
        "leave_next": list(s.leave_next), "reassign_due": s.reassign_due,
        "maintain_due": s.maintain_due,
    }  # fmt: skip
    return header, arrays


def restore(s: HierarchyState, header: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
    """Fill the empty state ``s`` from what :func:`dump` wrote; MapFormatError when parts are missing."""
    try:
        s.cache = GaussianStore.from_arrays({k: arrays[f"hier_c_{k}"] for k in FIELDS}, cell_size=s.cfg.hash_cell)
        s.free = FreeSpaceCache.from_arrays(
            {k: arrays[f"hier_f_{k}"] for k in ("keys", "counts", "masks")}, voxel=s.cfg.free_voxel
        )
        s.reset_free_bounds(unpack_keys(arrays["hier_f_keys"]))
        for d in header["submaps"]:
            sid = int(d["id"])
            sm = Submap(
                sid, np.asarray(d["lo"], float), np.asarray(d["hi"], float), floor_z=float(d["floor_z"]),
                area=float(d["area"]), last_touch=int(d["last_touch"]), last_update_ns=int(d["last_update_ns"]),
                floor_level=int(d["floor_level"]), created=int(d["created"]), num_gaussians=int(d["num_gaussians"]),
                compacted_stamp=-np.inf if d.get("compacted_stamp") is None else float(d["compacted_stamp"]),
                linger=int(d.get("linger", 0)), left_at=int(d.get("left_at", -1)),
            )  # fmt: skip
            if not d["active"]:
                g = {k: arrays[f"hier_s{sid}_{k}"] for k in FIELDS}
                # Version 1 and 2 files have no labelled share: their Gaussians decode as labelled.
                g.update({k: arrays[f"hier_s{sid}_{k}"] for k in COMPACT_EXTRA if f"hier_s{sid}_{k}" in arrays})
                sm.gaussians = CompactGaussians(g, anchor=np.asarray(d["anchor"]), float16=bool(d["float16"]))
                sm.wall_ijk = arrays[f"hier_s{sid}_wall"]
                if s.hcfg.lod_voxel > 0 and isinstance(d.get("lod"), dict):
                    prefix = f"hier_l{sid}_"
                    got = LodSummary.from_file(
                        d["lod"], {k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)}
                    )
                    # One of another voxel (or sampling) is rebuilt below.
                    if (got.voxel, got.sub) == (s.hcfg.lod_voxel, lod.sample_step(s)[0]):
                        sm.lod = got
            if f"hier_sf{sid}_keys" in arrays:
                sm.free = CompactFree(
                    arrays[f"hier_sf{sid}_keys"],
                    arrays[f"hier_sf{sid}_counts"],
                    arrays[f"hier_sf{sid}_masks"],
                    voxel=s.cfg.free_voxel,
                )
            s.submaps[sid] = sm
        s.edges = {}
        for e in header["edges"]:
            ge = GraphEdge.from_dict(e)
            s.edges[(ge.from_id, ge.to_id)] = ge
        s.region_keys = np.asarray(arrays["hier_region_keys"], np.int64)
        s.region_ids = np.asarray(arrays["hier_region_ids"], np.int32)
        s.seg_ids = np.asarray(arrays["hier_seg_ids"], np.int32)
        if "hier_owner" in arrays:
            owner = arrays["hier_owner"]
            s.seg = Segmentation(
                origin=np.asarray(arrays["hier_owner_origin"], np.int64),
                voxel=float(header["seg_voxel"]),
                owner=owner,
                open_labels=np.zeros((0, 0, 0), np.int16),
            )
        s.frames = int(header["frames"])
        s.current = int(header["current"])
        s.cursor = int(header["cursor"])
        s.next_id = int(header["next_id"])
        # Files without the list: every inactive submap is re-assigned in full (the same outcome, slower).
        recheck = header.get("recheck", [i for i, sm in s.submaps.items() if not sm.active])
        s.recheck = {int(i) for i in recheck}
        s.unfiled = bool(header.get("unfiled", False))
        s.leave_next = tuple(int(i) for i in header.get("leave_next", []))
        # Where ownership changed is not kept: the re-assignment checks every submap (the same map).
        s.reassign_due = bool(header.get("reassign_due", False))
        s.maintain_due = int(header.get("maintain_due", -1))
    except (KeyError, TypeError, ValueError) as exc:
        raise MapFormatError(f"hierarchy state is incomplete or malformed: {exc}") from exc
    # Maps written without summaries (or with another lod_voxel) get them now.
    lod.refresh(s)


def flat_arrays(s: HierarchyState) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """(Gaussian fields of the cache and every inactive submap, the merged free arrays of the whole map)."""
    parts = [s.cache.arrays()] + [sm.gaussians.to_arrays() for sm in s.submaps.values() if sm.gaussians is not None]
    gaussians: dict[str, np.ndarray] = {
        k: np.concatenate([p[k] for p in parts]).astype(dt) for k, (_, dt) in FIELDS.items()
    }
    free = FreeSpaceCache.from_arrays(s.free.arrays(), voxel=s.free.voxel)
    for sm in s.submaps.values():
        if sm.free is not None:
            free.extend(FreeSpaceCache.from_arrays(sm.free.to_arrays(), voxel=s.free.voxel))
    return gaussians, free.arrays()
