"""IoU / mIoU of a map against scene ground truth, for the summaries of replay and demo.

Uses the project's evaluation (``gem_occ_ros.evaluation.metrics.evaluate_map``) when that module exists;
otherwise the standard semantic-scene-completion metrics computed here: over the ground-truth voxels that
are known (not 255) and observed by the map (query state not UNKNOWN), geometric IoU of OCCUPIED vs the
occupied classes, and per-class IoU of the map's label (mIoU = mean over the classes present).
"""

from __future__ import annotations

import importlib
from typing import Any

import numpy as np

from gem_occ_ros.labels import CLASS_IDS, CLASS_NAMES, STATE_OCCUPIED, STATE_UNKNOWN

__all__ = ["map_metrics"]

_MAX_CELLS = 8_000_000  # coarser evaluation grid beyond this (bounded memory and time)


def _official() -> Any | None:
    for name in ("gem_occ_ros.evaluation.metrics", "gem_occ_ros.data.metrics"):
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError:
            continue
        fn = getattr(mod, "evaluate_map", None)
        if callable(fn):
            return fn
    return None


def map_metrics(mapper: Any, gt: Any) -> dict[str, Any]:
    """IoU, mIoU and per-class IoU of ``mapper`` (``query_box``) against ``gt`` (a ``SceneGT``).

    Returns:
        ``{"iou", "miou", "per_class": {name: iou}, "observed_fraction", "voxel_size", "source"}``.
    """
    fn = _official()
    if fn is not None:
        out = dict(fn(mapper, gt))
        out.setdefault("source", fn.__module__)
        return out
    factor = 1
    while np.prod(np.ceil(np.asarray(gt.labels.shape) / factor)) > _MAX_CELLS:
        factor *= 2
    if factor > 1:
        gt = gt.downsample(factor)
    grid = gt.grid
    lo = grid.origin_array
    hi = lo + grid.extent
    shape, res = mapper.query_box(lo, hi, grid.voxel_size)
    shape = tuple(int(s) for s in shape)
    labels = gt.labels
    if shape != labels.shape:  # rounding at the upper bound: compare the common part
        common = tuple(min(a, b) for a, b in zip(shape, labels.shape))
        state = res.state.reshape(shape)[: common[0], : common[1], : common[2]]
        plabel = res.label.reshape(shape)[: common[0], : common[1], : common[2]]
        labels = labels[: common[0], : common[1], : common[2]]
    else:
        state, plabel = res.state.reshape(shape), res.label.reshape(shape)
    known = labels != 255
    observed = known & (state != STATE_UNKNOWN)
    gt_occ = (labels >= 1) & (labels <= len(CLASS_IDS))
    pred_occ = state == STATE_OCCUPIED
    m = observed
    tp = int(np.count_nonzero(m & gt_occ & pred_occ))
    fp = int(np.count_nonzero(m & ~gt_occ & pred_occ))
    fn_ = int(np.count_nonzero(m & gt_occ & ~pred_occ))
    iou = tp / (tp + fp + fn_) if tp + fp + fn_ else float("nan")
    per_class: dict[str, float] = {}
    for c, name in zip(CLASS_IDS, CLASS_NAMES):
        g = m & (labels == c)
        if not g.any():
            continue
        p = m & pred_occ & (plabel == c)
        inter = int(np.count_nonzero(g & p))
        union = int(np.count_nonzero(g | p))
        per_class[name] = inter / union if union else 0.0
    miou = float(np.mean(list(per_class.values()))) if per_class else float("nan")
    occ_total = int(np.count_nonzero(known & gt_occ))
    return {
        "iou": iou,
        "miou": miou,
        "per_class": per_class,
        "observed_fraction": int(np.count_nonzero(observed & gt_occ)) / occ_total if occ_total else 0.0,
        "voxel_size": grid.voxel_size,
        "source": __name__,
    }
