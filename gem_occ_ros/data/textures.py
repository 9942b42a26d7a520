"""Class-dependent procedural materials: each class has its own texture families and palettes.

A material is a small JSON-friendly dict (family, base colour, pattern parameters, texture seed) drawn
per seed by :func:`make_material`; :func:`build_atlas` turns the scene's materials into tileable albedo
textures (linear RGB in [0, 1]) that the renderer samples with world-space face coordinates.
The point is that the semantics is learnable from appearance: wood grain for tables, weave for sofas,
tiles / planks / carpet for floors, near-uniform paint for walls, bright sky for windows, a dark glossy
screen for TVs, and so on, with colour and pattern variation across seeds.
"""

from __future__ import annotations

import colorsys

import numpy as np

__all__ = ["FAMILIES", "TEXTURE_RES", "build_atlas", "make_material"]

TEXTURE_RES = 128
"""Texels along each side of a texture tile."""

# Texture families a class may draw from (class id -> families).
FAMILIES: dict[int, tuple[str, ...]] = {
    1: ("plaster", "ceiling_tiles"),
    2: ("floor_tiles", "planks", "carpet"),
    3: ("paint", "paint", "wallpaper"),
    4: ("sky",),
    5: ("plastic", "wood", "fabric"),
    6: ("quilt",),
    7: ("fabric", "leather"),
    8: ("wood", "laminate_white"),
    9: ("screen",),
    10: ("cabinet", "cabinet_white"),
    11: ("plastic", "books", "ceramic"),
}


def _hsv(h: float, s: float, v: float) -> list[float]:
    return [float(c) for c in colorsys.hsv_to_rgb(h % 1.0, float(np.clip(s, 0, 1)), float(np.clip(v, 0, 1)))]


def make_material(rng: np.random.Generator, label: int, *, family: str | None = None) -> dict:
    """Draw a material for class ``label`` (family chosen at random among the class's families)."""
    fam = family or str(rng.choice(FAMILIES[label]))
    u = rng.uniform
    spec, emissive, scale = 0.04, 0.0, 1.0
    second = None
    if fam == "plaster":
        base = _hsv(u(0, 1), u(0.0, 0.05), u(0.86, 0.96))
    elif fam == "ceiling_tiles":
        base = _hsv(u(0, 1), u(0.0, 0.06), u(0.82, 0.94))
        scale = 1.2
    elif fam == "floor_tiles":
        base = _hsv(rng.choice([0.08, 0.1, 0.0, 0.6]) + u(-0.03, 0.03), u(0.05, 0.45), u(0.45, 0.85))
        second = _hsv(0.1, 0.05, u(0.3, 0.7))  # grout
        scale = float(rng.choice([0.6, 0.8, 1.2]))
        spec = 0.25
    elif fam == "planks":
        base = _hsv(u(0.05, 0.1), u(0.4, 0.75), u(0.3, 0.75))
        second = _hsv(u(0.05, 0.1), u(0.5, 0.8), u(0.2, 0.5))
        scale = 1.6
        spec = 0.12
    elif fam == "carpet":
        base = _hsv(u(0, 1), u(0.1, 0.4), u(0.25, 0.6))
        scale = 0.5
        spec = 0.0
    elif fam == "paint":
        base = _hsv(u(0, 1), u(0.03, 0.25), u(0.7, 0.93))
        scale = 2.0
    elif fam == "wallpaper":
        base = _hsv(u(0, 1), u(0.05, 0.25), u(0.7, 0.9))
        second = _hsv(u(0, 1), u(0.1, 0.3), u(0.6, 0.85))
        scale = 0.8
    elif fam == "sky":
        base = _hsv(u(0.55, 0.62), u(0.2, 0.5), 1.0)
        second = _hsv(0.0, 0.0, u(0.1, 0.95))  # window frame / mullions
        emissive = float(u(1.1, 1.6))
        scale = float(u(0.6, 1.0))
    elif fam == "plastic":
        base = _hsv(u(0, 1), u(0.5, 0.95), u(0.4, 0.95))
        spec = 0.3
        scale = 0.5
    elif fam == "wood":
        base = _hsv(u(0.05, 0.11), u(0.45, 0.8), u(0.3, 0.75))
        second = _hsv(u(0.05, 0.1), u(0.5, 0.85), u(0.15, 0.45))
        spec = 0.15
        scale = 0.8
    elif fam == "laminate_white":
        base = _hsv(u(0, 1), u(0.0, 0.06), u(0.8, 0.95))
        second = _hsv(0.08, 0.3, 0.6)
        spec = 0.3
        scale = 0.8
    elif fam == "fabric":
        base = _hsv(u(0, 1), u(0.25, 0.65), u(0.25, 0.7))
        spec = 0.0
        scale = 0.25
    elif fam == "leather":
        base = _hsv(u(0.02, 0.1), u(0.5, 0.8), u(0.12, 0.45))
        spec = 0.35
        scale = 0.4
    elif fam == "quilt":
        base = _hsv(u(0, 1), u(0.0, 0.3), u(0.75, 0.97))
        second = _hsv(u(0, 1), u(0.1, 0.4), u(0.6, 0.9))
        scale = 0.6
        spec = 0.0
    elif fam == "screen":
        base = _hsv(u(0.55, 0.7), u(0.2, 0.5), u(0.02, 0.07))
        spec = 0.9
        scale = 1.0
    elif fam in ("cabinet", "cabinet_white"):
        if fam == "cabinet":
            base = _hsv(u(0.05, 0.12), u(0.3, 0.7), u(0.35, 0.8))
        else:
            base = _hsv(u(0, 1), u(0.0, 0.08), u(0.75, 0.92))
        second = _hsv(0.0, 0.0, u(0.15, 0.4))  # seams and handles
        scale = float(u(0.45, 0.7))
        spec = 0.2
    elif fam == "books":
        base = _hsv(u(0, 1), u(0.4, 0.8), u(0.3, 0.8))
        scale = 0.3
    elif fam == "ceramic":
        base = _hsv(u(0, 1), u(0.0, 0.2), u(0.8, 0.97))
        spec = 0.6
        scale = 0.3
    elif fam == "metal":
        base = _hsv(0.0, 0.0, u(0.35, 0.7))
        spec = 0.6
        scale = 0.5
    else:
        raise ValueError(f"unknown material family {fam!r}")
    return {
        "family": fam,
        "label": int(label),
        "base": base,
        "second": second if second is not None else base,
        "scale": float(scale),
        "spec": float(spec),
        "emissive": float(emissive),
        "tex_seed": int(rng.integers(0, 2**31 - 1)),
    }


# ---------------------------------------------------------------------------- pattern helpers
def _value_noise(rng: np.random.Generator, res: int, cells: int) -> np.ndarray:
    """Tileable bilinear value noise in [0, 1] of shape (res, res)."""
    g = rng.random((cells, cells))
    t = np.arange(res) * cells / res
    i0 = np.floor(t).astype(int)
    f = t - i0
    f = f * f * (3 - 2 * f)
    i1 = (i0 + 1) % cells
    a = g[i0][:, i0] * (1 - f)[None, :] + g[i0][:, i1] * f[None, :]
    b = g[i1][:, i0] * (1 - f)[None, :] + g[i1][:, i1] * f[None, :]
    return a * (1 - f)[:, None] + b * f[:, None]


def _fbm(rng: np.random.Generator, res: int, base_cells: int, octaves: int = 4) -> np.ndarray:
    out = np.zeros((res, res))
    amp, tot = 1.0, 0.0
    cells = base_cells
    for _ in range(octaves):
        out += amp * _value_noise(rng, res, min(cells, res))
        tot += amp
        amp *= 0.5
        cells *= 2
    return out / tot


def _mix(a, b, t):
    t = np.asarray(t)[..., None]
    return np.asarray(a)[None, None] * (1 - t) + np.asarray(b)[None, None] * t


def _texture(mat: dict, res: int) -> np.ndarray:
    rng = np.random.default_rng(mat["tex_seed"])
    fam = mat["family"]
    base = np.asarray(mat["base"])
    second = np.asarray(mat["second"])
    y, x = np.mgrid[0:res, 0:res] / res  # texture coordinates in [0, 1)
    n = _fbm(rng, res, 4)
    fine = _value_noise(rng, res, res // 2)
    if fam in ("plaster", "paint"):
        tex = base[None, None] * (0.95 + 0.08 * n + 0.03 * fine)[..., None]
    elif fam == "ceiling_tiles":
        grid = (np.minimum(x % 0.5, y % 0.5) < 0.012).astype(float)
        tex = base[None, None] * (0.93 + 0.1 * fine)[..., None] * (1 - 0.35 * grid)[..., None]
    elif fam == "wallpaper":
        stripes = (np.sin(2 * np.pi * x * 8) > 0.3).astype(float)
        tex = _mix(base, second, 0.6 * stripes) * (0.96 + 0.06 * n)[..., None]
    elif fam == "floor_tiles":
        k = 2
        tx, ty = np.floor(x * k), np.floor(y * k)
        jitter = rng.uniform(0.85, 1.1, (k, k))[ty.astype(int), tx.astype(int)]
        grout = (np.minimum((x * k) % 1, (y * k) % 1) < 0.025).astype(float)
        tex = base[None, None] * (jitter * (0.92 + 0.12 * n))[..., None]
        tex = tex * (1 - grout)[..., None] + second[None, None] * grout[..., None]
    elif fam in ("planks", "wood"):
        nplank = 8 if fam == "planks" else 1
        row = np.floor(y * nplank)
        shift = rng.random(nplank)[row.astype(int) % nplank]
        along = (x + shift) % 1.0
        warp = _fbm(rng, res, 3)
        rings = 0.5 + 0.5 * np.sin(2 * np.pi * (y * nplank * 6 + 3 * warp + 0.3 * along))
        grain = rings**3 * 0.6 + 0.25 * fine
        tone = rng.uniform(0.85, 1.12, nplank)[row.astype(int) % nplank]
        tex = _mix(base, second, np.clip(grain, 0, 1)) * tone[..., None]
        if fam == "planks":
            seam = ((y * nplank) % 1 < 0.04) | (along < 0.01)
            tex = tex * (1 - 0.45 * seam)[..., None]
    elif fam == "laminate_white":
        tex = base[None, None] * (0.97 + 0.05 * n)[..., None]
        edge = (y % 1 < 0.02).astype(float)
        tex = tex * (1 - edge[..., None]) + second[None, None] * edge[..., None]
    elif fam == "carpet":
        tex = base[None, None] * (0.75 + 0.35 * fine + 0.15 * n)[..., None]
    elif fam == "fabric":
        weave = 0.5 + 0.5 * np.sign(np.sin(2 * np.pi * x * 48) * np.sin(2 * np.pi * y * 48))
        tex = base[None, None] * (0.82 + 0.1 * weave + 0.18 * fine + 0.1 * n)[..., None]
    elif fam == "leather":
        tex = base[None, None] * (0.85 + 0.3 * fine**2 + 0.1 * n)[..., None]
    elif fam == "quilt":
        seam = (np.minimum((x * 3) % 1, (y * 3) % 1) < 0.03).astype(float)
        puff = 0.9 + 0.1 * np.sin(np.pi * ((x * 3) % 1)) * np.sin(np.pi * ((y * 3) % 1))
        tex = _mix(base, second, 0.25 * n) * (puff * (1 - 0.3 * seam))[..., None]
    elif fam == "sky":
        grad = np.clip(1.0 - y, 0, 1)
        sky = _mix(base, np.ones(3), 0.5 * grad + 0.2 * n)
        bars = (np.minimum(x % 0.5, y % 0.5) < 0.035).astype(float)
        tex = sky * (1 - bars[..., None]) + second[None, None] * bars[..., None] / max(mat["emissive"], 1e-3)
    elif fam == "screen":
        refl = 0.6 + 0.8 * np.clip(x + 0.4 * y - 0.5, 0, 1)
        tex = base[None, None] * refl[..., None] + 0.01 * fine[..., None]
    elif fam in ("cabinet", "cabinet_white"):
        seam = ((x % 1) < 0.02) | ((y % 1) < 0.02)
        handle = ((x % 1 > 0.85) & (x % 1 < 0.9) & (np.abs(y % 1 - 0.5) < 0.08)).astype(bool)
        tex = base[None, None] * (0.94 + 0.1 * n)[..., None]
        tex = np.where((seam | handle)[..., None], second[None, None], tex)
    elif fam == "books":
        nb = 12
        col = np.floor(x * nb).astype(int)
        hues = rng.random(nb)
        cols = np.array([_hsv(h, rng.uniform(0.3, 0.8), rng.uniform(0.25, 0.85)) for h in hues])
        tex = cols[col] * (0.9 + 0.15 * fine)[..., None]
        tex = tex * (1 - 0.5 * ((x * nb) % 1 < 0.06))[..., None]
    elif fam in ("plastic", "ceramic", "metal"):
        tex = base[None, None] * (0.93 + 0.1 * n + 0.03 * fine)[..., None]
    else:
        raise ValueError(f"unknown material family {fam!r}")
    # Albedos are in display space above; the renderer shades in linear light.
    return np.clip(tex, 0, 1) ** 2.2


def build_atlas(materials: list[dict], *, res: int = TEXTURE_RES) -> dict[str, np.ndarray]:
    """Textures and shading constants for a list of materials.

    Returns:
        dict with ``albedo`` (M, res, res, 3) float32 linear RGB, ``scale`` (M,) metres per tile,
        ``spec`` (M,), ``emissive`` (M,).
    """
    albedo = np.stack([_texture(m, res) for m in materials]).astype(np.float32)
    return {
        "albedo": albedo,
        "scale": np.array([m["scale"] for m in materials], dtype=np.float32),
        "spec": np.array([m["spec"] for m in materials], dtype=np.float32),
        "emissive": np.array([m["emissive"] for m in materials], dtype=np.float32),
    }
