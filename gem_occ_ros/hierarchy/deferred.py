"""Work of the hierarchical memory computed off the integrating thread, from inputs taken on one observation
and used on a fixed later point of the sequence.

- A **re-segmentation** reads the map on a period observation (``resegment.segment_input``: copies of what
  later observations change, references to what they only replace); a worker thread segments it
  (``resegment.segment_from``, whose grid passes release the GIL) while the next observations integrate,
  and it is applied ``hierarchy.segment_lag`` observations later (:class:`PendingSegmentation`).
- A **submap leaving the cache** is taken out of it at the start of an observation; its merge / prune and
  encoding (``paging.compact_leaving``, on its own copy of the rows) run on another worker thread while that
  observation is lifted and fused, and the result is stored before the observation's hierarchy step, or as
  soon as the observation's evidence falls in the submap.

Inputs and points of use are fixed by the sequence, so the map is the one computing the work on the spot
gives, whatever the threads' timing: the integrating thread waits for a result not ready yet.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass
from typing import Generic, TypeVar

import numpy as np

from gem_occ_ros.hierarchy.compact import CompactGaussians
from gem_occ_ros.hierarchy.segmentation import Segmentation
from gem_occ_ros.kernel_threads import set_kernel_threads

__all__ = ["Compacted", "Deferred", "Leaving", "PendingSegmentation", "wait_idle", "worker_cpu_ms"]

T = TypeVar("T")

_lock = threading.Lock()
_workers: dict[str, ThreadPoolExecutor] = {}
_cpu_s: dict[str, float] = {}


def _executor(pool: str) -> ThreadPoolExecutor:
    """The one worker thread of ``pool`` (started on first use); every memory's jobs of a kind queue on it."""
    with _lock:
        if pool not in _workers:
            _workers[pool] = ThreadPoolExecutor(max_workers=1, thread_name_prefix=f"gem_occ_{pool}")
        return _workers[pool]


def _with_threads(fn: Callable[[], T], threads: int, pool: str) -> T:
    # numba's thread count belongs to the calling thread: the job's kernels use the count given.
    set_kernel_threads(threads)
    t = time.thread_time()
    try:
        return fn()
    finally:
        with _lock:
            _cpu_s[pool] = _cpu_s.get(pool, 0.0) + time.thread_time() - t


def wait_idle() -> None:
    """Wait until every worker has finished the jobs submitted so far (a benchmark times another memory
    between two observations without this one's workers on the cores)."""
    with _lock:
        pools = list(_workers.values())
    for pool in pools:
        pool.submit(lambda: None).result()


def worker_cpu_ms() -> dict[str, float]:
    """CPU time (ms) the workers' jobs took so far in this process, by pool (``segment``, ``compact``)."""
    with _lock:
        return {k: 1e3 * v for k, v in _cpu_s.items()}


class Deferred(Generic[T]):
    """The result of ``compute``, computed on the worker thread of ``pool`` (or here and now).

    Args:
        compute: A job that reads nothing the map changes.
        pool: Worker thread name (jobs of one pool run one after the other).
        background: Compute it on that thread (False: here and now).
        threads: Kernel threads the job's kernels use.
    """

    def __init__(self, compute: Callable[[], T], *, pool: str, background: bool, threads: int = 1) -> None:
        self._future: Future[T] | None = None
        if background:
            self._future = _executor(pool).submit(_with_threads, compute, threads, pool)
        else:
            self._result = compute()

    def result(self) -> T:
        """The result (waits for the worker when it is not done; its error is raised here)."""
        if self._future is not None:
            self._result = self._future.result()
            self._future = None
        return self._result


class PendingSegmentation:
    """A segmentation of the map as it was on one observation, to apply on observation ``apply_at``.

    Args:
        job: The segmentation of inputs already taken from the map.
        apply_at: The observation count from which the result is applied.
    """

    def __init__(self, job: Deferred[Segmentation | None], *, apply_at: int) -> None:
        self.job = job
        self.apply_at = apply_at

    def result(self) -> Segmentation | None:
        """The segmentation (waits for the worker when it is not done)."""
        return self.job.result()

    def __deepcopy__(self, memo: dict[int, object]) -> PendingSegmentation:
        # Copies of the memory (read views) share the job: its inputs and result are never changed in place.
        return self


@dataclass
class Compacted:
    """A leaving submap's Gaussians as they are stored (``paging.compact_leaving``).

    Attributes:
        gaussians: Compact Gaussians.
        lo: (3,) its bounds grown by theirs (m).
        hi: (3,) upper corner.
        compacted_stamp: Newest stamp the compaction visited.
        wall_ijk: (W, 3) free-voxel indices of its wall evidence.
    """

    gaussians: CompactGaussians
    lo: np.ndarray
    hi: np.ndarray
    compacted_stamp: float
    wall_ijk: np.ndarray


@dataclass
class Leaving:
    """Submaps taken out of the cache on observation ``left_at`` whose compaction is under way (in order)."""

    jobs: list[tuple[int, Deferred[Compacted]]]
    left_at: int

    @property
    def ids(self) -> set[int]:
        return {sid for sid, _ in self.jobs}
