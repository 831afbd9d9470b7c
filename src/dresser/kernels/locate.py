"""Kernels of point location in the hair cage (:func:`dresser.cage.build_cage.find_simplex`) and of the barycentric
embedding (:func:`dresser.cage.embed.embed`).

Hair points come strand by strand, so each point lies in or next to the tet of the point before it. The walk starts
there and steps through the face opposite the most negative barycentric coordinate until all four are >= -eps
(scipy's own tolerance, 100 machine epsilons): a few steps per point instead of Qhull's search from its start
simplex. A point the walk cannot place (outside the hull, a degenerate tet, more than ``max_steps`` steps) is left at
-1 for Qhull. The coordinates come from the same affine transforms (scipy's ``Delaunay.transform`` layout) with the
same arithmetic as the numpy embedding.
"""

from __future__ import annotations

import numpy as np

from . import available, njit
from .bounds import box

EPS = 100 * np.finfo(np.float64).eps


@njit
def walk(Q, lo, hi, transform, neighbors, eps, max_steps, glo, gsize, gdims, hint, out):
    """out[i] for points lo..hi-1: the simplex holding Q[i] (within eps), -1 where the walk gives up.

    A walk starts in the previous point's simplex when that point is within one grid cell, else in the simplex
    ``hint`` holds for the point's cell of the grid (``glo``, ``gsize``, ``gdims``) when it has one."""
    cur = 0
    b = np.empty(4)
    px, py, pz = np.inf, np.inf, np.inf
    for i in range(lo, hi):
        q0, q1, q2 = Q[i, 0], Q[i, 1], Q[i, 2]
        s = cur
        if abs(q0 - px) + abs(q1 - py) + abs(q2 - pz) > gsize:
            c0 = min(max(int((q0 - glo[0]) / gsize), 0), gdims[0] - 1)
            c1 = min(max(int((q1 - glo[1]) / gsize), 0), gdims[1] - 1)
            c2 = min(max(int((q2 - glo[2]) / gsize), 0), gdims[2] - 1)
            g = hint[(c0 * gdims[1] + c1) * gdims[2] + c2]
            if g >= 0:
                s = g
        px, py, pz = q0, q1, q2
        found = -1
        for _ in range(max_steps):
            if np.isnan(transform[s, 0, 0]):
                break
            d0, d1, d2 = q0 - transform[s, 3, 0], q1 - transform[s, 3, 1], q2 - transform[s, 3, 2]
            for r in range(3):
                b[r] = transform[s, r, 0] * d0 + transform[s, r, 1] * d1 + transform[s, r, 2] * d2
            b[3] = 1.0 - (b[0] + b[1] + b[2])
            j = 0
            for r in range(1, 4):
                if b[r] < b[j]:
                    j = r
            if b[j] >= -eps:
                found = s
                break
            nb = neighbors[s, j]
            if nb < 0:
                break
            s = nb
        out[i] = found
        if found >= 0:
            cur = found


def grid_hints(tri, Q, cells=32):
    """A coarse grid over the points' box and, per cell, the simplex holding its centre (-1 outside the hull):
    (origin (3,), cell size, dims (3,), hints (prod(dims),))."""
    lo, hi = box(Q)
    size = float((hi - lo).max()) / cells
    if not size > 0:
        size = 1.0
    dims = np.maximum(np.ceil((hi - lo) / size).astype(np.int64), 1)
    axes = [lo[d] + (np.arange(dims[d]) + 0.5) * size for d in range(3)]
    centres = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    return (np.ascontiguousarray(lo, np.float64), size, dims, np.ascontiguousarray(tri.find_simplex(centres), np.int64))


@njit
def barycentric_rows(Q, lo, hi, simplex, transform, simplices, B, cols):
    """B[i] = barycentric coordinates of Q[i] in simplex[i] (the transform's), cols[i] = its vertices, i in lo..hi-1."""
    for i in range(lo, hi):
        s = simplex[i]
        d0, d1, d2 = Q[i, 0] - transform[s, 3, 0], Q[i, 1] - transform[s, 3, 1], Q[i, 2] - transform[s, 3, 2]
        for r in range(3):
            B[i, r] = transform[s, r, 0] * d0 + transform[s, r, 1] * d1 + transform[s, r, 2] * d2
        B[i, 3] = 1.0 - (B[i, 0] + B[i, 1] + B[i, 2])
        for r in range(4):
            cols[i, r] = simplices[s, r]


if not available():
    walk = None  # find_simplex and embed keep Qhull's location and numpy's products
    barycentric_rows = None


@njit
def _column_extremes(P, lo, v, ny, zmin, zmax):
    for i in range(P.shape[0]):
        ix = np.int64(np.floor((P[i, 0] - lo[0]) / v))
        iy = np.int64(np.floor((P[i, 1] - lo[1]) / v))
        iz = np.int64(np.floor((P[i, 2] - lo[2]) / v))
        c = ix * ny + iy
        if iz < zmin[c]:
            zmin[c] = iz
        if iz > zmax[c]:
            zmax[c] = iz


def column_extremes(P, lo, hi, v):
    """Voxels of size ``v`` from ``lo``: (ny, lowest and highest occupied voxel of every vertical column
    ``ix * ny + iy``, -1 / int64 max where empty), as ``np.floor((P - lo) / v)`` gives them, in one pass."""
    n = np.floor((hi - lo) / v).astype(np.int64) + 1
    ny = int(n[1])
    zmin = np.full(int(n[0]) * ny, np.iinfo(np.int64).max)
    zmax = np.full(int(n[0]) * ny, -1, np.int64)
    _column_extremes(np.ascontiguousarray(P, np.float64), np.ascontiguousarray(lo, np.float64), float(v), ny, zmin,
                     zmax)
    return ny, zmin, zmax


if not available():
    column_extremes = None


@njit
def _inside_planes(Q, eq, tol, out):
    for i in range(Q.shape[0]):
        x, y, z = Q[i, 0], Q[i, 1], Q[i, 2]
        ok = True
        for f in range(eq.shape[0]):
            if x * eq[f, 0] + y * eq[f, 1] + z * eq[f, 2] + eq[f, 3] > tol:
                ok = False
                break
        out[i] = ok


def inside_planes(Q, eq, tol):
    """(q,) bool: ``max_f (Q[i] . eq[f, :3] + eq[f, 3]) <= tol`` (inside a convex hull by its facet planes), one
    pass per point that stops at the first plane it lies beyond, without a (q, f) product."""
    out = np.empty(Q.shape[0], bool)
    _inside_planes(np.ascontiguousarray(Q, np.float64), np.ascontiguousarray(eq, np.float64), float(tol), out)
    return out


if not available():
    inside_planes = None


@njit
def _rows_times(indptr, indices, data, X, lo, hi, out):
    for i in range(lo, hi):
        a0 = a1 = a2 = 0.0
        for s in range(indptr[i], indptr[i + 1]):
            w = data[s]
            c = indices[s]
            a0 += w * X[c, 0]
            a1 += w * X[c, 1]
            a2 += w * X[c, 2]
        out[i, 0], out[i, 1], out[i, 2] = a0, a1, a2


def read_back(W, X):
    """``W @ X`` for the barycentric weights ``W (q, n)`` (CSR) and cage positions ``X (n, 3)``: the same sums in
    the same order as scipy's product, in fixed blocks of rows on the shared pool."""
    from ..parallel import for_blocks

    X = np.ascontiguousarray(X, np.float64)
    if _rows_times is None or X.shape[1] != 3:
        return W @ X
    q = W.shape[0]
    out = np.empty((q, 3))
    for_blocks(lambda i: _rows_times(W.indptr, W.indices, W.data, X, i, min(i + (1 << 18), q), out),
               range(0, q, 1 << 18))
    return out


if not available():
    _rows_times = None
