"""Which parameters may change at run time, why the others may not, and the checks of a change (no process)."""

from __future__ import annotations

import re

import pytest
from rclpy.parameter import Parameter

from gem_occ_ros.config import MapperConfig
from gem_occ_ros.errors import ConfigError
from gem_occ_ros.ros.params import RUNTIME_PARAMETERS, check_changes, descriptor_for, read_only_reason


def test_runtime_parameters_are_declared_and_writable_the_others_read_only_with_a_reason():
    specs = {s.name: s for s in MapperConfig().iter_parameters()}
    assert set(specs) >= RUNTIME_PARAMETERS
    for name, spec in specs.items():
        d = descriptor_for(spec)
        assert d.read_only == (name not in RUNTIME_PARAMETERS), name
        if d.read_only:
            assert read_only_reason(name) in d.additional_constraints and "restart the node" in d.additional_constraints
    assert "the memory is built from it" in read_only_reason("mapper.max_range")
    assert "the memory is built from it" in read_only_reason("hierarchy.enabled")
    assert "predictor" in read_only_reason("predictor.weights")
    assert "subscriptions" in read_only_reason("node.image_transport")
    assert "one of: local, submap, map" in descriptor_for(specs["node.publish_scope"]).additional_constraints


def _p(name: str, value: object) -> Parameter:
    return Parameter(name, value=value)


def test_a_change_is_checked_by_the_configuration_rules():
    cfg = MapperConfig()
    assert check_changes(cfg, [_p("publish_rate", 4.0), _p("node.queue_policy", "keep_latest")]) == {
        "publish_rate": 4.0,
        "node.queue_policy": "keep_latest",
    }
    # rclpy's own parameters are not ours to refuse, nor to apply.
    assert check_changes(cfg, [_p("use_sim_time", True)]) == {}
    # The band as a pair: one end alone cannot cross the other, both together can move.
    assert check_changes(cfg, [_p("node.grid_min_z", 2.0), _p("node.grid_max_z", 3.0)]) == {
        "node.grid_min_z": 2.0,
        "node.grid_max_z": 3.0,
    }
    with pytest.raises(ConfigError, match=re.escape("grid_max_z: 0.05 must be above grid_min_z 0.1")):
        check_changes(cfg, [_p("node.grid_max_z", 0.05)])
    with pytest.raises(ConfigError, match=re.escape("node.grid_scope: 'everywhere' is not one of local, map, off")):
        check_changes(cfg, [_p("node.grid_scope", "everywhere")])
    with pytest.raises(ConfigError, match=re.escape("node.local_radius: 0.0 is below the minimum 0.1")):
        check_changes(cfg, [_p("node.local_radius", 0.0)])
    with pytest.raises(
        ConfigError, match=re.escape("mapper.max_range: read-only: the memory is built from it at start")
    ):
        check_changes(cfg, [_p("mapper.max_range", 3.0)])
    assert cfg == MapperConfig()  # checking changes nothing


def test_the_pipeline_takes_the_checked_values():
    from gem_occ_ros.pipeline import MappingPipeline

    cfg = MapperConfig()
    pipeline = MappingPipeline(cfg)
    # A band above the old one: its top moves first, so no reader sees the bottom above the top.
    changes = check_changes(cfg, [_p("node.grid_min_z", 2.0), _p("node.grid_max_z", 3.0), _p("publish_rate", 0.0)])
    pipeline.update_settings(changes)
    assert (cfg.node.grid_min_z, cfg.node.grid_max_z, cfg.publish_rate) == (2.0, 3.0, 0.0)
    pipeline.update_settings(check_changes(cfg, [_p("node.grid_min_z", -1.0), _p("node.grid_max_z", 0.5)]))
    assert (cfg.node.grid_min_z, cfg.node.grid_max_z) == (-1.0, 0.5)
    pipeline.update_settings(check_changes(cfg, [_p("node.queue_policy", "keep_latest")]))
    assert pipeline.config.node.queue_policy == "keep_latest"
