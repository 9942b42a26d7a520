"""The label convention (Occ-ScanNet / HIOcc): the one source of truth for ids, names, colours."""

from __future__ import annotations

import numpy as np

__all__ = [
    "BED",
    "CEILING",
    "CHAIR",
    "CLASS_COLORS",
    "CLASS_IDS",
    "CLASS_NAMES",
    "EMPTY",
    "FLOOR",
    "FURNITURE",
    "IGNORE",
    "LABEL_NAMES",
    "NUM_CLASSES",
    "OBJECTS",
    "SOFA",
    "STATE_FREE",
    "STATE_NAMES",
    "STATE_OCCUPIED",
    "STATE_UNKNOWN",
    "TABLE",
    "TV",
    "WALL",
    "WINDOW",
    "label_colors",
]

EMPTY = 0
"""Label id of free (empty) space in targets."""
IGNORE = 255
"""Label id of unknown / ignored voxels and pixels; a query's label where it is OCCUPIED without a label."""

CLASS_NAMES: tuple[str, ...] = (
    "ceiling",
    "floor",
    "wall",
    "window",
    "chair",
    "bed",
    "sofa",
    "table",
    "tv",
    "furniture",
    "objects",
)
"""Names of the occupied classes; class id ``c`` is ``CLASS_NAMES[c - 1]``."""
NUM_CLASSES = len(CLASS_NAMES)
CLASS_IDS: tuple[int, ...] = tuple(range(1, NUM_CLASSES + 1))
LABEL_NAMES: dict[int, str] = {EMPTY: "empty", **dict(zip(CLASS_IDS, CLASS_NAMES)), IGNORE: "unknown"}
CEILING, FLOOR, WALL, WINDOW, CHAIR, BED, SOFA, TABLE, TV, FURNITURE, OBJECTS = CLASS_IDS
"""The class ids by name, in ``CLASS_NAMES`` order."""

CLASS_COLORS = np.array(
    [
        (0, 0, 0),  # 0 empty: never drawn
        (214, 38, 40),
        (43, 160, 4),
        (158, 216, 229),
        (114, 158, 206),
        (204, 204, 91),
        (255, 186, 119),
        (147, 102, 188),
        (30, 119, 181),
        (160, 188, 33),
        (255, 127, 12),
        (196, 175, 214),
    ],
    dtype=np.uint8,
)
"""(12, 3) uint8 RGB colour per label id 0..11."""

STATE_UNKNOWN = 0
STATE_FREE = 1
STATE_OCCUPIED = 2
STATE_NAMES: dict[int, str] = {STATE_UNKNOWN: "unknown", STATE_FREE: "free", STATE_OCCUPIED: "occupied"}


def label_colors(labels: np.ndarray) -> np.ndarray:
    """Return (..., 3) uint8 RGB colours for label ids; ids outside 1..11 are black."""
    labels = np.asarray(labels)
    safe = np.where((labels >= 1) & (labels <= NUM_CLASSES), labels, 0).astype(np.intp)
    return CLASS_COLORS[safe]
