"""IoU / mIoU of a map against scene ground truth, for the summaries of replay and demo.

One implementation of the metrics lives in :mod:`gem_occ_ros.data.metrics` (occupancy IoU, mIoU over the 11
classes). Without a visibility mask it scores the voxels the map does not report UNKNOWN
(``restricted_to: map-known``); with the sequence, also against the voxels the sequence's depth observed
(``restricted_to: sequence-observed``, the depth-consistency band of the target construction).
"""

from __future__ import annotations

from typing import Any

from gem_occ_ros.data.metrics import evaluate_map, sequence_observed_mask

__all__ = ["map_metrics"]


def map_metrics(mapper: Any, gt: Any, *, sequence: Any = None) -> dict[str, Any]:
    """IoU, mIoU and per-class IoU of ``mapper`` (``query_box``) against ``gt`` (a ``SceneGT``).

    Args:
        mapper: The map (anything with ``query_box``).
        gt: Scene ground truth.
        sequence: The HIOcc sequence the map was built from; when given, ``"observed"`` holds the metrics
            restricted to the voxels its depth observed.

    Returns:
        ``evaluate_map``'s dict (``iou``, ``miou``, ``per_class``, ``restricted_to``, ...), plus ``observed``.
    """
    out = dict(evaluate_map(mapper, gt))
    if sequence is not None:
        known = sequence_observed_mask(sequence, gt.grid)
        obs = evaluate_map(mapper, gt, known=known)
        out["observed"] = {k: obs[k] for k in ("iou", "miou", "precision", "recall", "restricted_to") if k in obs}
    return out
