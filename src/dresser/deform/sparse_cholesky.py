"""Sparse factorizations of symmetric positive definite systems: the cage systems and the garment's step 2.

:class:`Cholesky` factors one matrix once and solves many right-hand sides: cholespy (a self-contained
CHOLMOD-style supernodal solver with wheels for every platform; chosen over scipy's SuperLU and qdldl for its
speed, docs/design.md), scipy's ``splu`` where cholespy is not importable. :class:`PatternedLDL` refactors matrices
that share one sparsity pattern, redoing only the numbers.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..geometry.lookup import find_sorted


class Cholesky:
    """Factor a symmetric positive definite sparse matrix ``A (n, n)`` once; :meth:`solve` many times."""

    def __init__(self, A):
        A = sp.csc_matrix(A)
        self._matrix = A  # kept: a saved binding stores it and factors it again on loading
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
    row it can ever activate is known at bind time, so the union of their patterns is fixed. The analysis (on the
    first :meth:`factor`, or :meth:`analyse`): the fill-reducing ordering is qdldl's (OSQP's LDL^T, wheels for every
    platform; its approximate minimum degree ordering is the one thing used from it), then the elimination tree and
    the column counts of L (:mod:`dresser.kernels.ldl`). Each factorization is the numbers only, compiled (cholespy
    would redo the analysis every time); a solve for x, y and z reads L once (qdldl's own solve reads it once per
    column). The analysis is read-only once made, so one pattern serves factorizations in several threads. Without
    qdldl, every factorization is a fresh :class:`Cholesky`.
    """

    #: left out of a saved binding (:mod:`dresser.binding_file`): the lookup keys and the symbolic analysis follow
    #: from the pattern and the ordering (``_perm``), and are rebuilt from them on loading
    _unsaved = ("_keys", "_symbolic")

    def __init__(self, pattern):
        P = sp.csc_matrix(pattern)
        P.sum_duplicates()
        P.sort_indices()
        self.n = P.shape[0]
        self.indptr, self.indices = P.indptr.copy(), P.indices.copy()
        self._index = np.int32 if self.n < 2 ** 31 else np.int64
        self._perm = None  # the fill-reducing ordering, once analysed
        self._symbolic = None
        self._keys = self._lookup_keys()
        try:
            import qdldl  # noqa: F401 (only whether it is there)
        except ImportError:
            self.backend = "cholespy"
        else:
            self.backend = "qdldl"

    def _lookup_keys(self):
        cols = np.repeat(np.arange(self.n), np.diff(self.indptr))
        return cols.astype(np.int64) * self.n + self.indices  # column-major order: sorted

    def _rebuild_unsaved(self):
        from ..kernels import available

        self._keys = self._lookup_keys()
        self._symbolic = None
        if self._perm is not None and self.backend == "qdldl" and available():
            self._symbolic = self._symbolic_of(self._perm)

    def positions(self, rows, cols):
        """Indices into the pattern's data of entries (rows, cols); -1 where an entry is not in the pattern."""
        key = np.asarray(cols, np.int64) * self.n + np.asarray(rows, np.int64)
        pos, found = find_sorted(self._keys, key)
        return np.where(found, pos, -1)

    def matrix(self, data):
        return sp.csc_matrix((data, self.indices, self.indptr), shape=(self.n, self.n))

    def analyse(self, data):
        """The ordering (qdldl's, from a factorization of the matrix with these values, then a postorder of its
        elimination tree: the same fill, every subtree a contiguous range of rows), the permuted upper triangle's
        layout and where each of its entries comes from in the pattern's data, the elimination tree, the column
        counts, and a split of the rows for two threads (:meth:`factor`)."""
        from ..kernels import available

        if self._symbolic is not None or self.backend != "qdldl" or not available():
            return self
        import qdldl

        from ..kernels.ldl import etree, postorder

        perm = np.asarray(qdldl.Solver(self.matrix(np.asarray(data, np.float64))).factors()[2], np.int64)
        layout = self._layout(perm)
        self._perm = perm[postorder(etree(*layout[:2])[0])]
        self._symbolic = self._symbolic_of(self._perm)
        return self

    def _symbolic_of(self, perm):
        """The analysis for the (postordered) ordering ``perm (n,)``: the layout, the elimination tree, the column
        pointers of L and the two threads' split (see :meth:`analyse`)."""
        from ..kernels.ldl import etree

        Ap, Ai, source = self._layout(perm)
        parent, counts = etree(Ap, Ai)
        Lp = np.zeros(self.n + 1, np.int64)
        np.cumsum(counts, out=Lp[1:])
        return (Ap, Ai, source, Lp, parent, perm, _split(parent, counts))

    def _layout(self, perm):
        """The upper triangle of P A P^T (row i of it is row perm[i] of A): Ap, Ai and the pattern's data index of
        every entry."""
        inv = np.empty_like(perm)
        inv[perm] = np.arange(self.n)
        rows = inv[self.indices]
        cols = inv[np.repeat(np.arange(self.n), np.diff(self.indptr))]
        upper = np.flatnonzero(rows <= cols)
        source = upper[np.lexsort((rows[upper], cols[upper]))]
        Ai = np.ascontiguousarray(rows[source], self._index)
        Ap = np.zeros(self.n + 1, np.int64)
        np.cumsum(np.bincount(cols[source], minlength=self.n), out=Ap[1:])
        return Ap, Ai, source

    def factor(self, data):
        """The factorization of the matrix with these values (in the pattern's order): an object with ``solve``.

        With two cores, a subtree of the elimination tree holding about half of the work and the rows before it
        are factored side by side (they share no column), then the rows after them; the result does not depend on
        the split (every row's arithmetic is the same)."""
        data = np.asarray(data, np.float64)
        if self.backend != "qdldl":
            return Cholesky(self.matrix(data))
        from ..kernels import available

        if not available():  # qdldl's own factorization (its ordering and numbers; slower, one column per solve)
            return _QdldlFactor(self.matrix(data))
        from ..kernels.ldl import factor_rows
        from ..parallel import pool

        self.analyse(data)
        Ap, Ai, source, Lp, parent, perm, (lo, hi) = self._symbolic
        nnz = int(Lp[-1])
        Li, Lx = np.empty(nnz, self._index), np.empty(nnz)  # 32-bit rows where they fit: less memory to stream
        D, Dinv = np.empty(self.n), np.empty(self.n)
        Ax = np.ascontiguousarray(data[source])
        next_free = Lp[:-1].copy()
        args = (Ap, Ai, Ax, Lp, parent, Li, Lx, D, Dinv, next_free)
        p = pool()
        if p is not None and lo < hi:
            side = p.submit(factor_rows, lo, hi, *args)
            bad = factor_rows(0, lo, *args) + side.result()
        else:
            bad = factor_rows(0, hi, *args)
        bad += factor_rows(hi, self.n, *args)
        if bad:
            raise np.linalg.LinAlgError(f"the matrix is not positive definite ({bad} nonpositive pivots)")
        return _LDLFactor(Lp, Li, Lx, Dinv, perm)


def _split(parent, counts):
    """(lo, hi): rows lo..hi-1 are one subtree of the postordered elimination tree and rows 0..lo-1 precede it, the
    two about equal in work (a column of c nonzeros costs ~c^2), so they factor side by side; rows hi.. follow."""
    n = parent.size
    if n == 0:
        return 0, 0
    size = np.ones(n, np.int64)  # subtree sizes: children come before their parent
    for j in range(n):
        if parent[j] != -1:
            size[parent[j]] += size[j]
    work = np.zeros(n + 1)
    np.cumsum(counts.astype(np.float64) ** 2 + 1.0, out=work[1:])
    j = np.arange(n)
    lo = j - size + 1
    before, inside = work[lo], work[j + 1] - work[lo]
    best = int(np.argmax(np.minimum(before, inside)))
    return int(lo[best]), best + 1


class _QdldlFactor:
    """A qdldl factorization (no kernels here): solves one column at a time."""

    def __init__(self, A):
        import qdldl

        self._solver = qdldl.Solver(A)
        self._matrix = A  # kept: a saved binding stores it and factors it again on loading
        self.n = A.shape[0]

    def solve(self, B):
        B = np.asarray(B, dtype=np.float64)
        if B.ndim == 1:
            return self._solver.solve(B)
        return np.stack([self._solver.solve(np.ascontiguousarray(B[:, j])) for j in range(B.shape[1])], axis=1)


class _LDLFactor:
    """One numeric L D L^T factorization of a :class:`PatternedLDL` pattern."""

    def __init__(self, Lp, Li, Lx, Dinv, perm):
        self._factors = (Lp, Li, Lx, Dinv, perm)
        self.n = perm.size

    def solve(self, B):
        """Solve A X = B for ``B (n,)`` or ``(n, r)``."""
        from ..kernels.ldl import solve

        B = np.asarray(B, dtype=np.float64)
        vec = B.ndim == 1
        B2 = np.ascontiguousarray(B.reshape(self.n, -1))
        X = np.empty_like(B2)
        solve(*self._factors, B2, X)
        return X.reshape(-1) if vec else X
