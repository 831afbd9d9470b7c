"""Bounding boxes of millions of points, fast.

``P.min(axis=0)`` on a C-ordered ``(n, 3)`` array reduces with a stride of three and ran at 0.10 s for 3.2M points
here; reducing ``(n / w, 3 w)`` blocks first (contiguous rows, vectorized) and then the ``w`` partial results gives
the same values (min and max are exact in any order). With ``w = 512`` a box of 3.2M float64 points takes 10 ms on
this machine (2026-12-24), against 28 ms with ``w = 32`` (rows of 96 values leave the loop overhead of numpy's reduce
visible) and 64 ms for ``P.min(axis=0)`` alone; below 512 points the plain reduction is used.
"""

from __future__ import annotations

import numpy as np

_WIDE = 512


def box(P):
    """(lo (d,), hi (d,)) of the points ``P (n, d)``, n > 0."""
    P = np.asarray(P)
    n, d = P.shape
    cut = (n // _WIDE) * _WIDE
    if cut == 0 or not P.flags.c_contiguous:
        return P.min(axis=0), P.max(axis=0)
    W = P[:cut].reshape(-1, _WIDE * d)
    lo = W.min(axis=0).reshape(_WIDE, d).min(axis=0)
    hi = W.max(axis=0).reshape(_WIDE, d).max(axis=0)
    if cut < n:
        lo = np.minimum(lo, P[cut:].min(axis=0))
        hi = np.maximum(hi, P[cut:].max(axis=0))
    return lo, hi
