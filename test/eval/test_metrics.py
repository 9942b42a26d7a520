"""Grid scores, progress AUC, memory per area and latency on small hand-made grids with known answers."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gem_occ_ros.data.grid import GridSpec
from gem_occ_ros.errors import InputError
from gem_occ_ros.eval.metrics import (
    explored_area_m2,
    mb_per_m2,
    progress_auc,
    query_grid,
    query_latency,
    score_grid,
)
from gem_occ_ros.types import QueryResult

U, F, O = 0, 1, 2  # query states
IGN = 255


def test_scores_of_a_hand_made_grid() -> None:
    # 8 voxels: target 2 floor (2), 1 wall (3), 3 free, 2 ignored.
    target = np.array([2, 2, 3, 0, 0, 0, IGN, IGN], dtype=np.uint8)
    state = np.array([O, U, O, F, O, U, O, F], dtype=np.uint8)
    label = np.array([2, 0, 2, 0, 3, 0, 5, 0], dtype=np.uint8)
    s = score_grid(state, label, target)
    # Occupied: predicted at 0, 2, 4 (6 is ignored); target at 0, 1, 2. tp=2 (0, 2), fp=1 (4), fn=1 (1).
    assert s.iou == pytest.approx(2 / 4)
    assert s.precision == pytest.approx(2 / 3)
    assert s.recall == pytest.approx(2 / 3)
    # floor: pred {0, 2}, gt {0, 1} -> 1/3; wall: pred {4}, gt {2} -> 0; other classes undefined.
    assert s.per_class["floor"] == pytest.approx(1 / 3)
    assert s.per_class["wall"] == 0.0
    assert math.isnan(s.per_class["chair"])  # voxel 6 predicted chair is outside the valid mask
    assert s.miou == pytest.approx((1 / 3 + 0.0) / 2)
    assert s.free_accuracy == pytest.approx(1 / 3)  # voxels 3, 4, 5: only 3 is called FREE
    assert s.unknown_rate == pytest.approx(2 / 6)
    assert (s.voxels, s.occupied_voxels, s.free_voxels) == (6, 3, 3)
    assert s.class_voxels["floor"] == 2


def test_free_voxels_never_enter_miou() -> None:
    target = np.array([0, 0, 0, 2], dtype=np.uint8)
    perfect = score_grid(np.array([F, F, F, O]), np.array([0, 0, 0, 2]), target)
    assert perfect.miou == 1.0 and perfect.iou == 1.0 and perfect.free_accuracy == 1.0
    # Free voxels called UNKNOWN cost free accuracy and the unknown rate, not IoU or mIoU.
    unsure = score_grid(np.array([U, U, U, O]), np.array([0, 0, 0, 2]), target)
    assert unsure.miou == 1.0 and unsure.iou == 1.0
    assert unsure.free_accuracy == 0.0 and unsure.unknown_rate == pytest.approx(3 / 4)


def test_size_mismatch_is_an_input_error() -> None:
    with pytest.raises(InputError):
        score_grid(np.zeros(3), np.zeros(3), np.zeros(4))


def test_progress_auc() -> None:
    # A map perfect from the first checkpoint on: triangle from (0, 0) to (0.5, 1), then 1.
    assert progress_auc(np.array([0.5, 1.0]), np.array([1.0, 1.0])) == pytest.approx(0.25 + 0.5)
    assert progress_auc(np.array([0.25, 0.5, 0.75, 1.0]), np.array([0.2, 0.4, 0.6, 0.8])) == pytest.approx(0.4)
    with pytest.raises(InputError):
        progress_auc(np.array([0.5, 0.4]), np.array([1.0, 1.0]))


def test_explored_area_and_mb_per_m2() -> None:
    g = GridSpec.make((0, 0, 0), 0.5, (4, 4, 3))
    seen = np.zeros(g.shape, dtype=bool)
    seen[0, 0, :] = True  # one column, counted once
    seen[1, 2, 1] = True
    assert explored_area_m2(seen, g) == pytest.approx(2 * 0.25)
    assert mb_per_m2(2_000_000, 0.5) == pytest.approx(4.0)
    assert math.isnan(mb_per_m2(10, 0.0))


class _Slab:
    """A map of a floor slab: OCCUPIED floor where z < 0.1 m, FREE above (box queries on cell centres)."""

    def query(self, points: np.ndarray) -> QueryResult:
        occ = points[:, 2] < 0.1
        n = len(points)
        st = np.where(occ, O, F).astype(np.uint8)
        return QueryResult(st, np.where(occ, 2, 0).astype(np.uint8), occ.astype(np.float32), np.ones(n, np.float32))

    def query_box(
        self, bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float
    ) -> tuple[tuple[int, int, int], QueryResult]:
        g = GridSpec.covering(bbox_min, bbox_max, resolution)
        return g.shape, self.query(g.centers().reshape(-1, 3))

    def bounds(self, *, sigmas: float = 1.0) -> tuple[np.ndarray, np.ndarray] | None:
        return None


def test_query_grid_reads_cell_centres_and_latency_reports_both_queries() -> None:
    g = GridSpec.make((0, 0, 0), 0.1, (3, 2, 4))
    st, lab = query_grid(_Slab(), g)
    assert st.shape == g.shape
    assert np.all(st[:, :, 0] == O) and np.all(lab[:, :, 0] == 2)
    assert np.all(st[:, :, 1:] == F)
    lat = query_latency(_Slab(), g, points=100, box_m=0.2, repeats=2)
    assert lat["points"] == 100 and lat["points_ms"] >= 0
    assert lat["box_cells"] == 2 * 2 * 2 and lat["box_ms"] >= 0
