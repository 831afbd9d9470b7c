"""When the sign of a closest-point query answers inside tests exactly.

For a closed, consistently oriented 2-manifold surface in one connected piece that does not intersect itself, the
generalized winding number is 1 inside and 0 outside, and the side of a query point is the sign of its offset from
its closest surface point along the angle-weighted pseudonormal there (Baerentzen & Aanaes 2005). One closest-point
query then gives both the distance and the inside status, about twice as fast as libigl's fast winding number for
points near the surface (measured on the MH head: 100k points within a third of an edge of the skin, 0.58 s against
1.2 s), and exact where the fast winding number approximates. Surfaces that fail any condition keep winding numbers.

Checks: :func:`closed_manifold` is about the triangles only (computed once per topology); :func:`clean_embedding`
about the positions (non-degenerate triangles, outward orientation, no self-intersection).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .surface import segment_triangle_hits, triangle_size_classes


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
    pos = np.minimum(np.searchsorted(ks, rkey), ks.size - 1)
    if not (ks[pos] == rkey).all():  # a half-edge without its reverse: open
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
    return not _self_intersects(V, F, P, N)


def _self_intersects(V, F, P, N):
    # candidate pairs: triangles whose bounding balls meet, by size classes (radii within a factor of two)
    cen, r, size_classes = triangle_size_classes(P)
    trees, classes, rmax = zip(*size_classes)
    I, J = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
    for x in range(len(classes)):
        for y in range(x, len(classes)):
            reach = rmax[x] + rmax[y]
            if x == y:
                pairs = trees[x].query_pairs(reach, output_type="ndarray")
                I.append(classes[x][pairs[:, 0]])
                J.append(classes[x][pairs[:, 1]])
            else:
                m = trees[x].sparse_distance_matrix(trees[y], reach, output_type="ndarray")
                I.append(classes[x][m["i"]])
                J.append(classes[y][m["j"]])
    I, J = np.concatenate(I), np.concatenate(J)
    near = np.linalg.norm(cen[I] - cen[J], axis=1) <= (r[I] + r[J]) * (1 + 1e-9)
    I, J = I[near], J[near]
    FI, FJ = F[I], F[J]
    # corner k of i is shared / corner k of j is shared (explicit ors: reductions over axes of three are slow)
    eq = [[FI[:, a] == FJ[:, b] for b in range(3)] for a in range(3)]
    shared_i = np.stack([eq[a][0] | eq[a][1] | eq[a][2] for a in range(3)], axis=1)
    shared_j = np.stack([eq[0][b] | eq[1][b] | eq[2][b] for b in range(3)], axis=1)
    n_shared = shared_i[:, 0].astype(np.int64) + shared_i[:, 1] + shared_i[:, 2]
    off = np.einsum("fd,fd->f", N, P[:, 0])
    reach = float(np.abs(V).max())
    normN = np.linalg.norm(N, axis=1)

    def separated(a, Fb, shared_b):
        # the other triangle's unshared corners strictly on one side of this one's plane
        s = np.stack([np.einsum("pd,pd->p", N[a], V[Fb[:, k]]) for k in range(3)], axis=1) - off[a][:, None]
        tol = (1e-12 * (np.abs(off[a]) + normN[a] * reach))[:, None]
        pos = (s > tol) | shared_b
        neg = (s < -tol) | shared_b
        return (pos[:, 0] & pos[:, 1] & pos[:, 2]) | (neg[:, 0] & neg[:, 1] & neg[:, 2])

    keep = (n_shared < 2) & ~separated(I, FJ, shared_j) & ~separated(J, FI, shared_i)
    I, J, FI, FJ, shared_i, shared_j, n_shared = (x[keep] for x in (I, J, FI, FJ, shared_i, shared_j, n_shared))
    if I.size == 0:
        return False
    # edges to test: every edge of each against the other (disjoint pairs); the edge opposite the shared corner
    # (pairs meeting at a vertex, which then intersect only if such an edge meets the other triangle)
    A, B, T = [], [], []
    free = np.flatnonzero(n_shared == 0)
    for k in range(3):
        A += [FI[free, k], FJ[free, k]]
        B += [FI[free, (k + 1) % 3], FJ[free, (k + 1) % 3]]
        T += [J[free], I[free]]
    one = np.flatnonzero(n_shared == 1)
    if one.size:
        ki, kj = np.argmax(shared_i[one], axis=1), np.argmax(shared_j[one], axis=1)
        rows = np.arange(one.size)
        A += [FI[one][rows, (ki + 1) % 3], FJ[one][rows, (kj + 1) % 3]]
        B += [FI[one][rows, (ki + 2) % 3], FJ[one][rows, (kj + 2) % 3]]
        T += [J[one], I[one]]
    a, b, t = V[np.concatenate(A)], V[np.concatenate(B)], np.concatenate(T)
    # closed bounds: touching counts as meeting (the check then errs on the safe side)
    return bool(segment_triangle_hits(a, b - a, P[t])[0].any())
