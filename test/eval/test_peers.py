"""The peers on a hand-made scene: a flat wall 2 m in front of a camera, seen by a few frames."""

from __future__ import annotations

import numpy as np
import pytest

from gem_occ_ros.eval.peers import make_peer, peer_status
from gem_occ_ros.labels import STATE_FREE, STATE_OCCUPIED, STATE_UNKNOWN
from gem_occ_ros.types import Observation

K = np.array([[80.0, 0.0, 40.0], [0.0, 80.0, 30.0], [0.0, 0.0, 1.0]])


def wall(depth: float, label: int) -> Observation:
    """A frame looking down +z at a wall ``depth`` metres away, every pixel labelled ``label``."""
    return Observation(
        stamp=0.0,
        rgb=np.zeros((60, 80, 3), np.uint8),
        K=K,
        T_world_cam=np.eye(4),
        depth=np.full((60, 80), depth, np.float32),
        semantic=np.full((60, 80), label, np.uint8),
    )


def on_axis(*z: float) -> np.ndarray:
    return np.array([[0.01, 0.01, v] for v in z])


def test_octomap_answers_the_majority_label_and_free_space_in_front() -> None:
    peer = make_peer("octomap")
    for label in (3, 3, 5):
        peer.integrate([wall(2.02, label)])
    r = peer.query(on_axis(1.0, 2.02, 2.5))
    assert r.state.tolist() == [STATE_FREE, STATE_OCCUPIED, STATE_UNKNOWN]
    assert r.label.tolist() == [0, 3, 0]
    assert peer.memory_bytes() > 0


def test_unknown_peer_is_named() -> None:
    with pytest.raises(Exception, match="unknown peer"):
        peer_status("voxblox")


@pytest.mark.skipif(peer_status("open3d_tsdf") is not None, reason=str(peer_status("open3d_tsdf")))
def test_open3d_tsdf_has_the_surface_and_free_space_only_near_it() -> None:
    peer = make_peer("open3d_tsdf")
    for _ in range(3):
        peer.integrate([wall(2.02, 3)])
    r = peer.query(on_axis(0.5, 1.9, 2.02, 2.6))
    # Free only within the truncation band in front of the wall; nothing known far behind it; no labels.
    assert r.state.tolist() == [STATE_UNKNOWN, STATE_FREE, STATE_OCCUPIED, STATE_UNKNOWN]
    assert not r.label.any()


def test_a_missing_peer_is_skipped_with_the_install_command() -> None:
    import subprocess
    import sys

    # A fresh interpreter where open3d cannot be imported (as after a plain `make venv`).
    code = (
        "import sys; sys.modules['open3d'] = None\n"
        "from gem_occ_ros.eval.peers import PeerUnavailableError, make_peer, peer_status\n"
        "print(peer_status('open3d_tsdf'))\n"
        "try:\n    make_peer('open3d_tsdf')\nexcept PeerUnavailableError as e:\n    print('raised', e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=120).stdout
    assert "make bench-deps" in out and "raised open3d_tsdf" in out, out
