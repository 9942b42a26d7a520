"""MappingPipeline with a real robot's inputs: compressed colour and depth, Odometry poses, depth scale, label maps.

Each input form is checked against the raw form of the same frames: the map (or the observation the mapper got)
must be the same, exactly where the encoding is lossless (PNG, 16-bit depth) and closely for JPEG.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import msg_adapters as ma
from gem_occ_ros.config import MapperConfig
from gem_occ_ros.data.box_room import BoxRoom
from gem_occ_ros.errors import ConfigError
from gem_occ_ros.labels import (
    BED,
    CEILING,
    CHAIR,
    FLOOR,
    FURNITURE,
    IGNORE,
    OBJECTS,
    SOFA,
    STATE_OCCUPIED,
    TABLE,
    TV,
    WALL,
    WINDOW,
)
from gem_occ_ros.mapper import Mapper
from gem_occ_ros.pipeline import MappingPipeline
from gem_occ_ros.predictor.oracle import OraclePredictor
from gem_occ_ros.ros.feed import frame_messages, tf_message
from gem_occ_ros.sync import PUBLISH_ORDER
from gem_occ_ros.types import LocalEvidence, Observation

ROOM = BoxRoom(width=64, height=48)
N = 4
FRAME = "camera_optical"
NYU40 = Path(__file__).resolve().parents[1] / "config" / "label_maps" / "nyu40.yaml"


class RecordingPredictor(OraclePredictor):
    """The oracle predictor, keeping every observation the mapper hands it."""

    def __init__(self) -> None:
        super().__init__()
        self.seen: list[Observation] = []

    def predict(self, obs: Observation) -> LocalEvidence:
        self.seen.append(obs)
        return super().predict(obs)


def pipeline(pose_source: str = "topic", **node: object) -> tuple[MappingPipeline, RecordingPredictor]:
    cfg = MapperConfig()
    cfg.hierarchy.enabled = False
    cfg.pose_source = pose_source
    for k, v in node.items():
        setattr(cfg.node, k, v)
    cfg.validate()
    predictor = RecordingPredictor()
    return MappingPipeline(cfg, mapper=Mapper(cfg, predictor=predictor), realtime=False), predictor


def stamp_ns(obs: Observation) -> int:
    return ma.stamp_to_ns(ma.sec_to_stamp(obs.stamp))


def feed(p: MappingPipeline, msgs: dict[str, object]) -> None:
    for stream in PUBLISH_ORDER:
        if stream in msgs:
            p.on_stream("camera", stream, msgs[stream])


def compressed_messages(obs: Observation, *, colour: str, depth_scale: float = 1000.0) -> dict[str, object]:
    """The frame's messages with colour and labels as CompressedImage and depth as compressedDepth."""
    msgs = frame_messages(obs, frame_id=FRAME)
    t = stamp_ns(obs)
    msgs["image"] = ma.rgb_to_compressed_image(obs.rgb, format=colour, stamp_ns=t, frame_id=FRAME)
    msgs["depth"] = ma.depth_to_compressed_depth(obs.depth, stamp_ns=t, frame_id=FRAME, depth_scale=depth_scale)
    msgs["semantic"] = ma.rgb_to_compressed_image(obs.semantic, format="png", stamp_ns=t, frame_id=FRAME)
    return msgs


def map_answer(p: MappingPipeline):
    shape, r = p.query_box(np.zeros(3), np.array(ROOM.size), 0.1)
    return shape, r


def raw_16uc1_map():
    p, pred = pipeline()
    for i in range(N):
        feed(p, frame_messages(ROOM.observation(i, N), frame_id=FRAME, depth_encoding="16UC1"))
    assert p.drain() == N
    return p, pred


def test_png_colour_labels_and_compressed_depth_give_the_raw_map_exactly():
    raw, raw_pred = raw_16uc1_map()
    p, pred = pipeline()
    for i in range(N):
        feed(p, compressed_messages(ROOM.observation(i, N), colour="png"))
    assert p.drain() == N and p.stats().dropped == 0
    for a, b in zip(pred.seen, raw_pred.seen, strict=True):
        np.testing.assert_array_equal(a.rgb, b.rgb)
        np.testing.assert_array_equal(a.depth, b.depth)
        np.testing.assert_array_equal(a.semantic, b.semantic)
    (shape_a, a), (shape_b, b) = map_answer(p), map_answer(raw)
    assert shape_a == shape_b
    for field in ("state", "label", "p_occ", "label_prob"):
        np.testing.assert_array_equal(getattr(a, field), getattr(b, field))
    assert (a.state == STATE_OCCUPIED).sum() > 100


def test_jpeg_colour_gives_close_colour_and_the_same_occupancy():
    raw, raw_pred = raw_16uc1_map()
    p, pred = pipeline()
    for i in range(N):
        feed(p, compressed_messages(ROOM.observation(i, N), colour="jpeg"))
    assert p.drain() == N and p.stats().dropped == 0
    for a, b in zip(pred.seen, raw_pred.seen, strict=True):
        diff = np.abs(a.rgb.astype(np.int16) - b.rgb.astype(np.int16))
        assert a.rgb.shape == b.rgb.shape and diff.mean() < 4.0  # lossy, but the same picture
        np.testing.assert_array_equal(a.depth, b.depth)
    (_, a), (_, b) = map_answer(p), map_answer(raw)
    assert (a.state == b.state).mean() > 0.99
    occ = (a.state == STATE_OCCUPIED) & (b.state == STATE_OCCUPIED)
    assert occ.sum() > 100 and (a.label[occ] == b.label[occ]).mean() > 0.99


def test_depth_scale_applies_to_16uc1_and_compressed_depth():
    scale = 4000.0  # a quarter-millimetre sensor
    p, pred = pipeline(depth_scale=scale)
    q, qpred = pipeline(depth_scale=scale)
    for i in range(2):
        obs = ROOM.observation(i, 2)
        msgs = frame_messages(obs, frame_id=FRAME)
        units = np.round(obs.depth * scale).astype(np.uint16)
        msgs["depth"] = ma.ndarray_to_image(units, "16UC1", stamp=ma.sec_to_stamp(obs.stamp), frame_id=FRAME)
        feed(p, msgs)
        feed(q, compressed_messages(obs, colour="png", depth_scale=scale))
    p.drain()
    q.drain()
    for i, (a, b) in enumerate(zip(pred.seen, qpred.seen, strict=True)):
        want = ROOM.observation(i, 2).depth
        np.testing.assert_allclose(a.depth, want, atol=0.5 / scale + 1e-6)
        np.testing.assert_array_equal(a.depth, b.depth)
    # The default (millimetres) reads the same units four times too far.
    r, rpred = pipeline()
    obs = ROOM.observation(0, 2)
    msgs = frame_messages(obs, frame_id=FRAME)
    units = np.round(obs.depth * scale).astype(np.uint16)
    msgs["depth"] = ma.ndarray_to_image(units, "16UC1", stamp=ma.sec_to_stamp(obs.stamp), frame_id=FRAME)
    feed(r, msgs)
    r.drain()
    np.testing.assert_allclose(rpred.seen[0].depth, pred.seen[0].depth * 4, rtol=1e-6)


# ------------------------------------------------------------------ pose_source: odom
T_BASE_CAM = np.array(
    [[0.0, 0.0, 1.0, 0.12], [-1.0, 0.0, 0.0, 0.03], [0.0, -1.0, 0.0, 0.45], [0.0, 0.0, 0.0, 1.0]]
)  # an optical frame (z forward) on a robot base (x forward), 45 cm up


def odometry(T_map_child: np.ndarray, stamp: float, *, child: str = "base_link", frame: str = "map"):
    from geometry_msgs.msg import PoseWithCovariance
    from nav_msgs.msg import Odometry

    return Odometry(
        header=ma.make_header(ma.sec_to_stamp(stamp), frame),
        child_frame_id=child,
        pose=PoseWithCovariance(pose=ma.matrix_to_pose(T_map_child)),
    )


def odom_frames(p: MappingPipeline, *, child: str = "base_link", frame: str = "map", T_child_cam=T_BASE_CAM):
    for i in range(N):
        obs = ROOM.observation(i, N)
        msgs = frame_messages(obs, frame_id=FRAME)
        msgs["pose"] = odometry(obs.T_world_cam @ np.linalg.inv(T_child_cam), obs.stamp, child=child, frame=frame)
        feed(p, msgs)


def poses(pred: RecordingPredictor) -> list[np.ndarray]:
    return [o.T_world_cam for o in pred.seen]


def test_odometry_with_a_static_tf_offset_gives_the_topic_poses():
    topic, tpred = pipeline()
    for i in range(N):
        feed(topic, frame_messages(ROOM.observation(i, N), frame_id=FRAME))
    topic.drain()
    p, pred = pipeline("odom")
    p.on_tf(tf_message([("base_link", FRAME, 0.0, T_BASE_CAM)]), static=True)
    odom_frames(p)
    assert p.drain() == N and p.stats().dropped == 0, p.stats().drops
    assert len(poses(pred)) == N
    for a, b in zip(poses(pred), poses(tpred), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-9)
    (_, a), (_, b) = map_answer(p), map_answer(topic)
    assert (a.state == b.state).mean() > 0.999


def test_odometry_with_a_tf_offset_at_the_stamp():
    p, pred = pipeline("odom")
    for i in range(N):  # /tf of the mount at every frame's stamp (e.g. a pan unit), before the frame
        p.on_tf(tf_message([("base_link", FRAME, ROOM.observation(i, N).stamp, T_BASE_CAM)]))
    odom_frames(p)
    assert p.drain() == N, p.stats().drops
    for i, T in enumerate(poses(pred)):
        np.testing.assert_allclose(T, ROOM.observation(i, N).T_world_cam, atol=1e-9)


def test_odometry_of_the_camera_frame_itself_needs_no_tf():
    p, pred = pipeline("odom")
    odom_frames(p, child=FRAME, T_child_cam=np.eye(4))
    assert p.drain() == N
    for i, T in enumerate(poses(pred)):
        np.testing.assert_allclose(T, ROOM.observation(i, N).T_world_cam, atol=1e-9)


def test_odometry_without_the_tf_to_the_camera_drops_and_counts_the_frames():
    warnings: list[str] = []
    cfg = MapperConfig()
    cfg.pose_source = "odom"
    cfg.hierarchy.enabled = False
    p = MappingPipeline(
        cfg, mapper=Mapper(cfg, predictor=RecordingPredictor()), realtime=False, on_warning=warnings.append
    )
    odom_frames(p)
    p.drain()
    st = p.stats()
    assert st.integrated == 0 and st.drops == {"no_tf": N}
    assert any("no_tf" in w and "base_link" in w for w in warnings), warnings


def test_odometry_in_another_frame_than_the_map_is_dropped():
    p, pred = pipeline("odom")
    p.on_tf(tf_message([("base_link", FRAME, 0.0, T_BASE_CAM)]), static=True)
    odom_frames(p, frame="odom")
    p.drain()
    assert not pred.seen and p.stats().drops == {"bad_message": N}


# ------------------------------------------------------------------ label maps
NYU40_OF = {
    CEILING: 22,
    FLOOR: 2,
    WALL: 1,
    WINDOW: 9,
    CHAIR: 5,
    BED: 4,
    SOFA: 6,
    TABLE: 7,
    TV: 25,
    FURNITURE: 3,
    OBJECTS: 40,
}  # one NYU40 id per class


def test_the_label_map_turns_nyu40_ids_into_the_11_classes():
    p, pred = pipeline(label_map=str(NYU40))
    want = []
    for i in range(2):
        obs = ROOM.observation(i, 2)
        nyu = np.zeros_like(obs.semantic)
        for cls, nyu_id in NYU40_OF.items():
            nyu[obs.semantic == cls] = nyu_id
        nyu[:4, :4] = 41  # not an NYU40 id
        nyu[4:8, :4] = 0  # NYU40's unlabelled
        expected = obs.semantic.copy()
        expected[:8, :4] = IGNORE
        want.append(expected)
        msgs = frame_messages(obs, frame_id=FRAME)
        msgs["semantic"] = ma.ndarray_to_image(nyu, "mono8", stamp=ma.sec_to_stamp(obs.stamp), frame_id=FRAME)
        feed(p, msgs)
    assert p.drain() == 2
    for got, expected in zip(pred.seen, want, strict=True):
        np.testing.assert_array_equal(got.semantic, expected)
    assert len(np.unique(want[0])) >= 4  # the room shows several classes


def test_without_a_label_map_labels_pass_unchanged():
    p, pred = pipeline()
    obs = ROOM.observation(0, 2)
    feed(p, frame_messages(obs, frame_id=FRAME))
    p.drain()
    np.testing.assert_array_equal(pred.seen[0].semantic, obs.semantic)


def test_a_bad_label_map_stops_the_pipeline_naming_the_file(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("map:\n  3: sky\n")
    with pytest.raises(ConfigError, match=r"bad\.yaml: map entry 3"):
        pipeline(label_map=str(bad))
    with pytest.raises(ConfigError, match="not found"):
        pipeline(label_map=str(tmp_path / "absent.yaml"))
