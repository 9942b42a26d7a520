"""A procedural scene: labelled axis-aligned boxes, rooms, doorways and lights, with exact voxelisation.

Every solid is an axis-aligned box, so the ground truth at any resolution is exact: a voxel is occupied
by a box when it overlaps the box's interior (touching faces do not count).
"""

from __future__ import annotations

import json
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import numpy.typing as npt

from gem_occ_ros.data.grid import GridSpec, SceneGT
from gem_occ_ros.errors import DataError
from gem_occ_ros.labels import EMPTY, IGNORE

__all__ = ["LABEL_PRIORITY", "Box", "Doorway", "Light", "Room", "Scene"]

# Paint order when boxes share a voxel: structure first, small things last (they win).
LABEL_PRIORITY: tuple[int, ...] = (1, 2, 3, 4, 10, 6, 7, 8, 5, 9, 11)

_EPS = 1e-6


@dataclass
class Box:
    """A solid axis-aligned box.

    Attributes:
        lo: (3,) minimum corner (m).
        hi: (3,) maximum corner (m).
        label: Class id 1..11.
        material: Index into ``Scene.materials``.
        room: Id of the room it belongs to (0 for shared structure).
        obj: Id of the object instance (several boxes form one chair); 0 for structure.
        uv_offset: Texture offset (m) so copies of one material do not look identical.
        uv_swap: Swap the texture axes (turns planks and wood grain by 90 degrees).
    """

    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    label: int
    material: int
    room: int = 0
    obj: int = 0
    uv_offset: tuple[float, float] = (0.0, 0.0)
    uv_swap: bool = False


@dataclass
class Room:
    """A room's free interior: floor at ``lo[2]``, ceiling at ``hi[2]``.

    Attributes:
        id: Room id (1..R).
        kind: ``room``, ``corridor`` or ``stairwell``.
        floor: Storey index (0 ground floor).
        lo: (3,) interior minimum corner.
        hi: (3,) interior maximum corner.
        name: Human-readable name (``bedroom``, ``office`` ...).
    """

    id: int
    kind: str
    floor: int
    lo: tuple[float, float, float]
    hi: tuple[float, float, float]
    name: str = ""

    def contains(self, p: np.ndarray, *, margin: float = 0.0) -> np.ndarray:
        """Mask of points (N, 3) inside the interior grown by ``margin``."""
        p = np.asarray(p)
        lo = np.asarray(self.lo) - margin
        hi = np.asarray(self.hi) + margin
        return np.all((p >= lo) & (p <= hi), axis=-1)


@dataclass
class Doorway:
    """An opening between two rooms.

    Attributes:
        center: (3,) centre of the opening at floor height (m).
        rooms: The two room ids it connects.
        width: Opening width (m).
        height: Opening height (m).
        normal_axis: World axis (0 x, 1 y) the wall's normal points along; 2 for a stair opening.
    """

    center: tuple[float, float, float]
    rooms: tuple[int, int]
    width: float
    height: float
    normal_axis: int


@dataclass
class Light:
    """A point light inside a room."""

    position: tuple[float, float, float]
    color: tuple[float, float, float]
    intensity: float
    room: int


@dataclass
class Scene:
    """A procedural indoor scene.

    Attributes:
        kind: ``room`` or ``building``.
        seed: Seed it was generated from.
        boxes: The solids.
        rooms: Room interiors (ids 1..R).
        doorways: Openings between rooms.
        lights: Point lights.
        materials: Material descriptions (see ``gem_occ_ros.data.textures``), one per index.
        floors: Number of storeys.
        appearance: Global appearance parameters (exposure, ambient, tint) drawn per seed.
    """

    kind: str
    seed: int
    boxes: list[Box]
    rooms: list[Room]
    doorways: list[Doorway] = field(default_factory=list)
    lights: list[Light] = field(default_factory=list)
    materials: list[dict] = field(default_factory=list)
    floors: int = 1
    appearance: dict = field(default_factory=dict)

    # ------------------------------------------------------------------ geometry
    def bounds(self, *, margin: float = 0.3) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) of all boxes, grown by ``margin``."""
        lo = np.min([b.lo for b in self.boxes], axis=0) - margin
        hi = np.max([b.hi for b in self.boxes], axis=0) + margin
        return lo, hi

    def box_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(lo (B, 3), hi (B, 3), label (B,)) arrays of the boxes."""
        lo = np.array([b.lo for b in self.boxes], dtype=np.float64)
        hi = np.array([b.hi for b in self.boxes], dtype=np.float64)
        lab = np.array([b.label for b in self.boxes], dtype=np.uint8)
        return lo, hi, lab

    def room_at(self, points: np.ndarray, *, margin: float = 0.0) -> np.ndarray:
        """Room id (0 none) of each point (N, 3)."""
        points = np.asarray(points, dtype=np.float64)
        out = np.zeros(len(points), dtype=np.uint16)
        for r in self.rooms:
            m = (out == 0) & r.contains(points, margin=margin)
            out[m] = r.id
        return out

    def labels_at(self, points: np.ndarray) -> np.ndarray:
        """Label of the box containing each point (0 when none; highest priority wins)."""
        points = np.asarray(points, dtype=np.float64)
        out = np.zeros(len(points), dtype=np.uint8)
        lo, hi, lab = self.box_arrays()
        rank = {c: r for r, c in enumerate(LABEL_PRIORITY)}
        best = np.full(len(points), -1)
        for b in range(len(lo)):
            inside = np.all((points >= lo[b]) & (points <= hi[b]), axis=1)
            r = rank[int(lab[b])]
            m = inside & (r >= best)
            out[m] = lab[b]
            best[m] = r
        return out

    def voxelize(
        self,
        voxel_size: float = 0.05,
        *,
        lo: npt.ArrayLike | None = None,
        hi: npt.ArrayLike | None = None,
        grid: GridSpec | None = None,
    ) -> SceneGT:
        """Exact semantic voxels of the scene over a box.

        Args:
            voxel_size: Voxel edge (m); ignored when ``grid`` is given.
            lo: Minimum corner of the box (default: scene bounds).
            hi: Maximum corner of the box (default: scene bounds).
            grid: Explicit grid (overrides the above).

        Returns:
            SceneGT with 0 inside room interiors, 1..11 where a box overlaps the voxel, 255 elsewhere.
        """
        if grid is None:
            blo, bhi = self.bounds()
            lo = blo if lo is None else np.asarray(lo, dtype=np.float64)
            hi = bhi if hi is None else np.asarray(hi, dtype=np.float64)
            grid = GridSpec.covering(lo, hi, voxel_size)
        labels = np.full(grid.shape, IGNORE, dtype=np.uint8)
        room_ids = np.zeros(grid.shape, dtype=np.uint16)
        o = grid.origin_array
        vs = grid.voxel_size
        shape = np.asarray(grid.shape)

        def centre_range(
            lo_: tuple[float, float, float], hi_: tuple[float, float, float]
        ) -> tuple[np.ndarray, np.ndarray]:
            # Voxels whose centre lies inside [lo, hi].
            a = np.clip(np.ceil((np.asarray(lo_) - o) / vs - 0.5 - _EPS).astype(int), 0, shape)
            b = np.clip(np.floor((np.asarray(hi_) - o) / vs - 0.5 + _EPS).astype(int) + 1, 0, shape)
            return a, b

        def overlap_range(
            lo_: tuple[float, float, float], hi_: tuple[float, float, float]
        ) -> tuple[np.ndarray, np.ndarray]:
            # Voxels overlapping the open interior (lo, hi).
            a = np.clip(np.floor((np.asarray(lo_) - o) / vs + _EPS).astype(int), 0, shape)
            b = np.clip(np.ceil((np.asarray(hi_) - o) / vs - _EPS).astype(int), 0, shape)
            return a, b

        for r in self.rooms:
            a, b = centre_range(r.lo, r.hi)
            if np.all(b > a):
                labels[a[0] : b[0], a[1] : b[1], a[2] : b[2]] = EMPTY
                room_ids[a[0] : b[0], a[1] : b[1], a[2] : b[2]] = r.id
        order = sorted(range(len(self.boxes)), key=lambda i: LABEL_PRIORITY.index(self.boxes[i].label))
        for i in order:
            bx = self.boxes[i]
            a, b = overlap_range(bx.lo, bx.hi)
            if np.all(b > a):
                labels[a[0] : b[0], a[1] : b[1], a[2] : b[2]] = bx.label
        room_ids[(labels != EMPTY)] = 0
        return SceneGT(labels, grid, room_ids)

    # ------------------------------------------------------------------ meshes
    def triangles(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Triangle soup of all boxes.

        Returns:
            (tris (12B, 3, 3) float32, box index per triangle (12B,), face axis*2+side per triangle (12B,)).
        """
        lo, hi, _ = self.box_arrays()
        corners = np.array(
            [[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], dtype=np.float64
        )
        # Two triangles per face, outward winding; face code = axis * 2 + (1 if + side).
        faces = [
            ((0, 2, 1), 4),
            ((0, 3, 2), 4),
            ((4, 5, 6), 5),
            ((4, 6, 7), 5),
            ((0, 1, 5), 2),
            ((0, 5, 4), 2),
            ((2, 3, 7), 3),
            ((2, 7, 6), 3),
            ((1, 2, 6), 1),
            ((1, 6, 5), 1),
            ((3, 0, 4), 0),
            ((3, 4, 7), 0),
        ]
        fidx = np.array([f for f, _ in faces])
        fcode = np.array([c for _, c in faces], dtype=np.int8)
        verts = lo[:, None, :] + corners[None] * (hi - lo)[:, None, :]  # (B, 8, 3)
        tris = verts[:, fidx]  # (B, 12, 3, 3)
        nb = len(lo)
        return (
            tris.reshape(-1, 3, 3).astype(np.float32),
            np.repeat(np.arange(nb), 12),
            np.tile(fcode, nb),
        )

    # ------------------------------------------------------------------ (de)serialisation
    def to_dict(self) -> dict:
        """JSON-friendly description (what ``scene.json`` holds)."""
        return {
            "kind": self.kind,
            "seed": self.seed,
            "floors": self.floors,
            "boxes": [asdict(b) for b in self.boxes],
            "rooms": [asdict(r) for r in self.rooms],
            "doorways": [asdict(d) for d in self.doorways],
            "lights": [asdict(li) for li in self.lights],
            "materials": self.materials,
            "appearance": self.appearance,
        }

    @classmethod
    def from_dict(cls, d: dict) -> Scene:
        """Inverse of :meth:`to_dict`."""
        try:
            return cls(
                kind=d["kind"],
                seed=int(d["seed"]),
                floors=int(d.get("floors", 1)),
                boxes=[_box(b) for b in d["boxes"]],
                rooms=[
                    Room(r["id"], r["kind"], r["floor"], tuple(r["lo"]), tuple(r["hi"]), r.get("name", ""))
                    for r in d["rooms"]
                ],
                doorways=[
                    Doorway(tuple(x["center"]), tuple(x["rooms"]), x["width"], x["height"], x["normal_axis"])
                    for x in d.get("doorways", [])
                ],
                lights=[
                    Light(tuple(x["position"]), tuple(x["color"]), x["intensity"], x["room"])
                    for x in d.get("lights", [])
                ],
                materials=list(d.get("materials", [])),
                appearance=dict(d.get("appearance", {})),
            )
        except (KeyError, TypeError, ValueError) as exc:
            raise DataError(f"scene description is malformed: {exc}") from exc

    def save(self, path: str | Path) -> None:
        """Write ``scene.json``."""
        Path(path).write_text(json.dumps(self.to_dict()))

    @classmethod
    def load(cls, path: str | Path) -> Scene:
        """Read ``scene.json``."""
        try:
            return cls.from_dict(json.loads(Path(path).read_text()))
        except (OSError, json.JSONDecodeError) as exc:
            raise DataError(f"{path}: cannot read scene description: {exc}") from exc

    def adjacency(self) -> set[tuple[int, int]]:
        """Room pairs connected by a doorway (smaller id first)."""
        return {(min(d.rooms), max(d.rooms)) for d in self.doorways}


def _box(b: dict) -> Box:
    return Box(
        tuple(b["lo"]),
        tuple(b["hi"]),
        int(b["label"]),
        int(b["material"]),
        int(b.get("room", 0)),
        int(b.get("obj", 0)),
        tuple(b.get("uv_offset", (0.0, 0.0))),
        bool(b.get("uv_swap", False)),
    )
