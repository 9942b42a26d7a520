"""The Mapper facade: one class over either memory, map files of version 3, and version 1 and 2 files still loading."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gem_occ_ros import Mapper, MapperConfig, load_map
from gem_occ_ros.core.flat import FlatMemory
from gem_occ_ros.core.persistence import read_map_file, write_map_file
from gem_occ_ros.errors import MapFormatError
from gem_occ_ros.hierarchy.config import HierarchyConfig
from gem_occ_ros.hierarchy.memory import HierarchicalMemory

FIXTURES = Path(__file__).parent / "fixtures" / "maps_v1"
FIXTURES_V2 = Path(__file__).parent / "fixtures" / "maps_v2"
KINDS = ("flat", "hierarchical")
FIELDS = ("state", "label", "p_occ", "label_prob")


def _config(kind: str) -> MapperConfig:
    return MapperConfig(hierarchy=HierarchyConfig(enabled=kind == "hierarchical"))


def _answers(kind: str) -> dict[str, np.ndarray]:
    with np.load(FIXTURES / f"{kind}_v1_answers.npz") as z:
        return {k: z[k] for k in z.files}


def _assert_answers(m: Mapper, ans: dict[str, np.ndarray]) -> None:
    r = m.query(ans["points"])
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(r, f), ans[f], err_msg=f"point query: {f}")
    shape, rb = m.query_box(ans["box_lo"], ans["box_hi"], 0.2)
    assert shape == tuple(ans["box_shape"])
    for f in FIELDS:
        np.testing.assert_array_equal(getattr(rb, f), ans[f"box_{f}"], err_msg=f"box query: {f}")


@pytest.mark.parametrize("kind", KINDS)
def test_one_class_whichever_memory(kind):
    m = Mapper(_config(kind))
    assert type(m) is Mapper
    assert m.memory.kind == kind
    assert isinstance(m.memory, FlatMemory if kind == "flat" else HierarchicalMemory)
    assert not hasattr(m, "store") and not hasattr(m, "hierarchy")
    assert (m.submap_graph() is None) == (kind == "flat")


@pytest.mark.parametrize("kind", KINDS)
def test_version_1_fixture_loads_and_answers_as_saved(kind):
    path = FIXTURES / f"{kind}_v1.gemocc"
    head, _ = read_map_file(path)
    assert head["version"] == 1
    m = load_map(path)
    assert type(m) is Mapper and m.memory.kind == kind
    assert m.config.hierarchy.enabled == (kind == "hierarchical")
    _assert_answers(m, _answers(kind))


@pytest.mark.parametrize("kind", KINDS)
def test_version_2_fixture_loads_and_answers_as_saved(kind):
    path = FIXTURES_V2 / f"{kind}_v2.gemocc"
    head, _ = read_map_file(path)
    assert head["version"] == 2
    m = load_map(path)
    assert type(m) is Mapper and m.memory.kind == kind
    _assert_answers(m, _answers(kind))


@pytest.mark.parametrize("kind", KINDS)
def test_version_3_round_trip_stores_the_memory_once(kind, tmp_path):
    m = load_map(FIXTURES / f"{kind}_v1.gemocc")
    path = tmp_path / "m.gemocc"
    m.save(path)
    head, arrays = read_map_file(path)
    assert head["version"] == 3 and head["memory"] == kind
    if kind == "hierarchical":
        # No flat copy of the Gaussians, their hash or the free space beside the hierarchy's own arrays.
        assert not [k for k in arrays if k[:2] in ("g_", "h_", "f_")]
        assert path.stat().st_size < (FIXTURES / f"{kind}_v1.gemocc").stat().st_size
    back = load_map(path)
    assert back.frames == m.frames and back.num_gaussians == m.num_gaussians
    _assert_answers(back, _answers(kind))


def test_hierarchical_map_loads_as_a_flat_view(tmp_path):
    hier = load_map(FIXTURES / "hierarchical_v1.gemocc")
    path = tmp_path / "h.gemocc"
    hier.save(path)
    flat = load_map(path, flat=True)
    assert type(flat) is Mapper and flat.memory.kind == "flat"
    assert not flat.config.hierarchy.enabled
    assert flat.num_gaussians == hier.num_gaussians and flat.frames == hier.frames
    assert flat.submap_graph() is None and hier.submap_graph() is not None
    # Same Gaussians and free space: where the hierarchy answers OCCUPIED with a clear margin, so does the view.
    ans = _answers("hierarchical")
    a, b = hier.query(ans["points"]), flat.query(ans["points"])
    sure = (a.p_occ > 0.8) | (a.p_occ < 0.2)
    assert sure.sum() > 100
    assert (a.state[sure] == b.state[sure]).mean() > 0.99


def test_loading_never_mutates_a_config(tmp_path):
    cfg = _config("hierarchical")
    before = cfg.to_dict()
    m = Mapper(cfg)
    path = tmp_path / "e.gemocc"
    m.save(path)
    load_map(path, flat=True)
    assert cfg.to_dict() == before


def test_a_header_without_a_memory_kind_is_refused(tmp_path):
    path = tmp_path / "odd.gemocc"
    write_map_file(path, {"config": MapperConfig().to_dict(), "memory": "octree", "state": {}}, {})
    with pytest.raises(MapFormatError, match="octree"):
        load_map(path)
    write_map_file(path, {"config": MapperConfig().to_dict(), "memory": "flat", "state": {}}, {})
    with pytest.raises(MapFormatError, match="missing arrays"):
        load_map(path)
