"""Kernel of :func:`dresser.geometry.intersections.mesh_crossings`: every edge-triangle crossing between two
triangle meshes A and B, or of one mesh with itself, in one pass.

Broad phase: a uniform grid over A's triangles (cell size about the larger mesh's mean triangle extent; the cells a
box covers are listed as (cell, triangle) entries sorted by cell). Every triangle of B visits the cells its box
covers; a pair is taken in one cell only, the one holding the lower corner of the two boxes' overlap, so each pair is
tested once. Triangles whose box covers more than ``BIG`` cells (a few large faces beside many small ones) are kept
out of the grid and tested against every triangle of the other side by their boxes alone. Boxes are grown by
``tol`` on every side, as the numpy version's overlap test allows.

Narrow phase, per pair, the same predicates as the numpy version (same formulas in the same order of operations):
pairs of one mesh sharing an edge are skipped; a pair whose triangles lie on one side of the other's plane cannot
meet (shared corners count as on both sides); otherwise every edge of each triangle (only the edge opposite a
shared corner) is tested against the other triangle with orientation predicates.
"""

from __future__ import annotations

import numpy as np

from . import njit
from .segments import grid_entries

BIG = 64
CELL = 1.0


@njit
def _orient(a0, a1, a2, b0, b1, b2, c0, c1, c2, d0, d1, d2):
    """6 x the signed volume of (a, b, c, d), as ``einsum(a - d, cross(b - d, c - d))``."""
    u0, u1, u2 = a0 - d0, a1 - d1, a2 - d2
    v0, v1, v2 = b0 - d0, b1 - d1, b2 - d2
    w0, w1, w2 = c0 - d0, c1 - d1, c2 - d2
    x0 = v1 * w2 - v2 * w1
    x1 = v2 * w0 - v0 * w2
    x2 = v0 * w1 - v1 * w0
    return u0 * x0 + u1 * x1 + u2 * x2


@njit
def _sign(x, tol):
    if x > tol:
        return 1
    if x < -tol:
        return -1
    return 0


@njit
def _segment_hit(P1, t1, k1, k2, P2, t2):
    """Does the segment from corner k1 to corner k2 of triangle t1 of P1 cross triangle t2 of P2, and where: the
    numpy version's segment_crosses_triangle for one segment (returns (hit, t))."""
    p0, p1, p2 = P1[t1, k1, 0], P1[t1, k1, 1], P1[t1, k1, 2]
    q0, q1, q2 = P1[t1, k2, 0], P1[t1, k2, 1], P1[t1, k2, 2]
    a0, a1, a2 = P2[t2, 0, 0], P2[t2, 0, 1], P2[t2, 0, 2]
    b0, b1, b2 = P2[t2, 1, 0], P2[t2, 1, 1], P2[t2, 1, 2]
    c0, c1, c2 = P2[t2, 2, 0], P2[t2, 2, 1], P2[t2, 2, 2]
    L = max(max(max(abs(q0 - p0), abs(q1 - p1)), abs(q2 - p2)), max(max(abs(b0 - a0), abs(b1 - a1)), abs(b2 - a2)))
    L = max(L, max(max(max(abs(c0 - a0), abs(c1 - a1)), abs(c2 - a2)),
                   max(max(abs(p0 - a0), abs(p1 - a1)), abs(p2 - a2))))
    tol = 1e-12 * L ** 3
    s1 = _orient(a0, a1, a2, b0, b1, b2, c0, c1, c2, p0, p1, p2)
    s2 = _orient(a0, a1, a2, b0, b1, b2, c0, c1, c2, q0, q1, q2)
    if _sign(s1, tol) * _sign(s2, tol) >= 0:
        return False, 0.0
    o1 = _sign(_orient(p0, p1, p2, q0, q1, q2, a0, a1, a2, b0, b1, b2), tol)
    o2 = _sign(_orient(p0, p1, p2, q0, q1, q2, b0, b1, b2, c0, c1, c2), tol)
    o3 = _sign(_orient(p0, p1, p2, q0, q1, q2, c0, c1, c2, a0, a1, a2), tol)
    through = (o1 >= 0 and o2 >= 0 and o3 >= 0) or (o1 <= 0 and o2 <= 0 and o3 <= 0)
    if not through or (o1 == 0 and o2 == 0 and o3 == 0):
        return False, 0.0
    return True, s1 / (s1 - s2)


@njit
def _separated(N, off, tol, t, P, u, shared):
    """Triangle u of P strictly on one side of the plane N[t] . x = off[t]; corners in the bit mask ``shared``
    count as on both sides."""
    pos = True
    neg = True
    for k in range(3):
        s = N[t, 0] * P[u, k, 0] + N[t, 1] * P[u, k, 1] + N[t, 2] * P[u, k, 2] - off[t]
        if not (shared >> k) & 1:
            if not s > tol[t]:
                pos = False
            if not s < -tol[t]:
                neg = False
    return pos or neg


@njit
def _boxes(P, tol, lo, hi):
    """Boxes of the triangles P grown by ``tol``; returns the triangles' mean largest extent."""
    e = 0.0
    for t in range(P.shape[0]):
        m = 0.0
        for d in range(3):
            a = min(min(P[t, 0, d], P[t, 1, d]), P[t, 2, d])
            b = max(max(P[t, 0, d], P[t, 1, d]), P[t, 2, d])
            lo[t, d] = a - tol
            hi[t, d] = b + tol
            m = max(m, b - a)
        e += m
    return e / max(P.shape[0], 1)


@njit
def _cell(x, origin, h, n):
    return min(max(int(np.floor((x - origin) / h)), 0), n - 1)


@njit
def _cells(lo, hi, origin, h, dims):
    """The cell range (x0, y0, z0, x1, y1, z1) a box covers."""
    return (_cell(lo[0], origin[0], h, dims[0]), _cell(lo[1], origin[1], h, dims[1]),
            _cell(lo[2], origin[2], h, dims[2]), _cell(hi[0], origin[0], h, dims[0]),
            _cell(hi[1], origin[1], h, dims[1]), _cell(hi[2], origin[2], h, dims[2]))


@njit
def _test_pair(i, j, PA, PB, FA, FB, same, NA, offA, tolA, NB, offB, tolB, out):
    """Narrow phase of pair (i of A, j of B): hits recorded in ``out`` (see :func:`_record`), A's edges through
    B's triangle as side 0, B's edges through A's triangle as side 1."""
    shared_i = 0  # bit masks of the corners each triangle shares with the other
    shared_j = 0
    n_shared = 0
    if same:
        for a in range(3):
            for b in range(3):
                if FA[i, a] == FB[j, b]:
                    shared_i |= 1 << a
                    shared_j |= 1 << b
        n_shared = (shared_i & 1) + ((shared_i >> 1) & 1) + ((shared_i >> 2) & 1)
        if n_shared >= 2:
            return
    if _separated(NA, offA, tolA, i, PB, j, shared_j):
        return
    if _separated(NB, offB, tolB, j, PA, i, shared_i):
        return
    _edges_through(PA, FA, i, PB, j, shared_i, n_shared, 0, out)
    _edges_through(PB, FB, j, PA, i, shared_j, n_shared, 1, out)


@njit
def _edges_through(P1, F1, t1, P2, t2, shared, n_shared, side, out):
    """The edges of triangle t1 of P1 through triangle t2 of P2 (only the edge opposite a shared corner)."""
    for k in range(3):
        k2 = (k + 1) % 3
        if n_shared == 1 and ((shared >> k) & 1 or (shared >> k2) & 1):
            continue  # a shared corner: only the edge opposite it can pass through the other triangle
        c0, c1 = (k, k2) if F1[t1, k] < F1[t1, k2] else (k2, k)  # from the smaller vertex: one t per edge
        hit, t = _segment_hit(P1, t1, c0, c1, P2, t2)
        if hit:
            _record(out, side, F1[t1, c0], F1[t1, c1], t2, t)


@njit
def _record(out, side, a, b, tri, t):
    """One hit into ``out`` = (count (1,), ints (cap, 4): side, edge start, edge end, triangle; t (cap,)): stored
    while there is room, always counted (the caller retries with room for all)."""
    count, ints, ts = out
    n = count[0]
    if n < ts.size:
        ints[n, 0] = side
        ints[n, 1] = a
        ints[n, 2] = b
        ints[n, 3] = tri
        ts[n] = t
    count[0] = n + 1


@njit
def crossings(PA, FA, PB, FB, same, query, NA, offA, tolA, NB, offB, tolB, box_tol, ints, ts, cell=CELL):
    """Every crossing between A and B (``same``: B is A, each unordered pair once). ``query`` (nb,) bool: the
    triangles of B whose pairs are tested (for one mesh, a pair with both triangles in the query once). The hits go
    to ``ints`` (cap, 4: side (0: an edge of A through a triangle of B, 1: the reverse), edge start, edge end,
    triangle) and ``ts`` (cap,); returns their number (more than cap: call again with room for all)."""
    na, nb = PA.shape[0], PB.shape[0]
    loA = np.empty((na, 3))
    hiA = np.empty((na, 3))
    loB = np.empty((nb, 3))
    hiB = np.empty((nb, 3))
    ext = max(_boxes(PA, box_tol, loA, hiA), _boxes(PB, box_tol, loB, hiB))
    origin = np.empty(3)
    top = np.empty(3)
    for d in range(3):
        origin[d] = min(loA[:, d].min(), loB[:, d].min())
        top[d] = max(hiA[:, d].max(), hiB[:, d].max())
    span = max(max(top[0] - origin[0], top[1] - origin[1]), top[2] - origin[2])
    h = max(cell * ext, span / 1024.0, 1e-300)
    dims = np.empty(3, np.int64)
    for d in range(3):
        dims[d] = max(int(np.floor((top[d] - origin[d]) / h)) + 1, 1)
    keys, tris, big_a = grid_entries(loA, hiA, origin, h, dims)  # A's grid, big triangles apart
    out = (np.zeros(1, np.int64), ints, ts)
    cand = np.empty(na, np.int64)  # the partners of one query triangle (one call site of the narrow phase)
    for j in range(nb):
        if not query[j]:
            continue
        nc = 0
        x0, y0, z0, x1, y1, z1 = _cells(loB[j], hiB[j], origin, h, dims)
        c = (x1 - x0 + 1) * (y1 - y0 + 1) * (z1 - z0 + 1)
        if c > BIG:  # a big query triangle: every triangle of A by its box
            for i in range(na):
                cand[nc] = i
                nc += 1
        else:
            for z in range(z0, z1 + 1):
                for y in range(y0, y1 + 1):
                    for x in range(x0, x1 + 1):
                        key = x + dims[0] * (y + dims[1] * z)
                        s = np.searchsorted(keys, key)
                        while s < keys.size and keys[s] == key:
                            i = tris[s]
                            s += 1
                            # the pair once: in the cell of the lower corner of the boxes' overlap
                            if (_cell(max(loA[i, 0], loB[j, 0]), origin[0], h, dims[0]) == x
                                    and _cell(max(loA[i, 1], loB[j, 1]), origin[1], h, dims[1]) == y
                                    and _cell(max(loA[i, 2], loB[j, 2]), origin[2], h, dims[2]) == z):
                                cand[nc] = i
                                nc += 1
            for i in big_a:
                cand[nc] = i
                nc += 1
        for q in range(nc):
            i = cand[q]
            if _wanted(i, j, same, query) and _overlap(loA[i], hiA[i], loB[j], hiB[j]):
                _test_pair(i, j, PA, PB, FA, FB, same, NA, offA, tolA, NB, offB, tolB, out)
    return out[0][0]


@njit
def _wanted(i, j, same, query):
    """Pair (i, j) of one mesh: once, a triangle never with itself (i < j when both are queried)."""
    if not same:
        return True
    if i == j:
        return False
    return not query[i] or i < j


@njit
def _overlap(lo1, hi1, lo2, hi2):
    for d in range(3):
        if lo1[d] > hi2[d] or lo2[d] > hi1[d]:
            return False
    return True
