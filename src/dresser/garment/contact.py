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
  face f that is not within ``rings`` edge rings of v, within ``reach``. On a target: s <x_v - sum_j beta_j x_j, n_f>
  >= min(source gap, eps), n_f the face's current normal. The side comes from the source; where the source already
  passes through itself (v on the other side of f than most of its neighbours' pairs with the same part) the
  neighbours' majority decides, which resolves the intersection where the layer order is clear.

:class:`ContactProjector` enforces them inside the step-2 iterations (after every global step: Jacobi-averaged
projections onto each violated half-space, a few sweeps), with the reference constraint of Brouet et al. and the
real skin, so the shape step sees and smooths every correction; :mod:`.transfer` verifies the result exactly.
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np
import scipy.sparse as sp

from ..geometry.surface import TriangleIndex


def vertex_normals(V, F):
    """(n, 3) area-weighted unit vertex normals of triangles ``F`` over ``V`` (zero for unused vertices)."""
    V = np.ascontiguousarray(V, np.float64)
    P = V[F]
    c = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    N = np.zeros_like(V)
    for k in range(3):
        N[:, k] = np.bincount(F.ravel(), weights=np.repeat(c[:, k], 3), minlength=V.shape[0])
    n = np.linalg.norm(N, axis=1, keepdims=True)
    return np.where(n > 0, N / np.maximum(n, 1e-300), 0.0)


def face_normals(V, F):
    P = V[F]
    c = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    n = np.linalg.norm(c, axis=1, keepdims=True)
    return c / np.maximum(n, 1e-300)


def _first_hits(index, A, B):
    """For segments A -> B (q, 3) against ``index``: (segment (h,), triangle (h,), t (h,)) of every hit, sorted by
    segment then t."""
    seg, tri, t, _ = index.segment_hits(A, B)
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
    index = TriangleIndex(garment_V[garment_F[faces]])
    A = body_V[used] - depth * N[used]
    B = body_V[used] + reach * N[used]
    seg, tri, t = _first_hits(index, A, B)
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
    ``outer (l,)``: the vertex is the layer farther from the body (it takes most of a correction)."""

    vertex: np.ndarray
    face: np.ndarray
    bary: np.ndarray
    side: np.ndarray
    gap: np.ndarray
    outer: np.ndarray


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


def find_layers(garment_V, garment_F, body_distance, *, reach, margin, rings=2, body=None, exclude=None):
    """Layer pairs of a garment (see the module docstring); ``body_distance (k,)`` the source distance of every
    garment vertex to the body (which of two layers is the outer one). With ``body`` (a
    :class:`~dresser.geometry.surface.Surface`), pairs whose connecting segment passes through the body are left
    out (a strap and the back panel seen through the shoulder are not layers). ``exclude (k,)`` bool: vertices that
    take part in no pair (nor their triangles)."""
    V = np.ascontiguousarray(garment_V, np.float64)
    F = np.asarray(garment_F, np.int64)
    k = V.shape[0]
    N = vertex_normals(V, F)
    used = np.flatnonzero(np.linalg.norm(N, axis=1) > 0)
    index = TriangleIndex(V[F])
    A = V[used] - reach * N[used]
    B = V[used] + reach * N[used]
    seg, tri, t, _ = index.segment_hits(A, B)
    v = used[seg]
    if exclude is not None:
        keep = ~exclude[v] & ~exclude[F[tri]].any(axis=1)
        v, tri, t = v[keep], tri[keep], t[keep]
    R = ring_neighbourhood(F, k, rings)
    near = _in_rows(R, v, F[tri, 0]) | _in_rows(R, v, F[tri, 1]) | _in_rows(R, v, F[tri, 2])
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
        hit_seg = body.segment_hits(V[v], V[v] + s[:, None] * N[v])[0]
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
    db_face = np.einsum("qk,qk->q", bary, body_distance[F[tri]])
    outer = body_distance[v] >= db_face
    return Layers(v.astype(np.int64), tri.astype(np.int64), bary, side.astype(np.int64), gap, outer)


def _majority_side(v, tri, side, F, R):
    """Each pair's side, replaced by the majority of the pairs of the vertex's ring neighbours with faces near the
    same face (the source's own intersections have a minority side: a vertex poking through a panel)."""
    if v.size == 0:
        return side
    # pairs are "the same contact" when their vertices are ring neighbours and their faces share a ring
    # neighbourhood: compare through the faces' first vertices
    q = v.size
    Rv = R[v][:, v]  # (q, q) vertex neighbourhood among the pairs' vertices
    fv = F[tri, 0]
    Rf = R[fv][:, fv]
    M = Rv.multiply(Rf).tocsr()
    vote = M @ side.astype(np.float64)
    return np.where(vote > 0, 1, np.where(vote < 0, -1, side)).astype(np.int64)


class Contacts:
    """The contact rows of a garment on one target, for the constrained step 2 (see :mod:`.shape`).

    Every row r is a linear combination c_r(x) = sum_s coef[r, s] x[slots[r, s]] of up to four garment vertices
    that must stay in a feasible set: vertex rows (one per garment vertex: Brouet et al.'s <x - p_m, d_q> >= eps and,
    with ``skin``, outside the real target skin by the margin), coverage rows (the garment point over a body vertex,
    eps above it along the body normal), layer rows (vertex minus face point, on its side by the pair's gap).
    :meth:`project` gives the closest feasible value of each asked row (the local step of the constraint).
    """

    def __init__(self, coverage, layers, F, body_V, body_N, reference, margin, tracker=None):
        self.cov, self.lay, self.F = coverage, layers, F
        self.margin = margin
        self.p_m, self.d_q = reference
        self.tracker = tracker
        k = self.p_m.shape[0]
        self.k = k
        # the real skin, linearized where a vertex came near it (see check_skin): a half-space per such vertex
        self.skin_point = np.zeros((k, 3))
        self.skin_normal = np.zeros((k, 3))
        self.near_skin = np.zeros(k, bool)
        self.b = body_V[coverage.body_vertex]
        self.n = body_N[coverage.body_vertex]
        c, l = coverage.face.size, layers.face.size
        slots = np.zeros((k + c + l, 4), np.int64)
        coef = np.zeros((k + c + l, 4))
        slots[:k, 0] = np.arange(k)
        coef[:k, 0] = 1.0
        slots[k:k + c, :3] = F[coverage.face]
        coef[k:k + c, :3] = coverage.bary
        slots[k + c:, 0] = layers.vertex
        coef[k + c:, 0] = 1.0
        slots[k + c:, 1:] = F[layers.face]
        coef[k + c:, 1:] = -layers.bary
        self.slots, self.coef = slots, coef
        self.kind_slices = {"vertex": slice(0, k), "coverage": slice(k, k + c), "layers": slice(k + c, k + c + l)}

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
        skin = tr.surface
        Q = np.ascontiguousarray(x[cand])
        C, N = skin.closest_filled(Q)
        out = Q - C
        d = np.linalg.norm(out, axis=1, keepdims=True)
        u = np.where(d > 1e-12, out / np.maximum(d, 1e-300), N)
        u[ins[cand]] *= -1.0
        close = ins[cand] | (d[:, 0] < 2.0 * self.margin)
        v = cand[close]
        self.near_skin[v] = True
        self.skin_point[v] = C[close]
        self.skin_normal[v] = u[close]
        return int(ins.sum())

    def project(self, x, rows, q):
        """Closest feasible values (len(rows), 3) of row values ``q`` (len(rows), 3) at garment positions ``x`` (the
        layer rows' face normals come from ``x``); rows already feasible keep their value."""
        z = q.copy()
        k, c = self.k, self.cov.face.size
        vert = rows < k
        if vert.any():
            i = np.flatnonzero(vert)
            v = rows[i]
            for _ in range(2):  # two half-spaces (reference surface, real skin): alternate projections
                gap = np.einsum("qd,qd->q", z[i] - self.p_m[v], self.d_q[v]) - self.margin
                low = gap < 0
                z[i[low]] -= gap[low, None] * self.d_q[v[low]]
                s = self.near_skin[v]
                if not s.any():
                    break
                j, w = i[s], v[s]
                gap = np.einsum("qd,qd->q", z[j] - self.skin_point[w], self.skin_normal[w]) - self.margin
                low = gap < 0
                z[j[low]] -= gap[low, None] * self.skin_normal[w[low]]
        cov = (rows >= k) & (rows < k + c)
        if cov.any():
            i = np.flatnonzero(cov)
            r = rows[i] - k
            gap = np.einsum("qd,qd->q", z[i] - self.b[r], self.n[r]) - self.margin
            low = gap < 0
            z[i[low]] -= gap[low, None] * self.n[r[low]]
        lay = rows >= k + c
        if lay.any():
            i = np.flatnonzero(lay)
            r = rows[i] - k - c
            P = x[self.F[self.lay.face[r]]]
            fn = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
            fn /= np.maximum(np.linalg.norm(fn, axis=1, keepdims=True), 1e-300)
            fn *= self.lay.side[r, None]
            gap = np.einsum("qd,qd->q", z[i], fn) - self.lay.gap[r]
            low = gap < 0
            z[i[low]] -= gap[low, None] * fn[low]
        return z

    def violated(self, x, tol):
        """(n_rows,) bool: rows whose value is farther than ``tol`` from their feasible set at ``x``."""
        rows = np.arange(self.n_rows)
        q = self.values(x, rows)
        return np.linalg.norm(self.project(x, rows, q) - q, axis=1) > tol

    def count_violations(self, x, tol=1e-9):
        bad = self.violated(x, tol)
        return {name: int(bad[sl].sum()) for name, sl in self.kind_slices.items()}

    def weights(self, stiffness):
        """(n_rows,) penalty weight of every row: ``stiffness (k,)`` per vertex, averaged over the row's vertices."""
        w = np.abs(self.coef)
        return (w * stiffness[self.slots]).sum(axis=1) / np.maximum(w.sum(axis=1), 1e-300)
