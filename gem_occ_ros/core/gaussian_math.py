"""Small per-Gaussian formulas shared by the kernels (numba), plus numpy references used by the tests.

Covariances are stored as upper triangles (xx, xy, xz, yy, yz, zz).
"""

from __future__ import annotations

import math

import numba as nb
import numpy as np

__all__ = [
    "Sym6",
    "moment_merge",
    "precisions",
    "precisions_at",
    "sigmoid",
    "sym6_to_mat",
    "symmetric_kl",
]


Sym6 = np.ndarray | tuple[float, float, float, float, float, float]
"""A symmetric 3x3 as its upper triangle: an array row, or the tuple ``inv6`` returns."""


@nb.njit(cache=True, inline="always")
def inv6(
    c0: float, c1: float, c2: float, c3: float, c4: float, c5: float
) -> tuple[float, float, float, float, float, float]:
    """Inverse of a symmetric 3x3 (upper triangle in, upper triangle out); near-singular ones regularized."""
    a00 = c3 * c5 - c4 * c4
    a01 = c2 * c4 - c1 * c5
    a02 = c1 * c4 - c2 * c3
    det = c0 * a00 + c1 * a01 + c2 * a02
    if not det > 1e-30:
        e = 1e-8
        c0 += e
        c3 += e
        c5 += e
        a00 = c3 * c5 - c4 * c4
        a01 = c2 * c4 - c1 * c5
        a02 = c1 * c4 - c2 * c3
        det = c0 * a00 + c1 * a01 + c2 * a02
        if not det > 0:
            det = 1e-30
    inv = 1.0 / det
    a11 = c0 * c5 - c2 * c2
    a12 = c1 * c2 - c0 * c4
    a22 = c0 * c3 - c1 * c1
    return a00 * inv, a01 * inv, a02 * inv, a11 * inv, a12 * inv, a22 * inv


@nb.njit(cache=True, inline="always")
def quad6(p: Sym6, dx: float, dy: float, dz: float) -> float:
    """d^T P d for P given as an upper-triangle row ``p``."""
    return quad6_of(p[0], p[1], p[2], p[3], p[4], p[5], dx, dy, dz)


@nb.njit(cache=True, inline="always")
def quad6_of(
    p0: float, p1: float, p2: float, p3: float, p4: float, p5: float, dx: float, dy: float, dz: float
) -> float:
    """:func:`quad6` of the upper triangle given entry by entry (a loop over one array per entry vectorizes)."""
    return p0 * dx * dx + p3 * dy * dy + p5 * dz * dz + 2.0 * (p1 * dx * dy + p2 * dx * dz + p4 * dy * dz)


@nb.njit(cache=True, inline="always")
def _invert_row(cov: np.ndarray, i: int, out: np.ndarray) -> None:
    r = inv6(
        np.float64(cov[i, 0]), np.float64(cov[i, 1]), np.float64(cov[i, 2]),
        np.float64(cov[i, 3]), np.float64(cov[i, 4]), np.float64(cov[i, 5]),
    )  # fmt: skip
    for k in range(6):
        out[i, k] = r[k]


@nb.njit(cache=True, parallel=True, nogil=True)
def precisions(cov: np.ndarray) -> np.ndarray:
    """(N, 6) float64 inverse covariances of (N, 6) covariances."""
    n = cov.shape[0]
    out = np.empty((n, 6))
    for i in nb.prange(n):
        _invert_row(cov, i, out)
    return out


@nb.njit(cache=True, nogil=True)
def precisions_at(cov: np.ndarray, out: np.ndarray, idx: np.ndarray) -> None:
    """out[i] = inverse of cov[i] for i in ``idx`` (the arithmetic of ``precisions``, so bit-identical).

    Sequential: it runs on the rows one frame touched (a few 10k), where a parallel launch costs more than
    it saves on a loaded 2-core machine.
    """
    for t in range(idx.shape[0]):
        _invert_row(cov, idx[t], out)


def sigmoid(x: np.ndarray) -> np.ndarray:
    """Logistic function (occupancy confidence pi = sigma(l))."""
    return 1.0 / (1.0 + np.exp(-np.asarray(x, dtype=np.float64)))


def sym6_to_mat(c: np.ndarray) -> np.ndarray:
    """(..., 6) upper triangles -> (..., 3, 3) symmetric matrices."""
    c = np.asarray(c)
    m = np.empty((*c.shape[:-1], 3, 3), dtype=c.dtype)
    idx = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
    for k, (i, j) in enumerate(idx):
        m[..., i, j] = c[..., k]
        m[..., j, i] = c[..., k]
    return m


def moment_merge(weights: np.ndarray, mus: np.ndarray, covs: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
    """Reference (numpy) moment-consistent merge of weighted Gaussians: (w, mu, Sigma) with (3, 3) covariances.

    mu = sum w_i mu_i / W; Sigma = sum w_i (Sigma_i + (mu_i - mu)(mu_i - mu)^T) / W.
    """
    w = np.asarray(weights, dtype=np.float64)
    mus = np.asarray(mus, dtype=np.float64)
    covs = np.asarray(covs, dtype=np.float64)
    W = float(w.sum())
    mu = (w[:, None] * mus).sum(axis=0) / W
    d = mus - mu
    cov = (w[:, None, None] * (covs + d[:, :, None] * d[:, None, :])).sum(axis=0) / W
    return W, mu, cov


def symmetric_kl(p: np.ndarray, q: np.ndarray, *, eps: float = 1e-6) -> np.ndarray:
    """D_KL(p||q) + D_KL(q||p) over the last axis (with ``eps`` smoothing so zeros stay finite)."""
    p = np.asarray(p, dtype=np.float64) + eps
    q = np.asarray(q, dtype=np.float64) + eps
    p /= p.sum(axis=-1, keepdims=True)
    q /= q.sum(axis=-1, keepdims=True)
    return ((p - q) * (np.log(p) - np.log(q))).sum(axis=-1)


@nb.njit(cache=True, inline="always")
def skl_rows(p: np.ndarray, q: np.ndarray, eps: float) -> float:
    """Symmetric KL of two distribution rows (numba twin of ``symmetric_kl``)."""
    sp = 0.0
    sq = 0.0
    for c in range(p.shape[0]):
        sp += p[c] + eps
        sq += q[c] + eps
    s = 0.0
    for c in range(p.shape[0]):
        a = (p[c] + eps) / sp
        b = (q[c] + eps) / sq
        s += (a - b) * (math.log(a) - math.log(b))
    return s
