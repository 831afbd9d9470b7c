"""Contacts a garment must keep as surfaces: body vertices under garment faces, and layers of the garment over one
another.

Brouet et al.'s constraint <p~ - p_m, d_q> >= eps keeps garment *vertices* off the body; a garment triangle can still
let the body through between its vertices (the body bulges, garment triangles are several body edges wide), and one
layer of the garment can pass through another. Both are recorded once, at bind time, as pairs whose relation the
target must keep:

- **Coverage** (body vertex b, garment face f, barycentric point beta): the line through b along its outward normal
  meets f within ``reach`` outside the skin (or, where the source lets the skin through the garment, within ``depth``
  inside it); the first such face is the layer closest to the skin. On a target: <sum_j beta_j x_j - b^, n^_b> >= eps,
  n^_b the target body's normal at b: a linear inequality in the face's vertices.
- **Layers** (garment vertex v, garment face f, beta, side s): the line through v along the garment's normal meets a
  face f that is not within ``rings`` edge rings of v, within ``reach``, and the segment between them does not pass
  through the body. On a target: s <x_v - sum_j beta_j x_j, n_f> >= min(source gap, eps), n_f the face's current
  normal. The side comes from the source; where the source already passes through itself (v on the other side of f
  than most of its neighbours' pairs with the same part) the neighbours' majority decides, which resolves the
  intersection where the layer order is clear.

:class:`Contacts` holds them, with one row per garment vertex for Brouet et al.'s constraint and the real skin, as
the rows of the constrained step 2 (:class:`~dresser.garment.shape.ConstrainedSolve`).
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np
import scipy.sparse as sp

from ..geometry.normals import face_normals, vertex_normals
from ..geometry.pushout import way_out


def segment_hits(V, F, A, B):
    """Every hit of the segments ``A -> B (q, 3)`` with triangles ``F`` over ``V``: (segment (h,), triangle (h,),
    t (h,)), sorted by segment then t. libigl's AABB ray casts (single-precision hit tests: a hit exactly on an
    edge may be missed; used where a pair is only *recorded*, the exact tests come later), much faster than
    :meth:`~dresser.geometry.surface.TriangleIndex.segment_hits` for segments much longer than the triangles."""
    V = np.ascontiguousarray(V, np.float64)
    F = np.ascontiguousarray(F, np.int64)
    empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
    if A.shape[0] == 0 or F.shape[0] == 0:
        return empty
    tree = igl.AABB()
    tree.init(V, F)
    hits = tree.intersect_ray(V, F, np.ascontiguousarray(A, np.float64), np.ascontiguousarray(B - A, np.float64))
    count = np.fromiter((len(h) for h in hits), np.int64, len(hits))
    if count.sum() == 0:
        return empty
    flat = np.array([x[:2] for h in hits for x in h], np.float64).reshape(-1, 2)
    seg = np.repeat(np.arange(len(hits)), count)
    tri, t = flat[:, 0].astype(np.int64), flat[:, 1]
    keep = (t >= 0.0) & (t <= 1.0)
    seg, tri, t = seg[keep], tri[keep], t[keep]
    order = np.lexsort((t, seg))
    return seg[order], tri[order], t[order]


def _barycentric(Q, P):
    """(q, 3) barycentric coordinates of points ``Q (q, 3)`` in triangles ``P (q, 3, 3)``, clipped into the
    triangle (a hit on an edge may round just outside)."""
    b = igl.barycentric_coordinates(np.ascontiguousarray(Q), *(np.ascontiguousarray(P[:, k]) for k in range(3)))
    b = np.clip(b, 0.0, 1.0)
    return b / np.maximum(b.sum(axis=1, keepdims=True), 1e-300)


@dataclass(frozen=True, eq=False)
class Coverage:
    """Body vertices ``body_vertex (c,)`` under garment faces ``face (c,)`` at ``bary (c, 3)``; ``height (c,)`` the
    source's signed distance of that garment point above the body vertex along its normal (< 0: skin through)."""

    body_vertex: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    height: np.ndarray


def find_coverage(body_V, body_F, garment_V, garment_F, *, depth, reach, min_cos=0.25, faces=None):
    """The garment face over every body vertex it covers (see the module docstring).

    ``min_cos``: hits whose garment face makes a steeper angle with the body normal (a grazing line) are left out;
    a face seen edge-on from the body vertex does not cover it. ``faces``: the garment triangles that may cover
    (all by default).
    """
    N = vertex_normals(body_V, body_F)
    used = np.flatnonzero(np.linalg.norm(N, axis=1) > 0)
    faces = np.arange(garment_F.shape[0]) if faces is None else np.asarray(faces, np.int64)
    A = body_V[used] - depth * N[used]
    B = body_V[used] + reach * N[used]
    seg, tri, t = segment_hits(garment_V, garment_F[faces], A, B)
    tri = faces[tri]
    if seg.size:
        fn = face_normals(garment_V, garment_F)
        facing = np.abs(np.einsum("qd,qd->q", fn[tri], N[used[seg]])) >= min_cos
        seg, tri, t = seg[facing], tri[facing], t[facing]
    first = np.flatnonzero(np.r_[True, seg[1:] != seg[:-1]]) if seg.size else np.zeros(0, np.int64)
    seg, tri, t = seg[first], tri[first], t[first]
    b = used[seg]
    Q = A[seg] + t[:, None] * (B[seg] - A[seg])
    bary = _barycentric(Q, garment_V[garment_F[tri]])
    height = t * (reach + depth) - depth
    return Coverage(b.astype(np.int64), tri.astype(np.int64), bary, height)


@dataclass(frozen=True, eq=False)
class Layers:
    """Garment vertices ``vertex (l,)`` over (``side`` +1) or under (-1) garment faces ``face (l,)`` of another
    part, at ``bary (l, 3)``; ``gap (l,)`` the distance to keep on a target: min(source gap, margin);
    """

    vertex: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    side: np.ndarray
    gap: np.ndarray


def ring_neighbourhood(F, n, rings):
    """(n, n) bool CSR: vertices within ``rings`` edges of each other (the diagonal included)."""
    A = igl.adjacency_matrix(np.asarray(F, np.int64)).astype(bool)
    if A.shape[0] < n:
        A = sp.csr_matrix((A.data, A.indices, np.r_[A.indptr, np.full(n - A.shape[0], A.indptr[-1])]),
                          shape=(n, n))
    R = (A + sp.identity(n, dtype=bool, format="csr")).astype(bool)
    step = R.copy()
    for _ in range(rings - 1):
        R = (R @ step).astype(bool)
    return R.tocsr()


def _in_rows(R, rows, cols):
    """(q,) bool: is ``R[rows[i], cols[i]]`` set (sorted-index lookup, no dense gathers)."""
    R.sort_indices()
    start, stop = R.indptr[rows], R.indptr[rows + 1]
    # binary search of each column within its row's slice
    keys = R.indices
    lo, hi = start.copy(), stop.copy()
    while True:
        active = lo < hi
        if not active.any():
            break
        mid = (lo + hi) // 2
        go_right = active & (keys[np.minimum(mid, keys.size - 1)] < cols)
        lo = np.where(go_right, mid + 1, lo)
        hi = np.where(active & ~go_right, mid, hi)
    return (lo < stop) & (keys[np.minimum(lo, keys.size - 1)] == cols)


def near_triangle(R, v, corners):
    """(q,) bool: is vertex ``v[i]`` within the ring neighbourhood ``R`` (:func:`ring_neighbourhood`) of a corner
    of triangle ``corners[i]`` (q, 3)."""
    return _in_rows(R, v, corners[:, 0]) | _in_rows(R, v, corners[:, 1]) | _in_rows(R, v, corners[:, 2])


def find_layers(garment_V, garment_F, *, reach, margin, rings=2, body=None, exclude=None, neighbourhood=None):
    """Layer pairs of a garment (see the module docstring). With ``body`` (a
    :class:`~dresser.geometry.surface.Surface`), pairs whose connecting segment passes through the body are left
    out (a strap and the back panel seen through the shoulder are not layers). ``exclude (k,)`` bool: vertices that
    take part in no pair (nor their triangles). ``neighbourhood``: :func:`ring_neighbourhood` with ``rings``, if it
    is at hand."""
    V = np.ascontiguousarray(garment_V, np.float64)
    F = np.asarray(garment_F, np.int64)
    k = V.shape[0]
    N = vertex_normals(V, F)
    used = np.flatnonzero(np.linalg.norm(N, axis=1) > 0)
    A = V[used] - reach * N[used]
    B = V[used] + reach * N[used]
    seg, tri, t = segment_hits(V, F, A, B)
    v = used[seg]
    if exclude is not None:
        keep = ~exclude[v] & ~exclude[F[tri]].any(axis=1)
        v, tri, t = v[keep], tri[keep], t[keep]
    R = ring_neighbourhood(F, k, rings) if neighbourhood is None else neighbourhood
    near = near_triangle(R, v, F[tri])
    v, tri, t = v[~near], tri[~near], t[~near]
    s = (2.0 * t - 1.0) * reach  # signed distance along the vertex normal
    # the nearest face on each side of the vertex
    side = np.where(s >= 0, 1, -1)
    order = np.lexsort((np.abs(s), side, v))
    v, tri, s, side = v[order], tri[order], s[order], side[order]
    first = np.flatnonzero(np.r_[True, (v[1:] != v[:-1]) | (side[1:] != side[:-1])]) if v.size else v
    v, tri, s = v[first], tri[first], s[first]
    if body is not None and v.size:
        through = np.zeros(v.size, bool)
        hit_seg = segment_hits(body.Vc, body.Fc, V[v], V[v] + s[:, None] * N[v])[0]
        through[hit_seg] = True
        v, tri, s = v[~through], tri[~through], s[~through]
    P = V[F[tri]]
    Q = V[v] + s[:, None] * N[v]
    bary = _barycentric(Q, P)
    c = np.einsum("qk,qkd->qd", bary, P)
    fn = face_normals(V, F)[tri]
    offset = np.einsum("qd,qd->q", V[v] - c, fn)
    side = np.where(offset >= 0, 1, -1)
    side = _majority_side(v, tri, side, F, R)
    gap = np.minimum(np.abs(offset), margin)
    return Layers(v.astype(np.int64), tri.astype(np.int64), bary, side.astype(np.int64), gap)


def _majority_side(v, tri, side, F, R):
    """Each pair's side, replaced by the majority of the pairs of the vertex's ring neighbours with faces near the
    same face (the source's own intersections have a minority side: a vertex poking through a panel)."""
    if v.size == 0:
        return side
    # pairs are "the same contact" when their vertices are ring neighbours and their faces share a ring
    # neighbourhood: compare through the faces' first vertices
    Rv = R[v][:, v]  # (q, q) vertex neighbourhood among the pairs' vertices
    fv = F[tri, 0]
    Rf = R[fv][:, fv]
    M = Rv.multiply(Rf).tocsr()
    vote = M @ side.astype(np.float64)
    return np.where(vote > 0, 1, np.where(vote < 0, -1, side)).astype(np.int64)


VERTEX, PLANE, LAYER = 0, 1, 2  # kinds of contact rows


def _onto_halfspace(z, i, point, normal, offset):
    """Project rows ``i`` of ``z`` (in place) onto <z - point, normal> >= offset (unit normals)."""
    gap = np.einsum("qd,qd->q", z[i] - point, normal) - offset
    low = gap < 0
    z[i[low]] -= gap[low, None] * normal[low]


class Contacts:
    """The contact rows of a garment on one target, for the constrained step 2 (:class:`~.shape.ConstrainedSolve`).

    Every row r is a linear combination c_r(x) = sum_s coef[r, s] x[slots[r, s]] of up to four garment vertices
    that must stay in a feasible set, by kind:

    - VERTEX (one per garment vertex, rows 0..k-1): Brouet et al.'s <x - p_m, d_q> >= eps and the real skin
      (outside it by the margin, linearized at the closest skin point where :meth:`check_skin` found the vertex near);
    - PLANE: <c_r(x) - point_r, normal_r> >= eps with a fixed point and normal: a covered body vertex under a
      garment face, or a point of a garment edge that was found inside the body;
    - LAYER: side_r <c_r(x), n_f(x)> >= gap_r, c_r = vertex minus face point and n_f the face's current normal.

    The binding's coverage and layer pairs become the PLANE and LAYER rows (:meth:`add_plane_rows`,
    :meth:`add_layer_rows`). :meth:`project` gives the closest feasible value of each asked row.
    """

    def __init__(self, coverage, layers, F, body_V, body_N, reference, margin, tracker=None):
        self.F = F
        self.margin = margin
        self.p_m, self.d_q = reference
        self.tracker = tracker
        #: vertices held only by the real skin, not by Brouet et al.'s reference surface (stiff pieces placed as a
        #: whole: step 1's per-vertex references would bend them where the real skin is far)
        self.skin_only = None
        k = self.p_m.shape[0]
        self.k = k
        # the real skin, linearized where a vertex came near it (see check_skin): a half-space per such vertex
        self.skin_point = np.zeros((k, 3))
        self.skin_normal = np.zeros((k, 3))
        self.near_skin = np.zeros(k, bool)
        self.kind = np.full(k, VERTEX, np.int8)
        self.slots = np.zeros((k, 4), np.int64)
        self.slots[:, 0] = np.arange(k)
        self.coef = np.zeros((k, 4))
        self.coef[:, 0] = 1.0
        self.point = np.zeros((k, 3))
        self.normal = np.zeros((k, 3))
        self.face = np.full(k, -1, np.int64)
        self.side = np.zeros(k)
        self.gap = np.zeros(k)
        cov = np.ascontiguousarray(coverage.body_vertex)
        self.cov_rows = self.add_plane_rows(F[coverage.face], coverage.bary, body_V[cov], body_N[cov])
        self.layer_rows = self.add_layer_rows(layers.vertex, layers.face, layers.bary, layers.side, layers.gap)

    def _append(self, kind, slots, coef, point=None, normal=None, face=None, side=None, gap=None):
        q = slots.shape[0]
        start = self.n_rows
        z3 = np.zeros((q, 3))
        self.kind = np.concatenate([self.kind, np.full(q, kind, np.int8)])
        self.slots = np.concatenate([self.slots, slots])
        self.coef = np.concatenate([self.coef, coef])
        self.point = np.concatenate([self.point, z3 if point is None else point])
        self.normal = np.concatenate([self.normal, z3 if normal is None else normal])
        self.face = np.concatenate([self.face, np.full(q, -1, np.int64) if face is None else face])
        self.side = np.concatenate([self.side, np.zeros(q) if side is None else side])
        self.gap = np.concatenate([self.gap, np.zeros(q) if gap is None else gap])
        return np.arange(start, start + q)

    def add_plane_rows(self, corners, weights, point, normal):
        """Rows <sum_j weights_j x[corners_j] - point, normal> >= eps; ``corners (q, c)``, ``weights (q, c)`` with
        c <= 4. Returns their indices."""
        q, c = corners.shape
        slots = np.zeros((q, 4), np.int64)
        coef = np.zeros((q, 4))
        slots[:, :c] = corners
        coef[:, :c] = weights
        return self._append(PLANE, slots, coef, point=np.asarray(point, np.float64),
                            normal=np.asarray(normal, np.float64))

    def add_layer_rows(self, vertex, face, bary, side, gap):
        """Rows side <x_v - sum_j bary_j x_j, n_face> >= gap (``face`` indexes the garment triangles)."""
        q = np.asarray(vertex).size
        slots = np.zeros((q, 4), np.int64)
        coef = np.zeros((q, 4))
        slots[:, 0] = vertex
        coef[:, 0] = 1.0
        slots[:, 1:] = self.F[face]
        coef[:, 1:] = -np.asarray(bary)
        return self._append(LAYER, slots, coef, face=np.asarray(face, np.int64),
                            side=np.asarray(side, np.float64), gap=np.asarray(gap, np.float64))

    @property
    def n_rows(self):
        return self.slots.shape[0]

    def values(self, x, rows=None):
        """(q, 3) c_r(x) of ``rows`` (all by default)."""
        rows = np.arange(self.n_rows) if rows is None else rows
        return np.einsum("qs,qsd->qd", self.coef[rows], x[self.slots[rows]])

    def check_skin(self, x):
        """Find the vertices inside the real skin or within twice the margin of it at ``x`` (exact inside tests
        through the tracker) and give each a half-space: its closest skin point and the way out there.
        Returns how many vertices are inside."""
        tr = self.tracker
        ins = tr(x)
        lb = tr.lower_bound(x)
        cand = np.flatnonzero(ins | (lb < 2.0 * self.margin))
        self.near_skin[:] = False
        if cand.size == 0:
            return 0
        C, d, u = way_out(tr.surface, x[cand], ins[cand])
        close = ins[cand] | (d < 2.0 * self.margin)
        v = cand[close]
        self.near_skin[v] = True
        self.skin_point[v] = C[close]
        self.skin_normal[v] = u[close]
        return int(ins.sum())

    def project(self, x, rows, q):
        """Closest feasible values (len(rows), 3) of row values ``q`` (len(rows), 3) at garment positions ``x`` (the
        layer rows' face normals come from ``x``); rows already feasible keep their value."""
        z = q.copy()
        kind = self.kind[rows]
        i = np.flatnonzero(kind == VERTEX)
        if i.size:
            v = rows[i]
            for _ in range(2):  # two half-spaces (reference surface, real skin): alternate projections
                ref = i if self.skin_only is None else i[~self.skin_only[v]]
                _onto_halfspace(z, ref, self.p_m[rows[ref]], self.d_q[rows[ref]], self.margin)
                s = self.near_skin[v]
                if not s.any():
                    break
                _onto_halfspace(z, i[s], self.skin_point[v[s]], self.skin_normal[v[s]], self.margin)
        i = np.flatnonzero(kind == PLANE)
        if i.size:
            _onto_halfspace(z, i, self.point[rows[i]], self.normal[rows[i]], self.margin)
        i = np.flatnonzero(kind == LAYER)
        if i.size:
            r = rows[i]
            fn = face_normals(x, self.F[self.face[r]]) * self.side[r, None]
            _onto_halfspace(z, i, 0.0, fn, self.gap[r])
        return z

    def violated(self, x, tol, rows=None):
        """(q,) bool: ``rows`` (all by default) whose value is farther than ``tol`` from their feasible set."""
        rows = np.arange(self.n_rows) if rows is None else rows
        q = self.values(x, rows)
        return np.linalg.norm(self.project(x, rows, q) - q, axis=1) > tol

    def count_violations(self, x, tol=1e-9):
        """Violated rows at ``x`` by what they keep: 'vertex', 'coverage', 'layers'."""
        bad = self.violated(x, tol)
        return {"vertex": int(bad[:self.k].sum()), "coverage": int(bad[self.cov_rows].sum()),
                "layers": int(bad[self.layer_rows].sum())}

    def weights(self, stiffness, rows):
        """(q,) penalty weight of ``rows``: ``stiffness (k,)`` per vertex, averaged over the row's vertices."""
        w = np.abs(self.coef[rows])
        return (w * stiffness[self.slots[rows]]).sum(axis=1) / np.maximum(w.sum(axis=1), 1e-300)
