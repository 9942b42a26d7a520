"""Free space of dense boxes rasterized from voxels: the same cells as a point lookup on every cell centre."""

from __future__ import annotations

import numpy as np
import pytest

from gem_occ_ros.core import free_raster
from gem_occ_ros.core.freespace import FreeSpaceCache
from gem_occ_ros.core.query import box_centres
from gem_occ_ros.core.spatial_hash import pack_keys


def _cache(lo, hi, n: int, seed: int = 3) -> FreeSpaceCache:
    rng = np.random.default_rng(seed)
    ijk = np.unique(rng.integers(lo, hi, (n, 3)), axis=0)
    arrays = {
        "keys": pack_keys(ijk),
        "counts": rng.integers(1, 4, len(ijk)),
        "masks": rng.integers(-(2**63), 2**63 - 1, len(ijk)),
    }
    return FreeSpaceCache.from_arrays(arrays, voxel=0.1)


def _raster_equals_lookups(cache, bmin, extent, res, min_count, monkeypatch, *, unused: str) -> None:
    """Rasterize a box with the kernel ``unused`` disabled; the cells must be the point lookups' ones."""
    calls = []
    monkeypatch.setattr(free_raster, unused, lambda *a: calls.append(a))
    bmin = np.asarray(bmin, float)
    shape = tuple(int(v) for v in np.ceil(np.asarray(extent, float) / res))
    out = np.zeros(int(np.prod(shape)), bool)
    cache.rasterize(bmin, shape, res, min_count=min_count, out=out)
    ref = cache.is_free(box_centres(bmin, shape, res), min_count=min_count)
    assert not calls, f"{unused} must not run for this box"
    assert ref.any() and not ref.all()
    assert np.array_equal(out, ref)


@pytest.mark.parametrize("res", [0.03, 0.05, 0.1])
def test_small_box_in_a_large_map_probes_and_matches_point_lookups(res, monkeypatch):
    # 60k voxels over 12 x 12 x 2.5 m; the box (1 m a side) has ~1500 voxels: the probe path.
    cache = _cache([-60, -60, 0], [60, 60, 25], 60_000)
    _raster_equals_lookups(cache, [0.37, -0.52, 0.31], [1.0, 1.1, 0.9], res, 2, monkeypatch, unused="_raster_scan")


@pytest.mark.parametrize("res", [0.05, 0.2])
def test_box_larger_than_the_map_scans_and_matches_point_lookups(res, monkeypatch):
    cache = _cache([-5, -5, 0], [25, 25, 12], 3000)
    _raster_equals_lookups(cache, [-0.83, -0.61, -0.17], [3.6, 3.4, 1.5], res, 1, monkeypatch, unused="_raster_lookup")


def test_empty_cache_leaves_the_grid_untouched():
    out = np.zeros(8, bool)
    FreeSpaceCache(0.1).rasterize(np.zeros(3), (2, 2, 2), 0.05, min_count=1, out=out)
    assert not out.any()
