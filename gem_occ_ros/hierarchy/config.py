"""Configuration of the hierarchical memory (section ``hierarchy``).

The segmentation rule these parameters drive is described in ``docs/hierarchy.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

from gem_occ_ros.config_section import ConfigSection, param
from gem_occ_ros.errors import ConfigError

__all__ = ["HierarchyConfig"]


@dataclass
class HierarchyConfig(ConfigSection):
    """Local cache, room-level submaps and building graph."""

    enabled: bool = param(True, "Hierarchical memory (false = one flat Gaussian store)")
    # --- room segmentation from the map (free-space connectivity, doorway-sized openings, wall evidence)
    segment_period: int = param(
        10, "Re-segment the explored space into rooms every n integrated observations", min=1, max=10000
    )
    segment_min_growth: float = param(
        0.0,
        "A period observation re-segments only if the local cache's free space grew by at least this share "
        "(new voxels / voxels it holds) since the last segmentation: revisiting mapped rooms adds none "
        "(0.01: -8 % integrate time on a 27-room building, see docs/hierarchy.md); 0 = every period",
        min=0.0,
        max=1.0,
    )
    segment_lag: int = param(
        5,
        "A re-segmentation reads the map on its period observation and is applied this many observations "
        "later (or on the next period observation, if that comes first); 0 = applied on the period "
        "observation itself",
        min=0,
        max=10000,
    )
    worker_thread: bool = param(
        True,
        "Compute re-segmentations, and the merge / prune and encoding of submaps leaving the cache, on worker "
        "threads while the next observations integrate (the same map as computing them on the spot: inputs "
        "and points of use are fixed, see docs/hierarchy.md); false = on the integrating thread",
    )
    segment_voxel: float = param(
        0.2,
        "Voxel (m) of the segmentation grid, rounded to a multiple of mapper.free_voxel (coarser = faster)",
        min=0.01,
        max=1.0,
    )
    door_width: float = param(
        1.1,
        "Widest opening (m) that still separates two rooms: free space is eroded by half of it, measured "
        "horizontally from wall evidence, so passages narrower than this cut room cores apart",
        min=0.2,
        max=5.0,
    )
    min_room_area: float = param(
        1.0, "Room cores whose floor footprint is below this (m^2) are absorbed by their neighbours", min=0.0, max=100.0
    )
    min_opening_voxels: int = param(
        4, "Free voxels two segments must share to record an opening (graph edge) between them", min=1, max=10000
    )
    wall_min_logodds: float = param(
        0.0, "Gaussians with log-odds above this are wall evidence for the segmentation", min=-20.0, max=20.0
    )
    max_grid_voxels: int = param(
        40_000_000, "Upper bound on the voxels of the segmentation grid (larger maps use coarser voxels)", min=1000
    )
    level_tolerance: float = param(
        1.0, "Submaps whose floors differ by less than this (m) share a floor level", min=0.05, max=10.0
    )
    # --- local cache
    deactivate_after: int = param(
        6, "A submap leaves the local cache after this many observations without evidence in it", min=1, max=100000
    )
    deactivate_after_max: int = param(
        48,
        "Hysteresis of paging: a submap paged back in within this many observations of leaving the cache "
        "waits twice as long (up to this) before it leaves again, so a room glimpsed again and again stays "
        "in the cache instead of being compacted, encoded and filed each time; one that stays away this long "
        "starts over at deactivate_after. <= deactivate_after = no hysteresis",
        min=1,
        max=100000,
    )
    deactivate_per_frame: int = param(
        1,
        "At most this many expired submaps leave the cache at a time, at the start of the next observation "
        "once no other step of the hierarchy is waiting (bounds the per-frame work, docs/hierarchy.md); "
        "0 = all at once",
        min=0,
        max=100000,
    )
    activate_fraction: float = param(
        0.05,
        "An inactive submap is paged into the cache when this share of a frame's sampled points falls in it "
        "(or the camera is in it); a smaller share is a glimpse (see fuse_glimpses)",
        min=0.0,
        max=1.0,
    )
    fuse_glimpses: bool = param(
        False,
        "Fuse a glimpse's surface evidence (in an inactive submap not paged in) into that submap in place "
        "(its Gaussians near the evidence decoded, matched, fused and re-encoded: closer to the flat map, "
        "slower per frame); false = only the glimpse's free space is used (it carves the submap in place)",
    )
    ray_samples: int = param(
        3, "Points per sampled ray (between camera and hit) that mark the submaps a frame touches", min=0, max=32
    )
    # --- compaction and the memory budget
    compact_on_deactivate: bool = param(True, "Run merge / prune over a submap when it leaves the cache")
    compact_merge_scale: float = param(
        0.5,
        "The merge pass on deactivation (over the Gaussians changed since the submap's last one) uses "
        "mapper.merge_radius and merge_mahalanobis times this (1 = the flat memory's merge: fewer Gaussians "
        "and faster local queries, but a lower IoU than flat, docs/hierarchy.md)",
        min=0.0,
        max=1.0,
    )
    float16: bool = param(
        True, "Store inactive submaps compactly (int16 centres, float16 covariance / log-odds, uint8 classes)"
    )
    memory_budget_mb: float = param(
        0.0,
        "Resident map memory budget (MB); beyond it the policy applies to the oldest inactive submaps; 0 = none",
        min=0.0,
        max=1e6,
    )
    budget_policy: str = param(
        "offload",
        "When over budget: offload = write the oldest inactive submaps to disk (paged back in on query or revisit); "
        "coarsen = merge them with twice the merge radius",
        choices=("offload", "coarsen"),
    )
    offload_dir: str = param("", "Folder for offloaded submaps; empty = a temporary folder")
    # --- queries
    query_margin: float = param(
        0.15, "A query visits the submaps whose bounds, grown by this (m), contain it", min=0.0, max=5.0
    )

    lod_voxel: float = param(
        0.2,
        "Voxel (m) of the level-of-detail summary every inactive submap keeps (its exact dense answer on "
        "samples of mapper.box_sample_resolution, at most 4 per axis, pooled to this voxel; 14 B per voxel); "
        "0 = no summaries",
        min=0.0,
        max=2.0,
    )
    lod_refresh: str = param(
        "query",
        "When stale summaries (of inactive submaps changed since) are recomputed: query = before the next "
        "level-of-detail box query or save (integrating pays nothing; a query pays for what changed since the "
        "last one, and a summary a read view computed is kept by the map); observation = at the end of every "
        "observation (queries never wait; about 50 ms per observation on a 27-room building)",
        choices=("query", "observation"),
    )
    lod_queries: bool = param(
        True,
        "Box queries at a resolution >= lod_voxel answer inactive submaps from their summaries (the local "
        "cache exactly); false = every box query exact (HierarchicalMemory.query_box(exact=True) per query)",
    )

    def validate(self, *, prefix: str = "") -> None:
        if self.door_width <= 0:
            raise ConfigError(f"{prefix}door_width: must be positive")
