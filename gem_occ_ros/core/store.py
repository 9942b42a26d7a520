"""GaussianStore: memory Gaussians in structure-of-arrays form with their own persistent spatial hash.

A store is self-contained: its arrays, its hash (cell -> linked list of Gaussians) and its cell size.
The functions of ``fusion``, ``freespace``, ``maintenance`` and ``query`` take a store as an argument, so a
hierarchical memory can keep one store per submap and call them per submap:

    sub = store.subset(mask)          # a store of its own, hash rebuilt
    fuse_evidence(sub, batch, cfg)    # fusion into that submap only
    store.remove(mask); other.extend(sub)

The hash is updated on insert, on moves and on removal (never rebuilt per frame); each list holds its cell's
rows highest first, the order a rebuild from the centres gives.
Per Gaussian: mu (3 f32), cov upper triangle xx,xy,xz,yy,yz,zz (6 f32), log-odds (f32), class distribution
(11 f32, summing to the Gaussian's labelled share of w: 0 for geometry never labelled, see ``fusion``),
accumulated weight w (f32), observation count n (i32), free-space contradictions (u16),
last-seen stamp (f64), plus hash links (cell key i64, next i32) and a cache of the inverse covariance
(6 f64, ``prec``). The cache is derived, never saved: matching and queries read it instead of inverting the
whole store per call; it is filled for appended rows (``commit_appended``) and refreshed for the rows
fusion and merge change (``refresh_precisions``). Code that writes ``cov`` in place must call
``refresh_precisions`` on those rows.
"""

from __future__ import annotations

from collections.abc import Mapping

import numba as nb
import numpy as np

from gem_occ_ros.core.arrays import column_minmax
from gem_occ_ros.core.gaussian_math import precisions_at
from gem_occ_ros.core.spatial_hash import EMPTY_KEY, cell_key, find_slot, grow_table, insert_slot, new_table
from gem_occ_ros.labels import NUM_CLASSES

__all__ = ["FIELDS", "GaussianStore"]

FIELDS: dict[str, tuple[tuple[int, ...], type]] = {
    "mu": ((3,), np.float32),
    "cov": ((6,), np.float32),
    "logodds": ((), np.float32),
    "prob": ((NUM_CLASSES,), np.float32),
    "weight": ((), np.float32),
    "count": ((), np.int32),
    "free_count": ((), np.uint16),
    "stamp": ((), np.float64),
}
"""Per-Gaussian arrays: name -> (trailing shape, dtype)."""


@nb.njit(cache=True, nogil=True)
def _link(
    mu: np.ndarray, cell_of: np.ndarray, nxt: np.ndarray, keys: np.ndarray, heads: np.ndarray, start: int, stop: int,
    inv_cell: float,
) -> None:  # fmt: skip
    for g in range(start, stop):
        k = cell_key(
            int(np.floor(mu[g, 0] * inv_cell)), int(np.floor(mu[g, 1] * inv_cell)), int(np.floor(mu[g, 2] * inv_cell))
        )
        s, _ = insert_slot(keys, k)
        cell_of[g] = k
        nxt[g] = heads[s]
        heads[s] = g


@nb.njit(cache=True, nogil=True)
def _count_new_cells(mu: np.ndarray, keys: np.ndarray, start: int, stop: int, inv_cell: float) -> int:
    # Upper bound on the cells the table must take (duplicates among the new ones are counted twice).
    c = 0
    for g in range(start, stop):
        k = cell_key(
            int(np.floor(mu[g, 0] * inv_cell)), int(np.floor(mu[g, 1] * inv_cell)), int(np.floor(mu[g, 2] * inv_cell))
        )
        if find_slot(keys, k) < 0:
            c += 1
    return c


@nb.njit(cache=True, inline="always")
def _unlink(g: int, cell_of: np.ndarray, nxt: np.ndarray, keys: np.ndarray, heads: np.ndarray) -> bool:
    # Take row g out of the list of its cell; True when that list is left empty.
    s = find_slot(keys, cell_of[g])
    prev = -1
    cur = heads[s]
    while cur != g:
        prev = cur
        cur = nxt[cur]
    if prev < 0:
        heads[s] = nxt[g]
    else:
        nxt[prev] = nxt[g]
    return heads[s] < 0


@nb.njit(cache=True, inline="always")
def _insert_sorted(g: int, k: int, cell_of: np.ndarray, nxt: np.ndarray, keys: np.ndarray, heads: np.ndarray) -> None:
    # Put row g in the list of cell k at its place by row, highest first: the order a link from scratch
    # (``_link`` in row order) gives, so a live store sums neighbours as a rebuilt one does.
    s, _ = insert_slot(keys, k)
    cell_of[g] = k
    prev = -1
    cur = heads[s]
    while cur > g:
        prev = cur
        cur = nxt[cur]
    nxt[g] = cur
    if prev < 0:
        heads[s] = g
    else:
        nxt[prev] = g


@nb.njit(cache=True, nogil=True)
def _relink(
    mu: np.ndarray, cell_of: np.ndarray, nxt: np.ndarray, keys: np.ndarray, heads: np.ndarray, moved: np.ndarray,
    inv_cell: float,
) -> int:  # fmt: skip
    # Sequential on purpose: list order, hence results, must not depend on thread timing.
    n_moved = 0
    for t in range(moved.shape[0]):
        g = moved[t]
        k = cell_key(
            int(np.floor(mu[g, 0] * inv_cell)), int(np.floor(mu[g, 1] * inv_cell)), int(np.floor(mu[g, 2] * inv_cell))
        )
        if k == cell_of[g]:
            continue
        _unlink(g, cell_of, nxt, keys, heads)
        _insert_sorted(g, k, cell_of, nxt, keys, heads)
        n_moved += 1
    return n_moved


@nb.njit(cache=True, nogil=True)
def _unlink_and_fill(
    gone: np.ndarray, holes: np.ndarray, sources: np.ndarray, cell_of: np.ndarray, nxt: np.ndarray,
    keys: np.ndarray, heads: np.ndarray,
) -> int:  # fmt: skip
    # The hash side of a removal: the removed rows leave their lists, and row sources[i] becomes row
    # holes[i] (re-placed in its list by its new row). Returns how many lists were left empty.
    # Highest row first: lists run from their highest row down, so a cell that goes as a whole (a room
    # leaving the cache) is taken from its head, each row in O(1).
    emptied = 0
    for t in range(gone.shape[0] - 1, -1, -1):
        if _unlink(gone[t], cell_of, nxt, keys, heads):
            emptied += 1
    for t in range(holes.shape[0]):
        src = sources[t]
        k = cell_of[src]
        _unlink(src, cell_of, nxt, keys, heads)
        _insert_sorted(holes[t], k, cell_of, nxt, keys, heads)
    return emptied


@nb.njit(cache=True, nogil=True)
def _move_rows(arr: np.ndarray, holes: np.ndarray, sources: np.ndarray) -> None:
    # arr[holes] = arr[sources] row by row, without the temporary of a fancy-index copy.
    for t in range(holes.shape[0]):
        h, src = holes[t], sources[t]
        for c in range(arr.shape[1]):
            arr[h, c] = arr[src, c]


@nb.njit(cache=True, nogil=True)
def _drop_empty_cells(keys: np.ndarray, heads: np.ndarray, new_keys: np.ndarray, new_heads: np.ndarray) -> int:
    # Re-hash the cells whose list is not empty (lists kept as they are); returns how many.
    used = 0
    for s in range(keys.shape[0]):
        if keys[s] != EMPTY_KEY and heads[s] >= 0:
            j, _ = insert_slot(new_keys, keys[s])
            new_heads[j] = heads[s]
            used += 1
    return used


class GaussianStore:
    """Memory Gaussians (SoA) and their spatial hash; a partition of a map can be a store of its own.

    Args:
        cell_size: Hash cell size (m).
        capacity: Initial number of Gaussian slots.
    """

    def __init__(self, cell_size: float = 0.1, *, capacity: int = 1024) -> None:
        if not cell_size > 0:
            raise ValueError(f"cell_size must be positive, got {cell_size}")
        self.cell_size = float(cell_size)
        self.n = 0
        cap = max(int(capacity), 16)
        self._a: dict[str, np.ndarray] = {k: np.zeros((cap, *shape), dtype=dt) for k, (shape, dt) in FIELDS.items()}
        self._cell_of = np.zeros(cap, dtype=np.int64)
        self._next = np.full(cap, -1, dtype=np.int32)
        self._prec = np.zeros((cap, 6), dtype=np.float64)
        self._keys = new_table(64)
        self._heads = np.full(self._keys.shape[0], -1, dtype=np.int32)
        self._cells_used = 0
        self._cells_emptied = 0

    # ------------------------------------------------------------------ array views
    def __len__(self) -> int:
        return self.n

    @property
    def capacity(self) -> int:
        return int(self._cell_of.shape[0])

    def __getattr__(self, name: str) -> np.ndarray:
        # mu, cov, logodds, ... as views of the live part; writable in place (kernels update them).
        a = self.__dict__.get("_a")
        if a is not None and name in a:
            return a[name][: self.n]
        raise AttributeError(f"GaussianStore has no attribute {name!r}")

    def raw(self, name: str) -> np.ndarray:
        """The full-capacity array of ``name`` (for kernels that append)."""
        return self._a[name]

    @property
    def prec(self) -> np.ndarray:
        """(n, 6) float64 cached inverse covariances (upper triangles), equal to ``precisions(cov)``."""
        return self._prec[: self.n]

    def refresh_precisions(self, indices: np.ndarray | None = None) -> None:
        """Recompute the cached inverse covariance of ``indices`` (all rows when None) from ``cov``."""
        idx = np.arange(self.n, dtype=np.int64) if indices is None else np.asarray(indices, dtype=np.int64)
        if idx.size:
            precisions_at(self._a["cov"], self._prec, idx)

    @property
    def hash_arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(cell_of, next, table keys, table heads) for the numba kernels."""
        return self._cell_of, self._next, self._keys, self._heads

    @property
    def inv_cell(self) -> float:
        return 1.0 / self.cell_size

    # ------------------------------------------------------------------ growth and linking
    def reserve(self, extra: int) -> None:
        """Make room for ``extra`` more Gaussians without reallocating during a kernel."""
        need = self.n + int(extra)
        if need <= self.capacity:
            return
        cap = max(need, int(self.capacity * 1.5) + 16)
        for k, arr in self._a.items():
            new = np.zeros((cap, *arr.shape[1:]), dtype=arr.dtype)
            new[: self.n] = arr[: self.n]
            self._a[k] = new
        cell_of = np.zeros(cap, dtype=np.int64)
        cell_of[: self.n] = self._cell_of[: self.n]
        nxt = np.full(cap, -1, dtype=np.int32)
        nxt[: self.n] = self._next[: self.n]
        prec = np.zeros((cap, 6), dtype=np.float64)
        prec[: self.n] = self._prec[: self.n]
        self._cell_of, self._next, self._prec = cell_of, nxt, prec

    def commit_appended(self, count: int) -> None:
        """Link ``count`` Gaussians written after ``n`` (by a kernel, into ``raw`` arrays) and count them."""
        start, stop = self.n, self.n + int(count)
        if stop > self.capacity:
            raise ValueError("commit_appended: reserve() first")
        mu = self._a["mu"]
        extra = int(_count_new_cells(mu, self._keys, start, stop, self.inv_cell))
        self._keys, self._heads = grow_table(self._keys, self._heads, self._cells_used, extra, fill=-1)
        _link(mu, self._cell_of, self._next, self._keys, self._heads, start, stop, self.inv_cell)
        self._cells_used = int(np.count_nonzero(self._keys != EMPTY_KEY)) if extra else self._cells_used
        self._fit_table()
        precisions_at(self._a["cov"], self._prec, np.arange(start, stop, dtype=np.int64))
        self.n = stop

    def relink(self, indices: np.ndarray) -> int:
        """Move Gaussians whose centre left their hash cell; returns how many moved."""
        if indices.size == 0:
            return 0
        self._keys, self._heads = grow_table(self._keys, self._heads, self._cells_used, int(indices.size), fill=-1)
        moved = int(
            _relink(
                self._a["mu"], self._cell_of, self._next, self._keys, self._heads,
                indices.astype(np.int64), self.inv_cell,
            )
        )  # fmt: skip
        if moved:
            self._cells_used = int(np.count_nonzero(self._keys != EMPTY_KEY))
        return moved

    def rebuild_hash(self) -> None:
        """Rebuild the hash from the centres.

        Sized by the cells in use before (an upper bound after removals; as ``grow_table`` sizes a table),
        not by the Gaussians: a cell holds several, so a table of 4 slots per Gaussian would be 3/4 empty.
        """
        self._keys = new_table(4 * max(self._cells_used, 16))
        self._heads = np.full(self._keys.shape[0], -1, dtype=np.int32)
        self._next[: self.n] = -1
        _link(self._a["mu"], self._cell_of, self._next, self._keys, self._heads, 0, self.n, self.inv_cell)
        self._cells_used = int(np.count_nonzero(self._keys != EMPTY_KEY))
        self._cells_emptied = 0

    # ------------------------------------------------------------------ partitioning
    def append(self, **fields: np.ndarray) -> np.ndarray:
        """Append Gaussians given as arrays (missing fields default: w=1, n=1, p uniform). Returns indices."""
        mu = np.asarray(fields["mu"], dtype=np.float32).reshape(-1, 3)
        m = mu.shape[0]
        self.reserve(m)
        defaults = {"weight": 1.0, "count": 1, "prob": 1.0 / NUM_CLASSES}
        for k in FIELDS:
            dst = self._a[k][self.n : self.n + m]
            if k in fields:
                dst[...] = np.asarray(fields[k]).reshape(dst.shape)
            else:
                dst[...] = defaults.get(k, 0)
        unknown = set(fields) - set(FIELDS)
        if unknown:
            raise KeyError(f"unknown Gaussian field(s): {sorted(unknown)}")
        start = self.n
        self.commit_appended(m)
        return np.arange(start, start + m)

    def arrays(self) -> dict[str, np.ndarray]:
        """Copies of the live per-Gaussian arrays."""
        return {k: v[: self.n].copy() for k, v in self._a.items()}

    @classmethod
    def from_arrays(cls, arrays: Mapping[str, np.ndarray], *, cell_size: float) -> GaussianStore:
        """A store holding the given per-Gaussian arrays (hash built here)."""
        n = int(np.asarray(arrays["mu"]).shape[0])
        store = cls(cell_size, capacity=n)
        if n:
            store.append(**{k: arrays[k] for k in FIELDS if k in arrays})
        return store

    def hash_state(self) -> dict[str, np.ndarray]:
        """Copies of the hash (cell_of, next, keys, heads); with ``arrays`` they restore the store bit for bit."""
        return {
            "cell_of": self._cell_of[: self.n].copy(),
            "next": self._next[: self.n].copy(),
            "keys": self._keys.copy(),
            "heads": self._heads.copy(),
        }

    @classmethod
    def from_state(
        cls, arrays: Mapping[str, np.ndarray], hash_state: Mapping[str, np.ndarray], *, cell_size: float
    ) -> GaussianStore:
        """Inverse of (``arrays``, ``hash_state``): same Gaussians and same neighbour-list order.

        Raises ValueError when the hash does not fit the arrays.
        """
        n = int(np.asarray(arrays["mu"]).shape[0])
        store = cls(cell_size, capacity=n)
        for k in FIELDS:
            store._a[k][:n] = arrays[k]
        keys = np.asarray(hash_state["keys"], dtype=np.int64)
        heads = np.asarray(hash_state["heads"], dtype=np.int32)
        nxt = np.asarray(hash_state["next"], dtype=np.int32)
        cell_of = np.asarray(hash_state["cell_of"], dtype=np.int64)
        size = keys.shape[0]
        if (
            size < 16 or size & (size - 1) or heads.shape != keys.shape or nxt.shape != (n,)
            or cell_of.shape != (n,) or np.any(heads >= n) or np.any(nxt >= n) or np.any(heads < -1) or np.any(nxt < -1)
        ):  # fmt: skip
            raise ValueError("hash state does not fit the Gaussian arrays")
        store._keys, store._heads = keys.copy(), heads.copy()
        store._next[:n], store._cell_of[:n] = nxt, cell_of
        store._cells_used = int(np.count_nonzero(keys != EMPTY_KEY))
        store.n = n
        store.refresh_precisions()
        return store

    def subset(self, mask: np.ndarray) -> GaussianStore:
        """A new, independent store with the Gaussians where ``mask`` (bool (n,) or indices) selects."""
        idx = self._indices(mask)
        return GaussianStore.from_arrays({k: v[: self.n][idx] for k, v in self._a.items()}, cell_size=self.cell_size)

    def extend(self, other: GaussianStore) -> None:
        """Append all Gaussians of ``other`` (copied; ``other`` is unchanged)."""
        if other.n:
            self.append(**{k: v[: other.n] for k, v in other._a.items()})

    def remove(self, mask: np.ndarray) -> int:
        """Delete the selected Gaussians; returns how many were removed.

        O(removed): the last rows move into the holes (the order of the rest is not kept) and only the
        lists of the rows removed or moved are touched. The lists stay as a rebuild from the centres links
        them (each row in the cell of its centre, highest row first), so the answers of a store do not
        depend on the history of its removals, only on its rows.
        """
        idx = self._indices(mask)
        if idx.size == 0:
            return 0
        m = self.n - int(idx.size)
        holes = idx[idx < m]
        tail = np.ones(self.n - m, dtype=bool)
        tail[idx[idx >= m] - m] = False
        sources = m + np.flatnonzero(tail)
        emptied = int(
            _unlink_and_fill(idx, holes, sources, self._cell_of, self._next, self._keys, self._heads)
        )  # fmt: skip
        for arr in (*self._a.values(), self._prec):
            _move_rows(arr.reshape(arr.shape[0], -1), holes, sources)
        self.n = m
        self._cells_emptied += emptied
        self._fit_table()
        return int(idx.size)

    def _fit_table(self) -> None:
        # Cells whose lists emptied keep their key until a quarter of the table's keys are such cells, so a cache
        # that wanders over a building does not keep a table of every cell it ever held; a table sized for
        # many more cells than it holds (an append bounds the new cells by the new rows) is re-hashed too.
        if self._cells_emptied > max(64, self._cells_used // 4) or self._keys.shape[0] > 8 * max(self._cells_used, 16):
            self._drop_empty_cells()

    def _drop_empty_cells(self) -> None:
        live = int(np.count_nonzero(self._heads >= 0))
        keys = new_table(4 * max(live, 16))
        heads = np.full(keys.shape[0], -1, dtype=np.int32)
        self._cells_used = int(_drop_empty_cells(self._keys, self._heads, keys, heads))
        self._keys, self._heads = keys, heads
        self._cells_emptied = 0

    def clear(self) -> None:
        """Remove every Gaussian."""
        self.n = 0
        self.rebuild_hash()

    def copy(self) -> GaussianStore:
        """A deep copy."""
        return self.subset(np.ones(self.n, dtype=bool))

    def _indices(self, mask: np.ndarray) -> np.ndarray:
        mask = np.asarray(mask)
        if mask.dtype == bool:
            if mask.shape != (self.n,):
                raise ValueError(f"mask: expected shape ({self.n},), got {mask.shape}")
            return np.flatnonzero(mask)
        return np.unique(mask.astype(np.int64))

    # ------------------------------------------------------------------ summaries
    def bounds(self, *, sigmas: float = 0.0) -> tuple[np.ndarray, np.ndarray] | None:
        """(min, max) corners of the centres, widened by ``sigmas`` standard deviations; None when empty."""
        if self.n == 0:
            return None
        if not sigmas:
            return column_minmax(self.mu)
        mu = self.mu.astype(np.float64)
        ext = sigmas * np.sqrt(np.maximum(self.cov[:, [0, 3, 5]].astype(np.float64), 0.0))
        return column_minmax(mu - ext)[0], column_minmax(mu + ext)[1]

    def bytes_per_gaussian(self) -> int:
        """Payload plus hash-link bytes of one Gaussian (derived precision cache: ``cache_bytes_per_gaussian``)."""
        per = sum(int(np.prod(s, dtype=np.int64)) * np.dtype(dt).itemsize for s, dt in FIELDS.values())
        return per + self._cell_of.itemsize + self._next.itemsize

    def cache_bytes_per_gaussian(self) -> int:
        """Bytes of the derived, unsaved per-Gaussian cache (inverse covariance, 6 f64)."""
        return int(self._prec[0].nbytes)

    def memory_bytes(self) -> int:
        """Bytes held by the live Gaussians, their precision cache and the hash table (capacity slack not counted)."""
        per = self.bytes_per_gaussian() + self.cache_bytes_per_gaussian()
        return self.n * per + self._keys.nbytes + self._heads.nbytes
