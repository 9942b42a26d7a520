"""Scene builder primitives: materials, boxes, rooms, wall openings, room shells, windows, lights.

Geometry is built from axis-aligned boxes. Each room owns half-thickness walls just outside its interior,
so two neighbouring rooms separated by the wall thickness form one wall with a different paint on each
side. Openings (doors, windows) are cut into both halves at the same place.
"""

from __future__ import annotations

import itertools
from collections.abc import Iterable

import numpy as np

from gem_occ_ros.data.scene import Box, Doorway, Light, Room, Scene
from gem_occ_ros.data.textures import make_material
from gem_occ_ros.labels import CEILING as CEIL
from gem_occ_ros.labels import FLOOR, WINDOW
from gem_occ_ros.labels import WALL as WALLC

__all__ = [
    "DOOR_H",
    "DOOR_W",
    "SLAB",
    "WALL",
    "Footprint",
    "SceneBuilder",
]

WALL = 0.12
"""Total wall thickness between two interiors (m)."""
SLAB = 0.1
"""Half slab thickness (ceiling box below, floor box above) (m)."""
DOOR_W, DOOR_H = 0.95, 2.05
"""Door opening width and height (m)."""


Footprint = tuple[float, float, float, float]
"""A footprint on the floor plane: (x_min, y_min, x_max, y_max) (m)."""

_Opening = tuple[float, float, float, float, str]
"""An opening in a wall side: centre along the wall, width, bottom z, top z, ``door`` or ``window``."""


class SceneBuilder:
    """Collects the boxes, rooms, doorways, lights and materials of one scene, drawing from one generator.

    Args:
        rng: The scene's random generator (every draw of the scene comes from it, in call order).
        kind: Scene kind (``room`` or ``building``).
        seed: Seed the scene is generated from.
    """

    def __init__(self, rng: np.random.Generator, kind: str, seed: int) -> None:
        self.rng = rng
        self.kind = kind
        self.seed = seed
        self.boxes: list[Box] = []
        self.rooms: list[Room] = []
        self.doorways: list[Doorway] = []
        self.lights: list[Light] = []
        self.materials: list[dict] = []
        self.openings: dict[tuple[int, int, int], list[_Opening]] = {}
        self._obj = 0

    # ---------------------------------------------------------------- primitives
    def material(self, label: int, family: str | None = None) -> int:
        """Draw a material for class ``label`` and return its index."""
        self.materials.append(make_material(self.rng, label, family=family))
        return len(self.materials) - 1

    def box(
        self,
        lo: Iterable[float],
        hi: Iterable[float],
        label: int,
        mat: int,
        room: int = 0,
        obj: int = 0,
        swap: bool | None = None,
    ) -> None:
        """Add a box (skipped if flat along an axis); its texture offset (and swap, unless given) is drawn."""
        lo3, hi3 = _vec3(lo), _vec3(hi)
        if any(h - lo_ <= 1e-4 for lo_, h in zip(lo3, hi3)):
            return
        off = (float(self.rng.uniform(0, 4)), float(self.rng.uniform(0, 4)))
        swap = bool(self.rng.random() < 0.5) if swap is None else swap
        self.boxes.append(Box(lo3, hi3, int(label), int(mat), int(room), int(obj), off, swap))

    def new_obj(self) -> int:
        """A new object instance id (1, 2, ...)."""
        self._obj += 1
        return self._obj

    def add_room(self, kind: str, floor: int, lo: Iterable[float], hi: Iterable[float], name: str = "") -> Room:
        """Add a room interior (ids 1, 2, ... in call order)."""
        r = Room(len(self.rooms) + 1, kind, floor, _vec3(lo), _vec3(hi), name)
        self.rooms.append(r)
        return r

    # ---------------------------------------------------------------- openings
    def opening(self, room: Room, side: int, center: float, width: float, z0: float, z1: float, what: str) -> None:
        """Record an opening in a wall side of a room. side: 0 -x, 1 +x, 2 -y, 3 +y."""
        self.openings.setdefault((room.id, side, 0), []).append((center, width, z0, z1, what))

    def door_between(self, a: Room, b: Room, center: float, *, axis: int, z0: float | None = None) -> None:
        """A doorway in the wall between rooms a and b; axis is the wall normal (0 x, 1 y)."""
        z0 = a.lo[2] if z0 is None else z0
        if axis == 0:
            sa, sb = (1, 0) if a.hi[0] < b.lo[0] else (0, 1)
            xw = a.hi[0] + WALL / 2 if sa == 1 else a.lo[0] - WALL / 2
            c3 = (xw, center, z0)
        else:
            sa, sb = (3, 2) if a.hi[1] < b.lo[1] else (2, 3)
            yw = a.hi[1] + WALL / 2 if sa == 3 else a.lo[1] - WALL / 2
            c3 = (center, yw, z0)
        self.opening(a, sa, center, DOOR_W, z0, z0 + DOOR_H, "door")
        self.opening(b, sb, center, DOOR_W, z0, z0 + DOOR_H, "door")
        self.doorways.append(Doorway(_vec3(c3), (a.id, b.id), DOOR_W, DOOR_H, axis))

    # ---------------------------------------------------------------- shell
    def shell(self, room: Room, *, floor_mat: int, wall_mat: int, ceil_mat: int, win_mat: int) -> None:
        """Floor slab, ceiling slab and the four half walls of a room, with their openings cut."""
        x0, y0, z0 = room.lo
        x1, y1, z1 = room.hi
        h = WALL / 2
        self.box((x0 - h, y0 - h, z0 - SLAB), (x1 + h, y1 + h, z0), FLOOR, floor_mat, room.id)
        self.box((x0 - h, y0 - h, z1), (x1 + h, y1 + h, z1 + SLAB), CEIL, ceil_mat, room.id)
        for side in range(4):
            ops = sorted(self.openings.get((room.id, side, 0), []))
            if side in (0, 1):
                xw = (x0 - h, x0) if side == 0 else (x1, x1 + h)
                along = (y0, y1)
            else:
                yw = (y0 - h, y0) if side == 2 else (y1, y1 + h)
                along = (x0 - h, x1 + h)
            edges = sorted({along[0], along[1], *(c - w / 2 for c, w, *_ in ops), *(c + w / 2 for c, w, *_ in ops)})
            cuts = [c for c in edges if along[0] <= c <= along[1]]
            for a, b in itertools.pairwise(cuts):
                mid = (a + b) / 2
                # Openings over this stretch (doors of two storeys may share it): subtract their z ranges.
                holes = sorted((oz0, oz1, what) for c, w, oz0, oz1, what in ops if abs(mid - c) < w / 2)
                spans: list[tuple[float, float]] = []
                zc = z0
                for oz0, oz1, what in holes:
                    spans.append((zc, oz0))
                    zc = oz1
                    if what == "window":
                        self._pane(side, room, a, b, oz0, oz1, win_mat, xw if side < 2 else yw)
                spans.append((zc, z1))
                for za, zb in spans:
                    if side < 2:
                        self.box((xw[0], a, za), (xw[1], b, zb), WALLC, wall_mat, room.id)
                    else:
                        self.box((a, yw[0], za), (b, yw[1], zb), WALLC, wall_mat, room.id)

    def _pane(
        self, side: int, room: Room, a: float, b: float, z0: float, z1: float, mat: int, across: tuple[float, float]
    ) -> None:
        mid = (across[0] + across[1]) / 2
        if side < 2:
            self.box((mid - 0.01, a, z0), (mid + 0.01, b, z1), WINDOW, mat, room.id, swap=False)
        else:
            self.box((a, mid - 0.01, z0), (b, mid + 0.01, z1), WINDOW, mat, room.id, swap=False)

    def window(self, room: Room, side: int) -> None:
        """A window in an exterior wall side, if it is long enough."""
        lo, hi = room.lo, room.hi
        length = (hi[1] - lo[1]) if side < 2 else (hi[0] - lo[0])
        if length < 1.6:
            return
        w = float(self.rng.uniform(0.9, min(2.0, length - 0.6)))
        a0 = lo[1] if side < 2 else lo[0]
        c = a0 + float(self.rng.uniform(0.3 + w / 2, length - 0.3 - w / 2))
        sill = lo[2] + float(self.rng.uniform(0.75, 1.0))
        top = min(hi[2] - 0.25, sill + float(self.rng.uniform(1.1, 1.5)))
        self.opening(room, side, c, w, sill, top, "window")

    def lights_for(self, room: Room) -> None:
        """Ceiling lights of a room: one, or two along its long axis in a room of 14 m² or more."""
        warm = self.rng.uniform(0, 1)
        color = (1.0, 0.92 - 0.12 * warm + 0.08, 0.85 - 0.3 * warm + 0.1)
        area = (room.hi[0] - room.lo[0]) * (room.hi[1] - room.lo[1])
        n = 1 if area < 14 else 2
        for i in range(n):
            f = (i + 1) / (n + 1)
            long_x = room.hi[0] - room.lo[0] >= room.hi[1] - room.lo[1]
            px = room.lo[0] + (room.hi[0] - room.lo[0]) * (f if long_x else 0.5)
            py = room.lo[1] + (room.hi[1] - room.lo[1]) * (0.5 if long_x else f)
            pz = room.hi[2] - 0.25
            inten = float(self.rng.uniform(0.7, 1.3)) * (2.0 + area / n * 0.25)
            self.lights.append(Light((float(px), float(py), float(pz)), _vec3(color), inten, room.id))

    def finish(self, floors: int) -> Scene:
        """Draw the global appearance and return the scene."""
        app = {
            "exposure": float(self.rng.uniform(0.8, 1.25)),
            "ambient": float(self.rng.uniform(0.12, 0.3)),
            "tint": [float(v) for v in self.rng.uniform(0.93, 1.07, 3)],
            "noise": float(self.rng.uniform(0.006, 0.02)),
        }
        return Scene(
            self.kind, self.seed, self.boxes, self.rooms, self.doorways, self.lights, self.materials, floors, app
        )


def _vec3(v: Iterable[float]) -> tuple[float, float, float]:
    x, y, z = (float(c) for c in v)
    return x, y, z
