"""Map quality against ground truth: occupancy IoU and semantic mIoU over the 11 classes (paper definitions).

IoU treats "occupied" vs "not occupied" (free and unknown predictions count as not occupied); mIoU is the
mean over the 11 occupied classes of the per-class IoU, classes with an empty union left out. Voxels whose
ground truth is 255 are ignored, and evaluation can be restricted to observed voxels (``known``), as the
paper evaluates a map only where the sequence has seen.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from gem_occ_ros.data.grid import GridSpec, SceneGT
from gem_occ_ros.data.targets import DepthView, classify_voxels
from gem_occ_ros.errors import InputError
from gem_occ_ros.labels import CLASS_NAMES, IGNORE, NUM_CLASSES, STATE_OCCUPIED
from gem_occ_ros.types import MapSource, ObservationGroup, QueryResult

if TYPE_CHECKING:
    from gem_occ_ros.data.sequence import HIOccSequence

__all__ = [
    "OccupancyMetrics",
    "evaluate_map",
    "evaluate_query",
    "json_safe",
    "observed_mask",
    "occupancy_metrics",
    "sequence_observed_mask",
]


@dataclass
class OccupancyMetrics:
    """Scores of a predicted grid.

    Attributes:
        iou: Occupancy IoU in [0, 1].
        miou: Mean of the per-class IoUs that are defined.
        per_class: Class name -> IoU (NaN when the class is in neither prediction nor GT).
        precision: Occupied precision.
        recall: Occupied recall.
        voxels: Number of evaluated voxels.
    """

    iou: float
    miou: float
    per_class: dict[str, float]
    precision: float
    recall: float
    voxels: int

    def to_dict(self) -> dict:
        """JSON-friendly form (NaN -> None)."""

        def f(v: float) -> float | None:
            return None if not np.isfinite(v) else round(float(v), 5)

        return {
            "iou": f(self.iou),
            "miou": f(self.miou),
            "precision": f(self.precision),
            "recall": f(self.recall),
            "voxels": self.voxels,
            "per_class": {k: f(v) for k, v in self.per_class.items()},
        }


def occupancy_metrics(
    pred_state: np.ndarray | None,
    pred_label: np.ndarray,
    gt_labels: np.ndarray,
    *,
    known: np.ndarray | None = None,
) -> OccupancyMetrics:
    """IoU / mIoU of a prediction against GT labels on the same voxels.

    Args:
        pred_state: Query states (0 unknown, 1 free, 2 occupied), or None to take ``pred_label`` in
            1..11 as occupied (target-style label grids: 0 free, 255 unknown).
        pred_label: Predicted labels (1..11 where occupied).
        gt_labels: GT labels: 0 empty, 1..11, 255 ignored.
        known: Optional bool mask of voxels to evaluate (e.g. observed by the sequence).
    """
    gt = np.asarray(gt_labels).ravel()
    lab = np.asarray(pred_label).ravel()
    if lab.shape != gt.shape:
        raise InputError(f"prediction has {lab.size} voxels, ground truth {gt.size}")
    if pred_state is None:
        occ_p = (lab >= 1) & (lab <= NUM_CLASSES)
    else:
        st = np.asarray(pred_state).ravel()
        if st.shape != gt.shape:
            raise InputError(f"prediction states have {st.size} voxels, ground truth {gt.size}")
        occ_p = st == STATE_OCCUPIED
    m = gt != IGNORE
    if known is not None:
        k = np.asarray(known, dtype=bool).ravel()
        if k.shape != gt.shape:
            raise InputError(f"known mask has {k.size} voxels, ground truth {gt.size}")
        m &= k
    gt, lab, occ_p = gt[m], lab[m], occ_p[m]
    occ_g = (gt >= 1) & (gt <= NUM_CLASSES)
    tp = int(np.sum(occ_p & occ_g))
    fp = int(np.sum(occ_p & ~occ_g))
    fn = int(np.sum(~occ_p & occ_g))
    iou = tp / (tp + fp + fn) if tp + fp + fn else float("nan")
    per = {}
    plab = np.where(occ_p, lab, 0)
    for c in range(1, NUM_CLASSES + 1):
        p, g = plab == c, gt == c
        union = int(np.sum(p | g))
        per[CLASS_NAMES[c - 1]] = int(np.sum(p & g)) / union if union else float("nan")
    vals = [v for v in per.values() if np.isfinite(v)]
    return OccupancyMetrics(
        iou=float(iou),
        miou=float(np.mean(vals)) if vals else float("nan"),
        per_class=per,
        precision=tp / (tp + fp) if tp + fp else float("nan"),
        recall=tp / (tp + fn) if tp + fn else float("nan"),
        voxels=int(m.sum()),
    )


def evaluate_query(
    query: Callable[[np.ndarray], QueryResult],
    gt_labels: np.ndarray,
    grid: GridSpec,
    *,
    known: np.ndarray | None = None,
    chunk: int = 262144,
) -> OccupancyMetrics:
    """Score a map through its query function on a GT grid.

    Args:
        query: Callable (N, 3) points -> object with ``state`` and ``label`` arrays (e.g. ``Mapper.query``).
        gt_labels: (nx, ny, nz) GT labels on ``grid``.
        grid: The GT grid (voxel centres are queried).
        known: Optional mask of voxels to evaluate.
        chunk: Points per query call.
    """
    pts = grid.centers().reshape(-1, 3)
    st = np.empty(len(pts), dtype=np.uint8)
    lab = np.empty(len(pts), dtype=np.uint8)
    for a in range(0, len(pts), chunk):
        r = query(pts[a : a + chunk])
        st[a : a + chunk] = r.state
        lab[a : a + chunk] = r.label
    return occupancy_metrics(st, lab, gt_labels, known=known)


def observed_mask(
    grid: GridSpec, views: Iterable[DepthView], *, tau: float | None = None, max_depth: float = 10.0
) -> np.ndarray:
    """Voxels of ``grid`` observed (free or surface) by any of the views.

    Each view is tested only on the sub-grid around its frustum (camera centre and its depth points), so
    whole sequences over a building grid stay affordable.

    Args:
        grid: Evaluation grid.
        views: Iterable of (K, T_world_cam, depth).
        tau: Depth band (m).
        max_depth: Depth beyond this is ignored when bounding a view.
    """
    out = np.zeros(grid.shape, dtype=bool)
    o = grid.origin_array
    vs = grid.voxel_size
    shape = np.asarray(grid.shape)
    for K, T, depth in views:
        d = np.asarray(depth, dtype=np.float64)
        v, u = np.nonzero((d > 0) & (d < max_depth))
        if len(u) == 0:
            continue
        step = max(1, len(u) // 4000)
        u, v, z = u[::step], v[::step], d[v[::step], u[::step]]
        pc = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=1)
        pw = pc @ np.asarray(T)[:3, :3].T + np.asarray(T)[:3, 3]
        pts = np.vstack([pw, np.asarray(T)[:3, 3][None]])
        lo = np.clip(np.floor((pts.min(0) - o) / vs).astype(int) - 2, 0, shape)
        hi = np.clip(np.ceil((pts.max(0) - o) / vs).astype(int) + 2, 0, shape)
        if np.any(hi <= lo):
            continue
        sub = GridSpec.make(o + lo * vs, vs, hi - lo)
        cls = classify_voxels(sub, [(K, T, depth)], tau=tau)
        out[lo[0] : hi[0], lo[1] : hi[1], lo[2] : hi[2]] |= cls > 0
    return out


def sequence_observed_mask(
    sequence: HIOccSequence, grid: GridSpec, *, stride: int = 1, tau: float | None = None
) -> np.ndarray:
    """Voxels of ``grid`` observed by a :class:`~gem_occ_ros.data.sequence.HIOccSequence` (every ``stride``-th
    viewpoint, all sub-cameras), from its stored depth."""
    views: list[DepthView] = []
    for vp in sequence.viewpoints(targets=False):
        if vp.index % stride:
            continue
        group = vp.observation if isinstance(vp.observation, ObservationGroup) else [vp.observation]
        views.extend((o.K, o.T_world_cam, o.depth) for o in group if o.depth is not None)
    return observed_mask(grid, views, tau=tau)


def evaluate_map(
    mapper: MapSource, gt: SceneGT, *, known: np.ndarray | None = None, max_cells: int = 8_000_000
) -> dict[str, Any]:
    """IoU / mIoU of a map against scene GT (a :class:`~gem_occ_ros.data.grid.SceneGT`).

    Args:
        mapper: Object with ``query_box(lo, hi, resolution) -> (shape, QueryResult)`` (the Mapper).
        gt: Scene ground truth; it is majority-vote downsampled by 2x steps while above ``max_cells``.
        known: Voxels observed by the sequence on ``gt``'s grid (see :func:`sequence_observed_mask`);
            None restricts to voxels the map does not report unknown.
        max_cells: Evaluation grid size bound.

    Returns:
        ``{"iou", "miou", "per_class", "precision", "recall", "voxels", "observed_fraction", "voxel_size",
        "restricted_to", "source"}``.
    """
    factor = 1
    while np.prod(np.ceil(np.asarray(gt.labels.shape) / factor)) > max_cells:
        factor *= 2
    if factor > 1:
        gt = gt.downsample(factor)
        if known is not None:
            k = np.pad(known, [(0, (-s) % factor) for s in known.shape])
            cx, cy, cz = (s // factor for s in k.shape)
            known = np.asarray(k.reshape(cx, factor, cy, factor, cz, factor).any(axis=(1, 3, 5)))
    grid = gt.grid
    lo = grid.origin_array
    box_shape, res = mapper.query_box(lo, lo + grid.extent, grid.voxel_size)
    shape = tuple(int(s) for s in box_shape)
    common = tuple(min(a, b) for a, b in zip(shape, grid.shape))
    st = res.state.reshape(shape)[: common[0], : common[1], : common[2]]
    lab = res.label.reshape(shape)[: common[0], : common[1], : common[2]]
    labels = gt.labels[: common[0], : common[1], : common[2]]
    if known is None:
        k = st != 0
        restricted = "map-known"
    else:
        k = known[: common[0], : common[1], : common[2]]
        restricted = "sequence-observed"
    m = occupancy_metrics(st, lab, labels, known=k)
    occ = (labels >= 1) & (labels <= NUM_CLASSES)
    out = m.to_dict()
    out.update(
        {
            "observed_fraction": float(np.sum(occ & k & (st != 0)) / max(1, np.sum(occ & k))),
            "voxel_size": grid.voxel_size,
            "restricted_to": restricted,
            "source": __name__,
        }
    )
    return out


def json_safe(v: Any) -> Any:
    """``v`` with every non-finite float (a class absent from a scene has no IoU) as None, for strict JSON."""
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: json_safe(x) for k, x in v.items()}
    if isinstance(v, list):
        return [json_safe(x) for x in v]
    return v
