"""Furniture: placing pieces in a room (along walls or free-standing, clear of keep-outs) and building them.

Every piece is a few boxes added through a :class:`~gem_occ_ros.data.scene_builder.SceneBuilder`, with its
sizes, materials and clutter drawn from the builder's generator.
"""

from __future__ import annotations

from collections.abc import Callable

from gem_occ_ros.data.scene import Room
from gem_occ_ros.data.scene_builder import Footprint, SceneBuilder
from gem_occ_ros.labels import BED, CHAIR, SOFA, TABLE, TV
from gem_occ_ros.labels import FURNITURE as FURN
from gem_occ_ros.labels import OBJECTS as OBJ

__all__ = ["Furnisher"]

_Maker = Callable[[Room, Footprint, float, int], None]
"""Builds one piece from its room, footprint, floor z and facing (its front looks along 0 +x, 1 -x, 2 +y, 3 -y)."""


class Furnisher:
    """Places and builds furniture through a scene builder.

    Args:
        builder: The scene's builder (boxes, materials and random draws all go through it).
    """

    def __init__(self, builder: SceneBuilder) -> None:
        self.builder = builder
        self.rng = builder.rng
        self._makers: dict[str, _Maker] = {
            "bed": self._make_bed,
            "sofa": self._make_sofa,
            "wardrobe": self._make_wardrobe,
            "shelf": self._make_shelf,
            "sideboard": self._make_sideboard,
            "nightstand": self._make_nightstand,
            "tv_stand": self._make_tv_stand,
            "desk": self._make_desk,
            "table": self._make_table,
            "coffee": self._make_coffee,
            "chair": self._make_chair,
            "boxes": self._make_boxes,
            "lamp": self._make_lamp,
        }

    def furnish(self, room: Room, kinds: list[str], keepout: list[Footprint]) -> None:
        """Place furniture along walls and in the room, avoiding door zones and a central walkway."""
        placed = list(keepout)
        for kind in kinds:
            for _ in range(40):
                fp = self._try_place(room, kind, placed)
                if fp is not None:
                    placed.append(fp)
                    break

    def _try_place(self, room: Room, kind: str, placed: list[Footprint]) -> Footprint | None:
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
        self._makers[kind](room, fp, zf, facing)
        return fp_check

    # Each maker gets the footprint (xa, ya, xb, yb), floor z and the facing direction of its front.
    def _legs(self, fp: Footprint, z0: float, z1: float, t: float, label: int, mat: int, room: Room, obj: int) -> None:
        xa, ya, xb, yb = fp
        for x, y in ((xa, ya), (xb - t, ya), (xa, yb - t), (xb - t, yb - t)):
            self.builder.box((x, y, z0), (x + t, y + t, z1), label, mat, room.id, obj)

    def _make_chair(self, room: Room, fp: Footprint, zf: float, facing: int) -> None:
        b = self.builder
        o = b.new_obj()
        m = b.material(CHAIR)
        legs = b.material(CHAIR, "metal") if self.rng.random() < 0.5 else m
        seat = zf + self.rng.uniform(0.42, 0.48)
        self._legs(fp, zf, seat - 0.05, 0.04, CHAIR, legs, room, o)
        b.box((fp[0], fp[1], seat - 0.05), (fp[2], fp[3], seat), CHAIR, m, room.id, o)
        s = _back_strip(fp, facing, 0.05)
        b.box((s[0], s[1], seat), (s[2], s[3], zf + self.rng.uniform(0.85, 1.0)), CHAIR, m, room.id, o)

    def _make_table(self, room: Room, fp: Footprint, zf: float, facing: int, h: float | None = None) -> None:
        b = self.builder
        o = b.new_obj()
        m = b.material(TABLE)
        top = zf + (h or self.rng.uniform(0.72, 0.78))
        self._legs(fp, zf, top - 0.04, 0.06, TABLE, m, room, o)
        b.box((fp[0], fp[1], top - 0.04), (fp[2], fp[3], top), TABLE, m, room.id, o)
        self._clutter(room, fp, top, n=int(self.rng.integers(1, 4)))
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
                if _inside(room, cfp):
                    self._make_chair(room, cfp, zf, int(side))

    def _make_desk(self, room: Room, fp: Footprint, zf: float, facing: int) -> None:
        b = self.builder
        o = b.new_obj()
        m = b.material(TABLE)
        h = zf + 0.75
        self._legs(fp, zf, h - 0.04, 0.05, TABLE, m, room, o)
        b.box((fp[0], fp[1], h - 0.04), (fp[2], fp[3], h), TABLE, m, room.id, o)
        # A monitor on the desk (tv class), set back towards the wall.
        s = _back_strip(fp, facing, 0.2)
        cx, cy = (s[0] + s[2]) / 2, (s[1] + s[3]) / 2
        mw = 0.55
        tv = b.material(TV)
        if facing < 2:
            b.box((cx - 0.02, cy - mw / 2, h + 0.1), (cx + 0.02, cy + mw / 2, h + 0.45), TV, tv, room.id, b.new_obj())
        else:
            b.box((cx - mw / 2, cy - 0.02, h + 0.1), (cx + mw / 2, cy + 0.02, h + 0.45), TV, tv, room.id, b.new_obj())
        b.box((cx - 0.03, cy - 0.03, h), (cx + 0.03, cy + 0.03, h + 0.1), TV, tv, room.id)
        self._clutter(room, _front_half(fp, facing), h, n=2)
        chair_fp = _in_front(fp, facing, 0.46)
        if _inside(room, chair_fp):
            self._make_chair(room, chair_fp, zf, {0: 1, 1: 0, 2: 3, 3: 2}[facing])

    def _make_coffee(self, room: Room, fp: Footprint, zf: float, facing: int) -> None:
        self._make_table(room, fp, zf, facing, h=self.rng.uniform(0.4, 0.48))

    def _make_bed(self, room: Room, fp: Footprint, zf: float, facing: int) -> None:
        b = self.builder
        o = b.new_obj()
        frame = b.material(BED, "quilt")
        quilt = b.material(BED, "quilt")
        b.box((fp[0], fp[1], zf), (fp[2], fp[3], zf + 0.3), BED, frame, room.id, o)
        b.box((fp[0] + 0.02, fp[1] + 0.02, zf + 0.3), (fp[2] - 0.02, fp[3] - 0.02, zf + 0.55), BED, quilt, room.id, o)
        hb = _back_strip(fp, facing, 0.08)
        wood = b.material(FURN)
        b.box((hb[0], hb[1], zf), (hb[2], hb[3], zf + self.rng.uniform(0.9, 1.2)), BED, wood, room.id, o)
        # Pillows (objects, as in the NYU40 -> 11-class mapping).
        pl = _back_strip(fp, facing, 0.5)
        pillow = b.material(OBJ, "ceramic")
        if facing < 2:
            xa, xb = (pl[0] + 0.1, pl[2] - 0.05) if facing == 0 else (pl[0] + 0.05, pl[2] - 0.1)
            ym = (pl[1] + pl[3]) / 2
            for ya, yb in ((pl[1] + 0.1, ym - 0.05), (ym + 0.05, pl[3] - 0.1)):
                b.box((xa, ya, zf + 0.55), (xb, yb, zf + 0.67), OBJ, pillow, room.id)
        else:
            ya, yb = (pl[1] + 0.1, pl[3] - 0.05) if facing == 2 else (pl[1] + 0.05, pl[3] - 0.1)
            xm = (pl[0] + pl[2]) / 2
            for xa, xb in ((pl[0] + 0.1, xm - 0.05), (xm + 0.05, pl[2] - 0.1)):
                b.box((xa, ya, zf + 0.55), (xb, yb, zf + 0.67), OBJ, pillow, room.id)

    def _make_sofa(self, room: Room, fp: Footprint, zf: float, facing: int) -> None:
        b = self.builder
        o = b.new_obj()
        m = b.material(SOFA)
        b.box((fp[0], fp[1], zf + 0.08), (fp[2], fp[3], zf + 0.44), SOFA, m, room.id, o)
        legs = b.material(SOFA, "leather")
        self._legs(fp, zf, zf + 0.08, 0.05, SOFA, legs, room, o)
        back = _back_strip(fp, facing, 0.2)
        b.box((back[0], back[1], zf + 0.44), (back[2], back[3], zf + 0.86), SOFA, m, room.id, o)
        for s in _side_strips(fp, facing, 0.18):
            b.box((s[0], s[1], zf + 0.44), (s[2], s[3], zf + 0.64), SOFA, m, room.id, o)

    def _make_wardrobe(self, room: Room, fp: Footprint, zf: float, facing: int) -> None:
        b = self.builder
        m = b.material(FURN)
        b.box((fp[0], fp[1], zf), (fp[2], fp[3], zf + self.rng.uniform(1.8, 2.2)), FURN, m, room.id, b.new_obj())

    def _make_sideboard(self, room: Room, fp: Footprint, zf: float, facing: int) -> None:
        b = self.builder
        m = b.material(FURN)
        h = zf + self.rng.uniform(0.7, 0.9)
        b.box((fp[0], fp[1], zf), (fp[2], fp[3], h), FURN, m, room.id, b.new_obj())
        self._clutter(room, fp, h, n=int(self.rng.integers(1, 4)))

    def _make_nightstand(self, room: Room, fp: Footprint, zf: float, facing: int) -> None:
        b = self.builder
        m = b.material(FURN)
        b.box((fp[0], fp[1], zf), (fp[2], fp[3], zf + 0.5), FURN, m, room.id, b.new_obj())
        self._clutter(room, fp, zf + 0.5, n=1)

    def _make_tv_stand(self, room: Room, fp: Footprint, zf: float, facing: int) -> None:
        b = self.builder
        m = b.material(FURN)
        h = zf + 0.5
        b.box((fp[0], fp[1], zf), (fp[2], fp[3], h), FURN, m, room.id, b.new_obj())
        tv = b.material(TV)
        s = _back_strip(fp, facing, 0.12)
        tw = (fp[3] - fp[1]) if facing < 2 else (fp[2] - fp[0])
        tw = min(tw - 0.1, self.rng.uniform(0.9, 1.4))
        th = tw * 0.58
        if facing < 2:
            cy = (fp[1] + fp[3]) / 2
            lo, hi = (s[0] + 0.03, cy - tw / 2, h + 0.05), (s[2] - 0.03, cy + tw / 2, h + 0.05 + th)
        else:
            cx = (fp[0] + fp[2]) / 2
            lo, hi = (cx - tw / 2, s[1] + 0.03, h + 0.05), (cx + tw / 2, s[3] - 0.03, h + 0.05 + th)
        b.box(lo, hi, TV, tv, room.id, b.new_obj())
        b.box(
            ((fp[0] + fp[2]) / 2 - 0.1, (fp[1] + fp[3]) / 2 - 0.04, h),
            ((fp[0] + fp[2]) / 2 + 0.1, (fp[1] + fp[3]) / 2 + 0.04, h + 0.05),
            TV,
            tv,
            room.id,
        )

    def _make_shelf(self, room: Room, fp: Footprint, zf: float, facing: int) -> None:
        b = self.builder
        o = b.new_obj()
        m = b.material(FURN)
        h = self.rng.uniform(1.6, 2.0)
        t = 0.025
        for s in _side_strips(fp, facing, t):
            b.box((s[0], s[1], zf), (s[2], s[3], zf + h), FURN, m, room.id, o)
        back = _back_strip(fp, facing, 0.02)
        b.box((back[0], back[1], zf), (back[2], back[3], zf + h), FURN, m, room.id, o)
        n = int(self.rng.integers(3, 6))
        books = b.material(OBJ, "books")
        for k in range(n + 1):
            z = zf + k * (h - t) / n
            b.box((fp[0], fp[1], z), (fp[2], fp[3], z + t), FURN, m, room.id, o)
            if k < n and self.rng.random() < 0.8:
                inner = self._shrink(fp, facing, t)
                top = z + t + self.rng.uniform(0.15, 0.28)
                b.box((inner[0], inner[1], z + t), (inner[2], inner[3], top), OBJ, books, room.id, b.new_obj())

    def _shrink(self, fp: Footprint, facing: int, t: float) -> Footprint:
        """The space for books between a shelf's ends, of a random length."""
        xa, ya, xb, yb = fp
        if facing < 2:
            return (xa + 0.03, ya + t + 0.05, xb - 0.05, yb - t - 0.05 - self.rng.uniform(0, (yb - ya) * 0.4))
        return (xa + t + 0.05, ya + 0.03, xb - t - 0.05 - self.rng.uniform(0, (xb - xa) * 0.4), yb - 0.05)

    def _make_boxes(self, room: Room, fp: Footprint, zf: float, facing: int) -> None:
        b = self.builder
        z = zf
        for _ in range(int(self.rng.integers(1, 3))):
            m = b.material(OBJ)
            s = self.rng.uniform(0.6, 1.0)
            cx, cy = (fp[0] + fp[2]) / 2, (fp[1] + fp[3]) / 2
            hx, hy = (fp[2] - fp[0]) * s / 2, (fp[3] - fp[1]) * s / 2
            h = self.rng.uniform(0.2, 0.4)
            b.box((cx - hx, cy - hy, z), (cx + hx, cy + hy, z + h), OBJ, m, room.id, b.new_obj())
            z += h

    def _make_lamp(self, room: Room, fp: Footprint, zf: float, facing: int) -> None:
        b = self.builder
        o = b.new_obj()
        pole = b.material(OBJ, "metal")
        shade = b.material(OBJ, "ceramic")
        cx, cy = (fp[0] + fp[2]) / 2, (fp[1] + fp[3]) / 2
        h = self.rng.uniform(1.3, 1.7)
        b.box((cx - 0.12, cy - 0.12, zf), (cx + 0.12, cy + 0.12, zf + 0.03), OBJ, pole, room.id, o)
        b.box((cx - 0.015, cy - 0.015, zf + 0.03), (cx + 0.015, cy + 0.015, zf + h), OBJ, pole, room.id, o)
        b.box((cx - 0.15, cy - 0.15, zf + h), (cx + 0.15, cy + 0.15, zf + h + 0.25), OBJ, shade, room.id, o)

    def _clutter(self, room: Room, fp: Footprint, z: float, *, n: int) -> None:
        """``n`` small objects standing on the surface ``fp`` at height ``z``."""
        b = self.builder
        xa, ya, xb, yb = fp
        for _ in range(n):
            sx, sy = self.rng.uniform(0.06, 0.3, 2)
            sx, sy = min(sx, (xb - xa) * 0.5), min(sy, (yb - ya) * 0.5)
            cx = self.rng.uniform(xa + sx / 2 + 0.02, max(xa + sx / 2 + 0.02, xb - sx / 2 - 0.02))
            cy = self.rng.uniform(ya + sy / 2 + 0.02, max(ya + sy / 2 + 0.02, yb - sy / 2 - 0.02))
            h = self.rng.uniform(0.04, 0.3)
            m = b.material(OBJ)
            b.box((cx - sx / 2, cy - sy / 2, z), (cx + sx / 2, cy + sy / 2, z + h), OBJ, m, room.id, b.new_obj())


def _back_strip(fp: Footprint, facing: int, depth: float) -> Footprint:
    """Sub-footprint of the back part (opposite the front) of ``depth``."""
    xa, ya, xb, yb = fp
    return {
        0: (xa, ya, xa + depth, yb),
        1: (xb - depth, ya, xb, yb),
        2: (xa, ya, xb, ya + depth),
        3: (xa, yb - depth, xb, yb),
    }[facing]


def _side_strips(fp: Footprint, facing: int, width: float) -> list[Footprint]:
    """The two strips of ``width`` along the sides (left and right of the front)."""
    xa, ya, xb, yb = fp
    if facing < 2:
        return [(xa, ya, xb, ya + width), (xa, yb - width, xb, yb)]
    return [(xa, ya, xa + width, yb), (xb - width, ya, xb, yb)]


def _front_half(fp: Footprint, facing: int) -> Footprint:
    xa, ya, xb, yb = fp
    mx, my = (xa + xb) / 2, (ya + yb) / 2
    return {0: (mx, ya, xb, yb), 1: (xa, ya, mx, yb), 2: (xa, my, xb, yb), 3: (xa, ya, xb, my)}[facing]


def _in_front(fp: Footprint, facing: int, s: float) -> Footprint:
    """A square of side ``s`` in front of the footprint, overlapping it by 0.1 m (a chair pushed in)."""
    xa, ya, xb, yb = fp
    mx, my = (xa + xb) / 2, (ya + yb) / 2
    return {
        0: (xb - 0.1, my - s / 2, xb - 0.1 + s, my + s / 2),
        1: (xa + 0.1 - s, my - s / 2, xa + 0.1, my + s / 2),
        2: (mx - s / 2, yb - 0.1, mx + s / 2, yb - 0.1 + s),
        3: (mx - s / 2, ya + 0.1 - s, mx + s / 2, ya + 0.1),
    }[facing]


def _inside(room: Room, fp: Footprint) -> bool:
    return fp[0] > room.lo[0] and fp[1] > room.lo[1] and fp[2] < room.hi[0] and fp[3] < room.hi[1]


def _overlap(a: Footprint, b: Footprint, margin: float) -> bool:
    return a[0] < b[2] + margin and b[0] < a[2] + margin and a[1] < b[3] + margin and b[1] < a[3] + margin
