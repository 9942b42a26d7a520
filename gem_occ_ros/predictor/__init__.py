"""The local predictor: one posed observation -> per-pixel depth, semantics and confidence (LocalEvidence).

``get_predictor(cfg)`` builds the predictor of ``cfg.mode``:

- ``oracle``: depth and labels from the observation, no network (and no torch import);
- ``rgbd``: cleaned sensor depth, semantics and confidence from the network;
- ``rgb``: depth, its uncertainty, semantics and confidence all from the network.

In every mode the evidence is on the observation's pixel grid (same H, W, K).
"""

from __future__ import annotations

from gem_occ_ros.predictor.base import LocalPredictor, Predictor, labels_to_evidence
from gem_occ_ros.predictor.config import PredictorConfig
from gem_occ_ros.predictor.oracle import OraclePredictor

__all__ = ["LocalPredictor", "OraclePredictor", "Predictor", "PredictorConfig", "get_predictor", "labels_to_evidence"]


def get_predictor(cfg: PredictorConfig | None = None) -> LocalPredictor:
    """The predictor for ``cfg.mode``; network modes load their weights now (WeightsError if unusable)."""
    cfg = cfg or PredictorConfig()
    if cfg.mode == "oracle":
        return OraclePredictor(cfg)
    # Imported here so that oracle mode never pays for importing torch.
    from gem_occ_ros.predictor.network_predictor import NetworkPredictor

    return NetworkPredictor(cfg)
