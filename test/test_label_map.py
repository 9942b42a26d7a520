"""Label maps (gem_occ_ros.label_map): the file format, its errors, path resolution and the shipped NYU40 map."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from gem_occ_ros.errors import ConfigError
from gem_occ_ros.label_map import TABLE_SIZE, apply_label_map, load_label_map, parse_target, resolve_label_map_path
from gem_occ_ros.labels import (
    BED,
    CEILING,
    CHAIR,
    EMPTY,
    FLOOR,
    FURNITURE,
    IGNORE,
    OBJECTS,
    SOFA,
    TABLE,
    TV,
    WALL,
    WINDOW,
)

REPO = Path(__file__).resolve().parents[1]
NYU40 = REPO / "config" / "label_maps" / "nyu40.yaml"


def write(tmp_path: Path, text: str, name: str = "m.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_a_small_map_with_names_ids_aliases_and_default(tmp_path):
    p = write(
        tmp_path,
        "name: mine\nsource: a test\ndefault: objects\nmap:\n"
        "  0: unknown\n  1: wall\n  2: 2\n  3: tvs\n  4: furn\n  5: ignore\n  6: empty\n  7: 255\n  8: Chair\n",
    )
    t = load_label_map(p)
    assert t.shape == (TABLE_SIZE,) and t.dtype == np.uint8
    assert list(t[:9]) == [IGNORE, WALL, FLOOR, TV, FURNITURE, IGNORE, EMPTY, IGNORE, CHAIR]
    assert (t[9:] == OBJECTS).all()  # every id not listed takes the default


def test_default_is_unknown_and_mapping_a_label_image(tmp_path):
    t = load_label_map(write(tmp_path, "map:\n  10: floor\n  200: wall\n"))
    assert t[10] == FLOOR and t[200] == WALL and t[0] == IGNORE and t[255] == IGNORE
    labels = np.array([[10, 200], [3, 255]], dtype=np.uint8)
    out = apply_label_map(labels, t)
    assert out.dtype == np.uint8 and out.tolist() == [[FLOOR, WALL], [IGNORE, IGNORE]]
    assert labels.tolist() == [[10, 200], [3, 255]]  # the input is not changed


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("map:\n  1: sky\n", ["m.yaml", "entry 1", "'sky'", "not a label"]),
        ("map:\n  1: 12\n", ["m.yaml", "entry 1", "label id 12"]),
        ("map:\n  256: wall\n", ["m.yaml", "entry 256", "outside 0..255"]),
        ("map:\n  -1: wall\n", ["m.yaml", "entry -1", "outside 0..255"]),
        ("map:\n  wall: 1\n", ["m.yaml", "entry 'wall'", "not an integer"]),
        ("map:\n  1: yes\n", ["m.yaml", "entry 1", "not a label"]),
        ("map:\n  1: [wall]\n", ["m.yaml", "entry 1", "not a label name or id"]),
        ("default: sky\nmap:\n  1: wall\n", ["m.yaml", "default", "'sky'"]),
        ("maps:\n  1: wall\n", ["m.yaml", "unknown key(s) maps"]),
        ("name: x\n", ["m.yaml", "'map' must be a non-empty mapping"]),
        ("map: {}\n", ["m.yaml", "'map' must be a non-empty mapping"]),
        ("- 1\n- 2\n", ["m.yaml", "expected a mapping"]),
        ("map: [1: wall\n", ["m.yaml", "cannot read it"]),
    ],
)
def test_errors_name_the_file_and_the_entry(tmp_path, text, words):
    with pytest.raises(ConfigError) as info:
        load_label_map(write(tmp_path, text))
    for w in words:
        assert w in str(info.value), str(info.value)


def test_parse_target():
    assert parse_target("TV", where="x") == TV
    assert parse_target(0, where="x") == EMPTY
    with pytest.raises(ConfigError, match=r"^here: "):
        parse_target(3.0, where="here")


def test_missing_file_names_it_and_where_it_looked(tmp_path):
    with pytest.raises(ConfigError) as info:
        load_label_map(tmp_path / "absent.yaml")
    assert "absent.yaml" in str(info.value) and "not found" in str(info.value)
    with pytest.raises(ConfigError, match=r"nope/none\.yaml"):
        resolve_label_map_path("nope/none.yaml")


def test_relative_paths_resolve_from_the_working_directory_then_the_package(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert resolve_label_map_path("config/label_maps/nyu40.yaml").samefile(NYU40)
    assert resolve_label_map_path("label_maps/nyu40.yaml").samefile(NYU40)
    own = tmp_path / "config" / "label_maps" / "nyu40.yaml"  # the working directory's file comes first
    own.parent.mkdir(parents=True)
    own.write_text("map:\n  1: floor\n")
    assert resolve_label_map_path("config/label_maps/nyu40.yaml") == Path("config/label_maps/nyu40.yaml")
    assert load_label_map("config/label_maps/nyu40.yaml")[1] == FLOOR


def test_the_shipped_nyu40_map_is_sscnets_eleven_class_mapping():
    t = load_label_map(NYU40)
    # SSCNet's ClassMapping.mat (nyu40class -> mapNYU40to36 -> map36to11), id 1..40.
    expected = [
        WALL, FLOOR, FURNITURE, BED, CHAIR, SOFA, TABLE, OBJECTS, WINDOW, FURNITURE,
        OBJECTS, FURNITURE, WINDOW, TABLE, FURNITURE, WINDOW, FURNITURE, OBJECTS, OBJECTS, FLOOR,
        OBJECTS, CEILING, OBJECTS, OBJECTS, TV, OBJECTS, OBJECTS, OBJECTS, OBJECTS, OBJECTS,
        OBJECTS, FURNITURE, FURNITURE, OBJECTS, OBJECTS, FURNITURE, OBJECTS, OBJECTS, FURNITURE, OBJECTS,
    ]  # fmt: skip
    assert list(t[1:41]) == expected
    assert t[0] == IGNORE and (t[41:] == IGNORE).all()
    assert set(t[1:41].tolist()) == set(range(1, 12))  # every one of the 11 classes has a source
