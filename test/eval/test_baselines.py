"""The baselines and ablation switches on a hand-made scene: a wall in front of a camera that later moves."""

from __future__ import annotations

import numpy as np

from gem_occ_ros.eval.baselines import make_method
from gem_occ_ros.labels import STATE_FREE, STATE_OCCUPIED

from .test_peers import on_axis, wall


def test_per_frame_keeps_the_last_label_and_pointmap_the_majority() -> None:
    per_frame, pointmap = make_method("per_frame"), make_method("pointmap")
    for label in (3, 3, 5):
        per_frame.integrate([wall(2.02, label)])
        pointmap.integrate([wall(2.02, label)])
    assert per_frame.query(on_axis(2.02)).label.tolist() == [5]
    assert pointmap.query(on_axis(2.02)).label.tolist() == [3]


def test_a_wall_that_moved_away_becomes_free() -> None:
    per_frame, pointmap = make_method("per_frame"), make_method("pointmap")
    for m in (per_frame, pointmap):
        m.integrate([wall(2.02, 3)])
    per_frame.integrate([wall(3.02, 3)])
    assert per_frame.query(on_axis(2.02)).state.tolist() == [STATE_FREE]
    # Log-odds need more than one contradicting frame: 0.85 - 0.4 > 0, then below zero.
    pointmap.integrate([wall(3.02, 3)])
    assert pointmap.query(on_axis(2.02)).state.tolist() == [STATE_OCCUPIED]
    for _ in range(2):
        pointmap.integrate([wall(3.02, 3)])
    assert pointmap.query(on_axis(2.02)).state.tolist() == [STATE_FREE]


def test_the_no_free_space_ablation_never_answers_free() -> None:
    full, ablated = make_method("gem_occ"), make_method("ablation:no_free_space")
    for m in (full, ablated):
        for _ in range(3):
            m.integrate([wall(2.02, 3)])
    pts = on_axis(*np.linspace(0.5, 1.8, 14))
    assert np.any(full.query(pts).state == STATE_FREE)
    assert not np.any(ablated.query(pts).state == STATE_FREE)
    assert ablated.query(on_axis(2.02)).state.tolist() == [STATE_OCCUPIED]
