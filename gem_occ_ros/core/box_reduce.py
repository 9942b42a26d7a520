"""Reduction of a box query's fine sub-cells into the coarse cells they divide (``core.query``)."""

from __future__ import annotations

import numba as nb
import numpy as np

from gem_occ_ros.labels import STATE_FREE, STATE_OCCUPIED, STATE_UNKNOWN

__all__ = ["reduce_sub_cells"]


@nb.njit(cache=True, parallel=True, nogil=True)
def reduce_sub_cells(
    state: np.ndarray, label: np.ndarray, p_occ: np.ndarray, lprob: np.ndarray, n0: int, n1: int, n2: int, sub: int,
    out_state: np.ndarray, out_label: np.ndarray, out_p: np.ndarray, out_lp: np.ndarray,
) -> None:  # fmt: skip
    """Each coarse cell of (n0, n1, n2) from its sub^3 fine cells (fine grid (n0 sub, n1 sub, n2 sub), flat
    order): OCCUPIED if any is, FREE if at least half are, else UNKNOWN; p_occ, label_prob (and the label, when
    occupied) of its most probable fine cell, the first in (x, y, z) sub-cell order among equals."""
    f1, f2 = n1 * sub, n2 * sub
    for i in nb.prange(n0):
        for j in range(n1):
            for k in range(n2):
                best = -1
                best_p = np.float32(0.0)
                occupied = False
                n_free = 0
                for a in range(sub):
                    for b in range(sub):
                        row = ((i * sub + a) * f1 + j * sub + b) * f2 + k * sub
                        for c in range(sub):
                            t = row + c
                            if best < 0 or p_occ[t] > best_p:
                                best, best_p = t, p_occ[t]
                            if state[t] == STATE_OCCUPIED:
                                occupied = True
                            elif state[t] == STATE_FREE:
                                n_free += 1
                out_p[i, j, k] = best_p
                out_lp[i, j, k] = lprob[best]
                if occupied:
                    out_state[i, j, k] = STATE_OCCUPIED
                    out_label[i, j, k] = label[best]
                else:
                    out_state[i, j, k] = STATE_FREE if 2 * n_free >= sub * sub * sub else STATE_UNKNOWN
                    out_label[i, j, k] = 0
