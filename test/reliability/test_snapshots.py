"""Nothing lost: rotating snapshots, the newest valid one on resume, SIGKILL at any moment (issue 15, item 3).

The unit tests drive :mod:`gem_occ_ros.snapshots` with real map files (core.persistence); the node tests kill
a real ``gem_occ_node`` with SIGKILL and restart it with ``node.resume: true``.
"""

from __future__ import annotations

import contextlib
import os
import random
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from gem_occ_ros import load_map, snapshots
from gem_occ_ros.config import MapperConfig
from gem_occ_ros.core.persistence import read_map_file, write_map_file
from gem_occ_ros.errors import MapFormatError
from gem_occ_ros.labels import STATE_OCCUPIED
from gem_occ_ros.ros.feed import BoxRoom

# ------------------------------------------------------------------------------------------------ unit tests


def _save(k: int):
    def save(p: Path) -> None:
        write_map_file(p, {"k": k}, {"a": np.arange(1000 + k, dtype=np.int64)})

    return save


def _k(p: Path) -> int:
    return int(read_map_file(p)[0]["k"])


def _truncate(p: Path) -> None:
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 2])


def _corrupt(p: Path) -> None:
    data = bytearray(p.read_bytes())
    data[len(data) // 2] ^= 0xFF
    p.write_bytes(bytes(data))


def test_rotation_keeps_the_last_k_newest_first(tmp_path):
    path = tmp_path / "maps" / "auto.gemocc"
    for k in range(5):
        snapshots.write_snapshot(path, keep=3, save=_save(k))
    assert [p.name for p in snapshots.snapshot_paths(path)] == ["auto.gemocc", "auto.gemocc.1", "auto.gemocc.2"]
    assert [_k(p) for p in snapshots.snapshot_paths(path)] == [4, 3, 2]
    assert sorted(p.name for p in path.parent.iterdir()) == ["auto.gemocc", "auto.gemocc.1", "auto.gemocc.2"]
    # A smaller keep later removes the numbers beyond it; keep=1 replaces the one file.
    snapshots.write_snapshot(path, keep=2, save=_save(5))
    assert [_k(p) for p in snapshots.snapshot_paths(path)] == [5, 4]
    snapshots.write_snapshot(path, keep=1, save=_save(6))
    assert [_k(p) for p in snapshots.snapshot_paths(path)] == [6]
    with pytest.raises(ValueError, match="keep"):
        snapshots.write_snapshot(path, keep=0, save=_save(7))


@pytest.mark.parametrize("keep", [1, 2, 3])
def test_a_kill_at_any_step_of_a_write_leaves_the_previous_snapshot(tmp_path, monkeypatch, keep):
    """Stop the write before each of its renames (as a SIGKILL there would): the newest valid is old or new."""
    real = os.replace
    for stop_at in range(keep + 3):
        path = tmp_path / f"s{stop_at}" / "auto.gemocc"
        for k in range(keep):
            snapshots.write_snapshot(path, keep=keep, save=_save(k))
        calls = [0]

        def replace(src, dst, *, _stop=stop_at, calls=calls):
            if calls[0] == _stop:
                raise KeyboardInterrupt  # stands for the kill: nothing after this point runs
            calls[0] += 1
            real(src, dst)

        monkeypatch.setattr(snapshots.os, "replace", replace)
        with contextlib.suppress(KeyboardInterrupt):
            snapshots.write_snapshot(path, keep=keep, save=_save(99))
        monkeypatch.setattr(snapshots.os, "replace", real)
        found = snapshots.newest_valid(path, _k)
        assert found.value in (keep - 1, 99), (stop_at, found)
        assert not found.skipped
        # Starting again: partial files go, the next write rotates as usual.
        snapshots.remove_partial(path)
        assert not [p for p in path.parent.iterdir() if p.name.startswith(".")]
        snapshots.write_snapshot(path, keep=keep, save=_save(100))
        assert snapshots.newest_valid(path, _k).value == 100


def test_newest_valid_skips_a_truncated_or_corrupt_newest(tmp_path):
    path = tmp_path / "auto.gemocc"
    for k in range(3):
        snapshots.write_snapshot(path, keep=3, save=_save(k))
    _truncate(path)
    found = snapshots.newest_valid(path, _k)
    assert (found.value, found.path) == (1, tmp_path / "auto.gemocc.1")
    assert [p for p, _ in found.skipped] == [path] and "truncated or corrupt" in found.skipped[0][1]
    _corrupt(tmp_path / "auto.gemocc.1")
    found = snapshots.newest_valid(path, _k)
    assert (found.value, found.path) == (0, tmp_path / "auto.gemocc.2")
    assert [p.name for p, _ in found.skipped] == ["auto.gemocc", "auto.gemocc.1"]
    with pytest.raises(MapFormatError):
        read_map_file(tmp_path / "auto.gemocc.1")


def test_newest_valid_with_all_corrupt_or_none(tmp_path):
    path = tmp_path / "auto.gemocc"
    none = snapshots.newest_valid(path, _k)
    assert none.path is None and none.value is None and none.skipped == []
    for k in range(2):
        snapshots.write_snapshot(path, keep=2, save=_save(k))
    _truncate(path)
    _corrupt(tmp_path / "auto.gemocc.1")
    bad = snapshots.newest_valid(path, _k)
    assert bad.path is None and len(bad.skipped) == 2
    # A gap (a kill between the rotation and the last rename) is skipped over.
    path.unlink()
    snapshots.write_snapshot(tmp_path / "other.gemocc", keep=3, save=_save(5))
    os.replace(tmp_path / "other.gemocc", tmp_path / "auto.gemocc.2")
    assert snapshots.newest_valid(path, _k).path == tmp_path / "auto.gemocc.2"


def test_remove_partial_deletes_only_unfinished_writes(tmp_path):
    path = tmp_path / "auto.gemocc"
    snapshots.write_snapshot(path, keep=2, save=_save(0))
    leftovers = [
        snapshots.staging_path(path),
        tmp_path / ".auto.gemocc.abc123.tmp",
        tmp_path / ".auto.gemocc.incoming.xyz.tmp",
    ]
    for p in leftovers:
        p.write_bytes(b"partial")
    (tmp_path / "keep.tmp").write_bytes(b"someone else's")
    assert sorted(snapshots.remove_partial(path)) == sorted(leftovers)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["auto.gemocc", "keep.tmp"]


# ------------------------------------------------------------------------------------------------ node tests

ROOM = BoxRoom(width=160, height=120)
N = 8
SNAP = "autosave.gemocc"


def _probes(i: int) -> np.ndarray:
    """Surface points seen by frame i and points half-way along the same rays."""
    surface, _, midway = ROOM.seen_surface(i, N)
    return np.concatenate([surface, midway])


PROBES = np.concatenate([_probes(1), _probes(6)])


def _params(write_params, tmp_path: Path, **overrides: object) -> Path:
    values: dict[str, object] = {
        "publish_rate": 0.0,
        "node__queue_size": 50,
        "node__input_reliability": "reliable",
        "node__resume": True,
        "node__autosave_keep": 3,
        **overrides,
    }
    return write_params(tmp_path / "p.yaml", MapperConfig(), **values)


def _wait_log(node, pattern: str, timeout: float, *, after: int = 0) -> re.Match[str]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = re.compile(pattern).search(node.output(), after)
        if m:
            return m
        assert node.proc.poll() is None, f"the node exited ({node.proc.returncode}):\n{node.output()[-3000:]}"
        time.sleep(0.05)
    raise AssertionError(f"no log line {pattern!r} within {timeout} s:\n{node.output()[-3000:]}")


def _start(start_node, client, params: Path, name: str):
    """Start a node and wait until it maps and answers.

    Waits for its ``ready`` line and its own first /diagnostics: after a SIGKILL the client still sees the
    dead node's endpoints until their lease ends, so the client's own wait would return at once.
    """
    node = start_node(params, name=name)
    _wait_log(node, r"ready: ", 180)
    with client._lock:
        client.diagnostics = {}
    client.wait_for(lambda: "integrated" in client.diagnostics, 30, what="the new node's /diagnostics")
    client.wait_for_node()
    return node


_KILLER = """
import os, signal, sys, time
folder, prefix, pid = sys.argv[1], sys.argv[2], int(sys.argv[3])
deadline = time.monotonic() + 30
while time.monotonic() < deadline:
    if any(name.startswith(".") and name.lstrip(".").startswith(prefix) for name in os.listdir(folder)):
        os.kill(pid, signal.SIGKILL)
        sys.exit(0)
sys.exit(1)
"""
"""SIGKILL the node (argv[3]) the moment a hidden file named .argv[2]... appears in argv[1] (the first is the
temporary file of the staging write: its bytes are being written); exit 1 after 30 s."""


def _kill(node) -> None:
    node.proc.send_signal(signal.SIGKILL)
    node.proc.wait(timeout=10)


def _feed(client, frames: range, *, room: BoxRoom = ROOM, n: int = N, stamp0: float = 0.0) -> None:
    for i in frames:
        client.publish_frame(room.observation(i % n, n, stamp=stamp0 + i * 0.1))
        time.sleep(0.05)


def _node_answers(client) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    for _ in range(20):  # retried: the first call can race the service's discovery
        try:
            r = client.query_points(PROBES)
        except AssertionError:
            continue
        assert r.success, r.message
        return np.asarray(r.state), np.asarray(r.label), np.asarray(r.p_occ)
    raise AssertionError("query_occupancy never answered")


def _file_answers(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    r = load_map(path).query(PROBES)
    return np.asarray(r.state), np.asarray(r.label), np.asarray(r.p_occ)


def _frames_in(path: Path) -> int:
    """Frames integrated into the snapshot at ``path`` (0 while it is absent or being renamed)."""
    try:
        return load_map(path).memory.frames
    except MapFormatError:
        return 0


def _assert_same(a, b) -> None:
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_allclose(a[2], b[2], rtol=1e-6, atol=1e-7)


@pytest.mark.ros
@pytest.mark.slow
def test_sigkill_then_resume_continues_from_the_snapshot(start_node, client, write_params, tmp_path):
    params = _params(write_params, tmp_path, node__autosave_period=0.5)
    maps = tmp_path / "maps"
    node = _start(start_node, client, params, "first")
    assert "resume: no valid snapshot" in node.output() and "starting with an empty map" in node.output()
    _feed(client, range(4))
    client.wait_for(lambda: _frames_in(maps / SNAP) == 4, 60, what="a snapshot of the 4 frames")
    _kill(node)

    found = snapshots.newest_valid(maps / SNAP, load_map)
    assert found.path == maps / SNAP and not found.skipped
    expected = _file_answers(found.path)
    assert (expected[0][: len(PROBES) // 4] == STATE_OCCUPIED).mean() > 0.8  # frame 1's surface is in it

    node = _start(start_node, client, params, "second")
    assert f"resume: loaded the snapshot {maps / SNAP}" in node.output()
    _assert_same(_node_answers(client), expected)

    # load_map of a truncated or corrupt file answers success=false with the reason; the map stays.
    bad = maps / "bad.gemocc"
    bad.write_bytes((maps / SNAP).read_bytes()[:5000])
    r = client.load("bad.gemocc")
    assert not r.success and "kept" in r.message and "truncated or corrupt" in r.message, r.message
    data = bytearray((maps / SNAP).read_bytes())
    data[len(data) // 2] ^= 0xFF
    bad.write_bytes(bytes(data))
    r = client.load("bad.gemocc")
    assert not r.success and "kept" in r.message, r.message
    _assert_same(_node_answers(client), expected)

    # It keeps integrating: frame 6's surface, unseen before the kill, becomes occupied.
    seen = expected[0][len(PROBES) // 2 : len(PROBES) * 3 // 4]
    assert (seen == STATE_OCCUPIED).mean() < 0.5
    _feed(client, range(4, N), stamp0=10.0)
    client.wait_for(lambda: client.diag("integrated") >= N - 4, 60, what="the new frames integrated")
    now = _node_answers(client)[0][len(PROBES) // 2 : len(PROBES) * 3 // 4]
    assert (now == STATE_OCCUPIED).mean() > 0.8
    assert node.stop() == 0, node.output()[-3000:]


@pytest.mark.ros
@pytest.mark.slow
def test_sigkill_while_snapshots_are_written_always_resumes(start_node, client, write_params, tmp_path):
    period = 0.2
    params = _params(write_params, tmp_path, node__autosave_period=period)
    maps = tmp_path / "maps"
    room, n = BoxRoom(), 12  # 320x240: a larger map, longer writes
    rng = random.Random(15)
    ages = []
    frames: list[int] = []
    kill_time = 0.0
    for round_ in range(3):
        node = _start(start_node, client, params, f"round{round_}")
        if round_:
            m = _wait_log(node, r"resume: loaded the snapshot (\S+): (\d+) Gaussians", 5)
            assert int(m.group(2)) > 0
            assert "Traceback" not in node.output() and "skipped the snapshot" not in node.output(), node.output()
            ages.append(kill_time - Path(m.group(1)).stat().st_mtime)
        mark = len(node.output())
        sent = [0]

        def pump(*, _round=round_, _sent=sent) -> None:  # a frame every 0.1 s: the map changes every period
            if time.monotonic() * 10 > _sent[0]:
                _sent[0] = int(time.monotonic() * 10) + 1
                frames.append(len(frames))
                client.publish_frame(room.observation(len(frames) % n, n, stamp=100.0 * _round + 0.01 * len(frames)))

        deadline = time.monotonic() + 60
        while not re.search("autosaved the map", node.output()[mark:]) or client.diag("integrated") < 2:
            assert time.monotonic() < deadline, f"no autosave after frames:\n{node.output()[-3000:]}"
            pump()
            time.sleep(0.01)
        if round_ % 2:  # the moment a snapshot is being written: its staging or temporary file exists
            # Watched by a process of its own: a write lasts milliseconds, shorter than a frame's publish here.
            killer = subprocess.Popen([sys.executable, "-c", _KILLER, str(maps), SNAP, str(node.proc.pid)])
            while killer.poll() is None:
                pump()
                time.sleep(0.01)
            assert killer.returncode == 0, "never saw a snapshot being written"
        else:
            until = time.monotonic() + rng.uniform(0.0, 3 * period)
            while time.monotonic() < until:
                pump()
                time.sleep(0.01)
        kill_time = time.time()
        _kill(node)  # already dead after the killer: waits for it
    node = _start(start_node, client, params, "last")
    m = _wait_log(node, r"resume: loaded the snapshot (\S+): ", 5)
    ages.append(kill_time - Path(m.group(1)).stat().st_mtime)
    assert node.stop() == 0
    # Lost at most the period plus the write in flight (a loaded 2-core machine: a generous bound).
    assert max(ages) < period + 2.0, ages
    print(f"snapshot age at SIGKILL (s): {[round(a, 3) for a in ages]}")


@pytest.mark.ros
@pytest.mark.slow
def test_a_truncated_newest_snapshot_resumes_from_the_previous(start_node, client, write_params, tmp_path):
    maps = tmp_path / "maps"
    params = _params(write_params, tmp_path, node__autosave_period=0.3)
    node = _start(start_node, client, params, "make")
    for k in range(2):  # the newest snapshot holds all 6 frames, the one before it 3 to 5
        _feed(client, range(3 * k, 3 * k + 3))
        client.wait_for(lambda k=k: _frames_in(maps / SNAP) == 3 * k + 3, 60, what="a snapshot of the frames")
    assert node.stop() == 0
    assert (maps / f"{SNAP}.1").is_file()
    expected = _file_answers(maps / f"{SNAP}.1")
    _truncate(maps / SNAP)

    node = _start(start_node, client, params, "resume")
    out = node.output()
    assert f"resume: skipped the snapshot {maps / SNAP}: " in out and "truncated or corrupt" in out, out[-3000:]
    assert f"resume: loaded the snapshot {maps / SNAP}.1" in out, out[-3000:]
    _assert_same(_node_answers(client), expected)
    assert node.stop() == 0
