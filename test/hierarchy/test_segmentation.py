"""Room segmentation from free space and wall evidence (gem_occ_ros/hierarchy/segmentation.py)."""

from __future__ import annotations

import numpy as np

from gem_occ_ros.core.spatial_hash import pack_keys, unpack_keys
from gem_occ_ros.hierarchy.segmentation import segment_rooms
from hierarchy.synthetic import VOXEL, rooms_in_a_row


def _segment(free, wall, **kw):
    opts = {"voxel": VOXEL, "door_width": 1.1, "min_room_area": 1.0}
    opts.update(kw)
    return segment_rooms(free, wall, **opts)


def test_doorway_separates_two_rooms_and_is_an_opening():
    free, wall, ranges = rooms_in_a_row((4.0, 3.0))
    seg = _segment(free, wall)
    assert len(seg.segments) == 2
    # Each room's interior is one segment.
    for lo, hi in ranges:
        pts = np.array([[x, 2.0, 1.0] for x in np.linspace(lo + 0.3, hi - 0.3, 7)])
        assert len(set(seg.lookup(pts))) == 1
    assert seg.lookup([[1.0, 2.0, 1.0]])[0] != seg.lookup([[6.0, 2.0, 1.0]])[0]
    (op,) = seg.openings
    # The opening is at the doorway (wall at x = 4.1 .. 4.2, door centred on y = 2.1, 0..2 m high).
    assert abs(op.center[0] - 4.15) < 0.3 and abs(op.center[1] - 2.1) < 0.3 and op.center[2] < 2.0


def test_wide_opening_is_one_room():
    free, wall, _ = rooms_in_a_row((4.0, 3.0), opening=3.0)
    seg = _segment(free, wall)
    assert len(seg.segments) == 1
    assert not seg.openings


def test_rooms_in_a_row_connect_only_to_neighbours():
    free, wall, _ = rooms_in_a_row((3.0, 4.0, 3.0))
    seg = _segment(free, wall)
    assert len(seg.segments) == 3
    pairs = {op.labels for op in seg.openings}
    a, b, c = (int(seg.lookup([[x, 2.0, 1.0]])[0]) for x in (1.5, 5.0, 8.5))
    assert pairs == {tuple(sorted((a, b))), tuple(sorted((b, c)))}


def test_wall_voxels_belong_to_the_side_they_face():
    free, wall, _ = rooms_in_a_row((4.0, 4.0))
    seg = _segment(free, wall)
    left, right = seg.lookup([[2.0, 2.0, 1.0], [6.0, 2.0, 1.0]])
    # The partition at x 4.1..4.2 (one voxel): its faces at x = 4.1 (left) and 4.2 (right).
    assert seg.lookup([[4.09, 1.0, 2.3]])[0] == left
    assert seg.lookup([[4.21, 1.0, 2.3]])[0] == right


def test_small_cores_are_absorbed():
    free, wall, _ = rooms_in_a_row((4.0, 1.2), depth=1.2)
    seg = _segment(free, wall, min_room_area=2.0)
    assert len(seg.segments) == 1


def test_no_free_space_gives_none_and_keys_decode():
    assert segment_rooms(np.zeros((0, 3)), np.zeros((0, 3)), voxel=0.1, door_width=1.0, min_room_area=1.0) is None
    ijk = np.array([[0, 0, 0], [-5, 7, 1_000], [1 << 19, -(1 << 19), 3]])
    off, m = 1 << 20, (1 << 21) - 1
    keys = ((ijk[:, 0] + off) & m) << 42 | ((ijk[:, 1] + off) & m) << 21 | ((ijk[:, 2] + off) & m)
    assert np.array_equal(unpack_keys(keys), ijk) and np.array_equal(pack_keys(ijk), keys)


def test_unseen_thin_wall_between_coarse_voxels_is_no_opening():
    # Rooms A | B | C with one door (A-B); C is closed off from B by a partition (x index 82, 0.1 m) whose
    # wall evidence is missing over a patch, as where furniture hid it. Rays never cross the wall, so at the
    # free voxel (0.1 m) B's and C's free space stay apart; a 0.2 m segmentation voxel holds the partition
    # and one free voxel of C.
    free, wall, _ = rooms_in_a_row((4.0, 4.0, 4.0))
    free = free[free[:, 0] != 82]  # the B-C doorway closed: no free voxel in the partition
    closed = np.array([[82, y, z] for y in range(1, 41) for z in range(25)])
    wall = np.unique(np.concatenate([wall, closed]), axis=0)
    unseen = (wall[:, 0] == 82) & (wall[:, 1] >= 5) & (wall[:, 1] < 12) & (wall[:, 2] >= 3) & (wall[:, 2] < 10)
    wall = wall[~unseen]
    opts = {"voxel": 2 * VOXEL, "door_width": 1.1, "min_room_area": 1.0}

    def rooms_paired(seg):
        a, b, c = (int(seg.lookup([[x, 2.0, 1.0]])[0]) for x in (2.0, 6.0, 10.0))
        assert len({a, b, c}) == 3
        names = {a: "A", b: "B", c: "C"}
        return {"".join(sorted(names[p] for p in op.labels)) for op in seg.openings}

    # Without the fine voxels (segmentation voxels free when any fine one is): B and C touch through the wall.
    coarse_only = segment_rooms(free // 2, wall // 2, **opts)
    assert rooms_paired(coarse_only) == {"AB", "BC"}
    # With them, connected only through faces free space crosses at the fine voxel: only the doorway.
    seg = segment_rooms(free, wall, free_factor=2, **opts)
    assert rooms_paired(seg) == {"AB"}
    (op,) = seg.openings
    assert abs(op.center[0] - 4.15) < 0.3 and abs(op.center[1] - 2.1) < 0.3
    # A fine voxel listed twice (the cache and a submap both hold it) changes nothing.
    again = segment_rooms(np.concatenate([free, free[free[:, 0] == 83]]), wall, free_factor=2, **opts)
    assert rooms_paired(again) == {"AB"}


def test_room_cores_are_the_open_voxels_farther_than_half_a_door_from_walls_of_their_slice():
    from scipy import ndimage

    from gem_occ_ros.hierarchy.seg_grid import core_mask

    rng = np.random.default_rng(4)
    wall = rng.random((40, 30, 5)) < 0.02
    wall[:, :, 3] = False  # a slice without walls: every open voxel of it is core
    open_ = ~wall & (rng.random(wall.shape) < 0.9)
    for voxel, door in ((0.2, 1.1), (0.1, 0.9), (0.3, 2.0)):
        dist = np.full(wall.shape, np.inf)
        for k in range(wall.shape[2]):
            if wall[:, :, k].any():
                dist[:, :, k] = ndimage.distance_transform_edt(~wall[:, :, k])
        expected = open_ & (dist * voxel > 0.5 * door)
        assert np.array_equal(core_mask(open_, wall, voxel=voxel, radius=0.5 * door), expected)
