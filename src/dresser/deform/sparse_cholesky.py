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


class PatternedLDL:
    """Factorizations of symmetric positive definite matrices that share one sparsity pattern ``pattern (n, n)``:
    the symbolic analysis is done once, each :meth:`factor` redoes only the numbers.

    The garment's constrained step 2 refactors its matrix whenever contact rows join or leave the active set; every
    row it can ever activate is known at bind time, so the union of their patterns is fixed. qdldl (OSQP's LDL^T,
    wheels for every platform) refactors that way: on the 33k-vertex benchmark garment 0.025 s per update and 0.046 s
    for the first factorization, where cholespy takes 0.19 s for each (it analyses every time). Solves with several
    right-hand sides use qdldl's factors in a compiled kernel (:mod:`dresser.kernels.ldl`: 4.0 ms for three against
    8.1 ms for qdldl's three one-column solves on that garment, the same numbers bit for bit). Without qdldl, every
    factorization is a fresh :class:`Cholesky`.
    """

    def __init__(self, pattern):
        P = sp.csc_matrix(pattern)
        P.sum_duplicates()
        P.sort_indices()
        self.n = P.shape[0]
        self.indptr, self.indices = P.indptr.copy(), P.indices.copy()
        cols = np.repeat(np.arange(self.n), np.diff(self.indptr))
        self._keys = cols.astype(np.int64) * self.n + self.indices  # column-major order: sorted
        self._solver = None
        try:
            import qdldl  # noqa: F401 (only whether it is there)
        except ImportError:
            self.backend = "cholespy"
        else:
            self.backend = "qdldl"

    def positions(self, rows, cols):
        """Indices into the pattern's data of entries (rows, cols); -1 where an entry is not in the pattern."""
        key = np.asarray(cols, np.int64) * self.n + np.asarray(rows, np.int64)
        pos = np.minimum(np.searchsorted(self._keys, key), self._keys.size - 1)
        return np.where(self._keys[pos] == key, pos, -1)

    def matrix(self, data):
        return sp.csc_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))

    def factor(self, data):
        """Factor the matrix with these values (in the pattern's order); returns self."""
        A = self.matrix(np.asarray(data, np.float64))
        if self.backend == "qdldl":
            import qdldl

            if self._solver is None:
                self._solver = qdldl.Solver(A)
            else:
                self._solver.update(A)
            # the factors for the several-right-hand-side solve (a compiled kernel: one pass over L for x, y, z)
            L, D, perm = self._solver.factors()
            L = sp.csc_matrix(L)
            self._factors = (L.indptr.astype(np.int64), L.indices.astype(np.int64), np.asarray(L.data, np.float64),
                             1.0 / np.asarray(D, np.float64), np.asarray(perm, np.int64))
        else:
            self._solver = Cholesky(A)
        return self

    def solve(self, B):
        B = np.asarray(B, dtype=np.float64)
        if self.backend != "qdldl":
            return self._solver.solve(B)
        if B.ndim == 1:
            return self._solver.solve(B)
        from ..kernels.ldl import ldl_solve

        X = np.empty_like(B, order="C")
        ldl_solve(*self._factors, np.ascontiguousarray(B), X)
        return X
