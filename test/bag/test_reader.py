"""BagReader on our own bags (split, no metadata.yaml, damaged) and on every real bag of the ``realdata`` fixture."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from bag_synth import make_frames

from gem_occ_ros.bag.convert import write_observations
from gem_occ_ros.bag.reader import BagReader
from gem_occ_ros.errors import DataError

REAL_ROOTS = ("rosbag2_test_bags", "rerun_rosbag2_humble_mcap", "evo_testdata")
_RESOURCES = "rosbag2_test_bags/rosbag2_py/test/resources"
# The real-data files the spot checks below count on: with any of them absent the data set is incomplete.
REAL_FILES = (
    "rerun_rosbag2_humble_mcap/crates/store/re_data_loader/tests/assets/rosbag2_2025_09_10-13_03_56_0.mcap",
    "evo_testdata/test/data/nav2_turtlebot.mcap",
    "evo_testdata/test/data/tf_example/metadata.yaml",
    "evo_testdata/test/data/tf_example/tf_example.db3",
    f"{_RESOURCES}/sqlite3/wbag/metadata.yaml",
    *(f"{_RESOURCES}/sqlite3/wbag/wbag_{i}.db3" for i in range(5)),
    *(f"{_RESOURCES}/mcap/reindex_test_bags/multiple_files/multiple_files_{i}.mcap" for i in range(3)),
    "rosbag2_test_bags/rosbag2_tests/resources/mcap/wrong_rmw_test/metadata.yaml",
    "rosbag2_test_bags/rosbag2_tests/resources/mcap/wrong_rmw_test/wrong_rmw_test_0.mcap",
    "rosbag2_test_bags/rosbag2_transport/test/resources/sqlite3/test_bag_for_seek/metadata.yaml",
    "rosbag2_test_bags/rosbag2_transport/test/resources/sqlite3/test_bag_for_seek/test_bag_for_seek_0.db3",
    "rosbag2_test_bags/ros2bag/test/resources/empty_bag/metadata.yaml",
    "rosbag2_test_bags/ros2bag/test/resources/empty_bag/empty_bag_0.db3",
)
SUFFIX = {"mcap": ".mcap", "sqlite3": ".db3"}


def _bag(tmp_path: Path, storage: str, n: int = 8, name: str = "bag", seed: int = 0, size: int = 1) -> Path:
    out = tmp_path / name
    write_observations(make_frames(n, seed=seed, h=24 * size, w=32 * size), out, storage=storage)
    return out


def _stamps(path: Path, **kw) -> list[tuple[str, int]]:
    with BagReader(path, **kw) as r:
        return [(m.topic, m.timestamp) for m, _ in r.messages()]


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_folder_file_and_no_metadata_read_the_same(tmp_path, storage):
    bag = _bag(tmp_path, storage)
    full = _stamps(bag)
    assert len(full) == 1 + 8 * 6
    (storage_file,) = bag.glob(f"*{SUFFIX[storage]}")
    assert _stamps(storage_file) == full
    (bag / "metadata.yaml").unlink()
    warnings: list[str] = []
    assert _stamps(bag, warn=warnings.append) == full
    assert any("no metadata.yaml" in w for w in warnings)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_split_bag_without_metadata_is_merged_in_time_order(tmp_path, storage):
    a, b = _bag(tmp_path, storage, 4, "a"), _bag(tmp_path, storage, 4, "b", seed=1)
    split = tmp_path / "split"
    split.mkdir()
    # b's frames come later in time once its stamps are shifted: write them again with an offset
    shutil.rmtree(b)
    later = list(make_frames(4, seed=1))
    for o in later:
        o.stamp += 10.0
    write_observations(later, b, storage=storage, tf=False)
    for i, src in enumerate((b, a)):  # file order is not time order; names give the split order
        (f,) = src.glob(f"*{SUFFIX[storage]}")
        shutil.copy(f, split / f"split_{1 - i}{SUFFIX[storage]}")
    got = _stamps(split, warn=lambda _m: None)
    assert len(got) == (1 + 4 * 6) + 4 * 5
    assert [t for _, t in got] == sorted(t for _, t in got)


def test_truncated_mcap_keeps_what_was_read_then_raises(tmp_path):
    bag = _bag(tmp_path, "mcap", 30, size=5)  # 4.6 MB: several 1 MB chunks
    (f,) = bag.glob("*.mcap")
    data = f.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.9)])
    seen: list[str] = []
    warnings: list[str] = []
    with BagReader(cut, warn=warnings.append) as r, pytest.raises(DataError, match="truncated") as err:
        for m, _ in r.messages():
            seen.append(m.topic)
    assert "cut.mcap" in str(err.value)
    assert 0 < len(seen) < 1 + 30 * 6
    assert any("record by record" in w for w in warnings)


def test_truncated_sqlite_is_a_data_error(tmp_path):
    bag = _bag(tmp_path, "sqlite3", 10)
    (f,) = bag.glob("*.db3")
    data = f.read_bytes()
    cut = tmp_path / "cut.db3"
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(DataError, match=r"cut\.db3"), BagReader(cut) as r:
        list(r.messages())


def test_corrupt_sqlite_page_yields_the_rows_before(tmp_path):
    bag = _bag(tmp_path, "sqlite3", 20)
    (f,) = bag.glob("*.db3")
    data = bytearray(f.read_bytes())
    mid = len(data) // 2
    data[mid : mid + 8192] = b"\xab" * 8192
    bad = tmp_path / "bad.db3"
    bad.write_bytes(bytes(data))
    seen = 0
    with pytest.raises(DataError, match="damaged"), BagReader(bad, warn=lambda _m: None) as r:
        for _ in r.messages():
            seen += 1
    assert 0 < seen < 1 + 20 * 6


def test_not_a_bag(tmp_path):
    with pytest.raises(DataError, match="no such bag"):
        BagReader(tmp_path / "missing").open()
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match=r"no metadata\.yaml"):
        BagReader(tmp_path / "empty").open()
    (tmp_path / "x.bag").write_bytes(b"#ROSBAG V2.0\n")
    with pytest.raises(DataError, match="ROS 1"):
        BagReader(tmp_path / "x.bag").open()
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap at all")
    with pytest.raises(DataError, match=r"junk\.mcap"), BagReader(tmp_path / "junk.mcap", warn=lambda _m: None) as r:
        list(r.messages())


def _real_bags(realdata: Path) -> list[Path]:
    found: set[Path] = set()
    for root in REAL_ROOTS:
        for p in (realdata / root).rglob("*"):
            if p.name == "metadata.yaml":
                found.add(p.parent)
            elif p.suffix in (".mcap", ".db3"):
                found.add(p)
                if not (p.parent / "metadata.yaml").exists():
                    found.add(p.parent)
    return sorted(found)


def test_every_real_bag_opens(realdata):
    missing = [name for name in REAL_FILES if not (realdata / name).is_file()]
    if missing:
        pytest.skip(f"real data incomplete: {len(missing)} file(s) absent under {realdata}, first {missing[0]}")
    bags = _real_bags(realdata)
    assert len(bags) >= 60
    results = {}
    for path in bags:
        warnings: list[str] = []
        with BagReader(path, warn=warnings.append) as r:
            decoded = sum(1 for _ in r.messages())
            results[path.relative_to(realdata).as_posix()] = (decoded, r.read_count, dict(r.skipped), warnings)
    # spot checks of what each kind of bag must give
    rerun = next(v for k, v in results.items() if k.endswith("rosbag2_2025_09_10-13_03_56_0.mcap"))
    assert rerun[0] == rerun[1] == 194  # Humble definitions from the bag itself (Range differs from Jazzy)
    nav2 = next(v for k, v in results.items() if k.endswith("nav2_turtlebot.mcap"))
    assert nav2[0] == 2639 + 5422 + 1 + 135
    tf_example = results["evo_testdata/test/data/tf_example"]
    assert tf_example[0] == 518
    wbag = results["rosbag2_test_bags/rosbag2_py/test/resources/sqlite3/wbag"]
    assert wbag[0] == wbag[1] > 0  # split in 5 files
    reindex = results["rosbag2_test_bags/rosbag2_py/test/resources/mcap/reindex_test_bags/multiple_files"]
    assert reindex[0] == 1324 + 1324 + 529  # three files, no metadata.yaml
    wrong = results["rosbag2_test_bags/rosbag2_tests/resources/mcap/wrong_rmw_test"]
    assert wrong[0] == 0 and sum(wrong[2].values()) == 7 and any("not CDR" in w for w in wrong[3])
    no_types = results["rosbag2_test_bags/rosbag2_transport/test/resources/sqlite3/test_bag_for_seek"]
    assert no_types[0] == 0 and any("unknown message type test_msgs/msg/BasicTypes" in w for w in no_types[3])
    empty = results["rosbag2_test_bags/ros2bag/test/resources/empty_bag"]
    assert empty[:2] == (0, 0)
