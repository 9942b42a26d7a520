"""gem_occ_node's parameter service on a real process: run-time changes apply, bad values and read-only parameters
are refused with a reason; the RViz config's QoS matches the publishers the node really has."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy

from gem_occ_ros.config import NODE_NAME, MapperConfig
from gem_occ_ros.ros.feed import BoxRoom

pytestmark = [pytest.mark.ros, pytest.mark.slow]

ROOM = BoxRoom(width=160, height=120)
N = 6
RVIZ = Path(__file__).resolve().parents[2] / "config" / "gem_occ.rviz"


def _wait(future: Any, timeout: float = 20.0) -> Any:
    deadline = time.monotonic() + timeout
    while not future.done():
        assert time.monotonic() < deadline, "no answer from the parameter service"
        time.sleep(0.02)
    return future.result()


def _set(params: AsyncParameterClient, **values: Any) -> list[Any]:
    """Set each parameter (dotted names as node__local_radius); the SetParametersResult of each."""
    ps = [Parameter(k.replace("__", "."), value=v) for k, v in values.items()]
    return list(_wait(params.set_parameters(ps)).results)


def _get(params: AsyncParameterClient, name: str) -> Any:
    (value,) = _wait(params.get_parameters([name])).values
    return parameter_value_to_python(value)


@pytest.fixture
def running(start_node, client, write_params, tmp_path):
    """A node with a mapped box room (every frame kept), publishing a small local cloud at 1 Hz."""
    params = write_params(
        tmp_path / "p.yaml",
        MapperConfig(),
        publish_rate=1.0,
        node__queue_size=50,
        node__input_reliability="reliable",
        node__local_radius=1.0,
    )
    node = start_node(params)
    client.wait_for_node()
    for i in range(N):
        client.publish_frame(ROOM.observation(i, N), pose=True)
        time.sleep(0.1)
    client.wait_for(lambda: client.diag("integrated") >= N, 60, what=f"{N} integrated frames")
    client.wait_for(lambda: client.cloud_count > 0, 20, what="a local cloud")
    params_client = AsyncParameterClient(client.node, NODE_NAME)
    assert params_client.wait_for_services(timeout_sec=20.0)
    return node, params_client


def test_runtime_parameters_apply_and_bad_or_read_only_ones_are_refused(running, client):
    node, params = running
    small = client.clouds[-1].width

    # The descriptors say which parameters may change, and why the others may not.
    names = ["publish_rate", "node.queue_policy", "mapper.max_range", "cameras", "node.queue_size"]
    descriptors = {d.name: d for d in _wait(params.describe_parameters(names)).descriptors}
    assert not descriptors["publish_rate"].read_only and not descriptors["node.queue_policy"].read_only
    assert "read-only: the memory is built from it at start" in descriptors["mapper.max_range"].additional_constraints
    assert "subscriptions" in descriptors["cameras"].additional_constraints
    assert (
        descriptors["node.queue_size"].read_only
        and "restart the node" in descriptors["node.queue_size"].additional_constraints
    )

    # Rate 0 stops the publish timer: a new scope is not sent ...
    assert all(r.successful for r in _set(params, publish_rate=0.0))
    assert all(r.successful for r in _set(params, node__publish_scope="map"))
    count = client.cloud_count
    time.sleep(2.5)
    assert client.cloud_count == count, "the publish timer should be stopped at rate 0"
    # ... until a rate starts it again: the whole map's cloud comes within a period.
    t0 = time.monotonic()
    assert all(r.successful for r in _set(params, publish_rate=5.0))
    client.wait_for(lambda: client.cloud_count > count, 5, what="a cloud at the new rate")
    assert time.monotonic() - t0 < 2.0
    client.wait_for(lambda: client.clouds[-1].width > max(2 * small, 100), 5, what="the whole map's cloud")
    assert _get(params, "publish_rate") == 5.0 and _get(params, "node.publish_scope") == "map"
    assert "parameters changed: publish_rate = 5.0" in node.output()

    # The grid band moves as a whole (both at once), checked by the configuration's rule on the pair.
    result = _wait(
        params.set_parameters_atomically(
            [Parameter("node.grid_min_z", value=2.0), Parameter("node.grid_max_z", value=3.0)]
        )
    ).result
    assert result.successful, result.reason
    assert _get(params, "node.grid_min_z") == 2.0 and _get(params, "node.grid_max_z") == 3.0

    # Bad values: refused, with the reason; the value stays.
    (bad,) = _set(params, node__publish_scope="galaxy")
    assert not bad.successful and "node.publish_scope" in bad.reason and "not one of" in bad.reason
    (bad,) = _set(params, node__grid_max_z=1.0)
    assert not bad.successful and "grid_max_z" in bad.reason and "above grid_min_z" in bad.reason
    (bad,) = _set(params, node__queue_policy="drop_newest")
    assert not bad.successful and "drop_oldest, keep_latest" in bad.reason
    (bad,) = _set(params, publish_rate=1000.0)
    assert not bad.successful and bad.reason
    (bad,) = _set(params, node__local_radius="far")
    assert not bad.successful and bad.reason
    assert _get(params, "node.publish_scope") == "map" and _get(params, "node.grid_max_z") == 3.0

    # Read-only parameters: refused, the value kept.
    for name, value in (("mapper.max_range", 1.0), ("node.queue_size", 2), ("cameras", ["a"])):
        (r,) = _wait(params.set_parameters([Parameter(name, value=value)])).results
        assert not r.successful and "read-only" in r.reason, (name, r.reason)

    # A run-time change leaves the map and the node as they were: still answering.
    r = client.query_points(np.array([[2.5, 2.0, 1.3]]))
    assert r.success, r.message
    assert client.diag("integrated") >= N


def test_rviz_qos_matches_the_live_publishers(running, client):
    durability = {DurabilityPolicy.TRANSIENT_LOCAL: "Transient Local", DurabilityPolicy.VOLATILE: "Volatile"}
    reliability = {ReliabilityPolicy.RELIABLE: "Reliable", ReliabilityPolicy.BEST_EFFORT: "Best Effort"}
    displays = yaml.safe_load(RVIZ.read_text())["Visualization Manager"]["Displays"]
    shown = [d for d in displays if "Topic" in d]
    assert len(shown) == 3
    for d in shown:
        topic = d["Topic"]["Value"]
        client.wait_for(lambda t=topic: client.node.get_publishers_info_by_topic(t), 10, what=f"a publisher of {topic}")
        (info,) = client.node.get_publishers_info_by_topic(topic)
        assert info.node_name == NODE_NAME, topic
        assert d["Topic"]["Durability Policy"] == durability[info.qos_profile.durability], topic
        assert d["Topic"]["Reliability Policy"] == reliability[info.qos_profile.reliability], topic
