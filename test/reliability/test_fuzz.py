"""Fuzzing the map loader and the bag reader: mutated, truncated and re-headed files give only the documented errors.

``load_map`` / ``read_map_file`` may raise MapFormatError and nothing else; ``BagReader`` may raise DataError and
nothing else (a message it cannot deserialize is skipped: ``messages`` yields None for it). Examples are
derandomized (the same in every run), each has a deadline, and each test stays well under its time limit.
"""

from __future__ import annotations

import contextlib
import hashlib
import io
import json
import shutil
import struct
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from gem_occ_ros import MapperConfig, load_map
from gem_occ_ros.bag.reader import BagReader
from gem_occ_ros.bag.writer import BagWriter
from gem_occ_ros.core.persistence import read_map_file
from gem_occ_ros.errors import DataError, MapFormatError
from gem_occ_ros.mapper import Mapper
from gem_occ_ros.predictor.oracle import OraclePredictor

FUZZ = settings(
    max_examples=120,
    deadline=10_000,  # ms: one example on a loaded 2-core machine takes up to ~2 s
    derandomize=True,
    database=None,
    suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large],
)

mutations = st.lists(st.tuples(st.integers(min_value=0), st.integers(0, 255)), min_size=1, max_size=8)


def _mutate(data: bytes, edits: list[tuple[int, int]], cut: int | None) -> bytes:
    b = bytearray(data)
    for pos, value in edits:
        b[pos % len(b)] = value
    return bytes(b[: cut % len(b)] if cut is not None else b)


# ------------------------------------------------------------------------------------------------- maps
@pytest.fixture(scope="module")
def work(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return tmp_path_factory.mktemp("fuzz")


@pytest.fixture(scope="module")
def map_file(work: Path) -> Path:
    cfg = MapperConfig()
    cfg.hierarchy.enabled = False
    path = work / "valid.gemocc"
    Mapper(cfg, predictor=OraclePredictor()).save(path)
    assert load_map(path).memory.kind == "flat"
    return path


def _load(path: Path) -> None:
    with contextlib.suppress(MapFormatError):
        load_map(path)
    with contextlib.suppress(MapFormatError):
        read_map_file(path)


@pytest.mark.timeout(60)
@FUZZ
@given(edits=mutations, cut=st.none() | st.integers(min_value=0))
def test_mutated_or_truncated_map_files_give_only_map_format_errors(work, map_file, edits, cut):
    path = work / "mutated.gemocc"
    path.write_bytes(_mutate(map_file.read_bytes(), edits, cut))
    _load(path)


json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-(2**70), 2**70) | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=8,
)


def _set_path(obj: object, keys: list[int], value: object) -> object:
    """``obj`` with the value reached by following ``keys`` (indices into each level's keys) replaced."""
    if not keys or not isinstance(obj, (dict, list)) or not obj:
        return value
    if isinstance(obj, dict):
        k = sorted(obj)[keys[0] % len(obj)]
        return {**obj, k: _set_path(obj[k], keys[1:], value)}
    i = keys[0] % len(obj)
    return [*obj[:i], _set_path(obj[i], keys[1:], value), *obj[i + 1 :]]


def _reheaded(valid: bytes, head: object) -> bytes:
    """The map file with its header replaced by ``head`` and a matching header checksum."""
    blob = np.frombuffer(json.dumps(head).encode("utf-8"), dtype=np.uint8)
    digest = np.frombuffer(hashlib.sha256(blob.tobytes()).hexdigest().encode("ascii"), dtype=np.uint8)
    members = {}
    for name, arr in (("header.npy", blob), ("header_sha256.npy", digest)):
        buf = io.BytesIO()
        np.save(buf, arr)
        members[name] = buf.getvalue()
    out = io.BytesIO()
    with zipfile.ZipFile(io.BytesIO(valid)) as src, zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            dst.writestr(info.filename, members.get(info.filename) or src.read(info))
    return out.getvalue()


@pytest.mark.timeout(60)
@FUZZ
@given(keys=st.lists(st.integers(0, 50), min_size=1, max_size=4), value=json_values)
def test_edited_headers_with_valid_checksums_give_only_map_format_errors(work, map_file, keys, value):
    valid = map_file.read_bytes()
    with zipfile.ZipFile(io.BytesIO(valid)) as z:
        head = json.loads(np.load(io.BytesIO(z.read("header.npy"))).tobytes())
    path = work / "reheaded.gemocc"
    path.write_bytes(_reheaded(valid, _set_path(head, keys, value)))
    _load(path)


V1_FIXTURES = Path(__file__).resolve().parents[1] / "fixtures" / "maps_v1"


@pytest.mark.parametrize(
    ("fixture", "key", "value"), [("flat_v1", "config", "YF"), ("flat_v1", "state", 5.0), ("flat_v2", "config", "YF")]
)
def test_headers_of_the_wrong_type_give_map_format_errors(work, map_file, fixture, key, value):
    valid = (map_file if fixture == "flat_v2" else V1_FIXTURES / f"{fixture}.gemocc").read_bytes()
    with zipfile.ZipFile(io.BytesIO(valid)) as z:
        head = json.loads(np.load(io.BytesIO(z.read("header.npy"))).tobytes())
    path = work / f"{fixture}_{key}.gemocc"
    path.write_bytes(_reheaded(valid, {**head, key: value}))
    with pytest.raises(MapFormatError):
        load_map(path)


# ------------------------------------------------------------------------------------------------- bags
def _cdr_string(text: str) -> bytes:
    raw = text.encode() + b"\x00"
    return b"\x00\x01\x00\x00" + struct.pack("<I", len(raw)) + raw


@pytest.fixture(scope="module")
def bags(work: Path) -> dict[str, Path]:
    out = {}
    for storage, suffix in (("mcap", ".mcap"), ("sqlite3", ".db3")):
        folder = work / f"bag_{storage}"
        with BagWriter(folder, storage=storage) as w:
            w.add_topic("/chatter", "std_msgs/msg/String")
            w.add_topic("/count", "std_msgs/msg/UInt32")
            for i in range(6):
                w.write_raw("/chatter", 1000 + i, _cdr_string(f"hello {i}"))
                w.write_raw("/count", 1000 + i, b"\x00\x01\x00\x00" + struct.pack("<I", i))
        (f,) = folder.glob(f"*{suffix}")
        out[storage] = f.rename(work / f"valid{suffix}")
        shutil.rmtree(folder)
    return out


def _read(path: Path) -> None:
    with contextlib.suppress(DataError), BagReader(path, warn=lambda m: None) as r:
        for _msg, _decoded in r.messages():
            pass


@pytest.mark.timeout(60)
@FUZZ
@given(edits=mutations, cut=st.none() | st.integers(min_value=0))
def test_mutated_or_truncated_mcap_files_give_only_data_errors(work, bags, edits, cut):
    path = work / "mutated.mcap"
    path.write_bytes(_mutate(bags["mcap"].read_bytes(), edits, cut))
    _read(path)


@pytest.mark.timeout(60)
@FUZZ
@given(edits=mutations, cut=st.none() | st.integers(min_value=0))
def test_mutated_or_truncated_sqlite_bags_give_only_data_errors(work, bags, edits, cut):
    path = work / "mutated.db3"
    path.write_bytes(_mutate(bags["sqlite3"].read_bytes(), edits, cut))
    _read(path)


@pytest.mark.timeout(60)
@FUZZ
@given(edits=mutations)
def test_mutated_message_payloads_are_skipped_or_refused(work, bags, edits):
    """Bytes changed only inside the MCAP data section (messages, not the index) hit the deserializer."""
    data = bags["mcap"].read_bytes()
    path = work / "payload.mcap"
    lo, hi = 8, len(data) // 2
    b = bytearray(data)
    for pos, value in edits:
        b[lo + pos % (hi - lo)] = value
    path.write_bytes(bytes(b))
    _read(path)
