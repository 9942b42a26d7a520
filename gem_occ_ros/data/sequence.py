"""The HIOcc sequence format on disk: reader (:class:`HIOccSequence`) and writer (:class:`SequenceWriter`).

See ``docs/hiocc_format.md``. A sequence is a folder::

    meta.json                      format, kind, scene id, label set, conventions, cameras, frame list
    rgb/000000.png                 perspective view (pano: rgb/000000_front.png ... one per sub-camera)
    depth/000000.png               uint16 millimetres, 0 = invalid
    semantic/000000.png            uint8 labels (optional)
    targets/000000.npz             sparse [i, j, k, l] target + visibility / validity masks (optional)
    scene_gt.npz                   scene-level semantic voxels + room ids (optional)
    meta.json "eval_grid"          the evaluation grid (origin, voxel_size, shape; optional)
    scene.json                     procedural scene description (simulator only; exact GT at any resolution)
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from PIL import Image

from gem_occ_ros.data.grid import GridSpec, SceneGT
from gem_occ_ros.data.scene import Scene
from gem_occ_ros.data.targets import Target, TargetSpec
from gem_occ_ros.errors import DataError, InputError
from gem_occ_ros.labels import LABEL_NAMES
from gem_occ_ros.types import Observation, ObservationGroup

__all__ = [
    "DEPTH_SCALE",
    "EVAL_VOXEL",
    "FORMAT_VERSION",
    "HIOccSequence",
    "SequenceWriter",
    "Viewpoint",
    "read_depth_png",
    "write_depth_png",
]

FORMAT_VERSION = 1
DEPTH_SCALE = 1000.0
"""Depth PNG units per metre (millimetres)."""
EVAL_VOXEL = 0.05
"""Voxel size (m) of the evaluation grid of a sequence that does not store one."""

CONVENTIONS = {
    "pose": "T_world_cam: 4x4 camera-to-world, camera = OpenCV optical frame (x right, y down, z forward)",
    "world": "metres; simulator worlds are z-up; converted real data keep their source world frame",
    "intrinsics": "3x3 pinhole K, pixel centres at integer coordinates",
    "depth": "uint16 PNG, millimetres along the optical axis, 0 = invalid",
    "semantic": "uint8 PNG, 0 empty, 1..11 classes, 255 unknown (label table in docs/interfaces.md)",
    "grid": "world-axis aligned; voxel (i,j,k) centre = origin + (i+0.5, j+0.5, k+0.5) * voxel_size; arrays [i,j,k]",
    "target": "occupied [i,j,k,l] uint16; visible/valid masks bit-packed (np.packbits of C-order ravel)",
}


def write_depth_png(path: str | Path, depth_m: np.ndarray) -> None:
    """Write metres as a uint16 millimetre PNG (invalid / out of range -> 0)."""
    d = np.asarray(depth_m, dtype=np.float64)
    mm = np.where(np.isfinite(d) & (d > 0), np.round(d * DEPTH_SCALE), 0)
    mm = np.where(mm > 65534, 0, mm).astype(np.uint16)
    Image.fromarray(mm).save(path, compress_level=1)


def read_depth_png(path: str | Path, *, scale: float = DEPTH_SCALE, invalid: tuple[int, ...] = (0,)) -> np.ndarray:
    """Read a 16-bit depth PNG as float32 metres; values in ``invalid`` become 0."""
    try:
        with Image.open(path) as im:
            raw = np.asarray(im)
    except OSError as exc:
        raise DataError(f"{path}: cannot read depth image: {exc}") from exc
    if raw.ndim != 2:
        raise DataError(f"{path}: depth image must have one channel, got shape {raw.shape}")
    raw = raw.astype(np.int64)
    bad = np.isin(raw, invalid)
    d = (raw / scale).astype(np.float32)
    d[bad] = 0.0
    return d


def _read_png(path: Path, *, mode: str | None = None) -> np.ndarray:
    try:
        with Image.open(path) as f:
            im: Image.Image = f
            if mode and im.mode != mode:
                im = im.convert(mode)
            return np.asarray(im).copy()
    except OSError as exc:
        raise DataError(f"{path}: cannot read image: {exc}") from exc


@dataclass
class Viewpoint:
    """One sample of a sequence: a perspective frame or a panorama, with its target.

    Attributes:
        index: Position in the sequence.
        stamp: Time (s).
        observation: :class:`Observation` (perspective) or :class:`ObservationGroup` (panorama), depth in
            metres and semantic labels when present.
        target: The viewpoint's target, or None.
    """

    index: int
    stamp: float
    observation: Observation | ObservationGroup
    target: Target | None = None


class HIOccSequence:
    """A HIOcc sequence folder opened for reading.

    Use :meth:`open`. ``len(seq)`` viewpoints; ``seq[i]`` or iteration yields :class:`Viewpoint`.
    """

    def __init__(self, root: Path, meta: dict) -> None:
        self.root = root
        self.meta = meta
        self._frames = meta["frames"]

    @classmethod
    def open(cls, path: str | Path) -> HIOccSequence:
        """Open a sequence folder; raise DataError when it is not a readable HIOcc sequence."""
        root = Path(path)
        mp = root / "meta.json"
        try:
            meta = json.loads(mp.read_text())
        except FileNotFoundError as exc:
            raise DataError(f"{root}: not a HIOcc sequence (no meta.json)") from exc
        except (OSError, json.JSONDecodeError) as exc:
            raise DataError(f"{mp}: cannot read: {exc}") from exc
        if meta.get("format") != "hiocc":
            raise DataError(f"{mp}: 'format' is {meta.get('format')!r}, expected 'hiocc'")
        if int(meta.get("version", 0)) > FORMAT_VERSION:
            raise DataError(f"{mp}: format version {meta.get('version')} is newer than supported {FORMAT_VERSION}")
        if meta.get("kind") not in ("perspective", "panoramic"):
            raise DataError(f"{mp}: 'kind' must be perspective or panoramic, got {meta.get('kind')!r}")
        if not isinstance(meta.get("frames"), list):
            raise DataError(f"{mp}: 'frames' list missing")
        return cls(root, meta)

    @property
    def kind(self) -> str:
        """``perspective`` or ``panoramic``."""
        return self.meta["kind"]

    @property
    def scene_id(self) -> str:
        """Scene identifier."""
        return str(self.meta.get("scene_id", ""))

    @property
    def camera_names(self) -> list[str]:
        """Camera (namespace) names of a viewpoint, in order."""
        return [c["name"] for c in self._frames[0]["cameras"]] if self._frames else []

    def __len__(self) -> int:
        return len(self._frames)

    def __getitem__(self, i: int) -> Viewpoint:
        return self.viewpoint(i)

    def __iter__(self) -> Iterator[Viewpoint]:
        return self.viewpoints()

    def viewpoints(self, *, targets: bool = True) -> Iterator[Viewpoint]:
        """Iterate the viewpoints in order (``targets=False`` skips reading targets)."""
        for i in range(len(self)):
            yield self.viewpoint(i, target=targets)

    def poses(self) -> np.ndarray:
        """(N, 4, 4) pose of each viewpoint's first camera (no image reads)."""
        return np.array([f["cameras"][0]["T_world_cam"] for f in self._frames], dtype=np.float64)

    def viewpoint(self, i: int, *, target: bool = True) -> Viewpoint:
        """Read viewpoint ``i``."""
        if not -len(self) <= i < len(self):
            raise IndexError(i)
        f = self._frames[i]
        stamp = float(f.get("stamp", i))
        obs = []
        try:
            for cam in f["cameras"]:
                rgb = _read_png(self.root / cam["rgb"], mode="RGB")
                depth = read_depth_png(self.root / cam["depth"]) if cam.get("depth") else None
                sem = _read_png(self.root / cam["semantic"], mode="L") if cam.get("semantic") else None
                o = Observation(
                    stamp=stamp,
                    rgb=rgb,
                    K=np.asarray(cam["K"], dtype=np.float64),
                    T_world_cam=np.asarray(cam["T_world_cam"], dtype=np.float64),
                    depth=depth,
                    semantic=sem,
                    camera=cam["name"],
                )
                obs.append(o.validate())
        except (KeyError, TypeError) as exc:
            raise DataError(f"{self.root}: frame {i} entry is malformed: {exc}") from exc
        except InputError as exc:
            raise DataError(f"{self.root}: frame {i}: {exc}") from exc
        observation: Observation | ObservationGroup = obs[0] if self.kind == "perspective" else ObservationGroup(obs)
        tgt = None
        if target and f.get("target"):
            tgt = Target.load(self.root / f["target"])
        return Viewpoint(i, stamp, observation, tgt)

    # ------------------------------------------------------------------ scene level
    def has_scene_gt(self) -> bool:
        """Whether scene-level ground truth is stored."""
        return bool(self.meta.get("scene_gt")) or bool(self.meta.get("scene"))

    def scene(self) -> Scene | None:
        """The procedural scene description (simulated sequences), else None."""
        if not self.meta.get("scene"):
            return None
        return Scene.load(self.root / self.meta["scene"])

    def scene_gt(self, voxel_size: float | None = None) -> SceneGT:
        """Scene-level ground truth (semantic voxels + room ids).

        Args:
            voxel_size: None for the stored grid; otherwise the resolution wanted. Simulated sequences are
                re-voxelised exactly from ``scene.json``; stored grids are majority-vote downsampled by an
                integer factor.
        """
        scene = self.scene() if voxel_size is not None else None
        if voxel_size is not None and scene is not None:
            return scene.voxelize(voxel_size)
        if not self.meta.get("scene_gt"):
            raise DataError(f"{self.root}: sequence has no scene-level ground truth")
        gt = SceneGT.load(self.root / self.meta["scene_gt"])
        if voxel_size is None:
            return gt
        factor = voxel_size / gt.grid.voxel_size
        f = round(factor)
        if f < 1 or abs(factor - f) > 1e-6:
            raise DataError(f"stored scene GT at {gt.grid.voxel_size} m cannot give {voxel_size} m")
        return gt.downsample(f)

    def eval_grid(self) -> GridSpec:
        """The grid maps of this sequence are scored on (``docs/evaluation.md``).

        ``meta.json``'s ``eval_grid`` when present; else the stored scene ground truth's grid; else the
        scene's bounds at 0.05 m.

        Raises:
            DataError: the sequence has neither an evaluation grid nor scene ground truth.
        """
        for key in ("eval_grid", "scene_gt_grid"):
            if self.meta.get(key):
                return GridSpec.from_dict(self.meta[key])
        if self.meta.get("scene_gt"):
            return SceneGT.load(self.root / self.meta["scene_gt"]).grid
        scene = self.scene()
        if scene is None:
            raise DataError(f"{self.root}: sequence has no evaluation grid and no scene ground truth")
        return scene.voxelize(EVAL_VOXEL).grid

    @property
    def rooms(self) -> list[dict]:
        """Room records (id, kind, floor, lo, hi, name) when known."""
        return list(self.meta.get("rooms", []))

    @property
    def doorways(self) -> list[dict]:
        """Doorway records (center, rooms (a, b), width, height, normal_axis) when known."""
        return list(self.meta.get("doorways", []))


class SequenceWriter:
    """Writes a HIOcc sequence folder; :meth:`close` (or the context manager) writes ``meta.json``.

    Args:
        path: Output folder (created; must be empty or absent unless ``overwrite``).
        kind: ``perspective`` or ``panoramic``.
        scene_id: Scene identifier.
        source: Where the data came from (``sim``, ``7scenes``, ``replica`` ...).
        target_spec: Target volume spec when targets are written.
        extra: More metadata merged into ``meta.json``.
        overwrite: Allow writing into a non-empty folder.
    """

    def __init__(
        self,
        path: str | Path,
        *,
        kind: str,
        scene_id: str,
        source: str = "sim",
        target_spec: TargetSpec | None = None,
        extra: dict | None = None,
        overwrite: bool = False,
    ) -> None:
        if kind not in ("perspective", "panoramic"):
            raise InputError(f"kind must be perspective or panoramic, got {kind!r}")
        self.root = Path(path)
        if self.root.exists() and any(self.root.iterdir()) and not overwrite:
            raise InputError(f"{self.root}: output folder exists and is not empty")
        for sub in ("rgb", "depth", "semantic", "targets"):
            (self.root / sub).mkdir(parents=True, exist_ok=True)
        self.meta: dict = {
            "format": "hiocc",
            "version": FORMAT_VERSION,
            "kind": kind,
            "scene_id": scene_id,
            "source": source,
            "camera_model": "pinhole",
            "depth_scale": DEPTH_SCALE,
            "label_set": {"name": "occ-scannet-11", "labels": {str(k): v for k, v in LABEL_NAMES.items()}},
            "conventions": CONVENTIONS,
            "target": target_spec.to_dict() if target_spec else None,
            "scene_gt": None,
            "scene": None,
            "frames": [],
        }
        if extra:
            self.meta.update(extra)
        self._closed = False

    def __enter__(self) -> SequenceWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def add(self, observation: Observation | ObservationGroup, *, target: Target | None = None) -> int:
        """Append a viewpoint; returns its index."""
        i = len(self.meta["frames"])
        group = list(observation) if isinstance(observation, ObservationGroup) else [observation]
        if self.meta["kind"] == "perspective" and len(group) != 1:
            raise InputError("a perspective sequence takes single observations")
        cams = []
        for o in group:
            suffix = "" if self.meta["kind"] == "perspective" else f"_{o.camera}"
            name = f"{i:06d}{suffix}.png"
            Image.fromarray(np.asarray(o.rgb, dtype=np.uint8)).save(self.root / "rgb" / name, compress_level=1)
            entry = {
                "name": o.camera,
                "width": int(o.rgb.shape[1]),
                "height": int(o.rgb.shape[0]),
                "K": np.asarray(o.K, dtype=np.float64).tolist(),
                "T_world_cam": np.asarray(o.T_world_cam, dtype=np.float64).tolist(),
                "rgb": f"rgb/{name}",
                "depth": None,
                "semantic": None,
            }
            if o.depth is not None:
                write_depth_png(self.root / "depth" / name, o.depth)
                entry["depth"] = f"depth/{name}"
            if o.semantic is not None:
                Image.fromarray(np.asarray(o.semantic, dtype=np.uint8)).save(
                    self.root / "semantic" / name, compress_level=1
                )
                entry["semantic"] = f"semantic/{name}"
            cams.append(entry)
        frame = {"index": i, "stamp": float(group[0].stamp), "cameras": cams, "target": None}
        if target is not None:
            tp = f"targets/{i:06d}.npz"
            target.save(self.root / tp)
            frame["target"] = tp
        self.meta["frames"].append(frame)
        return i

    def set_scene(self, scene: Scene) -> None:
        """Store the procedural scene (exact GT at any resolution) and its rooms / doorways."""
        scene.save(self.root / "scene.json")
        self.meta["scene"] = "scene.json"
        d = scene.to_dict()
        self.meta["rooms"] = d["rooms"]
        self.meta["doorways"] = d["doorways"]
        self.meta["floors"] = scene.floors

    def set_scene_gt(self, gt: SceneGT) -> None:
        """Store scene-level ground truth."""
        gt.save(self.root / "scene_gt.npz")
        self.meta["scene_gt"] = "scene_gt.npz"
        self.meta["scene_gt_grid"] = gt.grid.to_dict()

    def set_eval_grid(self, grid: GridSpec) -> None:
        """Store the grid maps of this sequence are scored on."""
        self.meta["eval_grid"] = grid.to_dict()

    def close(self) -> None:
        """Write ``meta.json`` (atomically)."""
        if self._closed:
            return
        tmp = self.root / "meta.json.tmp"
        tmp.write_text(json.dumps(self.meta, indent=1))
        os.replace(tmp, self.root / "meta.json")
        self._closed = True
