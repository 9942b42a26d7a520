"""The predictor interface and the pieces every mode shares (label images -> class distributions)."""

from __future__ import annotations

import abc
from typing import Protocol, runtime_checkable

import numpy as np

from gem_occ_ros.errors import InputError
from gem_occ_ros.labels import NUM_CLASSES
from gem_occ_ros.types import LocalEvidence, Observation

__all__ = ["LocalPredictor", "Predictor", "labels_to_evidence"]


@runtime_checkable
class Predictor(Protocol):
    """What a Mapper needs of a predictor: one posed observation in, evidence on its pixel grid out.

    Every ``LocalPredictor`` is one; so is any object with a matching ``predict`` (a test stub, a
    predictor from another package), without subclassing.
    """

    def predict(self, obs: Observation) -> LocalEvidence:
        """Evidence for one observation; raises InputError when the observation does not fit."""
        ...


class LocalPredictor(abc.ABC):
    """Turns one posed observation into per-pixel evidence for the memory core.

    Every mode returns a LocalEvidence on the observation's own pixel grid (same H, W and K as the
    input image), whatever resolution a network runs at internally.
    """

    mode: str = ""

    @abc.abstractmethod
    def predict(self, obs: Observation) -> LocalEvidence:
        """Evidence for one observation; raises InputError when the observation does not fit the mode."""

    def __call__(self, obs: Observation) -> LocalEvidence:
        return self.predict(obs)


def labels_to_evidence(
    semantic: np.ndarray | None,
    shape: tuple[int, int],
    *,
    label_confidence: float,
    labelled_confidence: float,
    unlabelled_confidence: float,
) -> tuple[np.ndarray, np.ndarray]:
    """Class distributions and confidence from a label image.

    A label c in 1..11 puts ``label_confidence`` on channel c-1 and spreads the rest evenly, so its
    argmax is c again; labels 0 (empty), 255 (unknown), anything else, or no image at all give an all-zero
    row, the "no label" state (the pixel's depth is evidence, its class is not), with ``unlabelled_confidence``.

    Args:
        semantic: (H, W) uint8 labels or None.
        shape: (H, W) of the frame.
        label_confidence: Mass on the given label.
        labelled_confidence: eta of labelled pixels.
        unlabelled_confidence: eta of the other pixels.

    Returns:
        sem_prob (H, W, 11) float32 (rows sum to 1, or 0 where unlabelled) and confidence (H, W) float32.
    """
    h, w = shape
    if semantic is None:
        prob = np.zeros((h, w, NUM_CLASSES), dtype=np.float32)
        return prob, np.full((h, w), unlabelled_confidence, dtype=np.float32)
    semantic = np.asarray(semantic)
    if semantic.shape != (h, w):
        raise InputError(f"semantic: shape {semantic.shape} does not match the image {(h, w)}")
    labelled = (semantic >= 1) & (semantic <= NUM_CLASSES)
    # Lookup table: row 0 = no label (all zero), row c = one-hot-ish on class c.
    other = (1.0 - label_confidence) / (NUM_CLASSES - 1)
    table = np.full((NUM_CLASSES + 1, NUM_CLASSES), other, dtype=np.float32)
    table[0] = 0.0
    table[np.arange(1, NUM_CLASSES + 1), np.arange(NUM_CLASSES)] = label_confidence
    idx = np.where(labelled, semantic, 0).astype(np.intp)
    conf = np.where(labelled, np.float32(labelled_confidence), np.float32(unlabelled_confidence)).astype(np.float32)
    return table[idx], conf
