"""The environment of the demo and the node bench: this host only, a domain of the run's own, never inherited."""

from __future__ import annotations

import os

import pytest

from gem_occ_ros.errors import DataError
from gem_occ_ros.ros.environment import DOMAIN_ENV, fastdds_profile, local_ros_environment, use_local_transport


def test_inherited_domain_and_discovery_range_are_overridden(monkeypatch):
    monkeypatch.setenv("ROS_DOMAIN_ID", "0")
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "SUBNET")
    monkeypatch.delenv(DOMAIN_ENV, raising=False)
    env = local_ros_environment()
    assert env["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert 120 <= int(env["ROS_DOMAIN_ID"]) < 200
    assert env["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(fastdds_profile())


def test_a_chosen_domain_wins(monkeypatch):
    monkeypatch.setenv(DOMAIN_ENV, "77")
    assert local_ros_environment()["ROS_DOMAIN_ID"] == "77"
    assert local_ros_environment(5)["ROS_DOMAIN_ID"] == "5"


@pytest.mark.parametrize("value", ["seven", "300"])
def test_a_bad_domain_is_named(monkeypatch, value):
    monkeypatch.setenv(DOMAIN_ENV, value)
    with pytest.raises(DataError, match="domain"):
        local_ros_environment()


def test_using_the_local_transport_keeps_this_process_domain(monkeypatch):
    # A test session runs `gem-occ bench node` in-process: its domain must not leak into the session's own nodes.
    monkeypatch.setenv("ROS_DOMAIN_ID", "42")
    monkeypatch.delenv(DOMAIN_ENV, raising=False)
    env = local_ros_environment()
    domain = use_local_transport(env)
    assert domain == int(env["ROS_DOMAIN_ID"]) != 42
    assert os.environ["ROS_DOMAIN_ID"] == "42"
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
