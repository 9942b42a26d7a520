"""Observation-conditioned semantic occupancy targets (the paper's annotation pipeline) and their storage.

A target is the scene's semantic voxels cropped to a local metric volume around a viewpoint and
filtered by visual evidence: voxels are projected into the viewpoint's camera(s) (frustum filter) and
compared with the depth at that pixel (depth consistency; over all sub-cameras of a panorama this is the
first-hit visibility test). Voxels in front of the observed surface are *free*, voxels within ``tau`` of
it are *surface* (their GT label is kept; the nearest depth of the 4 pixels around the projection is
used as well, so a voxel next to an occluding edge is never let through), everything else (outside
every frustum, invalid depth, behind the first surface) is *unknown*. Only occupied voxels are stored
sparsely as ``[i, j, k, l]``; free and unknown follow from the stored visibility and validity masks.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numba
import numpy as np

from gem_occ_ros.data.grid import GridSpec, downsample_labels
from gem_occ_ros.errors import DataError
from gem_occ_ros.labels import EMPTY, IGNORE, NUM_CLASSES

__all__ = [
    "PANO_TARGET",
    "PERSPECTIVE_TARGET",
    "Target",
    "TargetSpec",
    "build_target",
    "classify_voxels",
    "default_tau",
    "target_grid",
]

VIS_UNSEEN, VIS_FREE, VIS_SURFACE = 0, 1, 2


@dataclass(frozen=True)
class TargetSpec:
    """Size and placement of a viewpoint's target volume.

    Attributes:
        shape: Voxels along x, y, z (world axes).
        voxel_size: Voxel edge (m).
        ahead: Horizontal offset (m) of the volume's centre along the camera's viewing direction
            (perspective: the frustum lies in front of the camera; panoramic: 0, centred).
        below: Height (m) of the volume's bottom below the camera centre.
    """

    shape: tuple[int, int, int]
    voxel_size: float
    ahead: float
    below: float

    def to_dict(self) -> dict:
        """JSON-friendly form."""
        return {"shape": list(self.shape), "voxel_size": self.voxel_size, "ahead": self.ahead, "below": self.below}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> TargetSpec:
        """Inverse of :meth:`to_dict`."""
        sx, sy, sz = (int(v) for v in d["shape"])
        return cls((sx, sy, sz), float(d["voxel_size"]), float(d["ahead"]), float(d["below"]))


DepthView = tuple[np.ndarray, np.ndarray, np.ndarray]
"""One posed depth image: (K 3x3, T_world_cam 4x4, depth (H, W) float metres, 0 invalid)."""

PERSPECTIVE_TARGET = TargetSpec((240, 240, 144), 0.02, ahead=2.1, below=1.7)
"""Paper default for perspective views: 4.8 x 4.8 x 2.88 m at 0.02 m."""
PANO_TARGET = TargetSpec((120, 120, 60), 0.05, ahead=0.0, below=1.6)
"""Paper default for panoramas: 6 x 6 x 3 m at 0.05 m."""


def default_tau(voxel_size: float) -> float:
    """Depth-consistency band: a surface voxel's centre may lie up to half a diagonal off the surface."""
    return float(max(0.02, 0.9 * voxel_size * np.sqrt(3.0)))


def target_grid(T_world_cam: np.ndarray, spec: TargetSpec) -> GridSpec:
    """World-axis-aligned target grid of a viewpoint, snapped to multiples of the voxel size.

    The horizontal centre is ``spec.ahead`` metres in front of the camera along its horizontal viewing
    direction; the bottom is ``spec.below`` under the camera centre.
    """
    T = np.asarray(T_world_cam, dtype=np.float64)
    c = T[:3, 3]
    f = T[:3, 2].copy()
    f[2] = 0.0
    nf = np.linalg.norm(f)
    f = f / nf if nf > 1e-6 else np.zeros(3)
    extent = np.asarray(spec.shape) * spec.voxel_size
    centre = c + f * spec.ahead
    origin = np.array([centre[0] - extent[0] / 2, centre[1] - extent[1] / 2, c[2] - spec.below])
    origin = np.round(origin / spec.voxel_size) * spec.voxel_size
    return GridSpec.make(origin, spec.voxel_size, spec.shape)


@numba.njit(cache=True, parallel=True)
def _classify(  # pragma: no cover - compiled
    origin: np.ndarray, vs: float, shape: np.ndarray, Ks: np.ndarray, Tcws: np.ndarray, depths: np.ndarray,
    sizes: np.ndarray, tau: float, out: np.ndarray,
) -> None:  # fmt: skip
    nx, ny, nz = shape[0], shape[1], shape[2]
    nv = Ks.shape[0]
    for i in numba.prange(nx):
        x = origin[0] + (i + 0.5) * vs
        for j in range(ny):
            y = origin[1] + (j + 0.5) * vs
            for k in range(nz):
                z = origin[2] + (k + 0.5) * vs
                best = 0
                for v in range(nv):
                    T = Tcws[v]
                    zc = T[2, 0] * x + T[2, 1] * y + T[2, 2] * z + T[2, 3]
                    if zc <= 1e-3:
                        continue
                    xc = T[0, 0] * x + T[0, 1] * y + T[0, 2] * z + T[0, 3]
                    yc = T[1, 0] * x + T[1, 1] * y + T[1, 2] * z + T[1, 3]
                    u = Ks[v, 0, 0] * xc / zc + Ks[v, 0, 2]
                    w = Ks[v, 1, 1] * yc / zc + Ks[v, 1, 2]
                    ui = int(np.floor(u + 0.5))
                    wi = int(np.floor(w + 0.5))
                    if ui < 0 or wi < 0 or ui >= sizes[v, 0] or wi >= sizes[v, 1]:
                        continue
                    d = depths[v, wi, ui]
                    if not (d > 0.0) or not np.isfinite(d):
                        continue
                    # The exact ray to the centre passes between the 4 surrounding pixel rays: take the
                    # nearest of their depths, so occluding edges never let a hidden voxel through.
                    u0 = min(max(int(np.floor(u)), 0), sizes[v, 0] - 1)
                    w0 = min(max(int(np.floor(w)), 0), sizes[v, 1] - 1)
                    u1 = min(u0 + 1, sizes[v, 0] - 1)
                    w1 = min(w0 + 1, sizes[v, 1] - 1)
                    dmin = d
                    for dd in (depths[v, w0, u0], depths[v, w0, u1], depths[v, w1, u0], depths[v, w1, u1]):
                        if dd > 0.0 and dd < dmin:
                            dmin = dd
                    if zc < dmin - tau:
                        if best < 1:
                            best = 1
                    elif zc <= d + tau and zc <= dmin + tau:
                        best = 2
                        break
                out[i, j, k] = best


def classify_voxels(grid: GridSpec, views: Iterable[DepthView], *, tau: float | None = None) -> np.ndarray:
    """Visibility class of each voxel centre against posed depth images.

    Args:
        grid: The voxel grid.
        views: Iterable of (K 3x3, T_world_cam 4x4, depth (H, W) float metres, 0 invalid).
        tau: Depth-consistency band (m); default :func:`default_tau`.

    Returns:
        (nx, ny, nz) uint8: 0 unseen / behind the first surface, 1 free (in front of the observed surface
        in some view), 2 surface (within ``tau`` of the observed depth in some view).
    """
    views = list(views)
    if not views:
        return np.zeros(grid.shape, dtype=np.uint8)
    hmax = max(v[2].shape[0] for v in views)
    wmax = max(v[2].shape[1] for v in views)
    depths = np.zeros((len(views), hmax, wmax), dtype=np.float32)
    Ks = np.zeros((len(views), 3, 3))
    Tcws = np.zeros((len(views), 4, 4))
    sizes = np.zeros((len(views), 2), dtype=np.int64)
    for n, (K, T, d) in enumerate(views):
        d = np.asarray(d, dtype=np.float32)
        depths[n, : d.shape[0], : d.shape[1]] = d
        sizes[n] = (d.shape[1], d.shape[0])
        Ks[n] = K
        Tcws[n] = np.linalg.inv(np.asarray(T, dtype=np.float64))
    out = np.zeros(grid.shape, dtype=np.uint8)
    t = default_tau(grid.voxel_size) if tau is None else float(tau)
    _classify(
        grid.origin_array, grid.voxel_size, np.asarray(grid.shape, dtype=np.int64), Ks, Tcws, depths, sizes, t, out
    )
    return out


@dataclass
class Target:
    """A viewpoint's sparse semantic occupancy target.

    Attributes:
        grid: Geometry (world-axis aligned, ``[i, j, k]`` along x, y, z).
        occupied: (N, 4) uint16 ``[i, j, k, l]`` of observed occupied voxels, l in 1..11.
        visible: (nx, ny, nz) bool voxels observed (free or surface) from the viewpoint.
        valid: (nx, ny, nz) bool voxels inside the scene's annotated support.
    """

    grid: GridSpec
    occupied: np.ndarray
    visible: np.ndarray
    valid: np.ndarray

    def labels(self) -> np.ndarray:
        """Dense (nx, ny, nz) uint8 labels: 0 free, 1..11 occupied, 255 unknown."""
        out = np.full(self.grid.shape, IGNORE, dtype=np.uint8)
        out[self.visible & self.valid] = EMPTY
        o = self.occupied.astype(np.int64)
        out[o[:, 0], o[:, 1], o[:, 2]] = o[:, 3].astype(np.uint8)
        return out

    def labels_at(self, voxel_size: float) -> tuple[np.ndarray, GridSpec]:
        """Dense labels at a coarser resolution (an integer multiple), by majority vote."""
        factor = voxel_size / self.grid.voxel_size
        f = round(factor)
        if f < 1 or abs(factor - f) > 1e-6:
            raise DataError(f"target at {self.grid.voxel_size} m cannot be downsampled to {voxel_size} m")
        return downsample_labels(self.labels(), f), self.grid.coarsen(f)

    def save(self, path: str | Path) -> None:
        """Write the target as a compressed npz (masks bit-packed)."""
        np.savez_compressed(
            path,
            occupied=self.occupied.astype(np.uint16),
            visible=np.packbits(self.visible.ravel()),
            valid=np.packbits(self.valid.ravel()),
            origin=np.asarray(self.grid.origin),
            voxel_size=np.float64(self.grid.voxel_size),
            shape=np.asarray(self.grid.shape, dtype=np.int64),
        )

    @classmethod
    def load(cls, path: str | Path) -> Target:
        """Read a target written by :meth:`save`."""
        try:
            with np.load(path, allow_pickle=False) as z:
                grid = GridSpec.make(z["origin"], float(z["voxel_size"]), z["shape"])
                n = grid.num_voxels
                vis = np.unpackbits(z["visible"], count=n).astype(bool).reshape(grid.shape)
                val = np.unpackbits(z["valid"], count=n).astype(bool).reshape(grid.shape)
                occ = z["occupied"].astype(np.uint16).reshape(-1, 4)
        except (OSError, KeyError, ValueError) as exc:
            raise DataError(f"{path}: cannot read target: {exc}") from exc
        if len(occ) and (np.any(occ[:, :3] >= np.asarray(grid.shape)) or np.any(occ[:, 3] > NUM_CLASSES)):
            raise DataError(f"{path}: target indices or labels out of range")
        return cls(grid, occ, vis, val)


def build_target(
    gt_labels: np.ndarray, grid: GridSpec, views: Iterable[DepthView], *, tau: float | None = None
) -> Target:
    """Target of a viewpoint from the scene's labels on ``grid`` and the viewpoint's depth image(s).

    Args:
        gt_labels: (nx, ny, nz) uint8 scene labels on ``grid`` (0 empty, 1..11, 255 outside support).
        grid: Target grid (see :func:`target_grid`).
        views: (K, T_world_cam, depth) per camera; one for perspective, the sub-cameras for a panorama.
        tau: Depth-consistency band (m).
    """
    vis = classify_voxels(grid, views, tau=tau)
    valid = gt_labels != IGNORE
    occ_gt = (gt_labels >= 1) & (gt_labels <= NUM_CLASSES)
    # A GT-occupied voxel whose centre is in front of the surface is still seen (nothing occludes it).
    observed = vis > VIS_UNSEEN
    occ = occ_gt & observed
    idx = np.argwhere(occ)
    lab = gt_labels[occ]
    occupied = np.column_stack([idx, lab]).astype(np.uint16) if len(idx) else np.zeros((0, 4), np.uint16)
    return Target(grid, occupied, observed, valid)
