"""PredictorMetrics against figures computed by hand on tiny inputs (the arithmetic is in the comments)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from gem_occ_ros.labels import NUM_CLASSES
from gem_occ_ros.predictor.metrics import PredictorMetrics

# Frame A, 2x2. Valid ground truth: 1, 2, 4 (0 is invalid and its prediction 9 is ignored).
#   gt 1.0, pred 1.1: |e|/g = 0.1, e^2/g = 0.01, max(p/g, g/p) = 1.1  -> delta1
#   gt 2.0, pred 3.0: |e|/g = 0.5, e^2/g = 0.5,  ratio 1.5            -> not delta1
#   gt 4.0, pred 2.0: |e|/g = 0.5, e^2/g = 1.0,  ratio g/p = 2.0      -> not delta1 (p/g = 0.5 alone would pass)
GT_A = np.array([[1.0, 2.0], [4.0, 0.0]], np.float32)
PRED_A = np.array([[1.1, 3.0], [2.0, 9.0]], np.float32)
# Frame B, 1x2. The NaN ground truth is ignored.
#   gt 2.0, pred 2.4: |e|/g = 0.2, e^2/g = 0.08, ratio 1.2            -> delta1
GT_B = np.array([[2.0, np.nan]], np.float32)
PRED_B = np.array([[2.4, 1.0]], np.float32)
# Over the 4 valid pixels of both frames (pixel-weighted, not a mean of per-frame means):
#   AbsRel = (0.1 + 0.5 + 0.5 + 0.2) / 4 = 1.3 / 4 = 0.325      (per-frame means would give 0.2833)
#   SqRel  = (0.01 + 0.5 + 1.0 + 0.08) / 4 = 1.59 / 4 = 0.3975
#   delta1 = 2 / 4 = 0.5
ABS_REL, SQ_REL, DELTA1 = 0.325, 0.3975, 0.5

# Semantics of frame A's companion image, 1x9 (class ids; 0 = empty and 255 = unknown are not labelled):
GT_SEM = np.array([[2, 2, 2, 2, 3, 3, 3, 0, 255]], np.uint8)
PRED_SEM = np.array([[2, 2, 2, 3, 3, 3, 8, 5, 5]], np.uint8)
# Labelled pixels: the first 7; correct: 1 1 1 0 1 1 0 (5 of 7).
#   floor (2): tp 3, gt 4, predicted 3 -> union 4 + 3 - 3 = 4 -> IoU 3/4
#   wall  (3): tp 2, gt 3, predicted 3 (one floor pixel + 2) -> union 3 + 3 - 2 = 4 -> IoU 2/4
#   table (8): predicted once but absent from the ground truth -> not reported, not in the mean
#   mIoU = (0.75 + 0.5) / 2 = 0.625; pixel accuracy = 5 / 7
IOU = {"floor": 0.75, "wall": 0.5}
MIOU, PIXEL_ACC = 0.625, 5 / 7

# Calibration with 4 bins (bin = floor(conf * 4), 1.0 falls in the last bin).
# Semantic confidence of the 9 pixels (the last two are unlabelled and must be ignored):
CONF_SEM = np.array([[0.9, 0.9, 0.6, 0.6, 0.3, 0.95, 1.0, 0.0, 0.0]])
#   bin 3: conf 0.9 0.9 0.95 1.0, correct 1 1 1 0 -> |3.75 - 3| / 4 = 0.1875, weight 4
#   bin 2: conf 0.6 0.6,          correct 1 0     -> |1.2 - 1| / 2  = 0.1,    weight 2
#   bin 1: conf 0.3,              correct 1       -> |0.3 - 1| / 1  = 0.7,    weight 1
#   ECE_sem = (0.1875 * 4 + 0.1 * 2 + 0.7 * 1) / 7 = 1.65 / 7
ECE_SEM = 1.65 / 7
# Geometric confidence on the valid-depth pixels, "correct" = delta1:
CONF_GEO_A = np.array([[0.8, 0.8], [0.2, 0.5]])  # the 0.5 sits on the invalid pixel
CONF_GEO_B = np.array([[0.8, 0.1]])  # the 0.1 sits on the NaN pixel
#   bin 3: conf 0.8 0.8 0.8 (gt 1, 2 of A; gt 2 of B), correct 1 0 1 -> |2.4 - 2| / 3, weight 3
#   bin 0: conf 0.2 (gt 4 of A), correct 0                           -> |0.2 - 0| / 1, weight 1
#   ECE_geo = (0.4 + 0.2) / 4 = 0.15
ECE_GEO = 0.15


def _prob(ids: np.ndarray) -> np.ndarray:
    """(H, W, NUM_CLASSES) distributions whose argmax is class ``ids`` (ids 1..11)."""
    p = np.full((*ids.shape, NUM_CLASSES), 0.02, np.float32)
    rows, cols = np.indices(ids.shape)
    p[rows, cols, ids.astype(np.intp) - 1] = 0.8
    return p


@pytest.fixture
def metrics() -> PredictorMetrics:
    m = PredictorMetrics(bins=4)
    m.add(
        pred_depth=PRED_A,
        gt_depth=GT_A,
        sem_prob=_prob(PRED_SEM),
        gt_semantic=GT_SEM,
        conf_sem=CONF_SEM,
        conf_geo=CONF_GEO_A,
    )
    m.add(pred_depth=PRED_B, gt_depth=GT_B, sem_prob=None, gt_semantic=None, conf_geo=CONF_GEO_B)
    return m


def test_depth_figures_are_pixel_weighted_over_valid_ground_truth(metrics):
    s = metrics.summary()
    assert s["frames"] == 2 and metrics.depth_pixels == 4
    assert s["abs_rel"] == pytest.approx(ABS_REL, abs=1e-6)
    assert s["sq_rel"] == pytest.approx(SQ_REL, abs=1e-6)
    assert s["delta1"] == pytest.approx(DELTA1)


def test_semantic_iou_miou_and_pixel_accuracy(metrics):
    s = metrics.summary()
    assert s["iou"] == pytest.approx(IOU)
    assert set(s["iou"]) == set(IOU)  # a class only predicted is not averaged in
    assert s["miou"] == pytest.approx(MIOU)
    assert s["pixel_acc"] == pytest.approx(PIXEL_ACC)
    assert metrics.confusion.sum() == 7  # empty (0) and unknown (255) pixels are left out


def test_expected_calibration_error_of_both_confidences(metrics):
    s = metrics.summary()
    assert s["ece_sem"] == pytest.approx(ECE_SEM)
    assert s["ece_geo"] == pytest.approx(ECE_GEO, abs=1e-6)


def test_perfect_prediction_and_empty_metrics():
    m = PredictorMetrics(bins=4)
    gt = np.array([[1.0, 3.0]], np.float32)
    ids = np.array([[4, 7]], np.uint8)
    # Right answers at full confidence: every error is 0, every IoU 1, each bin's confidence equals its accuracy.
    m.add(pred_depth=gt, gt_depth=gt, sem_prob=_prob(ids), gt_semantic=ids, conf_sem=np.ones((1, 2)))
    s = m.summary()
    assert (s["abs_rel"], s["sq_rel"], s["delta1"]) == (0.0, 0.0, 1.0)
    assert s["iou"] == {"window": 1.0, "sofa": 1.0} and s["miou"] == 1.0 and s["pixel_acc"] == 1.0
    assert s["ece_sem"] == 0.0
    assert math.isnan(s["ece_geo"])  # no geometric confidence was given
    empty = PredictorMetrics().summary()
    assert empty["frames"] == 0 and empty["iou"] == {}
    for key in ("abs_rel", "sq_rel", "delta1", "miou", "pixel_acc", "ece_sem", "ece_geo"):
        assert math.isnan(empty[key]), key
