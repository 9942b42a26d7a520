"""Ray-cast renderer of procedural scenes (Embree via embreex): RGB, metric depth and semantic labels.

One primary ray per pixel and one shadow ray towards the room's main light, ~15 ms per 76.8k rays.
Depth is the z of the hit in the camera frame (rays are cast with camera-z component 1, so Embree's
hit distance already is the depth). Shading is Lambert + Blinn-Phong with per-room point lights,
an ambient term and emissive windows, in linear light with a display gamma.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np
from embreex import mesh_construction, rtcore_scene

from gem_occ_ros.data.scene import Scene
from gem_occ_ros.data.textures import build_atlas
from gem_occ_ros.labels import IGNORE

_GAMMA_LUT = (np.linspace(0.0, 1.0, 4097) ** (1 / 2.2)).astype(np.float64)

__all__ = ["RenderResult", "Renderer", "cube_face_rotations", "scannet_intrinsics"]


def scannet_intrinsics(width: int = 640, height: int = 480) -> np.ndarray:
    """ScanNet-like pinhole K (fx = fy = 577.87 at 640x480), scaled to ``width`` x ``height``."""
    s = width / 640.0
    return np.array([[577.87 * s, 0.0, (width - 1) / 2.0], [0.0, 577.87 * s, (height - 1) / 2.0], [0.0, 0.0, 1.0]])


def cube_face_rotations(yaw: float = 0.0) -> dict[str, np.ndarray]:
    """World-from-camera rotations (OpenCV optical axes) of the 6 cube faces of a level panorama.

    Faces ``front, right, back, left`` look horizontally at yaw, yaw - 90, yaw + 180, yaw + 90 degrees
    (world z up); ``up`` and ``down`` look along +z and -z. Each is ``[right, down, forward]`` as columns.
    """
    up = np.array([0.0, 0.0, 1.0])

    def look(f: np.ndarray, down: np.ndarray) -> np.ndarray:
        right = np.cross(down, f)
        return np.stack([right, down, f], axis=1)

    h = np.array([np.cos(yaw), np.sin(yaw), 0.0])
    left = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    return {
        "front": look(h, -up),
        "right": look(-left, -up),
        "back": look(-h, -up),
        "left": look(left, -up),
        "up": look(up, h),
        "down": look(-up, -h),
    }


@dataclass
class RenderResult:
    """One rendered view.

    Attributes:
        rgb: (H, W, 3) uint8.
        depth: (H, W) float32 metres along the optical axis (0 where nothing was hit).
        semantic: (H, W) uint8 labels (255 where nothing was hit).
        box: (H, W) int32 index of the hit box (-1 none).
    """

    rgb: np.ndarray
    depth: np.ndarray
    semantic: np.ndarray
    box: np.ndarray


class Renderer:
    """Renders a :class:`Scene` from pinhole cameras.

    Args:
        scene: The scene.
        shadows: Cast one shadow ray per pixel towards the room's main light.
    """

    def __init__(self, scene: Scene, *, shadows: bool = True) -> None:
        self.scene = scene
        self.shadows = shadows
        tris, self._tri_box, self._tri_face = scene.triangles()
        self._embree = rtcore_scene.EmbreeScene()
        mesh_construction.TriangleMesh(self._embree, tris)
        atlas = build_atlas(scene.materials)
        self._albedo = atlas["albedo"]
        self._scale = atlas["scale"]
        self._spec = atlas["spec"]
        self._emissive = atlas["emissive"]
        self._box_mat = np.array([b.material for b in scene.boxes], dtype=np.int64)
        self._box_label = np.array([b.label for b in scene.boxes], dtype=np.uint8)
        # Lookup tables with one extra entry at the end, so index -1 (a miss) maps to "nothing".
        self._box_label_ext = np.append(self._box_label, np.uint8(IGNORE))
        self._tri_box_ext = np.append(self._tri_box, -1)
        self._tri_face_ext = np.append(self._tri_face, np.int8(0))
        self._ray_key: tuple | None = None
        self._ray_cache = np.zeros((0, 3), dtype=np.float32)
        self._box_off = np.array([b.uv_offset for b in scene.boxes], dtype=np.float32)
        self._box_swap = np.array([b.uv_swap for b in scene.boxes], dtype=bool)
        self._room_lo = np.array([r.lo for r in scene.rooms], dtype=np.float64)
        self._room_hi = np.array([r.hi for r in scene.rooms], dtype=np.float64)
        # Up to 2 lights per room, indexed by room id (row 0 = no room: a dim fallback).
        nroom = len(scene.rooms) + 1
        self._lpos = np.zeros((nroom, 2, 3))
        self._lcol = np.zeros((nroom, 2, 3))
        count = np.zeros(nroom, dtype=int)
        for li in scene.lights:
            k = count[li.room]
            if k < 2:
                self._lpos[li.room, k] = li.position
                self._lcol[li.room, k] = np.asarray(li.color) * li.intensity
                count[li.room] += 1
        app = scene.appearance
        self._exposure = float(app.get("exposure", 1.0))
        self._ambient = float(app.get("ambient", 0.2))
        self._tint = np.asarray(app.get("tint", [1.0, 1.0, 1.0]), dtype=np.float32)
        self._noise = float(app.get("noise", 0.01))

    # ------------------------------------------------------------------ rays
    def cast(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Intersect rays.

        Returns:
            (t (N,) in units of |direction|, inf on miss; box (N,), -1 on miss; face code (N,)).
        """
        o = np.ascontiguousarray(origins, dtype=np.float32)
        d = np.ascontiguousarray(directions, dtype=np.float32)
        res = self._embree.run(o, d, output=1)
        prim = res["primID"]
        hit = prim >= 0
        t = np.where(hit, res["tfar"], np.inf).astype(np.float64)
        box = np.where(hit, self._tri_box[np.maximum(prim, 0)], -1)
        face = np.where(hit, self._tri_face[np.maximum(prim, 0)], -1)
        return t, box, face

    def occluded(self, origins: np.ndarray, directions: np.ndarray, max_t: float | np.ndarray = 1.0) -> np.ndarray:
        """Whether anything lies on each segment ``origin + s * direction``, s in (0, max_t)."""
        o = np.ascontiguousarray(origins, dtype=np.float32)
        d = np.ascontiguousarray(directions, dtype=np.float32)
        dist = np.broadcast_to(np.asarray(max_t, dtype=np.float32), (len(o),)).copy()
        return self._embree.run(o, d, dists=dist, query="OCCLUDED") != -1

    @staticmethod
    def pixel_rays(K: np.ndarray, width: int, height: int) -> np.ndarray:
        """(H*W, 3) camera-frame ray directions with z = 1 through pixel centres (integer pixel coords)."""
        u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
        x = (u - K[0, 2]) / K[0, 0]
        y = (v - K[1, 2]) / K[1, 1]
        return np.stack([x.ravel(), y.ravel(), np.ones(width * height)], axis=1)

    # ------------------------------------------------------------------ images
    def render(
        self,
        K: np.ndarray,
        T_world_cam: np.ndarray,
        width: int,
        height: int,
        *,
        rng: np.random.Generator | None = None,
        shade: bool = True,
    ) -> RenderResult:
        """Render RGB, depth and labels of a pinhole camera.

        Args:
            K: 3x3 intrinsics.
            T_world_cam: 4x4 camera-to-world pose (OpenCV optical frame).
            width: Image width.
            height: Image height.
            rng: Generator for sensor noise on the RGB (None: no noise).
            shade: Compute RGB (False leaves it black; depth and labels only).
        """
        T = np.asarray(T_world_cam, dtype=np.float64)
        R, c = T[:3, :3], T[:3, 3]
        key = (width, height, *np.asarray(K, dtype=np.float64).ravel().tolist())
        if self._ray_key != key:
            self._ray_cache = self.pixel_rays(np.asarray(K, dtype=np.float64), width, height).astype(np.float32)
            self._ray_key = key
        dw = self._ray_cache @ R.T.astype(np.float32)
        o = np.empty_like(dw)
        o[:] = c.astype(np.float32)
        res = self._embree.run(o, dw, output=1)
        prim = res["primID"]
        t = res["tfar"]
        box = np.where(prim >= 0, self._tri_box_ext[prim], -1)
        depth = np.where(box >= 0, t, 0.0).astype(np.float32)
        sem = self._box_label_ext[box]
        if shade:
            face = self._tri_face_ext[prim]
            rgb = self._shade(c, dw, t, box, face, rng)
        else:
            rgb = np.zeros((len(t), 3), dtype=np.uint8)
        return RenderResult(
            rgb.reshape(height, width, 3),
            depth.reshape(height, width),
            sem.reshape(height, width),
            box.reshape(height, width).astype(np.int32),
        )

    def _shade(self, cam, d, t, box, face, rng) -> np.ndarray:
        p, n, room, shadow_dir, test = _prepare(cam, d, t, box, face, self._room_lo, self._room_hi, self._lpos)
        vis = np.ones(len(p), dtype=np.float32)
        if self.shadows:
            idx = np.flatnonzero(test)
            occ = self.occluded(p[idx] + n[idx] * 1e-3, shadow_dir[idx], 0.999)
            vis[idx[occ]] = 0.2
        seed = int(rng.integers(0, 2**62)) if rng is not None else 0
        sigma = self._noise if rng is not None else 0.0
        mats = (self._box_mat, self._box_off, self._box_swap, self._albedo, self._scale, self._spec, self._emissive)
        light = (self._lpos, self._lcol, self._ambient, self._exposure, self._tint)
        return _shade_kernel(p, d, n, room, box, vis, *mats, *light, _GAMMA_LUT, sigma, seed)


@numba.njit(cache=True, parallel=True)
def _prepare(cam, d, t, box, face, room_lo, room_hi, lpos):  # pragma: no cover - compiled
    n_pix = d.shape[0]
    p = np.zeros((n_pix, 3), dtype=np.float32)
    n = np.zeros((n_pix, 3), dtype=np.float32)
    room = np.zeros(n_pix, dtype=np.int64)
    sdir = np.zeros((n_pix, 3), dtype=np.float32)
    test = np.zeros(n_pix, dtype=np.bool_)
    for i in numba.prange(n_pix):
        if box[i] < 0:
            continue
        for a in range(3):
            p[i, a] = cam[a] + d[i, a] * t[i]
        ax = face[i] // 2
        n[i, ax] = 1.0 if face[i] % 2 == 1 else -1.0
        # The room is looked up slightly off the surface, on the side the camera sees.
        r = 0
        for k in range(room_lo.shape[0]):
            inside = True
            for a in range(3):
                q = p[i, a] + n[i, a] * 0.02
                if q < room_lo[k, a] - 1e-3 or q > room_hi[k, a] + 1e-3:
                    inside = False
                    break
            if inside:
                r = k + 1
                break
        room[i] = r
        dot = 0.0
        for a in range(3):
            sdir[i, a] = lpos[r, 0, a] - p[i, a]
            dot += sdir[i, a] * n[i, a]
        test[i] = dot > 0
    return p, n, room, sdir, test


@numba.njit(cache=True, inline="always")
def _hash01(x: np.uint64) -> float:  # pragma: no cover - compiled
    # splitmix64: a cheap, well-mixed hash, so pixel noise is deterministic and thread-order free.
    x = (x + np.uint64(0x9E3779B97F4A7C15)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    x = ((x ^ (x >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    x = ((x ^ (x >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)) & np.uint64(0xFFFFFFFFFFFFFFFF)
    x = x ^ (x >> np.uint64(31))
    return (x >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@numba.njit(cache=True, parallel=True)
def _shade_kernel(
    p,
    d,
    n,
    room,
    box,
    vis,
    box_mat,
    box_off,
    box_swap,
    albedo,
    scale,
    spec,
    emissive,
    lpos,
    lcol,
    ambient,
    exposure,
    tint,
    gamma_lut,
    noise_sigma,
    seed,
):  # pragma: no cover - compiled
    n_pix = p.shape[0]
    res = albedo.shape[1]
    nlut = gamma_lut.shape[0] - 1
    out = np.empty((n_pix, 3), dtype=np.uint8)
    nl = lpos.shape[1]
    for i in numba.prange(n_pix):
        b = box[i]
        if b < 0:
            out[i, 0] = 0
            out[i, 1] = 0
            out[i, 2] = 0
            continue
        m = box_mat[b]
        ax = 0
        for a in range(3):
            if n[i, a] != 0.0:
                ax = a
        ua = 1 if ax == 0 else 0
        va = 1 if ax == 2 else 2
        u = p[i, ua]
        v = p[i, va]
        if box_swap[b]:
            u, v = v, u
        u += box_off[b, 0]
        v += box_off[b, 1]
        su = u / scale[m] * res - 0.5
        sv = v / scale[m] * res - 0.5
        x0 = int(np.floor(su))
        y0 = int(np.floor(sv))
        fx = su - x0
        fy = sv - y0
        x0 %= res
        y0 %= res
        x1 = (x0 + 1) % res
        y1 = (y0 + 1) % res
        r = room[i]
        diff = np.zeros(3)
        spc = np.zeros(3)
        if emissive[m] <= 0:
            dn = np.sqrt(d[i, 0] ** 2 + d[i, 1] ** 2 + d[i, 2] ** 2)
            for k in range(nl):
                lx = lpos[r, k, 0] - p[i, 0]
                ly = lpos[r, k, 1] - p[i, 1]
                lz = lpos[r, k, 2] - p[i, 2]
                d2 = lx * lx + ly * ly + lz * lz
                il = 1.0 / np.sqrt(max(d2, 1e-9))
                lx *= il
                ly *= il
                lz *= il
                ndl = max(0.0, n[i, 0] * lx + n[i, 1] * ly + n[i, 2] * lz)
                # Ceiling fixtures shine mostly downwards; ceilings still get some of their light.
                att = (0.2 + 0.8 * min(max(lz, 0.0), 1.0)) / (0.5 + d2)
                if k == 0:
                    att *= vis[i]
                hx = lx - d[i, 0] / dn
                hy = ly - d[i, 1] / dn
                hz = lz - d[i, 2] / dn
                hn = np.sqrt(hx * hx + hy * hy + hz * hz) + 1e-9
                ndh = max(0.0, (n[i, 0] * hx + n[i, 1] * hy + n[i, 2] * hz) / hn)
                h2 = ndh * ndh
                h4 = h2 * h2
                h8 = h4 * h4
                h32 = h8 * h8 * h8 * h8
                s_term = spec[m] * h32 * h8 * att
                for c in range(3):
                    diff[c] += lcol[r, k, c] * ndl * att
                    spc[c] += lcol[r, k, c] * s_term
        amb = ambient * (0.8 + 0.2 * n[i, 2])
        # Triangular noise from two uniforms (variance 1/6), scaled to the sensor sigma.
        base = np.uint64(seed) * np.uint64(0x100000001B3) + np.uint64(i) * np.uint64(3)
        for c in range(3):
            alb = (albedo[m, y0, x0, c] * (1 - fx) + albedo[m, y0, x1, c] * fx) * (1 - fy) + (
                albedo[m, y1, x0, c] * (1 - fx) + albedo[m, y1, x1, c] * fx
            ) * fy
            if emissive[m] > 0:
                lin = alb * emissive[m]
            else:
                lin = alb * (amb + diff[c]) + spc[c]
            lin *= exposure * tint[c]
            q = int(min(max(lin, 0.0), 1.0) * nlut)
            srgb = gamma_lut[q]
            if noise_sigma > 0:
                z = _hash01(base + np.uint64(c)) + _hash01(base + np.uint64(c) + np.uint64(0x5555555555)) - 1.0
                srgb += z * noise_sigma * 2.449
            out[i, c] = np.uint8(min(max(srgb, 0.0), 1.0) * 255.0 + 0.5)
    return out
