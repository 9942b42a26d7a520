"""Label maps: the label ids of an external segmenter onto the 11 classes (``node.label_map``).

A label map is a YAML file::

    name: nyu40                     # optional: a short name for messages
    source: "where the mapping comes from"   # optional: free text
    default: unknown                # optional: the target of every id not listed (default: unknown)
    map:                            # required: source id (0..255) -> target
      1: wall
      2: floor
      22: ceiling
      25: tv

A target is a label of the convention in :mod:`gem_occ_ros.labels`: a class name (``ceiling`` .. ``objects``),
``unknown`` (or ``ignore``), ``empty``, or an id (1..11, 0, 255). ``tvs``, ``furn`` and ``objs`` (the SSC
benchmarks' spellings) are accepted for ``tv``, ``furniture`` and ``objects``. The file becomes a 256-entry
lookup table; label images are mapped with ``table[labels]``.

``config/label_maps/nyu40.yaml`` is the NYU40 mapping of Occ-ScanNet and the SSC benchmarks. docs/label_maps.md
describes how to write another.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import yaml

from gem_occ_ros.errors import ConfigError
from gem_occ_ros.labels import FURNITURE, IGNORE, LABEL_NAMES, OBJECTS, TV

__all__ = ["TABLE_SIZE", "apply_label_map", "load_label_map", "parse_target", "resolve_label_map_path"]

TABLE_SIZE = 256
"""Entries of a lookup table: every id a uint8 label image can hold."""

_PACKAGE = "gem_occ_ros"
_REPO = Path(__file__).resolve().parents[1]
_KEYS = ("name", "source", "default", "map")
_ALIASES = {"ignore": IGNORE, "tvs": TV, "furn": FURNITURE, "objs": OBJECTS}
_BY_NAME: dict[str, int] = {**{name: i for i, name in LABEL_NAMES.items()}, **_ALIASES}


def parse_target(value: object, *, where: str) -> int:
    """The label id of a target (a name of the label convention or an id); ``where`` prefixes errors."""
    if isinstance(value, bool):  # YAML's yes/no/on/off: never a label
        raise ConfigError(f"{where}: {value!r} is not a label")
    if isinstance(value, int):
        if value in LABEL_NAMES:
            return value
        raise ConfigError(f"{where}: label id {value} is not one of {', '.join(map(str, LABEL_NAMES))}")
    if isinstance(value, str):
        key = value.strip().lower()
        if key in _BY_NAME:
            return _BY_NAME[key]
        raise ConfigError(f"{where}: {value!r} is not a label (one of {', '.join(_BY_NAME)}, or an id)")
    raise ConfigError(f"{where}: {value!r} is not a label name or id")


def _source_id(key: object, *, where: str) -> int:
    if isinstance(key, bool) or not isinstance(key, int):
        raise ConfigError(f"{where}: source id {key!r} is not an integer")
    if not 0 <= key < TABLE_SIZE:
        raise ConfigError(f"{where}: source id {key} is outside 0..{TABLE_SIZE - 1} (labels are uint8)")
    return key


def resolve_label_map_path(path: str | Path) -> Path:
    """The file ``path`` names: as given (absolute, or relative to the working directory), else in the package.

    A relative path not found from the working directory is looked up in the checkout and in the installed
    share directory (``share/gem_occ_ros``), each as given and under its ``config/``: ``label_maps/nyu40.yaml``
    and ``config/label_maps/nyu40.yaml`` both name the shipped NYU40 map.

    Raises:
        ConfigError: no such file.
    """
    p = Path(path).expanduser()
    tried = [p]
    if not p.is_absolute():
        for base in (_REPO, Path(sys.prefix) / "share" / _PACKAGE):
            tried += [base / p, base / "config" / p]
    for cand in tried:
        if cand.is_file():
            return cand
    raise ConfigError(f"label_map: {str(path)!r} not found (looked at {', '.join(map(str, tried))})")


def load_label_map(path: str | Path) -> np.ndarray:
    """The (256,) uint8 lookup table of a label-map file: ``table[source_id]`` is the label id.

    Raises:
        ConfigError: the file is missing, not YAML, or an entry is not valid (the message names file and entry).
    """
    file = resolve_label_map_path(path)
    try:
        doc = yaml.safe_load(file.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, yaml.YAMLError) as exc:
        raise ConfigError(f"label_map {file}: cannot read it: {exc}") from exc
    if not isinstance(doc, dict):
        raise ConfigError(f"label_map {file}: expected a mapping with the keys {', '.join(_KEYS)}")
    unknown = sorted(str(k) for k in doc if k not in _KEYS)
    if unknown:
        raise ConfigError(f"label_map {file}: unknown key(s) {', '.join(unknown)} (expected {', '.join(_KEYS)})")
    entries = doc.get("map")
    if not isinstance(entries, dict) or not entries:
        raise ConfigError(f"label_map {file}: 'map' must be a non-empty mapping of source id -> label")
    default = parse_target(doc.get("default", "unknown"), where=f"label_map {file}: default")
    table = np.full(TABLE_SIZE, default, dtype=np.uint8)
    for key, value in entries.items():
        where = f"label_map {file}: map entry {key!r}"
        table[_source_id(key, where=where)] = parse_target(value, where=where)
    return table


def apply_label_map(labels: np.ndarray, table: np.ndarray) -> np.ndarray:
    """The (H, W) uint8 label image ``labels`` mapped through ``table`` (a new array)."""
    return table[labels]
