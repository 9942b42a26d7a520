"""One call from a map and a HIOcc sequence to its scores: the target of the sequence, the scores on all voxels
the depth saw, the "map knows" column, memory per explored area and query latency."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np

from gem_occ_ros.data.grid import GridSpec, SceneGT
from gem_occ_ros.data.sequence import HIOccSequence
from gem_occ_ros.data.targets import DepthView
from gem_occ_ros.errors import DataError
from gem_occ_ros.eval.ground_truth import EvalScene, EvalTarget, build_target, eval_scene
from gem_occ_ros.eval.metrics import explored_area_m2, mb_per_m2, query_grid, query_latency, score_grid
from gem_occ_ros.eval.online import step_views
from gem_occ_ros.labels import IGNORE, STATE_UNKNOWN
from gem_occ_ros.types import MapSource

__all__ = ["evaluate_map", "sequence_scene", "sequence_steps_views", "sequence_target"]


def sequence_steps_views(seq: HIOccSequence, *, max_range: float | None = None) -> Iterator[list[DepthView]]:
    """Per viewpoint of the sequence, the (K, T_world_cam, depth) of its cameras (depth beyond ``max_range``
    counts as not seen: :func:`gem_occ_ros.eval.online.step_views`)."""
    for vp in seq.viewpoints(targets=False):
        yield step_views(vp.observation, max_range=max_range)


def sequence_scene(seq: HIOccSequence, grid: GridSpec | None = None) -> EvalScene:
    """Surface and empty voxels of the sequence's scene on ``grid`` (default: the sequence's evaluation grid).

    Exact from ``scene.json`` when the sequence has it; otherwise from the stored solid ground truth, which
    must then be on ``grid``.

    Raises:
        DataError: the sequence has no scene ground truth.
    """
    g = grid or seq.eval_grid()
    scene = seq.scene()
    solid: SceneGT | None = None
    if scene is None:
        if not seq.meta.get("scene_gt"):
            raise DataError(f"{seq.root}: the sequence has no scene ground truth to evaluate against")
        solid = seq.scene_gt()
    return eval_scene(scene, g, solid=solid)


def sequence_target(
    seq: HIOccSequence, *, grid: GridSpec | None = None, tau: float | None = None, max_range: float | None = None
) -> EvalTarget:
    """The evaluation target of a whole sequence (surface ground truth under what its depth observed, within
    ``max_range`` of the camera when given: the range the map reads)."""
    return build_target(sequence_scene(seq, grid), sequence_steps_views(seq, max_range=max_range), tau=tau)


def evaluate_map(
    source: MapSource,
    target: EvalTarget,
    *,
    memory_bytes: int | None = None,
    latency: bool = True,
) -> dict[str, Any]:
    """Scores of a map against a target.

    Args:
        source: The map (a Mapper or any :class:`~gem_occ_ros.types.MapSource`).
        target: The evaluation target (:func:`sequence_target`).
        memory_bytes: Map memory; default ``source.memory_bytes()`` when it has one.
        latency: Also time point and box queries.

    Returns:
        ``{"all_observed": GridScores dict, "map_known": GridScores dict, "explored_m2", "mb", "mb_per_m2",
        "latency", "grid", "ground_truth"}``; ``all_observed`` scores every voxel the depth saw, ``map_known``
        only those the map does not call UNKNOWN.
    """
    st, lab = query_grid(source, target.grid)
    labels = target.labels()
    scores = score_grid(st, lab, labels)
    known = score_grid(st, lab, np.where(st == STATE_UNKNOWN, IGNORE, labels))
    if memory_bytes is None:
        fn = getattr(source, "memory_bytes", None)
        memory_bytes = int(fn()) if callable(fn) else None
    area = explored_area_m2(target.observed(), target.grid)
    out: dict[str, Any] = {
        "all_observed": scores.to_dict(),
        "map_known": known.to_dict(),
        "explored_m2": round(area, 3),
        "mb": None if memory_bytes is None else round(memory_bytes / 1e6, 3),
        "mb_per_m2": None if memory_bytes is None else round(mb_per_m2(memory_bytes, area), 5),
        "grid": target.grid.to_dict(),
        "ground_truth": {"occupied": f"surface ({target.scene.source})", "steps": target.steps},
    }
    if latency:
        out["latency"] = {k: round(v, 4) for k, v in query_latency(source, target.grid).items()}
    return out
