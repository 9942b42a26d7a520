"""Procedural indoor layouts: a furnished room (with a hallway) and multi-room buildings (one or two storeys).

The scenes are pure functions of their seed: every draw comes from one generator, in a fixed order, through a
:class:`~gem_occ_ros.data.scene_builder.SceneBuilder` (shells, doors, windows, lights) and a
:class:`~gem_occ_ros.data.furniture.Furnisher` (the furniture).
"""

from __future__ import annotations

import itertools

import numpy as np

from gem_occ_ros.data.furniture import Furnisher
from gem_occ_ros.data.scene import Light, Room, Scene
from gem_occ_ros.data.scene_builder import SLAB, WALL, Footprint, SceneBuilder
from gem_occ_ros.labels import CEILING as CEIL
from gem_occ_ros.labels import FLOOR, WINDOW
from gem_occ_ros.labels import WALL as WALLC

__all__ = ["FLIGHT", "LANDING", "MAX_ROOMS_PER_SIDE", "RUN", "STEPS", "make_building", "make_room_scene"]

FLIGHT, LANDING, RUN, STEPS = 1.2, 1.2, 0.28, 8
"""The stairwell: flight width, landing length, step run (m) and steps per flight."""

_ROOM_TYPES: dict[str, list[str]] = {
    "bedroom": ["bed", "nightstand", "nightstand", "wardrobe", "desk", "lamp", "boxes", "shelf"],
    "living": ["sofa", "tv_stand", "coffee", "shelf", "sideboard", "lamp", "chair", "boxes"],
    "office": ["desk", "desk", "shelf", "shelf", "sideboard", "boxes", "lamp", "chair"],
    "dining": ["table", "sideboard", "shelf", "lamp", "boxes", "tv_stand"],
    "studio": ["bed", "sofa", "tv_stand", "table", "wardrobe", "shelf", "nightstand", "desk", "lamp", "boxes"],
}


def _door_keepout(b: SceneBuilder, room: Room) -> list[Footprint]:
    """Footprints in front of the room's doors where no furniture may stand."""
    out = []
    for d in b.doorways:
        if room.id not in d.rooms:
            continue
        cx, cy = d.center[0], d.center[1]
        r = 1.1
        out.append((cx - r, cy - r, cx + r, cy + r))
    return out


def _walkway(room: Room) -> Footprint:
    cx, cy = (room.lo[0] + room.hi[0]) / 2, (room.lo[1] + room.hi[1]) / 2
    return (cx - 0.45, cy - 0.45, cx + 0.45, cy + 0.45)


def _room_materials(b: SceneBuilder, *, floor_family: str | None = None) -> dict[str, int]:
    return {
        "floor_mat": b.material(FLOOR, floor_family),
        "wall_mat": b.material(WALLC),
        "ceil_mat": b.material(CEIL),
        "win_mat": b.material(WINDOW),
    }


def make_room_scene(seed: int) -> Scene:
    """A furnished room with all 11 classes, windows, and a doorway into a hallway (room ids 1 and 2).

    Args:
        seed: Random seed (the scene is a pure function of it).
    """
    for attempt in range(50):
        scene = _room_attempt(seed, attempt)
        if {bx.label for bx in scene.boxes} >= set(range(1, 12)):
            return scene
    return scene  # pragma: no cover - 50 misses in a row do not happen with these sizes


def _room_attempt(seed: int, attempt: int) -> Scene:
    rng = np.random.default_rng([seed, 1, attempt])
    b = SceneBuilder(rng, "room", seed)
    w, d, h = rng.uniform(5.0, 7.0), rng.uniform(4.6, 6.2), rng.uniform(2.6, 3.0)
    room = b.add_room("room", 0, (0.0, 0.0, 0.0), (w, d, h), "studio")
    hw = rng.uniform(1.4, 1.8)
    hall = b.add_room("corridor", 0, (0.0, d + WALL, 0.0), (w, d + WALL + hw, h), "hallway")
    b.door_between(room, hall, float(rng.uniform(1.0, w - 1.0)), axis=1)
    for side in (0, 1, 2):
        if side == 2 or rng.random() < 0.6:
            b.window(room, side)
    b.window(hall, 3)
    for r in (room, hall):
        b.shell(r, **_room_materials(b))
        b.lights_for(r)
    kinds = ["table", "bed", "sofa", "tv_stand", "wardrobe", "shelf", "nightstand", "lamp", "boxes"]
    furnisher = Furnisher(b)
    furnisher.furnish(room, kinds, _door_keepout(b, room))
    furnisher.furnish(hall, ["sideboard", "boxes"], [*_door_keepout(b, hall), _walkway(hall)])
    return b.finish(1)


MAX_ROOMS_PER_SIDE = 12
"""Most rooms on one side of a building's corridor (``make_building(rooms_per_side=)``)."""


def make_building(seed: int, *, floors: int = 1, rooms_per_side: int | None = None) -> Scene:
    """A building: rooms on both sides of a corridor, doors (some between neighbouring rooms), windows.

    Two storeys repeat the footprint and are connected by a U-shaped stairwell at the corridor's end.

    Args:
        seed: Random seed.
        floors: 1 or 2.
        rooms_per_side: Rooms on each side of the corridor (2..``MAX_ROOMS_PER_SIDE``); default: 2 or 3
            per side, drawn from the seed (larger values make longer buildings, for scaling studies).
    """
    if floors not in (1, 2):
        raise ValueError(f"floors must be 1 or 2, got {floors}")
    if rooms_per_side is not None and not 2 <= rooms_per_side <= MAX_ROOMS_PER_SIDE:
        raise ValueError(f"rooms_per_side must be in 2..{MAX_ROOMS_PER_SIDE}, got {rooms_per_side}")
    rng = np.random.default_rng([seed, 2, floors])
    b = SceneBuilder(rng, "building", seed)
    furnisher = Furnisher(b)
    cw = float(rng.uniform(1.5, 1.9))
    n_n, n_s = int(rng.integers(2, 4)), int(rng.integers(2, 4))
    if rooms_per_side is not None:
        # Drawn even when overridden, so the draws after them match the seed's default building.
        n_n = n_s = int(rooms_per_side)
    widths_n = list(rng.uniform(3.0, 4.6, n_n))
    widths_s = list(rng.uniform(3.0, 4.6, n_s))
    dn, ds = float(rng.uniform(3.3, 4.6)), float(rng.uniform(3.3, 4.6))
    total_n = sum(widths_n) + WALL * (n_n - 1)
    total_s = sum(widths_s) + WALL * (n_s - 1)
    length = max(total_n, total_s)
    widths_n[-1] += length - total_n
    widths_s[-1] += length - total_s
    h = float(rng.uniform(2.6, 2.9))
    storey = h + 2 * SLAB
    names = list(_ROOM_TYPES)
    stair = None
    for f in range(floors):
        z0 = f * storey
        corridor = b.add_room("corridor", f, (0.0, 0.0, z0), (length, cw, z0 + h), "corridor")
        rows = []
        for widths, north in ((widths_n, True), (widths_s, False)):
            x = 0.0
            row = []
            for wi in widths:
                if north:
                    lo, hi = (x, cw + WALL, z0), (x + wi, cw + WALL + dn, z0 + h)
                else:
                    lo, hi = (x, -WALL - ds, z0), (x + wi, -WALL, z0 + h)
                name = str(rng.choice(names[:4]))
                r = b.add_room("room", f, lo, hi, name)
                row.append(r)
                c = float(rng.uniform(lo[0] + 0.7, hi[0] - 0.7))
                b.door_between(r, corridor, c, axis=1)
                b.window(r, 3 if north else 2)
                x += wi + WALL
            b.window(row[0], 0)
            b.window(row[-1], 1)
            # Some neighbouring rooms share a door, which makes loops in the room graph.
            for ra, rc in itertools.pairwise(row):
                if rng.random() < 0.4:
                    lo_y = max(ra.lo[1], rc.lo[1]) + 0.7
                    hi_y = min(ra.hi[1], rc.hi[1]) - 0.7
                    if hi_y > lo_y:
                        b.door_between(ra, rc, float(rng.uniform(lo_y, hi_y)), axis=0)
            rows.append(row)
        b.window(corridor, 0)
        if floors == 2:
            if stair is None:
                cy = cw / 2
                lo = (length + WALL, cy - FLIGHT / 2, 0.0)
                hi = (length + WALL + 2 * LANDING + STEPS * RUN, cy + FLIGHT / 2 + WALL + FLIGHT, storey + h)
                stair = b.add_room("stairwell", 0, lo, hi, "stairwell")
            # Both storeys enter the stairwell on the corridor's axis (the top landing is above the bottom one).
            b.door_between(corridor, stair, cw / 2, axis=0, z0=z0)
        else:
            b.window(corridor, 1)
        for r in [corridor, *rows[0], *rows[1]]:
            b.shell(r, **_room_materials(b))
            b.lights_for(r)
        for r in [*rows[0], *rows[1]]:
            kinds = list(_ROOM_TYPES[r.name])
            rng.shuffle(kinds)
            furnisher.furnish(r, kinds, [*_door_keepout(b, r), _walkway(r)])
        furnisher.furnish(corridor, ["boxes", "sideboard"], [*_door_keepout(b, corridor), _walkway(corridor)])
    if stair is not None:
        _stairs(b, stair, storey)
    return b.finish(floors)


def _stairs(b: SceneBuilder, s: Room, storey: float) -> None:
    """A U-shaped stair: south flight going +x, a mid landing, north flight going -x, a top landing.

    The top landing spans the stairwell's width above the bottom landing, so both storeys' doors sit on
    the corridor axis; the space above the south flight stays open up to the stairwell ceiling.
    """
    b.window(s, 1)
    b.shell(s, **_room_materials(b, floor_family="floor_tiles"))
    m = b.material(FLOOR, "floor_tiles")
    under = b.material(CEIL)
    core = b.material(WALLC)
    rise = storey / (2 * STEPS)
    x_a = s.lo[0] + LANDING
    mid = s.lo[1] + FLIGHT + WALL / 2
    z0 = s.lo[2]
    for k in range(STEPS):
        xs = x_a + k * RUN
        b.box((xs, s.lo[1], z0), (xs + RUN, mid - WALL / 2, z0 + (k + 1) * rise), FLOOR, m, s.id, swap=False)
    xm = x_a + STEPS * RUN
    b.box((xm, s.lo[1], z0), (s.hi[0], s.hi[1], z0 + STEPS * rise), FLOOR, m, s.id, swap=False)
    for k in range(STEPS):
        xe = xm - k * RUN
        b.box((xe - RUN, mid + WALL / 2, z0), (xe, s.hi[1], z0 + (STEPS + k + 1) * rise), FLOOR, m, s.id, swap=False)
    b.box((s.lo[0], s.lo[1], z0 + storey - 2 * SLAB), (x_a, s.hi[1], z0 + storey - SLAB), CEIL, under, s.id)
    b.box((s.lo[0], s.lo[1], z0 + storey - SLAB), (x_a, s.hi[1], z0 + storey), FLOOR, m, s.id, swap=False)
    # Core wall between the flights, up to railing height above the upper storey's floor.
    b.box((x_a, mid - WALL / 2, z0), (xm, mid + WALL / 2, z0 + storey + 1.0), WALLC, core, s.id)
    b.lights.append(Light((s.lo[0] + 0.6, (s.lo[1] + mid) / 2, z0 + storey - 0.5), (1.0, 0.95, 0.9), 4.0, s.id))
    b.lights.append(Light((xm, mid, s.hi[2] - 0.3), (1.0, 0.95, 0.9), 5.0, s.id))
