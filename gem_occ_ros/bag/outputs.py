"""The node's map outputs of a replay, as an MCAP for playback in Foxglove or RViz (``DIR/outputs.mcap``).

While a replay runs, :class:`OutputRecorder` writes what ``gem_occ_node`` publishes (the voxel cloud, the
submap graph markers, the occupancy grid unless ``node.grid_scope`` is off) every ``1 / publish_rate``
seconds of message time, stamped with the newest frame, so playing the MCAP shows the map growing as the
node would have published it. Before each publish the frames already queued are integrated (as the node's
worker would have by then); the synchronizer is not flushed, so the map is the same with or without outputs.
"""

from __future__ import annotations

from pathlib import Path
from types import TracebackType

import msg_adapters as ma
from gem_occ_ros.bag.writer import BagWriter, qos_profile
from gem_occ_ros.pipeline import MappingPipeline
from gem_occ_ros.units import NS_PER_S

__all__ = [
    "GRAPH_MARKERS_TOPIC",
    "OCCUPANCY_GRID_TOPIC",
    "OCCUPIED_VOXELS_TOPIC",
    "OUTPUTS_FILE",
    "OutputRecorder",
]

OCCUPIED_VOXELS_TOPIC = "/gem_occ/occupied_voxels"
GRAPH_MARKERS_TOPIC = "/gem_occ/submap_graph_markers"
OCCUPANCY_GRID_TOPIC = "/gem_occ/occupancy_grid"
OUTPUTS_FILE = "outputs.mcap"
"""File name of the outputs in a replay's ``--out`` folder."""


class OutputRecorder:
    """Writes the map outputs of ``pipeline`` to one MCAP file at the node's publish rate in message time.

    Args:
        path: The MCAP file to create (must not exist).
        pipeline: The replay's pipeline (its configuration gives ``publish_rate`` and ``map_frame``).

    Use as a context manager; call :meth:`tick` with the timestamp of every message fed and :meth:`final`
    after the pipeline drained.
    """

    def __init__(self, path: str | Path, pipeline: MappingPipeline) -> None:
        self.pipeline = pipeline
        self.frame_id = pipeline.config.map_frame
        rate = pipeline.config.publish_rate
        self.period_ns = round(NS_PER_S / rate) if rate > 0 else 0
        self._bag = BagWriter(path, single_file=True)
        self.store = self._bag.typestore
        self._next: int | None = None
        self._last_ns: int | None = None
        self._version: int | None = None
        self.published = 0

    @property
    def path(self) -> Path:
        """The MCAP file."""
        return self._bag.path

    @property
    def counts(self) -> dict[str, int]:
        """Messages written per topic."""
        return dict(self._bag.counts)

    def __enter__(self) -> OutputRecorder:
        self._bag.__enter__()
        qos = qos_profile(reliable=True, transient_local=True, depth=1)  # the node's map output QoS
        self._bag.add_topic(OCCUPIED_VOXELS_TOPIC, "sensor_msgs/msg/PointCloud2", qos=qos)
        self._bag.add_topic(GRAPH_MARKERS_TOPIC, "visualization_msgs/msg/MarkerArray", qos=qos)
        if self.pipeline.config.node.grid_scope != "off":
            self._bag.add_topic(OCCUPANCY_GRID_TOPIC, "nav_msgs/msg/OccupancyGrid", qos=qos)
        return self

    def __exit__(
        self, exc_type: type[BaseException] | None, exc: BaseException | None, tb: TracebackType | None
    ) -> None:
        self._bag.__exit__(exc_type, exc, tb)

    def tick(self, t_ns: int) -> None:
        """Message time advanced to ``t_ns``: publish when a publish period has passed."""
        self._last_ns = t_ns if self._last_ns is None else max(self._last_ns, t_ns)
        if not self.period_ns:
            return
        if self._next is None:
            self._next = t_ns + self.period_ns
            return
        if t_ns >= self._next:
            self.publish(t_ns)
            while self._next <= t_ns:
                self._next += self.period_ns

    def final(self) -> None:
        """The end of the input (after the pipeline drained): publish the final map if it changed."""
        if self._last_ns is not None:
            self.publish(self._last_ns)

    def publish(self, t_ns: int) -> bool:
        """Integrate the queued frames and write the outputs at ``t_ns`` if the map changed; True if written."""
        while self.pipeline.process_next(0.0):
            pass
        version = self.pipeline.map_version
        if version == self._version:
            return False
        self._version = version
        stamp_ns = self.pipeline.last_stamp_ns or t_ns
        stamp = ma.ns_to_stamp(stamp_ns, self.store)
        xyz, labels, p_occ = self.pipeline.occupied_voxels()
        cloud = ma.voxels_to_pointcloud2(xyz, labels, p_occ, stamp=stamp, frame_id=self.frame_id, msg_type=self.store)
        self._bag.write(OCCUPIED_VOXELS_TOPIC, t_ns, cloud)
        submaps, edges, _active = self.pipeline.submap_graph()
        markers = ma.graph_markers(submaps, edges, stamp=stamp, frame_id=self.frame_id, msg_type=self.store)
        self._bag.write(GRAPH_MARKERS_TOPIC, t_ns, markers)
        grid = self.pipeline.occupancy_grid()
        if grid is not None:
            msg = ma.occupancy_grid_msg(grid, stamp_ns=stamp_ns, frame_id=self.frame_id, msg_type=self.store)
            self._bag.write(OCCUPANCY_GRID_TOPIC, t_ns, msg)
        self.published += 1
        return True
