"""Merge and prune of memory Gaussians (Appendix B.3), bounded in time per call.

Each call visits at most ``maintenance_budget`` Gaussians, starting at a cursor that walks round the store,
so a large map is maintained a slice at a time. For a visited Gaussian a:

- prune it when its log-odds fell below ``prune_logodds``, or it has negative log-odds and was contradicted
  by free space ``prune_free_count`` times, or the normalized entropy of its class distribution (formed
  from labelled evidence only, see ``fusion``) exceeds ``prune_entropy`` after about ``prune_min_obs``
  labelled observations (count times labelled share). Geometry seen without labels never meets the
  entropy rule; ``prune_entropy`` 1.0 switches the rule off;
- otherwise merge into it the best compatible neighbour b (smallest d^T (Sigma_a + Sigma_b)^-1 d) among
  Gaussians within ``merge_radius`` with overlap below ``merge_mahalanobis``, symmetric KL of the class
  distributions below ``tau_sem`` (when both carry a label; one without a label is compatible with any),
  and a merged rms axis within ``max_sigma``. The merge is the fusion rule with weights w_a, w_b
  (lambda = 1): moment-consistent mu / Sigma, weighted p (so labelled shares combine too) and l,
  w = w_a + w_b, n = max, free count = min.

The merge loop is sequential in index order, so results are deterministic.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.core.gaussian_math import inv6, quad6, skl_rows
from gem_occ_ros.core.spatial_hash import cell_key, find_slot
from gem_occ_ros.core.store import GaussianStore

__all__ = ["MaintenanceStats", "maintain", "prune_mask", "semantic_entropy"]


@dataclass
class MaintenanceStats:
    """Result of one maintenance call."""

    visited: int = 0
    merged: int = 0
    pruned: int = 0
    cursor: int = 0


def semantic_entropy(prob: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(normalized entropy H(p / s) / ln C, labelled share s = sum(p)) of class rows; entropy 0 where s = 0."""
    p = np.asarray(prob, dtype=np.float64)
    share = p.sum(axis=1)
    q = np.clip(p / np.maximum(share, 1e-12)[:, None], 1e-12, 1.0)
    ent = -(q * np.log(q)).sum(axis=1) / math.log(p.shape[1])
    return np.where(share > 0, ent, 0.0), share


def prune_mask(store: GaussianStore, idx: np.ndarray, cfg: CoreConfig) -> np.ndarray:
    """Bool mask over ``idx``: which of these Gaussians the prune rules remove."""
    lo = store.logodds[idx]
    out = (lo < cfg.prune_logodds) | ((store.free_count[idx] >= cfg.prune_free_count) & (lo < 0))
    if cfg.prune_entropy < 1.0:
        # Only labelled evidence counts: a Gaussian never labelled has no semantics to be uncertain about.
        ent, share = semantic_entropy(store.prob[idx])
        labelled_obs = store.count[idx] * share
        out |= (ent > cfg.prune_entropy) & (labelled_obs >= cfg.prune_min_obs - 1e-6)
    return out


@nb.njit(cache=True, inline="always")
def _row_sum(prob: np.ndarray, g: int) -> float:
    # The labelled share of Gaussian g (0: it never had a label).
    s = 0.0
    for c in range(prob.shape[1]):
        s += prob[g, c]
    return s


@nb.njit(cache=True, nogil=True)
def _merge(
    visit: np.ndarray, dead: np.ndarray, mu: np.ndarray, cov: np.ndarray, logodds: np.ndarray, prob: np.ndarray,
    weight: np.ndarray, count: np.ndarray, free_count: np.ndarray, stamp: np.ndarray,
    keys: np.ndarray, heads: np.ndarray, nxt: np.ndarray, inv_cell: float, radius2: float, maha: float, tau_sem: float,
    max_var: float,
) -> int:  # fmt: skip
    merged = 0
    n_c = prob.shape[1]
    for t in range(visit.shape[0]):
        a = visit[t]
        if dead[a]:
            continue
        x, y, z = mu[a, 0], mu[a, 1], mu[a, 2]
        labelled_a = _row_sum(prob, a) > 0.0
        bx = int(np.floor(x * inv_cell - 0.5))
        by = int(np.floor(y * inv_cell - 0.5))
        bz = int(np.floor(z * inv_cell - 0.5))
        best = -1
        bestd = maha
        for dx in range(2):
            for dy in range(2):
                for dz in range(2):
                    s = find_slot(keys, cell_key(bx + dx, by + dy, bz + dz))
                    if s < 0:
                        continue
                    g = heads[s]
                    while g >= 0:
                        if g != a and not dead[g]:
                            ex = mu[g, 0] - x
                            ey = mu[g, 1] - y
                            ez = mu[g, 2] - z
                            if ex * ex + ey * ey + ez * ez <= radius2:
                                p = inv6(
                                    cov[a, 0] + cov[g, 0], cov[a, 1] + cov[g, 1], cov[a, 2] + cov[g, 2],
                                    cov[a, 3] + cov[g, 3], cov[a, 4] + cov[g, 4], cov[a, 5] + cov[g, 5],
                                )  # fmt: skip
                                d = quad6(p, ex, ey, ez)
                                if (d < bestd or (d == bestd and best >= 0 and g < best)) and (
                                    not labelled_a
                                    or _row_sum(prob, g) <= 0.0
                                    or skl_rows(prob[a], prob[g], 1e-6) < tau_sem
                                ):
                                    wa = weight[a]
                                    wg = weight[g]
                                    W = wa + wg
                                    # Merged spread: weighted covariances plus the spread of the centres.
                                    tr = (
                                        wa * (cov[a, 0] + cov[a, 3] + cov[a, 5])
                                        + wg * (cov[g, 0] + cov[g, 3] + cov[g, 5])
                                    ) / W + wa * wg / (W * W) * (ex * ex + ey * ey + ez * ez)
                                    if tr / 3.0 <= max_var:
                                        bestd = d
                                        best = g
                        g = nxt[g]
        if best < 0:
            continue
        b = best
        wa = weight[a]
        wb = weight[b]
        W = wa + wb
        if W <= 0.0:
            continue
        m = np.empty(3)
        for k in range(3):
            m[k] = (wa * mu[a, k] + wb * mu[b, k]) / W
        da = np.empty(3)
        db = np.empty(3)
        for k in range(3):
            da[k] = mu[a, k] - m[k]
            db[k] = mu[b, k] - m[k]
        pairs = ((0, 0), (0, 1), (0, 2), (1, 1), (1, 2), (2, 2))
        for q in range(6):
            i, j = pairs[q]
            cov[a, q] = (wa * (cov[a, q] + da[i] * da[j]) + wb * (cov[b, q] + db[i] * db[j])) / W
        for k in range(3):
            mu[a, k] = m[k]
        for c in range(n_c):
            prob[a, c] = (wa * prob[a, c] + wb * prob[b, c]) / W
        logodds[a] = (wa * logodds[a] + wb * logodds[b]) / W
        weight[a] = W
        count[a] = max(count[a], count[b])
        free_count[a] = min(free_count[a], free_count[b])
        stamp[a] = max(stamp[a], stamp[b])
        dead[b] = True
        merged += 1
    return merged


def maintain(
    store: GaussianStore,
    cfg: CoreConfig,
    *,
    cursor: int = 0,
    budget: int | None = None,
    visit: np.ndarray | None = None,
) -> MaintenanceStats:
    """Prune and merge a slice of ``store`` in place; returns counts and the cursor for the next call.

    ``visit``: the (sorted) rows to visit instead of the ``budget`` rows from ``cursor`` on (they may still
    merge with any neighbour).
    """
    n = store.n
    if n == 0:
        return MaintenanceStats(cursor=0)
    budget = int(cfg.maintenance_budget if budget is None else budget)
    start = int(cursor) % n
    if visit is None:
        visit = (start + np.arange(min(budget, n), dtype=np.int64)) % n
    else:
        visit = np.asarray(visit, dtype=np.int64)
        start = 0
        if visit.size == 0:
            return MaintenanceStats(cursor=int(cursor))
    dead = np.zeros(n, dtype=bool)
    dead[visit[prune_mask(store, visit, cfg)]] = True
    pruned = int(dead.sum())
    _, nxt, keys, heads = store.hash_arrays
    s = store
    merged = int(
        _merge(
            visit, dead, s.mu, s.cov, s.logodds, s.prob, s.weight, s.count, s.free_count, s.stamp,
            keys, heads, nxt, s.inv_cell, cfg.merge_radius**2, float(cfg.merge_mahalanobis), float(cfg.tau_sem),
            cfg.max_sigma**2,
        )
    )  # fmt: skip
    # The next call starts after the visited slice. A removal moves the last rows into its holes, so a few
    # rows not yet visited this round may land before the cursor: they are visited on the next round.
    end = start + int(visit.size)
    next_cursor = end if end < n - pruned - merged else 0
    if merged:
        # Merge changed mu and cov of survivors among the visited: their cached inverses and their hash
        # cells follow before the removal.
        alive = visit[~dead[visit]]
        store.refresh_precisions(alive)
        store.relink(alive)
    if merged or pruned:
        store.remove(dead)
    return MaintenanceStats(visited=int(visit.size), merged=merged, pruned=pruned, cursor=next_cursor)
