"""Bounding boxes of millions of points, fast.

``P.min(axis=0)`` on a C-ordered ``(n, 3)`` array reduces with a stride of three; :func:`box` reduces ``(n / w, 3 w)``
blocks first (contiguous rows, vectorized), then the ``w = 512`` partial results, which gives the same values (min and
max are exact in any order). Narrower blocks leave the per-row overhead of numpy's reduce visible; below 512 points
the plain reduction is used.

numpy only, no compiled twin (whole contiguous rows already run at numpy's vectorized speed); it lives among the
kernels because they use it (:func:`dresser.kernels.locate.grid_hints`) and kernels import nothing above them.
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
