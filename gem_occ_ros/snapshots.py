"""Rotating map snapshots: write the newest, keep the last K, find the newest valid one after a crash.

Files, newest first: ``<path>`` then ``<path>.1``, ``<path>.2`` ... ``<path>.<keep-1>``. A higher number is
always an older snapshot: files only ever move to a higher number. Writing a snapshot:

1. the map goes to a staging file ``.<name>.incoming`` beside ``path`` (itself written atomically and
   fsynced: a temporary file, fsync, rename, directory fsync);
2. the older files move up one number, oldest first (``.<keep-2>`` -> ``.<keep-1>`` ... ``<path>`` -> ``.1``),
   each an atomic rename that overwrites the oldest;
3. the staging file is renamed to ``path``; the directory is fsynced.

Why a SIGKILL at any moment leaves the previous complete snapshot: steps 1 and 2 never modify a snapshot's
bytes, only rename whole files, and each rename is atomic. Until the last rename of step 2 the previous
snapshot is ``path``; from that rename until step 3 it is ``<path>.1`` (``path`` is then absent, which
:func:`newest_valid` skips); after step 3 the new one is ``path``. A kill in step 1 leaves a partial
temporary or staging file that no reader looks at (:func:`remove_partial` deletes it at start).
"""

from __future__ import annotations

import os
import re
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Generic, TypeVar

__all__ = ["ResumeResult", "newest_valid", "remove_partial", "snapshot_paths", "staging_path", "write_snapshot"]

T = TypeVar("T")


def staging_path(path: Path) -> Path:
    """Where a snapshot is written before it takes the name ``path``."""
    return path.with_name(f".{path.name}.incoming")


def _numbered(path: Path) -> list[tuple[int, Path]]:
    pattern = re.compile(re.escape(path.name) + r"\.([1-9][0-9]*)")
    found = []
    if path.parent.is_dir():
        for p in path.parent.iterdir():
            m = pattern.fullmatch(p.name)
            if m:
                found.append((int(m.group(1)), p))
    return sorted(found)


def snapshot_paths(path: Path) -> list[Path]:
    """The snapshot files that exist, newest first: ``path`` then ``<path>.1``, ``<path>.2`` ..."""
    newest = [path] if path.is_file() else []
    return newest + [p for _, p in _numbered(path) if p.is_file()]


def _fsync_dir(folder: Path) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return  # a platform whose folders cannot be opened: renames there are as durable as it makes them
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_snapshot(path: Path, *, keep: int, save: Callable[[Path], None]) -> None:
    """Write a new snapshot at ``path`` with ``save`` and keep the ``keep`` newest (order in the module docstring).

    Args:
        path: The newest snapshot's file.
        keep: Snapshots kept (>= 1): ``path`` and ``<path>.1`` .. ``<path>.<keep-1>``; older numbers are removed.
        save: Writes a complete map file at the path it is given, atomically (``Mapper.save`` does).

    Raises:
        ValueError: ``keep`` < 1. Whatever ``save`` or a rename raises: the snapshots already there are kept.
    """
    if keep < 1:
        raise ValueError(f"keep: must be >= 1, got {keep}")
    path.parent.mkdir(parents=True, exist_ok=True)
    staging = staging_path(path)
    save(staging)
    for i in range(keep - 1, 0, -1):
        src = path if i == 1 else path.with_name(f"{path.name}.{i - 1}")
        if src.is_file():
            os.replace(src, path.with_name(f"{path.name}.{i}"))
    _fsync_dir(path.parent)
    os.replace(staging, path)
    _fsync_dir(path.parent)
    for i, old in _numbered(path):
        if i >= keep:  # left by a run with a larger keep; the newer ones are all in place by now
            old.unlink(missing_ok=True)


def remove_partial(path: Path) -> list[Path]:
    """Delete what a snapshot write killed midway leaves beside ``path`` (staging and temporary files)."""
    staging = staging_path(path)
    removed = []
    if path.parent.is_dir():
        for p in path.parent.iterdir():
            # The temporary files of core.persistence.write_map_file: ".<name>.<random>.tmp".
            partial = p == staging or (
                p.name.endswith(".tmp") and p.name.startswith((f".{path.name}.", f".{staging.name}."))
            )
            if partial and p.is_file():
                p.unlink(missing_ok=True)
                removed.append(p)
    return removed


@dataclass
class ResumeResult(Generic[T]):
    """What :func:`newest_valid` found.

    Attributes:
        value: What ``load`` returned for the newest valid snapshot; None when there is none.
        path: That snapshot's file; None when there is none.
        skipped: (file, reason) of each newer snapshot that failed to load, newest first.
    """

    value: T | None = None
    path: Path | None = None
    skipped: list[tuple[Path, str]] = field(default_factory=list)


def newest_valid(path: Path, load: Callable[[Path], T]) -> ResumeResult[T]:
    """Load the newest snapshot of ``path`` that ``load`` accepts, trying older ones when it raises.

    Args:
        path: The newest snapshot's file (``node.autosave_path`` under map_dir).
        load: Loads one file; raises when it is not a valid map (``MapFormatError`` on a bad checksum).
    """
    result: ResumeResult[T] = ResumeResult()
    for candidate in snapshot_paths(path):
        try:
            value = load(candidate)
        except Exception as exc:  # whatever a damaged file makes the loader raise, an older snapshot may do
            reason = str(exc) if str(exc) else type(exc).__name__
            result.skipped.append((candidate, reason))
            continue
        result.value, result.path = value, candidate
        return result
    return result
