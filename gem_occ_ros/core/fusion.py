"""Causal fusion of one observation's evidence into a GaussianStore (Appendix B.2).

1. Match: each evidence i looks at the memory Gaussians in those of the 2x2x2 hash cells nearest its centre
   that come within ``match_radius`` of it (``near_pair``: about half of them), keeps
   those within ``match_radius`` and takes the one with the smallest d_M = d^T Sigma_j^-1 d, if d_M < tau_m
   (ties to the lower index). Matching sees the memory as it was before this observation.
2. Fuse: evidence matched to the same memory Gaussian j is grouped by a stable counting sort on j, and the
   group is fused in one step, as one combined evidence: w' = lambda w + sum eta_i,
   mu' = (lambda w mu + sum eta_i mu_i) / w', p' = (lambda w p + sum eta_i p_i) / w',
   Sigma' = [lambda w (Sigma + d d^T) + sum eta_i (Sigma_i + d_i d_i^T)] / w' (moment-consistent), n += 1,
   l = clamp(l + mean(eta_i) Delta l_occ). With one evidence this is exactly B.2; with several it is B.2
   applied to their moment merge, so the result does not depend on pixel order and is race free.
   The log-odds step counts one observation per Gaussian (as OctoMap counts one hit per voxel per scan),
   so l does not depend on image resolution or stride.
   "No label" is a state of its own: evidence without a label has an all-zero class row, so it adds to w
   and to the geometry but no class mass, and a row of p sums to the labelled share of w (0: a Gaussian
   never labelled; 1: always labelled, where p' is B.2's Normalize(lambda w p + sum eta_i p_i)). The class
   distribution proper is p / sum(p), formed from labelled evidence only, each with its own weight.
3. Insert: unmatched evidence is binned into ``insert_voxel`` cells (in pixel order); each bin becomes one
   new Gaussian, the moment merge of its evidence, with l = mean(eta) Delta l_occ and n = 1.
Covariances whose rms axis exceeds ``max_sigma`` are scaled back to it, which keeps support bounded.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numba as nb
import numpy as np

from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.core.evidence import EvidenceBatch
from gem_occ_ros.core.gaussian_math import quad6
from gem_occ_ros.core.spatial_hash import cell_key, find_slot, insert_slot, near_pair, new_table
from gem_occ_ros.core.store import GaussianStore

__all__ = ["FuseStats", "fuse_evidence", "match_evidence"]


@dataclass
class FuseStats:
    """Counts of one fusion call."""

    evidence: int = 0
    matched: int = 0
    updated: int = 0
    inserted: int = 0


_MATCH_BLOCK = 256  # evidences per parallel task; neighbouring pixels mostly search the same hash cells


@nb.njit(cache=True, parallel=True, nogil=True)
def _match(
    ev_mu: np.ndarray, mu: np.ndarray, prec: np.ndarray, keys: np.ndarray, heads: np.ndarray, nxt: np.ndarray,
    inv_cell: float, radius2: float, tau_m: float,
) -> np.ndarray:  # fmt: skip
    m = ev_mu.shape[0]
    target = np.full(m, -1, dtype=np.int64)
    r_cells = math.sqrt(radius2) * inv_cell
    n_blocks = (m + _MATCH_BLOCK - 1) // _MATCH_BLOCK
    for b in nb.prange(n_blocks):
        # Evidence comes in pixel order, so consecutive evidences usually search the same cells: their
        # hash slots are looked up once per change of the cell range, not once per evidence.
        slots = np.empty(8, dtype=np.int64)
        n_slots = 0
        prev = (1 << 40, 0, 0, 0, 0, 0)
        for i in range(b * _MATCH_BLOCK, min(m, (b + 1) * _MATCH_BLOCK)):
            x, y, z = ev_mu[i, 0], ev_mu[i, 1], ev_mu[i, 2]
            # Only those of the 2x2x2 nearest cells that come within the radius (about half of them).
            x0, x1 = near_pair(x * inv_cell, r_cells)
            y0, y1 = near_pair(y * inv_cell, r_cells)
            z0, z1 = near_pair(z * inv_cell, r_cells)
            rng = (x0, x1, y0, y1, z0, z1)
            if rng != prev:
                prev = rng
                n_slots = 0
                for cx in range(x0, x1 + 1):
                    for cy in range(y0, y1 + 1):
                        for cz in range(z0, z1 + 1):
                            s = find_slot(keys, cell_key(cx, cy, cz))
                            if s >= 0:
                                slots[n_slots] = s
                                n_slots += 1
            best = -1
            bestd = tau_m
            for k in range(n_slots):
                g = heads[slots[k]]
                while g >= 0:
                    ex = x - mu[g, 0]
                    ey = y - mu[g, 1]
                    ez = z - mu[g, 2]
                    if ex * ex + ey * ey + ez * ez <= radius2:
                        d = quad6(prec[g], ex, ey, ez)
                        if d < bestd or (d == bestd and best >= 0 and g < best):
                            bestd = d
                            best = g
                    g = nxt[g]
            target[i] = best
    return target


@nb.njit(cache=True, nogil=True)
def _group(labels: np.ndarray, n_groups: int) -> tuple[np.ndarray, np.ndarray]:
    # Stable counting sort: members of group g are order[starts[g]:starts[g+1]], in input order.
    starts = np.zeros(n_groups + 1, dtype=np.int64)
    for i in range(labels.shape[0]):
        if labels[i] >= 0:
            starts[labels[i] + 1] += 1
    for g in range(n_groups):
        starts[g + 1] += starts[g]
    fill = starts[:-1].copy()
    order = np.empty(starts[n_groups], dtype=np.int64)
    for i in range(labels.shape[0]):
        g = labels[i]
        if g >= 0:
            order[fill[g]] = i
            fill[g] += 1
    return order, starts


@nb.njit(cache=True, parallel=True, nogil=True)
def _fuse_groups(
    order: np.ndarray, starts: np.ndarray, dest: np.ndarray, has_prior: bool, ev_mu: np.ndarray, ev_cov: np.ndarray,
    ev_prob: np.ndarray, ev_eta: np.ndarray,
    mu: np.ndarray, cov: np.ndarray, logodds: np.ndarray, prob: np.ndarray, weight: np.ndarray, count: np.ndarray,
    free_count: np.ndarray, stamp: np.ndarray,
    lam: float, dl_occ: float, lmin: float, lmax: float, max_var: float, now: float,
) -> None:  # fmt: skip
    # Group t (members order[starts[t]:starts[t+1]]) is fused into Gaussian dest[t]; a group without prior
    # (has_prior False) is a new Gaussian written at dest[t]. Each group writes only its own row: race free.
    n_c = ev_prob.shape[1]
    for t in nb.prange(dest.shape[0]):
        j = dest[t]
        a = lam * weight[j] if has_prior else 0.0
        s0 = starts[t]
        s1 = starts[t + 1]
        we = 0.0
        mx = my = mz = 0.0
        if has_prior:
            mx = a * mu[j, 0]
            my = a * mu[j, 1]
            mz = a * mu[j, 2]
        for q in range(s0, s1):
            i = order[q]
            e = ev_eta[i]
            we += e
            mx += e * ev_mu[i, 0]
            my += e * ev_mu[i, 1]
            mz += e * ev_mu[i, 2]
        wb = a + we
        if wb <= 0.0:
            continue
        mx /= wb
        my /= wb
        mz /= wb
        c0 = c1 = c2 = c3 = c4 = c5 = 0.0
        if has_prior:
            dx = mu[j, 0] - mx
            dy = mu[j, 1] - my
            dz = mu[j, 2] - mz
            c0 = a * (cov[j, 0] + dx * dx)
            c1 = a * (cov[j, 1] + dx * dy)
            c2 = a * (cov[j, 2] + dx * dz)
            c3 = a * (cov[j, 3] + dy * dy)
            c4 = a * (cov[j, 4] + dy * dz)
            c5 = a * (cov[j, 5] + dz * dz)
            for k in range(n_c):
                prob[j, k] = a * prob[j, k]
        else:
            for k in range(n_c):
                prob[j, k] = 0.0
        for q in range(s0, s1):
            i = order[q]
            e = ev_eta[i]
            dx = ev_mu[i, 0] - mx
            dy = ev_mu[i, 1] - my
            dz = ev_mu[i, 2] - mz
            c0 += e * (ev_cov[i, 0] + dx * dx)
            c1 += e * (ev_cov[i, 1] + dx * dy)
            c2 += e * (ev_cov[i, 2] + dx * dz)
            c3 += e * (ev_cov[i, 3] + dy * dy)
            c4 += e * (ev_cov[i, 4] + dy * dz)
            c5 += e * (ev_cov[i, 5] + dz * dz)
            for k in range(n_c):
                prob[j, k] += e * ev_prob[i, k]
        f = 1.0 / wb
        # Not normalized: the row sums to the labelled share of the weight (evidence without a label adds
        # weight but no class mass), which is B.2's Normalize when every evidence carries a label.
        for k in range(n_c):
            prob[j, k] *= f
        tr = (c0 + c3 + c5) * f / 3.0
        if tr > max_var:
            # Keep the support bounded: scale the merged covariance back to an rms axis of max_sigma.
            f *= max_var / tr
        cov[j, 0] = c0 * f
        cov[j, 1] = c1 * f
        cov[j, 2] = c2 * f
        cov[j, 3] = c3 * f
        cov[j, 4] = c4 * f
        cov[j, 5] = c5 * f
        mu[j, 0] = mx
        mu[j, 1] = my
        mu[j, 2] = mz
        eta_mean = we / (s1 - s0)
        l0 = logodds[j] if has_prior else 0.0
        logodds[j] = min(max(l0 + eta_mean * dl_occ, lmin), lmax)
        weight[j] = wb
        count[j] = count[j] + 1 if has_prior else 1
        if not has_prior:
            free_count[j] = 0
        stamp[j] = now


@nb.njit(cache=True, nogil=True)
def _bin_unmatched(ev_mu: np.ndarray, target: np.ndarray, inv_vox: float) -> tuple[np.ndarray, int]:
    # Group id per unmatched evidence, numbered in order of first appearance (pixel order): deterministic.
    m = ev_mu.shape[0]
    n_un = 0
    for i in range(m):
        if target[i] < 0:
            n_un += 1
    keys = new_table(4 * n_un + 16)
    gid = np.full(keys.shape[0], -1, dtype=np.int64)
    label = np.full(m, -1, dtype=np.int64)
    n_groups = 0
    for i in range(m):
        if target[i] >= 0:
            continue
        k = cell_key(
            int(np.floor(ev_mu[i, 0] * inv_vox)),
            int(np.floor(ev_mu[i, 1] * inv_vox)),
            int(np.floor(ev_mu[i, 2] * inv_vox)),
        )
        s, new = insert_slot(keys, k)
        if new:
            gid[s] = n_groups
            n_groups += 1
        label[i] = gid[s]
    return label, n_groups


def match_evidence(store: GaussianStore, batch: EvidenceBatch, cfg: CoreConfig) -> np.ndarray:
    """(E,) int64 index of the memory Gaussian each evidence fuses into, -1 where none passes the gate."""
    if len(batch) == 0 or store.n == 0:
        return np.full(len(batch), -1, dtype=np.int64)
    _, nxt, keys, heads = store.hash_arrays
    return _match(
        batch.mu, store.mu, store.prec, keys, heads, nxt, store.inv_cell, cfg.match_radius**2, float(cfg.tau_m)
    )


def fuse_evidence(
    store: GaussianStore,
    batch: EvidenceBatch,
    cfg: CoreConfig,
    *,
    stamp: float = 0.0,
    target: np.ndarray | None = None,
) -> FuseStats:
    """Fuse ``batch`` into ``store`` in place (match, update, insert). ``target`` reuses a match_evidence result."""
    stats = FuseStats(evidence=len(batch))
    if len(batch) == 0:
        return stats
    if target is None:
        target = match_evidence(store, batch, cfg)
    s = store
    common = (
        batch.mu, batch.cov, batch.prob, batch.eta.astype(np.float64),
    )  # fmt: skip
    law = (float(cfg.decay), float(cfg.dl_occ), float(cfg.logodds_min), float(cfg.logodds_max), cfg.max_sigma**2)
    matched = target >= 0
    stats.matched = int(matched.sum())
    if stats.matched:
        order, starts = _group(target, s.n)
        sizes = np.diff(starts)
        dest = np.flatnonzero(sizes > 0)
        # Compact the per-Gaussian offsets to the updated Gaussians only.
        st = np.concatenate([starts[dest], [starts[-1]]])
        _fuse_groups(
            order, st, dest, True, *common,
            s.mu, s.cov, s.logodds, s.prob, s.weight, s.count, s.free_count, s.stamp,
            *law, float(stamp),
        )  # fmt: skip
        stats.updated = int(dest.size)
        s.refresh_precisions(dest)
        s.relink(dest)
    if stats.matched < len(batch):
        label, n_new = _bin_unmatched(batch.mu, target, 1.0 / cfg.insert_voxel)
        order, starts = _group(label, n_new)
        s.reserve(n_new)
        dest = np.arange(s.n, s.n + n_new, dtype=np.int64)
        r = s.raw
        _fuse_groups(
            order, starts, dest, False, *common,
            r("mu"), r("cov"), r("logodds"), r("prob"), r("weight"), r("count"), r("free_count"), r("stamp"),
            *law, float(stamp),
        )  # fmt: skip
        s.commit_appended(n_new)
        stats.inserted = int(n_new)
    return stats
