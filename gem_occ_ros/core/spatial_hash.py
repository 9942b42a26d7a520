"""Open-addressing hash tables of integer cell keys, in numba.

A cell (ix, iy, iz) packs into one non-negative int64 (21 bits per axis, offset so negative indices fit:
±1M cells, i.e. ±100 km at 0.1 m). Tables are plain arrays (``keys`` with -1 for empty slots, plus a value
array chosen by the caller), so they live in the owning object, survive between frames and are saved as is.
Capacity is a power of two and is grown by the caller (``grow_table``) before the load exceeds one half.
"""

from __future__ import annotations

import numba as nb
import numpy as np

__all__ = [
    "EMPTY_KEY",
    "cell_key",
    "find_slot",
    "grow_table",
    "insert_slot",
    "key_bounds",
    "near_pair",
    "new_table",
    "pack_keys",
    "unpack_key",
    "unpack_keys",
]

EMPTY_KEY = -1
_OFF = 1 << 20
_MASK21 = (1 << 21) - 1


@nb.njit(cache=True, inline="always")
def cell_key(ix: int, iy: int, iz: int) -> int:
    """Pack integer cell coordinates into one non-negative int64."""
    return ((ix + _OFF) & _MASK21) << 42 | ((iy + _OFF) & _MASK21) << 21 | ((iz + _OFF) & _MASK21)


@nb.njit(cache=True, inline="always")
def near_pair(f: float, r: float) -> tuple[int, int]:
    """Cells [lo, hi] along one axis, of the two nearest coordinate ``f`` (in cell units), that come within
    ``r`` cells of it: a search of radius r < 1/2 visits on average (1 + 2r)^3 of the 2x2x2 cells, not 8.

    Exact: a centre within r of f on this axis lies in a kept cell. The 1e-9 slack keeps centres that sit
    on a cell boundary after float rounding.
    """
    b = int(np.floor(f - 0.5))
    lo = b if f - (b + 1) <= r + 1e-9 else b + 1
    hi = b + 1 if (b + 1) - f <= r + 1e-9 else b
    return lo, hi


@nb.njit(cache=True, nogil=True)
def unpack_key(key: int) -> tuple[int, int, int]:
    """Inverse of ``cell_key``."""
    return ((key >> 42) & _MASK21) - _OFF, ((key >> 21) & _MASK21) - _OFF, (key & _MASK21) - _OFF


def pack_keys(ijk: np.ndarray) -> np.ndarray:
    """``cell_key`` of every row of (M, 3) integer cell indices, vectorized: (M,) int64."""
    c = np.asarray(ijk, dtype=np.int64).reshape(-1, 3)
    return ((c[:, 0] + _OFF) & _MASK21) << 42 | ((c[:, 1] + _OFF) & _MASK21) << 21 | ((c[:, 2] + _OFF) & _MASK21)


@nb.njit(cache=True, nogil=True)
def key_bounds(keys: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(min, max) cell indices (3,) int64 over packed ``keys`` (at least one), without unpacking them all."""
    lo = np.full(3, np.iinfo(np.int64).max, dtype=np.int64)
    hi = np.full(3, np.iinfo(np.int64).min, dtype=np.int64)
    for i in range(keys.shape[0]):
        ix, iy, iz = unpack_key(keys[i])
        lo[0], lo[1], lo[2] = min(lo[0], ix), min(lo[1], iy), min(lo[2], iz)
        hi[0], hi[1], hi[2] = max(hi[0], ix), max(hi[1], iy), max(hi[2], iz)
    return lo, hi


def unpack_keys(keys: np.ndarray) -> np.ndarray:
    """``unpack_key`` of every key, vectorized: (M, 3) int64 cell indices."""
    k = np.asarray(keys, dtype=np.int64)
    return np.stack([((k >> 42) & _MASK21) - _OFF, ((k >> 21) & _MASK21) - _OFF, (k & _MASK21) - _OFF], axis=1)


@nb.njit(cache=True, inline="always")
def _hash(key: int, mask: int) -> int:
    # Fibonacci hashing of the 63-bit key (multiplication wraps in uint64), top bits folded down. The slot is an
    # int64 (a uint64 would turn slot arithmetic with int64 into float64); int() of it is a no-op in numba.
    h = np.uint64(key) * np.uint64(0x9E3779B97F4A7C15)
    h ^= h >> np.uint64(29)
    return int(np.int64(h & np.uint64(mask)))


@nb.njit(cache=True, nogil=True)
def find_slot(keys: np.ndarray, key: int) -> int:
    """Slot holding ``key``, or -1 when absent."""
    mask = keys.shape[0] - 1
    i = _hash(key, mask)
    while True:
        k = keys[i]
        if k == key:
            return i
        if k == EMPTY_KEY:
            return -1
        i = (i + 1) & mask


@nb.njit(cache=True, nogil=True)
def insert_slot(keys: np.ndarray, key: int) -> tuple[int, bool]:
    """Slot of ``key``, claiming an empty one if absent. Returns (slot, was_new). The table must not be full."""
    mask = keys.shape[0] - 1
    i = _hash(key, mask)
    while True:
        k = keys[i]
        if k == key:
            return i, False
        if k == EMPTY_KEY:
            keys[i] = key
            return i, True
        i = (i + 1) & mask


@nb.njit(cache=True, nogil=True)
def new_table(capacity: int) -> np.ndarray:
    """An empty key array with at least ``capacity`` slots (rounded up to a power of two, >= 16)."""
    cap = 16
    while cap < capacity:
        cap *= 2
    return np.full(cap, EMPTY_KEY, dtype=np.int64)


@nb.njit(cache=True, nogil=True)
def _rehash(old_keys: np.ndarray, old_vals: np.ndarray, new_keys: np.ndarray, new_vals: np.ndarray) -> None:
    for s in range(old_keys.shape[0]):
        k = old_keys[s]
        if k != EMPTY_KEY:
            j, _ = insert_slot(new_keys, k)
            new_vals[j] = old_vals[s]


def grow_table(
    keys: np.ndarray, vals: np.ndarray, used: int, extra: int, *, fill: int = 0
) -> tuple[np.ndarray, np.ndarray]:
    """Return (keys, vals), re-hashed into a larger table if ``used + extra`` would pass half the capacity.

    ``vals`` may have trailing dimensions (one row per slot); slots without a key hold ``fill``.
    """
    need = used + extra
    if 2 * need <= keys.shape[0]:
        return keys, vals
    new_keys = new_table(4 * need)
    new_vals = np.full((new_keys.shape[0], *vals.shape[1:]), fill, dtype=vals.dtype)
    _rehash(keys, vals, new_keys, new_vals)
    return new_keys, new_vals
