"""Maps of real recordings without labels, scored by held-out depth consistency (no ground-truth scene needed).

Protocol on the 7-Scenes frames of ``../shared/realdata/tsdf-fusion-python_7scenes`` (190 frames sorted by
number): the frames at even positions (95, 640x480, no semantic image) are integrated; 12 frames at odd
positions 1, 17, ..., 177 are held out; 1000 pixel rays per held-out frame (seed 0) are marched at 1 cm up
to 4 m, and each ray's first OCCUPIED sample is compared with the measured depth
(:func:`~gem_occ_ros.data.depth_consistency.depth_consistency`): share of rays within 5 cm, median error of
the hits. Every mapper sees the same frames; Hz and MB are reported beside the figures.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np

from gem_occ_ros.bench.sequences import make_mapper
from gem_occ_ros.data.depth_consistency import depth_consistency
from gem_occ_ros.data.metrics import json_safe
from gem_occ_ros.errors import DataError
from gem_occ_ros.eval.peers import PeerUnavailableError
from gem_occ_ros.types import Observation

__all__ = ["HELD_OUT", "SEVEN_SCENES", "seven_scenes", "split_frames"]

SEVEN_SCENES = "tsdf-fusion-python_7scenes/data"
"""The 7-Scenes frames, relative to the real-data folder."""
HELD_OUT = 12
TOLERANCE = 0.05


def split_frames(frames: list[Observation], *, held_out: int = HELD_OUT) -> tuple[list[Observation], list[Observation]]:
    """(integrated: even positions, held out: ``held_out`` frames at odd positions 1, 17, 33, ...)."""
    return frames[0::2], [frames[i] for i in range(1, len(frames), 16)][:held_out]


def seven_scenes(
    realdata: str | Path,
    methods: list[str],
    *,
    limit: int | None = None,
    rays_per_frame: int = 1000,
) -> dict[str, Any]:
    """Depth consistency, Hz and MB of each method on 7-Scenes; ``{"skipped": reason}`` when the data is absent.

    Args:
        realdata: The real-data folder (``../shared/realdata`` from the repository).
        methods: Method and peer keys (see :func:`~gem_occ_ros.bench.sequences.make_mapper`).
        limit: Read only the first ``limit`` frames (a quick run).
        rays_per_frame: Rays per held-out frame.
    """
    from gem_occ_ros.data.rgbd import read_7scenes

    folder = Path(realdata) / SEVEN_SCENES
    if not folder.is_dir():
        return {"skipped": f"{folder} not found (the 7-Scenes frames of the real-data folder)"}
    try:
        frames = list(read_7scenes(folder, limit=limit))
    except DataError as exc:
        return {"skipped": f"{folder}: {exc}"}
    train, held = split_frames(frames)
    out: dict[str, Any] = {
        "data": str(Path(realdata).name + "/" + SEVEN_SCENES),
        "integrated": len(train),
        "held_out": len(held),
        "size": f"{train[0].depth.shape[1]}x{train[0].depth.shape[0]}" if train and train[0].depth is not None else "",
        "rays_per_frame": rays_per_frame,
        "tolerance": TOLERANCE,
        "methods": {},
        "skipped_methods": {},
    }
    for key in methods:
        try:
            m = make_mapper(key)
        except PeerUnavailableError as exc:
            out["skipped_methods"][key] = str(exc)
            continue
        t0 = time.perf_counter()
        for o in train:
            m.integrate([o])
        wall = (time.perf_counter() - t0) / max(1, len(train)) * 1e3
        ms = np.asarray(getattr(m, "insert_ms", []), dtype=np.float64)
        dc = depth_consistency(m, held, rays_per_frame=rays_per_frame, tolerance=TOLERANCE, seed=0)
        res: dict[str, Any] = dc.to_dict()
        per = float(np.median(ms)) if len(ms) else wall
        res.update(name=m.name, ms_per_frame=per, hz=1e3 / per if per > 0 else float("nan"))
        res.update(memory_mb=m.memory_bytes() / 1e6, wall_ms_per_frame=wall)
        out["methods"][key] = res
    return dict(json_safe(out))
