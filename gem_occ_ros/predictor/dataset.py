"""Training frames: loading HIOcc sequences at the network resolution, synthetic frames, augmentation."""

from __future__ import annotations

from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.nn.functional as F  # noqa: N812 - the torch idiom
from PIL import Image

from gem_occ_ros.errors import DataError
from gem_occ_ros.labels import CLASS_COLORS, NUM_CLASSES
from gem_occ_ros.types import Observation

__all__ = [
    "FrameSet",
    "augment_batch",
    "find_sequences",
    "frame_from_observation",
    "iter_observations",
    "load_sequences",
    "synthetic_frames",
]


@dataclass
class FrameSet:
    """Frames in memory at one resolution.

    Attributes:
        rgb: (N, H, W, 3) uint8.
        depth: (N, H, W) float32 metres, 0 invalid.
        semantic: (N, H, W) uint8 labels (255 where unknown).
        fx_norm: (N,) float32 focal length over image width, fx / W.
        sources: Where each frame came from ("seq_dir#index").
    """

    rgb: np.ndarray
    depth: np.ndarray
    semantic: np.ndarray
    fx_norm: np.ndarray
    sources: list[str] = field(default_factory=list)

    def __len__(self) -> int:
        return int(self.rgb.shape[0])

    @property
    def size(self) -> tuple[int, int]:
        """(width, height)."""
        return int(self.rgb.shape[2]), int(self.rgb.shape[1])

    def subset(self, idx: Sequence[int] | np.ndarray) -> FrameSet:
        idx = np.asarray(idx, dtype=np.intp)
        return FrameSet(
            self.rgb[idx], self.depth[idx], self.semantic[idx], self.fx_norm[idx], [self.sources[i] for i in idx]
        )

    def class_counts(self) -> np.ndarray:
        """Pixel count of each class 1..11."""
        return np.bincount(self.semantic.ravel(), minlength=256)[1 : NUM_CLASSES + 1].astype(np.int64)

    @staticmethod
    def concat(sets: Sequence[FrameSet]) -> FrameSet:
        if not sets:
            raise DataError("no frames")
        return FrameSet(
            np.concatenate([s.rgb for s in sets]),
            np.concatenate([s.depth for s in sets]),
            np.concatenate([s.semantic for s in sets]),
            np.concatenate([s.fx_norm for s in sets]),
            [x for s in sets for x in s.sources],
        )


def _nearest(a: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """Nearest-neighbour resize (w, h) by sampling pixel centres (no label / depth mixing)."""
    h, w = a.shape[:2]
    nw, nh = size
    rows = np.minimum(((np.arange(nh) + 0.5) * h / nh).astype(np.intp), h - 1)
    cols = np.minimum(((np.arange(nw) + 0.5) * w / nw).astype(np.intp), w - 1)
    return a[rows][:, cols]


def frame_from_observation(
    obs: Observation, size: tuple[int, int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.float32]:
    """(rgb, depth, semantic, fx_norm) of one observation at ``size`` = (width, height)."""
    h, w = obs.shape
    rgb = obs.rgb if (w, h) == size else np.asarray(Image.fromarray(obs.rgb).resize(size, Image.Resampling.BILINEAR))
    depth = np.zeros((h, w), np.float32) if obs.depth is None else np.asarray(obs.depth, dtype=np.float32)
    depth = np.where(np.isfinite(depth) & (depth > 0), depth, 0.0).astype(np.float32)
    sem = np.full((h, w), 255, np.uint8) if obs.semantic is None else np.asarray(obs.semantic, dtype=np.uint8)
    return rgb, _nearest(depth, size), _nearest(sem, size), np.float32(obs.K[0, 0] / w)


def find_sequences(dirs: Iterable[str | Path]) -> list[Path]:
    """The HIOcc sequences named by ``dirs``: each is a sequence, or a folder of sequences (one level)."""
    from gem_occ_ros.data.sequence import HIOccSequence  # the data layer; imported only when needed

    seqs: list[Path] = []
    for d in dirs:
        d = Path(d)
        if not d.is_dir():
            raise DataError(f"{d}: not a directory")
        try:
            HIOccSequence.open(d)
            seqs.append(d)
        except DataError:
            subs = sorted(p for p in d.iterdir() if p.is_dir())
            if not subs:
                raise
            for p in subs:
                HIOccSequence.open(p)  # a folder of sequences holds only sequences: fail loudly otherwise
                seqs.append(p)
    return seqs


def _sequence_observations(path: Path, stride: int) -> Iterator[tuple[int, Observation]]:
    """(viewpoint index, observation) of every ``stride``-th viewpoint; a panorama yields its sub-cameras."""
    from gem_occ_ros.data.sequence import HIOccSequence
    from gem_occ_ros.types import ObservationGroup

    seq = HIOccSequence.open(path)
    for i in range(0, len(seq), stride):
        obs = seq.viewpoint(i, target=False).observation
        for o in obs if isinstance(obs, ObservationGroup) else [obs]:
            yield i, o


def iter_observations(dirs: Iterable[str | Path], *, stride: int = 1) -> Iterator[Observation]:
    """Every ``stride``-th viewpoint's observations (sub-cameras of panoramas one by one) under ``dirs``."""
    for s in find_sequences(dirs):
        for _, obs in _sequence_observations(s, stride):
            yield obs


def load_sequences(
    dirs: Iterable[str | Path], *, size: tuple[int, int], stride: int = 1, progress: bool = False
) -> FrameSet:
    """Every ``stride``-th frame of the HIOcc sequences under ``dirs`` at ``size`` = (width, height)."""
    dirs = list(dirs)
    seqs = find_sequences(dirs)
    out: list[tuple] = []
    names: list[str] = []
    it: Iterable[Path] = seqs
    if progress:
        from tqdm import tqdm

        it = tqdm(seqs, desc="loading", unit="seq")
    for s in it:
        for i, obs in _sequence_observations(s, stride):
            out.append(frame_from_observation(obs, size))
            names.append(f"{s}#{i}:{obs.camera}")
    if not out:
        raise DataError(f"no frames in {', '.join(str(d) for d in dirs)}")
    rgb, depth, sem, fx = zip(*out)
    return FrameSet(np.stack(rgb), np.stack(depth), np.stack(sem), np.array(fx, np.float32), names)


def synthetic_frames(n: int, *, size: tuple[int, int] = (64, 48), seed: int = 0) -> FrameSet:
    """Simple stand-in frames for tests: a floor / wall / ceiling room with labelled boxes in front.

    Colours follow the class colours with noise, depth is planar per surface, so a small network
    can fit them quickly.
    """
    rng = np.random.default_rng(seed)
    w, h = size
    fx = 0.8 * w
    v = np.mgrid[0:h, 0:w][0].astype(np.float32)
    rgbs, depths, sems = [], [], []
    for _ in range(n):
        wall = rng.uniform(2.5, 5.0)
        horizon = rng.uniform(0.35, 0.65) * h
        cam_h = rng.uniform(1.0, 1.6)
        depth = np.full((h, w), wall, np.float32)
        sem = np.full((h, w), 3, np.uint8)
        below = v > horizon + 1
        floor_d = cam_h * fx / np.maximum(v - h / 2 + (h / 2 - horizon) + 1e-3, 1e-3)
        floor = below & (floor_d < wall)
        depth[floor] = floor_d[floor]
        sem[floor] = 2
        ceil = v < horizon * rng.uniform(0.3, 0.6)
        depth[ceil] = wall
        sem[ceil] = 1
        for _ in range(rng.integers(1, 4)):
            c = int(rng.integers(4, NUM_CLASSES + 1))
            x0, x1 = sorted(rng.integers(0, w, 2))
            y0, y1 = sorted(rng.integers(int(horizon * 0.5), h, 2))
            if x1 - x0 < 3 or y1 - y0 < 3:
                continue
            d = rng.uniform(1.0, wall - 0.3)
            depth[y0:y1, x0:x1] = d
            sem[y0:y1, x0:x1] = c
        rgb = CLASS_COLORS[sem].astype(np.float32) * rng.uniform(0.7, 1.1)
        rgb = rgb * (1.2 - 0.1 * depth[..., None]) + rng.normal(0, 6, rgb.shape)
        rgbs.append(np.clip(rgb, 0, 255).astype(np.uint8))
        depths.append(depth)
        sems.append(sem)
    return FrameSet(
        np.stack(rgbs),
        np.stack(depths),
        np.stack(sems),
        np.full(n, fx / w, np.float32),
        [f"synthetic#{i}" for i in range(n)],
    )


def augment_batch(
    frames: FrameSet,
    idx: np.ndarray,
    rng: np.random.Generator,
    *,
    augment: bool = True,
    max_zoom: float = 1.3,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """A training batch: (rgb (B, 3, H, W) float 0..255, canonical depth (B, H, W), labels (B, H, W) int64).

    Augmentations: random zoom-crop (the focal length grows with the zoom, so the canonical depth
    target follows), horizontal flip (K's cx mirrors; the canonical depth does not depend on it),
    colour jitter (brightness, contrast, saturation, per-channel gain).
    """
    w, h = frames.size
    rgb = torch.from_numpy(frames.rgb[idx]).permute(0, 3, 1, 2).float()
    depth = torch.from_numpy(frames.depth[idx])
    sem = torch.from_numpy(frames.semantic[idx].astype(np.int64))
    fx_norm = torch.from_numpy(frames.fx_norm[idx]).clone()
    if augment:
        for b in range(len(idx)):
            zoom = float(rng.uniform(1.0, max_zoom))
            if zoom > 1.01:
                cw, ch = round(w / zoom), round(h / zoom)
                x0, y0 = int(rng.integers(0, w - cw + 1)), int(rng.integers(0, h - ch + 1))
                crop = rgb[b : b + 1, :, y0 : y0 + ch, x0 : x0 + cw]
                rgb[b] = F.interpolate(crop, size=(h, w), mode="bilinear", align_corners=False)[0]
                rows = torch.from_numpy(np.minimum(((np.arange(h) + 0.5) * ch / h).astype(np.int64), ch - 1) + y0)
                cols = torch.from_numpy(np.minimum(((np.arange(w) + 0.5) * cw / w).astype(np.int64), cw - 1) + x0)
                depth[b] = depth[b][rows][:, cols]
                sem[b] = sem[b][rows][:, cols]
                fx_norm[b] *= w / cw  # same focal in pixels, fewer pixels across: fx / W grows
            if rng.random() < 0.5:
                rgb[b] = rgb[b].flip(-1)
                depth[b] = depth[b].flip(-1)
                sem[b] = sem[b].flip(-1)
        gain = torch.from_numpy(rng.uniform(0.75, 1.25, (len(idx), 1, 1, 1)).astype(np.float32))
        chan = torch.from_numpy(rng.uniform(0.9, 1.1, (len(idx), 3, 1, 1)).astype(np.float32))
        contrast = torch.from_numpy(rng.uniform(0.75, 1.25, (len(idx), 1, 1, 1)).astype(np.float32))
        sat = torch.from_numpy(rng.uniform(0.7, 1.3, (len(idx), 1, 1, 1)).astype(np.float32))
        grey = rgb.mean(1, keepdim=True)
        rgb = grey + (rgb - grey) * sat
        mean = rgb.mean((1, 2, 3), keepdim=True)
        rgb = (mean + (rgb - mean) * contrast) * gain * chan
        rgb = rgb.clamp(0.0, 255.0)
    # Canonical depth: what the depth would be with fx / W == 1.
    canon = depth / fx_norm.view(-1, 1, 1)
    return rgb, canon, sem
