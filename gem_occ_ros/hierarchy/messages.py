"""BuildingGraph -> ROS messages (``gem_occ_interfaces/msg/SubmapGraph`` and ``visualization_msgs/MarkerArray``).

The core never imports rclpy or message packages: these functions take the message classes in
``msg_types`` (a mapping of class name -> class, e.g. rosbags or rclpy classes), and only when it is
omitted import the rclpy ones, lazily, via :func:`default_msg_types`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from gem_occ_ros.hierarchy.graph import BuildingGraph

__all__ = ["MSG_TYPE_NAMES", "default_msg_types", "to_marker_array", "to_submap_graph_msg"]

MSG_TYPE_NAMES: dict[str, str] = {
    "SubmapGraph": "gem_occ_interfaces.msg",
    "Submap": "gem_occ_interfaces.msg",
    "SubmapEdge": "gem_occ_interfaces.msg",
    "Header": "std_msgs.msg",
    "ColorRGBA": "std_msgs.msg",
    "Time": "builtin_interfaces.msg",
    "Duration": "builtin_interfaces.msg",
    "Pose": "geometry_msgs.msg",
    "Point": "geometry_msgs.msg",
    "Quaternion": "geometry_msgs.msg",
    "Vector3": "geometry_msgs.msg",
    "Marker": "visualization_msgs.msg",
    "MarkerArray": "visualization_msgs.msg",
}
"""Class name -> rclpy message module it is imported from by :func:`default_msg_types`."""

# Marker type / action constants of visualization_msgs/Marker (fixed by the message definition).
_CUBE, _SPHERE_LIST, _LINE_LIST, _TEXT = 1, 7, 5, 9
_ADD, _DELETEALL = 0, 3
_FLOOR_COLOURS = ((0.12, 0.47, 0.71), (1.0, 0.5, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16), (0.58, 0.4, 0.74))


def default_msg_types(names: tuple[str, ...] | None = None) -> dict[str, Any]:
    """The rclpy message classes (imported now); ImportError names the missing package."""
    import importlib

    out = {}
    for name in names or tuple(MSG_TYPE_NAMES):
        out[name] = getattr(importlib.import_module(MSG_TYPE_NAMES[name]), name)
    return out


def _types(msg_types: Mapping[str, Any] | None, names: tuple[str, ...]) -> Mapping[str, Any]:
    if msg_types is None:
        return default_msg_types(names)
    missing = [n for n in names if n not in msg_types]
    if missing:
        raise KeyError(f"msg_types lacks {missing}")
    return msg_types


def _time(t: Mapping[str, Any], stamp: Any) -> Any:
    if isinstance(stamp, (int, np.integer)):
        ns = int(stamp)
        return t["Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    if isinstance(stamp, float):
        ns = round(stamp * 1e9)
        return t["Time"](sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)
    return stamp


def _point(t: Mapping[str, Any], xyz) -> Any:
    return t["Point"](x=float(xyz[0]), y=float(xyz[1]), z=float(xyz[2]))


def _pose(t: Mapping[str, Any], T: np.ndarray) -> Any:
    T = np.asarray(T, dtype=float)
    qx, qy, qz, qw = _quat(T[:3, :3])
    return t["Pose"](position=_point(t, T[:3, 3]), orientation=t["Quaternion"](x=qx, y=qy, z=qz, w=qw))


def _quat(R: np.ndarray) -> tuple[float, float, float, float]:
    # Shepperd's method on the largest diagonal term: stable for every rotation.
    tr = np.trace(R)
    if tr > 0:
        s = 2.0 * np.sqrt(tr + 1.0)
        return (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s, 0.25 * s
    i = int(np.argmax(np.diag(R)))
    j, k = (i + 1) % 3, (i + 2) % 3
    s = 2.0 * np.sqrt(max(1.0 + R[i, i] - R[j, j] - R[k, k], 1e-12))
    q = [0.0, 0.0, 0.0]
    q[i] = 0.25 * s
    q[j] = (R[j, i] + R[i, j]) / s
    q[k] = (R[k, i] + R[i, k]) / s
    return float(q[0]), float(q[1]), float(q[2]), float((R[k, j] - R[j, k]) / s)


def to_submap_graph_msg(
    graph: BuildingGraph, *, stamp: Any, frame_id: str, msg_types: Mapping[str, Any] | None = None
) -> Any:
    """``gem_occ_interfaces/msg/SubmapGraph`` of ``graph``.

    Args:
        graph: The building graph (``HierarchicalMemory.submap_graph()``).
        stamp: Header stamp: int nanoseconds, float seconds or a ``builtin_interfaces/Time``.
        frame_id: Map frame.
        msg_types: Classes ``SubmapGraph, Submap, SubmapEdge, Header, Time, Pose, Point, Quaternion``.
    """
    t = _types(msg_types, ("SubmapGraph", "Submap", "SubmapEdge", "Header", "Time", "Pose", "Point", "Quaternion"))
    submaps = [
        t["Submap"](
            id=int(n.id),
            anchor=_pose(t, n.anchor),
            bounds_min=_point(t, n.bounds_min),
            bounds_max=_point(t, n.bounds_max),
            floor_level=int(n.floor_level),
            explored_area=float(n.explored_area),
            num_gaussians=int(n.num_gaussians),
            last_update=_time(t, int(n.last_update_ns)),
            active=bool(n.active),
        )
        for n in graph.nodes
    ]
    edges = [
        t["SubmapEdge"](
            from_id=int(e.from_id), to_id=int(e.to_id), doorway=_point(t, e.doorway), traversals=int(e.traversals)
        )
        for e in graph.edges
    ]
    header = t["Header"](stamp=_time(t, stamp), frame_id=str(frame_id))
    return t["SubmapGraph"](header=header, active_submap=int(graph.active_submap), submaps=submaps, edges=edges)


def to_marker_array(
    graph: BuildingGraph,
    *,
    stamp: Any,
    frame_id: str,
    msg_types: Mapping[str, Any] | None = None,
    ns: str = "gem_occ_submaps",
) -> Any:
    """``visualization_msgs/MarkerArray`` for RViz: a DELETEALL, then per submap a translucent box and a
    label, then one line list of the edges (anchor - doorway - anchor) and the doorways as spheres.

    Args:
        graph: The building graph.
        stamp: Header stamp (as for :func:`to_submap_graph_msg`).
        frame_id: Map frame.
        msg_types: Classes ``Marker, MarkerArray, Header, Time, Duration, Pose, Point, Quaternion, Vector3,
            ColorRGBA``.
        ns: Marker namespace.
    """
    names = (
        "Marker",
        "MarkerArray",
        "Header",
        "Time",
        "Duration",
        "Pose",
        "Point",
        "Quaternion",
        "Vector3",
        "ColorRGBA",
    )
    t = _types(msg_types, names)
    header = t["Header"](stamp=_time(t, stamp), frame_id=str(frame_id))

    def marker(mid: int, mtype: int, *, pose=None, scale=(1.0, 1.0, 1.0), rgba=(1.0, 1.0, 1.0, 1.0), **kw) -> Any:
        return t["Marker"](
            header=header, ns=ns, id=int(mid), type=int(mtype), action=_ADD,
            pose=pose if pose is not None else _pose(t, np.eye(4)),
            scale=t["Vector3"](x=float(scale[0]), y=float(scale[1]), z=float(scale[2])),
            color=t["ColorRGBA"](r=float(rgba[0]), g=float(rgba[1]), b=float(rgba[2]), a=float(rgba[3])),
            lifetime=t["Duration"](sec=0, nanosec=0), frame_locked=False, **kw,
        )  # fmt: skip

    out = [t["Marker"](header=header, ns=ns, id=0, action=_DELETEALL)]
    centre_of = {}
    for n in graph.nodes:
        lo, hi = np.asarray(n.bounds_min, float), np.asarray(n.bounds_max, float)
        c = 0.5 * (lo + hi)
        centre_of[n.id] = np.asarray(n.anchor, float)[:3, 3] + np.array([0.0, 0.0, 1.0])
        T = np.eye(4)
        T[:3, 3] = c
        r, g, b = _FLOOR_COLOURS[int(n.floor_level) % len(_FLOOR_COLOURS)]
        size = np.maximum(hi - lo, 0.01)
        alpha = 0.3 if n.active else 0.12
        out.append(marker(len(out), _CUBE, pose=_pose(t, T), scale=size, rgba=(r, g, b, alpha)))
        Tl = np.eye(4)
        Tl[:3, 3] = (c[0], c[1], hi[2] + 0.3)
        text = f"{n.id}: {n.explored_area:.0f} m2, {n.num_gaussians} G" + (" *" if n.active else "")
        out.append(marker(len(out), _TEXT, pose=_pose(t, Tl), scale=(0.3, 0.3, 0.3), text=text))
    lines, doors = [], []
    for e in graph.edges:
        if e.from_id in centre_of and e.to_id in centre_of:
            d = np.asarray(e.doorway, float)
            lines += [_point(t, centre_of[e.from_id]), _point(t, d), _point(t, d), _point(t, centre_of[e.to_id])]
            doors.append(_point(t, d))
    if lines:
        # Ids are positions in the array: unique, and stable while the graph keeps its nodes.
        out.append(marker(len(out), _LINE_LIST, scale=(0.05, 0.0, 0.0), rgba=(0.9, 0.9, 0.2, 1.0), points=lines))
        out.append(marker(len(out), _SPHERE_LIST, scale=(0.25, 0.25, 0.25), rgba=(1.0, 0.3, 0.1, 1.0), points=doors))
    return t["MarkerArray"](markers=out)
