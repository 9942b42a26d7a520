"""``oracle`` mode: depth and labels straight from the observation, no network."""

from __future__ import annotations

import numpy as np

from gem_occ_ros.errors import InputError
from gem_occ_ros.predictor.base import LocalPredictor, labels_to_evidence
from gem_occ_ros.predictor.config import PredictorConfig
from gem_occ_ros.predictor.depth import valid_depth
from gem_occ_ros.types import LocalEvidence, Observation

__all__ = ["OraclePredictor"]


class OraclePredictor(LocalPredictor):
    """Passes the observation's depth and labels through unchanged.

    For evaluation with ground truth and for robots that run their own segmenter. Depth is kept
    exactly as given (only 0 / non-finite pixels are invalid: no range or edge filtering, so a
    replay reproduces the input); ``depth_sigma`` is None so the core applies its sensor noise model.
    """

    mode = "oracle"

    def __init__(self, cfg: PredictorConfig | None = None) -> None:
        self.cfg = cfg or PredictorConfig(mode="oracle")

    def predict(self, obs: Observation) -> LocalEvidence:
        """Evidence from the observation's depth (required) and semantic image (optional)."""
        if obs.depth is None:
            raise InputError("predictor mode 'oracle' needs a depth image; use mode 'rgb' to predict depth")
        h, w = obs.shape
        depth = np.asarray(obs.depth, dtype=np.float32)
        if depth.shape != (h, w):
            raise InputError(f"depth: shape {depth.shape} does not match rgb {(h, w)}")
        valid = valid_depth(depth)
        prob, conf = labels_to_evidence(
            obs.semantic,
            (h, w),
            label_confidence=self.cfg.label_confidence,
            labelled_confidence=self.cfg.labelled_confidence,
            unlabelled_confidence=self.cfg.unlabelled_confidence,
        )
        if self.cfg.min_confidence > 0:
            valid &= conf >= self.cfg.min_confidence
        return LocalEvidence(
            depth=np.where(valid, depth, np.float32(0.0)).astype(np.float32, copy=False),
            sem_prob=prob,
            confidence=conf,
            valid=valid,
            K=np.asarray(obs.K, dtype=np.float64).copy(),
            T_world_cam=np.asarray(obs.T_world_cam, dtype=np.float64).copy(),
            stamp=float(obs.stamp),
            depth_sigma=None,
        )
