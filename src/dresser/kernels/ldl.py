"""Kernel of :class:`dresser.deform.sparse_cholesky.PatternedLDL`: the solve with an L D L^T factorization for
several right-hand sides in one pass over L (qdldl's own solve takes one right-hand side at a time, so three
coordinates read L three times). Same operations in the same order as qdldl's solve, per column."""

from __future__ import annotations

import numpy as np

from . import njit


@njit
def ldl_solve(Lp, Li, Lx, Dinv, perm, B, X):
    """Solve A X = B where P A P^T = L D L^T (L unit lower triangular in CSC ``Lp, Li, Lx`` without its diagonal,
    ``Dinv`` = 1 / D, row i of P A P^T is row ``perm[i]`` of A); ``B``, ``X`` (n, r)."""
    n, r = B.shape
    y = np.empty((n, r))
    for i in range(n):
        for c in range(r):
            y[i, c] = B[perm[i], c]
    for j in range(n):  # L y = b
        for q in range(Lp[j], Lp[j + 1]):
            i = Li[q]
            v = Lx[q]
            for c in range(r):
                y[i, c] -= v * y[j, c]
    for j in range(n):
        for c in range(r):
            y[j, c] *= Dinv[j]
    for j in range(n - 1, -1, -1):  # L^T x = y
        for q in range(Lp[j], Lp[j + 1]):
            i = Li[q]
            v = Lx[q]
            for c in range(r):
                y[j, c] -= v * y[i, c]
    for i in range(n):
        for c in range(r):
            X[perm[i], c] = y[i, c]
