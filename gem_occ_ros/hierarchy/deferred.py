"""Re-segmentation computed off the integrating thread: taken on one observation, applied on a later one.

On a period observation the inputs of the segmentation are taken from the map (``resegment.segment_input``:
copies of what later observations change, references to what they only replace); a worker thread segments
them (``resegment.segment_from``, whose grid passes release the GIL) while the next observations integrate,
and the result is applied ``hierarchy.segment_lag`` observations later, or on the next period observation if
that comes first. Input and point of application are fixed by the sequence, so the map is the one that
computing the segmentation on the period observation and applying it at that later one gives, whatever the
thread's timing (the integrating thread waits for the result when it is not ready yet).
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor

from gem_occ_ros.hierarchy.segmentation import Segmentation

__all__ = ["PendingSegmentation"]

_lock = threading.Lock()
_worker: ThreadPoolExecutor | None = None


def _executor() -> ThreadPoolExecutor:
    """The one worker thread every memory's segmentations queue on (started on first use)."""
    global _worker
    with _lock:
        if _worker is None:
            _worker = ThreadPoolExecutor(max_workers=1, thread_name_prefix="gem_occ_segment")
        return _worker


class PendingSegmentation:
    """A segmentation of the map as it was on one observation, to apply on observation ``apply_at``.

    Args:
        compute: The segmentation of inputs already taken from the map (reads nothing the map changes).
        apply_at: The observation count on which the result is applied.
        background: Compute it on the worker thread (False: here and now).
    """

    def __init__(self, compute: Callable[[], Segmentation | None], *, apply_at: int, background: bool) -> None:
        self.apply_at = apply_at
        self._result: Segmentation | None = None
        self._future: Future[Segmentation | None] | None = None
        if background:
            self._future = _executor().submit(compute)
        else:
            self._result = compute()

    def result(self) -> Segmentation | None:
        """The segmentation (waits for the worker when it is not done; its error is raised here)."""
        if self._future is not None:
            self._result = self._future.result()
            self._future = None
        return self._result

    def __deepcopy__(self, memo: dict[int, object]) -> PendingSegmentation:
        # Copies of the memory (read views) share the job: its inputs and result are never changed in place.
        return self
