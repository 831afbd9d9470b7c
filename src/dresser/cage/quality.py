"""Tetrahedron measures (signed volumes, a normalized quality) and vertex neighbourhoods."""

from __future__ import annotations

import numpy as np


def tet_volumes(X, T):
    """(t,) float64 signed volumes of tets ``T (t, 4)`` over vertices ``X (n, 3)`` (positive: right-handed)."""
    P = X[T]
    a, b, c = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0], P[:, 3] - P[:, 0]
    return np.einsum("ij,ij->i", np.cross(a, b), c) / 6.0


def mean_ratio(X, T):
    """(t,) float64 mean-ratio quality ``12 (3|V|)^(2/3) / sum(edge lengths^2)``: 1 for a regular tet, 0 flat.

    >>> import numpy as np
    >>> X = np.array([[1., 1, 1], [1, -1, -1], [-1, 1, -1], [-1, -1, 1]])
    >>> round(float(mean_ratio(X, np.array([[0, 1, 2, 3]]))[0]), 12)
    1.0
    """
    P = X[T]
    l2 = np.zeros(T.shape[0])
    for i, j in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3)):
        d = P[:, i] - P[:, j]
        l2 += np.einsum("ij,ij->i", d, d)
    vol = np.abs(tet_volumes(X, T))
    with np.errstate(divide="ignore", invalid="ignore"):
        q = 12.0 * np.cbrt(3.0 * vol) ** 2 / l2
    return np.nan_to_num(q)


def grow_rings(T, mark, rings):
    """(n,) bool: the marked vertices ``mark (n,)`` and every vertex within ``rings`` tet-edge steps of them."""
    mark = np.asarray(mark, bool).copy()
    for _ in range(rings):
        # one step: every vertex of a tet that has a marked vertex (no adjacency matrix needed)
        mark[T[mark[T].any(axis=1)].ravel()] = True
    return mark
