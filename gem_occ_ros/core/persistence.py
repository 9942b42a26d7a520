"""Map files (``.gemocc``): a versioned, documented npz, written atomically, read without pickle.

Layout (numpy ``.npz``, i.e. a zip of ``.npy`` arrays, all plain dtypes):

- ``header_sha256``: ASCII hex SHA-256 of the header bytes;
- ``header``: uint8 bytes of a UTF-8 JSON object ``{"format": "gem_occ_map", "version": 3, ...,
  "arrays": {name: {"dtype", "shape", "sha256"}}}``; what else the header and the arrays hold is the
  caller's (``gem_occ_ros.mapper`` writes the memory kind, the configuration and the memory's own state);
- one ``.npy`` per named array.

Every array's SHA-256 is in the header, so a truncated or altered file raises MapFormatError instead of
loading a different map. Writing goes to a temporary file in the same folder, is fsynced, then renamed
(a symlink at the final name is replaced, never followed).

A map file is untrusted input (load_map takes any file under ``map_dir``): before any array is read, each
zip member's declared size and each ``.npy`` header's shape times item size are checked against the bytes
the file actually holds, so a file declaring a gigantic array is refused without allocating it.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import struct
import tempfile
import tokenize
import zipfile
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from gem_occ_ros.errors import MapFormatError

__all__ = ["FORMAT", "VERSION", "read_map_file", "write_map_file"]

FORMAT = "gem_occ_map"
VERSION = 3
"""Version 3: a Gaussian's class row sums to its labelled share (0 = geometry without a label) and compact
submaps carry that share (``share``). Version 2: each memory stores only its own arrays. Version 1
hierarchical maps also held a flat copy. Versions 1 and 2 read as maps whose every Gaussian is labelled."""


_MAX_ARRAY_BYTES = 1 << 34
"""16 GiB: no single array of a map file may declare more, whatever its compression."""
_DEFLATE_MAX_RATIO = 1032
"""Deflate's largest possible expansion: a member cannot decompress to more than this times its stored size."""
_READ_ERRORS = (
    zipfile.BadZipFile,
    zipfile.LargeZipFile,
    zlib.error,
    struct.error,
    ValueError,
    OSError,
    EOFError,
    KeyError,
    NotImplementedError,  # a compression method zipfile lacks
    RuntimeError,  # an encrypted member
    OverflowError,
    SyntaxError,  # a .npy header numpy's literal parser cannot read
    tokenize.TokenError,  # the same header, in numpy's fallback that re-tokenizes old headers
)


def _digest(a: np.ndarray) -> str:
    return hashlib.sha256(np.ascontiguousarray(a).tobytes()).hexdigest()


def _hex_blob(blob: np.ndarray) -> np.ndarray:
    return np.frombuffer(_digest(blob).encode("ascii"), dtype=np.uint8)


def write_map_file(path: str | Path, header: dict[str, Any], arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` plus a JSON header atomically (tmp file, fsync, rename)."""
    path = Path(path)
    if "header" in arrays or "header_sha256" in arrays:
        raise ValueError("'header' and 'header_sha256' are reserved array names")
    meta = {name: {"dtype": a.dtype.str, "shape": list(a.shape), "sha256": _digest(a)} for name, a in arrays.items()}
    head = {"format": FORMAT, "version": VERSION, **header, "arrays": meta}
    blob = np.frombuffer(json.dumps(head, sort_keys=True).encode("utf-8"), dtype=np.uint8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            named = {"header": blob, "header_sha256": _hex_blob(blob), **arrays}
            np.savez(fh, **named)  # type: ignore[arg-type]  # array names only: none is allow_pickle (a bool)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    try:
        # Make the rename itself durable.
        dfd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dfd)
        finally:
            os.close(dfd)
    except OSError:
        pass


def read_map_file(path: str | Path) -> tuple[dict[str, Any], dict[str, np.ndarray]]:
    """Read and verify a map file: (header, arrays). MapFormatError when missing, truncated, tampered, or newer."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError as exc:
        raise MapFormatError(f"{path}: no such map file") from exc
    except OSError as exc:
        raise MapFormatError(f"{path}: cannot read: {exc}") from exc
    try:
        _check_declared_sizes(path, data)
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except _READ_ERRORS as exc:
        raise MapFormatError(f"{path}: not a readable map file (truncated or corrupt): {exc}") from exc
    if "header" not in arrays or "header_sha256" not in arrays:
        raise MapFormatError(f"{path}: no header: not a gem_occ map")
    blob = arrays.pop("header")
    if not np.array_equal(arrays.pop("header_sha256"), _hex_blob(blob)):
        raise MapFormatError(f"{path}: header fails its checksum (file altered or damaged)")
    try:
        head = json.loads(blob.tobytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError, RecursionError) as exc:
        raise MapFormatError(f"{path}: header is not valid JSON") from exc
    if not isinstance(head, dict) or head.get("format") != FORMAT:
        raise MapFormatError(
            f"{path}: not a gem_occ map (format {head.get('format') if isinstance(head, dict) else '?'})"
        )
    version = head.get("version")
    if not isinstance(version, int) or version > VERSION or version < 1:
        raise MapFormatError(f"{path}: unsupported map format version {version!r} (this build reads 1..{VERSION})")
    meta = head.get("arrays")
    if not isinstance(meta, dict) or set(meta) != set(arrays):
        raise MapFormatError(f"{path}: the arrays in the file do not match its header")
    for name, a in arrays.items():
        m = meta[name]
        if not isinstance(m, dict):
            raise MapFormatError(f"{path}: the header's entry for array {name!r} is not an object")
        if a.dtype.str != m.get("dtype") or list(a.shape) != m.get("shape") or _digest(a) != m.get("sha256"):
            raise MapFormatError(f"{path}: array {name!r} fails its checksum (file altered or damaged)")
    return head, arrays


def _check_declared_sizes(path: Path, data: bytes) -> None:
    """Refuse a member whose declared size cannot be the bytes it holds, before any array is allocated.

    Raises:
        MapFormatError: naming the array whose zip entry or ``.npy`` header declares too much.
    """
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        for info in zf.infolist():
            name = info.filename.removesuffix(".npy")
            stored = info.compress_size
            limit = stored if info.compress_type == zipfile.ZIP_STORED else stored * _DEFLATE_MAX_RATIO
            if info.file_size > min(limit, _MAX_ARRAY_BYTES):
                raise MapFormatError(
                    f"{path}: array {name!r} declares {info.file_size} bytes, more than its "
                    f"{stored} stored bytes can hold (refused before reading)"
                )
            with zf.open(info) as fh:
                version = np.lib.format.read_magic(fh)
                if version == (1, 0):
                    shape, _fortran, dtype = np.lib.format.read_array_header_1_0(fh)
                elif version == (2, 0):
                    shape, _fortran, dtype = np.lib.format.read_array_header_2_0(fh)
                else:
                    raise MapFormatError(f"{path}: array {name!r} has .npy format version {version}, not 1.0 or 2.0")
                offset = fh.tell()
            count = 1
            for dim in shape:
                if dim < 0:
                    raise MapFormatError(f"{path}: array {name!r} declares a negative dimension {shape}")
                count *= dim
            if count * dtype.itemsize > info.file_size - offset:
                raise MapFormatError(
                    f"{path}: array {name!r} declares shape {shape} of {dtype} ({count * dtype.itemsize} bytes), "
                    f"more than its {info.file_size - offset} data bytes (refused before reading)"
                )
