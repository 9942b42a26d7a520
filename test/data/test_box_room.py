"""The analytic box rooms (data.box_room): exact depth and labels, ground truth that matches the frames."""

from __future__ import annotations

import numpy as np

from gem_occ_ros.data.box_room import (
    Box,
    BoxRoom,
    Scene,
    intrinsics,
    look_at,
    pinhole_directions,
)
from gem_occ_ros.labels import CEILING, FLOOR, FURNITURE, STATE_OCCUPIED, WALL


def test_cast_hits_the_faces_and_the_boxes_exactly():
    scene = Scene(np.zeros(3), np.array([4.0, 3.0, 2.5]), [Box((3.0, 1.0, 0.0), (3.5, 2.0, 1.0), FURNITURE)])
    o = np.array([1.0, 1.5, 0.5])
    d = np.array([[-1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0], [0.0, 0.5, 0.0]])
    t, labels, axis = scene.cast(o, d)
    np.testing.assert_allclose(t, [1.0, 2.0, 0.5, 2.0, 3.0])
    assert labels.tolist() == [WALL, CEILING, FLOOR, FURNITURE, WALL]
    assert axis.tolist() == [0, 2, 2, -1, 1]  # -1: a box, not a face of the room


def test_render_depth_is_the_z_depth_of_the_surface():
    scene = Scene(np.zeros(3), np.array([4.0, 3.0, 2.5]))
    K = intrinsics(32, 24)
    T = look_at(np.array([1.0, 1.5, 1.2]), np.array([4.0, 1.5, 1.2]))  # straight at the wall x = 4
    depth, labels = scene.render(K, T, 32, 24)
    assert depth.dtype == np.float32 and labels.dtype == np.uint8
    rays = pinhole_directions(K, 32, 24) @ T[:3, :3].T
    hit = T[:3, 3] + depth[..., None].astype(np.float64) * rays
    front = (labels == WALL) & (np.abs(hit[..., 0] - 4.0) < 1e-5)
    assert front.mean() > 0.3
    np.testing.assert_allclose(depth[front], 3.0, rtol=1e-6)  # a plane facing the camera: one depth
    side = (labels == WALL) & ~front
    np.testing.assert_allclose(np.minimum(hit[side][:, 1], 3.0 - hit[side][:, 1]), 0.0, atol=1e-5)
    np.testing.assert_allclose(hit[labels == FLOOR][:, 2], 0.0, atol=1e-5)
    np.testing.assert_allclose(hit[labels == CEILING][:, 2], 2.5, atol=1e-5)


def test_transformed_scene_renders_the_same_frames_from_the_moved_camera():
    scene = Scene(np.zeros(3), np.array([5.0, 4.0, 2.8]), [Box((1.0, 0.8, 0.0), (1.8, 1.6, 0.75), 8)])
    M = np.eye(4)
    M[:3, :3] = [[0, -1, 0], [1, 0, 0], [0, 0, 1]]
    M[:3, 3] = [10.0, -3.0, 0.5]
    K = intrinsics(40, 30)
    T = look_at(np.array([2.5, 2.0, 1.4]), np.array([0.5, 1.0, 0.6]))
    d0, l0 = scene.render(K, T, 40, 30)
    d1, l1 = scene.transformed(M).render(K, M @ T, 40, 30)
    np.testing.assert_allclose(d1, d0, rtol=1e-5)
    assert (l1 == l0).mean() > 0.99  # pixels exactly on an edge may fall either side


def test_box_room_ground_truth_agrees_with_its_frames():
    room = BoxRoom(width=80, height=60)
    seen_labels: set[int] = set()
    for i in range(8):
        obs = room.observation(i, 8)
        assert obs.stamp == i / 15.0
        K, T = obs.K, obs.T_world_cam
        v, u = np.mgrid[0:60:3, 0:80:3]
        z = obs.depth[v, u].astype(np.float64)
        pc = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], -1).reshape(-1, 3)
        state, label = room.ground_truth(pc @ T[:3, :3].T + T[:3, 3])
        assert np.all(state == STATE_OCCUPIED)
        assert (label == obs.semantic[v, u].ravel()).mean() > 0.97  # corners belong to two faces
        seen_labels.update(np.unique(obs.semantic).tolist())
    assert {FLOOR, WALL, FURNITURE} <= seen_labels  # the block is in view of the circling, tilted camera
