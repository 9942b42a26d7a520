"""Map file paths confined to ``map_dir``: the one check behind save_map, load_map, autosave and resume.

A path from a service request is untrusted (anyone on the DDS domain can call the services). It is resolved
with every symlink followed, so ``..``, an absolute path elsewhere, a symlinked folder inside ``map_dir``
that leads out of it, and a symlink planted at the file name itself are all refused before any file is
opened. Writing is atomic by rename (:func:`gem_occ_ros.core.persistence.write_map_file`): a link created at
the final name after the check is replaced by the map file, never followed.
"""

from __future__ import annotations

from pathlib import Path

from gem_occ_ros.errors import InputError

__all__ = ["resolve_map_path"]


def resolve_map_path(map_dir: Path, path: str) -> Path:
    """``path`` resolved under ``map_dir`` (relative paths) and checked to stay inside it.

    Raises:
        InputError: empty path, or one that resolves outside ``map_dir`` (``..``, absolute elsewhere, symlinks).
    """
    if not path or not path.strip():
        raise InputError("path: must not be empty")
    root = map_dir.resolve()
    p = Path(path).expanduser()
    full = (p if p.is_absolute() else root / p).resolve()
    if full != root and root not in full.parents:
        raise InputError(f"path: {path!r} resolves to {full}, outside map_dir {root}")
    if full == root:
        raise InputError(f"path: {path!r} is map_dir itself, not a file")
    return full
