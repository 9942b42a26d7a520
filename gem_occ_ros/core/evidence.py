"""Semantic Gaussian evidence from one observation (Appendix B.1).

For each valid pixel u (at ``pixel_stride``): mu = T Pi^-1(u, D(u), K) in the world frame, and a covariance
aligned with the viewing ray r, Sigma = R diag(s_perp^2, s_perp^2, s_par^2) R^T, written without R as
Sigma = s_perp^2 I + (s_par^2 - s_perp^2) r r^T. s_perp is the pixel footprint at that depth
(depth * stride / f, scaled), s_par comes from the depth-noise model or the predictor's depth sigma. s_perp
is bounded below by ``min_sigma``, so that neighbouring Gaussians of a surface seen once overlap across it;
s_par by ``min_sigma_par``, which sets the thickness of the occupied band. With ``thin_axis: normal`` the
thin axis lies along the surface normal estimated from the depth image (neighbours ``normal_px`` away, the
one of each pair with the smaller depth step, none across a depth edge) wherever s_par < s_perp and a
normal is found; elsewhere, and with ``thin_axis: ray``, along the viewing ray r.
Depth that is non-finite, zero, below ``min_range`` or beyond ``max_range`` is invalid. A pixel whose class
row is all zero (no semantic image, label 0 or 255) gives evidence with an all-zero class row: geometry
without a label, which fusion keeps apart from the class distribution (see ``fusion``).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.errors import InputError
from gem_occ_ros.labels import NUM_CLASSES
from gem_occ_ros.types import LocalEvidence, validate_pose

__all__ = [
    "EvidenceBatch",
    "build_evidence",
    "check_evidence",
    "clean_depth",
    "depth_noise_sigma",
    "measurement_noise",
    "measurement_sigma",
    "valid_depth_mask",
]


@dataclass
class EvidenceBatch:
    """Evidence Gaussians of one observation (or of a whole pano group, concatenated).

    Attributes:
        mu: (E, 3) float64 world-frame centres.
        cov: (E, 6) float64 covariance upper triangles (xx, xy, xz, yy, yz, zz).
        prob: (E, 11) float32 class distributions; an all-zero row is evidence without a label.
        eta: (E,) float32 confidences in (0, 1].
    """

    mu: np.ndarray
    cov: np.ndarray
    prob: np.ndarray
    eta: np.ndarray

    def __len__(self) -> int:
        return int(self.mu.shape[0])

    def subset(self, keep: np.ndarray) -> EvidenceBatch:
        """The evidence rows selected by ``keep`` (bool mask or indices)."""
        return EvidenceBatch(mu=self.mu[keep], cov=self.cov[keep], prob=self.prob[keep], eta=self.eta[keep])

    @classmethod
    def empty(cls) -> EvidenceBatch:
        return cls(np.zeros((0, 3)), np.zeros((0, 6)), np.zeros((0, NUM_CLASSES), np.float32), np.zeros(0, np.float32))

    @classmethod
    def concatenate(cls, batches: list[EvidenceBatch]) -> EvidenceBatch:
        if not batches:
            return cls.empty()
        if len(batches) == 1:
            return batches[0]
        return cls(
            np.concatenate([b.mu for b in batches]),
            np.concatenate([b.cov for b in batches]),
            np.concatenate([b.prob for b in batches]),
            np.concatenate([b.eta for b in batches]),
        )


_MODELS = {"constant": 0, "linear": 1, "quadratic": 2}


def depth_noise_sigma(depth: np.ndarray, cfg: CoreConfig) -> np.ndarray:
    """sigma_par(z) of the configured noise model (not yet bounded by ``min_sigma``)."""
    z = np.asarray(depth, dtype=np.float32)
    if cfg.noise_model == "constant":
        return np.full_like(z, cfg.noise_a)
    if cfg.noise_model == "linear":
        return np.float32(cfg.noise_a) + np.float32(cfg.noise_b) * z
    return np.float32(cfg.noise_a) + np.float32(cfg.noise_b) * z * z


@nb.njit(cache=True, parallel=True, nogil=True)
def _clean(
    depth: np.ndarray, valid: np.ndarray, conf: np.ndarray, pred_sig: np.ndarray, use_pred: bool, min_r: float,
    max_r: float, model: int, a: float, b: float, min_sigma_par: float, max_sigma: float,
) -> tuple[np.ndarray, np.ndarray]:  # fmt: skip
    h, w = depth.shape
    d0 = np.zeros((h, w), dtype=np.float32)
    sig = np.empty((h, w), dtype=np.float32)
    for v in nb.prange(h):
        for u in range(w):
            d = depth[v, u]
            ok = np.isfinite(d) and d >= min_r and d <= max_r and valid[v, u] and conf[v, u] > 0
            if use_pred:
                s = pred_sig[v, u]
                if not np.isfinite(s):
                    s = max_sigma
            elif model == 0:
                s = a
            elif model == 1:
                s = a + b * d
            else:
                s = a + b * d * d
            if not s >= min_sigma_par:  # also catches NaN from invalid depth
                s = min_sigma_par
            sig[v, u] = s
            if ok:
                d0[v, u] = d
    return d0, sig


def clean_depth(ev: LocalEvidence, cfg: CoreConfig) -> tuple[np.ndarray, np.ndarray]:
    """(depth, sigma_par) float32 images: depth 0 where invalid (non-finite, out of range, not valid, eta <= 0);
    sigma_par from the predictor when given and enabled, else the noise model; always >= min_sigma_par."""
    use_pred = ev.depth_sigma is not None and cfg.use_predicted_sigma
    pred = np.asarray(ev.depth_sigma, dtype=np.float32) if use_pred else np.zeros((1, 1), np.float32)
    return _clean(
        np.asarray(ev.depth, dtype=np.float32), np.asarray(ev.valid, dtype=np.bool_),
        np.asarray(ev.confidence, dtype=np.float32), pred, use_pred, cfg.min_range, cfg.max_range,
        _MODELS[cfg.noise_model], cfg.noise_a, cfg.noise_b, cfg.min_sigma_par, cfg.max_sigma,
    )  # fmt: skip


def measurement_noise(ev: LocalEvidence, cfg: CoreConfig, depth: np.ndarray) -> np.ndarray:
    """(H, W) float32 depth noise of the measurement itself: predicted when given and enabled (``max_sigma``
    where not finite), else the noise model at ``depth``. Not raised to ``min_sigma_par``, which bounds the
    support of Gaussians, not the noise."""
    if ev.depth_sigma is not None and cfg.use_predicted_sigma:
        s = np.asarray(ev.depth_sigma, dtype=np.float32)
        return np.where(np.isfinite(s), s, np.float32(cfg.max_sigma)).astype(np.float32)
    return np.asarray(depth_noise_sigma(depth, cfg), dtype=np.float32)


def valid_depth_mask(ev: LocalEvidence, cfg: CoreConfig) -> np.ndarray:
    """Pixels whose depth lies in [min_range, max_range] and which the predictor marked valid with eta > 0."""
    return clean_depth(ev, cfg)[0] > 0


def measurement_sigma(ev: LocalEvidence, cfg: CoreConfig) -> np.ndarray:
    """(H, W) float32 sigma_par per pixel: predicted when given and enabled, else the noise model;
    >= min_sigma_par."""
    return clean_depth(ev, cfg)[1]


def check_evidence(ev: LocalEvidence) -> tuple[int, int]:
    """Shapes of a LocalEvidence; raise InputError naming the bad field. Returns (H, W)."""
    d = np.asarray(ev.depth)
    if d.ndim != 2:
        raise InputError(f"LocalEvidence.depth: expected (H, W), got {d.shape}")
    h, w = d.shape
    for name, shape in (("confidence", (h, w)), ("valid", (h, w)), ("sem_prob", (h, w, NUM_CLASSES))):
        arr = np.asarray(getattr(ev, name))
        if arr.shape != shape:
            raise InputError(f"LocalEvidence.{name}: expected shape {shape}, got {arr.shape}")
    if ev.depth_sigma is not None and np.asarray(ev.depth_sigma).shape != (h, w):
        raise InputError(f"LocalEvidence.depth_sigma: expected shape {(h, w)}")
    K = np.asarray(ev.K, dtype=np.float64)
    if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise InputError("LocalEvidence.K: expected a finite 3x3 matrix with positive focal lengths")
    validate_pose(ev.T_world_cam, name="LocalEvidence.T_world_cam")
    return h, w


_MAX_SLOPE = 4.0
"""A neighbour is on the same surface when its depth step is below this times the lateral step (incidence
below about 76 degrees) plus 3 sigma_par of noise; steeper steps are depth edges or grazing views."""


@nb.njit(cache=True, nogil=True)
def _side(
    depth: np.ndarray, v: int, u: int, dv: int, du: int, d: float, xs: np.ndarray, ys: np.ndarray, tol: float
) -> tuple[float, float, float]:
    # Camera-frame step from pixel (v, u)'s point to the neighbour at -(dv, du) or +(dv, du) with the smaller
    # depth step: a one-sided difference does not straddle a depth edge. Zero when neither is within tol.
    h, w = depth.shape
    best = tol
    bx, by, bz = 0.0, 0.0, 0.0
    for sgn in (-1, 1):
        vv = v + sgn * dv
        uu = u + sgn * du
        if vv < 0 or uu < 0 or vv >= h or uu >= w:
            continue
        dn = np.float64(depth[vv, uu])
        if not dn > 0 or abs(dn - d) >= best:
            continue
        best = abs(dn - d)
        bx = xs[uu] * dn - xs[u] * d
        by = ys[vv] * dn - ys[v] * d
        bz = dn - d
    return bx, by, bz


@nb.njit(cache=True, parallel=True, nogil=True)
def _lift(
    depth: np.ndarray, sig: np.ndarray, conf: np.ndarray, sem: np.ndarray, K: np.ndarray, T: np.ndarray, stride: int,
    fp_scale: float, min_sigma: float, min_sigma_par: float, max_sigma: float, normal_px: int,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:  # fmt: skip
    h, w = depth.shape
    rows = (h + stride - 1) // stride
    per_row = np.zeros(rows + 1, dtype=np.int64)
    for r in nb.prange(rows):
        c = 0
        for u in range(0, w, stride):
            if depth[r * stride, u] > 0:
                c += 1
        per_row[r + 1] = c
    for r in range(rows):
        per_row[r + 1] += per_row[r]
    m = per_row[rows]
    n_c = sem.shape[2]
    mu = np.empty((m, 3))
    cov = np.empty((m, 6))
    prob = np.empty((m, n_c), dtype=np.float32)
    eta = np.empty(m, dtype=np.float32)
    fx, fy, cx, cy = K[0, 0], K[1, 1], K[0, 2], K[1, 2]
    f = 0.5 * (fx + fy)
    # (u - cx) / fx per column and (v - cy) / fy per row, once per image rather than per pixel and neighbour.
    xs = np.empty(w)
    for u in range(w):
        xs[u] = (u - cx) / fx
    ys = np.empty(h)
    for v in range(h):
        ys[v] = (v - cy) / fy
    for r in nb.prange(rows):
        i = per_row[r]
        v = r * stride
        for u in range(0, w, stride):
            d = np.float64(depth[v, u])
            if not d > 0:
                continue
            xc = xs[u]
            yc = ys[v]
            pc0, pc1, pc2 = xc * d, yc * d, d
            # Ray direction in the world: R (xc, yc, 1), normalized.
            r0 = T[0, 0] * xc + T[0, 1] * yc + T[0, 2]
            r1 = T[1, 0] * xc + T[1, 1] * yc + T[1, 2]
            r2 = T[2, 0] * xc + T[2, 1] * yc + T[2, 2]
            nr = np.sqrt(r0 * r0 + r1 * r1 + r2 * r2)
            r0 /= nr
            r1 /= nr
            r2 /= nr
            mu[i, 0] = T[0, 0] * pc0 + T[0, 1] * pc1 + T[0, 2] * pc2 + T[0, 3]
            mu[i, 1] = T[1, 0] * pc0 + T[1, 1] * pc1 + T[1, 2] * pc2 + T[1, 3]
            mu[i, 2] = T[2, 0] * pc0 + T[2, 1] * pc1 + T[2, 2] * pc2 + T[2, 3]
            # Range along the ray sets the footprint of one (strided) pixel.
            sp = min(max(fp_scale * d * nr * stride / f, min_sigma), max_sigma)
            sl = min(max(np.float64(sig[v, u]), min_sigma_par), max_sigma)
            if normal_px > 0 and sl < sp:
                tol = _MAX_SLOPE * d * normal_px / f + 3.0 * sl
                ax, ay, az = _side(depth, v, u, 0, normal_px, d, xs, ys, tol)
                bx, by, bz = _side(depth, v, u, normal_px, 0, d, xs, ys, tol)
                n0 = ay * bz - az * by
                n1 = az * bx - ax * bz
                n2 = ax * by - ay * bx
                nn = np.sqrt(n0 * n0 + n1 * n1 + n2 * n2)
                if nn > 0.0:
                    # The thin axis along the normal, in the world.
                    r0 = (T[0, 0] * n0 + T[0, 1] * n1 + T[0, 2] * n2) / nn
                    r1 = (T[1, 0] * n0 + T[1, 1] * n1 + T[1, 2] * n2) / nn
                    r2 = (T[2, 0] * n0 + T[2, 1] * n1 + T[2, 2] * n2) / nn
            a = sp * sp
            b = sl * sl - a
            cov[i, 0] = a + b * r0 * r0
            cov[i, 1] = b * r0 * r1
            cov[i, 2] = b * r0 * r2
            cov[i, 3] = a + b * r1 * r1
            cov[i, 4] = b * r1 * r2
            cov[i, 5] = a + b * r2 * r2
            ps = 0.0
            for c in range(n_c):
                ps += max(sem[v, u, c], 0.0)
            # A predictor may hand over unnormalized rows; an all-zero row stays zero: no label.
            # A row that sums to 1 (a one-hot label) is its own quotient: the same bits without the divisions.
            if ps == 1.0:
                for c in range(n_c):
                    prob[i, c] = max(sem[v, u, c], 0.0)
            else:
                for c in range(n_c):
                    prob[i, c] = max(sem[v, u, c], 0.0) / ps if ps > 0 else 0.0
            eta[i] = min(max(conf[v, u], 0.0), 1.0)
            i += 1
    return mu, cov, prob, eta


def build_evidence(
    ev: LocalEvidence, cfg: CoreConfig, *, cleaned: tuple[np.ndarray, np.ndarray] | None = None
) -> EvidenceBatch:
    """Evidence Gaussians of one LocalEvidence at ``cfg.pixel_stride`` (``cleaned`` reuses clean_depth)."""
    check_evidence(ev)
    depth, sig = cleaned if cleaned is not None else clean_depth(ev, cfg)
    mu, cov, prob, eta = _lift(
        depth, sig, np.asarray(ev.confidence, dtype=np.float32), np.asarray(ev.sem_prob, dtype=np.float32),
        np.asarray(ev.K, dtype=np.float64), np.asarray(ev.T_world_cam, dtype=np.float64),
        int(cfg.pixel_stride), cfg.footprint_scale, cfg.min_sigma, cfg.min_sigma_par, cfg.max_sigma,
        int(cfg.normal_px) if cfg.thin_axis == "normal" else 0,
    )  # fmt: skip
    return EvidenceBatch(mu, cov, prob, eta)
