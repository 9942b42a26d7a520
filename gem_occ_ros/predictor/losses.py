"""Training objective of the local network: L_geo + L_sem + L_conf.

- L_geo: Laplace negative log-likelihood of the log-depth residual with predicted scale b,
  |r| / b + log b (scale-aware: metric log-depth, not scale-invariant), plus the squared
  per-image mean residual so the global scale is learnt as firmly as the shape.
- L_sem: cross-entropy on labelled pixels (1..11) with class-balancing weights.
- L_conf: binary cross-entropy of the two confidence heads against what actually happened:
  argmax class right, and depth within a factor 1.25 — so eta is calibrated to correctness.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812 - the torch idiom

from gem_occ_ros.labels import NUM_CLASSES
from gem_occ_ros.predictor.network import CH_CONF_GEO, CH_CONF_SEM, CH_LOGB, CH_LOGD, CH_SEM

__all__ = ["LossWeights", "class_weights", "local_loss"]

_LOG_DELTA = math.log(1.25)


@dataclass(frozen=True)
class LossWeights:
    """lambda of each term."""

    geo: float = 1.0
    scale: float = 0.5
    sem: float = 1.0
    conf: float = 0.5


def class_weights(counts: np.ndarray, *, power: float = 0.5, clip: tuple[float, float] = (0.2, 5.0)) -> np.ndarray:
    """Class-balancing weights from pixel counts of classes 1..11: freq^-power, mean 1 over present classes."""
    counts = np.asarray(counts, dtype=np.float64)
    present = counts > 0
    w = np.ones(NUM_CLASSES, dtype=np.float64)
    if present.any():
        freq = counts[present] / counts[present].sum()
        w[present] = freq**-power
        w[present] /= w[present].mean()
    return np.clip(w, *clip).astype(np.float32)


def local_loss(
    y: torch.Tensor,
    depth: torch.Tensor,
    semantic: torch.Tensor,
    *,
    cls_weights: torch.Tensor,
    weights: LossWeights = LossWeights(),
) -> tuple[torch.Tensor, dict[str, float]]:
    """The loss of a batch.

    Args:
        y: (B, NUM_OUT, H, W) network output at target resolution.
        depth: (B, H, W) canonical depth target (m at fx / W == 1), 0 where invalid.
        semantic: (B, H, W) int64 labels; 1..11 supervised, others ignored.
        cls_weights: (11,) class weights.
        weights: lambda of each term.

    Returns:
        The scalar loss and a dict of its terms (floats) for logging.
    """
    logs: dict[str, float] = {}
    total = y.new_zeros(())
    valid = depth > 0
    if valid.any():
        r = y[:, CH_LOGD] - torch.log(depth.clamp_min(1e-3))
        logb = y[:, CH_LOGB].clamp(-8.0, 4.0)
        nll = (r.abs() * torch.exp(-logb) + logb)[valid].mean()
        # Per-image mean residual: penalises a global scale error more than per-pixel noise does.
        vf = valid.float()
        mean_r = (r * vf).sum((1, 2)) / vf.sum((1, 2)).clamp_min(1.0)
        scale = mean_r.square().mean()
        correct_geo = (r.detach().abs() < _LOG_DELTA).float()
        conf_geo = F.binary_cross_entropy_with_logits(y[:, CH_CONF_GEO][valid], correct_geo[valid])
        total = total + weights.geo * nll + weights.scale * scale + weights.conf * conf_geo
        logs.update(
            geo=float(nll.detach()),
            scale=float(scale.detach()),
            conf_geo=float(conf_geo.detach()),
            abs_log=float(r.detach().abs()[valid].mean()),
        )
    labelled = (semantic >= 1) & (semantic <= NUM_CLASSES)
    if labelled.any():
        target = torch.where(labelled, semantic - 1, torch.full_like(semantic, -100))
        logits = y[:, CH_SEM]
        ce = F.cross_entropy(logits, target, weight=cls_weights, ignore_index=-100)
        correct = (logits.detach().argmax(1) == target).float()
        conf_sem = F.binary_cross_entropy_with_logits(y[:, CH_CONF_SEM][labelled], correct[labelled])
        total = total + weights.sem * ce + weights.conf * conf_sem
        logs.update(sem=float(ce.detach()), conf_sem=float(conf_sem.detach()))
    logs["loss"] = float(total.detach())
    return total, logs
