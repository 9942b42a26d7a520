"""Sensor depth cleaning."""

from __future__ import annotations

import numpy as np

from gem_occ_ros.predictor.depth import clean_depth

KW = {"min_depth": 0.2, "max_depth": 5.0, "edge_threshold": 0.1, "min_support": 3}


def test_plane_is_kept_and_range_applied() -> None:
    d = np.full((10, 12), 2.0, np.float32)
    d[0, 0] = 6.0
    d[9, 11] = 0.1
    out, ok = clean_depth(d, **KW)
    assert not ok[0, 0] and not ok[9, 11]
    assert ok[3:7, 3:9].all()
    np.testing.assert_array_equal(out[ok], d[ok])
    assert np.all(out[~ok] == 0)


def test_edges_and_flying_pixels_are_dropped() -> None:
    d = np.full((10, 12), 2.0, np.float32)
    d[:, 6:] = 4.0
    d[2, 2] = 3.0  # a flying pixel between the surfaces
    d[7, 9] = np.nan
    _, ok = clean_depth(d, **KW)
    assert not ok[:, 5:7].any()
    assert not ok[2, 2] and not ok[7, 9]
    assert ok[5, 2] and ok[5, 10]


def test_edge_filter_off() -> None:
    d = np.full((6, 6), 2.0, np.float32)
    d[:, 3:] = 4.0
    _, ok = clean_depth(d, **{**KW, "edge_threshold": 0.0})
    assert ok.all()
