"""Held-out quality of the local predictor: depth AbsRel and delta<1.25, pixel mIoU, calibration (ECE)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from gem_occ_ros.labels import CLASS_NAMES, NUM_CLASSES

__all__ = ["PredictorMetrics"]


@dataclass
class PredictorMetrics:
    """Accumulates per-frame statistics; ``summary()`` gives the figures.

    Depth metrics use every pixel with valid ground truth and the raw network depth (no validity
    filtering, so a predictor cannot look good by declaring hard pixels invalid). ECE uses 15 equal
    bins over labelled pixels (semantic confidence) and over valid-depth pixels (geometric confidence).
    """

    bins: int = 15
    abs_rel_sum: float = 0.0
    sq_rel_sum: float = 0.0
    delta1: int = 0
    depth_pixels: int = 0
    frames: int = 0
    confusion: np.ndarray = field(default_factory=lambda: np.zeros((NUM_CLASSES, NUM_CLASSES), dtype=np.int64))
    cal_sem: np.ndarray = field(default_factory=lambda: np.zeros((15, 3), dtype=np.float64))
    cal_geo: np.ndarray = field(default_factory=lambda: np.zeros((15, 3), dtype=np.float64))

    def __post_init__(self) -> None:
        self.cal_sem = np.zeros((self.bins, 3), dtype=np.float64)
        self.cal_geo = np.zeros((self.bins, 3), dtype=np.float64)

    def _calib(self, table: np.ndarray, conf: np.ndarray, correct: np.ndarray) -> None:
        b = np.clip((conf * self.bins).astype(np.int64), 0, self.bins - 1)
        table[:, 0] += np.bincount(b, minlength=self.bins)
        table[:, 1] += np.bincount(b, weights=conf, minlength=self.bins)
        table[:, 2] += np.bincount(b, weights=correct.astype(np.float64), minlength=self.bins)

    def add(
        self,
        *,
        pred_depth: np.ndarray | None,
        gt_depth: np.ndarray | None,
        sem_prob: np.ndarray | None,
        gt_semantic: np.ndarray | None,
        conf_sem: np.ndarray | None = None,
        conf_geo: np.ndarray | None = None,
    ) -> None:
        """Add one frame (all arrays on the same (H, W) grid)."""
        self.frames += 1
        if pred_depth is not None and gt_depth is not None:
            g = np.asarray(gt_depth, dtype=np.float64)
            ok = np.isfinite(g) & (g > 0)
            p = np.maximum(np.asarray(pred_depth, dtype=np.float64)[ok], 1e-6)
            g = g[ok]
            self.abs_rel_sum += float((np.abs(p - g) / g).sum())
            self.sq_rel_sum += float(((p - g) ** 2 / g).sum())
            ratio = np.maximum(p / g, g / p)
            good = ratio < 1.25
            self.delta1 += int(good.sum())
            self.depth_pixels += int(ok.sum())
            if conf_geo is not None:
                self._calib(self.cal_geo, np.asarray(conf_geo, dtype=np.float64)[ok], good)
        if sem_prob is not None and gt_semantic is not None:
            gt = np.asarray(gt_semantic)
            lab = (gt >= 1) & (gt <= NUM_CLASSES)
            pred = np.asarray(sem_prob).argmax(-1)[lab]
            t = gt[lab].astype(np.int64) - 1
            self.confusion += np.bincount(t * NUM_CLASSES + pred, minlength=NUM_CLASSES**2).reshape(
                NUM_CLASSES, NUM_CLASSES
            )
            if conf_sem is not None:
                self._calib(self.cal_sem, np.asarray(conf_sem, dtype=np.float64)[lab], pred == t)

    @staticmethod
    def _ece(table: np.ndarray) -> float:
        n = table[:, 0].sum()
        if n == 0:
            return float("nan")
        nz = table[:, 0] > 0
        gap = np.abs(table[nz, 1] - table[nz, 2]) / table[nz, 0]
        return float((gap * table[nz, 0]).sum() / n)

    def iou(self) -> dict[str, float]:
        """IoU of every class present in the ground truth (the mIoU averages these)."""
        c = self.confusion
        tp = np.diag(c).astype(np.float64)
        union = c.sum(0) + c.sum(1) - tp
        return {CLASS_NAMES[i]: float(tp[i] / union[i]) for i in range(NUM_CLASSES) if c[i].sum() > 0}

    def summary(self) -> dict[str, float | int | dict[str, float]]:
        """The figures: abs_rel, sq_rel, delta1, miou, pixel_acc, ece_sem, ece_geo, per-class IoU, counts."""
        n = max(self.depth_pixels, 1)
        ious = self.iou()
        total = self.confusion.sum()
        return {
            "frames": self.frames,
            "abs_rel": self.abs_rel_sum / n if self.depth_pixels else float("nan"),
            "sq_rel": self.sq_rel_sum / n if self.depth_pixels else float("nan"),
            "delta1": self.delta1 / n if self.depth_pixels else float("nan"),
            "miou": float(np.mean(list(ious.values()))) if ious else float("nan"),
            "pixel_acc": float(np.trace(self.confusion) / total) if total else float("nan"),
            "ece_sem": self._ece(self.cal_sem),
            "ece_geo": self._ece(self.cal_geo),
            "iou": ious,
        }
