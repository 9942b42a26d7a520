"""Other mappers run on the same frames as GEM-Occ: OctoMap and Open3D's TSDF (the ``bench`` extra).

Each peer is imported lazily by :func:`make_peer`; a peer whose library is not installed raises
:class:`~gem_occ_ros.eval.peers.base.PeerUnavailableError` with the install command, so benchmarks skip it with
that message. Neither library is a runtime dependency of gem_occ_ros.
"""

from __future__ import annotations

from gem_occ_ros.eval.peers.base import FrameMapper, PeerUnavailableError, camera_points, make_peer, peer_status

__all__ = ["PEERS", "FrameMapper", "PeerUnavailableError", "camera_points", "make_peer", "peer_status"]

PEERS = ("octomap", "open3d_tsdf")
"""Names :func:`make_peer` accepts."""
