"""visualization_msgs/MarkerArray of the building graph (the ``gem_occ/submap_graph_markers`` topic).

The node and ``gem-occ replay``'s ``outputs.mcap`` draw the graph with :func:`graph_markers`: a DELETEALL (so
submaps that disappeared, after a reset or a load, leave no stale boxes in RViz), then per submap a box (the
active one brighter) and a label over it, then one line list through the doorways of the edges.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable, Sequence
from typing import Any, Protocol

import numpy as np

from msg_adapters._msg import guard, is_rosbags, related, resolve
from msg_adapters.time import StampLike, header_for

__all__ = ["EdgeLike", "PointLike", "SubmapLike", "Vec3", "graph_markers"]

_NS_ALL = "gem_occ"
"""Namespace of the DELETEALL marker."""
_NS_SUBMAPS = "gem_occ/submaps"
_NS_LABELS = "gem_occ/labels"
_NS_EDGES = "gem_occ/edges"

_BOX_RGB = (0.2, 0.6, 1.0)
_BOX_ALPHA_ACTIVE = 0.35
_BOX_ALPHA_IDLE = 0.12
_BOX_MIN_SIZE = 0.01
"""Smallest box edge (m): a flat or empty submap still draws."""
_LABEL_RGBA = (1.0, 1.0, 1.0, 1.0)
_LABEL_LIFT = 0.3
"""Height of a label above its box's top (m)."""
_LABEL_SIZE = 0.3
_EDGE_RGBA = (1.0, 0.8, 0.1, 1.0)
_EDGE_WIDTH = 0.05


class PointLike(Protocol):
    """A geometry_msgs/Point of either flavour (or anything with float ``x``, ``y``, ``z``)."""

    @property
    def x(self) -> float: ...
    @property
    def y(self) -> float: ...
    @property
    def z(self) -> float: ...


Vec3 = Sequence[float] | np.ndarray | PointLike
"""A point as three coordinates or as a Point message."""


class SubmapLike(Protocol):
    """What the markers read of a submap: a ``SubmapNode`` or a ``gem_occ_interfaces/Submap`` message."""

    @property
    def id(self) -> int: ...
    @property
    def bounds_min(self) -> Vec3: ...
    @property
    def bounds_max(self) -> Vec3: ...
    @property
    def num_gaussians(self) -> int: ...
    @property
    def active(self) -> bool: ...


class EdgeLike(Protocol):
    """What the markers read of an edge: a ``GraphEdge`` or a ``gem_occ_interfaces/SubmapEdge`` message."""

    @property
    def from_id(self) -> int: ...
    @property
    def to_id(self) -> int: ...
    @property
    def doorway(self) -> Vec3: ...


def _xyz(v: Vec3) -> np.ndarray:
    if isinstance(v, Sequence | np.ndarray):
        return np.asarray(v, dtype=np.float64)
    return np.array([v.x, v.y, v.z], dtype=np.float64)


def _rosbags_defaults(cls: Callable[[str], Any]) -> dict[str, Callable[[], Any]]:
    """Zero values of the Marker fields the builder never sets (rosbags classes have no field defaults)."""

    def texture() -> Any:
        image_cls = cls("sensor_msgs/msg/CompressedImage")
        header = cls("std_msgs/msg/Header")(stamp=cls("builtin_interfaces/msg/Time")(sec=0, nanosec=0), frame_id="")
        return image_cls(header=header, format="", data=np.zeros(0, dtype=np.uint8))

    def mesh_file() -> Any:
        return cls("visualization_msgs/msg/MeshFile")(filename="", data=np.zeros(0, dtype=np.uint8))

    return {
        "lifetime": lambda: cls("builtin_interfaces/msg/Duration")(sec=0, nanosec=0),
        "frame_locked": lambda: False,
        "colors": list,
        "texture_resource": str,
        "texture": texture,
        "uv_coordinates": list,
        "mesh_resource": str,
        "mesh_file": mesh_file,
        "mesh_use_embedded_materials": lambda: False,
    }


class _Builder:
    """Message classes of one flavour and the Marker constructor over them."""

    def __init__(self, msg_type: Any) -> None:
        self.array_cls = resolve(msg_type, "visualization_msgs/msg/MarkerArray")

        def cls(ros_name: str) -> Any:
            # A typestore is asked by name: its classes of types unchanged since an older distro live in that
            # distro's module, where ``related`` would find the older version of the types that did change.
            return related(self.array_cls, ros_name) if isinstance(msg_type, type) else resolve(msg_type, ros_name)

        self.marker_cls = cls("visualization_msgs/msg/Marker")
        self.point_cls = cls("geometry_msgs/msg/Point")
        self.pose_cls = cls("geometry_msgs/msg/Pose")
        self.quat_cls = cls("geometry_msgs/msg/Quaternion")
        self.vector_cls = cls("geometry_msgs/msg/Vector3")
        self.color_cls = cls("std_msgs/msg/ColorRGBA")
        self.header_cls = cls("std_msgs/msg/Header")
        self._fill: dict[str, Callable[[], Any]] = {}
        if is_rosbags(self.marker_cls):
            # Only the fields this class has: a Marker found next to a class is of that class's distro.
            names = {f.name for f in dataclasses.fields(self.marker_cls)}
            self._fill = {k: make for k, make in _rosbags_defaults(cls).items() if k in names}

    def point(self, v: Sequence[float] | np.ndarray) -> Any:
        return self.point_cls(x=float(v[0]), y=float(v[1]), z=float(v[2]))

    def pose_at(self, v: Sequence[float] | np.ndarray) -> Any:
        """Unrotated pose at ``v``."""
        return self.pose_cls(position=self.point(v), orientation=self.quat_cls(x=0.0, y=0.0, z=0.0, w=1.0))

    def color(self, rgba: Sequence[float]) -> Any:
        r, g, b, a = rgba
        return self.color_cls(r=r, g=g, b=b, a=a)

    def marker(
        self,
        header: Any,
        ns: str,
        marker_id: int,
        marker_type: int,
        action: int,
        *,
        pose: Any = None,
        scale: Sequence[float] = (0.0, 0.0, 0.0),
        color: Sequence[float] = (0.0, 0.0, 0.0, 0.0),
        points: Sequence[Any] = (),
        text: str = "",
    ) -> Any:
        sx, sy, sz = scale
        return self.marker_cls(
            header=header,
            ns=ns,
            id=int(marker_id),
            type=int(marker_type),
            action=int(action),
            pose=self.pose_at((0.0, 0.0, 0.0)) if pose is None else pose,
            scale=self.vector_cls(x=float(sx), y=float(sy), z=float(sz)),
            color=self.color(color),
            points=list(points),
            text=text,
            **{name: make() for name, make in self._fill.items()},
        )


@guard("graph")
def graph_markers(
    submaps: Sequence[SubmapLike],
    edges: Sequence[EdgeLike],
    *,
    stamp: StampLike,
    frame_id: str,
    msg_type: Any = None,
) -> Any:
    """Build the MarkerArray of a building graph, in this order: DELETEALL, box and label per submap, edges.

    Boxes (namespace ``gem_occ/submaps``, id = submap id) span the submap bounds, at least 1 cm a side, blue,
    the active submap more opaque; labels (``gem_occ/labels``) float 0.3 m over the box; one LINE_LIST
    (``gem_occ/edges``, id 0, only when there are edges) runs centre -> doorway -> centre for every edge
    whose two submaps are given. Every pose is unrotated.

    Args:
        submaps: ``SubmapNode``s or Submap messages (a SubmapGraph's ``submaps``).
        edges: ``GraphEdge``s or SubmapEdge messages.
        stamp: Header stamp of every marker: None, seconds, or a Time message.
        frame_id: Map frame.
        msg_type: None (rclpy), a rosbags typestore (its Marker), or a MarkerArray class (with the Marker of
            that class's module: a rosbags class shared by several distros gives the oldest one's Marker).
    """
    b = _Builder(msg_type)
    M = b.marker_cls
    header = header_for(b.header_cls, stamp, frame_id)
    markers = [b.marker(header, _NS_ALL, 0, M.ARROW, M.DELETEALL)]  # ARROW: the default type, unused here
    centres: dict[int, Any] = {}
    for s in submaps:
        lo, hi = _xyz(s.bounds_min), _xyz(s.bounds_max)
        c = 0.5 * (lo + hi)
        sid = int(s.id)
        centres[sid] = b.point(c)
        alpha = _BOX_ALPHA_ACTIVE if s.active else _BOX_ALPHA_IDLE
        markers.append(
            b.marker(
                header,
                _NS_SUBMAPS,
                sid,
                M.CUBE,
                M.ADD,
                pose=b.pose_at(c),
                scale=np.maximum(hi - lo, _BOX_MIN_SIZE),
                color=(*_BOX_RGB, alpha),
            )
        )
        markers.append(
            b.marker(
                header,
                _NS_LABELS,
                sid,
                M.TEXT_VIEW_FACING,
                M.ADD,
                pose=b.pose_at((c[0], c[1], hi[2] + _LABEL_LIFT)),
                scale=(0.0, 0.0, _LABEL_SIZE),
                color=_LABEL_RGBA,
                text=f"submap {sid}: {int(s.num_gaussians)} Gaussians",
            )
        )
    if edges:
        points: list[Any] = []
        for e in edges:
            a, z = centres.get(int(e.from_id)), centres.get(int(e.to_id))
            if a is not None and z is not None:
                door = b.point(_xyz(e.doorway))
                points += [a, door, door, z]
        markers.append(
            b.marker(
                header,
                _NS_EDGES,
                0,
                M.LINE_LIST,
                M.ADD,
                scale=(_EDGE_WIDTH, 0.0, 0.0),
                color=_EDGE_RGBA,
                points=points,
            )
        )
    return b.array_cls(markers=markers)
