"""Causal fusion of one observation's evidence into a GaussianStore (Appendix B.2).

1. Match: each evidence i keeps the memory Gaussians within ``match_radius`` of it and takes the one with
   the smallest d_M = d^T Sigma_j^-1 d, if d_M < tau_m (ties to the lower index). Candidates are found per
   run of neighbouring evidences (consecutive pixels whose bounding box stays within hash_cell - radius):
   the Gaussians of the run's box widened by the radius are gathered from the hash once, so each evidence
   tests a few nearby Gaussians instead of whole 0.1 m cells. Matching sees the memory as it was before
   this observation.
2. Fuse: evidence matched to the same memory Gaussian j is grouped by a stable counting sort on j (one
   sort and one parallel pass together with the bins of step 3), and the group is fused in one step, as
   one combined evidence: w' = lambda w + sum eta_i,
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
from gem_occ_ros.core.gaussian_math import quad6, quad6_of
from gem_occ_ros.core.spatial_hash import cell_key, find_slot, insert_slot, new_table
from gem_occ_ros.core.store import GaussianStore

__all__ = ["FuseStats", "fuse_evidence", "match_evidence"]


@dataclass
class FuseStats:
    """Counts of one fusion call."""

    evidence: int = 0
    matched: int = 0
    updated: int = 0
    inserted: int = 0


_MATCH_BLOCK = 1024  # evidences per parallel task (a run ends at a task's end: fewer, longer tasks cut fewer runs)
_RUN_CANDIDATES = 512  # candidates one run keeps in its buffer; a run with more reads them from the lists


@nb.njit(cache=True, inline="always")
def _better(d: float, g: int, bestd: float, best: int) -> bool:
    # Smallest d_M wins, ties to the lower index: the answer does not depend on the order candidates come in.
    return d < bestd or (d == bestd and best >= 0 and g < best)


@nb.njit(cache=True, parallel=True, nogil=True)
def _match(
    ev_mu: np.ndarray, mu: np.ndarray, prec: np.ndarray, keys: np.ndarray, heads: np.ndarray, nxt: np.ndarray,
    inv_cell: float, radius2: float, tau_m: float, run_extent: float,
) -> np.ndarray:  # fmt: skip
    m = ev_mu.shape[0]
    target = np.full(m, -1, dtype=np.int64)
    # Slack keeps a centre that passes the radius test after float rounding inside the run's box.
    r = math.sqrt(radius2) + 1e-9
    n_blocks = (m + _MATCH_BLOCK - 1) // _MATCH_BLOCK
    for b in nb.prange(n_blocks):
        # Candidates field by field, one contiguous array each (centre gx, gy, gz, inverse covariance p0..p5,
        # and dm, each one's d_M for the evidence at hand), gathered once per run, not once per evidence: a
        # branch-free loop over such arrays vectorizes.
        gx, gy, gz = np.empty(_RUN_CANDIDATES), np.empty(_RUN_CANDIDATES), np.empty(_RUN_CANDIDATES)
        p0, p1, p2 = np.empty(_RUN_CANDIDATES), np.empty(_RUN_CANDIDATES), np.empty(_RUN_CANDIDATES)
        p3, p4, p5 = np.empty(_RUN_CANDIDATES), np.empty(_RUN_CANDIDATES), np.empty(_RUN_CANDIDATES)
        dm = np.empty(_RUN_CANDIDATES)
        cand_g = np.empty(_RUN_CANDIDATES, dtype=np.int64)
        slots = np.empty(27, dtype=np.int64)
        n_slots = 0
        prev = (1 << 40, 0, 0, 0, 0, 0)
        i = b * _MATCH_BLOCK
        end = min(m, (b + 1) * _MATCH_BLOCK)
        while i < end:
            # A run: consecutive evidences (neighbouring pixels) whose bounding box stays within run_extent.
            # Its candidates, the Gaussians of the box widened by the radius, are gathered once from the
            # hash lists into a small contiguous buffer; each evidence of the run then scans only those.
            lx = hx = ev_mu[i, 0]
            ly = hy = ev_mu[i, 1]
            lz = hz = ev_mu[i, 2]
            j = i + 1
            while j < end:
                nlx, nhx = min(lx, ev_mu[j, 0]), max(hx, ev_mu[j, 0])
                nly, nhy = min(ly, ev_mu[j, 1]), max(hy, ev_mu[j, 1])
                nlz, nhz = min(lz, ev_mu[j, 2]), max(hz, ev_mu[j, 2])
                # Bitwise on purpose: one branch instead of three hard-to-predict ones.
                if (nhx - nlx > run_extent) | (nhy - nly > run_extent) | (nhz - nlz > run_extent):
                    break
                lx, hx, ly, hy, lz, hz = nlx, nhx, nly, nhy, nlz, nhz
                j += 1
            lx, hx, ly, hy, lz, hz = lx - r, hx + r, ly - r, hy + r, lz - r, hz + r
            x0, x1 = int(np.floor(lx * inv_cell)), int(np.floor(hx * inv_cell))
            y0, y1 = int(np.floor(ly * inv_cell)), int(np.floor(hy * inv_cell))
            z0, z1 = int(np.floor(lz * inv_cell)), int(np.floor(hz * inv_cell))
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
            n_c = 0
            for t in range(n_slots):
                g = heads[slots[t]]
                while g >= 0 and n_c <= _RUN_CANDIDATES:
                    px, py, pz = mu[g, 0], mu[g, 1], mu[g, 2]
                    if (px >= lx) & (px <= hx) & (py >= ly) & (py <= hy) & (pz >= lz) & (pz <= hz):
                        if n_c < _RUN_CANDIDATES:
                            gx[n_c] = px
                            gy[n_c] = py
                            gz[n_c] = pz
                            p0[n_c] = prec[g, 0]
                            p1[n_c] = prec[g, 1]
                            p2[n_c] = prec[g, 2]
                            p3[n_c] = prec[g, 3]
                            p4[n_c] = prec[g, 4]
                            p5[n_c] = prec[g, 5]
                            cand_g[n_c] = g
                        n_c += 1
                    g = nxt[g]
            for e in range(i, j):
                x, y, z = ev_mu[e, 0], ev_mu[e, 1], ev_mu[e, 2]
                best = -1
                bestd = tau_m
                if n_c <= _RUN_CANDIDATES:
                    # d_M of every candidate (+inf outside the radius: it never wins), then the best of them.
                    for k in range(n_c):
                        ex = x - gx[k]
                        ey = y - gy[k]
                        ez = z - gz[k]
                        d = quad6_of(p0[k], p1[k], p2[k], p3[k], p4[k], p5[k], ex, ey, ez)
                        dm[k] = d if ex * ex + ey * ey + ez * ez <= radius2 else np.inf
                    for k in range(n_c):
                        if _better(dm[k], cand_g[k], bestd, best):
                            bestd = dm[k]
                            best = cand_g[k]
                else:
                    for t in range(n_slots):
                        g = heads[slots[t]]
                        while g >= 0:
                            ex = x - mu[g, 0]
                            ey = y - mu[g, 1]
                            ez = z - mu[g, 2]
                            if ex * ex + ey * ey + ez * ez <= radius2:
                                d = quad6(prec[g], ex, ey, ez)
                                if _better(d, g, bestd, best):
                                    bestd = d
                                    best = g
                            g = nxt[g]
                target[e] = best
            i = j
    return target


@nb.njit(cache=True, nogil=True)
def _group(
    ev_mu: np.ndarray, target: np.ndarray, n_prior: int, inv_vox: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
    # The row each evidence fuses into: its match, or n_prior + the bin of unmatched evidence it falls in
    # (bins numbered in order of first appearance, i.e. pixel order: deterministic). Evidence is grouped
    # by row with a stable counting sort, groups numbered by first appearance too, so consecutive groups
    # read neighbouring evidence (pixels), which keeps the fusion pass in cache. Group t fuses into row
    # dest[t], members order[starts[t]:starts[t+1]] in input order. Returns (order, starts, dest, new bins).
    m = ev_mu.shape[0]
    n_un = 0
    for i in range(m):
        if target[i] < 0:
            n_un += 1
    keys = new_table(4 * n_un + 16)
    bin_group = np.empty(keys.shape[0], dtype=np.int64)
    row_group = np.full(n_prior, -1, dtype=np.int64)
    group = np.empty(m, dtype=np.int64)
    dest = np.empty(m, dtype=np.int64)
    size = np.zeros(m + 1, dtype=np.int64)
    n_groups = 0
    n_new = 0
    for i in range(m):
        j = target[i]
        if j >= 0:
            t = row_group[j]
            if t < 0:
                t = n_groups
                row_group[j] = t
                dest[t] = j
                n_groups += 1
        else:
            k = cell_key(
                int(np.floor(ev_mu[i, 0] * inv_vox)),
                int(np.floor(ev_mu[i, 1] * inv_vox)),
                int(np.floor(ev_mu[i, 2] * inv_vox)),
            )
            s, new = insert_slot(keys, k)
            if new:
                t = n_groups
                bin_group[s] = t
                dest[t] = n_prior + n_new
                n_groups += 1
                n_new += 1
            else:
                t = bin_group[s]
        group[i] = t
        size[t + 1] += 1
    starts = np.cumsum(size[: n_groups + 1])
    fill = starts[:n_groups].copy()
    order = np.empty(m, dtype=np.int64)
    for i in range(m):
        t = group[i]
        order[fill[t]] = i
        fill[t] += 1
    return order, starts, dest[:n_groups].copy(), n_new


@nb.njit(cache=True, parallel=True, nogil=True)
def _fuse_groups(
    order: np.ndarray, starts: np.ndarray, dest: np.ndarray, n_prior: int, ev_mu: np.ndarray, ev_cov: np.ndarray,
    ev_prob: np.ndarray, ev_eta: np.ndarray,
    mu: np.ndarray, cov: np.ndarray, logodds: np.ndarray, prob: np.ndarray, weight: np.ndarray, count: np.ndarray,
    free_count: np.ndarray, stamp: np.ndarray,
    lam: float, dl_occ: float, lmin: float, lmax: float, max_var: float, now: float,
) -> None:  # fmt: skip
    # Group t (members order[starts[t]:starts[t+1]]) is fused into Gaussian dest[t]; a group with
    # dest[t] >= n_prior has no prior and is a new Gaussian written at dest[t]. Each group writes only its
    # own row: race free.
    n_c = ev_prob.shape[1]
    for t in nb.prange(dest.shape[0]):
        j = dest[t]
        has_prior = j < n_prior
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


def match_evidence(store: GaussianStore, batch: EvidenceBatch, cfg: CoreConfig) -> np.ndarray:
    """(E,) int64 index of the memory Gaussian each evidence fuses into, -1 where none passes the gate."""
    if len(batch) == 0 or store.n == 0:
        return np.full(len(batch), -1, dtype=np.int64)
    _, nxt, keys, heads = store.hash_arrays
    # A run's box, widened by the radius on both sides, then spans at most 3 hash cells per axis (the 27 slots
    # of a run; radius <= hash_cell / 2). Longer runs share one gather among more evidences but give each
    # more candidates; the room's frames match fastest near this extent (0.06-0.08 m at 0.1 m cells).
    run_extent = max(store.cell_size - cfg.match_radius, 0.0)
    return _match(
        batch.mu, store.mu, store.prec, keys, heads, nxt, store.inv_cell, cfg.match_radius**2, float(cfg.tau_m),
        run_extent,
    )  # fmt: skip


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
    n0 = s.n
    order, starts, dest, n_new = _group(batch.mu, target, n0, 1.0 / cfg.insert_voxel)
    s.reserve(n_new)
    r = s.raw
    # One pass fuses matched groups into their Gaussians and writes each new bin at row n0 + bin.
    _fuse_groups(
        order, starts, dest, n0, batch.mu, batch.cov, batch.prob, batch.eta.astype(np.float64),
        r("mu"), r("cov"), r("logodds"), r("prob"), r("weight"), r("count"), r("free_count"), r("stamp"),
        float(cfg.decay), float(cfg.dl_occ), float(cfg.logodds_min), float(cfg.logodds_max), cfg.max_sigma**2,
        float(stamp),
    )  # fmt: skip
    prior = dest < n0
    # Ascending, as the hash's relinking and the precision refresh walk them.
    updated = np.sort(dest[prior])
    n_upd = int(updated.size)
    stats.matched = int(np.count_nonzero(target >= 0))
    stats.updated = n_upd
    if n_upd:
        s.refresh_precisions(updated)
        s.relink(updated)
    if n_new:
        s.commit_appended(n_new)
    stats.inserted = int(n_new)
    return stats
