"""Occupancy queries of a GaussianStore (+ FreeSpaceCache) at points and on dense boxes (Appendix B.2).

kappa_j(x) = exp(-1/2 d^T Sigma_j^-1 d), pi_j = sigmoid(l_j) and, as GEM-Occ does (pi inside the product),
P_occ(x) = 1 - prod_j (1 - pi_j kappa_j(x)), P_sem(x) = sum_j pi_j kappa_j p_j / (sum_k pi_k kappa_k + eps).
Gaussians contribute within ``query_cutoff`` sigmas (their 3-sigma support by default). State: OCCUPIED if
P_occ > tau_occ, else FREE where the free cache says so, else UNKNOWN; label = argmax P_sem + 1 where
OCCUPIED (0 otherwise); label_prob = max P_sem. A Gaussian's p sums to its labelled share (see ``fusion``),
so evidence without a label counts in the denominator for no class: where OCCUPIED and no contributing
Gaussian ever had a label, P_sem is 0 and the label is ``labels.IGNORE`` (255, unknown) with label_prob 0.

Point queries visit the 27 hash cells around each point: config keeps query_cutoff * max_sigma <= hash_cell, so
that is every contributing Gaussian whose longest axis is within the rms bound; the far tail of a wider, flat
one can be missed (p_occ within 0.004 of the dense answer on saved maps). Dense boxes splat every Gaussian
that reaches them (``centre_reach``) into the cells of its cutoff box, in x-slabs per thread so every cell
sums its Gaussians in index order (deterministic). Both accumulate log(1 - pi kappa).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba as nb
import numpy as np

from gem_occ_ros.core.arrays import in_box
from gem_occ_ros.core.box_reduce import reduce_sub_cells
from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.core.free_raster import free_octants
from gem_occ_ros.core.freespace import FreeSpaceCache
from gem_occ_ros.core.gaussian_math import Sym6, inv6, quad6
from gem_occ_ros.core.spatial_hash import cell_key, find_slot
from gem_occ_ros.core.store import GaussianStore
from gem_occ_ros.core.store_views import SplatRows
from gem_occ_ros.errors import InputError
from gem_occ_ros.labels import IGNORE, STATE_FREE, STATE_OCCUPIED, STATE_UNKNOWN
from gem_occ_ros.types import QueryResult

__all__ = [
    "MAX_BOX_CELLS",
    "BoxSums",
    "FreeFn",
    "SplatFn",
    "accumulate_box_sums",
    "accumulate_point_sums",
    "box_centres",
    "box_sums",
    "cell_reach",
    "cell_variance",
    "centre_reach",
    "check_points",
    "finish_box_sums",
    "finish_cells",
    "finish_sums",
    "point_sums",
    "query_box",
    "query_box_with",
    "query_points",
    "reach_cells",
    "splat_gaussian",
    "splat_slabs",
]

MAX_BOX_CELLS = 64_000_000
_EPS = 1e-9
_FACE_TOL = 1e-4
"""A Gaussian centred within this (m) of a cell face counts as centred on it (float32 centres of compact submaps
round by up to about 5e-7 m at 10 m from the origin)."""


@nb.njit(cache=True, parallel=True, nogil=True)
def _accumulate_kernel(
    pts: np.ndarray, idx: np.ndarray, mu: np.ndarray, prec: np.ndarray, pi: np.ndarray, prob: np.ndarray,
    keys: np.ndarray, heads: np.ndarray, nxt: np.ndarray, inv_cell: float, cutoff2: float, logp: np.ndarray,
    wsum: np.ndarray, sem: np.ndarray,
) -> None:  # fmt: skip
    n_c = prob.shape[1]
    for j in nb.prange(idx.shape[0]):
        i = idx[j]
        x, y, z = pts[i, 0], pts[i, 1], pts[i, 2]
        cx = int(np.floor(x * inv_cell))
        cy = int(np.floor(y * inv_cell))
        cz = int(np.floor(z * inv_cell))
        for dx in range(-1, 2):
            for dy in range(-1, 2):
                for dz in range(-1, 2):
                    s = find_slot(keys, cell_key(cx + dx, cy + dy, cz + dz))
                    if s < 0:
                        continue
                    g = heads[s]
                    while g >= 0:
                        m = quad6(prec[g], x - mu[g, 0], y - mu[g, 1], z - mu[g, 2])
                        if m < cutoff2:
                            k = pi[g] * math.exp(-0.5 * m)
                            logp[i] += math.log1p(-k)
                            wsum[i] += k
                            for c in range(n_c):
                                sem[i, c] += k * prob[g, c]
                        g = nxt[g]


def cell_reach(cfg: CoreConfig, res: float) -> float:
    """How much farther (m) a Gaussian's cutoff box reaches in a box query of resolution ``res`` (its
    covariance widened by ``cell_variance``): sqrt(a + b) <= sqrt(a) + sqrt(b)."""
    return float(cfg.query_cutoff) * math.sqrt(cell_variance(res))


def centre_reach(cfg: CoreConfig) -> float:
    """How far (m, per axis) a Gaussian's cutoff box can reach past its centre: its rms axis <= max_sigma bounds
    its longest axis by sqrt(3) max_sigma, and config keeps query_cutoff * max_sigma <= hash_cell, so two hash
    cells bound it (coarsened submaps included). Dense queries select Gaussians by centre with it."""
    return 2.0 * cfg.hash_cell


def point_sums(n: int, n_classes: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Zeroed accumulators (log prod (1 - pi kappa), sum pi kappa, sum pi kappa p) for ``n`` points."""
    return np.zeros(n), np.zeros(n), np.zeros((n, n_classes))


def accumulate_point_sums(
    store: GaussianStore,
    pts: np.ndarray,
    idx: np.ndarray,
    cfg: CoreConfig,
    sums: tuple[np.ndarray, np.ndarray, np.ndarray],
) -> None:
    """Add the contributions of ``store``'s Gaussians at points ``pts[idx]`` into ``sums`` (see point_sums).

    The sums are separable over Gaussians, so a memory split into several stores (the hierarchy's cache and
    submaps) adds each store in turn and finishes once, with the same result as one combined store.
    """
    if store.n == 0 or len(idx) == 0:
        return
    pi = 1.0 / (1.0 + np.exp(-store.logodds.astype(np.float64)))
    _, nxt, keys, heads = store.hash_arrays
    _accumulate_kernel(
        pts, np.asarray(idx, dtype=np.int64), store.mu, store.prec, pi, store.prob, keys, heads, nxt,
        store.inv_cell, cfg.query_cutoff**2, *sums,
    )  # fmt: skip


def finish_sums(
    sums: tuple[np.ndarray, np.ndarray, np.ndarray], free: np.ndarray, tau_occ: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The one rule that turns point or box sums into answers: (state uint8, label uint8, p_occ float32,
    label_prob float32). OCCUPIED where p_occ > ``tau_occ``, else FREE where ``free`` (bool per point /
    cell), else UNKNOWN; label = argmax + 1 where occupied (0 otherwise; IGNORE where occupied by Gaussians
    without a label); label_prob wherever any Gaussian contributed."""
    # The cell rule with the point's own sums at its centre and "free" as all of its octants free.
    logp, wsum, sem = sums
    n_free = np.where(np.asarray(free, dtype=np.bool_), np.uint8(8), np.uint8(0))
    return _finish_kernel(logp, wsum, sem, logp, n_free, np.float32(tau_occ))


def check_points(points: np.ndarray) -> np.ndarray:
    """``points`` as a contiguous (N, 3) float64 array (one 3-vector too); InputError naming what is wrong."""
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim == 1 and pts.shape[0] == 3:
        pts = pts[None]
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise InputError(f"points: expected (N, 3), got shape {pts.shape}")
    if not np.all(np.isfinite(pts)):
        raise InputError("points: contain NaN or inf")
    return np.ascontiguousarray(pts)


def query_points(store: GaussianStore, free: FreeSpaceCache | None, points: np.ndarray, cfg: CoreConfig) -> QueryResult:
    """Occupancy, label and probabilities at (N, 3) points (map frame, metres)."""
    pts = check_points(points)
    n = pts.shape[0]
    sums = point_sums(n, store.prob.shape[1])
    accumulate_point_sums(store, pts, np.arange(n), cfg, sums)
    is_free = free.is_free(pts, min_count=cfg.free_min_count) if free is not None else np.zeros(n, bool)
    state, label, p_occ, lprob = finish_sums(sums, is_free, cfg.tau_occ)
    return QueryResult(state=state, label=label, p_occ=p_occ, label_prob=lprob)


@nb.njit(cache=True, inline="always")
def splat_gaussian(
    # Centre in float64 (flat stores) or float32 (the hierarchy's compact submaps).
    mx: float | np.float32, my: float | np.float32, mz: float | np.float32, ex: float, ey: float, ez: float, p: Sym6,
    pw: Sym6, pi_g: float, prob: np.ndarray, bmin: np.ndarray, res: float, i_lo: int, i_hi: int, ny: int, nz: int,
    cutoff2: float, logp: np.ndarray, wsum: np.ndarray, sem: np.ndarray, logp_c: np.ndarray,
) -> None:  # fmt: skip
    """Add one Gaussian to the box sums of the cells of x-slab [i_lo, i_hi) inside its cutoff box.

    The one copy of the per-cell arithmetic of dense queries, inlined into every splat kernel (float stores
    here, the hierarchy's compact submaps): ``(ex, ey, ez)`` the cutoff half-extents of its cell-widened
    covariance (``cell_variance``), ``pw`` that covariance's precision and ``p`` its own (upper triangles),
    ``prob`` its class distribution. The cell sums (``logp``, ``wsum``, ``sem``) take kappa of the widened
    covariance at the cell centre; ``logp_c`` (the sums of part-free cells) takes the same kappa only in the
    cells whose slab across the Gaussian's thinnest world axis holds its centre (strictly inside the two faces).
    ``p`` (its own precision) picks that axis.
    """
    # Cell centres bmin + (i + 0.5) res inside [mu - ext, mu + ext].
    a0 = max(int(np.ceil((mx - ex - bmin[0]) / res - 0.5)), i_lo)
    a1 = min(int(np.floor((mx + ex - bmin[0]) / res - 0.5)), i_hi - 1)
    if a0 > a1:
        return
    b0 = max(int(np.ceil((my - ey - bmin[1]) / res - 0.5)), 0)
    b1 = min(int(np.floor((my + ey - bmin[1]) / res - 0.5)), ny - 1)
    c0 = max(int(np.ceil((mz - ez - bmin[2]) / res - 0.5)), 0)
    c1 = min(int(np.floor((mz + ez - bmin[2]) / res - 0.5)), nz - 1)
    if b0 > b1 or c0 > c1:
        return
    n_c = prob.shape[0]
    # The part-free sums take a Gaussian only in the cells whose slab across its thinnest world axis (largest
    # precision) holds its centre: a surface lying on a cell face (a Gaussian centred on it) belongs to the
    # cell behind, not to the part-free cell its tail reaches.
    axis = 0 if p[0] >= p[3] and p[0] >= p[5] else (1 if p[3] >= p[5] else 2)
    h = 0.5 * res - _FACE_TOL
    for i in range(a0, a1 + 1):
        dx = bmin[0] + (i + 0.5) * res - mx
        for j in range(b0, b1 + 1):
            dy = bmin[1] + (j + 0.5) * res - my
            for k in range(c0, c1 + 1):
                dz = bmin[2] + (k + 0.5) * res - mz
                mw = quad6(pw, dx, dy, dz)
                if mw < cutoff2:
                    kap = pi_g * math.exp(-0.5 * mw)
                    idx = (i * ny + j) * nz + k
                    logp[idx] += math.log1p(-kap)
                    wsum[idx] += kap
                    for c in range(n_c):
                        sem[idx, c] += kap * prob[c]
                    dn = dx if axis == 0 else (dy if axis == 1 else dz)
                    if abs(dn) < h:
                        logp_c[idx] += math.log1p(-kap)


@nb.njit(cache=True, parallel=True, nogil=True)
def _splat_store(
    mu: np.ndarray, cov: np.ndarray, prec: np.ndarray, pi: np.ndarray, prob: np.ndarray, idx: np.ndarray,
    bmin: np.ndarray, res: float, i_first: int, i_last: int, ny: int, nz: int, cutoff: float, n_slabs: int,
    logp: np.ndarray, wsum: np.ndarray, sem: np.ndarray, logp_c: np.ndarray,
) -> None:  # fmt: skip
    cutoff2 = cutoff * cutoff
    w = cell_variance(res)
    slab = (i_last - i_first + n_slabs - 1) // n_slabs
    for t in nb.prange(n_slabs):
        i_lo = i_first + t * slab
        i_hi = min(i_last, i_lo + slab)
        if i_lo >= i_hi:
            continue
        x_lo = bmin[0] + (i_lo - 0.5) * res
        x_hi = bmin[0] + (i_hi + 0.5) * res
        for j in range(idx.shape[0]):
            g = idx[j]
            c0 = max(cov[g, 0], 0.0) + w
            ex = cutoff * math.sqrt(c0)
            # Cheap reject on x before the other extents (most Gaussians lie in other slabs).
            if mu[g, 0] + ex < x_lo or mu[g, 0] - ex > x_hi:
                continue
            c3 = max(cov[g, 3], 0.0) + w
            c5 = max(cov[g, 5], 0.0) + w
            pw = inv6(np.float64(c0), np.float64(cov[g, 1]), np.float64(cov[g, 2]), np.float64(c3),
                      np.float64(cov[g, 4]), np.float64(c5))  # fmt: skip
            splat_gaussian(
                mu[g, 0], mu[g, 1], mu[g, 2], ex, cutoff * math.sqrt(c3), cutoff * math.sqrt(c5), prec[g], pw, pi[j],
                prob[g], bmin, res, i_lo, i_hi, ny, nz, cutoff2, logp, wsum, sem, logp_c,
            )  # fmt: skip


@nb.njit(cache=True, inline="always")
def cell_variance(res: float) -> float:
    """Variance (m^2, per axis) of a point uniform in a cubic cell of side ``res``: added to a Gaussian's
    covariance, its kappa at the cell centre is the cell's (a surface anywhere in the cell reaches it)."""
    return res * res / 12.0


def reach_cells(x_min: float, x_max: float, bmin_x: float, resolution: float, nx: int) -> tuple[int, int]:
    """x cells [first, last) of a grid whose centres lie in [x_min, x_max] (with one cell of slack)."""
    first = max(int(np.floor((x_min - bmin_x) / resolution - 0.5)), 0)
    last = min(int(np.ceil((x_max - bmin_x) / resolution - 0.5)) + 1, nx)
    return first, last


BoxSums = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]
"""Dense accumulators of a box grid: log prod (1 - pi kappa), sum pi kappa, sum pi kappa p over the cell
(cell-widened covariances), and log prod (1 - pi kappa) over the Gaussians centred in the cell's slab across
their thinnest axis (``splat_gaussian``), which part-free cells answer from."""


def box_sums(shape: tuple[int, int, int], n_classes: int) -> BoxSums:
    """Zeroed :data:`BoxSums` of a box grid."""
    n = int(np.prod(shape))
    return np.zeros(n), np.zeros(n, dtype=np.float32), np.zeros((n, n_classes), dtype=np.float32), np.zeros(n)


def splat_slabs(nx: int) -> int:
    """x-slabs a splat kernel is cut into (several per thread, for load balance)."""
    return max(1, min(nx, 4 * nb.get_num_threads()))


def accumulate_box_sums(
    store: SplatRows,
    bbox_min: np.ndarray,
    shape: tuple[int, int, int],
    resolution: float,
    cfg: CoreConfig,
    sums: BoxSums,
    *,
    idx: np.ndarray | None = None,
) -> None:
    """Add ``store``'s Gaussians (all, or the rows ``idx``) into the dense sums of a box grid (see box_sums).

    As for points, the sums are separable over Gaussians: several stores added in turn, then one
    :func:`finish_box_sums`, give the result of one combined store.
    """
    rows = np.arange(store.n, dtype=np.int64) if idx is None else np.asarray(idx, dtype=np.int64)
    if len(rows) == 0:
        return
    pi = 1.0 / (1.0 + np.exp(-store.logodds[rows].astype(np.float64)))
    nx, ny, nz = shape
    bmin = np.asarray(bbox_min, np.float64).reshape(3)
    # The slabs cover only the x cells these Gaussians reach, so every thread gets a share of the work.
    x = store.mu[rows, 0]
    reach = float(cfg.query_cutoff) * float(np.sqrt(max(store.cov[rows, 0].max(), 0.0) + cell_variance(resolution)))
    first, last = reach_cells(float(x.min()) - reach, float(x.max()) + reach, bmin[0], float(resolution), nx)
    if first >= last:
        return
    _splat_store(
        store.mu, store.cov, store.prec, pi, store.prob, rows, bmin, float(resolution), first, last, ny, nz,
        float(cfg.query_cutoff), splat_slabs(last - first), *sums,
    )  # fmt: skip


def finish_box_sums(sums: BoxSums) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(p_occ float32 over the cell, label uint8 (argmax + 1 where any Gaussian contributed, IGNORE where none
    of them had a label), label_prob float32) of every cell of the box sums."""
    # With tau_occ below every probability each cell keeps its label; the states are not used.
    _, label, p_occ, lprob = finish_sums(sums[:3], np.zeros(len(sums[0]), bool), -1.0)
    return p_occ, label, lprob


def finish_cells(
    sums: BoxSums, n_free: np.ndarray, tau_occ: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The rule that turns box sums into cell answers (state, label, p_occ, label_prob), as the box-query
    paragraph of ``docs/interfaces.md`` states it for users.

    ``n_free``: how many of each cell's 8 octant centres the free space marks (uint8). A cell's p_occ is its
    occupancy over the cell (cell-widened covariances) where none is free; where some part of the cell is
    observed free it is that occupancy of the Gaussians centred across the cell only (within its slab along
    each one's thinnest axis): a surface beside such a cell, or on the face it shares with a cell behind it,
    belongs to that solid-side cell, as in the surface ground truth. OCCUPIED where p_occ >
    ``tau_occ``, else FREE where at least half the octants are free, else UNKNOWN; labels from the cell sums
    (as :func:`finish_sums`).
    """
    return _finish_kernel(*sums, np.asarray(n_free, dtype=np.uint8), np.float32(tau_occ))


@nb.njit(cache=True, parallel=True, nogil=True)
def _finish_kernel(
    logp: np.ndarray, wsum: np.ndarray, sem: np.ndarray, logp_c: np.ndarray, n_free: np.ndarray, tau_occ: np.float32
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    # float32 p_occ against float32 tau_occ; logp_c (Gaussians centred across the cell) where any octant is free.
    n = logp.shape[0]
    n_c = sem.shape[1]
    state = np.empty(n, dtype=np.uint8)
    label = np.zeros(n, dtype=np.uint8)
    p_occ = np.empty(n, dtype=np.float32)
    lprob = np.zeros(n, dtype=np.float32)
    for i in nb.prange(n):
        p = np.float32(-math.expm1(logp_c[i] if n_free[i] > 0 else logp[i]))
        p_occ[i] = p
        if wsum[i] > 0.0:
            best = 0
            for c in range(1, n_c):
                if sem[i, c] > sem[i, best]:
                    best = c
            lprob[i] = sem[i, best] / (wsum[i] + _EPS)
            if p > tau_occ:
                # No class mass: every contributing Gaussian is geometry without a label.
                label[i] = best + 1 if sem[i, best] > 0.0 else IGNORE
        if p > tau_occ:
            state[i] = STATE_OCCUPIED
        elif n_free[i] >= 4:
            state[i] = STATE_FREE
        else:
            state[i] = STATE_UNKNOWN
    return state, label, p_occ, lprob


def box_centres(bbox_min: np.ndarray, shape: tuple[int, int, int], resolution: float) -> np.ndarray:
    """(nx*ny*nz, 3) centres bmin + (idx + 0.5) * res in flat order (i*ny + j)*nz + k."""
    nx, ny, nz = shape
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    idx = np.stack([i.ravel(), j.ravel(), k.ravel()], axis=1).astype(np.float64)
    return np.asarray(bbox_min, dtype=np.float64) + (idx + 0.5) * resolution


def box_shape(bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float) -> tuple[int, int, int]:
    """Grid shape of a box query; InputError for an empty, inverted or oversized box."""
    bmin = np.asarray(bbox_min, dtype=np.float64).reshape(-1)
    bmax = np.asarray(bbox_max, dtype=np.float64).reshape(-1)
    if bmin.shape != (3,) or bmax.shape != (3,) or not (np.all(np.isfinite(bmin)) and np.all(np.isfinite(bmax))):
        raise InputError("bbox_min / bbox_max: expected finite 3-vectors")
    if not (np.isfinite(resolution) and resolution > 0):
        raise InputError(f"resolution: must be positive, got {resolution}")
    if np.any(bmax <= bmin):
        raise InputError(f"bbox_max {bmax.tolist()} must exceed bbox_min {bmin.tolist()} on every axis")
    # A small tolerance so that e.g. 6.0 / 0.05 gives 120 cells, not 121.
    nx, ny, nz = (int(v) for v in np.maximum(np.ceil((bmax - bmin) / resolution - 1e-6), 1))
    shape = (nx, ny, nz)
    if int(np.prod(shape, dtype=np.int64)) > MAX_BOX_CELLS:
        raise InputError(f"box query of {shape} cells exceeds the limit of {MAX_BOX_CELLS} cells")
    return shape


def query_box(
    store: GaussianStore,
    free: FreeSpaceCache | None,
    bbox_min: np.ndarray,
    bbox_max: np.ndarray,
    resolution: float,
    cfg: CoreConfig,
) -> tuple[tuple[int, int, int], QueryResult]:
    """Dense query on the grid of cells bbox_min + (i+0.5, j+0.5, k+0.5) res; flat index (i*ny + j)*nz + k.

    Cells coarser than ``cfg.box_sample_resolution`` are evaluated on s^3 sub-cells (s = ceil(res / that))
    and reduced: sampling a coarse cell only at its centre would miss a surface whose Gaussians (a few cm
    wide) lie off-centre, so a 0.1 m grid of a mapped wall would read empty.
    """
    shape = box_shape(bbox_min, bbox_max, resolution)

    def splat(lo: np.ndarray, fshape: tuple[int, int, int], res: float, sums: BoxSums) -> None:
        # The kernel scans the Gaussians that can reach the grid instead of the whole store in every x-slab:
        # the same rows in the same order minus ones that add nothing.
        hi = lo + np.asarray(fshape) * res
        reach = centre_reach(cfg) + cell_reach(cfg, res)
        rows = np.flatnonzero(in_box(store.mu, lo - reach, hi + reach))
        accumulate_box_sums(store, lo, fshape, res, cfg, sums, idx=rows)

    def free_cells(lo: np.ndarray, fshape: tuple[int, int, int], res: float) -> np.ndarray:
        out = np.zeros(int(np.prod(fshape)), bool)
        if free is not None:
            free.rasterize(lo, fshape, res, min_count=cfg.free_min_count, out=out)
        return out

    n_classes = store.prob.shape[1]
    return shape, query_box_with(splat, free_cells, bbox_min, shape, float(resolution), cfg, n_classes=n_classes)


SplatFn = Callable[[np.ndarray, tuple[int, int, int], float, BoxSums], None]
"""splat(bbox_min, shape, resolution, sums): add every Gaussian that reaches the grid into ``sums``."""
FreeFn = Callable[[np.ndarray, tuple[int, int, int], float], np.ndarray]
"""free_cells(bbox_min, shape, resolution) -> flat bool grid: cells whose centre is observed free (a box
query samples it at points inside each cell and reduces them)."""


def query_box_with(
    splat: SplatFn,
    free_cells: FreeFn,
    bbox_min: np.ndarray,
    shape: tuple[int, int, int],
    resolution: float,
    cfg: CoreConfig,
    *,
    n_classes: int,
) -> QueryResult:
    """The dense query of :func:`query_box` on any memory: ``splat`` adds its Gaussians, ``free_cells`` says
    which cell centres are free (a flat store and free cache, or the hierarchy's cache and submaps).

    Cells coarser than ``cfg.box_sample_resolution`` are evaluated on s^3 sub-cells and reduced.
    """
    bmin = np.asarray(bbox_min, dtype=np.float64).reshape(3)
    sub = math.ceil(float(resolution) / cfg.box_sample_resolution - 1e-6)
    if sub > 1:
        total = math.prod(int(v) for v in shape) * sub**3
        if total > MAX_BOX_CELLS:
            raise InputError(
                f"box query at resolution {resolution:g} m is evaluated on {sub}^3 sub-cells of "
                f"box_sample_resolution {cfg.box_sample_resolution:g} m per cell: {total} sub-cells exceed the "
                f"limit of {MAX_BOX_CELLS}; use a finer resolution or a smaller box"
            )
        return _query_box_supersampled(splat, free_cells, bmin, shape, float(resolution), sub, cfg, n_classes)
    sums = box_sums(shape, n_classes)
    splat(bmin, shape, float(resolution), sums)
    n_free = free_octants(free_cells, bmin, shape, float(resolution))
    state, label, p_occ, lprob = finish_cells(sums, n_free, cfg.tau_occ)
    return QueryResult(state=state, label=label, p_occ=p_occ, label_prob=lprob)


# Bound on the sub-cells evaluated at once by a supersampled box query (memory of the splat accumulators).
_SUB_CHUNK_CELLS = 4_000_000


def _query_box_supersampled(
    splat: SplatFn,
    free_cells: FreeFn,
    bmin: np.ndarray,
    shape: tuple[int, int, int],
    resolution: float,
    sub: int,
    cfg: CoreConfig,
    n_classes: int,
) -> QueryResult:
    nx, ny, nz = shape
    fine = resolution / sub
    out_state = np.empty((nx, ny, nz), np.uint8)
    out_label = np.empty((nx, ny, nz), np.uint8)
    out_p = np.empty((nx, ny, nz), np.float32)
    out_lp = np.empty((nx, ny, nz), np.float32)
    # x-slabs of whole coarse cells, so every coarse cell is reduced from all its sub-cells at once.
    per_x = ny * nz * sub**3
    step = max(1, _SUB_CHUNK_CELLS // per_x)
    for i0 in range(0, nx, step):
        i1 = min(nx, i0 + step)
        lo = bmin + np.array([i0 * resolution, 0.0, 0.0])
        # Exactly sub fine cells per coarse cell.
        n = (i1 - i0, ny, nz)
        fshape = (n[0] * sub, n[1] * sub, n[2] * sub)
        r = query_box_with(splat, free_cells, lo, fshape, fine, cfg, n_classes=n_classes)
        reduce_sub_cells(
            r.state, r.label, r.p_occ, r.label_prob, n[0], n[1], n[2], sub,
            out_state[i0:i1], out_label[i0:i1], out_p[i0:i1], out_lp[i0:i1],
        )  # fmt: skip
    return QueryResult(state=out_state.ravel(), label=out_label.ravel(), p_occ=out_p.ravel(), label_prob=out_lp.ravel())
