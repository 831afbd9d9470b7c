"""Outfits: several garments worn together, transferred as one.

An outfit is bound as one garment: the garments joined into one mesh (:func:`join`), with ``owner (k,)`` the garment
of every vertex. Everything the binding keeps *within* a garment then holds *between* garments too, region by
region: layer pairs (a shirt's vertex over the jeans' face, with the source's side and gap), the source's own
crossings (a key per edge-triangle pair, so a crossing the source has between the shoes and the trouser hems is not
new, and one it does not have is), the repairs (the outer layer moves outward; a push of the body repair carries
the layers over it, :mod:`.repair`), and the exact QA. The body's structures, step 1's references and the step-2
factorization are built once for all of them.

The layer order is the source's, pair by pair (which garment's surface lies outside which along each vertex's
normal; where the source garments pass through each other, the neighbours' majority). ``order`` (the user's,
inner to outer) replaces it for every pair between two garments: the garment later in the order is the outer one.

:func:`breakdown` gives the QA per garment and per garment pair (crossings, self-intersections, inside vertices,
normal deviation, layer pairs violated), and :func:`layer_order` the order found in the source.
"""

from __future__ import annotations

import numpy as np

from ..model import Mesh
from ..model.mesh import FaceSet


def join(garments):
    """(mesh, owner): the garments ``[Mesh]`` as one mesh (their vertices and faces one after another, groups
    kept by name) and ``owner (k,) int64`` the garment of every vertex."""
    if len(garments) == 1:
        return garments[0], np.zeros(garments[0].n_vertices, np.int64)
    offsets = np.cumsum([0] + [g.n_vertices for g in garments])
    names, index = [], []
    for g in garments:
        fset = g.face_sets.get("group") or g.face_sets.get("object")
        if fset is None:
            index.append(np.full(g.n_faces, -1, np.int64))
            continue
        local = np.array([_position(names, n) for n in fset.names] + [-1], np.int64)
        index.append(local[fset.index])  # -1 (no label) picks the appended -1
    sets = {"group": FaceSet(tuple(names), np.concatenate(index))} if names else {}
    mesh = Mesh(np.concatenate([g.V for g in garments]),
                np.concatenate([g.face_vertices + o for g, o in zip(garments, offsets)]),
                np.concatenate([g.face_sizes for g in garments]), face_sets=sets)
    owner = np.repeat(np.arange(len(garments), dtype=np.int64), np.diff(offsets))
    return mesh, owner


def _position(names, name):
    if name not in names:
        names.append(name)
    return names.index(name)


def split(owner, V):
    """The rows of ``V (k, ...)`` per garment (``owner`` None: one garment): a list in the garments' order."""
    if owner is None:
        return [V]
    return [V[owner == i] for i in range(int(owner.max()) + 1 if owner.size else 0)]


def key_owners(keys, owner, F):
    """(q, 2) int64: the garments of the edge and of the triangle of every self-crossing key
    (:func:`~dresser.garment.repair.crossing_keys`)."""
    k, m = owner.size, F.shape[0]
    tri = keys % m
    edge = keys // m
    a = edge // k
    return np.stack([owner[a], owner[F[tri, 0]]], axis=1)


def _pair_counts(go, n):
    """(n, n) int64: crossings between garments (i < j, both ways summed) and within each garment (diagonal)."""
    C = np.zeros((n, n), np.int64)
    if go.size:
        lo, hi = go.min(axis=1), go.max(axis=1)
        np.add.at(C, (lo, hi), 1)
    return C


def side_outward(binding_V, F, faces, body):
    """(q,) +1 where the normal of garment triangle ``faces`` points away from the body in the source, else -1."""
    from ..geometry.normals import face_normals

    P = binding_V[F[faces]]
    c = P.mean(axis=1)
    n = face_normals(binding_V, F[faces])
    d0 = body.distance(c)
    d1 = body.distance(c + 1e-3 * _scale(binding_V) * n)
    return np.where(d1 >= d0, 1, -1).astype(np.int64)


def _scale(V):
    return float(np.linalg.norm(np.ptp(V, axis=0))) or 1.0


def layer_order(binding):
    """The source's layer order between garments: [{a, b, a_over_b, b_over_a}] (layer pairs that put one over the
    other) for every pair of garments with layer pairs between them; found once per binding (fresh rows each call:
    a report may rename their garments)."""
    if "layer_order" not in binding.cache:
        binding.cache["layer_order"] = _layer_order(binding)
    return [dict(row) for row in binding.cache["layer_order"]]


def _layer_order(binding):
    owner = binding.owner
    L = binding.layers
    if owner is None or L.vertex.size == 0:
        return []
    F = binding.garment.F
    gv, gf = owner[L.vertex], owner[F[L.face, 0]]
    between = gv != gf
    if not between.any():
        return []
    out_side = side_outward(binding.garment.V, F, L.face[between], binding.scaling.body)
    vertex_outer = L.side[between] == out_side  # the vertex lies on the face's outer side
    a, b = gv[between], gf[between]
    n = binding.n_garments
    over = np.zeros((n, n), np.int64)  # over[i, j]: pairs with garment i over garment j
    np.add.at(over, (np.where(vertex_outer, a, b), np.where(vertex_outer, b, a)), 1)
    rows = []
    for i in range(n):
        for j in range(i + 1, n):
            if over[i, j] or over[j, i]:
                rows.append({"a": i, "b": j, "a_over_b": int(over[i, j]), "b_over_a": int(over[j, i])})
    return rows


def ordered_sides(binding_V, F, layers, owner, body, order):
    """The layer pairs' sides with the user's ``order`` (garment indices, inner to outer) deciding every pair between
    two garments of it: the vertex of the garment later in the order lies on its face's outer side."""
    side = layers.side.copy()
    if order is None or layers.vertex.size == 0:
        return side
    rank = np.full(int(owner.max()) + 1, -1, np.int64)
    rank[np.asarray(order, np.int64)] = np.arange(len(order))
    gv, gf = owner[layers.vertex], owner[F[layers.face, 0]]
    decide = (gv != gf) & (rank[gv] >= 0) & (rank[gf] >= 0)
    if decide.any():
        out_side = side_outward(binding_V, F, layers.face[decide], body)
        side[decide] = np.where(rank[gv[decide]] > rank[gf[decide]], out_side, -out_side)
    return side


def breakdown(binding, V, cr_self, cr_body, final_in, violated_layers=None, before=None):
    """Per garment and per garment pair QA of an outfit at ``V``: (garments [dict], pairs [dict]).

    ``cr_self`` / ``cr_body``: the joined garment's self and body/garment crossings at ``V``; ``final_in (k,)``: the
    vertices inside the skin; ``violated_layers (l,) bool``: layer pairs not kept; ``before``: the self crossings
    before the repairs (the keys), where known."""
    from ..geometry.normals import face_normals
    from .repair import crossing_keys

    owner = binding.owner
    G = binding.garment
    F = G.F
    n = binding.n_garments
    k, m = G.n_vertices, F.shape[0]
    src = _pair_counts(key_owners(binding.source_self[0], owner, F), n)
    keys = crossing_keys(cr_self, k, m)
    now = _pair_counts(key_owners(keys, owner, F), n)
    new_keys = keys[~np.isin(keys, binding.source_self[0])]
    new = _pair_counts(key_owners(new_keys, owner, F), n)
    pre = _pair_counts(key_owners(before, owner, F), n) if before is not None else None
    face_owner = owner[F[:, 0]]
    body_faces = owner[F[cr_body.b_tri, 0]] if cr_body.b_tri.size else np.zeros(0, np.int64)
    body_edges = owner[cr_body.b_edges[:, 0]] if cr_body.b_edges.size else np.zeros(0, np.int64)
    n0, n1 = face_normals(G.V, F), face_normals(np.ascontiguousarray(V), F)
    angle = np.degrees(np.arccos(np.clip((n0 * n1).sum(axis=1), -1.0, 1.0)))
    garments = []
    for i in range(n):
        a = angle[face_owner == i]
        garments.append({
            "vertices": int((owner == i).sum()),
            "inside_skin": int(final_in[owner == i].sum()),
            "body_crossings": int((body_faces == i).sum() + (body_edges == i).sum()),
            "self_intersections": {"source": int(src[i, i]), "final": int(now[i, i]), "new": int(new[i, i]),
                                   **({"before_repair": int(pre[i, i])} if pre is not None else {})},
            "normal_deviation_deg": {"median": float(np.median(a)) if a.size else 0.0,
                                     "p95": float(np.percentile(a, 95)) if a.size else 0.0}})
    L = binding.layers
    gv, gf = owner[L.vertex], owner[F[L.face, 0]]
    pairs = []
    for i in range(n):
        for j in range(i + 1, n):
            between = ((gv == i) & (gf == j)) | ((gv == j) & (gf == i))
            row = {"a": i, "b": j, "crossings": {"source": int(src[i, j]), "final": int(now[i, j]),
                                                 "new": int(new[i, j])},
                   "layer_pairs": {"pairs": int(between.sum())}}
            if pre is not None:
                row["crossings"]["before_repair"] = int(pre[i, j])
            if violated_layers is not None:
                row["layer_pairs"]["violated"] = int((violated_layers & between).sum())
            pairs.append(row)
    return garments, pairs
