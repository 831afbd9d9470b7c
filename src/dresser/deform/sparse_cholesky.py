"""Sparse Cholesky factorization for the cage systems.

cholespy (a self-contained CHOLMOD-style supernodal solver with wheels for every platform) factors a
23k-vertex cage Laplacian in ~1.5 s where scipy's SuperLU takes ~4.6 s and qdldl ~4.4 s (measured here,
see docs/design.md); solves with 3 right-hand sides take ~12 ms. scipy's ``splu`` is the fallback when
cholespy is not importable.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp


class Cholesky:
    """Factor a symmetric positive definite sparse matrix ``A (n, n)`` once; :meth:`solve` many times."""

    def __init__(self, A):
        A = sp.csc_matrix(A)
        self.n = A.shape[0]
        self.backend = None
        try:
            from cholespy import CholeskySolverD, MatrixType
        except ImportError:  # the wheel is a core dependency; fall back for unusual platforms
            from scipy.sparse.linalg import splu

            self._lu = splu(A)
            self.backend = "scipy.splu"
        else:
            C = A.tocoo()
            self._chol = CholeskySolverD(self.n, C.row.astype(np.int32), C.col.astype(np.int32),
                                         C.data.astype(np.float64), MatrixType.COO)
            self.backend = "cholespy"

    def solve(self, B):
        """Solve A X = B for ``B (n,)`` or ``(n, r)``."""
        B = np.asarray(B, dtype=np.float64)
        vec = B.ndim == 1
        B2 = np.ascontiguousarray(B.reshape(self.n, -1))
        if self.backend == "cholespy":
            X = np.zeros_like(B2)
            self._chol.solve(B2, X)
        else:
            X = self._lu.solve(B2)
        return X.reshape(-1) if vec else X
