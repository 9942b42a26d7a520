"""Readers of posed RGB-D folders (7-Scenes / 3DMatch, Replica in NICE-SLAM layout, Occ-ScanNet pickles)
and their conversion into HIOcc sequences (``gem-occ convert KIND SRC OUT``).

Layouts:
    7scenes / 3dmatch: ``[seq-XX/]frame-XXXXXX.color.{png,jpg}``, ``frame-XXXXXX.depth.png`` (uint16 mm,
        0 and 65535 invalid), ``frame-XXXXXX.pose.txt`` (4x4 camera-to-world), ``camera-intrinsics.txt``
        (3x3 K) in the folder or a parent.
    replica (NICE-SLAM): ``results/frameNNNNNN.jpg``, ``results/depthNNNNNN.png`` (depth = value / 6553.5),
        ``traj.txt`` (one row-major 4x4 camera-to-world per line, OpenCV axes), ``cam_params.json``
        (in the folder or a parent; defaults to NICE-SLAM's Replica camera).
    occscannet: a folder of frame ``.pkl`` files (see :mod:`gem_occ_ros.data.safe_pickle`).
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterable, Iterator
from pathlib import Path

import numpy as np
from PIL import Image

from gem_occ_ros.data.safe_pickle import read_occscannet_frame
from gem_occ_ros.data.sequence import SequenceWriter, read_depth_png
from gem_occ_ros.data.targets import TargetSpec
from gem_occ_ros.errors import DataError, InputError
from gem_occ_ros.types import Observation, validate_pose

__all__ = ["CONVERTERS", "convert", "read_7scenes", "read_7scenes_files", "read_replica"]

REPLICA_DEPTH_SCALE = 6553.5
_REPLICA_CAMERA = {"w": 1200, "h": 680, "fx": 600.0, "fy": 600.0, "cx": 599.5, "cy": 339.5, "scale": 6553.5}


def _find_up(folder: Path, name: str, levels: int = 2) -> Path | None:
    for p in [folder, *list(folder.parents)[:levels]]:
        if (p / name).exists():
            return p / name
    return None


def _load_matrix(path: Path, shape: tuple[int, int]) -> np.ndarray:
    try:
        m = np.loadtxt(path, dtype=np.float64)
    except (OSError, ValueError) as exc:
        raise DataError(f"{path}: cannot read a matrix: {exc}") from exc
    if m.size != shape[0] * shape[1]:
        raise DataError(f"{path}: expected {shape[0]}x{shape[1]} numbers, got {m.size}")
    return m.reshape(shape)


def _rgb(path: Path) -> np.ndarray:
    try:
        with Image.open(path) as im:
            return np.asarray(im.convert("RGB")).copy()
    except OSError as exc:
        raise DataError(f"{path}: cannot read image: {exc}") from exc


def read_7scenes(folder: str | Path, *, stride: int = 1, limit: int | None = None) -> Iterator[Observation]:
    """Posed RGB-D frames of a 7-Scenes / 3DMatch folder, sorted by frame number (recursing into seq-XX)."""
    for obs, _color in read_7scenes_files(folder, stride=stride, limit=limit):
        yield obs


def read_7scenes_files(
    folder: str | Path, *, stride: int = 1, limit: int | None = None
) -> Iterator[tuple[Observation, Path]]:
    """The frames of :func:`read_7scenes`, each with the colour file it was decoded from (its encoded bytes)."""
    folder = Path(folder)
    poses = sorted(folder.rglob("frame-*.pose.txt"))
    if not poses:
        raise DataError(f"{folder}: no frame-XXXXXX.pose.txt files")
    kp = _find_up(poses[0].parent, "camera-intrinsics.txt")
    if kp is None:
        raise DataError(f"{folder}: camera-intrinsics.txt not found")
    K = _load_matrix(kp, (3, 3))
    n = 0
    for i, pp in enumerate(poses[::stride]):
        if limit is not None and n >= limit:
            return
        stem = pp.name[: -len(".pose.txt")]
        color = next(
            (pp.parent / f"{stem}.color.{e}" for e in ("png", "jpg") if (pp.parent / f"{stem}.color.{e}").exists()),
            None,
        )
        dpath = pp.parent / f"{stem}.depth.png"
        if color is None or not dpath.exists():
            raise DataError(f"{pp.parent}: {stem} lacks its color or depth image")
        T = _load_matrix(pp, (4, 4))
        if not np.all(np.isfinite(T)):
            continue  # 7-Scenes marks lost tracking with inf / nan poses
        m = re.search(r"(\d+)", stem)
        idx = int(m.group(1)) if m else i
        rgb = _rgb(color)
        depth = read_depth_png(dpath, invalid=(0, 65535))
        if depth.shape != rgb.shape[:2]:
            raise DataError(f"{dpath}: depth {depth.shape} and color {rgb.shape[:2]} sizes differ")
        yield Observation(stamp=idx / 30.0, rgb=rgb, K=K.copy(), T_world_cam=_orthonormalize(T), depth=depth), color
        n += 1


def _orthonormalize(T: np.ndarray) -> np.ndarray:
    """Project the rotation onto SO(3): text poses carry ~1e-7 rounding that strict checks reject."""
    U, _, Vt = np.linalg.svd(T[:3, :3])
    R = U @ Vt
    if np.linalg.det(R) < 0:
        U[:, -1] *= -1
        R = U @ Vt
    out = T.copy()
    out[:3, :3] = R
    out[3] = (0, 0, 0, 1)
    return validate_pose(out)


def read_replica(folder: str | Path, *, stride: int = 1, limit: int | None = None) -> Iterator[Observation]:
    """Frames of a Replica scene in NICE-SLAM layout (only frames whose images exist)."""
    folder = Path(folder)
    traj = folder / "traj.txt"
    if not traj.exists():
        raise DataError(f"{folder}: traj.txt not found")
    try:
        rows = np.loadtxt(traj, dtype=np.float64, ndmin=2)
    except (OSError, ValueError) as exc:
        raise DataError(f"{traj}: {exc}") from exc
    if rows.shape[1] != 16:
        raise DataError(f"{traj}: expected 16 numbers per line, got {rows.shape[1]}")
    cp = _find_up(folder, "cam_params.json")
    cam = dict(_REPLICA_CAMERA)
    if cp is not None:
        try:
            cam.update(json.loads(cp.read_text())["camera"])
        except (OSError, KeyError, json.JSONDecodeError) as exc:
            raise DataError(f"{cp}: {exc}") from exc
    K = np.array([[cam["fx"], 0, cam["cx"]], [0, cam["fy"], cam["cy"]], [0, 0, 1]], dtype=np.float64)
    res = folder / "results"
    n = 0
    for i in range(0, len(rows), stride):
        if limit is not None and n >= limit:
            return
        color = next((res / f"frame{i:06d}.{e}" for e in ("jpg", "png") if (res / f"frame{i:06d}.{e}").exists()), None)
        dpath = res / f"depth{i:06d}.png"
        if color is None or not dpath.exists():
            continue
        T = rows[i].reshape(4, 4)
        yield Observation(
            stamp=i / 30.0,
            rgb=_rgb(color),
            K=K.copy(),
            T_world_cam=_orthonormalize(T),
            depth=read_depth_png(dpath, scale=float(cam.get("scale", REPLICA_DEPTH_SCALE))),
        )
        n += 1


def _convert_frames(frames: Iterable[Observation], out: Path, kind: str, scene_id: str, overwrite: bool) -> int:
    n = 0
    with SequenceWriter(out, kind="perspective", scene_id=scene_id, source=kind, overwrite=overwrite) as w:
        w.meta["cameras"] = ["camera"]
        for o in frames:
            w.add(o)
            n += 1
    if n == 0:
        raise DataError(f"no frames converted into {out}")
    return n


def _convert_occscannet(src: Path, out: Path, overwrite: bool, transpose: str) -> int:
    pkls = sorted(src.rglob("*.pkl")) if src.is_dir() else [src]
    if not pkls:
        raise DataError(f"{src}: no .pkl files")
    spec = TargetSpec((60, 60, 36), 0.08, ahead=0.0, below=0.0)
    n = 0
    with SequenceWriter(
        out, kind="perspective", scene_id=src.stem, source="occscannet", target_spec=spec, overwrite=overwrite
    ) as w:
        w.meta["cameras"] = ["camera"]
        w.meta["target"]["placement"] = "voxel_origin from the source pickle"
        for i, p in enumerate(pkls):
            f = read_occscannet_frame(p, transpose=transpose)
            if f.rgb is None:
                raise DataError(f"{p}: the frame's image is missing (it must sit next to the pickle)")
            o = Observation(stamp=i / 30.0, rgb=f.rgb, K=f.K, T_world_cam=_orthonormalize(f.T_world_cam), depth=f.depth)
            w.add(o.validate(), target=f.target)
            n += 1
    return n


CONVERTERS = ("7scenes", "3dmatch", "replica", "occscannet")


def convert(
    kind: str,
    src: str | Path,
    out: str | Path,
    *,
    stride: int = 1,
    limit: int | None = None,
    overwrite: bool = False,
    transpose: str = "none",
) -> int:
    """Convert real data into a HIOcc sequence (without targets, except Occ-ScanNet's own).

    Args:
        kind: One of :data:`CONVERTERS`.
        src: Source folder.
        out: Output sequence folder.
        stride: Keep every n-th frame.
        limit: Stop after this many frames.
        overwrite: Write into a non-empty folder.
        transpose: Occ-ScanNet target order (``none``, ``102``, ``auto``).

    Returns:
        Number of frames written.
    """
    src, out = Path(src), Path(out)
    if not src.exists():
        raise InputError(f"{src}: does not exist")
    if kind in ("7scenes", "3dmatch"):
        return _convert_frames(read_7scenes(src, stride=stride, limit=limit), out, kind, src.name, overwrite)
    if kind == "replica":
        return _convert_frames(read_replica(src, stride=stride, limit=limit), out, kind, src.name, overwrite)
    if kind == "occscannet":
        return _convert_occscannet(src, out, overwrite, transpose)
    raise InputError(f"unknown source kind {kind!r}; expected one of {', '.join(CONVERTERS)}")
