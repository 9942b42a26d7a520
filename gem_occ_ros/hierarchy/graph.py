"""The building-level graph: submaps as nodes, traversals / shared openings as edges. Plain data, no ROS."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = ["BuildingGraph", "GraphEdge", "SubmapNode"]


def _xyz(v: Sequence[float]) -> tuple[float, float, float]:
    """A stored (3,) point as floats; anything but three coordinates is an error."""
    x, y, z = (float(c) for c in v)
    return x, y, z


@dataclass
class SubmapNode:
    """A node of the building graph (mirrors ``gem_occ_interfaces/msg/Submap``).

    Attributes:
        id: Submap id (stable across re-segmentation while the room keeps its identity).
        bounds_min: (3,) minimum corner of the submap's Gaussians and free space (m).
        bounds_max: (3,) maximum corner.
        num_gaussians: Gaussians it holds.
        anchor: 4x4 anchor pose (identity rotation, at the centre of its floor).
        floor_level: Storey index (0 = lowest floor seen).
        explored_area: Floor footprint (m^2) of its observed free space.
        last_update_ns: Stamp (ns) of the last evidence it received.
        active: True while it is in the local cache.
    """

    id: int
    bounds_min: tuple[float, float, float]
    bounds_max: tuple[float, float, float]
    num_gaussians: int
    anchor: np.ndarray = field(default_factory=lambda: np.eye(4))
    floor_level: int = 0
    explored_area: float = 0.0
    last_update_ns: int = 0
    active: bool = False

    def to_dict(self) -> dict[str, Any]:
        return {
            "id": int(self.id),
            "bounds_min": [float(v) for v in self.bounds_min],
            "bounds_max": [float(v) for v in self.bounds_max],
            "num_gaussians": int(self.num_gaussians),
            "anchor": np.asarray(self.anchor, dtype=float).tolist(),
            "floor_level": int(self.floor_level),
            "explored_area": float(self.explored_area),
            "last_update_ns": int(self.last_update_ns),
            "active": bool(self.active),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SubmapNode:
        return cls(
            id=int(d["id"]),
            bounds_min=_xyz(d["bounds_min"]),
            bounds_max=_xyz(d["bounds_max"]),
            num_gaussians=int(d["num_gaussians"]),
            anchor=np.asarray(d["anchor"], dtype=float).reshape(4, 4),
            floor_level=int(d.get("floor_level", 0)),
            explored_area=float(d.get("explored_area", 0.0)),
            last_update_ns=int(d.get("last_update_ns", 0)),
            active=bool(d.get("active", False)),
        )


@dataclass
class GraphEdge:
    """A connection of two submaps (mirrors ``gem_occ_interfaces/msg/SubmapEdge``).

    Attributes:
        from_id: Smaller submap id.
        to_id: Larger submap id.
        doorway: (3,) location of the shared opening (or of the traversal crossing) (m).
        traversals: Times the camera crossed between the two.
        opening: True when the segmentation found free space shared by the two (a doorway).
    """

    from_id: int
    to_id: int
    doorway: tuple[float, float, float]
    traversals: int = 0
    opening: bool = False

    def to_dict(self) -> dict[str, Any]:
        return {
            "from_id": int(self.from_id),
            "to_id": int(self.to_id),
            "doorway": [float(v) for v in self.doorway],
            "traversals": int(self.traversals),
            "opening": bool(self.opening),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> GraphEdge:
        return cls(
            int(d["from_id"]),
            int(d["to_id"]),
            _xyz(d["doorway"]),
            int(d.get("traversals", 0)),
            bool(d.get("opening", False)),
        )


@dataclass
class BuildingGraph:
    """Submaps and their connections, plus the submap the camera is in."""

    nodes: list[SubmapNode] = field(default_factory=list)
    edges: list[GraphEdge] = field(default_factory=list)
    active_submap: int = 0

    def node(self, submap_id: int) -> SubmapNode:
        """The node with ``submap_id``; KeyError when absent."""
        for n in self.nodes:
            if n.id == submap_id:
                return n
        raise KeyError(submap_id)

    def adjacency(self) -> set[tuple[int, int]]:
        """Connected id pairs (smaller first)."""
        return {(min(e.from_id, e.to_id), max(e.from_id, e.to_id)) for e in self.edges}

    def to_dict(self) -> dict[str, Any]:
        return {
            "nodes": [n.to_dict() for n in self.nodes],
            "edges": [e.to_dict() for e in self.edges],
            "active_submap": int(self.active_submap),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> BuildingGraph:
        return cls(
            [SubmapNode.from_dict(n) for n in d.get("nodes", [])],
            [GraphEdge.from_dict(e) for e in d.get("edges", [])],
            int(d.get("active_submap", 0)),
        )
