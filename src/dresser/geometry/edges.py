"""Edges of polygon meshes."""

from __future__ import annotations

import numpy as np


def polygon_edges(mesh):
    """Directed edges of every polygon, in face order (corner i -> corner i+1, last -> first).

    Returns
    -------
    E : (c, 2) int64
        One directed edge per face corner (``c = mesh.face_vertices.size``).
    """
    fv = mesh.face_vertices
    nxt = np.arange(1, fv.size + 1, dtype=np.int64)
    nxt[mesh.face_offsets[1:] - 1] = mesh.face_offsets[:-1]
    return np.stack([fv, fv[nxt]], axis=1) if fv.size else np.zeros((0, 2), np.int64)


def unique_pairs(E, return_inverse=False, return_counts=False):
    """``np.unique(E, axis=0)`` for non-negative integer pairs ``E (e, 2)`` (same order and outputs), through one
    int64 key per row, which is several times faster than numpy's row-wise unique."""
    E = np.asarray(E, np.int64)
    base = int(E.max()) + 1 if E.size else 1
    key = E[:, 0] * base + E[:, 1]
    out = np.unique(key, return_inverse=return_inverse, return_counts=return_counts)
    keys = out[0] if isinstance(out, tuple) else out
    rows = np.stack([keys // base, keys % base], axis=1)
    return (rows, *out[1:]) if isinstance(out, tuple) else rows


def unique_edges(mesh):
    """(e, 2) int64 undirected polygon edges, each once, sorted (smaller index first)."""
    E = np.sort(polygon_edges(mesh), axis=1)
    return unique_pairs(E) if E.size else E


def edge_lengths(V, E):
    """(e,) float64 lengths of edges ``E (e, 2)`` over vertices ``V (n, 3)``."""
    V = np.asarray(V, dtype=np.float64)
    return np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)


def polygons_of(mesh, mask):
    """The polygons ``mask (m,) bool`` of ``mesh`` as a mesh over the same vertices (order kept)."""
    from ..model import Mesh

    mask = np.asarray(mask, bool)
    if mask.all():
        return mesh
    corners = np.repeat(mask, mesh.face_sizes)
    return Mesh(mesh.V, mesh.face_vertices[corners], mesh.face_sizes[mask])


def mean_edge_length(mesh):
    """Mean length of the mesh's undirected polygon edges (quads count their four sides, not diagonals).

    >>> import numpy as np
    >>> from dresser.model import Mesh
    >>> square = Mesh(np.array([[0., 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]]), [0, 1, 2, 3], [4])
    >>> float(mean_edge_length(square))
    1.0
    """
    E = unique_edges(mesh)
    if E.shape[0] == 0:
        from ..errors import ValidationError

        raise ValidationError("mesh has no edges")
    return float(edge_lengths(mesh.V, E).mean())
