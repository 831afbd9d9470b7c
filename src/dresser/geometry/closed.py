"""When the sign of a closest-point query answers inside tests exactly.

For a closed, consistently oriented 2-manifold surface in one connected piece that does not intersect itself, the
generalized winding number is 1 inside and 0 outside, and the side of a query point is the sign of its offset from
its closest surface point along the angle-weighted pseudonormal there (Baerentzen & Aanaes 2005). One closest-point
query then gives both the distance and the inside status, faster than libigl's fast winding number for points near
the surface, and exact where the fast winding number approximates. Surfaces that fail any condition keep winding
numbers.

Checks: :func:`closed_manifold` is about the triangles only (computed once per topology); :func:`clean_embedding`
about the positions (non-degenerate triangles, outward orientation, no self-intersection).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .intersections import mesh_crossings
from .lookup import find_sorted


def closed_manifold(F, n):
    """Whether triangles ``F`` over ``n`` vertices form a closed, consistently oriented 2-manifold in one piece:
    every directed edge occurs once and its reverse once, the triangles around every used vertex form one fan, and
    the triangles are connected across edges."""
    F = np.asarray(F, np.int64)
    f = F.shape[0]
    if f == 0:
        return False
    a = F.ravel()
    b = F[:, [1, 2, 0]].ravel()  # half-edge a -> b at every corner
    key = a * n + b
    order = np.argsort(key, kind="stable")
    ks = key[order]
    if (ks[1:] == ks[:-1]).any():  # an edge used twice in one direction: non-manifold or flipped
        return False
    rkey = b * n + a
    pos, found = find_sorted(ks, rkey)
    if not found.all():  # a half-edge without its reverse: open
        return False
    twin = order[pos]
    # around a vertex: from a corner, the corner of the same vertex across the incoming edge; its cycles are fans
    c = np.arange(3 * f)
    succ = twin[3 * (c // 3) + (c % 3 + 2) % 3]
    label, jump = c.copy(), succ.copy()
    for _ in range(int(np.ceil(np.log2(max(2, int(np.bincount(a).max()))))) + 1):
        label = np.minimum(label, label[jump])
        jump = jump[jump]
    fans = np.bincount(a[label == c], minlength=n)
    if not (fans[np.bincount(a, minlength=n) > 0] == 1).all():
        return False
    adjacency = sp.csr_matrix((np.ones(3 * f), (c // 3, twin // 3)), shape=(f, f))
    return connected_components(adjacency, directed=False)[0] == 1


def clean_embedding(V, F):
    """Whether the closed manifold ``(V, F)`` has no degenerate triangle, encloses positive volume (outward
    normals) and does not intersect itself (no edge of one triangle meets another triangle; coplanar overlaps of
    triangles are not detected)."""
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    P = V[F]
    N = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    area2 = np.linalg.norm(N, axis=1)
    diag = float(np.linalg.norm(np.ptp(P.reshape(-1, 3), axis=0)))
    if diag == 0 or area2.min() <= 1e-12 * diag * diag:
        return False
    if np.einsum("fd,fd->", N, P[:, 0]) <= 0:  # 6 x signed volume
        return False
    return not _self_intersects(V, F)


def _self_intersects(V, F):
    return mesh_crossings(V, F).count > 0
