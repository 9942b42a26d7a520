"""GaussianStore.remove leaves the hash a rebuild from the centres makes, after moves and appends."""

from __future__ import annotations

import numpy as np

from gem_occ_ros.core.spatial_hash import EMPTY_KEY
from gem_occ_ros.core.store import GaussianStore


def _lists(s: GaussianStore) -> dict[int, list[int]]:
    _, nxt, keys, heads = s.hash_arrays
    out = {}
    for slot in np.flatnonzero(keys != EMPTY_KEY):
        rows, g = [], int(heads[slot])
        while g >= 0:
            rows.append(g)
            g = int(nxt[g])
        out[int(keys[slot])] = rows
    return out


def _rebuilt(s: GaussianStore) -> GaussianStore:
    # The same rows, hash linked from scratch from their centres.
    return GaussianStore.from_arrays(s.arrays(), cell_size=s.cell_size)


def test_removal_after_moves_leaves_the_lists_a_rebuild_makes():
    rng = np.random.default_rng(3)
    s = GaussianStore(0.1)
    s.append(mu=rng.uniform(0.0, 1.0, (4000, 3)))
    moved = rng.choice(s.n, 600, replace=False)
    s.mu[moved] += rng.normal(0.0, 0.08, (len(moved), 3)).astype(np.float32)
    s.relink(moved)  # moved rows go to the head of their new cell, out of row order
    s.append(mu=rng.uniform(0.0, 1.0, (500, 3)))
    # A whole region leaves (cells emptied), plus scattered rows.
    gone = (s.mu[:, 0] < 0.3) | (rng.random(s.n) < 0.1)
    kept = {k: v[~gone] for k, v in s.arrays().items()}
    s.remove(gone)
    ref = _rebuilt(s)
    np.testing.assert_array_equal(s.mu, kept["mu"])
    np.testing.assert_array_equal(s.prec, ref.prec)
    lists = _lists(s)
    assert lists == _lists(ref)  # no empty cells left, every list from its highest row down
    assert all(r == sorted(r, reverse=True) for r in lists.values())
    # Every Gaussian is found in the cell of its centre.
    cells = np.floor(s.mu.astype(np.float64) / s.cell_size).astype(np.int64)
    for g in rng.choice(s.n, 200, replace=False):
        key = next(k for k, rows in lists.items() if g in rows)
        assert key == int(s.hash_arrays[0][g])
        assert np.array_equal(cells[g], np.floor(s.mu[g].astype(np.float64) / s.cell_size).astype(np.int64))


def test_removing_everything_and_refilling():
    rng = np.random.default_rng(0)
    s = GaussianStore(0.1)
    s.append(mu=rng.uniform(0.0, 0.5, (300, 3)))
    s.remove(np.ones(s.n, dtype=bool))
    assert s.n == 0 and _lists(s) == {}
    s.append(mu=rng.uniform(0.0, 0.5, (50, 3)))
    assert _lists(s) == _lists(_rebuilt(s))
