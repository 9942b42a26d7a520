"""Procedural indoor layouts: a furnished room (with a hallway) and multi-room buildings (one or two storeys).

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

__all__ = ["WALL", "make_building", "make_room_scene"]

WALL = 0.12
"""Total wall thickness between two interiors (m)."""
SLAB = 0.1
"""Half slab thickness (ceiling box below, floor box above) (m)."""
DOOR_W, DOOR_H = 0.95, 2.05
FLIGHT, LANDING, RUN, STEPS = 1.2, 1.2, 0.28, 8

CEIL, FLOOR, WALLC, WINDOW, CHAIR, BED, SOFA, TABLE, TV, FURN, OBJ = range(1, 12)


class _Builder:
    def __init__(self, rng: np.random.Generator, kind: str, seed: int) -> None:
        self.rng = rng
        self.kind = kind
        self.seed = seed
        self.boxes: list[Box] = []
        self.rooms: list[Room] = []
        self.doorways: list[Doorway] = []
        self.lights: list[Light] = []
        self.materials: list[dict] = []
        self.openings: dict[tuple[int, int, int], list[tuple[float, float, float, float, str]]] = {}
        self._obj = 0

    # ---------------------------------------------------------------- primitives
    def material(self, label: int, family: str | None = None) -> int:
        self.materials.append(make_material(self.rng, label, family=family))
        return len(self.materials) - 1

    def box(self, lo, hi, label, mat, room=0, obj=0, swap=None) -> None:
        lo = tuple(float(v) for v in lo)
        hi = tuple(float(v) for v in hi)
        if any(h - lo_ <= 1e-4 for lo_, h in zip(lo, hi)):
            return
        off = (float(self.rng.uniform(0, 4)), float(self.rng.uniform(0, 4)))
        swap = bool(self.rng.random() < 0.5) if swap is None else swap
        self.boxes.append(Box(lo, hi, int(label), int(mat), int(room), int(obj), off, swap))

    def new_obj(self) -> int:
        self._obj += 1
        return self._obj

    def add_room(self, kind, floor, lo, hi, name="") -> Room:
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
    def shell(self, room: Room, *, floor_mat: int, wall_mat: int, ceil_mat: int, win_mat: int, slab=True) -> None:
        x0, y0, z0 = room.lo
        x1, y1, z1 = room.hi
        h = WALL / 2
        if slab:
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
            cuts = sorted({along[0], along[1], *(c - w / 2 for c, w, *_ in ops), *(c + w / 2 for c, w, *_ in ops)})
            cuts = [c for c in cuts if along[0] <= c <= along[1]]
            for a, b in itertools.pairwise(cuts):
                mid = (a + b) / 2
                # Openings over this stretch (doors of two storeys may share it): subtract their z ranges.
                holes = sorted((oz0, oz1, what) for c, w, oz0, oz1, what in ops if abs(mid - c) < w / 2)
                spans, zc = [], z0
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

    def _pane(self, side, room, a, b, z0, z1, mat, across) -> None:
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
        app = {
            "exposure": float(self.rng.uniform(0.8, 1.25)),
            "ambient": float(self.rng.uniform(0.12, 0.3)),
            "tint": [float(v) for v in self.rng.uniform(0.93, 1.07, 3)],
            "noise": float(self.rng.uniform(0.006, 0.02)),
        }
        return Scene(
            self.kind, self.seed, self.boxes, self.rooms, self.doorways, self.lights, self.materials, floors, app
        )

    # ---------------------------------------------------------------- furniture
    def furnish(self, room: Room, kinds: list[str], keepout: list[tuple[float, float, float, float]]) -> None:
        """Place furniture along walls and in the room, avoiding door zones and a central walkway."""
        placed = list(keepout)
        for kind in kinds:
            for _ in range(40):
                fp = self._try_place(room, kind, placed)
                if fp is not None:
                    placed.append(fp)
                    break

    def _try_place(self, room: Room, kind: str, placed) -> tuple | None:
        rng = self.rng
        x0, y0, zf = room.lo
        x1, y1, _ = room.hi
        sizes = {
            "bed": (rng.uniform(1.3, 1.8), 2.05),
            "sofa": (rng.uniform(1.6, 2.3), rng.uniform(0.85, 0.95)),
            "wardrobe": (rng.uniform(1.0, 1.8), 0.6),
            "shelf": (rng.uniform(0.8, 1.2), 0.35),
            "sideboard": (rng.uniform(1.1, 1.8), 0.45),
            "nightstand": (0.45, 0.42),
            "tv_stand": (rng.uniform(1.2, 1.6), 0.42),
            "desk": (rng.uniform(1.2, 1.6), rng.uniform(0.6, 0.75)),
            "table": (rng.uniform(1.2, 1.8), rng.uniform(0.8, 1.0)),
            "coffee": (rng.uniform(0.8, 1.2), rng.uniform(0.5, 0.6)),
            "chair": (0.46, 0.46),
            "boxes": (rng.uniform(0.3, 0.6), rng.uniform(0.3, 0.5)),
            "lamp": (0.3, 0.3),
        }
        w, d = sizes[kind]
        against_wall = kind not in ("table", "coffee", "chair")
        facing = int(rng.integers(0, 4))  # the object's front looks along: 0 +x, 1 -x, 2 +y, 3 -y
        if against_wall:
            side = int(rng.integers(0, 4))  # back to wall side: 0 -x, 1 +x, 2 -y, 3 +y
            facing = {0: 0, 1: 1, 2: 2, 3: 3}[side]
            if side < 2:
                fx, fy = d, w
                cy = rng.uniform(y0 + fy / 2 + 0.02, max(y0 + fy / 2 + 0.02, y1 - fy / 2 - 0.02))
                cx = x0 + fx / 2 + 0.02 if side == 0 else x1 - fx / 2 - 0.02
            else:
                fx, fy = w, d
                cx = rng.uniform(x0 + fx / 2 + 0.02, max(x0 + fx / 2 + 0.02, x1 - fx / 2 - 0.02))
                cy = y0 + fy / 2 + 0.02 if side == 2 else y1 - fy / 2 - 0.02
        else:
            fx, fy = (d, w) if facing < 2 else (w, d)
            cx = rng.uniform(x0 + 0.9, max(x0 + 0.9, x1 - 0.9))
            cy = rng.uniform(y0 + 0.9, max(y0 + 0.9, y1 - 0.9))
        fp = (cx - fx / 2, cy - fy / 2, cx + fx / 2, cy + fy / 2)
        if fp[0] < x0 or fp[1] < y0 or fp[2] > x1 or fp[3] > y1:
            return None
        # Tables and desks bring chairs: keep room for them.
        g = {"table": 0.6, "desk": 0.55}.get(kind, 0.0)
        fp_check = (fp[0] - g, fp[1] - g, fp[2] + g, fp[3] + g)
        for q in placed:
            if _overlap(fp_check, q, 0.08):
                return None
        getattr(self, f"_make_{kind}")(room, fp, zf, facing)
        return fp_check

    # Each maker gets the footprint (xa, ya, xb, yb), floor z and the facing direction of its front.
    def _legs(self, fp, z0, z1, t, label, mat, room, obj) -> None:
        xa, ya, xb, yb = fp
        for x, y in ((xa, ya), (xb - t, ya), (xa, yb - t), (xb - t, yb - t)):
            self.box((x, y, z0), (x + t, y + t, z1), label, mat, room.id, obj)

    def _back_strip(self, fp, facing, depth):
        """Sub-footprint of the back part (opposite the front) of ``depth``."""
        xa, ya, xb, yb = fp
        return {
            0: (xa, ya, xa + depth, yb),
            1: (xb - depth, ya, xb, yb),
            2: (xa, ya, xb, ya + depth),
            3: (xa, yb - depth, xb, yb),
        }[facing]

    def _side_strips(self, fp, facing, width):
        xa, ya, xb, yb = fp
        if facing < 2:
            return [(xa, ya, xb, ya + width), (xa, yb - width, xb, yb)]
        return [(xa, ya, xa + width, yb), (xb - width, ya, xb, yb)]

    def _make_chair(self, room, fp, zf, facing) -> None:
        o = self.new_obj()
        m = self.material(CHAIR)
        legs = self.material(CHAIR, "metal") if self.rng.random() < 0.5 else m
        seat = zf + self.rng.uniform(0.42, 0.48)
        self._legs(fp, zf, seat - 0.05, 0.04, CHAIR, legs, room, o)
        self.box((fp[0], fp[1], seat - 0.05), (fp[2], fp[3], seat), CHAIR, m, room.id, o)
        b = self._back_strip(fp, facing, 0.05)
        self.box((b[0], b[1], seat), (b[2], b[3], zf + self.rng.uniform(0.85, 1.0)), CHAIR, m, room.id, o)

    def _make_table(self, room, fp, zf, facing, h=None) -> None:
        o = self.new_obj()
        m = self.material(TABLE)
        h = zf + (h or self.rng.uniform(0.72, 0.78))
        self._legs(fp, zf, h - 0.04, 0.06, TABLE, m, room, o)
        self.box((fp[0], fp[1], h - 0.04), (fp[2], fp[3], h), TABLE, m, room.id, o)
        self._clutter(room, fp, h, n=int(self.rng.integers(1, 4)))
        if self.rng.random() < 0.8:
            # Chairs around a table are what one sees in dining rooms and offices.
            xa, ya, xb, yb = fp
            for side in self.rng.permutation(4)[: int(self.rng.integers(1, 4))]:
                cx, cy = (xa + xb) / 2, (ya + yb) / 2
                # The chair faces the table: west of it looks +x (0), east -x (1), south +y (2), north -y (3).
                cfp = {
                    0: (xa - 0.55, cy - 0.23, xa - 0.09, cy + 0.23),
                    1: (xb + 0.09, cy - 0.23, xb + 0.55, cy + 0.23),
                    2: (cx - 0.23, ya - 0.55, cx + 0.23, ya - 0.09),
                    3: (cx - 0.23, yb + 0.09, cx + 0.23, yb + 0.55),
                }[int(side)]
                if self._inside(room, cfp):
                    self._make_chair(room, cfp, zf, int(side))

    def _make_desk(self, room, fp, zf, facing) -> None:
        o = self.new_obj()
        m = self.material(TABLE)
        h = zf + 0.75
        self._legs(fp, zf, h - 0.04, 0.05, TABLE, m, room, o)
        self.box((fp[0], fp[1], h - 0.04), (fp[2], fp[3], h), TABLE, m, room.id, o)
        # A monitor on the desk (tv class), set back towards the wall.
        b = self._back_strip(fp, facing, 0.2)
        cx, cy = (b[0] + b[2]) / 2, (b[1] + b[3]) / 2
        mw = 0.55
        tv = self.material(TV)
        if facing < 2:
            self.box(
                (cx - 0.02, cy - mw / 2, h + 0.1), (cx + 0.02, cy + mw / 2, h + 0.45), TV, tv, room.id, self.new_obj()
            )
        else:
            self.box(
                (cx - mw / 2, cy - 0.02, h + 0.1), (cx + mw / 2, cy + 0.02, h + 0.45), TV, tv, room.id, self.new_obj()
            )
        self.box((cx - 0.03, cy - 0.03, h), (cx + 0.03, cy + 0.03, h + 0.1), TV, tv, room.id)
        self._clutter(room, self._front_half(fp, facing), h, n=2)
        chair_fp = self._in_front(fp, facing, 0.46)
        if chair_fp is not None and self._inside(room, chair_fp):
            self._make_chair(room, chair_fp, zf, {0: 1, 1: 0, 2: 3, 3: 2}[facing])

    def _front_half(self, fp, facing):
        xa, ya, xb, yb = fp
        mx, my = (xa + xb) / 2, (ya + yb) / 2
        return {0: (mx, ya, xb, yb), 1: (xa, ya, mx, yb), 2: (xa, my, xb, yb), 3: (xa, ya, xb, my)}[facing]

    def _in_front(self, fp, facing, s):
        xa, ya, xb, yb = fp
        mx, my = (xa + xb) / 2, (ya + yb) / 2
        return {
            0: (xb - 0.1, my - s / 2, xb - 0.1 + s, my + s / 2),
            1: (xa + 0.1 - s, my - s / 2, xa + 0.1, my + s / 2),
            2: (mx - s / 2, yb - 0.1, mx + s / 2, yb - 0.1 + s),
            3: (mx - s / 2, ya + 0.1 - s, mx + s / 2, ya + 0.1),
        }[facing]

    @staticmethod
    def _inside(room, fp) -> bool:
        return fp[0] > room.lo[0] and fp[1] > room.lo[1] and fp[2] < room.hi[0] and fp[3] < room.hi[1]

    def _make_coffee(self, room, fp, zf, facing) -> None:
        self._make_table(room, fp, zf, facing, h=self.rng.uniform(0.4, 0.48))

    def _make_bed(self, room, fp, zf, facing) -> None:
        o = self.new_obj()
        frame = self.material(BED, "quilt")
        quilt = self.material(BED, "quilt")
        self.box((fp[0], fp[1], zf), (fp[2], fp[3], zf + 0.3), BED, frame, room.id, o)
        self.box(
            (fp[0] + 0.02, fp[1] + 0.02, zf + 0.3), (fp[2] - 0.02, fp[3] - 0.02, zf + 0.55), BED, quilt, room.id, o
        )
        hb = self._back_strip(fp, facing, 0.08)
        wood = self.material(FURN)
        self.box((hb[0], hb[1], zf), (hb[2], hb[3], zf + self.rng.uniform(0.9, 1.2)), BED, wood, room.id, o)
        # Pillows (objects, as in the NYU40 -> 11-class mapping).
        pl = self._back_strip(fp, facing, 0.5)
        pillow = self.material(OBJ, "ceramic")
        if facing < 2:
            xa, xb = (pl[0] + 0.1, pl[2] - 0.05) if facing == 0 else (pl[0] + 0.05, pl[2] - 0.1)
            ym = (pl[1] + pl[3]) / 2
            for ya, yb in ((pl[1] + 0.1, ym - 0.05), (ym + 0.05, pl[3] - 0.1)):
                self.box((xa, ya, zf + 0.55), (xb, yb, zf + 0.67), OBJ, pillow, room.id)
        else:
            ya, yb = (pl[1] + 0.1, pl[3] - 0.05) if facing == 2 else (pl[1] + 0.05, pl[3] - 0.1)
            xm = (pl[0] + pl[2]) / 2
            for xa, xb in ((pl[0] + 0.1, xm - 0.05), (xm + 0.05, pl[2] - 0.1)):
                self.box((xa, ya, zf + 0.55), (xb, yb, zf + 0.67), OBJ, pillow, room.id)

    def _make_sofa(self, room, fp, zf, facing) -> None:
        o = self.new_obj()
        m = self.material(SOFA)
        self.box((fp[0], fp[1], zf + 0.08), (fp[2], fp[3], zf + 0.44), SOFA, m, room.id, o)
        legs = self.material(SOFA, "leather")
        self._legs(fp, zf, zf + 0.08, 0.05, SOFA, legs, room, o)
        b = self._back_strip(fp, facing, 0.2)
        self.box((b[0], b[1], zf + 0.44), (b[2], b[3], zf + 0.86), SOFA, m, room.id, o)
        for s in self._side_strips(fp, facing, 0.18):
            self.box((s[0], s[1], zf + 0.44), (s[2], s[3], zf + 0.64), SOFA, m, room.id, o)

    def _make_wardrobe(self, room, fp, zf, facing) -> None:
        m = self.material(FURN)
        self.box((fp[0], fp[1], zf), (fp[2], fp[3], zf + self.rng.uniform(1.8, 2.2)), FURN, m, room.id, self.new_obj())

    def _make_sideboard(self, room, fp, zf, facing) -> None:
        m = self.material(FURN)
        h = zf + self.rng.uniform(0.7, 0.9)
        self.box((fp[0], fp[1], zf), (fp[2], fp[3], h), FURN, m, room.id, self.new_obj())
        self._clutter(room, fp, h, n=int(self.rng.integers(1, 4)))

    def _make_nightstand(self, room, fp, zf, facing) -> None:
        m = self.material(FURN)
        self.box((fp[0], fp[1], zf), (fp[2], fp[3], zf + 0.5), FURN, m, room.id, self.new_obj())
        self._clutter(room, fp, zf + 0.5, n=1)

    def _make_tv_stand(self, room, fp, zf, facing) -> None:
        m = self.material(FURN)
        h = zf + 0.5
        self.box((fp[0], fp[1], zf), (fp[2], fp[3], h), FURN, m, room.id, self.new_obj())
        tv = self.material(TV)
        b = self._back_strip(fp, facing, 0.12)
        b = (b[0], b[1], b[2], b[3])
        tw = (fp[3] - fp[1]) if facing < 2 else (fp[2] - fp[0])
        tw = min(tw - 0.1, self.rng.uniform(0.9, 1.4))
        th = tw * 0.58
        if facing < 2:
            cy = (fp[1] + fp[3]) / 2
            self.box(
                (b[0] + 0.03, cy - tw / 2, h + 0.05),
                (b[2] - 0.03, cy + tw / 2, h + 0.05 + th),
                TV,
                tv,
                room.id,
                self.new_obj(),
            )
        else:
            cx = (fp[0] + fp[2]) / 2
            self.box(
                (cx - tw / 2, b[1] + 0.03, h + 0.05),
                (cx + tw / 2, b[3] - 0.03, h + 0.05 + th),
                TV,
                tv,
                room.id,
                self.new_obj(),
            )
        self.box(
            ((fp[0] + fp[2]) / 2 - 0.1, (fp[1] + fp[3]) / 2 - 0.04, h),
            ((fp[0] + fp[2]) / 2 + 0.1, (fp[1] + fp[3]) / 2 + 0.04, h + 0.05),
            TV,
            tv,
            room.id,
        )

    def _make_shelf(self, room, fp, zf, facing) -> None:
        o = self.new_obj()
        m = self.material(FURN)
        h = self.rng.uniform(1.6, 2.0)
        t = 0.025
        for s in self._ends(fp, facing, t):
            self.box((s[0], s[1], zf), (s[2], s[3], zf + h), FURN, m, room.id, o)
        back = self._back_strip(fp, facing, 0.02)
        self.box((back[0], back[1], zf), (back[2], back[3], zf + h), FURN, m, room.id, o)
        n = int(self.rng.integers(3, 6))
        books = self.material(OBJ, "books")
        for k in range(n + 1):
            z = zf + k * (h - t) / n
            self.box((fp[0], fp[1], z), (fp[2], fp[3], z + t), FURN, m, room.id, o)
            if k < n and self.rng.random() < 0.8:
                inner = self._shrink(fp, facing, t)
                self.box(
                    (inner[0], inner[1], z + t),
                    (inner[2], inner[3], z + t + self.rng.uniform(0.15, 0.28)),
                    OBJ,
                    books,
                    room.id,
                    self.new_obj(),
                )

    def _ends(self, fp, facing, t):
        xa, ya, xb, yb = fp
        if facing < 2:
            return [(xa, ya, xb, ya + t), (xa, yb - t, xb, yb)]
        return [(xa, ya, xa + t, yb), (xb - t, ya, xb, yb)]

    def _shrink(self, fp, facing, t):
        xa, ya, xb, yb = fp
        if facing < 2:
            return (xa + 0.03, ya + t + 0.05, xb - 0.05, yb - t - 0.05 - self.rng.uniform(0, (yb - ya) * 0.4))
        return (xa + t + 0.05, ya + 0.03, xb - t - 0.05 - self.rng.uniform(0, (xb - xa) * 0.4), yb - 0.05)

    def _make_boxes(self, room, fp, zf, facing) -> None:
        z = zf
        for _ in range(int(self.rng.integers(1, 3))):
            m = self.material(OBJ)
            s = self.rng.uniform(0.6, 1.0)
            cx, cy = (fp[0] + fp[2]) / 2, (fp[1] + fp[3]) / 2
            hx, hy = (fp[2] - fp[0]) * s / 2, (fp[3] - fp[1]) * s / 2
            h = self.rng.uniform(0.2, 0.4)
            self.box((cx - hx, cy - hy, z), (cx + hx, cy + hy, z + h), OBJ, m, room.id, self.new_obj())
            z += h

    def _make_lamp(self, room, fp, zf, facing) -> None:
        o = self.new_obj()
        pole = self.material(OBJ, "metal")
        shade = self.material(OBJ, "ceramic")
        cx, cy = (fp[0] + fp[2]) / 2, (fp[1] + fp[3]) / 2
        h = self.rng.uniform(1.3, 1.7)
        self.box((cx - 0.12, cy - 0.12, zf), (cx + 0.12, cy + 0.12, zf + 0.03), OBJ, pole, room.id, o)
        self.box((cx - 0.015, cy - 0.015, zf + 0.03), (cx + 0.015, cy + 0.015, zf + h), OBJ, pole, room.id, o)
        self.box((cx - 0.15, cy - 0.15, zf + h), (cx + 0.15, cy + 0.15, zf + h + 0.25), OBJ, shade, room.id, o)

    def _clutter(self, room, fp, z, *, n: int) -> None:
        xa, ya, xb, yb = fp
        for _ in range(n):
            sx, sy = self.rng.uniform(0.06, 0.3, 2)
            sx, sy = min(sx, (xb - xa) * 0.5), min(sy, (yb - ya) * 0.5)
            cx = self.rng.uniform(xa + sx / 2 + 0.02, max(xa + sx / 2 + 0.02, xb - sx / 2 - 0.02))
            cy = self.rng.uniform(ya + sy / 2 + 0.02, max(ya + sy / 2 + 0.02, yb - sy / 2 - 0.02))
            h = self.rng.uniform(0.04, 0.3)
            m = self.material(OBJ)
            self.box((cx - sx / 2, cy - sy / 2, z), (cx + sx / 2, cy + sy / 2, z + h), OBJ, m, room.id, self.new_obj())


def _vec3(v: Iterable[float]) -> tuple[float, float, float]:
    x, y, z = (float(c) for c in v)
    return x, y, z


def _overlap(a, b, margin: float) -> bool:
    return a[0] < b[2] + margin and b[0] < a[2] + margin and a[1] < b[3] + margin and b[1] < a[3] + margin


_ROOM_TYPES: dict[str, list[str]] = {
    "bedroom": ["bed", "nightstand", "nightstand", "wardrobe", "desk", "lamp", "boxes", "shelf"],
    "living": ["sofa", "tv_stand", "coffee", "shelf", "sideboard", "lamp", "chair", "boxes"],
    "office": ["desk", "desk", "shelf", "shelf", "sideboard", "boxes", "lamp", "chair"],
    "dining": ["table", "sideboard", "shelf", "lamp", "boxes", "tv_stand"],
    "studio": ["bed", "sofa", "tv_stand", "table", "wardrobe", "shelf", "nightstand", "desk", "lamp", "boxes"],
}


def _door_keepout(b: _Builder, room: Room) -> list[tuple[float, float, float, float]]:
    """Footprints in front of the room's doors where no furniture may stand."""
    out = []
    for d in b.doorways:
        if room.id not in d.rooms:
            continue
        cx, cy = d.center[0], d.center[1]
        r = 1.1
        out.append((cx - r, cy - r, cx + r, cy + r))
    return out


def _walkway(room: Room) -> tuple[float, float, float, float]:
    cx, cy = (room.lo[0] + room.hi[0]) / 2, (room.lo[1] + room.hi[1]) / 2
    return (cx - 0.45, cy - 0.45, cx + 0.45, cy + 0.45)


def _room_materials(b: _Builder, *, floor_family: str | None = None) -> dict[str, int]:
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
    b = _Builder(rng, "room", seed)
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
    b.furnish(room, kinds, _door_keepout(b, room))
    b.furnish(hall, ["sideboard", "boxes"], [*_door_keepout(b, hall), _walkway(hall)])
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
    b = _Builder(rng, "building", seed)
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
            b.furnish(r, kinds, [*_door_keepout(b, r), _walkway(r)])
        b.furnish(corridor, ["boxes", "sideboard"], [*_door_keepout(b, corridor), _walkway(corridor)])
    if stair is not None:
        _stairs(b, stair, storey)
    return b.finish(floors)


def _stairs(b: _Builder, s: Room, storey: float) -> None:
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
