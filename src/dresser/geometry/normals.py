"""Unit face and vertex normals of a triangle mesh.

Face normals in numpy, defined for every triangle (zero where one has no direction; libigl's
``per_face_normals`` leaves such a row as the memory held it, so it is not used): bit for bit libigl's on every
triangle of nonzero area. Vertex normals in two arithmetics, kept apart because callers depend on their exact bits:
numpy's (the default: the sum of the cross products) and libigl's (``libigl=True``: unit face normals weighted by
area); they agree to rounding (~1e-16), and can differ wholly where a vertex's sum nearly cancels.
"""

from __future__ import annotations

import igl
import numpy as np


def face_normals(V, F):
    """(m, 3) unit normals ``(v1 - v0) x (v2 - v0) / |...|`` of the triangles ``F (m, 3) int64`` over ``V (n, 3)``,
    in ``V``'s dtype; a degenerate triangle (zero cross product) gets 0."""
    P = V[F]
    c = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    n = np.linalg.norm(c, axis=1, keepdims=True)
    return c / np.maximum(n, 1e-300)


def vertex_normals(V, F, *, libigl=False):
    """(n, 3) area-weighted unit vertex normals of the triangles ``F (m, 3) int64`` over ``V (n, 3) float64``.

    ``libigl=False``: numpy, the sum of the cross products (twice the area times the unit normal) of the triangles at
    each vertex, normalized; 0 for a vertex no triangle uses or whose sum vanishes.
    ``libigl=True``: ``igl.per_vertex_normals`` with its default (area) weighting of the unit face normals.
    """
    if libigl:
        return igl.per_vertex_normals(np.ascontiguousarray(V), np.ascontiguousarray(F))
    V = np.ascontiguousarray(V, np.float64)
    P = V[F]
    c = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    N = np.zeros_like(V)
    for k in range(3):
        N[:, k] = np.bincount(F.ravel(), weights=np.repeat(c[:, k], 3), minlength=V.shape[0])
    n = np.linalg.norm(N, axis=1, keepdims=True)
    return np.where(n > 0, N / np.maximum(n, 1e-300), 0.0)
