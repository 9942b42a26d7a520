"""The held-out protocol of the real-data benchmark and its message when the data is absent."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from gem_occ_ros.bench.realdata import few_frame_sets, seven_scenes, split_frames
from gem_occ_ros.types import Observation


def test_190_frames_split_into_95_integrated_and_12_held_out() -> None:
    frames = [Observation(float(i), np.zeros((2, 2, 3), np.uint8), np.eye(3), np.eye(4)) for i in range(190)]
    train, held = split_frames(frames)
    assert len(train) == 95 and len(held) == 12
    assert not {o.stamp for o in train} & {o.stamp for o in held}


def test_absent_real_data_is_reported_not_raised(tmp_path: Path) -> None:
    assert "not found" in seven_scenes(tmp_path, ["gem_occ"])["skipped"]
    assert all("not found" in r["skipped"] for r in few_frame_sets(tmp_path, ["gem_occ"]))
