"""Simulated sequences for the quality benchmarks: render once, run every mapper on the same frames, score.

One call of :func:`run_sequence` renders a fixed-seed sequence, gives every method the same frames (noisy
depth, labels and poses when the noise preset asks for it) and scores each map with the evaluation module
(:mod:`gem_occ_ros.eval`): surface ground truth under the visibility of the sequence's clean depth within the
mappers' ``max_range`` (5 m; no mapper integrates depth beyond it, so none is asked about it), occupancy
IoU, 11-class mIoU and per-class IoU, free accuracy, unknown rate, progress AUC and revisit consistency, plus
integrate ms per frame and MB along the sequence. Every mapper is read through the same point queries at
voxel centres. What is returned is plain JSON data, so a dask worker can send it back.
"""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.data.grid import GridSpec
from gem_occ_ros.data.metrics import json_safe
from gem_occ_ros.data.noise import NoiseConfig
from gem_occ_ros.data.scene import Scene
from gem_occ_ros.data.targets import DepthView
from gem_occ_ros.errors import GemOccError, InputError
from gem_occ_ros.eval.baselines import GemOccMapper, make_method
from gem_occ_ros.eval.ground_truth import EvalScene, eval_scene
from gem_occ_ros.eval.metrics import query_grid, score_grid
from gem_occ_ros.eval.online import OnlineEvaluator, within_range
from gem_occ_ros.eval.peers import PeerUnavailableError, make_peer
from gem_occ_ros.eval.peers.base import FrameMapper
from gem_occ_ros.types import MapSource, Observation, ObservationGroup, QueryResult

__all__ = ["NOISE", "PointSource", "SequenceSpec", "make_mapper", "render", "run_sequence"]

NOISE: dict[str, NoiseConfig] = {
    "clean": NoiseConfig(),
    # Kinect-like depth noise, 15 % of each image in wrongly labelled blobs, 1 cm / 0.3 deg pose noise.
    "noisy": NoiseConfig(depth_a=0.0012, depth_b=0.0019, label_flip=0.15, pose_trans=0.01, pose_rot_deg=0.3),
    "labels20": NoiseConfig(label_flip=0.20),
}
"""Noise presets of the benchmarks (the simulator's own levels are ``data.noise.NOISE_LEVELS``)."""

PEER_KEYS = ("octomap", "open3d_tsdf")


@dataclass(frozen=True)
class SequenceSpec:
    """One simulated sequence: scene kind and seed, frames, image size, noise preset, building size."""

    scene: str
    seed: int
    frames: int
    width: int = 160
    height: int = 120
    noise: str = "clean"
    rooms_per_side: int | None = None

    @property
    def key(self) -> str:
        """A short unique name."""
        size = f"-r{self.rooms_per_side}" if self.rooms_per_side else ""
        return f"{self.scene}{size}-s{self.seed}-{self.noise}-{self.frames}f-{self.width}x{self.height}"


def render(spec: SequenceSpec) -> tuple[Scene, list[list[Observation]], list[list[DepthView]]]:
    """(scene, the observations of each viewpoint, the clean posed depth of each viewpoint's cameras, with depth
    beyond the mappers' ``max_range`` invalid)."""
    from gem_occ_ros.data.sim import iter_frames, make_scene

    if spec.noise not in NOISE:
        raise InputError(f"noise {spec.noise!r}: one of {sorted(NOISE)}")
    if spec.scene == "building":
        scene = make_scene("building", spec.seed, rooms_per_side=spec.rooms_per_side)
    else:
        scene = make_scene(spec.scene, spec.seed)
    views: list[list[Observation]] = []
    clean: list[list[DepthView]] = []
    max_range = MapperConfig().mapper.max_range
    for f in iter_frames(
        scene, spec.seed, frames=spec.frames, width=spec.width, height=spec.height, noise=NOISE[spec.noise]
    ):
        o = f.observation
        views.append(list(o) if isinstance(o, ObservationGroup) else [o])
        # The target sees what the mappers may integrate: every mapper drops depth beyond max_range.
        clean.append([(K, T, within_range(d, max_range).astype(np.float32)) for K, T, d, _ in f.clean])
    return scene, views, clean


class PointSource:
    """A :class:`FrameMapper` read as a map source: dense boxes answered by point queries at cell centres."""

    def __init__(self, mapper: FrameMapper) -> None:
        self.mapper = mapper

    def bounds(self, *, sigmas: float = 1.0) -> tuple[np.ndarray, np.ndarray] | None:
        """Not tracked: the benchmark always passes its own grid."""
        del sigmas
        return None

    def query_box(
        self, bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float
    ) -> tuple[tuple[int, int, int], QueryResult]:
        """Answers at the cell centres of the box, flat order (i * ny + j) * nz + k."""
        lo = np.asarray(bbox_min, dtype=np.float64)
        n = np.maximum(np.rint((np.asarray(bbox_max, dtype=np.float64) - lo) / resolution).astype(int), 1)
        shape = (int(n[0]), int(n[1]), int(n[2]))
        answers: list[QueryResult] = []
        plane = np.stack(np.meshgrid(np.arange(n[1]), np.arange(n[2]), indexing="ij"), -1).reshape(-1, 2)
        for i in range(shape[0]):
            idx = np.column_stack([np.full(len(plane), i), plane])
            answers.append(self.mapper.query(lo + (idx + 0.5) * resolution))
        return shape, QueryResult(
            state=np.concatenate([a.state for a in answers]),
            label=np.concatenate([a.label for a in answers]),
            p_occ=np.concatenate([a.p_occ for a in answers]),
            label_prob=np.concatenate([a.label_prob for a in answers]),
        )


def make_mapper(key: str) -> FrameMapper:
    """A method (:func:`~gem_occ_ros.eval.baselines.make_method` keys) or a peer (``octomap``, ``open3d_tsdf``)."""
    if key in PEER_KEYS:
        return make_peer(key)
    return make_method(key)


def _run_method(
    m: FrameMapper, views: list[list[Observation]], clean: list[list[DepthView]], escene: EvalScene, checkpoints: int
) -> dict[str, Any]:
    """Integrate the sequence into ``m`` and score it (online checkpoints, then the final map)."""
    grid = escene.grid
    # Each mapper answers the evaluation's cells as it is built to: GEM-Occ by its own box query (a cell answers
    # for its volume), the voxel maps by point queries at cell centres (their voxels are the cells).
    src: MapSource = m.mapper if isinstance(m, GemOccMapper) else PointSource(m)
    ev = OnlineEvaluator(escene, len(views), checkpoints=checkpoints)
    mb: list[dict[str, float]] = []
    for i, (v, c) in enumerate(zip(views, clean)):
        m.integrate(v)
        ev.observe(i, c)
        if ev.due(i):
            ev.checkpoint(src, i)
            mb.append({"frame": i + 1, "mb": m.memory_bytes() / 1e6})
    online = ev.finish()
    target = ev.target()
    st, lab = query_grid(src, grid)
    res: dict[str, Any] = score_grid(st, lab, target.labels()).to_dict()
    ms = np.asarray(getattr(m, "insert_ms", []), dtype=np.float64)
    res.update(online.to_dict())
    res.update(
        name=m.name,
        ms_per_frame=float(np.median(ms[len(ms) // 5 :])) if len(ms) else float("nan"),
        ms_curve=[float(x) for x in ms],
        memory_mb=m.memory_bytes() / 1e6,
        memory_curve=mb,
    )
    return res


def run_sequence(
    spec: SequenceSpec, methods: list[str], *, checkpoints: int = 4, resolution: float = 0.05
) -> dict[str, Any]:
    """Render ``spec``, run each method on it and score it; a missing peer is reported as skipped."""
    t0 = time.perf_counter()
    scene, views, clean = render(spec)
    lo, hi = scene.bounds()
    grid = GridSpec.covering(lo, hi, resolution)
    escene = eval_scene(scene, grid)
    out: dict[str, Any] = {
        "spec": asdict(spec),
        "key": spec.key,
        "grid": grid.to_dict(),
        "grid_m3": float(np.prod(grid.extent)),
        "methods": {},
        "skipped": {},
        "failed": {},
    }
    for key in methods:
        try:
            m = make_mapper(key)
        except PeerUnavailableError as exc:
            out["skipped"][key] = str(exc)
            continue
        try:
            out["methods"][key] = _run_method(m, views, clean, escene, checkpoints)
        except GemOccError as exc:
            # One mapper refusing the frames must not cost the other mappers' results: report it, go on.
            out["failed"][key] = f"{type(exc).__name__}: {exc}"
    out["seconds"] = time.perf_counter() - t0
    return dict(json_safe(out))
