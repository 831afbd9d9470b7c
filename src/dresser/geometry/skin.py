"""Which part of a delivered head is the skin: welded pieces, chosen by what lies on them.

Artists deliver heads in pieces: the head itself split along UV or normal seams into groups whose border vertices
are duplicated (same position, separate vertices), plus eyes, teeth, tongue, hair bands, a jacket. The skin the
pipelines need is the head surface only, whole. :func:`find_skin`

1. welds coincident vertices (within 1e-6 of the bounding-box diagonal) so seam-split groups join again, and takes
   the connected pieces of faces over the welded vertices;
2. keeps as candidates the pieces of at least a fifth of the largest piece's area: a head, a body, a jacket, not an
   eye, a tooth, a tongue or a hair band (a ponytail's roots sit on its band, yet the band is not skin);
3. with ``near`` points (the hair's roots: strands' first points, or all points of hair cards), takes the candidate
   most of them lie on (their closest candidate point within 2 % of the diagonal), and any other candidate holding
   at least a tenth of them (a head whose halves are not welded);
4. without near points, or when none is near a candidate, takes the candidate with the most faces.

The choice is reported (:meth:`SkinChoice.summary`, :meth:`SkinChoice.report`): every piece with its faces, groups,
the near points it holds, and whether it was chosen.
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

#: coincident means closer than this fraction of the bounding-box diagonal
WELD_TOLERANCE = 1e-6
#: a near point lies within this fraction of the diagonal of the surface
NEAR_REACH = 0.02
#: a piece joins the skin when it holds at least this share of the near points
SHARE = 0.1
#: a piece can be skin when its area is at least this share of the largest piece's (eyes, teeth, hair bands are not)
MIN_AREA_SHARE = 0.2


@dataclass(frozen=True)
class SkinChoice:
    """The skin of a mesh: ``mask (m,) bool`` over its polygons, the welded ``piece (m,) int64`` of every polygon
    (0 = most faces), ``pieces``: one dict per piece (faces, area, groups, near points, chosen), ``by``: how it was
    chosen ('hair roots', 'most faces'), ``welded (n,) int64``: the representative of every vertex."""

    mask: np.ndarray
    piece: np.ndarray
    pieces: tuple
    by: str
    welded: np.ndarray  # (n,) the welded vertex of every vertex

    def report(self):
        return {"by": self.by, "welded_vertices": int(np.unique(self.welded).size),
                "chosen": [p for p in self.pieces if p["chosen"]],
                "left_out": [p for p in self.pieces if not p["chosen"]]}

    def summary(self, limit=6):
        """One line: what was chosen, and what was left out (the largest ``limit`` pieces named)."""
        def name(p):
            groups = ", ".join(p["groups"][:3]) + (" ..." if len(p["groups"]) > 3 else "")
            near = f", {p['near_points']} {self.by.split()[-1]}" if self.by != "most faces" else ""
            return f"{p['faces']} faces{f' ({groups})' if groups else ''}{near}"

        chosen = [p for p in self.pieces if p["chosen"]]
        left = [p for p in self.pieces if not p["chosen"]]
        text = f"skin: {len(chosen)} welded piece{'s' if len(chosen) != 1 else ''} by {self.by}: " + \
            "; ".join(name(p) for p in chosen)
        if left:
            more = f"; and {len(left) - limit} more" if len(left) > limit else ""
            text += f"; left out {len(left)}: " + "; ".join(name(p) for p in left[:limit]) + more
        return text


def weld(V, tolerance=WELD_TOLERANCE):
    """(n,) int64: the welded vertex of every vertex (the smallest index of its coincident group).

    >>> weld(np.array([[0, 0, 0], [1, 0, 0], [0, 0, 0.0], [0, 1, 0]])).tolist()
    [0, 1, 0, 3]
    """
    V = np.asarray(V, np.float64)
    n = V.shape[0]
    if n == 0:
        return np.zeros(0, np.int64)
    diag = float(np.linalg.norm(np.ptp(V, axis=0)))
    from scipy.spatial import cKDTree  # here: a saved binding's retarget never welds

    pairs = cKDTree(V).query_pairs(max(tolerance * diag, 1e-300), output_type="ndarray")
    if pairs.size == 0:
        return np.arange(n, dtype=np.int64)
    A = sp.coo_matrix((np.ones(pairs.shape[0]), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, comp = connected_components(A, directed=False)
    first = np.full(comp.max() + 1, n, np.int64)
    np.minimum.at(first, comp, np.arange(n))
    return first[comp]


def welded_pieces(mesh, welded=None):
    """(m,) int64 piece of every polygon, faces connected through shared welded vertices; pieces numbered by
    decreasing face count (ties by first face)."""
    welded = weld(mesh.V) if welded is None else welded
    m = mesh.n_faces
    if m == 0:
        return np.zeros(0, np.int64)
    face_of_corner = np.repeat(np.arange(m), mesh.face_sizes)
    n = mesh.n_vertices
    # faces and welded vertices as one bipartite graph: faces 0..m-1, vertices m..m+n-1
    A = sp.coo_matrix((np.ones(face_of_corner.size), (face_of_corner, m + welded[mesh.face_vertices])),
                      shape=(m + n, m + n))
    _, comp = connected_components(A, directed=False)
    raw = comp[:m]
    ids, counts = np.unique(raw, return_counts=True)
    first = np.full(raw.max() + 1, m, np.int64)
    np.minimum.at(first, raw, np.arange(m))
    order = ids[np.lexsort((first[ids], -counts))]
    relabel = np.empty(raw.max() + 1, np.int64)
    relabel[order] = np.arange(order.size)
    return relabel[raw]


def hair_roots(hair):
    """(r, 3) the points of a groom that sit on the scalp: the first point of every strand; every point of hair
    cards (a card's root end is not marked; the size rule of :func:`find_skin` keeps the small pieces the cards pass
    out of the count)."""
    from ..model import Curves, hair_points

    return hair.roots if isinstance(hair, Curves) else hair_points(hair)


def find_skin(mesh, near=None, near_name="hair roots", share=SHARE):
    """The skin of ``mesh`` (:class:`SkinChoice`): among the welded pieces large enough to be a head or body (at
    least a fifth of the largest one's area: not an eye, a tooth or a hair band), the ones the points ``near (q, 3)``
    lie on (a groom's roots: :func:`hair_roots`; a garment's vertices), else the one with the most faces.
    ``near_name``: what the near points are, for the report; ``share``: a piece holding at least this share of the
    most any piece holds is skin too (a head whose halves are not welded; a garment also lies partly on other
    clothes delivered with its body, so garments ask for more)."""
    welded = weld(mesh.V)
    piece = welded_pieces(mesh, welded)
    k = int(piece.max()) + 1 if piece.size else 0
    faces = np.bincount(piece, minlength=k)
    P3 = mesh.V[mesh.F]
    tri_area = 0.5 * np.linalg.norm(np.cross(P3[:, 1] - P3[:, 0], P3[:, 2] - P3[:, 0]), axis=1)
    tri_piece = piece[mesh.triangle_face]
    area = np.bincount(tri_piece, weights=tri_area, minlength=k)
    candidate = area >= MIN_AREA_SHARE * area.max() if k else np.zeros(0, bool)
    held = np.zeros(k, np.int64)
    by = "most faces"
    if near is not None and len(near) and k:
        P = np.ascontiguousarray(near, np.float64)
        diag = float(np.linalg.norm(np.ptp(mesh.V, axis=0)))
        tris = np.flatnonzero(candidate[tri_piece])
        d2, tri, _ = igl.point_mesh_squared_distance(P, np.ascontiguousarray(mesh.V, np.float64),
                                                     np.ascontiguousarray(mesh.F[tris], np.int64))
        on = d2 <= (NEAR_REACH * diag) ** 2
        if on.any():
            held = np.bincount(tri_piece[tris[tri[on]]], minlength=k)
            by = near_name
    if by == near_name:
        chosen = candidate & (held >= max(1, share * held.max()))
    else:
        chosen = np.zeros(k, bool)
        if k:
            chosen[np.flatnonzero(candidate)[np.argmax(faces[candidate])]] = True
    groups = mesh.face_sets.get("group")
    infos = []
    for p in range(k):
        names = []
        if groups is not None:
            idx = np.unique(groups.index[piece == p])
            names = [groups.names[i] for i in idx if i >= 0]
        infos.append({"piece": p, "faces": int(faces[p]), "area": float(area[p]), "groups": names,
                      "near_points": int(held[p]), "chosen": bool(chosen[p])})
    return SkinChoice(chosen[piece] if k else np.zeros(0, bool), piece, tuple(infos), by, welded)
