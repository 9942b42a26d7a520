"""CoreConfig: defaults, ranges and cross-field checks name the key; YAML defaults equal the dataclass."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.core.config import CoreConfig
from gem_occ_ros.errors import ConfigError

REPO = Path(__file__).resolve().parents[2]


def test_defaults_validate():
    CoreConfig().validate()


@pytest.mark.parametrize(
    ("values", "key"),
    [
        ({"tau_m": -1.0}, "mapper.tau_m"),
        ({"decay": 1.5}, "mapper.decay"),
        ({"noise_model": "cubic"}, "mapper.noise_model"),
        ({"pixel_stride": 0}, "mapper.pixel_stride"),
        ({"logodds_min": 0.0, "logodds_max": 0.0}, "mapper.logodds_min"),
        ({"max_sigma": 0.05}, "mapper.hash_cell"),
        ({"match_radius": 0.08}, "mapper.match_radius"),
        ({"min_sigma": 0.04}, "mapper.min_sigma"),
        ({"tau_sem": "high"}, "mapper.tau_sem"),
    ],
)
def test_bad_value_names_the_key(values, key):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        MapperConfig.from_dict({"mapper": values})


def test_unknown_key_is_refused():
    with pytest.raises(ConfigError, match=r"mapper\.tau_x"):
        MapperConfig.from_dict({"mapper": {"tau_x": 1.0}})


def test_yaml_mapper_block_equals_defaults():
    doc = yaml.safe_load((REPO / "config" / "gem_occ.yaml").read_text())
    block = doc["gem_occ"]["ros__parameters"]["mapper"]
    assert block == CoreConfig().to_dict()
    assert MapperConfig.from_yaml(REPO / "config" / "gem_occ.yaml").mapper == CoreConfig()
