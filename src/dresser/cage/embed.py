"""Barycentric embedding of points in a cage."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..errors import ValidationError
from ..parallel import for_blocks
from .build_cage import find_simplex

_CHUNK = 1 << 15


def locate(cage, Q, simplex=None):
    """Kept tet of every point ``Q (q, 3)``: (q,) int64.

    Points located in a tet the cage repair removed go to the neighbouring kept tet in which their
    barycentric coordinates are least negative (the count is reported as ``reassigned``).
    """
    Q = np.asarray(Q, np.float64)
    s = find_simplex(cage.tri, Q) if simplex is None else simplex
    if (s < 0).any():
        bad = int(np.flatnonzero(s < 0)[0])
        raise ValidationError(f"{int((s < 0).sum())} points lie outside the cage, e.g. point {bad} at "
                              f"{Q[bad].tolist()}")
    t = cage.tet_of_simplex[s]
    lost = np.flatnonzero(t < 0)
    for i in lost:
        best, best_val = -1, -np.inf
        for nb in cage.tri.neighbors[s[i]]:
            if nb < 0 or cage.tet_of_simplex[nb] < 0:
                continue
            k = cage.tet_of_simplex[nb]
            b = barycentric(cage.X, cage.T[k:k + 1], Q[i:i + 1])[0]
            if b.min() > best_val:
                best, best_val = k, b.min()
        if best < 0:
            raise ValidationError(f"point {i} lies in a removed cage tet with no kept neighbour")
        t[i] = best
    return t, int(lost.size)


def barycentric(X, T, Q):
    """(q, 4) barycentric coordinates of ``Q (q, 3)`` in tets ``T (q, 4)`` over ``X (n, 3)``."""
    P = X[T]
    D = np.stack([P[:, 1] - P[:, 0], P[:, 2] - P[:, 0], P[:, 3] - P[:, 0]], axis=2)
    b = np.linalg.solve(D, (Q - P[:, 0])[:, :, None])[:, :, 0]
    return np.concatenate([1.0 - b.sum(axis=1, keepdims=True), b], axis=1)


def embed(cage, Q, simplex=None):
    """Sparse barycentric weights of points in the cage.

    ``simplex``: the Delaunay simplex of every point when already known (``cage.point_simplex`` for the points the
    cage was built around); located here otherwise.

    Returns
    -------
    W : (q, n) scipy.sparse.csr_matrix
        ``W @ cage.X`` reproduces ``Q``; ``W @ X`` moves the points with a deformed cage ``X (n, 3)``.
    tets : (q,) int64
    reassigned : int
        Points moved out of removed sliver tets (their weights may be slightly negative).
    """
    Q = np.asarray(Q, np.float64)
    simplex = find_simplex(cage.tri, Q) if simplex is None else np.asarray(simplex, np.int64)
    tets, reassigned = locate(cage, Q, simplex)
    # Qhull's affine transforms give the coordinates in one batched product; points moved out of removed
    # slivers are computed in their new tet
    # in chunks that stay in the cache (the gathered transforms of all points would be 96 bytes a point)
    transform = cage.tri.transform
    simplices = cage.tri.simplices
    q = Q.shape[0]
    B = np.empty((q, 4))
    # 32-bit indices when they fit (given 64-bit ones, scipy would check them all and downcast)
    index = np.int32 if max(cage.X.shape[0], 4 * q + 1) < 2 ** 31 else np.int64
    cols = np.empty((q, 4), index)

    from ..kernels import locate as kl

    if kl.barycentric_rows is not None:
        # compiled: one pass per point, no gathered transforms (dresser.kernels.locate)
        Qc = np.ascontiguousarray(Q)
        Tr_all = np.ascontiguousarray(transform, np.float64)
        S_all = np.ascontiguousarray(simplices)
        sim = np.ascontiguousarray(simplex, np.int64)

        def chunk(i):
            kl.barycentric_rows(Qc, i, min(i + _CHUNK, q), sim, Tr_all, S_all, B, cols)
    else:
        chunk = _numpy_chunk(Q, simplex, transform, simplices, B, cols)
    for_blocks(chunk, range(0, q, _CHUNK))
    moved = cage.tet_of_simplex[simplex] < 0
    if moved.any():
        B[moved] = barycentric(cage.X, cage.T[tets[moved]], Q[moved])
        cols[moved] = cage.T[tets[moved]]
    # four entries per row in the tet's vertex order: the CSR arrays directly (a COO conversion would sort the 4q
    # entries; W is only ever multiplied, for which column order within a row does not matter)
    W = sp.csr_matrix((B.ravel(), cols.ravel(), np.arange(0, 4 * q + 1, 4, dtype=index)), shape=(q, cage.X.shape[0]))
    return W, tets, reassigned


def _numpy_chunk(Q, simplex, transform, simplices, B, cols):
    """The numpy form of the embedding of points ``i .. i + _CHUNK``."""

    def chunk(i):
        s = simplex[i:i + _CHUNK]
        Tr = transform[s]
        b3 = np.einsum("qij,qj->qi", Tr[:, :3, :], Q[i:i + _CHUNK] - Tr[:, 3, :])
        B[i:i + _CHUNK, :3] = b3
        B[i:i + _CHUNK, 3] = 1.0 - b3.sum(axis=1)
        cols[i:i + _CHUNK] = simplices[s]

    return chunk
