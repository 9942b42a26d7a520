"""Observations -> rosbag2: read back with rosbags, with our reader, and with mcap + mcap_ros2."""

from __future__ import annotations

import numpy as np
import pytest
from bag_synth import make_frames, make_pano
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore

import msg_adapters as ma
from gem_occ_ros.bag.convert import write_observations
from gem_occ_ros.bag.reader import BagReader
from gem_occ_ros.bag.typestore import types_from_msg_dir
from gem_occ_ros.bag.writer import BagWriter
from gem_occ_ros.errors import DataError

REPO_INTERFACES = __import__("pathlib").Path(__file__).resolve().parents[2] / "gem_occ_interfaces"
TOPICS = {
    "/tf_static": "tf2_msgs/msg/TFMessage",
    "/tf": "tf2_msgs/msg/TFMessage",
    "/camera/camera_info": "sensor_msgs/msg/CameraInfo",
    "/camera/pose": "geometry_msgs/msg/PoseStamped",
    "/camera/depth": "sensor_msgs/msg/Image",
    "/camera/semantic": "sensor_msgs/msg/Image",
    "/camera/image": "sensor_msgs/msg/Image",
}


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
@pytest.mark.parametrize("encoding", ["16UC1", "32FC1"])
def test_round_trip_with_rosbags(tmp_path, frames, storage, encoding):
    out = tmp_path / "bag"
    summary = write_observations(frames, out, storage=storage, depth_encoding=encoding)
    assert (out / "metadata.yaml").is_file()
    assert summary.frames == 6 and summary.counts["/camera/image"] == 6 and summary.counts["/tf_static"] == 1
    store = get_typestore(Stores.ROS2_JAZZY)
    with Reader(out) as r:  # plain rosbags, no gem_occ code
        assert {c.topic: c.msgtype for c in r.connections} == TOPICS
        assert r.message_count == 1 + 6 * 6
        got = {}
        for c, t, raw in r.messages():
            got.setdefault(c.topic, []).append((t, store.deserialize_cdr(raw, c.msgtype)))
    for i, o in enumerate(frames):
        t, img = got["/camera/image"][i]
        assert t == ma.stamp_to_ns(img.header.stamp) == round(o.stamp * 1e9)
        np.testing.assert_array_equal(ma.image_to_rgb(img), o.rgb)
        depth = ma.image_to_depth(got["/camera/depth"][i][1])
        assert got["/camera/depth"][i][1].encoding == encoding
        np.testing.assert_allclose(depth, o.depth, atol=1e-3)
        np.testing.assert_array_equal(ma.image_to_labels(got["/camera/semantic"][i][1]), o.semantic)
        np.testing.assert_allclose(ma.camera_info_to_K(got["/camera/camera_info"][i][1]), o.K)
        pose = got["/camera/pose"][i][1]
        assert pose.header.frame_id == "map"
        np.testing.assert_allclose(ma.pose_to_matrix(pose), o.T_world_cam, atol=1e-9)
        # map -> base_link (tf) composed with base_link -> optical (tf_static) is the camera pose again
        tf = got["/tf"][i][1].transforms[0]
        static = got["/tf_static"][0][1].transforms[0]
        assert (tf.header.frame_id, tf.child_frame_id) == ("map", "base_link")
        assert (static.header.frame_id, static.child_frame_id) == ("base_link", img.header.frame_id)
        T = ma.transform_to_matrix(tf.transform) @ ma.transform_to_matrix(static.transform)
        np.testing.assert_allclose(T, o.T_world_cam, atol=1e-9)


def test_mcap_opens_with_mcap_ros2_decoder(tmp_path, frames):
    write_observations(frames, tmp_path / "bag", storage="mcap")
    (path,) = (tmp_path / "bag").glob("*.mcap")
    with path.open("rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        assert reader.get_header().profile == "ros2"
        decoded = {}
        for schema, channel, _msg, obj in reader.iter_decoded_messages():
            assert schema.encoding == "ros2msg"
            decoded.setdefault(channel.topic, []).append(obj)
    assert {t: len(v) for t, v in decoded.items()} == {t: 1 if t == "/tf_static" else 6 for t in TOPICS}
    img = decoded["/camera/image"][2]
    assert (img.encoding, img.width, img.height) == ("rgb8", 32, 24)
    np.testing.assert_array_equal(np.frombuffer(bytes(img.data), np.uint8).reshape(24, 32, 3), frames[2].rgb)
    assert decoded["/tf_static"][0].transforms[0].child_frame_id == "camera_optical_frame"


def test_tf_static_is_offered_transient_local(tmp_path, frames):
    write_observations(frames, tmp_path / "bag")
    with BagReader(tmp_path / "bag") as r:
        assert r.topics["/tf_static"].offered_qos[0].durability.name == "TRANSIENT_LOCAL"
        assert r.topics["/camera/image"].offered_qos[0].durability.name == "VOLATILE"


def test_pano_group_one_namespace_per_camera(tmp_path):
    groups = list(make_pano(3, cameras=3))
    write_observations(groups, tmp_path / "bag")
    with BagReader(tmp_path / "bag") as r:
        for c in range(3):
            assert r.topics[f"/pano/cam{c}/image"].count == 3
        msgs = list(r.messages(topics=["/tf_static", "/tf"]))
    static = {t.child_frame_id: ma.transform_to_matrix(t.transform) for t in msgs[0][1].transforms}
    assert sorted(static) == [f"pano_cam{c}_optical_frame" for c in range(3)]
    T_wb = ma.transform_to_matrix(msgs[-1][1].transforms[0].transform)
    for c, o in enumerate(groups[-1]):
        np.testing.assert_allclose(T_wb @ static[f"pano_cam{c}_optical_frame"], o.T_world_cam, atol=1e-9)


def test_non_rigid_pano_is_refused(tmp_path):
    groups = list(make_pano(2, cameras=2))
    groups[1].observations[1].T_world_cam = groups[1].observations[1].T_world_cam.copy()
    groups[1].observations[1].T_world_cam[2, 3] += 0.5
    with pytest.raises(DataError, match="moved"):
        write_observations(groups, tmp_path / "bag")
    write_observations(groups, tmp_path / "bag2", tf=False)  # pose topics alone are fine


def test_custom_types_from_msg_text(tmp_path):
    texts = types_from_msg_dir(REPO_INTERFACES)
    assert "gem_occ_interfaces/msg/SubmapGraph" in texts
    with BagWriter(tmp_path / "bag", custom_types=texts) as bag:
        ts = bag.typestore
        Submap = ts.types["gem_occ_interfaces/msg/Submap"]
        graph = ts.types["gem_occ_interfaces/msg/SubmapGraph"](
            header=ma.make_header(1.5, "map", msg_type=ts),
            active_submap=7,
            submaps=[
                Submap(
                    id=7,
                    anchor=ma.matrix_to_pose(np.eye(4), msg_type=ts),
                    bounds_min=ts.types["geometry_msgs/msg/Point"](x=0.0, y=0.0, z=0.0),
                    bounds_max=ts.types["geometry_msgs/msg/Point"](x=1.0, y=2.0, z=3.0),
                    floor_level=0,
                    explored_area=4.5,
                    num_gaussians=10,
                    last_update=ma.sec_to_stamp(1.5, ts),
                    active=True,
                )
            ],
            edges=[],
        )
        bag.write("/gem_occ/submap_graph", 1_500_000_000, graph)
    with BagReader(tmp_path / "bag") as r:  # the type comes back from the bag's own definition
        ((raw, msg),) = list(r.messages())
        assert raw.msgtype == "gem_occ_interfaces/msg/SubmapGraph" and msg.submaps[0].bounds_max.z == 3.0
    (path,) = (tmp_path / "bag").glob("*.mcap")
    with path.open("rb") as f:
        ((_s, _c, _m, obj),) = list(make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages())
    assert obj.active_submap == 7 and obj.submaps[0].num_gaussians == 10


def test_existing_output_is_not_overwritten(tmp_path, frames):
    (tmp_path / "bag").mkdir()
    with pytest.raises(DataError, match="exists"):
        write_observations(frames, tmp_path / "bag")


def test_depth_out_of_16bit_range_is_a_data_error(tmp_path):
    (o,) = list(make_frames(1))
    o.depth = np.full_like(o.depth, 80.0)
    with pytest.raises(DataError, match="16UC1"):
        write_observations([o], tmp_path / "bag", depth_encoding="16UC1")
