"""Progress AUC and revisit consistency of maps whose answers are known, over a three-step sequence."""

from __future__ import annotations

import numpy as np
import pytest

from gem_occ_ros.data.grid import GridSpec
from gem_occ_ros.data.scene import Box, Room, Scene
from gem_occ_ros.eval.ground_truth import eval_scene
from gem_occ_ros.eval.online import OnlineEvaluator, checkpoint_steps
from gem_occ_ros.labels import CHAIR, WALL
from gem_occ_ros.types import QueryResult

from .test_ground_truth import _view

GRID = GridSpec.make((0.0, -0.3, -0.3), 0.05, (60, 24, 24))
SCENE = Scene(
    "room",
    0,
    [Box((2.0, -0.3, -0.3), (2.4, 0.9, 0.9), WALL, 0)],
    [Room(1, "room", 0, (0.0, -0.3, -0.3), (2.0, 0.9, 0.9))],
)


class _GridMap:
    """A map answering fixed states and labels on GRID's cells."""

    def __init__(self, state: np.ndarray, label: np.ndarray) -> None:
        self.state, self.label = state, label

    def query_box(
        self, bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float
    ) -> tuple[tuple[int, int, int], QueryResult]:
        n = self.state.size
        z = np.zeros(n, np.float32)
        return GRID.shape, QueryResult(self.state.ravel(), self.label.ravel(), z, z)

    def bounds(self, *, sigmas: float = 1.0) -> tuple[np.ndarray, np.ndarray] | None:
        return None


def _run(maps: list[_GridMap]) -> OnlineEvaluator:
    # Step 0 and 2 look at the wall; step 1 looks the other way at nothing (invalid depth): the camera is away.
    ev = OnlineEvaluator(eval_scene(SCENE, GRID), 3, checkpoints=3)
    steps = [[_view(0.0, 2.0)], [_view(0.0, 0.0, looking=-1.0)], [_view(0.0, 2.0)]]
    for i, views in enumerate(steps):
        ev.observe(i, views)
        if ev.due(i):
            ev.checkpoint(maps[i], i)
    return ev


def _oracle() -> tuple[np.ndarray, np.ndarray]:
    tgt = _run([_GridMap(np.zeros(GRID.shape, np.uint8), np.zeros(GRID.shape, np.uint8))] * 3).target()
    state = np.where(tgt.occupied(), 2, np.where(tgt.free(), 1, 0)).astype(np.uint8)
    return state, np.where(tgt.occupied(), WALL, 0).astype(np.uint8)


def test_checkpoints_are_regular_and_end_on_the_last_step() -> None:
    assert checkpoint_steps(10, 5) == [1, 3, 5, 7, 9]
    assert checkpoint_steps(3, 10) == [0, 1, 2]


def test_a_map_right_from_the_start_and_stable() -> None:
    st, lab = _oracle()
    m = _GridMap(st, lab)
    s = _run([m, m, m]).finish()
    assert s.iou == [1.0, 1.0, 1.0]
    assert s.progress_auc == pytest.approx(0.5 / 3 + 2 / 3)
    assert s.revisit_consistency == 1.0
    assert s.revisited_voxels == int((st > 0).sum())


def test_a_map_that_relabels_the_wall_on_the_revisit() -> None:
    st, lab = _oracle()
    relabelled = np.where(lab == WALL, CHAIR, 0).astype(np.uint8)
    empty = _GridMap(np.zeros_like(st), np.zeros_like(lab))
    s = _run([_GridMap(st, lab), empty, _GridMap(st, relabelled)]).finish()
    occupied, known = int((st == 2).sum()), int((st > 0).sum())
    assert s.revisit_consistency == pytest.approx((known - occupied) / known)  # free voxels stayed free
    assert s.iou == [1.0, 0.0, 1.0]  # the label does not enter occupancy IoU
    assert s.progress_auc == pytest.approx(0.5 / 3 + 0.5 / 3 + 0.5 / 3)


def test_depth_beyond_the_map_range_counts_as_not_seen() -> None:
    from gem_occ_ros.eval.online import step_views
    from gem_occ_ros.types import Observation

    depth = np.array([[1.0, 4.0], [6.0, 0.0]], np.float32)
    obs = Observation(stamp=0.0, rgb=np.zeros((2, 2, 3), np.uint8), K=np.eye(3), T_world_cam=np.eye(4), depth=depth)
    ((_, _, kept),) = step_views(obs, max_range=5.0)
    np.testing.assert_array_equal(kept, [[1.0, 4.0], [0.0, 0.0]])
    ((_, _, every),) = step_views(obs)
    np.testing.assert_array_equal(every, depth)
