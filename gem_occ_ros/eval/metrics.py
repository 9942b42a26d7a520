"""Map scores against an evaluation target: occupancy IoU, 11-class mIoU, free accuracy, unknown rate, progress
AUC, revisit consistency, memory per explored area and query latency (definitions in ``docs/evaluation.md``).

Every score reads a map through dense box queries on the evaluation grid (:func:`query_grid`), so any
:class:`~gem_occ_ros.types.MapSource` (the Mapper, a baseline, a peer adapter) is scored the same way.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from gem_occ_ros.data.grid import GridSpec
from gem_occ_ros.errors import InputError
from gem_occ_ros.labels import CLASS_NAMES, IGNORE, NUM_CLASSES, STATE_FREE, STATE_OCCUPIED, STATE_UNKNOWN
from gem_occ_ros.types import MapSource

__all__ = [
    "GridScores",
    "explored_area_m2",
    "mb_per_m2",
    "progress_auc",
    "query_grid",
    "query_latency",
    "score_grid",
]


@dataclass
class GridScores:
    """Scores of predicted states and labels on the voxels of a target.

    Attributes:
        iou: Occupancy IoU over valid voxels (occupied vs not; UNKNOWN counts as not occupied).
        miou: Mean of the defined per-class IoUs of the 11 occupied classes (free and unknown excluded).
        per_class: Class name -> IoU (NaN when the class is in neither prediction nor target).
        class_voxels: Class name -> target voxels of the class.
        precision: Occupied precision.
        recall: Occupied recall.
        free_accuracy: Share of target-free voxels the map calls FREE.
        unknown_rate: Share of valid voxels the map calls UNKNOWN.
        voxels: Valid (scored) voxels.
        occupied_voxels: Target-occupied voxels.
        free_voxels: Target-free voxels.
    """

    iou: float
    miou: float
    per_class: dict[str, float]
    class_voxels: dict[str, int]
    precision: float
    recall: float
    free_accuracy: float
    unknown_rate: float
    voxels: int
    occupied_voxels: int
    free_voxels: int
    extra: dict[str, float] = field(default_factory=dict)

    def to_dict(self) -> dict:
        """JSON-friendly form (NaN as None)."""

        def f(v: float) -> float | None:
            return None if not np.isfinite(v) else round(float(v), 5)

        return {
            "iou": f(self.iou),
            "miou": f(self.miou),
            "precision": f(self.precision),
            "recall": f(self.recall),
            "free_accuracy": f(self.free_accuracy),
            "unknown_rate": f(self.unknown_rate),
            "voxels": self.voxels,
            "occupied_voxels": self.occupied_voxels,
            "free_voxels": self.free_voxels,
            "per_class": {k: f(v) for k, v in self.per_class.items()},
            "class_voxels": dict(self.class_voxels),
            **{k: f(v) for k, v in self.extra.items()},
        }


def _ratio(a: int, b: int) -> float:
    return a / b if b else float("nan")


def score_grid(state: np.ndarray, label: np.ndarray, target: np.ndarray) -> GridScores:
    """Score predicted query states and labels against dense target labels on the same voxels.

    Args:
        state: Query states per voxel (0 unknown, 1 free, 2 occupied).
        label: Predicted labels (1..11 where occupied).
        target: Target labels: 1..11 occupied, 0 free, 255 ignored (outside the valid mask).

    Raises:
        InputError: the three arrays differ in size.
    """
    gt = np.asarray(target).ravel()
    st = np.asarray(state).ravel()
    lab = np.asarray(label).ravel()
    if st.shape != gt.shape or lab.shape != gt.shape:
        raise InputError(f"prediction has {st.size} states and {lab.size} labels, the target {gt.size} voxels")
    m = gt != IGNORE
    gt, st, lab = gt[m], st[m], lab[m]
    occ_g = (gt >= 1) & (gt <= NUM_CLASSES)
    free_g = gt == 0
    occ_p = st == STATE_OCCUPIED
    tp = int(np.sum(occ_p & occ_g))
    fp = int(np.sum(occ_p & ~occ_g))
    fn = int(np.sum(~occ_p & occ_g))
    plab = np.where(occ_p, lab, 0)
    per: dict[str, float] = {}
    counts: dict[str, int] = {}
    for c in range(1, NUM_CLASSES + 1):
        p, g = plab == c, gt == c
        per[CLASS_NAMES[c - 1]] = _ratio(int(np.sum(p & g)), int(np.sum(p | g)))
        counts[CLASS_NAMES[c - 1]] = int(g.sum())
    vals = [v for v in per.values() if np.isfinite(v)]
    return GridScores(
        iou=_ratio(tp, tp + fp + fn),
        miou=float(np.mean(vals)) if vals else float("nan"),
        per_class=per,
        class_voxels=counts,
        precision=_ratio(tp, tp + fp),
        recall=_ratio(tp, tp + fn),
        free_accuracy=_ratio(int(np.sum(free_g & (st == STATE_FREE))), int(free_g.sum())),
        unknown_rate=_ratio(int(np.sum(st == STATE_UNKNOWN)), int(m.sum())),
        voxels=int(m.sum()),
        occupied_voxels=int(occ_g.sum()),
        free_voxels=int(free_g.sum()),
    )


def query_grid(source: MapSource, grid: GridSpec) -> tuple[np.ndarray, np.ndarray]:
    """States and labels of a map on every voxel of ``grid`` (one dense box query; cell centres).

    Returns:
        ((nx, ny, nz) uint8 states, (nx, ny, nz) uint8 labels); cells the box query does not reach are UNKNOWN.
    """
    lo = grid.origin_array
    shape, res = source.query_box(lo, lo + grid.extent, grid.voxel_size)
    sh = tuple(int(s) for s in shape)
    st = np.zeros(grid.shape, dtype=np.uint8)
    lab = np.zeros(grid.shape, dtype=np.uint8)
    c = tuple(min(a, b) for a, b in zip(sh, grid.shape))
    st[: c[0], : c[1], : c[2]] = np.asarray(res.state).reshape(sh)[: c[0], : c[1], : c[2]]
    lab[: c[0], : c[1], : c[2]] = np.asarray(res.label).reshape(sh)[: c[0], : c[1], : c[2]]
    return st, lab


def progress_auc(progress: np.ndarray, values: np.ndarray) -> float:
    """Area under a progress curve: trapezoids from (0, 0) through (progress_k, value_k), progress in (0, 1].

    Args:
        progress: Increasing fractions of the sequence integrated at each checkpoint (the last is 1).
        values: The score (IoU against the final-visible target) at each checkpoint.

    Raises:
        InputError: sizes differ, progress is not increasing within (0, 1].
    """
    x = np.asarray(progress, dtype=np.float64).ravel()
    y = np.asarray(values, dtype=np.float64).ravel()
    if x.shape != y.shape or not len(x):
        raise InputError(f"progress AUC needs as many values as checkpoints, got {x.size} and {y.size}")
    if np.any(np.diff(x) <= 0) or x[0] <= 0 or x[-1] > 1 + 1e-9:
        raise InputError("progress AUC: checkpoints must increase within (0, 1]")
    y = np.nan_to_num(y, nan=0.0)
    xs = np.concatenate([[0.0], x])
    ys = np.concatenate([[0.0], y])
    return float(np.sum((xs[1:] - xs[:-1]) * (ys[1:] + ys[:-1]) / 2.0))


def explored_area_m2(observed: np.ndarray, grid: GridSpec) -> float:
    """Floor area (m²) of the grid columns (i, j) holding at least one observed voxel."""
    cols = np.asarray(observed, dtype=bool).any(axis=2)
    return float(cols.sum()) * grid.voxel_size**2


def mb_per_m2(memory_bytes: int, area_m2: float) -> float:
    """Map memory (MB, 1e6 bytes) per square metre explored; NaN when nothing was explored."""
    return memory_bytes / 1e6 / area_m2 if area_m2 > 0 else float("nan")


def query_latency(
    source: MapSource,
    grid: GridSpec,
    *,
    points: int = 10_000,
    box_m: float = 3.0,
    repeats: int = 5,
    seed: int = 0,
) -> dict[str, float]:
    """Median latency of point queries and of a dense box query inside ``grid``.

    Args:
        source: The map; point queries need a ``query(points)`` method (skipped when absent).
        grid: Region the queries are drawn from (points uniform in it; the box a cube of ``box_m`` at its
            centre, at the grid's voxel size).
        points: Points per point query.
        box_m: Edge of the dense box (m).
        repeats: Timed repetitions (after one untimed warm-up); the median is reported.
        seed: Seed of the points.

    Returns:
        ``{"points", "points_ms", "box_cells", "box_ms", "box_mcells_per_s"}`` (``points_ms`` NaN without ``query``).
    """
    rng = np.random.default_rng(seed)
    lo = grid.origin_array
    pts = lo + rng.random((points, 3)) * grid.extent
    query = getattr(source, "query", None)
    pt_ms: list[float] = []
    if callable(query):
        query(pts)
        for _ in range(repeats):
            t = time.perf_counter()
            query(pts)
            pt_ms.append((time.perf_counter() - t) * 1e3)
    centre = lo + grid.extent / 2
    half = np.minimum(grid.extent, box_m) / 2
    source.query_box(centre - half, centre + half, grid.voxel_size)
    box_ms: list[float] = []
    shape: tuple[int, int, int] = (0, 0, 0)
    for _ in range(repeats):
        t = time.perf_counter()
        shape, _res = source.query_box(centre - half, centre + half, grid.voxel_size)
        box_ms.append((time.perf_counter() - t) * 1e3)
    cells = int(np.prod(shape))
    bms = float(np.median(box_ms))
    return {
        "points": float(points),
        "points_ms": float(np.median(pt_ms)) if pt_ms else float("nan"),
        "box_cells": float(cells),
        "box_ms": bms,
        "box_mcells_per_s": cells / bms / 1e3 if bms > 0 else float("nan"),
    }
