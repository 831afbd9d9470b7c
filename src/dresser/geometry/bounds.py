"""Bounding boxes of millions of points, fast.

``P.min(axis=0)`` on a C-ordered ``(n, 3)`` array reduces with a stride of three and ran at 0.10 s for 3.2M points
here; reducing ``(n / 32, 96)`` blocks first (contiguous rows, vectorized) and then the 32 partial results takes
0.012 s and gives the same values (min and max are exact in any order).
"""

from __future__ import annotations

import numpy as np

_WIDE = 32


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
