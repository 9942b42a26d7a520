"""Bad input never stops the mapping and never changes the map: each kind is dropped, counted and named.

Offline (``realtime=False``) through ``MappingPipeline`` with a real ``Mapper``: a few good frames of the analytic
box room are integrated, then one bad frame; the bad one is dropped under its own reason, a warning names it, and a
fixed probe grid answers byte for byte as before. Property-based tests push random malformed messages through the
``msg_adapters`` readers (only AdapterError comes out) and the pipeline's ``on_*`` handlers (nothing comes out, the
map is unchanged). One live-node test checks the same over DDS.
"""

from __future__ import annotations

import contextlib
import copy
import math
import time
from types import SimpleNamespace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import msg_adapters as ma
from gem_occ_ros.config import MapperConfig
from gem_occ_ros.data.box_room import BoxRoom
from gem_occ_ros.mapper import Mapper
from gem_occ_ros.pipeline import MappingPipeline
from gem_occ_ros.pipeline.ingest import Ingest
from gem_occ_ros.pipeline.stats import DROP_REASONS, Counters, RateLimitedLog
from gem_occ_ros.predictor.oracle import OraclePredictor
from gem_occ_ros.ros.feed import frame_messages
from gem_occ_ros.sync import PUBLISH_ORDER
from gem_occ_ros.tf_buffer import TransformBuffer
from gem_occ_ros.units import NS_PER_S

ROOM = BoxRoom(width=48, height=36)
N = 12
GOOD = 2
"""Frames integrated before the bad one."""
PROBES = np.stack(np.meshgrid(*(np.arange(0.1, s, 0.35) for s in ROOM.size), indexing="ij"), -1).reshape(-1, 3)


def pipeline(*, label_map: str = "", **node: object) -> tuple[MappingPipeline, list[str]]:
    cfg = MapperConfig()
    cfg.hierarchy.enabled = False
    cfg.node.label_map = label_map
    for k, v in node.items():
        setattr(cfg.node, k, v)
    warnings: list[str] = []
    mapper = Mapper(cfg, predictor=OraclePredictor())
    return MappingPipeline(cfg, mapper=mapper, realtime=False, on_warning=warnings.append), warnings


def messages(i: int, *, stamp: float | None = None) -> dict[str, object]:
    return frame_messages(ROOM.observation(i, N, stamp=stamp))


def send(p: MappingPipeline, msgs: dict[str, object], *, camera: str = "camera", skip: tuple[str, ...] = ()) -> None:
    for stream in PUBLISH_ORDER:
        if stream in msgs and stream not in skip:
            p.on_stream(camera, stream, msgs[stream])


def answers(p: MappingPipeline) -> tuple[bytes, bytes, bytes]:
    r = p.query(PROBES)
    return r.state.tobytes(), r.label.tobytes(), r.p_occ.tobytes()


def mapped(**node: object) -> tuple[MappingPipeline, list[str], tuple[bytes, bytes, bytes]]:
    """A pipeline with GOOD frames integrated, its warnings, and its probe answers."""
    p, warnings = pipeline(**node)
    for i in range(GOOD):
        send(p, messages(i))
    p.drain()
    assert p.stats().integrated == GOOD and p.stats().dropped == 0
    return p, warnings, answers(p)


def assert_rejected(p, warnings, before, reason: str, *, words: str) -> None:
    p.drain()
    st_ = p.stats()
    assert st_.drops == {reason: 1}, st_.drops
    assert st_.integrated == GOOD
    assert reason in DROP_REASONS
    hits = [w for w in warnings if reason in w]
    assert hits and words in hits[0], warnings
    assert answers(p) == before


# ----------------------------------------------------------------------------- one test per problem
def test_image_size_differs_from_camera_info():
    p, warnings, before = mapped()
    msgs = messages(GOOD)
    o = ROOM.observation(GOOD, N)
    msgs["camera_info"] = ma.make_camera_info(o.K, ROOM.width + 8, ROOM.height, stamp=ma.sec_to_stamp(o.stamp))
    send(p, msgs)
    assert_rejected(p, warnings, before, "size_mismatch", words="camera_info says 56x36")


def test_depth_size_differs_from_the_image():
    p, warnings, before = mapped()
    msgs = messages(GOOD)
    o = ROOM.observation(GOOD, N)
    msgs["depth"] = ma.depth_to_image(o.depth[:, :-4], stamp=ma.sec_to_stamp(o.stamp))
    send(p, msgs)
    assert_rejected(p, warnings, before, "size_mismatch", words="depth is 44x36")


@pytest.mark.parametrize("stream", ["image", "depth", "semantic"])
def test_unknown_or_wrong_encoding(stream):
    p, warnings, before = mapped()
    msgs = messages(GOOD)
    msgs[stream].encoding = "yuv422_nonsense"
    send(p, msgs)
    assert_rejected(p, warnings, before, "bad_encoding", words="unsupported encoding 'yuv422_nonsense'")


def test_semantic_in_a_colour_encoding_is_a_bad_encoding():
    p, warnings, before = mapped()
    msgs = messages(GOOD)
    img = msgs["image"]
    msgs["semantic"] = copy.deepcopy(img)
    send(p, msgs)
    assert_rejected(p, warnings, before, "bad_encoding", words="not a label image")


def test_step_too_small():
    p, warnings, before = mapped()
    msgs = messages(GOOD)
    img = msgs["image"]
    img.step = img.step - 3
    img.data = bytes(img.step * img.height)
    send(p, msgs)
    assert_rejected(p, warnings, before, "bad_step", words="less than width*bytes_per_pixel")


@pytest.mark.parametrize("value", [0.0, math.nan, math.inf, -1.0])
def test_depth_without_a_valid_pixel(value):
    p, warnings, before = mapped()
    msgs = messages(GOOD)
    o = ROOM.observation(GOOD, N)
    msgs["depth"] = ma.depth_to_image(np.full_like(o.depth, value), stamp=ma.sec_to_stamp(o.stamp))
    send(p, msgs)
    assert_rejected(p, warnings, before, "bad_depth", words="no valid pixel")


def test_negative_depth_pixels_are_invalid_pixels():
    """A frame with some negative pixels maps like the same frame with 0 there."""
    o = ROOM.observation(GOOD, N)
    stamp = ma.sec_to_stamp(o.stamp)
    neg = o.depth.copy()
    neg[::3, ::2] = -2.0
    zero = np.where(neg < 0, np.float32(0.0), neg)
    results = []
    for d in (neg, zero):
        p, _, _ = mapped()
        msgs = messages(GOOD)
        msgs["depth"] = ma.depth_to_image(d, stamp=stamp)
        send(p, msgs)
        p.drain()
        assert p.stats().integrated == GOOD + 1 and p.stats().dropped == 0
        results.append(answers(p))
    assert results[0] == results[1]


@pytest.mark.parametrize("fx", [0.0, -50.0])
def test_zero_or_negative_focal_length(fx):
    p, warnings, before = mapped()
    msgs = messages(GOOD)
    k = list(msgs["camera_info"].k)
    k[0] = fx
    msgs["camera_info"].k = k
    send(p, msgs)
    assert_rejected(p, warnings, before, "bad_intrinsics", words="must be > 0")


@pytest.mark.parametrize(
    ("field", "value", "words"),
    [("position", math.nan, "NaN or inf"), ("orientation", math.nan, "NaN or inf"), ("norm", 1.5, "norm 1.5")],
)
def test_bad_pose(field, value, words):
    p, warnings, before = mapped()
    msgs = messages(GOOD)
    pose = msgs["pose"].pose
    if field == "position":
        pose.position.y = value
    elif field == "orientation":
        pose.orientation.w = value
    else:
        q = pose.orientation
        q.x, q.y, q.z, q.w = (value * v for v in (q.x, q.y, q.z, q.w))
    send(p, msgs)
    assert_rejected(p, warnings, before, "bad_pose", words=words)


def test_quaternion_close_to_unit_is_normalized():
    """| |q| - 1 | <= msg_adapters.pose.QUAT_TOL: the frame maps as with the unit quaternion."""
    assert ma.pose.QUAT_TOL == 1e-3
    results = []
    for scale in (1.0, 1.0 + 0.5 * ma.pose.QUAT_TOL):
        p, _, _ = mapped()
        msgs = messages(GOOD)
        q = msgs["pose"].pose.orientation
        q.x, q.y, q.z, q.w = (scale * v for v in (q.x, q.y, q.z, q.w))
        send(p, msgs)
        p.drain()
        assert p.stats().integrated == GOOD + 1
        results.append(answers(p))
    np.testing.assert_allclose(
        np.frombuffer(results[0][2], np.float32), np.frombuffer(results[1][2], np.float32), atol=1e-4
    )


def test_pose_jump_faster_than_max_pose_speed():
    p, warnings, before = mapped(max_pose_speed=10.0)
    msgs = messages(GOOD)
    msgs["pose"].pose.position.x += 2.0  # 2 m in 1/15 s: 30 m/s
    send(p, msgs)
    assert_rejected(p, warnings, before, "pose_jump", words="node.max_pose_speed 10")
    # The reference stays the last frame mapped: the next frame, on its path, maps.
    send(p, messages(GOOD + 1))
    p.drain()
    assert p.stats().integrated == GOOD + 1


def test_pose_jump_check_off_with_zero():
    p, _, _ = mapped(max_pose_speed=0.0)
    msgs = messages(GOOD)
    msgs["pose"].pose.position.x += 0.5
    send(p, msgs)
    p.drain()
    assert p.stats().integrated == GOOD + 1 and p.stats().dropped == 0


def test_stamp_backwards_rejected():
    p, warnings, before = mapped(stamp_backwards="reject")
    send(p, messages(GOOD, stamp=0.5 / 15))
    assert_rejected(p, warnings, before, "stamp_backwards", words="older than the newest")


def test_stamp_backwards_reset_at_the_ingest():
    """reset: the map's reset is called, /tf history and waiting frames are forgotten, /tf_static is kept, the new
    run goes on."""
    cfg = MapperConfig()
    cfg.node.stamp_backwards = "reset"
    warnings: list[str] = []
    counters = Counters(RateLimitedLog(warnings.append))
    pushed: list[object] = []
    resets: list[int] = []
    tf = TransformBuffer()
    ingest = Ingest(cfg, tf=tf, counters=counters, push=pushed.append, now=lambda: None, reset=lambda: resets.append(1))
    for i in range(3):
        for stream, msg in messages(i, stamp=10.0 + i / 15).items():
            ingest.add("camera", stream, msg)
    ingest.flush()
    assert len(pushed) == 3 and not resets
    tf.set_transform("map", "odom", 0, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), static=True)
    tf.set_transform("odom", "base", 10**10, np.ones(3), np.array([0.0, 0.0, 0.0, 1.0]))
    for i in range(2):
        for stream in PUBLISH_ORDER:
            ingest.add("camera", stream, messages(i, stamp=1.0 + i / 15)[stream])
    ingest.flush()
    # The /tf history is gone; /tf_static, sent once by its publisher, is kept for the new run.
    assert resets == [1] and tf.frames == ["map", "odom"]
    assert np.array_equal(tf.lookup("map", "odom"), np.eye(4))
    assert len(pushed) == 5 and dict(counters.drops) == {}
    assert any("resetting the map" in w for w in warnings)


def test_stamp_backwards_reset_clears_the_map():
    p, warnings, _ = mapped(stamp_backwards="reset")
    send(p, messages(0, stamp=0.01 / 15))
    p.drain()
    assert any("resetting the map" in w for w in warnings)
    fresh, _ = pipeline()
    send(fresh, messages(0, stamp=0.01 / 15))
    fresh.drain()
    assert answers(p) == answers(fresh)


def test_labels_outside_the_label_set():
    p, warnings, before = mapped()
    msgs = messages(GOOD)
    o = ROOM.observation(GOOD, N)
    sem = o.semantic.copy()
    sem[5:9, 5:9] = 40
    sem[0, 0] = 12
    msgs["semantic"] = ma.ndarray_to_image(sem, "mono8", stamp=ma.sec_to_stamp(o.stamp))
    send(p, msgs)
    assert_rejected(p, warnings, before, "bad_labels", words="outside the label set (0..11, 255): 12, 40")


def test_labels_are_checked_after_the_label_map():
    """With node.label_map, source ids (here NYU40's) are mapped first, and every mapped id is in the set."""
    p, _ = pipeline(label_map="label_maps/nyu40.yaml")
    msgs = messages(0)
    o = ROOM.observation(0, N)
    msgs["semantic"] = ma.ndarray_to_image(np.full_like(o.semantic, 40), "mono8", stamp=ma.sec_to_stamp(o.stamp))
    send(p, msgs)
    p.drain()
    assert p.stats().integrated == 1 and p.stats().dropped == 0


def test_camera_info_missing_times_out():
    p, warnings, before = mapped(camera_info_latest=False)
    o = ROOM.observation(GOOD, N)
    send(p, messages(GOOD), skip=("camera_info",))
    # A pose a second later moves message time past the synchronizer's timeout.
    p.on_pose("camera", messages(GOOD + 1, stamp=o.stamp + 1.0)["pose"])
    assert p.stats().drops == {"no_camera_info": 1}
    assert_rejected(p, warnings, before, "no_camera_info", words="no camera_info")


def test_message_for_an_unknown_camera():
    p, warnings, before = mapped()
    for stream, msg in messages(GOOD).items():
        p.on_stream("nope", stream, msg)
    p.drain()
    st_ = p.stats()
    assert st_.drops == {"unknown_camera": 5} and st_.received["nope/image"] == 1
    assert "'nope'" in warnings[0] and "not in cameras" in warnings[0]
    assert answers(p) == before


# ----------------------------------------------------------------------------- property-based
_ANY = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(-(2**70), 2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=8),
    st.binary(max_size=16),
    st.lists(st.integers(-5, 300), max_size=8),
)
_INT = st.one_of(st.integers(-3, 80), st.integers(-(2**63), 2**64), _ANY)
_FLOAT = st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.floats(-2, 2), _ANY)
_ENCODING = st.one_of(st.sampled_from([*ma.ENCODINGS, "RGB8", "bgr16", "yuv422", ""]), _ANY)


@st.composite
def raw_images(draw: st.DrawFn) -> SimpleNamespace:
    height, width = draw(_INT), draw(_INT)
    step = draw(st.one_of(_INT, st.integers(0, 400)))
    if isinstance(step, int) and isinstance(height, int) and 0 <= step * height <= 4096 and draw(st.booleans()):
        data: object = draw(st.binary(min_size=step * height, max_size=step * height))
    else:
        data = draw(st.one_of(st.binary(max_size=512), _ANY))
    return SimpleNamespace(
        header=SimpleNamespace(stamp=SimpleNamespace(sec=draw(_INT), nanosec=draw(_INT)), frame_id=draw(_ANY)),
        height=height,
        width=width,
        encoding=draw(_ENCODING),
        is_bigendian=draw(st.one_of(st.integers(0, 1), st.booleans())),
        step=step,
        data=data,
    )


@st.composite
def raw_compressed(draw: st.DrawFn) -> SimpleNamespace:
    fmt = draw(
        st.one_of(st.sampled_from(["jpeg", "png", "16UC1; compressedDepth", "32FC1; compressedDepth png"]), _ANY)
    )
    magic = draw(st.sampled_from([b"", b"\x89PNG\r\n\x1a\n", b"\xff\xd8\xff", bytes(12) + b"\x89PNG\r\n\x1a\n"]))
    return SimpleNamespace(header=SimpleNamespace(), format=fmt, data=magic + draw(st.binary(max_size=64)))


@st.composite
def raw_camera_infos(draw: st.DrawFn) -> SimpleNamespace:
    k = draw(
        st.one_of(
            st.lists(_FLOAT, min_size=0, max_size=10), st.lists(st.floats(-100, 100), min_size=9, max_size=9), _ANY
        )
    )
    roi = SimpleNamespace(x_offset=draw(_INT), y_offset=draw(_INT), width=draw(_INT), height=draw(_INT))
    return SimpleNamespace(
        header=SimpleNamespace(frame_id=draw(_ANY)),
        k=k,
        d=draw(st.one_of(st.lists(_FLOAT, max_size=15), _ANY)),
        distortion_model=draw(st.one_of(st.sampled_from(["plumb_bob", "equidistant", "x"]), _ANY)),
        width=draw(_INT),
        height=draw(_INT),
        roi=roi,
        binning_x=draw(_INT),
        binning_y=draw(_INT),
    )


@st.composite
def raw_poses(draw: st.DrawFn) -> SimpleNamespace:
    pos = SimpleNamespace(x=draw(_FLOAT), y=draw(_FLOAT), z=draw(_FLOAT))
    q = SimpleNamespace(x=draw(_FLOAT), y=draw(_FLOAT), z=draw(_FLOAT), w=draw(_FLOAT))
    pose = SimpleNamespace(position=pos, orientation=q)
    header = SimpleNamespace(stamp=SimpleNamespace(sec=draw(_INT), nanosec=draw(_INT)), frame_id="map")
    return draw(st.sampled_from([SimpleNamespace(header=header, pose=pose), pose, SimpleNamespace(header=header)]))


PROPERTY = settings(max_examples=150, deadline=1000, suppress_health_check=[HealthCheck.too_slow])


def _only_adapter_errors(fn, *args, **kw) -> None:
    with contextlib.suppress(ma.AdapterError):
        fn(*args, **kw)


@PROPERTY
@given(msg=st.one_of(raw_images(), raw_compressed()))
def test_image_readers_raise_only_adapter_errors(msg):
    _only_adapter_errors(ma.image_to_rgb, msg)
    _only_adapter_errors(ma.image_to_depth, msg)
    _only_adapter_errors(ma.image_to_labels, msg)
    if not hasattr(msg, "format"):
        _only_adapter_errors(ma.image_to_ndarray, msg)


@PROPERTY
@given(msg=raw_camera_infos())
def test_camera_info_reader_raises_only_adapter_errors(msg):
    _only_adapter_errors(ma.camera_info_to_intrinsics, msg)


@PROPERTY
@given(msg=raw_poses(), stamp=st.builds(SimpleNamespace, sec=_INT, nanosec=_INT))
def test_pose_and_stamp_readers_raise_only_adapter_errors(msg, stamp):
    _only_adapter_errors(ma.pose_to_matrix, msg)
    _only_adapter_errors(ma.stamp_to_ns, stamp)


@PROPERTY
@given(q=st.tuples(*[st.floats(allow_nan=True, allow_infinity=True)] * 4))
def test_random_quaternions_are_normalized_or_rejected(q):
    try:
        R = ma.quaternion_to_matrix(*q)
    except ma.AdapterError:
        assert not all(map(math.isfinite, q)) or abs(math.sqrt(sum(v * v for v in q)) - 1) > ma.pose.QUAT_TOL
        return
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)


class _Live:
    """One pipeline shared by the handler properties (the mapper compiles once), with its latest probe answers."""

    p: MappingPipeline | None = None
    before: tuple[bytes, bytes, bytes] = (b"", b"", b"")
    stamp_ns = 0


def _live() -> _Live:
    if _Live.p is None:
        _Live.p, _, _Live.before = mapped()
        _Live.stamp_ns = round(GOOD / 15 * NS_PER_S)
    return _Live


def _stamp_of(t_ns: int) -> object:
    return ma.ns_to_stamp(t_ns)


_MUTATIONS = ("encoding", "step", "data", "size", "k", "nan_pose", "quaternion", "stamp", "depth", "labels", "drop")


@settings(max_examples=60, deadline=3000, suppress_health_check=[HealthCheck.too_slow])
@given(
    mutations=st.lists(st.sampled_from(_MUTATIONS), min_size=1, max_size=3, unique=True),
    enc=_ENCODING,
    step_delta=st.integers(-200, -1),
    data_len=st.integers(0, 9000),
    size=st.tuples(st.integers(1, 60), st.integers(1, 60)),
    fx=st.one_of(st.floats(max_value=0.0), st.just(math.nan)),
    bad=st.sampled_from([math.nan, math.inf, -math.inf]),
    qscale=st.one_of(st.floats(0.0, 0.99), st.floats(1.01, 1e6)),
    back_s=st.floats(0.001, 100.0),
    depth_value=st.sampled_from([0.0, math.nan, math.inf, -3.0]),
    label=st.integers(12, 254),
    drop_stream=st.sampled_from(["camera_info", "pose", "image"]),
)
def test_handlers_never_raise_and_bad_frames_never_change_the_map(
    mutations, enc, step_delta, data_len, size, fx, bad, qscale, back_s, depth_value, label, drop_stream
):
    live = _live()
    p = live.p
    assert p is not None
    live.stamp_ns += NS_PER_S // 15
    t_ns = live.stamp_ns
    o = ROOM.observation(GOOD, N, stamp=t_ns / NS_PER_S)
    msgs = frame_messages(o)
    skip: tuple[str, ...] = ()
    for m in mutations:
        img = msgs["image"]
        if m == "encoding":
            # Not one that reads this rgb8 buffer as a colour image (mono8 would, with row padding).
            usable = isinstance(enc, str) and enc.lower() in ("rgb8", "bgr8", "mono8", "8uc1")
            img.encoding = "yuv422" if usable or not isinstance(enc, str) else enc
        elif m == "step":
            img.step = max(0, img.step + step_delta)
        elif m == "data":
            img.data = bytes(data_len if data_len != img.step * img.height else data_len + 1)
        elif m == "size":
            w, h = size if size != (ROOM.width, ROOM.height) else (size[0] + 1, size[1])
            msgs["camera_info"] = ma.make_camera_info(ROOM.K, w, h, stamp=_stamp_of(t_ns))
        elif m == "k":
            k = list(msgs["camera_info"].k)
            k[4] = fx
            msgs["camera_info"].k = k
        elif m == "nan_pose":
            msgs["pose"].pose.position.z = bad
        elif m == "quaternion":
            q = msgs["pose"].pose.orientation
            q.x, q.y, q.z, q.w = (qscale * v for v in (q.x, q.y, q.z, q.w))
        elif m == "stamp":
            # Older than the last good frame, so older than the newest image whatever came since.
            back = _stamp_of(round((GOOD - 1) / 15 * NS_PER_S) - round(back_s * NS_PER_S))
            for msg in msgs.values():
                msg.header.stamp = back
        elif m == "depth":
            msgs["depth"] = ma.depth_to_image(np.full_like(o.depth, depth_value), stamp=_stamp_of(t_ns))
        elif m == "labels":
            sem = o.semantic.copy()
            sem[len(sem) // 2] = label
            msgs["semantic"] = ma.ndarray_to_image(sem, "mono8", stamp=_stamp_of(t_ns))
        else:
            skip = (drop_stream,)
    integrated = p.stats().integrated
    for stream in PUBLISH_ORDER:
        if stream not in skip:
            p.on_stream("camera", stream, msgs[stream])
    p.on_tf(SimpleNamespace(transforms=[SimpleNamespace()]))
    p.on_tf(SimpleNamespace(transforms=7))
    p.drain()
    st_ = p.stats()
    assert st_.integrated == integrated, (mutations, st_.drops)
    assert set(st_.drops) <= set(DROP_REASONS)
    assert answers(p) == live.before


@settings(max_examples=80, deadline=1000)
@given(
    stream=st.sampled_from(["image", "camera_info", "pose", "depth", "semantic"]),
    msg=st.one_of(raw_images(), raw_compressed(), raw_camera_infos(), raw_poses(), _ANY),
)
def test_handlers_take_any_object(stream, msg):
    live = _live()
    p = live.p
    assert p is not None
    integrated = p.stats().integrated
    p.on_stream("camera", stream, msg)
    p.on_tf(msg)
    p.on_tf(msg, static=True)
    p.drain()
    assert p.stats().integrated == integrated
    assert answers(p) == live.before


# ----------------------------------------------------------------------------- live node
@pytest.mark.ros
@pytest.mark.slow
def test_live_node_counts_bad_input_and_keeps_mapping(start_node, client, write_params, tmp_path):
    room = BoxRoom(width=64, height=48)
    params = write_params(tmp_path / "p.yaml", MapperConfig(), node__input_reliability="reliable", node__queue_size=50)
    node = start_node(params)
    client.wait_for_node()

    def publish(msgs: dict[str, object]) -> None:
        for stream in PUBLISH_ORDER:
            client.pubs[("camera", stream)].publish(msgs[stream])
        time.sleep(0.1)

    bad = []
    for i, kind in enumerate(("bad_encoding", "bad_intrinsics", "bad_pose", "bad_labels", "bad_depth")):
        o = room.observation(i, N)
        msgs = frame_messages(o)
        if kind == "bad_encoding":
            msgs["image"].encoding = "yuv422_nonsense"
        elif kind == "bad_intrinsics":
            k = list(msgs["camera_info"].k)
            k[0] = 0.0
            msgs["camera_info"].k = k
        elif kind == "bad_pose":
            msgs["pose"].pose.position.x = math.nan
        elif kind == "bad_labels":
            sem = o.semantic.copy()
            sem[0] = 77
            msgs["semantic"] = ma.ndarray_to_image(sem, "mono8", stamp=ma.sec_to_stamp(o.stamp))
        else:
            msgs["depth"] = ma.depth_to_image(np.zeros_like(o.depth), stamp=ma.sec_to_stamp(o.stamp))
        publish(msgs)
        bad.append(kind)
    client.wait_for(
        lambda: all(client.diag(f"dropped.{k}") >= 1 for k in bad), 30, what="every bad frame counted in /diagnostics"
    )
    assert client.diag("integrated") == 0
    publish(frame_messages(room.observation(len(bad), N)))
    client.wait_for(lambda: client.diag("integrated") >= 1, 30, what="the good frame integrated")
    assert node.proc.poll() is None
    r = client.query_points(np.array([[2.5, 2.0, 0.0], [0.0, 2.0, 1.3]]))
    assert r.success
    assert node.stop() == 0
    out = node.output()
    assert "unsupported encoding 'yuv422_nonsense'" in out and "outside the label set" in out
