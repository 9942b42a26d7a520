"""GaussianStore.remove keeps the rows not removed and leaves the lists a rebuild from the centres makes."""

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
        if rows:  # a cell emptied by a removal may keep its key, with an empty list
            out[int(keys[slot])] = rows
    return out


def _rows(a: dict[str, np.ndarray]) -> np.ndarray:
    # Every field of every row, rows in a canonical order (a removal does not keep the order of the rest).
    flat = np.concatenate([v.reshape(len(v), -1).astype(np.float64) for _, v in sorted(a.items())], axis=1)
    return flat[np.lexsort(flat.T[::-1])]


def _rebuilt(s: GaussianStore) -> GaussianStore:
    # The same rows, hash linked from scratch from their centres.
    return GaussianStore.from_arrays(s.arrays(), cell_size=s.cell_size)


def test_removal_after_moves_leaves_the_lists_a_rebuild_makes():
    rng = np.random.default_rng(3)
    s = GaussianStore(0.1)
    s.append(mu=rng.uniform(0.0, 1.0, (4000, 3)))
    moved = rng.choice(s.n, 600, replace=False)
    s.mu[moved] += rng.normal(0.0, 0.08, (len(moved), 3)).astype(np.float32)
    s.relink(moved)
    s.append(mu=rng.uniform(0.0, 1.0, (500, 3)))
    # A whole region leaves (cells emptied), plus scattered rows.
    gone = (s.mu[:, 0] < 0.3) | (rng.random(s.n) < 0.1)
    kept = {k: v[~gone] for k, v in s.arrays().items()}
    s.remove(gone)
    ref = _rebuilt(s)
    np.testing.assert_array_equal(_rows(s.arrays()), _rows(kept))
    np.testing.assert_array_equal(s.prec, ref.prec)
    lists = _lists(s)
    assert lists == _lists(ref)  # every list from its highest row down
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


def test_lists_stay_as_a_rebuild_makes_them_through_moves_appends_and_removals():
    # The order a cell's Gaussians are summed in is the order of its list: a live store and the same rows
    # loaded from a file (hash rebuilt) must answer alike whatever happened to the live one.
    rng = np.random.default_rng(7)
    s = GaussianStore(0.1)
    s.append(mu=rng.uniform(0.0, 1.0, (3000, 3)))
    for _ in range(20):
        moved = rng.choice(s.n, 200, replace=False)
        s.mu[moved] += rng.normal(0.0, 0.05, (len(moved), 3)).astype(np.float32)
        s.relink(moved)
        s.append(mu=rng.uniform(0.0, 1.0, (150, 3)))
        s.remove(rng.choice(s.n, 180, replace=False))
        assert _lists(s) == _lists(_rebuilt(s))
    assert s.n == 3000 - 20 * 30
