"""The repairs after step 2 (what the constrained solve leaves), in passes with the body last.

Data flow::

    run_repairs(binding, V, ...)                          up to three passes, until the body check moves nothing
      folds    = smooth_folds: the displacement from the source smoothed around new crossings within a few edge
                 rings (a fold, not a layer)
      layers   = untangle: new self-intersections (edge-triangle pairs the source does not have) pushed apart, the
                 outer layer outward
      parts    = rigid parts seated on their hosts again (parts.py)
      body     = verify: exact edge-triangle tests both ways (garment edges through body triangles, body edges
                 through garment triangles) plus every vertex's inside test; offenders move outward with a smooth
                 falloff over their piece, until clean

``V (k, 3) float64`` are the garment's positions throughout; every repair returns new positions and its counts.
"""

from __future__ import annotations

import numpy as np

from ..geometry.pushout import push_out, way_out
from .contact import face_normals, near_triangle
from .parts import seat


def run_repairs(binding, V, selfx, bodyx, body, skin, body_N, tracker, outward):
    """Folds, layers, parts and the body, in up to three passes (the body's pushes can fold or cross cloth again:
    the body check always last). ``selfx`` / ``bodyx``: the garment's self and body/garment
    :class:`~dresser.geometry.intersections.CrossingTracker` at ``V``; ``body_N (n, 3)``: the body's vertex normals;
    ``outward (k, 3)``: away from the body at every garment vertex.

    Returns (V, fixes, layer_fixes, crossings): the body verification's counts summed over the passes, the layer
    repair's (folds, untangling, part lifts, passes), and the body/garment crossings at the returned ``V``."""
    lifts = np.zeros(binding.parts.count)
    layer_fixes = {"passes": 0}
    fixes = None
    for p in range(3):
        V, fold_fixes = smooth_folds(binding, V, selfx, skin, tracker)
        V, apart = untangle(binding, V, selfx, outward, between=True)  # an outfit's garments first
        V, untangled = untangle(binding, V, selfx, outward)
        if binding.owner is not None:
            untangled["between_garments"] = apart
        if binding.parts.count:  # the repairs moved the hosts: the parts sit on them again
            G = binding.garment
            V, lifts = seat(binding.parts, G.V, binding.parts.place(G.V, V, G.F), G.F, binding.part_crossings,
                            0.25 * binding.margin, 4.0 * binding.margin)
        V, verified, cr_body = verify(binding, V, bodyx, body, skin, body_N, tracker)
        layer_fixes["passes"] = p + 1
        layer_fixes["part_lifts"] = np.asarray(lifts).tolist()
        if p == 0:
            layer_fixes.update(untangled)
            layer_fixes["folds"] = fold_fixes
            layer_fixes["new_before_repair"] = fold_fixes["new_found"]
            fixes = verified
        else:
            for key in ("vertices_pushed", "garment_edges_pushed", "garment_faces_pushed", "rounds"):
                fixes[key] += verified[key]
            fixes["left"] = verified["left"]
        moved = verified["vertices_pushed"] + verified["garment_edges_pushed"] + verified["garment_faces_pushed"]
        if moved == 0:
            break
    return V, fixes, layer_fixes, cr_body


def smooth_folds(binding, V, crossings, skin=None, tracker=None, rounds=8, rings=2, sweeps=10):
    """Unfold where the garment folds over itself locally: around every new crossing whose edge and triangle
    are within a few edge rings of each other (a fold, not a layer), the displacement from the source is
    smoothed (Jacobi averaging over neighbours, the rest of the garment held) until no such crossing is left.
    Smoothing the displacement and not the positions keeps the source's own shape there; the region grows by a
    ring every third round for a fold that stays; smoothed vertices that
    come inside the skin or nearer than the margin (``skin``, ``tracker`` given) go to the margin outside it.

    Returns (V, counts)."""
    F = binding.garment.F
    V0 = binding.garment.V
    k = V0.shape[0]
    A = binding.rings(1)
    deg = np.asarray(A.sum(axis=1)).ravel() - 1.0
    found = found_all = smoothed = r = 0
    for r in range(rounds):
        # a fold the first rounds could not take out gets a wider region
        R = binding.rings(rings + r // 3)
        e, tri, _ = new_self_crossings(binding, V, crossings)
        near = near_triangle(R, e[:, 0], F[tri])
        if r == 0:
            found, found_all = int(near.sum()), int(e.shape[0])
        if not near.any():
            break
        seeds = np.zeros(k, bool)
        seeds[e[near].ravel()] = True
        seeds[F[tri[near]].ravel()] = True
        region = np.asarray(R @ seeds.astype(np.float64) > 0).ravel() & ~binding.parts.vertex_mask
        u = V - V0
        for _ in range(sweeps):
            avg = (A @ u - u) / np.maximum(deg, 1.0)[:, None]
            u[region] = avg[region]
        V = V0 + u
        if skin is not None:
            idx = np.flatnonzero(region)
            ins = tracker(V)[idx]
            C, d, u = way_out(skin, V[idx], ins)
            close = ins | (d < binding.margin)
            V[idx[close]] = C[close] + binding.margin * u[close]
        smoothed += int(region.sum())
    return V, {"new_found": found_all, "folds_found": found, "vertices_smoothed": smoothed, "rounds": r + 1}


def untangle(binding, V, crossings, outward, rounds=6, between=False):
    """Push apart the layers that cross each other where the source does not. For every edge-triangle pair
    crossing on the target and not in the source, the outer of the two (farther from the body in the source)
    moves outward (``outward (k, 3)``: away from the body at every vertex) until the edge is back on the side of
    the triangle it had in the source, plus half the margin; the falloff spreads the move over its piece. Pairs
    whose source side and layer order disagree (no clear order) are left alone, and a round that leaves as many
    new crossings as it found is not taken (near the source's own intersections, where a crossing only moves, a
    push often does not pay). Moving only outward never pushes cloth into the body. ``between`` (an outfit): only
    the crossings between two garments, a round taken when it leaves fewer of them and no more new crossings in all
    (the garments' own crossings, a shoe's hundreds, do not decide whether the shoe and the trousers part).

    Returns (V, counts)."""
    F = binding.garment.F
    V0 = binding.garment.V
    spread = binding.spreader()
    found = pushed = r = 0
    db = binding.body_distance
    R = binding.rings(2)
    e, tri, t = new_self_crossings(binding, V, crossings)
    owner = binding.owner if between else None
    if between and owner is None:
        return V, {"new_found": 0, "pushed": 0, "rounds": 0}

    def chosen(e, tri):
        return owner[e[:, 0]] != owner[F[tri, 0]] if owner is not None else np.ones(e.shape[0], bool)

    def own(e, tri):  # an outfit's new crossings within each garment
        within = ~chosen(e, tri)
        return np.bincount(owner[e[within, 0]], minlength=binding.n_garments)

    for r in range(rounds):
        # folds are the smoothing's; a layer is an edge and a triangle more than two rings apart
        far = ~(near_triangle(R, e[:, 0], F[tri])) & chosen(e, tri)
        count, total = int(far.sum()), int(e.shape[0])
        e_all, tri_all = e, tri
        e, tri, t = e[far], tri[far], t[far]
        if r == 0:
            found = int(e.shape[0])
        if e.shape[0] == 0:
            break
        # the edge's side of the triangle in the source
        P0 = V0[F[tri]]
        mid0 = 0.5 * (V0[e[:, 0]] + V0[e[:, 1]])
        side = np.sign(np.einsum("qd,qd->q", mid0 - P0.mean(axis=1), face_normals(V0, F[tri])))
        n = face_normals(V, F[tri]) * side[:, None]  # toward where the edge belongs
        h = V[e[:, 0]] + t[:, None] * (V[e[:, 1]] - V[e[:, 0]])
        wrong = np.maximum(-np.einsum("qd,qd->q", V[e[:, 0]] - h, n), -np.einsum("qd,qd->q", V[e[:, 1]] - h, n))
        need = np.maximum(wrong, 0.0) + 0.5 * binding.margin
        edge_outer = db[e].mean(axis=1) >= db[F[tri]].mean(axis=1)
        if binding.owner is not None:  # between two garments: the outer garment of the pair moves, as a whole
            ge, gt = binding.owner[e[:, 0]], binding.owner[F[tri, 0]]
            outer = _outer_garments(binding)
            across = ge != gt
            edge_outer[across] = outer[ge[across], gt[across]]
        idx, moves = [], []
        u_e = outward[e].mean(axis=1)
        u_f = outward[F[tri]].mean(axis=1)
        u = np.where(edge_outer[:, None], u_e, u_f)
        u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-300)
        # the mover must go the way the order asks: the edge toward +n, the triangle toward -n
        along = np.einsum("qd,qd->q", u, n) * np.where(edge_outer, 1.0, -1.0)
        ok = (side != 0) & (along > 0.3)
        d = (need / np.maximum(along, 0.3))[:, None] * u
        eo, fo = ok & edge_outer, ok & ~edge_outer
        if eo.any():
            idx += [e[eo, 0], e[eo, 1]]
            moves += [d[eo], d[eo]]
        if fo.any():
            for j in range(3):
                idx.append(F[tri[fo], j])
                moves.append(d[fo])
        if not idx:
            break
        idx, moves = np.concatenate(idx), np.concatenate(moves)
        taken = None
        for scale in (1.0, 0.5):  # the push, then half of it: a full push may carry a layer through the next one
            V_try = spread.apply(V, idx, scale * moves)
            e_try, tri_try, t_try = new_self_crossings(binding, V_try, crossings)
            fewer = int(chosen(e_try, tri_try).sum()) < count if between else e_try.shape[0] < total
            # (between garments: and no garment crossing itself more, which parting two garments could make)
            if fewer and not (between and (own(e_try, tri_try) > own(e_all, tri_all)).any()):
                taken = (V_try, e_try, tri_try, t_try)
                break
        if taken is None:  # a push that tangles more than it frees is not taken
            crossings.update(V)
            break
        V, e, tri, t = taken
        pushed += int(ok.sum())
    return V, {"new_found": found, "pushed": pushed, "rounds": r + 1}


def _outer_garments(binding):
    """(n, n) bool of an outfit: garment i lies over garment j (most of their layer pairs say so, the user's order
    where given: :func:`~dresser.garment.outfit.layer_order`); cached on the binding."""
    if "outer" not in binding.cache:
        from .outfit import layer_order

        n = binding.n_garments
        outer = np.zeros((n, n), bool)
        for row in layer_order(binding):
            a, b = row["a"], row["b"]
            outer[a, b] = row["a_over_b"] >= row["b_over_a"]
            outer[b, a] = not outer[a, b]
        binding.cache["outer"] = outer
    return binding.cache["outer"]


def new_self_crossings(binding, V, crossings):
    """The garment's edge-triangle crossings at ``V`` (``crossings`` keeps them current) that the source does not
    have, leaving out rigid parts: (edges (q, 2), triangles (q,), parameters (q,))."""
    F = binding.garment.F
    sc = crossings.update(V)
    e, tri = sc.pairs()
    t = np.concatenate([sc.a_t, sc.b_t])
    skip = binding.parts.vertex_mask
    new = (~np.isin(crossing_keys(sc, binding.garment.n_vertices, binding.garment.F.shape[0]), binding.source_self[0])
           & ~skip[e].any(axis=1) & ~skip[F[tri]].any(axis=1))
    return e[new], tri[new], t[new]


def crossing_keys(cr, k, m):
    """One int64 key per self-crossing (edge, triangle) of a garment with ``k`` vertices and ``m`` triangles."""
    e, tri = cr.pairs()
    return (np.minimum(e[:, 0], e[:, 1]) * k + np.maximum(e[:, 0], e[:, 1])) * m + tri


def verify(binding, V, crossings, body, skin, body_N, tracker, rounds=12):
    """Make the garment clean against the body as surfaces, exactly: no garment vertex inside (winding number),
    no garment edge through a body triangle, no body edge through a garment triangle (both tested by
    :func:`~dresser.geometry.intersections.mesh_crossings`). Offenders move out with a raised-cosine falloff
    over their piece: a vertex to the margin outside its closest skin point; a garment edge by the push that
    takes the middle of its inside stretch out; a garment triangle that a body edge passes through along that
    body edge's normal until both its ends are the margin behind it. The last round recomputes every vertex's
    winding number from scratch.

    Returns (V, counts, crossings): counts has the crossings found before the first push ('before'), what was
    pushed, the rounds, and the crossings left ('left': body edges, garment edges, inside vertices); crossings: the
    body/garment crossings at the returned ``V``."""
    spread = binding.spreader()
    F = binding.garment.F
    m = binding.margin
    pushed_v = pushed_ge = pushed_bf = 0
    before = None
    fresh = False
    for r in range(rounds):
        if fresh:
            tracker(V)
            ins = tracker.refresh()
        else:
            ins = tracker(V)
        cr = crossings.update(V)
        if before is None:
            before = {"body_edges": int(cr.b_tri.size), "garment_edges": int(cr.a_tri.size),
                      "inside_vertices": int(ins.sum())}
        idx, moves = [], []
        bad = np.flatnonzero(ins)
        if bad.size:
            idx.append(bad)
            moves.append(push_out(skin, V[bad], m))
            pushed_v += bad.size
        # garment edges through the body with both ends outside: the middle of the first inside stretch out
        ge, gt = cr.b_edges, cr.b_t
        both_out = ~ins[ge[:, 0]] & ~ins[ge[:, 1]] if ge.size else np.zeros(0, bool)
        ge, gt = ge[both_out], gt[both_out]
        if ge.shape[0]:
            e, t_mid = _inside_stretches(ge, gt, V.shape[0])
            Q = V[e[:, 0]] + t_mid[:, None] * (V[e[:, 1]] - V[e[:, 0]])
            d = push_out(skin, Q, m)
            idx += [e[:, 0], e[:, 1]]
            moves += [d, d]
            pushed_ge += e.shape[0]
        # body edges through garment triangles: the triangle goes out along the edge's normal
        be, bt = cr.a_edges, cr.b_tri
        if be.shape[0]:
            n = body_N[be[:, 0]] + body_N[be[:, 1]]
            n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
            h = body.V[be[:, 0]] + cr.a_t[:, None] * (body.V[be[:, 1]] - body.V[be[:, 0]])
            depth = np.maximum(np.einsum("qd,qd->q", body.V[be[:, 0]] - h, n),
                               np.einsum("qd,qd->q", body.V[be[:, 1]] - h, n))
            d = (np.maximum(depth, 0.0) + m)[:, None] * n
            corners = F[bt]
            for j in range(3):
                idx.append(corners[:, j])
                moves.append(d)
            pushed_bf += be.shape[0]
        if not idx:
            if fresh:
                break
            fresh = True  # clean by the tracker: confirm with a full winding-number pass
            continue
        fresh = False
        V_new = spread.apply(V, np.concatenate(idx), np.concatenate(moves))
        V = carry_layers(binding, V, V_new, spread)
    else:
        tracker(V)
        ins = tracker.refresh()
        cr = crossings.update(V)
    left = {"body_edges": int(cr.b_tri.size), "garment_edges": int(cr.a_tri.size),
            "inside_vertices": int(ins.sum())}
    return V, {"before": before, "vertices_pushed": int(pushed_v), "garment_edges_pushed": int(pushed_ge),
               "garment_faces_pushed": int(pushed_bf), "rounds": r + 1, "left": left}, cr


def carry_layers(binding, V_old, V, spread, rounds=3):
    """After a push of the body repair (``V_old`` -> ``V``): the layers over what moved move with it. A layer pair
    (vertex over a face, :class:`~dresser.garment.contact.Layers`) that the push brought nearer than its gap (the
    face pushed into the layer above it, or a vertex into the layer above it) moves the one that was pushed less by
    the deficit along the face's normal, away from the other, so cloth pushed out of the body never goes through the
    cloth over it; a few rounds for layers stacked on layers. Returns V."""
    L = binding.layers
    if L.vertex.size == 0:
        return V
    F = binding.garment.F
    corners = F[L.face]

    def deficit(X):
        c = np.einsum("qk,qkd->qd", L.bary, X[corners])
        n = face_normals(X, corners) * L.side[:, None]
        return L.gap - np.einsum("qd,qd->q", X[L.vertex] - c, n), n

    d_old, _ = deficit(V_old)
    for _ in range(rounds):
        d_new, n = deficit(V)
        worse = (d_new > 0) & (d_new > d_old + 1e-12)
        if not worse.any():
            break
        D = V - V_old
        move_v = np.linalg.norm(D[L.vertex], axis=1)
        move_f = np.linalg.norm(np.einsum("qk,qkd->qd", L.bary, D[corners]), axis=1)
        i = np.flatnonzero(worse)
        need = (d_new[i] - np.maximum(d_old[i], 0.0))[:, None] * n[i]
        by_v = move_v[i] <= move_f[i]  # the face was pushed into the vertex: the vertex goes on
        idx = [L.vertex[i[by_v]]] + [corners[i[~by_v], j] for j in range(3)]
        moves = [need[by_v]] + [-need[~by_v]] * 3
        V = spread.apply(V, np.concatenate(idx), np.concatenate(moves))
    return V


def _inside_stretches(edges, t, k):
    """One (edge, parameter) per crossing edge: the middle between its first crossing and the next one (or its
    far end). ``edges (q, 2)`` with the crossings' parameters ``t (q,)``, possibly several per edge."""
    key = edges[:, 0] * k + edges[:, 1]
    order = np.lexsort((t, key))
    key, edges, t = key[order], edges[order], t[order]
    first = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    nxt = np.minimum(first + 1, key.size - 1)
    t_out = np.where((nxt > first) & (key[nxt] == key[first]), t[nxt], 1.0)
    return edges[first], 0.5 * (t[first] + t_out)

