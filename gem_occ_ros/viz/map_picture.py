"""A PNG of a map: top-down semantics (highest occupied non-ceiling voxel per column) and a horizontal slice."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from gem_occ_ros.errors import DataError
from gem_occ_ros.labels import CLASS_COLORS, CLASS_NAMES, IGNORE, NUM_CLASSES, STATE_FREE, STATE_OCCUPIED
from gem_occ_ros.types import MapSource

__all__ = ["NO_LABEL", "MapGrid", "map_grid", "render_map_picture"]

_MAX_CELLS = 6_000_000
_FREE_RGB = (235, 235, 235)
_UNKNOWN_RGB = (90, 90, 90)
NO_LABEL = NUM_CLASSES + 1
"""MapGrid id of an OCCUPIED cell without a label (no labelled evidence reached it: a map built without a
semantic image); the picture draws it in its own grey."""
_NO_LABEL_RGB = (160, 150, 140)


@dataclass
class MapGrid:
    """The map sampled on a grid: labels (0 free, 1..11 occupied class, :data:`NO_LABEL` occupied without a label,
    255 unknown), origin, voxel size."""

    labels: np.ndarray
    origin: np.ndarray
    voxel: float

    def z_of(self, k: int) -> float:
        """Height of the centre of slice ``k``."""
        return float(self.origin[2] + (k + 0.5) * self.voxel)


def _bounds(mapper: MapSource) -> tuple[np.ndarray, np.ndarray]:
    b = mapper.bounds(sigmas=1.0)
    if b is None:
        raise DataError("the map is empty: nothing to draw")
    return np.asarray(b[0], float), np.asarray(b[1], float)


def map_grid(
    mapper: MapSource, *, voxel: float = 0.05, lo: np.ndarray | None = None, hi: np.ndarray | None = None
) -> MapGrid:
    """Sample ``mapper`` (``query_box``) over its bounds (or ``lo``..``hi``); coarser when too large."""
    if lo is None or hi is None:
        blo, bhi = _bounds(mapper)
        lo = blo if lo is None else np.asarray(lo, float)
        hi = bhi if hi is None else np.asarray(hi, float)
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    while np.prod(np.ceil((hi - lo) / voxel)) > _MAX_CELLS:
        voxel *= 2
    box_shape, res = mapper.query_box(lo, hi, voxel)
    shape = tuple(int(s) for s in box_shape)
    state = res.state.reshape(shape)
    labels = np.full(shape, 255, np.uint8)
    labels[state == STATE_FREE] = 0
    occ = state == STATE_OCCUPIED
    labels[occ] = res.label.reshape(shape)[occ]
    labels[occ & (res.label.reshape(shape) == IGNORE)] = NO_LABEL
    return MapGrid(labels, lo, voxel)


def _top_down(labels: np.ndarray) -> np.ndarray:
    occ = (labels >= 2) & (labels <= NO_LABEL)  # ceilings hide the room: skip class 1
    has = occ.any(axis=2)
    top = labels.shape[2] - 1 - np.argmax(occ[:, :, ::-1], axis=2)
    out = np.where(has, np.take_along_axis(labels, top[..., None], axis=2)[..., 0], 0).astype(np.uint8)
    seen = (labels != 255).any(axis=2)
    out[~seen & ~has] = 255
    return out


def _rgb(labels2d: np.ndarray) -> np.ndarray:
    colors = np.zeros((256, 3), np.uint8)
    colors[: NUM_CLASSES + 1] = CLASS_COLORS[: NUM_CLASSES + 1]
    colors[0] = _FREE_RGB
    colors[NO_LABEL] = _NO_LABEL_RGB
    colors[255] = _UNKNOWN_RGB
    return colors[labels2d]


def _unit_rgb(rgb: np.ndarray | tuple[int, int, int]) -> tuple[float, float, float]:
    """A 0..255 RGB triple as matplotlib's 0..1 colour."""
    r, g, b = (float(v) / 255 for v in rgb)
    return r, g, b


def render_map_picture(
    mapper: MapSource,
    out_png: str | Path,
    *,
    voxel: float = 0.05,
    slice_z: float | None = None,
    title: str = "",
    lo: np.ndarray | None = None,
    hi: np.ndarray | None = None,
    grid: MapGrid | None = None,
) -> Path:
    """Write a two-panel PNG: top-down semantics and the slice at ``slice_z`` (default 1.0 m above the floor).

    Returns:
        The PNG path.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    g = grid or map_grid(mapper, voxel=voxel, lo=lo, hi=hi)
    nz = g.labels.shape[2]
    if slice_z is None:
        floor = np.flatnonzero((g.labels == 2).any(axis=(0, 1)))
        base = g.z_of(int(floor.max())) if floor.size else g.z_of(0)
        slice_z = base + 1.0
    k = int(np.clip(np.floor((slice_z - g.origin[2]) / g.voxel), 0, nz - 1))
    nx, ny = g.labels.shape[:2]
    extent = (g.origin[0], g.origin[0] + nx * g.voxel, g.origin[1], g.origin[1] + ny * g.voxel)
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.6), constrained_layout=True)
    panels = ((_top_down(g.labels), "top-down semantics"), (g.labels[:, :, k], f"slice at z = {g.z_of(k):.2f} m"))
    for ax, (img, name) in zip(axes, panels):
        ax.imshow(np.transpose(_rgb(img), (1, 0, 2)), origin="lower", extent=extent, interpolation="nearest")
        ax.set_title(name)
        ax.set_xlabel("x (m)")
        ax.set_ylabel("y (m)")
        ax.set_aspect("equal")
    present = sorted({int(v) for v in np.unique(g.labels) if 1 <= v <= NUM_CLASSES})
    handles = [Patch(color=_unit_rgb(CLASS_COLORS[c]), label=CLASS_NAMES[c - 1]) for c in present]
    if (g.labels == NO_LABEL).any():
        handles.append(Patch(color=_unit_rgb(_NO_LABEL_RGB), label="occupied, no label"))
    handles += [
        Patch(color=_unit_rgb(_FREE_RGB), label="free"),
        Patch(color=_unit_rgb(_UNKNOWN_RGB), label="unknown"),
    ]
    fig.legend(handles=handles, loc="outside right center", fontsize=8)
    if title:
        fig.suptitle(title)
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=100)
    plt.close(fig)
    return out
