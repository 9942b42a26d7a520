"""gem_occ_node's inputs per camera: raw or compressed colour and depth, a PoseStamped or Odometry pose.

The topic table is checked directly; a live node (a real process on this host) then maps a sequence whose colour
arrives as sensor_msgs/CompressedImage on ``<cam>/image/compressed``.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import CameraInfo, CompressedImage, Image

import msg_adapters as ma
from gem_occ_ros.config import MapperConfig
from gem_occ_ros.labels import STATE_OCCUPIED
from gem_occ_ros.ros.feed import BoxRoom
from gem_occ_ros.ros.node import camera_input_topics


def config(pose_source: str = "topic", **node: object) -> MapperConfig:
    cfg = MapperConfig()
    cfg.pose_source = pose_source
    cfg.cameras = ["front", "back"]
    for k, v in node.items():
        setattr(cfg.node, k, v)
    cfg.validate()
    return cfg


def test_raw_inputs_and_a_posestamped_pose_by_default():
    assert camera_input_topics(config(), 0) == [
        ("image", "image", Image),
        ("camera_info", "camera_info", CameraInfo),
        ("depth", "depth", Image),
        ("semantic", "semantic", Image),
        ("pose", "pose", PoseStamped),
    ]


def test_transports_per_camera_and_the_pose_by_pose_source():
    cfg = config("odom", image_transport=["compressed", "raw"], depth_transport=["compressedDepth"])
    front, back = camera_input_topics(cfg, 0), camera_input_topics(cfg, 1)
    assert front[0] == ("image", "image/compressed", CompressedImage)
    assert back[0] == ("image", "image", Image)
    assert front[2] == back[2] == ("depth", "depth/compressedDepth", CompressedImage)
    assert front[3] == ("semantic", "semantic", Image)
    assert front[-1] == ("pose", "pose", Odometry)
    tf = camera_input_topics(config("tf"), 1)
    assert [s for s, _, _ in tf] == ["image", "camera_info", "depth", "semantic"]


ROOM = BoxRoom(width=160, height=120)
N = 6


def probe_surface(i: int) -> np.ndarray:
    """Surface points seen by frame i (a coarse pixel grid back-projected with the true depth)."""
    return ROOM.seen_surface(i, N)[0]


def start_and_wait(
    start_node, client, params, topics: dict[str, type], extra: list[str] | None = None
) -> tuple[object, dict[str, object]]:
    """Start the node; publishers of ``topics`` (beside the client's own) once every input has a reader."""
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    node = start_node(params, extra=extra)
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    pubs = {name: client.node.create_publisher(t, name, qos) for name, t in topics.items()}
    others = [client.pubs[("camera", s)] for s in ("camera_info", "semantic")]
    client.wait_for(
        lambda: all(p.get_subscription_count() > 0 for p in [*pubs.values(), *others]),
        120,
        what=f"the node's subscriptions ({', '.join(topics)} and the others)",
    )
    assert client.query_client.wait_for_service(timeout_sec=60)
    time.sleep(0.5)  # our writers matched; give the node's readers the same chance (see GemOccClient.wait_for_node)
    return node, pubs


def check_mapped(client) -> None:
    client.wait_for(lambda: client.diag("integrated") >= N, 60, what=f"{N} integrated frames")
    assert client.diag("received.camera/image") == N and client.diag("dropped") == 0, client.diagnostics
    r = client.query_points(probe_surface(2))
    assert r.success and (np.asarray(r.state) == STATE_OCCUPIED).mean() > 0.9


@pytest.mark.ros
@pytest.mark.slow
def test_live_node_maps_compressed_colour(start_node, client, write_params, tmp_path):
    params = write_params(
        tmp_path / "p.yaml",
        MapperConfig(),
        publish_rate=0.0,
        node__queue_size=50,
        node__input_reliability="reliable",
        node__image_transport=["compressed"],
    )
    node, pubs = start_and_wait(start_node, client, params, {"camera/image/compressed": CompressedImage})
    assert "topics /camera/image/compressed, /camera/camera_info, /camera/depth, /camera/semantic, /camera/pose (" in (
        node.output()
    )
    assert client.pubs[("camera", "image")].get_subscription_count() == 0  # the raw topic is not read
    for i in range(N):
        obs = ROOM.observation(i, N)
        t = ma.stamp_to_ns(ma.sec_to_stamp(obs.stamp))
        client.publish_frame(obs)  # the raw image goes unread; the other streams are the node's
        pubs["camera/image/compressed"].publish(
            ma.rgb_to_compressed_image(obs.rgb, format="jpeg", stamp_ns=t, frame_id="camera_optical")
        )
        time.sleep(0.1)
    check_mapped(client)


T_BASE_CAM = np.array([[0.0, 0.0, 1.0, 0.12], [-1.0, 0.0, 0.0, 0.03], [0.0, -1.0, 0.0, 0.45], [0.0, 0.0, 0.0, 1.0]])


@pytest.mark.ros
@pytest.mark.slow
def test_live_node_maps_odometry_poses_and_compressed_depth(start_node, client, write_params, tmp_path):
    from geometry_msgs.msg import PoseWithCovariance

    cfg = MapperConfig()
    cfg.pose_source = "odom"
    params = write_params(
        tmp_path / "p.yaml",
        cfg,
        publish_rate=0.0,
        node__queue_size=50,
        node__input_reliability="reliable",
        node__depth_transport=["compressedDepth"],
    )
    # The client already has a PoseStamped writer on camera/pose, and DDS keeps one type per topic: remap.
    node, pubs = start_and_wait(
        start_node,
        client,
        params,
        {"camera/depth/compressedDepth": CompressedImage, "camera/odom": Odometry},
        extra=["-r", "camera/pose:=camera/odom"],
    )
    # The ready line names each input as resolved, remaps included.
    assert (
        "topics /camera/image, /camera/camera_info, /camera/depth/compressedDepth, /camera/semantic, /camera/odom; "
        "/tf, /tf_static"
    ) in node.output()
    client.publish_tf([("base_link", "camera_optical", 0.0, T_BASE_CAM)], static=True)
    time.sleep(0.3)
    for i in range(N):
        obs = ROOM.observation(i, N)
        stamp = ma.sec_to_stamp(obs.stamp)
        t = ma.stamp_to_ns(stamp)
        pubs["camera/depth/compressedDepth"].publish(
            ma.depth_to_compressed_depth(obs.depth, stamp_ns=t, frame_id="camera_optical")
        )
        odom = Odometry(header=ma.make_header(stamp, "map"), child_frame_id="base_link")
        odom.pose = PoseWithCovariance(pose=ma.matrix_to_pose(obs.T_world_cam @ np.linalg.inv(T_BASE_CAM)))
        pubs["camera/odom"].publish(odom)
        client.publish_frame(obs, pose=False)  # colour, camera_info, semantic (the raw depth goes unread)
        time.sleep(0.1)
    check_mapped(client)
