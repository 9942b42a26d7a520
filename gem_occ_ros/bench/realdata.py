"""Maps of real recordings without labels, scored by held-out depth consistency (no ground-truth scene needed).

Protocol on the 7-Scenes frames of ``tsdf-fusion-python_7scenes`` in the real-data folder (190 frames sorted by
number): the frames at even positions (95, 640x480, no semantic image) are integrated; 12 frames at odd
positions 1, 17, ..., 177 are held out; 1000 pixel rays per held-out frame (seed 0) are marched at 1 cm up
to 4 m, and each ray's first OCCUPIED sample is compared with the measured depth
(:func:`~gem_occ_ros.data.depth_consistency.depth_consistency`): share of rays within 5 cm, median error of
the hits. Every mapper sees the same frames; Hz and MB are reported beside the figures. The few SUN3D and
Replica frames of ``nvblox_testdata`` get the same protocol with one frame held out (:func:`few_frame_sets`).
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

__all__ = [
    "HELD_OUT",
    "NVBLOX",
    "SEVEN_SCENES",
    "few_frame_sets",
    "held_out_consistency",
    "seven_scenes",
    "split_frames",
]

SEVEN_SCENES = "tsdf-fusion-python_7scenes/data"
"""The 7-Scenes frames, relative to the real-data folder."""
NVBLOX = "nvblox_testdata/nvblox/tests/data"
"""nvblox's test frames (SUN3D, Replica), relative to the real-data folder."""
HELD_OUT = 12
TOLERANCE = 0.05


def split_frames(frames: list[Observation], *, held_out: int = HELD_OUT) -> tuple[list[Observation], list[Observation]]:
    """(integrated: even positions, held out: ``held_out`` frames at odd positions 1, 17, 33, ...)."""
    return frames[0::2], [frames[i] for i in range(1, len(frames), 16)][:held_out]


def held_out_consistency(
    train: list[Observation], held: list[Observation], methods: list[str], *, rays_per_frame: int = 1000
) -> dict[str, Any]:
    """Integrate ``train`` into each method, score it on ``held``; ``{"methods", "skipped_methods"}``."""
    out: dict[str, Any] = {"methods": {}, "skipped_methods": {}}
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
    return out


def _describe(name: str, train: list[Observation], held: list[Observation], rays: int) -> dict[str, Any]:
    d = train[0].depth if train else None
    return {
        "data": name,
        "integrated": len(train),
        "held_out": len(held),
        "size": f"{d.shape[1]}x{d.shape[0]}" if d is not None else "",
        "rays_per_frame": rays,
        "tolerance": TOLERANCE,
    }


def seven_scenes(
    realdata: str | Path,
    methods: list[str],
    *,
    limit: int | None = None,
    rays_per_frame: int = 1000,
) -> dict[str, Any]:
    """Depth consistency, Hz and MB of each method on 7-Scenes; ``{"skipped": reason}`` when the data is absent.

    Args:
        realdata: The real-data folder (the one the tests' ``realdata`` fixture finds).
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
    out = _describe("7-Scenes (" + SEVEN_SCENES + ")", train, held, rays_per_frame)
    out.update(held_out_consistency(train, held, methods, rays_per_frame=rays_per_frame))
    return dict(json_safe(out))


def few_frame_sets(realdata: str | Path, methods: list[str], *, rays_per_frame: int = 1000) -> list[dict[str, Any]]:
    """The same protocol on the few SUN3D and Replica frames of ``nvblox_testdata``: frame 1 held out, the
    others integrated (SUN3D: frames 0, 2, 116, 422 of mit_76_studyroom; Replica office0: frames 0, 2, 3)."""
    from gem_occ_ros.data.rgbd import read_7scenes, read_replica

    base = Path(realdata) / NVBLOX
    sets = [
        ("SUN3D mit_76_studyroom (3DMatch)", base / "3dmatch", read_7scenes),
        ("Replica office0", base / "replica/office0", read_replica),
    ]
    out: list[dict[str, Any]] = []
    for name, folder, reader in sets:
        if not folder.is_dir():
            out.append({"data": name, "skipped": f"{folder} not found"})
            continue
        try:
            frames = list(reader(folder))
        except DataError as exc:
            out.append({"data": name, "skipped": f"{folder}: {exc}"})
            continue
        train, held = [f for i, f in enumerate(frames) if i != 1], frames[1:2]
        res = _describe(name, train, held, rays_per_frame)
        res.update(held_out_consistency(train, held, methods, rays_per_frame=rays_per_frame))
        out.append(dict(json_safe(res)))
    return out
