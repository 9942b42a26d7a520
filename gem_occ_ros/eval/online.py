"""Scores of a map while it is built: the progress curve and its AUC, and revisit consistency.

Feed an :class:`OnlineEvaluator` every time step after the map integrated it (:meth:`OnlineEvaluator.observe`)
and let it query the map at its checkpoints (:meth:`OnlineEvaluator.checkpoint`, when
:meth:`OnlineEvaluator.due`); :meth:`OnlineEvaluator.finish` scores the curve against the final-visible target.
Definitions in ``docs/evaluation.md``.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

from gem_occ_ros.data.targets import DepthView
from gem_occ_ros.errors import InputError
from gem_occ_ros.eval.ground_truth import EvalScene, EvalTarget, frame_visibility
from gem_occ_ros.eval.metrics import progress_auc, query_grid
from gem_occ_ros.labels import STATE_OCCUPIED, STATE_UNKNOWN
from gem_occ_ros.types import MapSource, Observation, ObservationGroup

__all__ = ["DEFAULT_CHECKPOINTS", "OnlineEvaluator", "OnlineScores", "checkpoint_steps", "step_views", "within_range"]

DEFAULT_CHECKPOINTS = 10
"""Checkpoints of a sequence (regular points of the progress curve; the revisit windows between them)."""

_UNSEEN, _VISIT, _AWAY, _DONE = 0, 1, 2, 3


def step_views(step: Observation | ObservationGroup, *, max_range: float | None = None) -> list[DepthView]:
    """(K, T_world_cam, depth) of each camera of a time step that has depth.

    Args:
        step: The time step.
        max_range: Depth beyond this (m) counts as not seen (the range the map reads, ``mapper.max_range``:
            a voxel only farther views saw is one no map of that range could know); None keeps every depth.
    """
    group = list(step) if isinstance(step, ObservationGroup) else [step]
    views: list[DepthView] = []
    for o in group:
        if o.depth is None:
            continue
        views.append((o.K, o.T_world_cam, within_range(o.depth, max_range)))
    return views


def within_range(depth: np.ndarray, max_range: float | None) -> np.ndarray:
    """``depth`` with every value beyond ``max_range`` (m) set to 0, not seen; unchanged when it is None."""
    depth = np.asarray(depth)
    if max_range is None:
        return depth
    return np.where(depth <= max_range, depth, 0.0).astype(depth.dtype)


def checkpoint_steps(steps: int, checkpoints: int = DEFAULT_CHECKPOINTS) -> list[int]:
    """Indices of the time steps after which the map is queried: ``checkpoints`` regular points, the last step
    last (fewer when the sequence is shorter)."""
    if steps < 1:
        raise InputError(f"a sequence of {steps} steps has no checkpoints")
    if checkpoints < 1:
        raise InputError(f"checkpoints must be at least 1, got {checkpoints}")
    return sorted({int(np.ceil(steps * (k + 1) / checkpoints)) - 1 for k in range(checkpoints)})


@dataclass
class OnlineScores:
    """Scores of a map over its sequence.

    Attributes:
        progress: Fraction of the sequence integrated at each checkpoint.
        iou: IoU against the final-visible target at each checkpoint.
        progress_auc: Area under (progress, iou) from (0, 0), in [0, 1].
        revisit_consistency: Share of revisited voxels whose state and label after the revisit equal those
            after the first visit (NaN when nothing was revisited).
        revisited_voxels: Voxels compared.
    """

    progress: list[float]
    iou: list[float]
    progress_auc: float
    revisit_consistency: float
    revisited_voxels: int

    def to_dict(self) -> dict:
        """JSON-friendly form (NaN as None)."""

        def f(v: float) -> float | None:
            return None if not np.isfinite(v) else round(float(v), 5)

        return {
            "progress_auc": f(self.progress_auc),
            "revisit_consistency": f(self.revisit_consistency),
            "revisited_voxels": self.revisited_voxels,
            "progress": [round(p, 5) for p in self.progress],
            "progress_iou": [f(v) for v in self.iou],
        }


class OnlineEvaluator:
    """Progress AUC and revisit consistency of a map built over ``steps`` time steps.

    Args:
        scene: Surface and empty voxels on the evaluation grid.
        steps: Time steps of the sequence.
        checkpoints: Regular checkpoints (see :func:`checkpoint_steps`).
        tau: Depth-consistency band of the visibility test (m).
    """

    def __init__(
        self, scene: EvalScene, steps: int, *, checkpoints: int = DEFAULT_CHECKPOINTS, tau: float | None = None
    ) -> None:
        self.scene = scene
        self.steps = steps
        self.at = checkpoint_steps(steps, checkpoints)
        self.tau = tau
        shape = scene.grid.shape
        self.first_seen = np.full(shape, -1, dtype=np.int32)
        self._valid = scene.empty | (scene.surface > 0)
        self._window = np.zeros(shape, dtype=bool)
        self._phase = np.zeros(shape, dtype=np.uint8)
        self._first_state = np.zeros(shape, dtype=np.uint8)
        self._first_label = np.zeros(shape, dtype=np.uint8)
        self._predicted: list[tuple[float, np.ndarray]] = []
        self._agree = 0
        self._compared = 0

    def observe(self, index: int, views: Iterable[DepthView]) -> None:
        """Record what time step ``index`` observed (call it in sequence order)."""
        fv = frame_visibility(self.scene.grid, views, tau=self.tau)
        if not fv.observed.size:
            return
        sl = fv.slices()
        sub = self.first_seen[sl]
        sub[fv.observed & (sub < 0)] = index
        self._window[sl] |= fv.observed

    def due(self, index: int) -> bool:
        """Whether the map is to be queried after time step ``index``."""
        return index in self.at

    def checkpoint(self, source: MapSource, index: int) -> None:
        """Query the map after time step ``index``: a point of the progress curve, and the revisit bookkeeping
        of the window that ends here."""
        st, lab = query_grid(source, self.scene.grid)
        self._predicted.append(((index + 1) / self.steps, np.flatnonzero(st.ravel() == STATE_OCCUPIED)))
        seen = self._window & self._valid
        ph = self._phase
        start = (ph == _UNSEEN) & seen
        cont = (ph == _VISIT) & seen
        leave = (ph == _VISIT) & ~seen
        back = (ph == _AWAY) & seen
        known = back & (self._first_state != STATE_UNKNOWN)
        same = (st == self._first_state) & ((st != STATE_OCCUPIED) | (lab == self._first_label))
        self._compared += int(known.sum())
        self._agree += int((known & same).sum())
        first = start | cont
        self._first_state[first] = st[first]
        self._first_label[first] = lab[first]
        ph[start] = _VISIT
        ph[leave] = _AWAY
        ph[back] = _DONE
        self._window[:] = False

    def target(self) -> EvalTarget:
        """The final-visible target (what the whole sequence observed so far)."""
        return EvalTarget(self.scene, self.first_seen, self.steps)

    def finish(self) -> OnlineScores:
        """Scores of the checkpoints taken."""
        tgt = self.target()
        valid = tgt.valid().ravel()
        occ = tgt.occupied().ravel()
        n_occ = int(occ.sum())
        prog, ious = [], []
        for p, pred in self._predicted:
            inter = int(occ[pred].sum())
            union = int(valid[pred].sum()) + n_occ - inter
            prog.append(p)
            ious.append(inter / union if union else float("nan"))
        auc = progress_auc(np.asarray(prog), np.asarray(ious)) if prog else float("nan")
        rc = self._agree / self._compared if self._compared else float("nan")
        return OnlineScores(prog, ious, auc, rc, self._compared)
