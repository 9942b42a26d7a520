"""Fixtures of the bag tests."""

from __future__ import annotations

import pytest
from bag_synth import make_frames

from gem_occ_ros.types import Observation


@pytest.fixture
def frames() -> list[Observation]:
    return list(make_frames(6))
