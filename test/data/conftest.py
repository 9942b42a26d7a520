"""Small simulated sequences shared by the data tests (generated once per session into a temp dir)."""

from __future__ import annotations

from pathlib import Path

import pytest

from gem_occ_ros.data.sim import simulate


@pytest.fixture(scope="session")
def room_seq(tmp_path_factory) -> Path:
    """A 12-frame 160x120 room with targets on frames 0, 4, 8."""
    out = tmp_path_factory.mktemp("room") / "seq"
    return simulate("room", 3, out=out, frames=12, width=160, height=120, target_stride=4, picture=False)


@pytest.fixture(scope="session")
def pano_seq(tmp_path_factory) -> Path:
    """A 3-panorama two-storey building with 48 px cube faces, targets and the overview picture."""
    out = tmp_path_factory.mktemp("pano") / "seq"
    return simulate("building", 4, out=out, frames=3, pano=True, pano_size=48, floors=2, picture=True)
