"""Where numba keeps the compiled kernels: one folder per version of the kernels' source.

numba's disk cache checks only the timestamp of the file a kernel is defined in. A kernel that inlines or
calls a function of another module (``hierarchy.rasterize`` inlines ``core.query.splat_gaussian``) keeps its
old machine code after that other module changes, and answers by the old rule until its own file is touched.
Kernels outside the core call into it, never into each other's modules, so the cache folder is named by a
hash of the core's source (and of the label constants compiled into kernels): a change there starts a fresh
folder, a change elsewhere is caught by numba's own check, and an unchanged tree (a second process, the
node after ``make venv``'s warm-up) finds its kernels compiled. The folder is under the user's cache
directory (``$XDG_CACHE_HOME`` or ``~/.cache``), so an installed package never writes into its own files. An
explicit ``NUMBA_CACHE_DIR`` wins. This module imports neither numba nor numpy: it runs when the package is
imported, before either.
"""

from __future__ import annotations

import hashlib
import os
import shutil
from pathlib import Path

__all__ = ["HASHED", "KEEP", "cache_base", "kernel_cache_dir", "kernel_source_hash", "prepare"]

HASHED = ("core", "labels.py")
"""Parts of gem_occ_ros (folders or files) whose functions and constants kernels of other modules compile in."""

KEEP = 4
"""Folders of other source versions kept beside the current one (the most recently used)."""

_PACKAGE = Path(__file__).resolve().parent


def kernel_source_hash(package: Path = _PACKAGE) -> str:
    """Hex digest of the relative paths and bytes of every ``.py`` file of :data:`HASHED`."""
    h = hashlib.sha256()
    for part in HASHED:
        where = package / part
        for path in sorted(where.rglob("*.py")) if where.is_dir() else [where]:
            h.update(path.relative_to(package).as_posix().encode())
            h.update(b"\0")
            h.update(path.read_bytes())
            h.update(b"\0")
    return h.hexdigest()


def cache_base() -> Path:
    """The folder holding one kernel cache per source version."""
    root = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(root) / "gem_occ_ros" / "numba"


def kernel_cache_dir(package: Path = _PACKAGE, *, base: Path | None = None) -> Path:
    """The cache folder of the kernels' current source."""
    return (cache_base() if base is None else base) / kernel_source_hash(package)[:20]


def prepare(package: Path = _PACKAGE, *, base: Path | None = None) -> str:
    """Make :func:`kernel_cache_dir` (pruning old versions) and return it, for ``NUMBA_CACHE_DIR``.

    Returns "" (numba's default: beside the sources) when the user set ``NUMBA_CACHE_DIR``, whose folder is then
    kept, or when no folder can be made.
    """
    if os.environ.get("NUMBA_CACHE_DIR"):
        return ""
    target = kernel_cache_dir(package, base=base)
    try:
        target.mkdir(parents=True, exist_ok=True)
        os.utime(target)  # most recently used: pruned last
        _prune(target)
    except OSError:
        return ""
    return str(target)


def _prune(current: Path) -> None:
    others = [p for p in current.parent.iterdir() if p.is_dir() and p != current]
    others.sort(key=lambda p: p.stat().st_mtime, reverse=True)
    for old in others[KEEP:]:
        shutil.rmtree(old, ignore_errors=True)
