"""Shared fixtures: a tiny untrained network saved as a weights file."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from gem_occ_ros.predictor.network import LocalNet, NetSpec
from gem_occ_ros.predictor.weights import save_weights

TINY = NetSpec(widths=(8, 12, 16, 24, 32), depths=(0, 1, 1, 0), dec_widths=(24, 16, 16))


@pytest.fixture(scope="session")
def tiny_spec() -> NetSpec:
    return TINY


@pytest.fixture(scope="session")
def tiny_weights(tmp_path_factory: pytest.TempPathFactory) -> Path:
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("weights") / "tiny.pt"
    return save_weights(path, LocalNet(TINY), meta={"input_size": [64, 48], "fx_norm_canonical": 1.0})
