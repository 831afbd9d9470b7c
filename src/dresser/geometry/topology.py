"""Connected pieces, boundary loops (holes), non-manifold edges of polygon meshes."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from .edges import polygon_edges, unique_pairs


def _edge_use(mesh):
    """Undirected edges with how many face sides use them, and the directed sides themselves."""
    D = polygon_edges(mesh)
    if D.shape[0] == 0:
        return np.zeros((0, 2), np.int64), np.zeros(0, np.int64), D, np.zeros(0, np.int64)
    U = np.sort(D, axis=1)
    uniq, inverse, counts = unique_pairs(U, return_inverse=True, return_counts=True)
    return uniq, counts, D, inverse.reshape(-1)


def non_manifold_edges(mesh):
    """(e, 2) int64 edges shared by more than two face sides."""
    uniq, counts, _, _ = _edge_use(mesh)
    return uniq[counts > 2]


def boundary_loops(mesh):
    """Boundary loops (holes and open borders), each a (l,) int64 array of vertex indices in order.

    A boundary side is a face side whose undirected edge no other face uses. Loops follow the sides'
    direction, so for a consistently oriented mesh they run the same way round as the faces' edges.
    Loops are returned longest first (ties by smallest vertex index) for determinism.
    """
    uniq, counts, D, inverse = _edge_use(mesh)
    if D.shape[0] == 0:
        return []
    side = D[counts[inverse] == 1]
    if side.shape[0] == 0:
        return []
    nxt = {}
    for a, b in side.tolist():
        nxt.setdefault(a, []).append(b)
    loops = []
    remaining = sum(len(v) for v in nxt.values())
    starts = sorted(nxt)
    si = 0
    while remaining:
        while not nxt.get(starts[si]):
            si += 1
        start = starts[si]
        loop = [start]
        cur = nxt[start].pop()
        remaining -= 1
        while cur != start:
            loop.append(cur)
            outs = nxt.get(cur)
            if not outs:  # an open chain (inconsistent orientation): stop here
                break
            cur = outs.pop()
            remaining -= 1
        loops.append(np.asarray(loop, np.int64))
    loops.sort(key=lambda l: (-l.size, int(l.min())))
    return loops


def connected_pieces(mesh):
    """Label every vertex with its connected piece (through face edges).

    Returns
    -------
    n_pieces : int
        Number of pieces made of faces (vertices no face uses are not counted).
    labels : (n,) int64
        Piece of every vertex, pieces numbered by decreasing face count; -1 for unreferenced vertices.
    """
    n = mesh.n_vertices
    E = polygon_edges(mesh)
    A = sp.coo_matrix((np.ones(E.shape[0]), (E[:, 0], E[:, 1])), shape=(n, n))
    _, raw = connected_components(A, directed=False)
    used = np.zeros(n, bool)
    used[mesh.face_vertices] = True
    face_piece = raw[mesh.face_vertices[mesh.face_offsets[:-1]]] if mesh.n_faces else np.zeros(0, np.int64)
    pieces, face_counts = np.unique(face_piece, return_counts=True)
    order = pieces[np.lexsort((pieces, -face_counts))]
    relabel = np.full(raw.max() + 1 if raw.size else 0, -1, np.int64)
    relabel[order] = np.arange(order.size)
    labels = np.where(used, relabel[raw], -1)
    return int(order.size), labels


@dataclass(frozen=True)
class MeshTopology:
    """Summary of a mesh's topology, as ``dresser info`` reports it."""

    pieces: int
    piece_faces: tuple
    boundary_loops: int
    boundary_loop_sizes: tuple
    non_manifold_edges: int
    unreferenced_vertices: int
    closed: bool


def mesh_topology(mesh):
    """Pieces, holes and manifoldness of ``mesh`` (:class:`MeshTopology`)."""
    n_pieces, labels = connected_pieces(mesh)
    face_piece = labels[mesh.face_vertices[mesh.face_offsets[:-1]]]
    piece_faces = tuple(np.bincount(face_piece, minlength=n_pieces).tolist()) if n_pieces else ()
    loops = boundary_loops(mesh)
    nm = non_manifold_edges(mesh).shape[0]
    return MeshTopology(
        pieces=n_pieces,
        piece_faces=piece_faces,
        boundary_loops=len(loops),
        boundary_loop_sizes=tuple(int(l.size) for l in loops),
        non_manifold_edges=int(nm),
        unreferenced_vertices=int((labels < 0).sum()),
        closed=not loops and nm == 0,
    )
