"""Observation validation: malformed input is refused with a message naming the field."""

from __future__ import annotations

import numpy as np
import pytest

from gem_occ_ros import Observation, ObservationGroup
from gem_occ_ros.errors import InputError
from gem_occ_ros.labels import CLASS_COLORS, NUM_CLASSES, label_colors

K = np.array([[200.0, 0, 80], [0, 200.0, 60], [0, 0, 1]])


def obs(**kw):
    base = dict(stamp=0.0, rgb=np.zeros((120, 160, 3), np.uint8), K=K, T_world_cam=np.eye(4))
    base.update(kw)
    return Observation(**base)


def test_valid_observation_passes():
    o = obs(depth=np.ones((120, 160), np.float64)).validate()
    assert o.depth.dtype == np.float32 and o.shape == (120, 160)


@pytest.mark.parametrize(
    ("kw", "field"),
    [
        ({"rgb": np.zeros((120, 160), np.uint8)}, "rgb"),
        ({"rgb": np.zeros((120, 160, 3), np.float32)}, "rgb"),
        ({"K": np.eye(2)}, "K"),
        ({"K": np.diag([0.0, 200.0, 1.0])}, "K"),
        ({"T_world_cam": np.full((4, 4), np.nan)}, "T_world_cam"),
        ({"T_world_cam": np.diag([2.0, 1, 1, 1])}, "T_world_cam"),
        ({"depth": np.ones((10, 10), np.float32)}, "depth"),
        ({"semantic": np.ones((120, 160), np.int32)}, "semantic"),
        ({"stamp": float("nan")}, "stamp"),
    ],
)
def test_bad_fields_are_named(kw, field):
    with pytest.raises(InputError, match=field):
        obs(**kw).validate()


def test_group_needs_observations():
    with pytest.raises(InputError):
        ObservationGroup([])
    g = ObservationGroup([obs(stamp=1.0), obs(stamp=1.0)])
    assert len(g) == 2 and g.stamp == 1.0


def test_label_colours_match_contract():
    assert CLASS_COLORS.shape == (NUM_CLASSES + 1, 3)
    assert tuple(label_colors(np.array([1]))[0]) == (214, 38, 40)
    assert tuple(label_colors(np.array([11]))[0]) == (196, 175, 214)
    assert tuple(label_colors(np.array([255]))[0]) == (0, 0, 0)
