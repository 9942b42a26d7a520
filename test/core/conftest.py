"""Fixtures of the memory-core tests: the analytic room, a mapped room, and small evidence builders."""

from __future__ import annotations

import numpy as np
import pytest

from gem_occ_ros.bench.room import Frame, default_room, evidence_from_frame, room_sequence
from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.core.evidence import EvidenceBatch
from gem_occ_ros.labels import NUM_CLASSES
from gem_occ_ros.mapper import Mapper

from .core_flat import FLAT


def one_hot(label: int, conf: float = 1.0) -> np.ndarray:
    """Class distribution with ``conf`` on ``label`` (1..11)."""
    p = np.full(NUM_CLASSES, (1.0 - conf) / (NUM_CLASSES - 1), dtype=np.float32)
    p[label - 1] = conf
    return p


def batch(mus, covs, probs, etas) -> EvidenceBatch:
    """EvidenceBatch from (E,3) centres, (E,6) covariances, (E,11) distributions, (E,) confidences."""
    return EvidenceBatch(
        np.asarray(mus, dtype=np.float64).reshape(-1, 3),
        np.asarray(covs, dtype=np.float64).reshape(-1, 6),
        np.asarray(probs, dtype=np.float32).reshape(-1, NUM_CLASSES),
        np.asarray(etas, dtype=np.float32).reshape(-1),
    )


def iso(sigma: float) -> np.ndarray:
    """Isotropic covariance as an upper triangle."""
    s2 = sigma * sigma
    return np.array([s2, 0, 0, s2, 0, s2])


@pytest.fixture(scope="session")
def room_frames() -> list[Frame]:
    return room_sequence(n_frames=24, width=160, height=120)


@pytest.fixture(scope="session")
def room_frames_qvga() -> list[Frame]:
    return room_sequence(n_frames=24, width=320, height=240)


@pytest.fixture(scope="session")
def mapped_room(room_frames_qvga) -> Mapper:
    m = Mapper(FLAT())
    for f in room_frames_qvga:
        m.integrate_evidence([evidence_from_frame(f)])
    return m


@pytest.fixture()
def core_cfg() -> CoreConfig:
    return CoreConfig()


@pytest.fixture(scope="session")
def scene():
    return default_room()
