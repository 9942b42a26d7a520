"""Dense box queries answered at the level of detail: the local cache exactly, inactive submaps by summary.

A query at a resolution >= ``hierarchy.lod_voxel`` (``lod_queries`` on, ``exact`` off) evaluates the local
window (cache Gaussians and active free space, nothing of the inactive submaps) with the exact dense query,
and reads every inactive submap from its summary (``summary.LodSummary``): each cell pools the summary's
fine samples whose centres fall in it. The sources combine per cell as the dense query reduces sub-cells:
OCCUPIED if any source has an occupied sample in it (label and label probability of the most probable such
source), else FREE if the window says FREE or at least half of its samples are free, else UNKNOWN; P_occ is
the largest of the sources' (at most ``tau_occ`` where no occupied sample falls in the cell).
"""

from __future__ import annotations

import numba as nb
import numpy as np

from gem_occ_ros.core.query import box_shape, cell_reach, centre_reach, query_box_with
from gem_occ_ros.core.spatial_hash import unpack_keys
from gem_occ_ros.core.store import FIELDS
from gem_occ_ros.hierarchy import lod
from gem_occ_ros.hierarchy.queries import cache_rows, free_sources, splat_sources, tiles, window
from gem_occ_ros.hierarchy.state import HierarchyState
from gem_occ_ros.hierarchy.summary import LodSummary
from gem_occ_ros.labels import STATE_FREE, STATE_OCCUPIED, STATE_UNKNOWN
from gem_occ_ros.types import QueryResult

__all__ = ["WINDOW_TILE", "applies", "query_box"]

WINDOW_TILE = 16
"""Cells per side of the window's tiles: tiles with nothing of the window near are not evaluated."""


def applies(s: HierarchyState, resolution: float, *, exact: bool) -> bool:
    """Whether a box query at ``resolution`` is answered at the level of detail."""
    v = s.hcfg.lod_voxel
    return not exact and v > 0 and s.hcfg.lod_queries and float(resolution) >= v * (1.0 - 1e-9)


class _Cells:
    """Per-cell accumulators of a level-of-detail answer (flat, the contract's order)."""

    def __init__(self, n: int) -> None:
        self.occ = np.zeros(n, bool)
        self.p_o = np.full(n, -1.0, np.float32)
        self.label_o = np.zeros(n, np.uint8)
        self.lp_o = np.zeros(n, np.float32)
        self.p_n = np.full(n, -1.0, np.float32)
        self.lp_n = np.zeros(n, np.float32)
        self.free = np.zeros(n, np.float32)
        self.window_free = np.zeros(n, bool)


def query_box(
    s: HierarchyState, bbox_min: np.ndarray, bbox_max: np.ndarray, resolution: float
) -> tuple[tuple[int, int, int], QueryResult]:
    """Dense query (layout of ``queries.query_box``) with inactive submaps read from their summaries."""
    shape = box_shape(bbox_min, bbox_max, resolution)
    lod.refresh(s)
    bmin = np.asarray(bbox_min, dtype=np.float64).reshape(3)
    res = float(resolution)
    cells = _Cells(int(np.prod(shape)))
    _window(s, cells, bmin, shape, res)
    sub, h = lod.sample_step(s)
    edges = [np.ceil((bmin[d] + np.arange(shape[d] + 1) * res) / h - 0.5).astype(np.int64) for d in range(3)]
    tables = _axis_masks(sub)
    for _, sm in sorted(s.submaps.items()):
        if sm.active or sm.lod is None or min(sm.lod.shape) == 0 or sm.lod.sub != sub:
            continue
        _add_summary(sm.lod, edges, tables, s.cfg.tau_occ, shape, cells)
    lengths = [np.diff(e) for e in edges]
    total = (lengths[0][:, None, None] * lengths[1][None, :, None] * lengths[2][None, None, :]).ravel()
    free = cells.window_free | (2.0 * cells.free >= total)
    state = np.where(cells.occ, STATE_OCCUPIED, np.where(free, STATE_FREE, STATE_UNKNOWN)).astype(np.uint8)
    p_occ = np.where(cells.occ, cells.p_o, np.maximum(cells.p_n, 0.0)).astype(np.float32)
    label = np.where(cells.occ, cells.label_o, 0).astype(np.uint8)
    lprob = np.where(cells.occ, cells.lp_o, cells.lp_n).astype(np.float32)
    return shape, QueryResult(state=state, label=label, p_occ=p_occ, label_prob=lprob)


def _window(s: HierarchyState, cells: _Cells, bmin: np.ndarray, shape: tuple[int, int, int], res: float) -> None:
    """The local window's exact answer (cache Gaussians and active free space only) into ``cells``."""
    win = window(s)
    if win is None:
        return
    cfg = s.cfg
    n_classes = FIELDS["prob"][0][0]
    reach = max(s.hcfg.query_margin, centre_reach(cfg)) + cell_reach(cfg, min(res, cfg.box_sample_resolution))
    grids = {k: getattr(cells, k).reshape(shape) for k in ("occ", "p_o", "label_o", "lp_o", "p_n", "lp_n")}
    wfree = cells.window_free.reshape(shape)
    busy = _busy_tiles(s, bmin, shape, res)
    for a, b in tiles(bmin, shape, res, [win], size=WINDOW_TILE):
        if not busy[tuple(a // WINDOW_TILE)]:
            continue  # nothing of the window near: UNKNOWN, as the exact answer there
        c_lo, c_hi = bmin + a * res, bmin + b * res
        cshape = (int(b[0] - a[0]), int(b[1] - a[1]), int(b[2] - a[2]))
        rows = cache_rows(s, c_lo - reach, c_hi + reach)
        r = query_box_with(
            splat_sources(s, rows, []), free_sources(s, [], bool(len(s.free))), c_lo, cshape, res, cfg,
            n_classes=n_classes,
        )  # fmt: skip
        sl = tuple(slice(int(a[d]), int(b[d])) for d in range(3))
        occ = (r.state == STATE_OCCUPIED).reshape(cshape)
        p, lab, lp = r.p_occ.reshape(cshape), r.label.reshape(cshape), r.label_prob.reshape(cshape)
        grids["occ"][sl] = occ
        grids["p_o"][sl] = np.where(occ, p, -1.0)
        grids["label_o"][sl] = np.where(occ, lab, 0)
        grids["lp_o"][sl] = np.where(occ, lp, 0.0)
        grids["p_n"][sl] = np.where(occ, -1.0, p)
        grids["lp_n"][sl] = np.where(occ, 0.0, lp)
        wfree[sl] = (r.state == STATE_FREE).reshape(cshape)


def _busy_tiles(s: HierarchyState, bmin: np.ndarray, shape: tuple[int, int, int], res: float) -> np.ndarray:
    """(tiles per axis) bool: the window tiles holding a cache Gaussian's centre or an active free voxel,
    and the tiles around them (a Gaussian or voxel reaches less than a tile past its own)."""
    side = WINDOW_TILE * res
    n = np.maximum(-(-np.asarray(shape) // WINDOW_TILE), 1)
    busy = np.zeros(tuple(int(v) + 2 for v in n), bool)  # one tile of padding each side
    pts = [s.cache.mu.astype(np.float64)] if s.cache.n else []
    if len(s.free):
        pts.append((unpack_keys(s.free.arrays()["keys"]) + 0.5) * s.free.voxel)
    for p in pts:
        t = np.floor((p - bmin) / side).astype(np.int64) + 1
        inside = np.all((t >= 0) & (t < np.asarray(busy.shape)), axis=1)
        busy[tuple(t[inside].T)] = True
    for d in range(3):  # separable: the 3 x 3 x 3 tiles around each
        busy = busy | np.roll(busy, 1, axis=d) | np.roll(busy, -1, axis=d)
    return busy[1:-1, 1:-1, 1:-1]


def _axis_masks(sub: int) -> np.ndarray:
    """(3, sub + 1, sub + 1) int64: bits of the fine samples with x (y, z) index in [a, b), any other."""
    out = np.zeros((3, sub + 1, sub + 1), np.uint64)
    for a in range(sub + 1):
        for b in range(a, sub + 1):
            for x in range(sub):
                for y in range(sub):
                    for z in range(sub):
                        bit = np.uint64(1) << np.uint64((x * sub + y) * sub + z)
                        for d, c in enumerate((x, y, z)):
                            if a <= c < b:
                                out[d, a, b] |= bit
    return out.view(np.int64)


def _add_summary(
    g: LodSummary,
    edges: list[np.ndarray],
    tables: np.ndarray,
    tau: float,
    shape: tuple[int, int, int],
    cells: _Cells,
) -> None:
    """Pool one summary's fine samples into the query cells their centres fall in."""
    sub = g.sub
    lo_f = g.origin * sub
    hi_f = (g.origin + np.asarray(g.shape)) * sub
    rng = []
    for d in range(3):
        e = edges[d]
        # Cells [ia, ib) whose sample range [e[i], e[i + 1]) meets the summary's [lo_f, hi_f).
        ia = int(np.searchsorted(e[1:], lo_f[d], side="right"))
        ib = int(np.searchsorted(e[:-1], hi_f[d], side="left"))
        if ib <= ia:
            return
        rng.append((ia, ib))
    _pool(
        g.occ, g.free, g.p_occ.astype(np.float32), g.label, g.label_prob.astype(np.float32),
        g.origin, np.asarray(g.shape, np.int64), sub,
        edges[0], edges[1], edges[2], np.array(rng, np.int64), shape[1], shape[2], tables, np.float32(tau),
        cells.occ, cells.p_o, cells.label_o, cells.lp_o, cells.p_n, cells.lp_n, cells.free,
    )  # fmt: skip


@nb.njit(cache=True, parallel=True, nogil=True)
def _pool(
    occ: np.ndarray, free: np.ndarray, p: np.ndarray, label: np.ndarray, lprob: np.ndarray,
    origin: np.ndarray, gshape: np.ndarray, sub: int,
    ex: np.ndarray, ey: np.ndarray, ez: np.ndarray, rng: np.ndarray, ny: int, nz: int, tables: np.ndarray,
    tau: np.float32,
    c_occ: np.ndarray, c_po: np.ndarray, c_lab: np.ndarray, c_lpo: np.ndarray, c_pn: np.ndarray,
    c_lpn: np.ndarray, c_free: np.ndarray,
) -> None:  # fmt: skip
    # Query cell (i, j, k) holds the fine samples [ex[i], ex[i + 1]) x ... ; a summary voxel (cx, cy, cz) the
    # samples [c sub, (c + 1) sub) per axis. Each voxel meeting the cell adds the samples they share: its
    # occupied bits under the shared sub-range masks, its free count times the shared share.
    g0, g1, g2 = gshape[0], gshape[1], gshape[2]
    o0, o1, o2 = origin[0] * sub, origin[1] * sub, origin[2] * sub
    inv = np.float32(1.0 / (sub * sub * sub))
    for i in nb.prange(rng[0, 0], rng[0, 1]):
        x0, x1 = max(ex[i], o0), min(ex[i + 1], o0 + g0 * sub)
        if x1 <= x0:
            continue
        for j in range(rng[1, 0], rng[1, 1]):
            y0, y1 = max(ey[j], o1), min(ey[j + 1], o1 + g1 * sub)
            if y1 <= y0:
                continue
            for k in range(rng[2, 0], rng[2, 1]):
                z0, z1 = max(ez[k], o2), min(ez[k + 1], o2 + g2 * sub)
                if z1 <= z0:
                    continue
                q = (i * ny + j) * nz + k
                for cx in range((x0 - o0) // sub, (x1 - 1 - o0) // sub + 1):
                    ax = max(x0 - o0 - cx * sub, 0)
                    bx = min(x1 - o0 - cx * sub, sub)
                    for cy in range((y0 - o1) // sub, (y1 - 1 - o1) // sub + 1):
                        ay = max(y0 - o1 - cy * sub, 0)
                        by = min(y1 - o1 - cy * sub, sub)
                        for cz in range((z0 - o2) // sub, (z1 - 1 - o2) // sub + 1):
                            az = max(z0 - o2 - cz * sub, 0)
                            bz = min(z1 - o2 - cz * sub, sub)
                            c = (cx * g1 + cy) * g2 + cz
                            sel = tables[0, ax, bx] & tables[1, ay, by] & tables[2, az, bz]
                            c_free[q] += np.float32(free[c]) * np.float32((bx - ax) * (by - ay) * (bz - az)) * inv
                            pc = p[c]
                            if (occ[c] & sel) != 0:
                                c_occ[q] = True
                                if pc > c_po[q]:
                                    c_po[q] = pc
                                    c_lab[q] = label[c]
                                    c_lpo[q] = lprob[c]
                            else:
                                pn = min(pc, tau)
                                if pn > c_pn[q]:
                                    c_pn[q] = pn
                                    c_lpn[q] = lprob[c]
