"""Surface ground truth and the visibility masks on small hand-made scenes with known answers."""

from __future__ import annotations

import numpy as np

from gem_occ_ros.data.grid import GridSpec
from gem_occ_ros.data.scene import Box, Room, Scene
from gem_occ_ros.eval.ground_truth import build_target, eval_scene, surface_from_solid, surface_labels
from gem_occ_ros.labels import CHAIR, FLOOR, WALL

G = GridSpec.make((0.0, 0.0, 0.0), 0.1, (6, 6, 6))


def _scene(*boxes: Box) -> Scene:
    return Scene("room", 0, list(boxes), [Room(1, "room", 0, (0.0, 0.0, 0.0), (0.6, 0.6, 0.6))])


def test_a_cube_marks_its_shell_not_its_interior() -> None:
    s = surface_labels(_scene(Box((0.1, 0.1, 0.1), (0.4, 0.4, 0.4), WALL, 0)), G)
    assert int((s == WALL).sum()) == 26  # 3x3x3 voxels, the middle one holds no surface
    assert s[2, 2, 2] == 0
    # Faces on voxel faces belong to the voxel on the solid side: nothing at index 0 or 4.
    assert not s[0].any() and not s[4].any()


def test_faces_pressed_together_are_no_surface() -> None:
    # The same cube as two boxes meeting at x = 0.25, inside the middle voxel column.
    a = Box((0.1, 0.1, 0.1), (0.25, 0.4, 0.4), WALL, 0)
    b = Box((0.25, 0.1, 0.1), (0.4, 0.4, 0.4), WALL, 0)
    s = surface_labels(_scene(a, b), G)
    assert int((s > 0).sum()) == 26 and s[2, 2, 2] == 0


def test_an_off_grid_face_marks_the_voxel_it_crosses_and_small_classes_win() -> None:
    slab = Box((0.0, 0.0, 0.0), (0.6, 0.6, 0.13), FLOOR, 0)  # top face at z = 0.13, inside voxel layer 1
    chair = Box((0.2, 0.2, 0.13), (0.3, 0.3, 0.33), CHAIR, 0)
    s = surface_labels(_scene(slab, chair), G)
    assert s[4, 4, 1] == FLOOR and s[4, 4, 0] == FLOOR  # top face in layer 1, bottom face z = 0 in layer 0
    assert s[2, 2, 1] == CHAIR  # floor and chair faces share the voxel: the chair wins
    assert s[2, 2, 2] == CHAIR and s[2, 2, 3] == CHAIR and s[2, 2, 4] == 0


def test_surface_from_a_stored_solid_grid() -> None:
    solid = np.zeros((5, 5, 5), dtype=np.uint8)
    solid[1:4, 1:4, 1:4] = WALL
    solid[0] = 255  # outside the annotated support is not open space
    s = surface_from_solid(solid)
    # The face towards x = 0 meets only ignored voxels there: its middle voxel has no empty neighbour.
    assert int((s == WALL).sum()) == 25 and s[2, 2, 2] == 0 and s[1, 2, 2] == 0 and s[1, 1, 1] == WALL


def _view(x_cam: float, depth: float, *, looking: float = 1.0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A 9x9 pinhole camera at (x_cam, 0.3, 0.3) looking along +x (or -x), every pixel at ``depth``."""
    K = np.array([[6.0, 0.0, 4.0], [0.0, 6.0, 4.0], [0.0, 0.0, 1.0]])
    T = np.eye(4)
    # Optical axes: z forward = +x (or -x) world, x right = -y (or +y), y down = -z.
    T[:3, :3] = np.array([[0.0, 0.0, looking], [-looking, 0.0, 0.0], [0.0, -1.0, 0.0]])
    T[:3, 3] = (x_cam, 0.3, 0.3)
    return K, T, np.full((9, 9), depth, dtype=np.float32)


def test_target_is_free_in_front_occupied_at_the_first_hit_unknown_behind() -> None:
    grid = GridSpec.make((0.0, -0.3, -0.3), 0.05, (60, 24, 24))
    wall = Box((2.0, -0.3, -0.3), (2.4, 0.9, 0.9), WALL, 0)
    scene = Scene("room", 0, [wall], [Room(1, "room", 0, (0.0, -0.3, -0.3), (2.0, 0.9, 0.9))])
    es = eval_scene(scene, grid)
    tgt = build_target(es, [[_view(0.0, 2.0)]])
    i_front, i_back = 40, 47  # voxels [2.0, 2.05] and [2.35, 2.4] along x
    row = (slice(None), 12, 12)  # the ray along the optical axis
    occ, free, seen = tgt.occupied()[row], tgt.free()[row], tgt.observed()[row]
    assert occ[i_front] and occ.sum() == 1  # the back face at 2.4 m is hidden behind the wall
    assert not occ[i_back]
    assert free[5:38].all()  # between the camera and the hit
    assert not free[40:].any()  # nothing behind the surface is free
    assert not seen[45:].any()
    labels = tgt.labels()
    assert labels[i_front, 12, 12] == WALL and labels[20, 12, 12] == 0 and labels[i_back, 12, 12] == 255
