"""Sensor noise for simulated frames: range-dependent depth noise, missing depth, label noise, pose noise.

Levels: ``none``, ``mild`` (a good structured-light / ToF sensor and a decent SLAM pose), ``strong``.
The depth model is the Kinect axial noise of Nguyen et al. (2012), sigma(z) = a + b (z - 0.4)^2.
Ground-truth targets are always computed from clean depth and poses.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from gem_occ_ros.errors import InputError
from gem_occ_ros.labels import IGNORE

__all__ = ["NOISE_LEVELS", "NoiseConfig", "apply_depth_noise", "apply_label_noise", "apply_pose_noise"]


@dataclass(frozen=True)
class NoiseConfig:
    """Noise parameters (all zero = clean).

    Attributes:
        depth_a: Constant term of the axial depth sigma (m).
        depth_b: Quadratic term of the axial depth sigma (1/m).
        missing_frac: Fraction of pixels lost in random blobs.
        max_range: Depth beyond this is invalid (m); 0 = no limit.
        glass_dropout: Probability that a window / TV pixel has no depth (glass and screens).
        label_boundary: Pixels near label boundaries re-labelled with a neighbour's label (px radius).
        label_flip: Fraction of the image covered by wrongly labelled blobs.
        pose_trans: Std-dev of pose translation noise (m).
        pose_rot_deg: Std-dev of pose rotation noise (degrees).
    """

    depth_a: float = 0.0
    depth_b: float = 0.0
    missing_frac: float = 0.0
    max_range: float = 0.0
    glass_dropout: float = 0.0
    label_boundary: int = 0
    label_flip: float = 0.0
    pose_trans: float = 0.0
    pose_rot_deg: float = 0.0

    @classmethod
    def level(cls, name: str) -> NoiseConfig:
        """The preset ``none``, ``mild`` or ``strong``."""
        try:
            return NOISE_LEVELS[name]
        except KeyError as exc:
            raise InputError(f"noise level must be one of {sorted(NOISE_LEVELS)}, got {name!r}") from exc

    @property
    def enabled(self) -> bool:
        """Whether any noise is applied."""
        return self != NoiseConfig()


NOISE_LEVELS: dict[str, NoiseConfig] = {
    "none": NoiseConfig(),
    "mild": NoiseConfig(0.0012, 0.0019, 0.01, 8.0, 0.5, 1, 0.0, 0.01, 0.3),
    "strong": NoiseConfig(0.003, 0.005, 0.04, 6.0, 0.9, 2, 0.01, 0.03, 1.0),
}


def _blobs(rng: np.random.Generator, shape: tuple[int, int], frac: float, scale: float) -> np.ndarray:
    """Random smooth blobs covering about ``frac`` of the image."""
    if frac <= 0:
        return np.zeros(shape, dtype=bool)
    small = rng.random((max(2, int(shape[0] / scale)), max(2, int(shape[1] / scale))))
    field = ndimage.zoom(small, (shape[0] / small.shape[0], shape[1] / small.shape[1]), order=1)[: shape[0], : shape[1]]
    return field > np.quantile(field, 1.0 - frac)


def apply_depth_noise(
    depth: np.ndarray, semantic: np.ndarray, cfg: NoiseConfig, rng: np.random.Generator
) -> np.ndarray:
    """Noisy copy of a clean depth image (0 = invalid)."""
    d = depth.astype(np.float32).copy()
    valid = d > 0
    if cfg.depth_a > 0 or cfg.depth_b > 0:
        sigma = cfg.depth_a + cfg.depth_b * (d - 0.4) ** 2
        d = d + rng.normal(0.0, 1.0, d.shape).astype(np.float32) * sigma.astype(np.float32)
    drop = _blobs(rng, d.shape, cfg.missing_frac, 12.0)
    if cfg.glass_dropout > 0:
        glass = np.isin(semantic, (4, 9)) & (rng.random() < cfg.glass_dropout)
        drop |= glass
    if cfg.max_range > 0:
        drop |= d > cfg.max_range
    d[drop | ~valid] = 0.0
    return np.maximum(d, 0.0)


def apply_label_noise(semantic: np.ndarray, cfg: NoiseConfig, rng: np.random.Generator) -> np.ndarray:
    """Noisy copy of a label image: boundary bleeding and wrong-label blobs."""
    s = semantic.copy()
    if cfg.label_boundary > 0:
        r = cfg.label_boundary
        # Shift the labels by up to r pixels in a random direction and copy them where boundaries are.
        dy, dx = rng.integers(-r, r + 1, 2)
        shifted = np.roll(s, (int(dy), int(dx)), axis=(0, 1))
        edge = ndimage.maximum_filter(s, 2 * r + 1) != ndimage.minimum_filter(s, 2 * r + 1)
        take = edge & (rng.random(s.shape) < 0.5) & (shifted != IGNORE)
        s[take] = shifted[take]
    if cfg.label_flip > 0:
        blob = _blobs(rng, s.shape, cfg.label_flip, 20.0)
        s[blob & (s != IGNORE)] = rng.integers(1, 12)
    return s


def apply_pose_noise(T: np.ndarray, cfg: NoiseConfig, rng: np.random.Generator) -> np.ndarray:
    """Pose perturbed by Gaussian translation and a random small rotation."""
    if cfg.pose_trans <= 0 and cfg.pose_rot_deg <= 0:
        return np.asarray(T, dtype=np.float64).copy()
    w = rng.normal(0.0, np.deg2rad(cfg.pose_rot_deg), 3)
    th = np.linalg.norm(w)
    Kx = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
    R = np.eye(3) if th < 1e-12 else np.eye(3) + np.sin(th) / th * Kx + (1 - np.cos(th)) / th**2 * Kx @ Kx
    out = np.asarray(T, dtype=np.float64).copy()
    out[:3, :3] = R @ out[:3, :3]
    out[:3, 3] += rng.normal(0.0, cfg.pose_trans, 3)
    return out
