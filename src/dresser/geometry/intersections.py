"""Exact intersections of triangle meshes as surfaces: which edges of one mesh pass through triangles of another
(or of the same mesh), in double precision.

A garment can have every vertex outside the body and still show skin: the body bulges between garment vertices, so
body edges pass through garment triangles; layers of one garment can pass through each other the same way. The
test here is what the eye sees: two triangles meet exactly when an edge of one passes through the other (for
triangles in general position), so checking the edges of each triangle of a candidate pair against the other finds
every meeting, both ways.

Candidate pairs are the triangles whose bounding boxes overlap (a uniform grid, compiled:
:mod:`dresser.kernels.crossings`); the narrow phase is the predicate of :func:`segment_crosses_triangle`
(orientation predicates: an edge crosses when its ends are strictly on both sides of the triangle's plane and the
line passes through the closed triangle). Triangles that share two vertices (an edge) never count; triangles of
one mesh that share a vertex are tested only with the edge opposite that vertex (the only way they can meet
elsewhere).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np



KERNEL_MIN_TRIANGLES = 100_000  # triangles of A and B from which one check pays the kernels' start in a process


def kernels_started():
    """Whether this process has started the compiled kernels (numba imported): from then on they cost nothing
    more to use."""
    import sys

    return "numba" in sys.modules


def _orient(a, b, c, d):
    """(q,) 6 x the signed volume of tetrahedra (a, b, c, d): the side of d relative to the plane of abc (the
    products summed in the kernel's order, so both give the same bits)."""
    u, x = a - d, _cross(b - d, c - d)
    return u[:, 0] * x[:, 0] + u[:, 1] * x[:, 1] + u[:, 2] * x[:, 2]


def segment_crosses_triangle(p, q, P):
    """(n,) bool, (n,): does segment ``p -> q`` (n, 3) pass through triangle ``P (n, 3, 3)``, and where (parameter
    along the segment). Orientation predicates in double precision: the ends strictly on opposite sides of the
    triangle's plane and the line through the closed triangle. A segment lying in the plane (coplanar
    neighbours of a flat panel) never counts, where Moller-Trumbore's division by a near-zero determinant would
    report anything."""
    a, b, c = P[:, 0], P[:, 1], P[:, 2]
    # volumes below rounding of the configuration's own size are zero (coplanar): L^3 * 1e-12
    L = np.maximum(np.maximum(np.abs(q - p).max(axis=1), np.abs(b - a).max(axis=1)),
                   np.maximum(np.abs(c - a).max(axis=1), np.abs(p - a).max(axis=1)))
    tol = 1e-12 * L ** 3

    def sign(x):
        return np.where(x > tol, 1, np.where(x < -tol, -1, 0))

    s1, s2 = _orient(a, b, c, p), _orient(a, b, c, q)
    apart = sign(s1) * sign(s2) < 0
    o1, o2, o3 = sign(_orient(p, q, a, b)), sign(_orient(p, q, b, c)), sign(_orient(p, q, c, a))
    through = ((o1 >= 0) & (o2 >= 0) & (o3 >= 0)) | ((o1 <= 0) & (o2 <= 0) & (o3 <= 0))
    hit = apart & through & ~((o1 == 0) & (o2 == 0) & (o3 == 0))
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(hit, s1 / np.where(hit, s1 - s2, 1.0), 0.0)
    return hit, t


@dataclass(frozen=True)
class Crossings:
    """Edge-triangle crossings between mesh A (``VA, FA``) and mesh B (``VB, FB``), or of one mesh with itself.

    a_edges (p, 2), b_tri (p,), a_t (p,): edges of A (vertex pairs of A) passing through triangles of B, and where
    along the edge; b_edges (q, 2), a_tri (q,), b_t (q,): edges of B through triangles of A (for one mesh: the
    same meaning, A = B). Each edge-triangle pair appears once (an edge shared by two triangles of A that both meet
    the same triangle of B is one pair).
    """

    a_edges: np.ndarray
    b_tri: np.ndarray
    a_t: np.ndarray
    b_edges: np.ndarray
    a_tri: np.ndarray
    b_t: np.ndarray

    @property
    def count(self):
        return int(self.b_tri.size + self.a_tri.size)

    def pairs(self):
        """(count, 2) edge vertices and (count,) triangles of every crossing, both ways together (one mesh)."""
        return np.concatenate([self.a_edges, self.b_edges]), np.concatenate([self.b_tri, self.a_tri])


def _unique_crossings(edges, tri, t, n_tri):
    if edges.shape[0] == 0:
        return edges, tri, t
    e = np.sort(edges, axis=1)
    t = np.where(e[:, 0] == edges[:, 0], t, 1.0 - t)  # t runs from the edge's first (smaller) vertex
    base = int(e.max()) + 1
    key = (e[:, 0] * base + e[:, 1]) * n_tri + tri
    _, first = np.unique(key, return_index=True)
    return e[first], tri[first], t[first]


def mesh_crossings(VA, FA, VB=None, FB=None, *, subset=None, compiled=None):
    """Every edge-triangle crossing between two triangle meshes, or of one mesh with itself (``VB, FB`` None).

    Within one mesh, pairs of triangles sharing a vertex are tested only with the edge opposite it, and pairs
    sharing an edge not at all, so a crossing is always between parts that do not touch in the mesh.
    ``subset``: only the pairs with a triangle among these (of the one mesh, or of B) are tested (the crossings of
    the other triangles are known from an earlier call: :class:`CrossingTracker`). The work is one compiled pass
    (:mod:`dresser.kernels.crossings`: a grid broad phase and the predicates of :func:`segment_crosses_triangle`)
    from :data:`KERNEL_MIN_TRIANGLES` triangles on or once this process has started the kernels (``compiled``
    None), numpy passes otherwise (the same crossings, bit for bit); ``compiled`` True or False picks one.
    """
    VA = np.ascontiguousarray(VA, np.float64)
    FA = np.require(FA, np.int64, ["C", "W"])  # writable too: one compiled signature for every caller
    same = VB is None
    VB, FB = (VA, FA) if same else (np.ascontiguousarray(VB, np.float64), np.require(FB, np.int64, ["C", "W"]))
    empty = (np.zeros((0, 2), np.int64), np.zeros(0, np.int64), np.zeros(0))
    if FA.shape[0] == 0 or FB.shape[0] == 0 or (subset is not None and len(subset) == 0):
        return Crossings(*empty, *empty)
    PA, PB = VA[FA], VB[FB]
    query = np.ones(FB.shape[0], bool)
    if subset is not None:
        query[:] = False
        query[np.asarray(subset, np.int64)] = True
    NA = _cross(PA[:, 1] - PA[:, 0], PA[:, 2] - PA[:, 0])
    NB = NA if same else _cross(PB[:, 1] - PB[:, 0], PB[:, 2] - PB[:, 0])
    offA = np.einsum("fd,fd->f", NA, PA[:, 0])
    offB = offA if same else np.einsum("fd,fd->f", NB, PB[:, 0])
    reach = max(float(np.abs(VA).max()), float(np.abs(VB).max()))
    tolA = 1e-12 * (np.abs(offA) + np.linalg.norm(NA, axis=1) * reach)
    tolB = tolA if same else 1e-12 * (np.abs(offB) + np.linalg.norm(NB, axis=1) * reach)
    from ..kernels import available

    if compiled is None:  # both give the same bits: the cheaper one for this process
        compiled = FA.shape[0] + (0 if same else FB.shape[0]) >= KERNEL_MIN_TRIANGLES or kernels_started()
    compiled = compiled and available()
    if compiled:
        from ..kernels.crossings import crossings

        box_tol = 1e-9 * (max(float(np.abs(PA).max()), float(np.abs(PB).max())) + 1.0)
        cap = 4096
        while True:
            ints, ts = np.empty((cap, 4), np.int64), np.empty(cap)
            n = crossings(PA, FA, PB, FB, same, query, NA, offA, tolA, NB, offB, tolB, box_tol, ints, ts)
            if n <= cap:
                break
            cap = n
        ints, ts = ints[:n], ts[:n]
        a, b = ints[:, 0] == 0, ints[:, 0] == 1
        ae, bt, at_ = _unique_crossings(ints[a, 1:3], ints[a, 3], ts[a], FB.shape[0])
        be, atri, bt_ = _unique_crossings(ints[b, 1:3], ints[b, 3], ts[b], FA.shape[0])
    else:
        (ae, bt, at_), (be, atri, bt_) = _numpy_crossings(VA, FA, VB, FB, PA, PB, same, subset, NA, offA, tolA,
                                                          NB, offB, tolB)
    if same:  # one list: an edge of the mesh through a triangle of the mesh, once
        e, tri, t = _unique_crossings(np.concatenate([ae, be]), np.concatenate([bt, atri]),
                                      np.concatenate([at_, bt_]), FA.shape[0])
        return Crossings(e, tri, t, *empty)
    return Crossings(ae, bt, at_, be, atri, bt_)


def _numpy_crossings(VA, FA, VB, FB, PA, PB, same, subset, NA, offA, tolA, NB, offB, tolB):
    """The same crossings as the kernel, in numpy passes: k-d trees of triangle centroids per size class for the
    broad phase, then the same predicates pair by pair. Below :data:`KERNEL_MIN_TRIANGLES` this costs less than
    starting the compiled kernels in a fresh process (about a second); the two give the same crossings (tested)."""
    if subset is None:
        I, J = _candidate_pairs(PA, None if same else PB)
    else:
        subset = np.asarray(subset, np.int64)
        Js, I = _candidate_pairs(PB[subset], PA)
        J = subset[Js]
        if same:  # each unordered pair once, a triangle never with itself
            both = np.isin(I, subset)
            keep = (I != J) & (~both | (I < J))
            I, J = I[keep], J[keep]
    if same:
        shared_i, shared_j = _shared_corners(FA[I], FA[J])
    else:
        shared_i = shared_j = np.zeros((I.size, 3), bool)
    n_shared = shared_i.sum(axis=1)
    # a pair whose triangles lie wholly on one side of the other's plane cannot meet (shared corners count as on
    # both sides)
    sep_j = _separated(NA[I], offA[I], PB[J], tolA[I], shared_j)
    sep_i = _separated(NB[J], offB[J], PA[I], tolB[J], shared_i)
    keep = (n_shared < 2) & ~sep_j & ~sep_i
    I, J, shared_i, shared_j = I[keep], J[keep], shared_i[keep], shared_j[keep]
    return _edge_tests(VA, FA, VB, FB, I, J, shared_i, shared_j)




def triangle_size_classes(P):
    """Triangles ``P (f, 3, 3)`` by size: (centroids (f, 3), radii (f,), classes), the radius bounding each triangle
    around its centroid and one class per factor of two in radius, each as (k-d tree of its centroids, members, the
    class's largest radius)."""
    from scipy.spatial import cKDTree

    c = P.mean(axis=1)
    r = np.linalg.norm(P - c[:, None], axis=2).max(axis=1)
    lo = max(float(r.min()), 1e-12 * (float(r.max()) or 1.0))
    level = np.floor(np.log2(np.maximum(r, lo) / lo)).astype(np.int64)
    classes = []
    for lv in np.unique(level):
        members = np.flatnonzero(level == lv)
        classes.append((cKDTree(c[members]), members, float(r[members].max())))
    return c, r, classes


def _candidate_pairs(PA, PB=None):
    """Triangle pairs (i into PA, j into PB, or i < j within PA) whose bounding balls meet."""
    ca, ra, classes_a = triangle_size_classes(PA)
    same = PB is None
    cb, rb, classes_b = (ca, ra, classes_a) if same else triangle_size_classes(PB)
    I, J = [np.zeros(0, np.int64)], [np.zeros(0, np.int64)]
    for x, (tree_a, mem_a, rmax_a) in enumerate(classes_a):
        for y, (tree_b, mem_b, rmax_b) in enumerate(classes_b):
            if same and y < x:
                continue
            reach = rmax_a + rmax_b
            if same and x == y:
                pairs = tree_a.query_pairs(reach, output_type="ndarray")
                I.append(mem_a[pairs[:, 0]])
                J.append(mem_a[pairs[:, 1]])
            else:
                m = tree_a.sparse_distance_matrix(tree_b, reach, output_type="ndarray")
                I.append(mem_a[m["i"]])
                J.append(mem_b[m["j"]])
    I, J = np.concatenate(I), np.concatenate(J)
    # the balls are loose: keep only the pairs whose bounding boxes overlap
    lo_a, hi_a = PA.min(axis=1), PA.max(axis=1)
    lo_b, hi_b = (lo_a, hi_a) if same else (PB.min(axis=1), PB.max(axis=1))
    tol = 1e-9 * (float(np.abs(hi_a).max()) + 1.0)
    near = np.ones(I.size, bool)
    for d in range(3):
        near &= (lo_a[I, d] <= hi_b[J, d] + tol) & (lo_b[J, d] <= hi_a[I, d] + tol)
    return I[near], J[near]


def _shared_corners(FI, FJ):
    """(q, 3) bool each: which corners of FI appear in FJ, and which of FJ in FI (explicit ors: reductions over
    axes of three are slow)."""
    eq = [[FI[:, a] == FJ[:, b] for b in range(3)] for a in range(3)]
    shared_i = np.stack([eq[a][0] | eq[a][1] | eq[a][2] for a in range(3)], axis=1)
    shared_j = np.stack([eq[0][b] | eq[1][b] | eq[2][b] for b in range(3)], axis=1)
    return shared_i, shared_j


def _separated(N, off, Q, tol, shared):
    """(q,) bool: points ``Q (q, 3, 3)`` strictly on one side of the planes ``N . x = off`` (``tol`` absorbs
    rounding); corners marked ``shared (q, 3)`` count as on both sides."""
    s = np.einsum("qd,qkd->qk", N, Q) - off[:, None]
    pos = (s > tol[:, None]) | shared
    neg = (s < -tol[:, None]) | shared
    return (pos[:, 0] & pos[:, 1] & pos[:, 2]) | (neg[:, 0] & neg[:, 1] & neg[:, 2])


def _edge_tests(VA, FA, VB, FB, I, J, shared_i, shared_j):
    """Edges of A's triangles I against B's triangles J, and B's J against A's I, skipping shared corners."""
    n_shared = shared_i.sum(axis=1)
    out = []
    for V1, F1, V2, F2, T1, T2, sh in ((VA, FA, VB, FB, I, J, shared_i), (VB, FB, VA, FA, J, I, shared_j)):
        A, B, T = [], [], []
        free = np.flatnonzero(n_shared == 0)
        for k in range(3):
            A.append(F1[T1[free], k])
            B.append(F1[T1[free], (k + 1) % 3])
            T.append(T2[free])
        one = np.flatnonzero(n_shared == 1)
        if one.size:  # a shared corner: only the edge opposite it can pass through the other triangle
            k = np.argmax(sh[one], axis=1)
            rows = F1[T1[one]]
            r = np.arange(one.size)
            A.append(rows[r, (k + 1) % 3])
            B.append(rows[r, (k + 2) % 3])
            T.append(T2[one])
        a, b, t = np.concatenate(A), np.concatenate(B), np.concatenate(T)
        a, b = np.minimum(a, b), np.maximum(a, b)  # every edge runs from its smaller vertex, as in the kernel
        if a.size == 0:
            out.append((np.zeros((0, 2), np.int64), np.zeros(0, np.int64), np.zeros(0)))
            continue
        hit, tt = segment_crosses_triangle(V1[a], V1[b], V2[F2[t]])
        edges = np.stack([a[hit], b[hit]], axis=1)
        out.append(_unique_crossings(edges, t[hit], tt[hit], F2.shape[0]))
    return out


def _cross(u, v):
    out = np.empty_like(u)
    out[:, 0] = u[:, 1] * v[:, 2] - u[:, 2] * v[:, 1]
    out[:, 1] = u[:, 2] * v[:, 0] - u[:, 0] * v[:, 2]
    out[:, 2] = u[:, 0] * v[:, 1] - u[:, 1] * v[:, 0]
    return out


class CrossingTracker:
    """The crossings of a moving mesh B with a fixed mesh A (``A`` given), or of a moving mesh with itself, kept
    current: after one full check, :meth:`update` re-tests only the pairs with a triangle that has a moved vertex
    (a repair round moves a small part of a garment)."""

    def __init__(self, F, V, A=None, compiled=None):
        self.F = np.asarray(F, np.int64)
        self.A = A  # (VA, FA) or None
        self.V = np.array(V, np.float64)
        self.compiled = compiled  # as mesh_crossings'
        self.cr = self._check(self.V, None)

    def _check(self, V, subset):
        if self.A is None:
            return mesh_crossings(V, self.F, subset=subset, compiled=self.compiled)
        return mesh_crossings(self.A[0], self.A[1], V, self.F, subset=subset, compiled=self.compiled)

    def update(self, V):
        """The crossings at ``V`` (:class:`Crossings`, as :func:`mesh_crossings` would give)."""
        V = np.asarray(V, np.float64)
        moved = np.any(V != self.V, axis=1)
        if not moved.any():
            return self.cr
        tri = np.flatnonzero(moved[self.F].any(axis=1))
        new = self._check(V, tri)
        cr = self.cr
        F = self.F
        if self.A is None:  # drop what touches a moved vertex, then add what the moved triangles give
            keep = ~moved[cr.a_edges].any(axis=1) & ~moved[F[cr.b_tri]].any(axis=1)
            e = np.concatenate([cr.a_edges[keep], new.a_edges])
            t = np.concatenate([cr.b_tri[keep], new.b_tri])
            p = np.concatenate([cr.a_t[keep], new.a_t])
            e, t, p = _unique_crossings(e, t, p, F.shape[0])
            empty = (np.zeros((0, 2), np.int64), np.zeros(0, np.int64), np.zeros(0))
            self.cr = Crossings(e, t, p, *empty)
        else:
            nA = self.A[1].shape[0]
            ka = ~moved[F[cr.b_tri]].any(axis=1)  # A's edges through B's triangles: B's triangle moved
            kb = ~moved[cr.b_edges].any(axis=1)  # B's edges through A's triangles: B's edge moved
            ae, bt, at_ = _unique_crossings(np.concatenate([cr.a_edges[ka], new.a_edges]),
                                            np.concatenate([cr.b_tri[ka], new.b_tri]),
                                            np.concatenate([cr.a_t[ka], new.a_t]), F.shape[0])
            be, atri, bt_ = _unique_crossings(np.concatenate([cr.b_edges[kb], new.b_edges]),
                                              np.concatenate([cr.a_tri[kb], new.a_tri]),
                                              np.concatenate([cr.b_t[kb], new.b_t]), nA)
            self.cr = Crossings(ae, bt, at_, be, atri, bt_)
        self.V = V.copy()
        return self.cr
