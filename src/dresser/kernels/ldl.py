"""Kernels of :class:`dresser.deform.sparse_cholesky.PatternedLDL`: the elimination tree and column counts of an
L D L^T factorization (once per pattern), its numbers (per matrix: the up-looking algorithm of QDLDL, Stellato et
al., OSQP's LDL^T), and the solve for several right-hand sides in one pass over L (qdldl's own solve takes one at a
time, so three coordinates read L three times). ``Ap, Ai, Ax``: the upper triangle, diagonal included, of the
permuted matrix P A P^T in compressed columns, row indices ascending within a column."""

from __future__ import annotations

import numpy as np

from . import njit


@njit
def etree(Ap, Ai):
    """The elimination tree (parent of every column, -1 at a root) and the count of nonzeros below the diagonal
    in every column of L."""
    n = Ap.size - 1
    work = np.zeros(n, np.int64)
    counts = np.zeros(n, np.int64)
    parent = np.full(n, -1, np.int64)
    for j in range(n):
        work[j] = j
        for p in range(Ap[j], Ap[j + 1]):
            i = Ai[p]
            while i < j and work[i] != j:
                if parent[i] == -1:
                    parent[i] = j
                counts[i] += 1
                work[i] = j
                i = parent[i]
    return parent, counts


@njit
def postorder(parent):
    """A postorder of the forest ``parent`` (children before their parent, every subtree contiguous), children in
    increasing order: order[i] is the node placed i-th."""
    n = parent.size
    head = np.full(n, -1, np.int64)
    nxt = np.full(n, -1, np.int64)
    for j in range(n - 1, -1, -1):  # children lists, increasing
        p = parent[j]
        if p != -1:
            nxt[j] = head[p]
            head[p] = j
    order = np.empty(n, np.int64)
    stack = np.empty(n, np.int64)
    k = 0
    for root in range(n):
        if parent[root] != -1:
            continue
        top = 0
        stack[0] = root
        while top >= 0:
            j = stack[top]
            c = head[j]
            if c == -1:
                top -= 1
                order[k] = j
                k += 1
            else:
                head[j] = nxt[c]
                top += 1
                stack[top] = c
    return order


@njit
def factor_rows(k0, k1, Ap, Ai, Ax, Lp, parent, Li, Lx, D, Dinv, next_free):
    """Rows k0..k1-1 of L (unit lower, CSC ``Lp, Li, Lx`` without the diagonal) and D of P A P^T (the up-looking
    algorithm, row by row); ``next_free[c]``: the next free slot of column c (Lp[c] before the first row). Rows of a
    subtree of a postordered elimination tree touch only that subtree's columns, so two disjoint subtrees can be
    factored side by side. Returns the number of nonpositive pivots (0 for a positive definite matrix)."""
    n = Ap.size - 1
    y = np.zeros(n)
    marked = np.zeros(n, np.bool_)
    pattern = np.empty(n, np.int64)
    stack = np.empty(n, np.int64)
    bad = 0
    for k in range(k0, k1):
        D[k] = 0.0
        m = 0
        for p in range(Ap[k], Ap[k + 1]):
            i = Ai[p]
            if i == k:
                D[k] = Ax[p]
                continue
            y[i] = Ax[p]
            if marked[i]:
                continue
            # the path from i up the elimination tree to row k's pattern so far, ancestors last
            top = 0
            while i != -1 and i < k and not marked[i]:
                marked[i] = True
                stack[top] = i
                top += 1
                i = parent[i]
            while top > 0:
                top -= 1
                pattern[m] = stack[top]
                m += 1
        # columns of L in topological order (descendants first): row k of L
        for q in range(m - 1, -1, -1):
            c = pattern[q]
            yc = y[c]
            for p in range(Lp[c], next_free[c]):
                y[Li[p]] -= Lx[p] * yc
            f = next_free[c]
            Li[f] = k
            Lx[f] = yc * Dinv[c]
            D[k] -= yc * Lx[f]
            next_free[c] += 1
            y[c] = 0.0
            marked[c] = False
        if not D[k] > 0.0:
            bad += 1
        Dinv[k] = 1.0 / D[k]
    return bad


@njit
def solve(Lp, Li, Lx, Dinv, perm, B, X):
    """Solve A X = B where P A P^T = L D L^T (row i of P A P^T is row ``perm[i]`` of A); ``B``, ``X`` (n, r)."""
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
