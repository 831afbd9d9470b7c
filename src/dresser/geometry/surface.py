"""A head's skin as a queryable surface: inside tests robust to holes, closest points, normals.

The skin is the faces of the named OBJ groups (``group=``), a face mask, or by default the skin found by itself
(:func:`~dresser.geometry.skin.find_skin`). Inside tests
use the generalized winding number (Jacobson et al. 2013, via libigl's fast approximation) of the skin with
its holes closed by centroid fans, so the neck cut, eyes and mouth do not leak. Because heads of the same
topology share faces, a target skin is the source skin's faces over the target's vertices.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import igl
import numpy as np

from ..errors import ValidationError
from ..model import Mesh
from .fill_holes import fill_with, hole_loops
from .normals import face_normals


def triangle_frames(V, F, tri, N):
    """(q, 3, 3) orthonormal frames (first edge, in-plane perpendicular, normal ``N (q, 3)``) of triangles ``tri``.

    Offsets stored in such a frame follow the triangle through any similarity of the surface.
    """
    e1 = V[F[tri, 1]] - V[F[tri, 0]]
    e1 = e1 / np.linalg.norm(e1, axis=1, keepdims=True)
    return np.stack([e1, np.cross(N, e1), N], axis=1)


def skin_face_mask(mesh, group=None):
    """(m,) bool mask of the polygons that make the skin of ``mesh``.

    ``group`` is one OBJ group name, several (a list, or names separated by commas: a skin split over groups),
    or None for the skin found by itself (:func:`~dresser.geometry.skin.find_skin` without hair: the welded piece
    with the most faces among those large enough to be skin).
    """
    if isinstance(group, np.ndarray) and group.dtype == bool:  # a mask chosen already (the binding's skin)
        if group.shape != (mesh.n_faces,):
            raise ValidationError(f"skin mask has {group.size} entries, the mesh {mesh.n_faces} faces")
        return group
    if group is not None:
        items = [group] if isinstance(group, str) else list(group)
        names = [g.strip() for item in items for g in item.split(",") if g.strip()]
        mask = np.zeros(mesh.n_faces, bool)
        for name in names:
            part = mesh.face_mask(name)
            if not part.any():
                raise ValidationError(f"group {name!r} has no faces")
            mask |= part
        return mask
    if mesh.n_faces == 0:
        raise ValidationError("mesh has no faces")
    from .skin import find_skin

    return find_skin(mesh).mask


def segment_triangle_hits(a, d, P):
    """(q,) bool, (q,): does segment ``a -> a + d`` meet triangle ``P (q, 3, 3)``, and at which parameter t.
    Moller-Trumbore with closed bounds (touching counts), exact in double precision."""
    e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
    p = np.cross(d, e2)
    det = np.einsum("qd,qd->q", e1, p)
    ok = np.abs(det) > 1e-300
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    tv = a - P[:, 0]
    u = np.einsum("qd,qd->q", tv, p) * inv
    q = np.cross(tv, e1)
    v = np.einsum("qd,qd->q", d, q) * inv
    t = np.einsum("qd,qd->q", e2, q) * inv
    return ok & (u >= 0) & (v >= 0) & (u + v <= 1) & (t >= 0) & (t <= 1), t


_HIT_BLOCK = 1 << 13  # segments per block of :meth:`TriangleIndex.segment_hits` (fixed)


class TriangleIndex:
    """Triangles ``P (f, 3, 3)`` indexed for segment queries: a uniform grid over their boxes
    (:func:`dresser.kernels.segments.build_grid`, on the first query). Immutable once built."""

    def __init__(self, P):
        self.P = np.ascontiguousarray(P, np.float64)
        self._grid = None
        self._classes = None  # the numpy path's k-d trees

    def segment_hits(self, A, B):
        """Every crossing of the segments ``A (q, 3) -> B (q, 3)`` with the triangles, exact in double precision.

        Returns (segment (h,), triangle (h,), parameter t (h,), sign (h,)), sorted by segment then triangle: sign +1
        where the segment runs against the triangle's normal (enters, for an outward surface), -1 along it.
        Candidates come from a grid over the triangles (built on first use); the test is Moller-Trumbore with closed
        bounds (compiled: :mod:`dresser.kernels.segments`).
        """
        from ..kernels import available, segments

        if not available():
            return self._segment_hits_numpy(A, B)
        A = np.ascontiguousarray(A, np.float64).reshape(-1, 3)
        B = np.ascontiguousarray(B, np.float64).reshape(-1, 3)
        n_tri = self.P.shape[0]
        if A.shape[0] == 0 or n_tri == 0:
            return np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros(0)
        if self._grid is None:
            self._grid = segments.build_grid(self.P)
        from ..parallel import for_blocks

        q = A.shape[0]
        starts = range(0, q, _HIT_BLOCK)
        parts = {}

        def block(lo):  # fixed blocks side by side, each with its own buffers (the answer does not depend on them)
            hi = min(lo + _HIT_BLOCK, q)
            cap = max(1024, hi - lo)
            while True:
                ints, floats = np.empty((cap, 2), np.int64), np.empty((cap, 2))
                n = segments.segment_hits(self.P, *self._grid, A[lo:hi], B[lo:hi], ints, floats)
                if n <= cap:
                    break
                cap = n
            parts[lo] = (ints[:n, 0] + lo, ints[:n, 1], floats[:n])

        for_blocks(block, starts)
        got = [parts[lo] for lo in starts]
        seg = np.concatenate([g[0] for g in got])
        tri = np.concatenate([g[1] for g in got])
        floats = np.concatenate([g[2] for g in got])
        order = np.argsort(seg * n_tri + tri, kind="stable")
        return seg[order], tri[order], floats[:, 0][order], floats[:, 1][order]


    def _segment_hits_numpy(self, A, B):
        """The same hits without the kernels: k-d trees of the triangle centroids per size class."""
        A = np.asarray(A, np.float64).reshape(-1, 3)
        B = np.asarray(B, np.float64).reshape(-1, 3)
        empty = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0), np.zeros(0))
        if A.shape[0] == 0 or self.P.shape[0] == 0:
            return empty
        if self._classes is None:
            from .intersections import triangle_size_classes

            self._classes = triangle_size_classes(self.P)[2]
        classes = self._classes
        n_tri = self.P.shape[0]
        # long segments are cut into pieces about as long as a typical triangle, so each piece's candidate ball
        # stays small; the pieces' hits map back to their segment
        typical = float(np.median([rmax for _, _, rmax in classes]))
        length = np.linalg.norm(B - A, axis=1)
        m = np.clip(np.ceil(length / (2.0 * typical)).astype(np.int64), 1, 256)
        parent = np.repeat(np.arange(A.shape[0]), m)
        j = np.arange(parent.size) - np.repeat(np.cumsum(m) - m, m)
        t0, t1 = j / m[parent], (j + 1) / m[parent]
        dAB = B - A
        mid = A[parent] + (0.5 * (t0 + t1))[:, None] * dAB[parent]
        half = 0.5 * length[parent] / m[parent]
        segs, tris = [], []
        K = 16
        for tree, members, rmax in classes:
            radius = half + rmax * (1 + 1e-9) + 1e-12
            k = min(K, members.size)
            dist, nb = tree.query(mid, k=k, distance_upper_bound=float(radius.max()))
            dist, nb = dist.reshape(mid.shape[0], k), nb.reshape(mid.shape[0], k)
            ok = dist <= radius[:, None]
            rows, cols = np.nonzero(ok)
            segs.append(rows)
            tris.append(members[nb[rows, cols]])
            full = np.flatnonzero(ok[:, -1]) if k < members.size else np.zeros(0, np.int64)
            if full.size:  # more than k candidates: all of them, by radius
                lists = tree.query_ball_point(mid[full], radius[full])
                counts = np.fromiter((len(x) for x in lists), np.int64, len(lists))
                extra = np.fromiter((i for x in lists for i in x), np.int64, int(counts.sum()))
                rep = np.repeat(full, counts)
                # drop the ones the k nearest already gave
                keep = ~np.isin(rep * members.size + extra, rows * members.size + nb[rows, cols])
                segs.append(rep[keep])
                tris.append(members[extra[keep]])
        if not sum(x.size for x in segs):
            return empty
        seg, tri = parent[np.concatenate(segs)], np.concatenate(tris)
        # a triangle near two pieces of one segment is tested once
        pair = np.unique(seg * n_tri + tri)
        seg, tri = pair // n_tri, pair % n_tri
        P = self.P[tri]
        d = B[seg] - A[seg]
        hit, t = segment_triangle_hits(A[seg], d, P)
        Ph = P[hit]
        normal = np.cross(Ph[:, 1] - Ph[:, 0], Ph[:, 2] - Ph[:, 0])
        sign = -np.sign(np.einsum("qd,qd->q", normal, d[hit]))
        return seg[hit], tri[hit], t[hit], sign


@dataclass(frozen=True, eq=False)
class Surface:
    """Skin triangles ``F (f, 3)`` over vertices ``V (n, 3)`` (indices into the whole head), hole-filled copy
    ``Vc, Fc`` for inside tests, and per-triangle unit normals ``N (f, 3)``. The AABB trees of the skin and of the
    filled copy are built on first use and kept (a surface is immutable)."""

    V: np.ndarray
    F: np.ndarray
    Vc: np.ndarray
    Fc: np.ndarray
    N: np.ndarray
    loops: tuple = ()  # the boundary loops the filled copy closes
    _trees: dict = field(default_factory=dict, repr=False, compare=False)

    @classmethod
    def from_mesh(cls, mesh, group=None, mask=None):
        if mask is None:
            mask = skin_face_mask(mesh, group)
        tri = np.flatnonzero(mask[mesh.triangle_face])
        return cls.build(mesh.V, mesh.F[tri])

    @classmethod
    def build(cls, V, F, loops=None):
        V = np.ascontiguousarray(V, np.float64)
        F = np.ascontiguousarray(F, np.int64)
        if loops is None:
            loops = tuple(hole_loops(Mesh.from_triangles(V, F)))
        Vc, Fc = fill_with(V, F, loops)
        N = face_normals(V, F)
        return cls(V, F, np.ascontiguousarray(Vc), np.ascontiguousarray(Fc), N, loops)

    def with_positions(self, V):
        """The same skin over new vertex positions (a head of the same topology): no topology work is redone."""
        out = Surface.build(V, self.F, self.loops)
        if "manifold" in self._trees:
            out._trees["manifold"] = self._trees["manifold"]
        return out

    @property
    def exact_sign(self):
        """Whether closest-point signs answer inside tests exactly here (see :mod:`.closed`): the filled copy is a
        closed, outward, non-degenerate 2-manifold in one piece without self-intersections. Decided once."""
        if "exact_sign" not in self._trees:
            from .closed import clean_embedding, closed_manifold

            if "manifold" not in self._trees:
                self._trees["manifold"] = closed_manifold(self.Fc, self.Vc.shape[0])
            self._trees["exact_sign"] = bool(self._trees["manifold"] and clean_embedding(self.Vc, self.Fc))
        return self._trees["exact_sign"]

    def signed_distance(self, Q):
        """(q,) distance to the filled surface, negative inside (closest point and pseudonormal where
        :attr:`exact_sign`, else the winding number's side)."""
        Q = np.ascontiguousarray(Q, np.float64).reshape(-1, 3)
        if Q.shape[0] == 0:
            return np.zeros(0)
        if self.exact_sign:
            return self._pseudonormal_signed(Q)
        d = self.distance(Q, filled=True)
        return np.where(self.winding(Q) >= 0.5, -d, d)

    def _pseudonormal_signed(self, Q):
        """Closest points on the filled copy (its kept AABB tree) and the side by the angle-weighted pseudonormal of
        the feature the closest point lies on: the triangle, an edge (the sum of its two triangles' normals) or a
        vertex (Baerentzen & Aanaes 2005). Barycentric coordinates below 1e-12 put the point on an edge or vertex."""
        FN, VN, EN, EMAP = self._pseudonormals()
        d2, tri, C = self._squared_distance(True, Q)
        from ..kernels import surface as ks

        if ks.pseudonormal_signed is not None:  # compiled: one pass per point (dresser.kernels.surface)
            out = np.empty(Q.shape[0])
            ks.pseudonormal_signed(Q, np.ascontiguousarray(C, np.float64), tri, np.ascontiguousarray(d2, np.float64),
                                   self.Vc, self.Fc, FN, VN, EN, EMAP, out)
            return out
        corners = self.Fc[tri]
        A, B, Cc = (np.ascontiguousarray(self.Vc[corners[:, k]]) for k in range(3))
        b = igl.barycentric_coordinates(np.ascontiguousarray(C), A, B, Cc)
        zero = b < 1e-12
        n_zero = zero.sum(axis=1)
        normal = FN[tri]
        on_edge = np.flatnonzero(n_zero == 1)
        if on_edge.size:
            k = np.argmax(zero[on_edge], axis=1)
            normal[on_edge] = EN[EMAP[tri[on_edge], k]]
        on_vertex = np.flatnonzero(n_zero >= 2)
        if on_vertex.size:
            k = np.argmax(b[on_vertex], axis=1)
            normal[on_vertex] = VN[corners[on_vertex, k]]
        side = np.einsum("qd,qd->q", Q - C, normal)
        d = np.sqrt(d2)
        return np.where(side < 0, -d, d)

    def _pseudonormals(self):
        """The filled copy's face, vertex and edge normals, and every face's edges (built once)."""
        if "pseudonormals" not in self._trees:
            FN = self._filled_normals()
            VN = igl.per_vertex_normals(self.Vc, self.Fc, igl.PER_VERTEX_NORMALS_WEIGHTING_TYPE_ANGLE, FN)
            EN, _, EMAP = igl.per_edge_normals(self.Vc, self.Fc, igl.PER_EDGE_NORMALS_WEIGHTING_TYPE_UNIFORM)
            # edge k of a face: opposite corner k
            self._trees["pseudonormals"] = tuple(np.ascontiguousarray(a) for a in (FN, VN, EN, EMAP.reshape(3, -1).T))
        return self._trees["pseudonormals"]

    def prepare(self):
        """Build now what the first inside test and closest-point query would: the decision on exact signs, the trees
        of the skin and of its filled copy, and the pseudonormals (for a thread that would otherwise wait)."""
        self._tree(False)
        self._tree(True)
        if self.exact_sign:
            self._pseudonormals()
        return self

    def _squared_distance(self, filled, Q):
        """(squared distances (q,), triangles (q,) int64, closest points (q, 3)) of the points ``Q`` to the skin or
        its filled copy (libigl's AABB tree, kept)."""
        V, F = (self.Vc, self.Fc) if filled else (self.V, self.F)
        d2, tri, C = self._tree(filled).squared_distance(V, F, Q)
        return d2, tri.astype(np.int64), C

    def _tree(self, filled):
        key = "filled" if filled else "skin"
        if key not in self._trees:
            tree = igl.AABB()
            tree.init(*((self.Vc, self.Fc) if filled else (self.V, self.F)))
            self._trees[key] = tree
        return self._trees[key]

    @property
    def diagonal(self):
        used = self.V[np.unique(self.F)]
        return float(np.linalg.norm(np.ptp(used, axis=0)))

    def winding(self, Q):
        """(q,) generalized winding numbers of points ``Q (q, 3)`` (about 1 inside, 0 outside)."""
        Q = np.ascontiguousarray(Q, np.float64).reshape(-1, 3)
        if Q.shape[0] == 0:
            return np.zeros(0)
        return igl.fast_winding_number(self.Vc, self.Fc, Q)

    def inside(self, Q):
        """(q,) bool: inside the filled surface (the winding number's test; by closest-point sign where that is
        exact, see :attr:`exact_sign`)."""
        Q = np.ascontiguousarray(Q, np.float64).reshape(-1, 3)
        if Q.shape[0] and self.exact_sign:
            return self.signed_distance(Q) < 0
        return self.winding(Q) >= 0.5

    def closest(self, Q):
        """Closest skin points: (distance (q,), triangle (q,), point (q, 3), barycentric (q, 3))."""
        Q = np.ascontiguousarray(Q, np.float64).reshape(-1, 3)
        if Q.shape[0] == 0:
            return np.zeros(0), np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3))
        d2, tri, C = self._squared_distance(False, Q)
        # libigl's coordinates (the roots' stored positions on the scalp come from them: other formulas differ in
        # the last bit, which moves roots that lie exactly on the skin from one side to the other)
        A, B, Cc = (np.ascontiguousarray(self.V[self.F[tri, k]]) for k in range(3))
        bary = igl.barycentric_coordinates(np.ascontiguousarray(C), A, B, Cc)
        return np.sqrt(d2), tri, C, bary

    def closest_filled(self, Q):
        """Closest points on the hole-filled copy and the normals of their triangles: ((q, 3), (q, 3))."""
        Q = np.ascontiguousarray(Q, np.float64).reshape(-1, 3)
        if Q.shape[0] == 0:
            return np.zeros((0, 3)), np.zeros((0, 3))
        _, tri, C = self._squared_distance(True, Q)
        return C, self._filled_normals()[tri]

    def _filled_normals(self):
        if "filled_normals" not in self._trees:
            self._trees["filled_normals"] = face_normals(self.Vc, self.Fc)
        return self._trees["filled_normals"]

    def distance(self, Q, filled=False):
        """(q,) distance to the skin, or to its hole-filled copy (the surface the inside test is about)."""
        Q = np.ascontiguousarray(Q, np.float64).reshape(-1, 3)
        if Q.shape[0] == 0:
            return np.zeros(0)
        V, F = (self.Vc, self.Fc) if filled else (self.V, self.F)
        return np.sqrt(self._squared_distance(filled, Q)[0])

    def _triangle_index(self):
        """The filled surface's :class:`TriangleIndex` (built on first use)."""
        if "triangles" not in self._trees:
            self._trees["triangles"] = TriangleIndex(self.Vc[self.Fc])
        return self._trees["triangles"]

    def segment_hits(self, A, B):
        """Every crossing of the segments ``A -> B`` with the filled surface, exact in double precision.

        Returns (segment (h,), triangle (h,), parameter t (h,), sign (h,)): sign +1 where the segment enters
        (against the outward normal), -1 where it leaves. See :class:`TriangleIndex` (libigl's ray casts, in single
        precision, miss some crossings).
        """
        return self._triangle_index().segment_hits(A, B)

    def winding_change(self, A, B):
        """(q,) exact change of the winding number from ``A (q, 3)`` to ``B (q, 3)``: +1 for every crossing of the
        filled surface against its outward normal, -1 along it."""
        seg, _, _, sign = self.segment_hits(A, B)
        return np.bincount(seg, weights=sign, minlength=np.asarray(A).reshape(-1, 3).shape[0])

    def frames(self, tri):
        """(q, 3, 3) :func:`triangle_frames` of skin triangles ``tri``."""
        return triangle_frames(self.V, self.F, tri, self.N[tri])

    def at(self, tri, bary):
        """Points (q, 3) at triangle ``tri`` and barycentric coordinates ``bary`` (a stored surface location)."""
        P = self.V[self.F[tri]]
        return np.einsum("qk,qkd->qd", bary, P)
