"""What the dense-box splat and the free-space update read of a Gaussian store, as protocols.

``GaussianStore`` provides both; so do the hierarchy's rows decoded from a compact submap, which carry only
these arrays (no hash table, no spare capacity).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

__all__ = ["FreeBetaRows", "SplatRows"]


class _Rows(Protocol):
    """``n`` Gaussians with their centres and covariances."""

    @property
    def n(self) -> int: ...

    @property
    def mu(self) -> np.ndarray:
        """(n, 3) centres."""
        ...

    @property
    def cov(self) -> np.ndarray:
        """(n, 6) covariance upper triangles."""
        ...

    @property
    def logodds(self) -> np.ndarray:
        """(n,) occupancy log-odds."""
        ...


class SplatRows(_Rows, Protocol):
    """The rows ``core.query.accumulate_box_sums`` splats into a box grid."""

    @property
    def prec(self) -> np.ndarray:
        """(n, 6) inverse covariance upper triangles."""
        ...

    @property
    def prob(self) -> np.ndarray:
        """(n, C) class distributions."""
        ...


class FreeBetaRows(_Rows, Protocol):
    """The rows ``core.freespace`` reads and updates in place (log-odds lowered, free counts raised)."""

    @property
    def free_count(self) -> np.ndarray:
        """(n,) free-ray counts."""
        ...
