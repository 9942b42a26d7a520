"""StampSynchronizer: exact then approximate match, slop, pano groups, optional streams, drop accounting."""

from __future__ import annotations

import pytest

from gem_occ_ros.errors import InputError
from gem_occ_ros.sync import StampSynchronizer

MS = 1_000_000


def make(cameras, **kw):
    # idle_timeout 0: streams never heard of are not waited for (start-up waiting has its own test).
    kw.setdefault("idle_timeout", 0.0)
    return StampSynchronizer(cameras, **kw)


def feed(sync, camera, stream, t_ms, *, now=None, frame_id="cam"):
    return sync.add(camera, stream, f"{camera}/{stream}@{t_ms}", int(t_ms * MS), frame_id=frame_id, now=now)


def frame_of(groups):
    assert len(groups) == 1 and len(groups[0].frames) == 1
    return groups[0].frames[0]


def test_exact_match_completes_immediately():
    s = make(["cam"])
    assert feed(s, "cam", "camera_info", 100) == []
    assert feed(s, "cam", "pose", 100) == []
    f = frame_of(feed(s, "cam", "image", 100))
    assert (f.image, f.camera_info, f.pose) == ("cam/image@100", "cam/camera_info@100", "cam/pose@100")
    assert f.depth is None and f.semantic is None and f.stamp_ns == 100 * MS


def test_exact_match_preferred_over_nearer_neighbours():
    s = make(["cam"], slop=0.05)
    for t in (95, 100, 103):
        feed(s, "cam", "pose", t)
    feed(s, "cam", "camera_info", 100)
    assert frame_of(feed(s, "cam", "image", 100)).pose == "cam/pose@100"


def test_approximate_match_within_slop_waits_for_a_later_message():
    s = make(["cam"], slop=0.02)
    feed(s, "cam", "camera_info", 100)
    feed(s, "cam", "pose", 92)  # within slop, but a nearer one may still come
    assert feed(s, "cam", "image", 100) == []
    f = frame_of(feed(s, "cam", "pose", 104))  # after the image stamp: settles the nearest
    assert f.pose == "cam/pose@104"
    assert s.unused == {}  # pruning has not run past 92 yet


def test_outside_slop_is_dropped_and_counted():
    drops = []
    s = make(["cam"], slop=0.01, on_drop=lambda *a: drops.append(a))
    feed(s, "cam", "camera_info", 100)
    feed(s, "cam", "pose", 80)
    feed(s, "cam", "image", 100)
    assert feed(s, "cam", "pose", 130) == []  # settled: nothing within 10 ms
    assert s.drops == {"no_pose": 1}
    reason, camera, detail = drops[0]
    assert (reason, camera) == ("no_pose", "cam") and "no pose within 0.01 s" in detail


def test_required_stream_times_out_in_message_time():
    s = make(["cam"], timeout=0.2)
    for t in (0, 100, 200):
        feed(s, "cam", "camera_info", t)
        feed(s, "cam", "image", t)
    assert s.drops == {}  # still waiting for poses (0.2 s not yet exceeded)
    feed(s, "cam", "camera_info", 300)
    feed(s, "cam", "image", 300)
    assert s.drops == {"no_pose": 1}  # only the frame at 0 is older than 0.2 s


def test_wall_clock_timeout_via_poll():
    s = make(["cam"], timeout=0.5)
    feed(s, "cam", "camera_info", 0, now=10.0)
    feed(s, "cam", "image", 0, now=10.0)
    assert s.poll(10.3) == [] and s.drops == {}
    s.poll(10.6)
    assert s.drops == {"no_pose": 1}
    assert s.pending_count() == 0


def test_optional_streams_waited_for_then_skipped():
    s = make(["cam"], optional_timeout=0.1, idle_timeout=1.0)
    # Depth arrives for the first frame: the stream is active.
    feed(s, "cam", "depth", 0)
    for stream in ("semantic", "camera_info", "pose"):
        feed(s, "cam", stream, 0)
    f = frame_of(feed(s, "cam", "image", 0))
    assert (f.depth, f.semantic) == ("cam/depth@0", "cam/semantic@0")
    # The next frame's depth never comes: it waits optional_timeout (message time), then goes without.
    for stream in ("semantic", "camera_info", "pose"):
        feed(s, "cam", stream, 50)
    assert feed(s, "cam", "image", 50) == []
    out = []
    for stream in ("semantic", "camera_info", "pose", "image"):
        out += feed(s, "cam", stream, 200)  # message time passes 50 + optional_timeout
    assert [g.frames[0].stamp_ns for g in out] == [50 * MS]  # the frame at 200 waits for its depth
    assert out[0].frames[0].depth is None and out[0].frames[0].semantic == "cam/semantic@50"
    assert s.missing == {"depth": 1} and s.drops == {}


def test_never_seen_optional_stream_stops_being_waited_for():
    s = make(["cam"], optional_timeout=0.1, idle_timeout=0.5)
    done = []
    for t in range(0, 1000, 100):
        feed(s, "cam", "camera_info", t)
        feed(s, "cam", "pose", t)
        done += [g.stamp_ns // MS for g in feed(s, "cam", "image", t)]
    # Frames within idle_timeout of start-up wait for a possible semantic stream; later ones go at once.
    assert done[-1] == 900
    assert s.drops == {} and s.missing == {}  # a stream never heard of is not "missing"


def test_a_required_depth_stream_is_waited_for_like_a_pose_then_the_frame_is_dropped():
    """With depth required (predictor.mode: oracle), a frame never goes on without it: it waits the required
    timeout, not the optional one, even while no depth was ever heard of, and is then dropped as no_depth."""
    drops = []
    s = make(["cam"], timeout=0.2, optional_timeout=0.05, required=("depth",), on_drop=lambda *a: drops.append(a))
    for stream in ("camera_info", "pose"):
        feed(s, "cam", stream, 0)
    assert feed(s, "cam", "image", 0) == []  # no depth yet: waits
    out = []
    for stream in ("camera_info", "pose", "image"):
        out += feed(s, "cam", stream, 100)  # past the optional timeout, within the required one
    assert out == [] and s.drops == {}
    # Depth at 100 completes the frame at 100 and settles the one at 0 (streams arrive in stamp order: no
    # depth at 0 will come).
    out += feed(s, "cam", "depth", 100)
    assert [g.frames[0].stamp_ns for g in out] == [100 * MS]
    assert out[0].frames[0].depth == "cam/depth@100"
    assert s.drops == {"no_depth": 1}
    assert drops[0][0] == "no_depth" and "no depth image within" in drops[0][2]


def test_a_required_depth_that_never_comes_drops_the_frame_after_the_timeout():
    s = make(["cam"], timeout=0.2, required=("depth",))
    out = []
    for t in (0, 100, 300):
        for stream in ("camera_info", "pose", "image"):
            out += feed(s, "cam", stream, t)
    assert out == [] and s.drops == {"no_depth": 1}  # the frame at 0; 100 and 300 still wait
    s.flush()
    assert s.drops == {"no_depth": 3}


def test_only_optional_streams_can_be_required():
    with pytest.raises(ValueError, match="required streams must be among"):
        make(["cam"], required=("pose",))


def test_camera_info_latest_serves_a_latched_camera_info():
    s = make(["cam"], idle_timeout=0.5)
    feed(s, "cam", "camera_info", 0)  # published once
    out = []
    for t in range(1000, 1500, 100):
        feed(s, "cam", "pose", t)
        out += feed(s, "cam", "image", t)
    assert [g.frames[0].camera_info for g in out] == ["cam/camera_info@0"] * 5
    strict = make(["cam"], camera_info_latest=False, idle_timeout=0.5, timeout=0.2)
    feed(strict, "cam", "camera_info", 0)
    for t in range(1000, 1500, 100):
        feed(strict, "cam", "pose", t)
        feed(strict, "cam", "image", t)
    assert strict.drops["no_camera_info"] >= 2


def test_pano_group_of_cameras_with_one_stamp():
    cams = ["front", "left", "right"]
    s = make(cams, slop=0.005)
    out = []
    for cam in reversed(cams):  # arrival order differs from the configured order
        feed(s, cam, "camera_info", 100)
        feed(s, cam, "pose", 100)
        out += feed(s, cam, "image", 100)
    assert len(out) == 1 and out[0].complete
    assert [f.camera for f in out[0].frames] == cams


def test_partial_group_after_timeout_is_counted():
    s = make(["a", "b"], timeout=0.2)
    feed(s, "a", "camera_info", 0)
    feed(s, "a", "pose", 0)
    assert feed(s, "a", "image", 0) == []  # waits for camera b
    out = feed(s, "a", "camera_info", 300)  # message time passes the timeout
    assert [(g.stamp_ns // MS, g.complete, len(g.frames)) for g in out] == [(0, False, 1)]
    assert s.partial_groups == 1


def test_flush_decides_everything_and_counts_unused_messages():
    s = make(["cam"])
    feed(s, "cam", "camera_info", 0)
    feed(s, "cam", "pose", 0)
    feed(s, "cam", "image", 0)
    feed(s, "cam", "image", 15)  # its nearest pose (0) is within slop but not settled until flush
    feed(s, "cam", "image", 40)  # no pose within slop: dropped at flush
    feed(s, "cam", "depth", 50)  # never matches an image (and was heard of too late to be awaited)
    out = s.flush()
    assert [g.stamp_ns // MS for g in out] == [15]
    assert s.drops == {"no_pose": 1}
    assert s.unused["depth"] == 1
    assert s.pending_count() == 0


def test_duplicate_and_overflow_drops():
    s = make(["cam"], max_pending=3, timeout=10.0)
    feed(s, "cam", "image", 0)
    feed(s, "cam", "image", 0)
    assert s.drops == {"duplicate": 1}
    for t in (10, 20, 30):
        feed(s, "cam", "image", t)
    assert s.drops["sync_overflow"] == 1
    assert s.pending_count() == 3


def test_pose_lookup_waits_for_tf_then_drops_with_the_error():
    available = {}

    def lookup(frame_id, stamp):
        if stamp not in available:
            raise InputError(f"no transform map -> {frame_id} at {stamp}")
        return available[stamp]

    drops = []
    s = make(["cam"], timeout=0.2, pose_lookup=lookup, on_drop=lambda *a: drops.append(a))
    feed(s, "cam", "camera_info", 0)
    assert feed(s, "cam", "image", 0, frame_id="cam_optical") == []
    available[0] = "T@0"
    f = frame_of(s.advance(10 * MS))  # /tf arrived: retried
    assert f.pose == "T@0" and f.frame_id == "cam_optical"
    feed(s, "cam", "camera_info", 100)
    feed(s, "cam", "image", 100, frame_id="cam_optical")
    s.advance(400 * MS)
    assert s.drops == {"no_tf": 1}
    assert "no transform map -> cam_optical" in drops[0][2]


def test_unknown_camera_or_stream_raises():
    s = make(["cam"])
    with pytest.raises(KeyError):
        feed(s, "other", "image", 0)
    with pytest.raises(KeyError):
        feed(s, "cam", "lidar", 0)
