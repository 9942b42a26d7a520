"""MapperConfig: the one parameters file feeds node, replay and API; bad values name their key."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from gem_occ_ros import MapperConfig
from gem_occ_ros.errors import ConfigError

REPO = Path(__file__).resolve().parents[1]


def test_shipped_yaml_equals_dataclass_defaults():
    cfg = MapperConfig.from_yaml(REPO / "config" / "gem_occ.yaml")
    assert cfg.to_dict() == MapperConfig().to_dict()


def test_every_parameter_has_a_description():
    missing = [p.name for p in MapperConfig().iter_parameters() if not p.description.strip()]
    assert not missing, f"parameters without description: {missing}"


def test_yaml_round_trip(tmp_path):
    cfg = MapperConfig.from_dict({"cameras": ["front", "left"], "publish_rate": 2.5})
    path = tmp_path / "p.yaml"
    cfg.to_yaml(path)
    assert MapperConfig.from_yaml(path) == cfg
    assert "gem_occ" in yaml.safe_load(path.read_text())


def test_flat_ros_names_round_trip():
    cfg = MapperConfig()
    flat = {p.name: p.value for p in cfg.iter_parameters()}
    assert MapperConfig.from_flat(flat) == cfg


@pytest.mark.parametrize(
    ("data", "key"),
    [
        ({"publish_rate": -1.0}, "publish_rate"),
        ({"publish_rate": "fast"}, "publish_rate"),
        ({"pose_source": "gps"}, "pose_source"),
        ({"cameras": []}, "cameras"),
        ({"cameras": "camera"}, "cameras"),
        ({"mapper": {"pixel_stride": 0}}, "mapper.pixel_stride"),
        ({"mapper": {"no_such_key": 1}}, "mapper.no_such_key"),
        ({"mapper": 3}, "mapper"),
        ({"hierarchy": {"enabled": "yes"}}, "hierarchy.enabled"),
    ],
)
def test_bad_values_name_their_key(data, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        MapperConfig.from_dict(data)


def test_missing_or_malformed_file(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        MapperConfig.from_yaml(tmp_path / "absent.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("other_node:\n  ros__parameters: {}\n")
    with pytest.raises(ConfigError, match="gem_occ"):
        MapperConfig.from_yaml(bad)


def test_a_retired_parameter_is_refused_with_its_reason_but_a_stored_map_config_loads():
    data = {"mapper": {"free_ray_stride": 4, "max_range": 4.0}}
    with pytest.raises(ConfigError, match=r"mapper.free_ray_stride: this parameter was removed \(free space is carved"):
        MapperConfig.from_dict(data)
    cfg = MapperConfig.from_dict(data, stored=True)  # a map file written while the parameter existed
    assert cfg.mapper.max_range == 4.0
