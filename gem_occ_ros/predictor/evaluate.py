"""Held-out evaluation of a network predictor on HIOcc observations."""

from __future__ import annotations

from collections.abc import Iterable

from gem_occ_ros.predictor.metrics import PredictorMetrics
from gem_occ_ros.predictor.network_predictor import NetworkPredictor
from gem_occ_ros.types import Observation

__all__ = ["evaluate"]


def evaluate(predictor: NetworkPredictor, observations: Iterable[Observation]) -> dict:
    """Depth (rgb mode), semantics and calibration of ``predictor`` on ground-truth observations.

    Each observation needs its ground-truth depth and semantic image; the network sees only RGB.
    Returns ``PredictorMetrics.summary()``.
    """
    m = PredictorMetrics()
    for obs in observations:
        out = predictor.infer(obs)
        m.add(
            pred_depth=out.depth,
            gt_depth=obs.depth,
            sem_prob=out.sem_prob,
            gt_semantic=obs.semantic,
            conf_sem=out.conf_sem,
            conf_geo=out.conf_geo,
        )
    return m.summary()
