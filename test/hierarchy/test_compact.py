"""Compact inactive storage and free-space rasterization agree with the core's live structures."""

from __future__ import annotations

import numpy as np

from gem_occ_ros.core.freespace import FreeSpaceCache
from gem_occ_ros.core.query import box_centres
from gem_occ_ros.core.spatial_hash import pack_keys
from gem_occ_ros.core.store import GaussianStore
from gem_occ_ros.hierarchy.compact import CompactFree, CompactGaussians
from gem_occ_ros.labels import NUM_CLASSES


def _store(n: int = 500, seed: int = 0) -> GaussianStore:
    rng = np.random.default_rng(seed)
    mu = rng.uniform([2.0, -3.0, 0.0], [8.0, 3.0, 2.5], (n, 3))
    s = rng.uniform(0.015, 0.033, (n, 3))
    cov = np.stack([s[:, 0] ** 2, np.zeros(n), np.zeros(n), s[:, 1] ** 2, np.zeros(n), s[:, 2] ** 2], axis=1)
    prob = rng.dirichlet(np.ones(NUM_CLASSES) * 0.3, n)
    return GaussianStore.from_arrays(
        {"mu": mu, "cov": cov, "prob": prob, "logodds": rng.uniform(-2, 3.5, n), "weight": rng.uniform(0.5, 40, n),
         "count": rng.integers(1, 100, n), "free_count": rng.integers(0, 9, n), "stamp": rng.uniform(0, 1e3, n)},
        cell_size=0.1,
    )  # fmt: skip


def test_float16_encoding_round_trips_within_its_precision():
    st = _store()
    c = CompactGaussians.from_store(st, anchor=np.array([5.0, 0.0, 0.0]), float16=True)
    a = c.to_arrays()
    assert c.memory_bytes() <= 45 * st.n
    # Rows are stored in the order of their x centre (dense queries binary-search x-slabs).
    ref = {k: v[np.argsort(st.mu[:, 0], kind="stable")] for k, v in st.arrays().items()}
    assert np.all(np.diff(a["mu"][:, 0]) >= 0)
    assert np.abs(a["mu"] - ref["mu"]).max() <= 0.6e-3
    assert np.allclose(a["cov"], ref["cov"], rtol=2e-3, atol=1e-8)
    assert np.abs(a["logodds"] - ref["logodds"]).max() < 5e-3
    assert np.allclose(a["prob"].sum(axis=1), 1.0, atol=1e-5)
    assert np.array_equal(a["prob"].argmax(axis=1), ref["prob"].argmax(axis=1))
    assert np.array_equal(a["count"], ref["count"]) and np.array_equal(a["free_count"], ref["free_count"])
    # Stamps keep full precision at ROS epoch times (float32 would be 128 s coarse there).
    st.stamp[:] = 1.7e9 + np.arange(st.n) * 0.1
    ep = CompactGaussians.from_store(st, anchor=np.array([5.0, 0.0, 0.0]), float16=True).to_arrays()
    assert np.array_equal(np.sort(ep["stamp"]), np.sort(st.stamp))
    ref = {k: v[np.argsort(st.mu[:, 0], kind="stable")] for k, v in st.arrays().items()}
    full = CompactGaussians.from_store(st, anchor=np.zeros(3), float16=False).to_arrays()
    assert all(np.array_equal(full[k], v) for k, v in ref.items())


def _shared_store(n: int = 3000, seed: int = 4) -> GaussianStore:
    # Rows scaled to a labelled share: never labelled (0), partly (0.3), always (1).
    st = _store(n, seed=seed)
    st.prob[:] *= np.resize(np.array([0.0, 0.3, 1.0], np.float32), n)[:, None]
    return st


def test_the_labelled_share_survives_compaction():
    st = _shared_store(600)
    share = st.prob.sum(axis=1)
    c = CompactGaussians.from_store(st, anchor=np.array([5.0, 0.0, 0.0]), float16=True)
    a = c.to_arrays()
    order = np.argsort(st.mu[:, 0], kind="stable")
    assert np.abs(a["prob"].sum(axis=1) - share[order]).max() <= 0.5 / 255 + 1e-6
    assert np.all(a["prob"][share[order] == 0] == 0.0)
    lab = share[order] > 0
    assert np.array_equal(a["prob"][lab].argmax(axis=1), st.prob[order][lab].argmax(axis=1))
    # Compact arrays without a share (map files of versions 1 and 2) decode as labelled.
    old = {k: v for k, v in c.arrays().items() if k != "share"}
    v2 = CompactGaussians(old, anchor=c.anchor, float16=True).to_arrays()
    assert np.allclose(v2["prob"][lab].sum(axis=1), 1.0, atol=1e-5)


def _free_cache(seed: int = 1) -> FreeSpaceCache:
    rng = np.random.default_rng(seed)
    n = 3000
    ijk = np.unique(rng.integers([-5, -5, 0], [25, 25, 12], (n, 3)), axis=0)
    keys = pack_keys(ijk)
    arrays = {
        "keys": keys,
        "counts": rng.integers(1, 4, len(keys)),
        "masks": rng.integers(-(2**63), 2**63 - 1, len(keys)),
    }
    return FreeSpaceCache.from_arrays(arrays, voxel=0.1)


def test_compact_free_answers_as_the_free_cache():
    fc = _free_cache()
    cf = CompactFree(**fc.arrays(), voxel=0.1)
    pts = np.random.default_rng(2).uniform([-0.6, -0.6, -0.1], [2.6, 2.6, 1.3], (20000, 3))
    for mc in (1, 2):
        assert np.array_equal(cf.is_free(pts, min_count=mc), fc.is_free(pts, min_count=mc))
    assert cf.memory_bytes() == 18 * len(cf)


def test_rasterized_free_equals_point_lookups_on_box_centres():
    fc = _free_cache()
    cf = CompactFree(**fc.arrays(), voxel=0.1)
    for bmin in (np.array([-0.33, -0.21, -0.05]), np.array([0.71, 0.4, 0.3])):
        for res in (0.05, 0.1, 0.2):
            shape = (40, 36, 14) if res == 0.05 else (22, 20, 8)
            ref = fc.is_free(box_centres(bmin, shape, res), min_count=2)
            assert ref.any() and not ref.all()
            # The active table as it is (empty slots skipped), and a submap's sorted voxels (x-range only).
            from_table = np.zeros(len(ref), bool)
            fc.rasterize(bmin, shape, res, min_count=2, out=from_table)
            from_sorted = np.zeros(len(ref), bool)
            cf.rasterize(bmin, shape, res, min_count=2, out=from_sorted)
            assert np.array_equal(from_table, ref), res
            assert np.array_equal(from_sorted, ref), res


def test_compact_splat_equals_the_decoded_store():
    from gem_occ_ros.core.config import CoreConfig
    from gem_occ_ros.core.query import accumulate_box_sums, box_sums, finish_box_sums

    st = _shared_store(3000, seed=4)
    c = CompactGaussians.from_store(st, anchor=np.array([5.0, 0.0, 1.0]), float16=True)
    decoded = GaussianStore.from_arrays(c.to_arrays(), cell_size=0.1)
    cfg = CoreConfig()
    # A box cutting through the Gaussians (x-slabs meet only some of them) and one around all of them.
    for bmin, shape, res in (
        (np.array([3.52, -1.0, 0.4]), (50, 40, 20), 0.05),
        (np.array([1.9, -3.1, -0.1]), (63, 63, 27), 0.1),
    ):
        a, b = box_sums(shape, NUM_CLASSES), box_sums(shape, NUM_CLASSES)
        c.splat_box(bmin, shape, res, cfg, a)
        accumulate_box_sums(decoded, bmin, shape, res, cfg, b)
        assert np.count_nonzero(b[1]) > 1000
        for x, y in zip(a, b):
            assert np.allclose(x, y, rtol=1e-6, atol=1e-9)
        pa, la, _ = finish_box_sums(a)
        pb, lb, _ = finish_box_sums(b)
        assert np.array_equal(la, lb) and np.allclose(pa, pb, atol=1e-6)
        # Without the float16 encoding the arrays are the store's own: the same sums as the store.
        full, ref = box_sums(shape, NUM_CLASSES), box_sums(shape, NUM_CLASSES)
        CompactGaussians.from_store(st, anchor=np.zeros(3), float16=False).splat_box(bmin, shape, res, cfg, full)
        accumulate_box_sums(st, bmin, shape, res, cfg, ref)
        for x, y in zip(full, ref):
            assert np.allclose(x, y, rtol=1e-6, atol=1e-9)


def test_appending_encodes_only_the_newcomers_and_keeps_x_order():
    st = _store(800, seed=7)
    a = st.arrays()
    first = {k: v[:500] for k, v in a.items()}
    more = {k: v[500:] for k, v in a.items()}
    anchor = np.array([5.0, 0.0, 0.0])
    no_rows, none = np.zeros(0, np.int64), {k: v[:0] for k, v in a.items()}
    grown = CompactGaussians.from_arrays(first, anchor=anchor, float16=True).replaced(no_rows, none, more)
    whole = CompactGaussians.from_arrays(a, anchor=anchor, float16=True)
    assert grown.n == whole.n == 800 and np.all(np.diff(grown.arrays()["mu"][:, 0]) >= 0)
    # The same rows, encoded the same way (ties in x may come in another order).
    key = lambda c: np.lexsort(c.arrays()["mu"].T[::-1])  # noqa: E731
    for k in whole.arrays():
        assert np.array_equal(grown.arrays()[k][key(grown)], whole.arrays()[k][key(whole)]), k
    # Newcomers beyond the int16 reach of the anchor: the whole submap is re-encoded (uncompressed, as
    # from_store keeps a submap wider than ±32 m).
    far = {k: v.copy() for k, v in more.items()}
    far["mu"] = far["mu"] + np.array([40.0, 0.0, 0.0], np.float32)
    wide = CompactGaussians.from_arrays(first, anchor=anchor, float16=True).replaced(no_rows, none, far)
    assert (
        wide.n == 800 and not wide.float16 and np.abs(wide.to_arrays()["mu"][:, 0].max() - far["mu"][:, 0].max()) < 1e-3
    )
