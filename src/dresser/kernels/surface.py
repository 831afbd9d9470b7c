"""Kernel of the skin's signed distances (:meth:`dresser.geometry.surface.Surface.signed_distance`): what follows
libigl's AABB query, per point in one pass.

After the tree gives each query its closest triangle and point, the numpy form gathers the triangle's three corners
(three (q, 3) copies), asks libigl for the barycentric coordinates, then picks the pseudonormal of the feature the
point lies on (face, edge or vertex) and takes the side, pass by pass over the queries. Here the coordinates
(Cramer's rule on the edge dot products) only choose the feature (below 1e-12: on an edge or a vertex), and the side
is one dot product, reading the corners in place. (Stored coordinates, the roots' places on the scalp, stay libigl's: another
formula differs in the last bit, and a root exactly on the skin would change sides.)
"""

from __future__ import annotations

import numpy as np

from . import available, njit

#: barycentric coordinates below this put a closest point on an edge or a vertex (as Surface's numpy path)
ZERO = 1e-12


@njit
def _bary(V, F, f, c0, c1, c2, out):
    a, b, c = F[f, 0], F[f, 1], F[f, 2]
    v00, v01, v02 = V[b, 0] - V[a, 0], V[b, 1] - V[a, 1], V[b, 2] - V[a, 2]
    v10, v11, v12 = V[c, 0] - V[a, 0], V[c, 1] - V[a, 1], V[c, 2] - V[a, 2]
    v20, v21, v22 = c0 - V[a, 0], c1 - V[a, 1], c2 - V[a, 2]
    d00 = v00 * v00 + v01 * v01 + v02 * v02
    d01 = v00 * v10 + v01 * v11 + v02 * v12
    d11 = v10 * v10 + v11 * v11 + v12 * v12
    d20 = v20 * v00 + v21 * v01 + v22 * v02
    d21 = v20 * v10 + v21 * v11 + v22 * v12
    denom = d00 * d11 - d01 * d01
    out[1] = (d11 * d20 - d01 * d21) / denom
    out[2] = (d00 * d21 - d01 * d20) / denom
    out[0] = 1.0 - out[1] - out[2]


@njit
def pseudonormal_signed(Q, C, tri, d2, V, F, FN, VN, EN, EMAP, out):
    """out[i] = the distance sqrt(d2[i]) of Q[i] to its closest point C[i] on triangle tri[i], negative where Q[i]
    lies behind the angle-weighted pseudonormal of the feature C[i] is on (Baerentzen & Aanaes 2005): the
    triangle's normal, an edge's (k: the edge opposite corner k, whose coordinate is the zero one) or a vertex's
    (the corner of the largest coordinate)."""
    b = np.empty(3)
    for i in range(Q.shape[0]):
        f = tri[i]
        _bary(V, F, f, C[i, 0], C[i, 1], C[i, 2], b)
        nz = 0
        first_zero = -1
        for k in range(3):
            if b[k] < ZERO:
                nz += 1
                if first_zero < 0:
                    first_zero = k
        if nz == 0:
            n0, n1, n2 = FN[f, 0], FN[f, 1], FN[f, 2]
        elif nz == 1:
            e = EMAP[f, first_zero]
            n0, n1, n2 = EN[e, 0], EN[e, 1], EN[e, 2]
        else:
            k = 0
            for r in range(1, 3):
                if b[r] > b[k]:
                    k = r
            v = F[f, k]
            n0, n1, n2 = VN[v, 0], VN[v, 1], VN[v, 2]
        side = (Q[i, 0] - C[i, 0]) * n0 + (Q[i, 1] - C[i, 1]) * n1 + (Q[i, 2] - C[i, 2]) * n2
        d = np.sqrt(d2[i])
        out[i] = -d if side < 0 else d


if not available():
    pseudonormal_signed = None  # Surface keeps libigl's coordinates and numpy's passes
