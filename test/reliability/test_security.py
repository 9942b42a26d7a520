"""Security: map paths confined to map_dir, no unpickling of untrusted data, sizes bounded before allocating.

The crafted files (a zip member declaring 100 GiB, an ``.npy`` header declaring 10**12 elements, MCAP records
declaring gigabytes) are read in a subprocess under a 2 GiB address-space limit: a reader that believed the
declared size would fail there with MemoryError instead of the refusal asserted.
"""

from __future__ import annotations

import ast
import hashlib
import io
import os
import pickle
import struct
import subprocess
import sys
import textwrap
import zipfile
from pathlib import Path
from types import SimpleNamespace
from typing import TYPE_CHECKING, cast

import numpy as np
import pytest

from gem_occ_interfaces.srv import LoadMap, QueryOccupancy, SaveMap
from gem_occ_ros.config import MapperConfig
from gem_occ_ros.core.persistence import read_map_file, write_map_file
from gem_occ_ros.data.safe_pickle import load_pickle
from gem_occ_ros.errors import DataError, InputError, MapFormatError
from gem_occ_ros.map_paths import resolve_map_path
from gem_occ_ros.mapper import Mapper
from gem_occ_ros.pipeline import MappingPipeline
from gem_occ_ros.pipeline.query_gate import QueryGate
from gem_occ_ros.predictor.oracle import OraclePredictor
from gem_occ_ros.ros.services import MapServices

if TYPE_CHECKING:
    from rclpy.impl.rcutils_logger import RcutilsLogger

ROOT = Path(__file__).resolve().parents[2]
SCANNED = ("gem_occ_ros", "msg_adapters", "scripts", "tools", "launch")


# ------------------------------------------------------------------------------------------------ paths
class _Log:
    def __init__(self) -> None:
        self.lines: list[str] = []

    def info(self, m: str) -> None:
        self.lines.append(m)

    warning = error = info


def _services(map_dir: Path, *, max_query_cells: int = 1000) -> MapServices:
    cfg = MapperConfig()
    cfg.hierarchy.enabled = False
    pipeline = MappingPipeline(cfg, mapper=Mapper(cfg, predictor=OraclePredictor()), realtime=False)
    return MapServices(
        pipeline,
        map_dir=map_dir,
        max_query_cells=max_query_cells,
        gate=QueryGate(max_waiting=4, max_wait=10.0),
        logger=cast("RcutilsLogger", _Log()),
    )


@pytest.fixture
def dirs(tmp_path: Path) -> SimpleNamespace:
    root, outside = tmp_path / "maps", tmp_path / "outside"
    root.mkdir()
    outside.mkdir()
    (root / "out").symlink_to(outside)  # a folder inside map_dir leading out of it
    (root / "inner").mkdir()
    (root / "in").symlink_to(root / "inner")  # a folder link that stays inside
    (outside / "victim.gemocc").write_bytes(b"not yours")
    (root / "planted.gemocc").symlink_to(outside / "victim.gemocc")  # a file link leading out
    return SimpleNamespace(root=root, outside=outside)


def test_paths_outside_map_dir_are_refused(dirs):
    root, outside = dirs.root, dirs.outside
    assert resolve_map_path(root, "in/a.gemocc") == root / "inner" / "a.gemocc"
    assert resolve_map_path(root, str(root / "b.gemocc")) == root / "b.gemocc"
    for bad in ("../outside/x", "a/../../x", str(outside / "x"), "/etc/passwd", "out/x.gemocc", "planted.gemocc"):
        with pytest.raises(InputError, match="outside map_dir"):
            resolve_map_path(root, bad)
    for bad in ("", "  ", ".", str(root)):
        with pytest.raises(InputError):
            resolve_map_path(root, bad)


def test_save_and_load_through_a_symlink_out_of_map_dir_are_refused(dirs):
    services = _services(dirs.root)
    for path in ("out/x.gemocc", "planted.gemocc", "../outside/x.gemocc"):
        res = services.save(SaveMap.Request(path=path), SaveMap.Response())
        assert not res.success and "outside map_dir" in res.message
    assert sorted(p.name for p in dirs.outside.iterdir()) == ["victim.gemocc"]
    assert (dirs.outside / "victim.gemocc").read_bytes() == b"not yours"
    write_map_file(dirs.outside / "real.gemocc", {}, {"a": np.zeros(2)})
    for path in ("out/real.gemocc", "../outside/real.gemocc", str(dirs.outside / "real.gemocc")):
        res = services.load(LoadMap.Request(path=path), LoadMap.Response())
        assert not res.success and "outside map_dir" in res.message
    ok = services.save(SaveMap.Request(path="in/ok.gemocc"), SaveMap.Response())
    assert ok.success and (dirs.root / "inner" / "ok.gemocc").is_file()


def test_a_symlink_planted_at_the_target_after_the_check_is_replaced_not_followed(dirs):
    target = dirs.root / "late.gemocc"
    full = resolve_map_path(dirs.root, "late.gemocc")
    target.symlink_to(dirs.outside / "victim.gemocc")  # planted between the check and the write
    write_map_file(full, {}, {"a": np.arange(3.0)})
    assert not target.is_symlink() and target.is_file()
    assert (dirs.outside / "victim.gemocc").read_bytes() == b"not yours"
    assert read_map_file(target)[1]["a"].tolist() == [0.0, 1.0, 2.0]


# ----------------------------------------------------------------------------------------- query sizes
def test_query_sizes_are_bounded_by_max_query_cells(tmp_path):
    from geometry_msgs.msg import Point

    services = _services(tmp_path, max_query_cells=10)
    req = QueryOccupancy.Request(points=[Point(x=0.0, y=0.0, z=float(i)) for i in range(11)])
    res = services.query(req, QueryOccupancy.Response())
    assert not res.success and "node.max_query_cells" in res.message and len(res.state) == 0
    huge = QueryOccupancy.Request(resolution=1e-6)
    huge.bbox_min.x, huge.bbox_max.x, huge.bbox_max.y, huge.bbox_max.z = -1e6, 1e6, 1e6, 1e6
    res = services.query(huge, QueryOccupancy.Response())  # 10**36 cells: refused before allocating
    assert not res.success and "node.max_query_cells" in res.message and len(res.state) == 0


def test_published_cloud_and_grid_boxes_are_cropped_to_max_publish_cells():
    import threading

    from gem_occ_ros.pipeline.map_access import MapAccess
    from gem_occ_ros.tf_buffer import TransformBuffer

    cfg = MapperConfig()
    cfg.hierarchy.enabled = False
    cfg.node.publish_scope, cfg.node.grid_scope = "local", "local"
    cfg.node.local_radius, cfg.node.publish_resolution = 100.0, 0.005  # 4e13 cells uncropped
    cfg.node.max_publish_cells = 50_000
    access = MapAccess(
        cfg, mapper=Mapper(cfg, predictor=OraclePredictor()), tf=TransformBuffer(), tf_lock=threading.RLock()
    )
    box = access.publish_box(np.eye(4))
    assert box is not None
    # The crop scales the box to the budget; rounding each axis up to whole cells can add one cell per axis.
    budget = (round(cfg.node.max_publish_cells ** (1 / 3)) + 1) ** 3
    assert 0 < access.box_cells(box[0], box[1], cfg.node.publish_resolution) <= budget
    grid = access.grid_box(np.eye(4))
    assert grid is not None
    cells = access.box_cells(grid[0], grid[1], cfg.node.grid_resolution)  # the band's cells, as budgeted
    assert 0 < cells <= 1.1 * cfg.node.max_publish_cells  # snapping x, y outwards to the lattice adds a few


# ------------------------------------------------------------------------------------------- unpickling
# Calls that may run code from a file, and the few places allowed to make them (with why).
ALLOWED_UNSAFE_LOADS: dict[tuple[str, str], str] = {
    ("gem_occ_ros/data/safe_pickle.py", "subclass of Unpickler RestrictedUnpickler"): (
        "find_class admits only numpy arrays and plain containers (tested below)"
    ),
}


def _is_const(kw: dict[str | None, ast.expr], key: str, value: object) -> bool:
    v = kw.get(key)
    return isinstance(v, ast.Constant) and v.value == value


def _unsafe_loads(tree: ast.AST) -> list[tuple[int, str]]:
    found = []
    for node in ast.walk(tree):
        if isinstance(node, ast.ClassDef) and any(
            isinstance(b, ast.Attribute) and b.attr == "Unpickler" for b in node.bases
        ):
            found.append((node.lineno, f"subclass of Unpickler {node.name}"))
        if not isinstance(node, ast.Call):
            continue
        fn = node.func
        name = fn.attr if isinstance(fn, ast.Attribute) else fn.id if isinstance(fn, ast.Name) else ""
        owner = fn.value.id if isinstance(fn, ast.Attribute) and isinstance(fn.value, ast.Name) else ""
        kw = {k.arg: k.value for k in node.keywords}
        if owner in ("pickle", "cPickle", "dill", "joblib", "marshal", "shelve") and name in ("load", "loads", "open"):
            found.append((node.lineno, f"{owner}.{name}"))
        elif owner in ("np", "numpy") and name == "load" and not _is_const(kw, "allow_pickle", False):
            found.append((node.lineno, "np.load without allow_pickle=False"))
        elif owner == "torch" and name == "load" and not _is_const(kw, "weights_only", True):
            found.append((node.lineno, "torch.load without weights_only=True"))
        elif owner == "yaml" and name in ("load", "load_all", "unsafe_load", "full_load"):
            loader = kw.get("Loader") or (node.args[1] if len(node.args) > 1 else None)
            safe = isinstance(loader, ast.Attribute) and loader.attr in ("SafeLoader", "CSafeLoader")
            if name in ("unsafe_load", "full_load") or not safe:
                found.append((node.lineno, f"yaml.{name} without SafeLoader"))
        elif name == "Unpickler":
            found.append((node.lineno, "pickle.Unpickler"))
    return found


def test_no_unpickling_of_untrusted_data_anywhere():
    offenders = []
    files = [p for d in SCANNED if (ROOT / d).is_dir() for p in sorted((ROOT / d).rglob("*.py"))]
    assert len(files) > 50
    for path in files:
        rel = path.relative_to(ROOT).as_posix()
        for line, what in _unsafe_loads(ast.parse(path.read_text(encoding="utf-8"), filename=rel)):
            if (rel, what) not in ALLOWED_UNSAFE_LOADS:
                offenders.append(f"{rel}:{line}: {what}")
    assert not offenders, "calls that can run code from a file:\n" + "\n".join(offenders)
    assert _unsafe_loads(ast.parse("import pickle\npickle.loads(b'')\nnp.load(f)\ntorch.load(f)\nyaml.load(s)")) != []
    safe = "np.load(f, allow_pickle=False)\ntorch.load(f, weights_only=True)\nyaml.load(s, Loader=yaml.SafeLoader)"
    assert _unsafe_loads(ast.parse(safe)) == []


class _Boom:
    def __reduce__(self) -> tuple[object, tuple[str]]:
        return (print, ("this must never run",))


def test_the_restricted_unpickler_refuses_anything_that_would_run_code(capsys):
    with pytest.raises(DataError, match=r"builtins\.print"):
        load_pickle(pickle.dumps(_Boom()))
    blob = pickle.dumps({"img": np.arange(4, dtype=np.uint8), "k": (1, 2.0, "x", b"y")})
    back = load_pickle(blob)
    assert isinstance(back, dict) and back["img"].tolist() == [0, 1, 2, 3]
    assert "never run" not in capsys.readouterr().out
    with pytest.raises(DataError):
        load_pickle(b"\x80\x05garbage")


# ------------------------------------------------------------------------------ declared sizes, crafted
def _valid_map(path: Path) -> None:
    write_map_file(path, {"memory": "flat"}, {"means": np.zeros((4, 3)), "labels": np.arange(4, dtype=np.uint8)})


def _rewrite(path: Path, out: Path, member: str, *, payload: bytes | None = None, declare: int | None = None) -> None:
    """Copy the zip ``path`` to ``out`` with ``member``'s bytes replaced and/or its declared size set."""
    with zipfile.ZipFile(path) as src, zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            data = payload if info.filename == member and payload is not None else src.read(info)
            dst.writestr(info.filename, data)
        if declare is not None:
            (entry,) = [i for i in dst.filelist if i.filename == member]
            entry.file_size = declare  # the central directory written at close declares it


def _npy_header(shape: tuple[int, ...], dtype: str = "<f8") -> bytes:
    buf = io.BytesIO()
    np.lib.format.write_array_header_1_0(buf, {"descr": dtype, "fortran_order": False, "shape": shape})
    return buf.getvalue()


def _in_small_address_space(code: str, *, limit: int = 2 << 30) -> subprocess.CompletedProcess[str]:
    prelude = f"import resource\nresource.setrlimit(resource.RLIMIT_AS, ({limit}, {limit}))\n"
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    return subprocess.run(
        [sys.executable, "-c", prelude + textwrap.dedent(code)],
        capture_output=True,
        text=True,
        timeout=60,
        cwd=ROOT,
        env=env,
    )


def test_map_files_declaring_huge_arrays_are_refused_before_allocating(tmp_path):
    good = tmp_path / "good.gemocc"
    _valid_map(good)
    zip_bomb, npy_bomb, negative = tmp_path / "zip.gemocc", tmp_path / "npy.gemocc", tmp_path / "neg.gemocc"
    _rewrite(good, zip_bomb, "means.npy", declare=100 << 30)
    _rewrite(good, npy_bomb, "means.npy", payload=_npy_header((10**12,)) + bytes(96))
    _rewrite(good, negative, "labels.npy", payload=_npy_header((-4,), "|u1") + bytes(4))
    with zipfile.ZipFile(zip_bomb) as z:
        assert z.getinfo("means.npy").file_size == 100 << 30
    proc = _in_small_address_space(
        f"""
        import time
        from gem_occ_ros.core.persistence import read_map_file
        from gem_occ_ros.errors import MapFormatError
        for path in {[str(zip_bomb), str(npy_bomb), str(negative)]!r}:
            t = time.perf_counter()
            try:
                read_map_file(path)
            except MapFormatError as exc:
                print("refused", round(time.perf_counter() - t, 3), exc)
            else:
                print("loaded", path)
        """
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 3 and all(line.startswith("refused") for line in lines), proc.stdout
    assert "'means'" in lines[0] and str(100 << 30) in lines[0]
    assert "'means'" in lines[1] and "(1000000000000,)" in lines[1]
    assert "'labels'" in lines[2] and "negative" in lines[2]
    assert all(float(line.split()[1]) < 1.0 for line in lines)
    assert read_map_file(good)[1]["labels"].tolist() == [0, 1, 2, 3]  # the valid file reads as before


def test_a_map_header_that_passes_its_checksum_but_is_malformed_is_a_map_format_error(tmp_path):
    good = tmp_path / "good.gemocc"
    _valid_map(good)
    for head in ('{"format": "gem_occ_map", "version": 2, "arrays": {"means": 5, "labels": 5}}', "[" * 100_000):
        blob = np.frombuffer(head.encode(), dtype=np.uint8)
        digest = np.frombuffer(hashlib.sha256(blob.tobytes()).hexdigest().encode(), dtype=np.uint8)
        out = tmp_path / "bad.gemocc"
        buf_h, buf_s = io.BytesIO(), io.BytesIO()
        np.save(buf_h, blob)
        np.save(buf_s, digest)
        with zipfile.ZipFile(good) as src, zipfile.ZipFile(out, "w") as dst:
            for info in src.infolist():
                data = {"header.npy": buf_h.getvalue(), "header_sha256.npy": buf_s.getvalue()}.get(info.filename)
                dst.writestr(info.filename, data if data is not None else src.read(info))
        with pytest.raises(MapFormatError):
            read_map_file(out)


def _mcap(tmp_path: Path) -> bytes:
    from gem_occ_ros.bag.writer import BagWriter

    cdr = b"\x00\x01\x00\x00" + struct.pack("<I", 6) + b"hello\x00"
    with BagWriter(tmp_path / "src", storage="mcap") as w:
        w.add_topic("/chatter", "std_msgs/msg/String")
        for i in range(5):
            w.write_raw("/chatter", 1000 + i, cdr)
    (f,) = (tmp_path / "src").glob("*.mcap")
    return f.read_bytes()


def _records(data: bytes) -> list[tuple[int, int]]:
    """(offset, opcode) of the top-level MCAP records."""
    out, off = [], 8
    while off + 9 <= len(data):
        op, length = data[off], struct.unpack_from("<Q", data, off + 1)[0]
        out.append((off, op))
        off += 9 + length
    return out


def test_mcap_records_declaring_huge_lengths_are_refused(tmp_path):
    data = _mcap(tmp_path)
    chunk = next(off for off, op in _records(data) if op == 0x06)
    crafted = []
    for name, off, length, keep_summary in (
        ("header_3g", 8, 3 << 30, False),
        ("chunk_3g", chunk, 3 << 30, False),
        ("chunk_2e60", chunk, 1 << 60, False),
        ("chunk_3g_indexed", chunk, 3 << 30, True),
    ):
        b = bytearray(data if keep_summary else data[:-40])  # without its footer: read record by record
        struct.pack_into("<Q", b, off + 1, length)
        (tmp_path / f"{name}.mcap").write_bytes(bytes(b))
        crafted.append(str(tmp_path / f"{name}.mcap"))
    proc = _in_small_address_space(
        f"""
        from gem_occ_ros.bag.reader import BagReader
        from gem_occ_ros.errors import DataError
        for path in {crafted!r}:
            try:
                with BagReader(path, warn=lambda m: None) as r:
                    n = sum(1 for _ in r.raw_messages())
                print("read", n, path)
            except DataError as exc:
                print("refused", exc)
        """
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert len(lines) == 4, proc.stdout
    assert all(line.startswith("refused") and "exceeds limit" in line for line in lines[:3]), proc.stdout
    assert lines[3].startswith(("refused", "read 5")), proc.stdout  # the index never points at the bad length
