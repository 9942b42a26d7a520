"""How many threads the numba kernels use, set for the thread that calls them.

numba keeps the thread count per calling thread: a count set in the thread that built a ``Mapper`` does not
reach a worker or a service thread that calls it later. So the Mapper sets it on every call that runs kernels,
in the thread making the call.
"""

from __future__ import annotations

import numba as nb

__all__ = ["max_kernel_threads", "set_kernel_threads"]


def max_kernel_threads() -> int:
    """The most threads a kernel can use in this process (``NUMBA_NUM_THREADS``, the cores by default)."""
    n: int = nb.config.NUMBA_NUM_THREADS  # type: ignore[attr-defined]  # numba.config sets it at runtime
    return n


def set_kernel_threads(n: int) -> int:
    """Let the kernels called from this thread use ``n`` threads, clamped to 1 .. :func:`max_kernel_threads`.

    Returns:
        The count applied.
    """
    applied = max(1, min(int(n), max_kernel_threads()))
    if nb.get_num_threads() != applied:
        nb.set_num_threads(applied)
    return applied
