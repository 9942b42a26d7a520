"""Reading pickles without running their code, and the Occ-ScanNet / EmbodiedOcc-ScanNet frame reader.

``pickle.load`` calls whatever callables a file names, so a downloaded ``.pkl`` can run arbitrary code.
:func:`load_pickle` admits only plain containers (dict, list, tuple, set, str, bytes, numbers) and numpy
arrays / dtypes / scalars; any other global makes it raise :class:`DataError` before anything is called.

Occ-ScanNet target orientation: ``target_1_4`` is stored as ``[x, y, z]`` (i along world x from
``voxel_origin``), which is how ISO's ``vox2pix`` (``meshgrid(..., indexing="ij")``) reads it.
EmbodiedOcc and GPOcc transpose it with ``(1, 0, 2)`` because their voxel-centre grids are built with
``xy`` meshgrid indexing, which swaps the first two axes; the transpose only undoes that. The reader
therefore keeps the stored order by default (``transpose="none"``); ``"auto"`` checks both orders
against the frame's back-projected depth and keeps the one whose occupied voxels agree better.
"""

from __future__ import annotations

import io
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from PIL import Image

from gem_occ_ros.data.grid import GridSpec
from gem_occ_ros.data.targets import Target
from gem_occ_ros.errors import DataError
from gem_occ_ros.labels import IGNORE, NUM_CLASSES

__all__ = ["OccScanNetFrame", "RestrictedUnpickler", "load_pickle", "read_occscannet_frame"]

_ALLOWED: frozenset[tuple[str, str]] = frozenset(
    {
        ("_codecs", "encode"),  # protocol 2 spells bytes as encode(str, "latin1")
        ("builtins", "set"),
        ("builtins", "frozenset"),
        ("builtins", "complex"),
        ("builtins", "bytearray"),
        ("builtins", "slice"),
        ("collections", "OrderedDict"),
        ("numpy", "ndarray"),
        ("numpy", "dtype"),
        ("numpy.core.multiarray", "_reconstruct"),
        ("numpy._core.multiarray", "_reconstruct"),
        ("numpy.core.multiarray", "scalar"),
        ("numpy._core.multiarray", "scalar"),
        ("numpy.core.numeric", "_frombuffer"),
        ("numpy._core.numeric", "_frombuffer"),
    }
)
# numpy pickles name dtype classes such as numpy.dtypes.Float64DType (numpy >= 1.25).
_ALLOWED_MODULE_PREFIX = ("numpy.dtypes",)


class RestrictedUnpickler(pickle.Unpickler):
    """An unpickler that resolves only numpy array machinery and plain containers."""

    def find_class(self, module: str, name: str) -> Any:
        module = "builtins" if module == "__builtin__" else module  # protocol <= 2 spells it the Python 2 way
        if (module, name) in _ALLOWED or module.startswith(_ALLOWED_MODULE_PREFIX):
            return super().find_class(module, name)
        raise DataError(
            f"pickle refers to {module}.{name}; only numpy arrays and plain containers are allowed "
            "(refusing to load: a pickle can run code)"
        )


def load_pickle(path_or_bytes: str | Path | bytes) -> object:
    """Load a pickle with :class:`RestrictedUnpickler`; raise DataError for anything else or a bad file."""
    try:
        if isinstance(path_or_bytes, bytes):
            return RestrictedUnpickler(io.BytesIO(path_or_bytes)).load()
        with open(path_or_bytes, "rb") as fh:
            return RestrictedUnpickler(fh).load()
    except DataError:
        raise
    except (OSError, pickle.UnpicklingError, EOFError, ValueError, TypeError, AttributeError, IndexError) as exc:
        raise DataError(f"{path_or_bytes if not isinstance(path_or_bytes, bytes) else 'pickle'}: {exc}") from exc


@dataclass
class OccScanNetFrame:
    """One Occ-ScanNet frame.

    Attributes:
        rgb: (H, W, 3) uint8 or None when the image file is missing.
        depth: (H, W) float32 metres or None.
        K: 3x3 intrinsics.
        T_world_cam: 4x4 camera-to-world.
        target: The 60x60x36 target at 0.08 m as a :class:`Target` in ``[x, y, z]`` order.
        transposed: Whether the stored array was transposed (1, 0, 2) to get there.
    """

    rgb: np.ndarray | None
    depth: np.ndarray | None
    K: np.ndarray
    T_world_cam: np.ndarray
    target: Target
    transposed: bool


def _image(value: object, base: Path, *, depth: bool) -> np.ndarray | None:
    if value is None:
        return None
    if isinstance(value, np.ndarray):
        arr = value
    else:
        p = Path(str(value))
        p = p if p.is_absolute() else base / p
        if not p.exists():
            p = base / p.name
        if not p.exists():
            return None
        with Image.open(p) as im:
            arr = np.asarray(im.convert("I;16") if depth else im.convert("RGB")).copy()
    if depth:
        a = np.asarray(arr)
        # Integer depth is millimetres; float depth is metres already.
        return (a.astype(np.float32) / 1000.0) if np.issubdtype(a.dtype, np.integer) else a.astype(np.float32)
    return np.asarray(arr, dtype=np.uint8)


def _agreement(labels: np.ndarray, grid: GridSpec, K: np.ndarray, T: np.ndarray, depth: np.ndarray) -> float:
    v, u = np.nonzero(depth > 0)
    z = depth[v, u]
    pc = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=1)
    pw = pc @ T[:3, :3].T + T[:3, 3]
    idx, inside = grid.index_of(pw)
    if not inside.any():
        return 0.0
    i = idx[inside]
    lab = labels[i[:, 0], i[:, 1], i[:, 2]]
    return float(np.mean((lab >= 1) & (lab <= NUM_CLASSES)))


def read_occscannet_frame(path: str | Path, *, transpose: str = "none", voxel_size: float = 0.08) -> OccScanNetFrame:
    """Read an Occ-ScanNet / EmbodiedOcc-ScanNet frame pickle safely.

    Args:
        path: The ``.pkl`` file (keys ``img``, ``depth_gt``, ``cam_pose``, ``intrinsic``, ``voxel_origin``,
            ``target_1_4``; images may be arrays or paths relative to the pickle).
        transpose: ``none`` (stored order is [x, y, z]), ``102`` (apply EmbodiedOcc's transpose) or
            ``auto`` (pick by agreement with the depth).
        voxel_size: Voxel size of ``target_1_4`` (0.08 m).
    """
    path = Path(path)
    data = load_pickle(path)
    if not isinstance(data, dict):
        raise DataError(f"{path}: expected a dict, got {type(data).__name__}")
    try:
        T = np.asarray(data["cam_pose"], dtype=np.float64).reshape(4, 4)
        K = np.asarray(data["intrinsic"], dtype=np.float64)[:3, :3]
        origin = np.asarray(data["voxel_origin"], dtype=np.float64).reshape(3)
        raw = np.asarray(data["target_1_4"])
    except KeyError as exc:
        raise DataError(f"{path}: missing key {exc}") from exc
    except (TypeError, ValueError) as exc:
        raise DataError(f"{path}: malformed field: {exc}") from exc
    if raw.ndim != 3:
        raise DataError(f"{path}: target_1_4 must be 3-D, got shape {raw.shape}")
    rgb = _image(data.get("img"), path.parent, depth=False)
    depth = _image(data.get("depth_gt"), path.parent, depth=True)
    if transpose not in ("none", "102", "auto"):
        raise DataError(f"transpose must be none, 102 or auto, got {transpose!r}")
    options = {"none": raw, "102": np.transpose(raw, (1, 0, 2))}
    choice = transpose
    if transpose == "auto":
        choice = "none"
        if depth is not None:
            scores = {
                k: _agreement(v, GridSpec.make(origin, voxel_size, v.shape), K, T, depth) for k, v in options.items()
            }
            choice = max(scores, key=scores.__getitem__)
    labels = np.ascontiguousarray(options[choice]).astype(np.uint8)
    grid = GridSpec.make(origin, voxel_size, labels.shape)
    occ = (labels >= 1) & (labels <= NUM_CLASSES)
    idx = np.argwhere(occ)
    occupied = np.column_stack([idx, labels[occ]]).astype(np.uint16) if len(idx) else np.zeros((0, 4), np.uint16)
    known = labels != IGNORE
    return OccScanNetFrame(rgb, depth, K, T, Target(grid, occupied, known, known), choice == "102")
