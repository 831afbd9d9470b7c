"""Kernels of :class:`dresser.geometry.surface.TriangleIndex`: a uniform grid over triangles (built once per
surface) and every crossing of segments with them (the exact change of a winding number along a move).

The grid: cell size the triangles' mean largest extent; each triangle is entered in every cell its bounding box
covers, the entries sorted by cell; a triangle covering more than ``BIG`` cells is kept in a list of its own and
tested against every segment. A segment is walked in pieces no longer than a cell, each piece visiting the cells of
its box (grown by a rounding margin); a triangle met in several cells is tested once per segment (a stamp per
triangle). The test is Moller-Trumbore with closed bounds, the same operations as
:func:`dresser.geometry.surface.segment_triangle_hits`.
"""

from __future__ import annotations

import numpy as np

from . import njit

BIG = 64


@njit
def _cell(x, origin, h, n):
    return min(max(int(np.floor((x - origin) / h)), 0), n - 1)


@njit
def build_grid(P):
    """(origin (3,), cell size, dims (3,), sorted cell keys, their triangles, big triangles, boxes lo, hi)."""
    m = P.shape[0]
    lo = np.empty((m, 3))
    hi = np.empty((m, 3))
    ext = 0.0
    for t in range(m):
        e = 0.0
        for d in range(3):
            a = min(min(P[t, 0, d], P[t, 1, d]), P[t, 2, d])
            b = max(max(P[t, 0, d], P[t, 1, d]), P[t, 2, d])
            lo[t, d] = a
            hi[t, d] = b
            e = max(e, b - a)
        ext += e
    ext /= max(m, 1)
    origin = np.empty(3)
    dims = np.empty(3, np.int64)
    span = 0.0
    for d in range(3):
        origin[d] = lo[:, d].min()
        span = max(span, hi[:, d].max() - origin[d])
    h = max(ext, span / 1024.0, 1e-300)
    for d in range(3):
        dims[d] = max(int(np.floor((hi[:, d].max() - origin[d]) / h)) + 1, 1)
    keys, tris, big = grid_entries(lo, hi, origin, h, dims)
    return origin, h, dims, keys, tris, big, lo, hi


@njit
def grid_entries(lo, hi, origin, h, dims):
    """The grid of boxes ``lo, hi (m, 3)``: (cell keys, their boxes, sorted by cell; the boxes covering more than
    ``BIG`` cells, kept out)."""
    m = lo.shape[0]
    count = np.zeros(m, np.int64)
    for t in range(m):
        c = 1
        for d in range(3):
            c *= _cell(hi[t, d], origin[d], h, dims[d]) - _cell(lo[t, d], origin[d], h, dims[d]) + 1
        if c <= BIG:
            count[t] = c
    big = np.flatnonzero(count == 0)
    keys = np.empty(count.sum(), np.int64)
    tris = np.empty(count.sum(), np.int64)
    n = 0
    for t in range(m):
        if count[t] == 0:
            continue
        x0, x1 = _cell(lo[t, 0], origin[0], h, dims[0]), _cell(hi[t, 0], origin[0], h, dims[0])
        y0, y1 = _cell(lo[t, 1], origin[1], h, dims[1]), _cell(hi[t, 1], origin[1], h, dims[1])
        z0, z1 = _cell(lo[t, 2], origin[2], h, dims[2]), _cell(hi[t, 2], origin[2], h, dims[2])
        for z in range(z0, z1 + 1):
            for y in range(y0, y1 + 1):
                for x in range(x0, x1 + 1):
                    keys[n] = x + dims[0] * (y + dims[1] * z)
                    tris[n] = t
                    n += 1
    order = np.argsort(keys, kind="mergesort")
    return keys[order], tris[order], big


@njit
def _hit(a, d, P, t):
    """Moller-Trumbore with closed bounds: (hit, parameter) of segment a -> a + d against triangle t of P."""
    e10, e11, e12 = P[t, 1, 0] - P[t, 0, 0], P[t, 1, 1] - P[t, 0, 1], P[t, 1, 2] - P[t, 0, 2]
    e20, e21, e22 = P[t, 2, 0] - P[t, 0, 0], P[t, 2, 1] - P[t, 0, 1], P[t, 2, 2] - P[t, 0, 2]
    p0 = d[1] * e22 - d[2] * e21
    p1 = d[2] * e20 - d[0] * e22
    p2 = d[0] * e21 - d[1] * e20
    det = e10 * p0 + e11 * p1 + e12 * p2
    if not abs(det) > 1e-300:
        return False, 0.0
    inv = 1.0 / det
    tv0, tv1, tv2 = a[0] - P[t, 0, 0], a[1] - P[t, 0, 1], a[2] - P[t, 0, 2]
    u = (tv0 * p0 + tv1 * p1 + tv2 * p2) * inv
    q0 = tv1 * e12 - tv2 * e11
    q1 = tv2 * e10 - tv0 * e12
    q2 = tv0 * e11 - tv1 * e10
    v = (d[0] * q0 + d[1] * q1 + d[2] * q2) * inv
    s = (e20 * q0 + e21 * q1 + e22 * q2) * inv
    return (u >= 0 and v >= 0 and u + v <= 1 and s >= 0 and s <= 1), s


@njit
def segment_hits(P, origin, h, dims, keys, tris, big, lo, hi, A, B, ints, floats):
    """Every (segment, triangle) into ``ints`` (cap, 2) and (parameter, sign) into ``floats`` (cap, 2) where
    segment A[s] -> B[s] meets a triangle (sign +1 against the triangle's normal, -1 along it), in segment order;
    returns their number (more than cap: call again with room for all)."""
    stamp = np.full(P.shape[0], -1, np.int64)
    found = (np.zeros(1, np.int64), ints, floats)
    scale = 0.0
    for d in range(3):
        scale = max(scale, abs(origin[d]) + h * dims[d])
    pad = 1e-9 * scale
    d_ = np.empty(3)
    a_ = np.empty(3)
    for s in range(A.shape[0]):
        length = 0.0
        for k in range(3):
            a_[k] = A[s, k]
            d_[k] = B[s, k] - A[s, k]
            length += d_[k] * d_[k]
        length = np.sqrt(length)
        pieces = min(max(int(np.ceil(length / h)), 1), 1 << 16)
        for j in range(pieces):
            t0, t1 = j / pieces, (j + 1) / pieces
            x0, x1 = _span(a_[0] + t0 * d_[0], a_[0] + t1 * d_[0], pad, origin[0], h, dims[0])
            y0, y1 = _span(a_[1] + t0 * d_[1], a_[1] + t1 * d_[1], pad, origin[1], h, dims[1])
            z0, z1 = _span(a_[2] + t0 * d_[2], a_[2] + t1 * d_[2], pad, origin[2], h, dims[2])
            for z in range(z0, z1 + 1):
                for y in range(y0, y1 + 1):
                    for x in range(x0, x1 + 1):
                        key = x + dims[0] * (y + dims[1] * z)
                        i = np.searchsorted(keys, key)
                        while i < keys.size and keys[i] == key:
                            t = tris[i]
                            i += 1
                            if stamp[t] == s:
                                continue
                            stamp[t] = s
                            _record(s, t, a_, d_, P, found)
        for t in big:
            if stamp[t] != s:
                stamp[t] = s
                _record(s, t, a_, d_, P, found)
    return found[0][0]


@njit
def _span(u, w, pad, origin, h, n):
    """The cells [first, last] of the interval between u and w grown by ``pad``."""
    return _cell(min(u, w) - pad, origin, h, n), _cell(max(u, w) + pad, origin, h, n)


@njit
def _record(s, t, a, d, P, found):
    hit, par = _hit(a, d, P, t)
    if hit:
        n0 = (P[t, 1, 1] - P[t, 0, 1]) * (P[t, 2, 2] - P[t, 0, 2]) - (P[t, 1, 2] - P[t, 0, 2]) * (P[t, 2, 1] - P[t, 0, 1])
        n1 = (P[t, 1, 2] - P[t, 0, 2]) * (P[t, 2, 0] - P[t, 0, 0]) - (P[t, 1, 0] - P[t, 0, 0]) * (P[t, 2, 2] - P[t, 0, 2])
        n2 = (P[t, 1, 0] - P[t, 0, 0]) * (P[t, 2, 1] - P[t, 0, 1]) - (P[t, 1, 1] - P[t, 0, 1]) * (P[t, 2, 0] - P[t, 0, 0])
        side = n0 * d[0] + n1 * d[1] + n2 * d[2]
        count, ints, floats = found
        n = count[0]
        if n < ints.shape[0]:
            ints[n, 0] = s
            ints[n, 1] = t
            floats[n, 0] = par
            floats[n, 1] = -1.0 if side > 0 else (1.0 if side < 0 else 0.0)
        count[0] = n + 1
