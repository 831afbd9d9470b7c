"""An exact edge-triangle crossing count for the tests, written independently of the pipeline's own checks.

Broad phase: a uniform grid over axis-aligned boxes (every edge and triangle is entered in each cell its box
touches; candidate pairs share a cell). Narrow phase: signs of 3x3 determinants (orientation predicates) in double
precision. An edge pq crosses triangle abc when p and q lie strictly on opposite sides of the plane of abc and the
line pq passes through the closed triangle (the three orientations of pq against the triangle's edges agree).
"""

from __future__ import annotations

import numpy as np


def _edges(F):
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    return np.unique(np.sort(E, axis=1), axis=0)


def _cells(lo, hi, size):
    """(owner, cell key) for boxes [lo, hi] (q, 3) on a grid of spacing ``size``."""
    a = np.floor(lo / size).astype(np.int64)
    b = np.floor(hi / size).astype(np.int64)
    n = b - a + 1
    count = n.prod(axis=1)
    owner = np.repeat(np.arange(lo.shape[0]), count)
    local = np.arange(owner.size) - np.repeat(np.cumsum(count) - count, count)
    nx, ny = n[owner, 0], n[owner, 1]
    ix = a[owner, 0] + local % nx
    iy = a[owner, 1] + (local // nx) % ny
    iz = a[owner, 2] + local // (nx * ny)
    key = (ix * 2_000_003 + iy) * 2_000_029 + iz
    return owner, key


def _candidates(E_lo, E_hi, T_lo, T_hi, size):
    eo, ek = _cells(E_lo, E_hi, size)
    to, tk = _cells(T_lo, T_hi, size)
    order_t = np.argsort(tk, kind="stable")
    tk, to = tk[order_t], to[order_t]
    start = np.searchsorted(tk, ek, "left")
    stop = np.searchsorted(tk, ek, "right")
    count = stop - start
    e = np.repeat(eo, count)
    idx = np.repeat(start, count) + (np.arange(count.sum()) - np.repeat(np.cumsum(count) - count, count))
    t = to[idx]
    # boxes must overlap (sharing a cell is not enough), then one copy of each pair
    ok = np.all((E_lo[e] <= T_hi[t]) & (T_lo[t] <= E_hi[e]), axis=1)
    pair = np.unique(e[ok].astype(np.int64) * (T_lo.shape[0] + 1) + t[ok])
    return pair // (T_lo.shape[0] + 1), pair % (T_lo.shape[0] + 1)


def _orient(a, b, c, d):
    return np.einsum("qi,qi->q", a - d, np.cross(b - d, c - d))


def _crossing(p, q, a, b, c):
    s1, s2 = _orient(a, b, c, p), _orient(a, b, c, q)
    apart = s1 * s2 < 0
    o1, o2, o3 = _orient(p, q, a, b), _orient(p, q, b, c), _orient(p, q, c, a)
    through = ((o1 >= 0) & (o2 >= 0) & (o3 >= 0)) | ((o1 <= 0) & (o2 <= 0) & (o3 <= 0))
    return apart & through & ~((o1 == 0) & (o2 == 0) & (o3 == 0))


def edge_triangle_crossings(VE, FE, VT, FT, *, same=False, chunk=400_000):
    """Pairs (edge (2,) vertex indices into VE, triangle index into FT) where an edge of mesh (VE, FE) crosses a
    triangle of mesh (VT, FT). With ``same`` (one mesh against itself) pairs that share a vertex are left out."""
    return segment_crossings(VE, _edges(np.asarray(FE, np.int64)), VT, FT, same=same, chunk=chunk)


def segment_crossings(VE, E, VT, FT, *, same=False, chunk=400_000):
    """Pairs (segment (2,) vertex indices into VE, triangle index into FT) where a segment ``E (e, 2)`` crosses a
    triangle of mesh (VT, FT), one pair per triangle crossed (see :func:`edge_triangle_crossings`)."""
    VE, VT = np.asarray(VE, np.float64), np.asarray(VT, np.float64)
    E, FT = np.asarray(E, np.int64).reshape(-1, 2), np.asarray(FT, np.int64)
    if E.shape[0] == 0 or FT.shape[0] == 0:
        return np.zeros((0, 2), np.int64), np.zeros(0, np.int64)
    P = VT[FT]
    T_lo, T_hi = P.min(axis=1), P.max(axis=1)
    S = VE[E]
    E_lo, E_hi = S.min(axis=1), S.max(axis=1)
    size = 2.0 * float(np.median(np.linalg.norm(S[:, 1] - S[:, 0], axis=1)))
    e, t = _candidates(E_lo, E_hi, T_lo, T_hi, max(size, 1e-12))
    if same:
        shared = (E[e][:, :, None] == FT[t][:, None, :]).any(axis=(1, 2))
        e, t = e[~shared], t[~shared]
    hit = np.zeros(e.size, bool)
    for s in range(0, e.size, chunk):
        sl = slice(s, s + chunk)
        ee, tt = E[e[sl]], FT[t[sl]]
        hit[sl] = _crossing(VE[ee[:, 0]], VE[ee[:, 1]], VT[tt[:, 0]], VT[tt[:, 1]], VT[tt[:, 2]])
    return E[e[hit]], t[hit]


def body_garment_crossings(body_V, body_F, garment_V, garment_F):
    """(body edges through garment triangles, garment edges through body triangles)."""
    a = edge_triangle_crossings(body_V, body_F, garment_V, garment_F)[1].size
    b = edge_triangle_crossings(garment_V, garment_F, body_V, body_F)[1].size
    return a, b


def self_crossings(V, F):
    """Edges crossing triangles of the same mesh that share no vertex with them."""
    return edge_triangle_crossings(V, F, V, F, same=True)[1].size
