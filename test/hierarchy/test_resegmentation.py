"""Re-segmentation: a submap splits when a wall with a door appears, and merges back when it goes."""

from __future__ import annotations

import numpy as np

from gem_occ_ros.core.freespace import FreeSpaceCache
from gem_occ_ros.core.spatial_hash import pack_keys
from gem_occ_ros.core.store import GaussianStore
from gem_occ_ros.hierarchy.memory import HierarchicalMemory
from hierarchy.conftest import small_config
from hierarchy.synthetic import VOXEL, rooms_in_a_row


def _keys(ijk: np.ndarray) -> np.ndarray:
    return pack_keys(ijk)


def _world(mem: HierarchicalMemory, free_ijk: np.ndarray, wall_ijk: np.ndarray) -> None:
    """Give the memory this free space and wall Gaussians (one per wall voxel, at its centre)."""
    n = len(free_ijk)
    mem.shared.free = FreeSpaceCache.from_arrays(
        {"keys": _keys(free_ijk), "counts": np.ones(n, np.int64), "masks": np.full(n, -1, np.int64)}, voxel=VOXEL
    )
    mu = (wall_ijk + 0.5) * VOXEL
    mem.shared.cache = GaussianStore.from_arrays({"mu": mu, "logodds": np.full(len(mu), 2.0)}, cell_size=0.1)


def test_split_when_a_door_appears_and_merge_when_it_goes():
    mem = HierarchicalMemory(small_config(segment_voxel=0.1))
    open_free, open_wall, _ = rooms_in_a_row((4.0, 3.0), opening=3.5)
    door_free, door_wall, _ = rooms_in_a_row((4.0, 3.0))
    _world(mem, open_free, open_wall)
    mem.resegment()
    assert len(mem.shared.submaps) == 1
    (first,) = mem.shared.submaps
    # Later evidence: a wall with a doorway between the two halves.
    _world(mem, door_free, door_wall)
    mem.resegment()
    assert len(mem.shared.submaps) == 2 and first in mem.shared.submaps
    split = [e for e in mem.events if e[0] == "split"]
    assert split and split[-1][2] == (first,)
    (edge,) = mem.submap_graph().edges
    assert abs(edge.doorway[0] - 4.15) < 0.3
    # The wall turns out not to be there (its Gaussians lose their support): the two are one room again.
    _world(mem, open_free, open_wall)
    mem.resegment()
    assert len(mem.shared.submaps) == 1 and first in mem.shared.submaps
    assert any(e[0] == "merge" and e[1] == first for e in mem.events)
    assert not mem.submap_graph().edges
