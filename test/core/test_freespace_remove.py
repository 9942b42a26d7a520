"""FreeSpaceCache.remove: the voxels left answer as a cache built from them alone."""

from __future__ import annotations

import numpy as np

from gem_occ_ros.core.freespace import FreeSpaceCache
from gem_occ_ros.core.spatial_hash import pack_keys


def _cache(rng: np.random.Generator, n: int) -> tuple[FreeSpaceCache, dict[str, np.ndarray]]:
    # Voxels of a dense block: neighbouring keys collide into long probe runs, which removal must repair.
    ijk = np.unique(rng.integers(0, 40, (n, 3)), axis=0)
    a = {
        "keys": pack_keys(ijk),
        "counts": rng.integers(1, 9, len(ijk)).astype(np.int64),
        "masks": rng.integers(1, 2**62, len(ijk)).astype(np.int64),
    }
    c = FreeSpaceCache(0.1)
    c.extend_arrays(a)  # grown by inserts, as the active free cache is
    return c, a


def _sorted(a: dict[str, np.ndarray]) -> tuple[np.ndarray, ...]:
    o = np.argsort(a["keys"])
    return a["keys"][o], a["counts"][o], a["masks"][o]


def test_removed_voxels_are_gone_and_the_rest_answers_as_before():
    rng = np.random.default_rng(0)
    c, a = _cache(rng, 30000)
    gone = rng.random(len(a["keys"])) < 0.4
    gone_keys = np.concatenate([a["keys"][gone], pack_keys(np.array([[99, 99, 99]]))])  # one never held
    assert c.remove(gone_keys) == int(gone.sum())
    kept = {k: v[~gone] for k, v in a.items()}
    assert len(c) == len(kept["keys"])
    for x, y in zip(_sorted(c.arrays()), _sorted(kept)):
        np.testing.assert_array_equal(x, y)
    pts = rng.uniform(0.0, 4.0, (20000, 3))
    ref = FreeSpaceCache.from_arrays(kept, voxel=0.1)
    np.testing.assert_array_equal(c.is_free(pts), ref.is_free(pts))
    assert c.is_free(pts).any()


def test_removing_almost_everything_shrinks_the_table():
    rng = np.random.default_rng(1)
    c, a = _cache(rng, 20000)
    big = c.memory_bytes()
    keep = 100
    c.remove(a["keys"][keep:])
    assert len(c) == keep and c.memory_bytes() < big / 8
    for x, y in zip(_sorted(c.arrays()), _sorted({k: v[:keep] for k, v in a.items()})):
        np.testing.assert_array_equal(x, y)
