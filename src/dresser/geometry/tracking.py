"""Inside tests of a moving point set and exact edge-crossing tests against one skin, without repeating work.

Hair: :class:`CellBalls` answers inside tests of points grouped in cage tets through one query per tet centroid.
The garment's optimization and verification ask "which vertices are inside the target body?" after every step, and
"which edges pass through it?" after every push. Most vertices move far less than their distance to the skin between
two asks, so their answer cannot have changed: a point that moved less than its distance to the (hole-filled) surface
since it was last tested is on the same side (the ball of that radius around it holds no surface).
:class:`InsideTracker` re-tests only the points that may have crossed (the surface keeps its AABB trees).

Edges: both ends outside and ``lb0 + lb1 >= |p1 - p0|`` (lb = a lower bound of each end's distance to the surface)
means the two empty balls cover the edge, so it cannot cross; a third ball at the middle covers most of the rest. The other edges are tested exactly by casting a ray
along them against the hole-filled surface (a hit strictly inside the edge means it enters the body); the point
halfway through its first inside stretch is returned for the push-out.
"""

from __future__ import annotations

import numpy as np

from ..kernels import balls as kb
from .lookup import find_sorted

_BLOCK = 1 << 18  # points or segments per block of the kernels (fixed: the answers do not depend on the machine)


def _blocks(n, fn):
    """``fn(lo, hi)`` over fixed blocks of ``range(n)``, side by side on the shared pool (each block writes its own
    slice of the outputs; marks are only ever set, so blocks may set the same one)."""
    from ..parallel import for_blocks

    for_blocks(lambda lo: fn(lo, min(lo + _BLOCK, n)), range(0, n, _BLOCK))


def segment_pieces(surface, A, B, tol_a=None, tol_b=None, with_triangles=False):
    """The segments ``A (r, 3) -> B (r, 3)`` cut at their exact hits with ``surface``'s filled triangles into pieces
    that each lie wholly on one side of it: (owner segment, piece number along it, hits per segment (r,), start and
    end parameters, segment lengths (r,), tol), the pieces in segment order. Hits within ``tol`` (1e-9 of the
    surface's diagonal; or, per segment, ``tol_a`` / ``tol_b (r,)`` at its ends where larger: a root's tolerance on
    the scalp) of an end are that end touching the surface, not a cut. ``with_triangles``: also the filled
    triangle at each piece's start and end (-1 at the segment's ends)."""
    r = A.shape[0]
    length = np.linalg.norm(B - A, axis=1)
    tol = 1e-9 * surface.diagonal
    seg, tri, t, _ = surface._triangle_index().segment_hits(A, B)
    ta = tol if tol_a is None else np.maximum(tol_a[seg], tol)
    tb = tol if tol_b is None else np.maximum(tol_b[seg], tol)
    keep = (t * length[seg] > ta) & ((1 - t) * length[seg] > tb)
    seg, t, tri = seg[keep], t[keep], tri[keep]
    order = np.lexsort((t, seg))
    seg, t, tri = seg[order], t[order], tri[order]
    nh = np.bincount(seg, minlength=r)
    pieces = nh + 1
    owner = np.repeat(np.arange(r), pieces)
    pos = np.arange(owner.size) - np.repeat(np.cumsum(pieces) - pieces, pieces)
    first_hit = np.repeat(np.cumsum(nh) - nh, pieces)
    t_pad = np.concatenate([t, [0.0]])  # (an index past the hits for the pieces that need none)
    lo = np.where(pos == 0, 0.0, t_pad[np.maximum(first_hit + pos - 1, 0)])
    hi = np.where(pos == nh[owner], 1.0, t_pad[np.minimum(first_hit + pos, t.size)])
    if with_triangles:  # the filled triangle each piece starts and ends at (-1: an end of the segment)
        tri_pad = np.concatenate([tri, [-1]])
        tri_lo = np.where(pos == 0, -1, tri_pad[np.maximum(first_hit + pos - 1, 0)])
        tri_hi = np.where(pos == nh[owner], -1, tri_pad[np.minimum(first_hit + pos, t.size)])
        return owner, pos, nh, lo, hi, length, tol, tri_lo, tri_hi
    return owner, pos, nh, lo, hi, length, tol


class CellBalls:
    """Inside tests of points that each belong to a cell with a centre (a cage tet and its centroid).

    Per cell, once and only for the cells asked about: the centre's distance ``d`` to the hole-filled surface and its
    inside status. The ball of radius ``d`` around the centre holds no surface, so it lies wholly on one side: a point
    closer to the centre than ``d`` has the centre's status, exactly (``d - |q - c|`` is a lower bound of its own
    distance). With ``vertices`` and ``cells`` (the cage's vertex positions and tets), a point that its centre's ball
    does not hold tries the balls around its cell's four vertices too. Only the remaining points get an inside test
    of their own. Hair points cluster in few cells, so most of them are answered by one query per cell. The surface
    must not move while this is used.
    """

    def __init__(self, surface, centers, vertices=None, cells=None):
        self.surface = surface
        self.C = np.ascontiguousarray(centers, np.float64)
        self.d = np.full(self.C.shape[0], np.nan)
        self.ins = np.zeros(self.C.shape[0], bool)
        self.V = None if vertices is None else np.ascontiguousarray(vertices, np.float64)
        self.T = None if cells is None else np.asarray(cells, np.int64)
        if self.V is not None:
            self.dv = np.full(self.V.shape[0], np.nan)
            self.insv = np.zeros(self.V.shape[0], bool)
        self.exact = 0  # points and samples that needed a winding number of their own
        self._point_lb = None  # per-point cache (see remember): bound and status at the point's last test

    def remember(self, k):
        """Keep the bound and status of each of ``k`` points tested with ``inside(..., points=idx)``, so that
        :meth:`segments_inside` reuses them for segment ends; :meth:`forget` the points that move."""
        self._point_lb = np.full(k, np.nan)
        self._point_st = np.zeros(k, bool)

    def forget(self, idx):
        if self._point_lb is not None:
            self._point_lb[idx] = np.nan

    @property
    def point_bounds(self):
        """(k,) the remembered lower bounds of the points' distances to the surface (NaN: not known), or None when
        nothing is remembered. A caller that moves a point lowers its bound by the distance moved (the ball of the
        lowered radius around the new position lies in the old empty ball) or forgets it (:meth:`forget`)."""
        return self._point_lb

    def _measure(self, d, ins, X, need):
        """Distance and status of the points ``X[need]`` (distinct indices whose entries are unknown)."""
        if need.size:
            sd = self.surface.signed_distance(X[need])
            d[need] = np.abs(sd)
            ins[need] = sd < 0

    def _ensure(self, cells, idx):
        """Measure the centres of the cells ``cells[idx]`` not measured yet."""
        mark = np.zeros(self.C.shape[0], bool)
        _blocks(idx.size, lambda lo, hi: kb.mark_unknown(cells, idx[lo:hi], self.d, mark))  # (marks only set)
        self._measure(self.d, self.ins, self.C, np.flatnonzero(mark))

    def center_inside(self, cells):
        """(q,) bool: inside status of the centres of ``cells``."""
        cells = np.asarray(cells, np.int64)
        if cells.size:
            self._ensure(cells, np.arange(cells.size))
        return self.ins[cells]

    def _bounds_at(self, P, idx, cells):
        """Bounds and statuses (see :meth:`bounds`) of the points ``P[idx]``, whose cells are ``cells[idx]``
        (:mod:`dresser.kernels.balls`: one pass per point, no gathered copies)."""
        lb = np.empty(idx.size)
        st = np.empty(idx.size, bool)
        if idx.size == 0:
            return lb, st
        self._ensure(cells, idx)
        # fixed blocks of points side by side (each writes its own slice of lb and st)
        _blocks(idx.size, lambda lo, hi: kb.ball_bounds(P, idx[lo:hi], cells, self.C, self.d, self.ins, lb[lo:hi],
                                                          st[lo:hi]))
        if self.V is None:
            return lb, st
        # the vertex balls of the points that their centre's ball leaves open: measure the vertices they need
        mark = np.zeros(self.V.shape[0], bool)
        _blocks(idx.size, lambda lo, hi: kb.mark_unknown_vertices(cells, idx[lo:hi], lb[lo:hi], self.T, self.dv, mark))
        need = np.flatnonzero(mark)
        if need.size:
            self._measure(self.dv, self.insv, self.V, need)
        _blocks(idx.size, lambda lo, hi: kb.vertex_bounds(P, idx[lo:hi], cells, self.T, self.V, self.dv, self.insv,
                                                            lb[lo:hi], st[lo:hi]))
        return lb, st

    def bounds(self, Q, cells):
        """Lower bounds of the distances of ``Q (q, 3)`` (in ``cells (q,)``) to the filled surface (may be < 0), and the
        status that each positive bound certifies: ((q,), (q,) bool)."""
        Q = np.ascontiguousarray(Q, np.float64).reshape(-1, 3)
        return self._bounds_at(Q, np.arange(Q.shape[0]), np.asarray(cells, np.int64))

    def inside(self, Q, cells, points=None):
        """(q,) bool: which of the points ``Q (q, 3)``, in ``cells (q,)``, are inside (exact as a winding number).
        ``points``: their indices, to :meth:`remember` the results."""
        Q = np.ascontiguousarray(Q, np.float64).reshape(-1, 3)
        return self._inside_at(Q, np.arange(Q.shape[0]), np.asarray(cells, np.int64), points)

    def inside_at(self, P, idx, cells, remember=False):
        """(q,) bool: which of the points ``P[idx]`` (``idx (q,)``; ``cells`` = the cell of every point of ``P``) are
        inside, exact as a winding number; ``remember``: keep their results (see :meth:`remember`)."""
        idx = np.asarray(idx, np.int64)
        return self._inside_at(np.ascontiguousarray(P, np.float64), idx, np.asarray(cells, np.int64),
                               idx if remember else None)

    def _inside_at(self, P, idx, cells, points):
        if idx.size == 0:
            return np.zeros(0, bool)
        lb, out = self._bounds_at(P, idx, cells)
        unsure = np.flatnonzero(lb <= 0)
        if unsure.size:
            Qu = P[idx[unsure]]
            if self.surface.exact_sign:  # the exact distance comes with the sign: a better bound to remember
                sd = self.surface.signed_distance(Qu)
                out[unsure] = sd < 0
                lb[unsure] = np.abs(sd)
            else:
                out[unsure] = self.surface.inside(Qu)
            self.exact += unsure.size
        if points is not None and self._point_lb is not None:
            self._point_lb[points] = lb
            self._point_st[points] = out
        return out

    def segments_inside(self, P, segments, cells, end_tol=None):
        """(s,) bool: does segment ``segments[i]`` (point indices into ``P``; ``cells`` = cell of every point) reach
        inside the surface anywhere between its ends, exactly: a segment that its ends' empty balls cover has their
        status; any other is cut at its exact hits with the filled surface and is inside where one of its pieces is
        (a chord through an ear's rim with both ends outside counts; an end that only touches the surface, a root on
        the scalp, does not). ``end_tol``: (points, tolerance): ends that are these points (ascending: roots on the
        scalp) count only from that distance on (their own crossing of the scalp is the root's offset)."""
        segments = np.asarray(segments, np.int64)
        out = np.zeros(segments.shape[0], bool)
        if segments.shape[0] == 0:
            return out
        P = np.ascontiguousarray(P, np.float64)
        cells = np.asarray(cells, np.int64)
        k = P.shape[0]
        if self._point_lb is None:
            l_pt, s_pt = np.full(k, np.nan), np.zeros(k, bool)
        else:
            # ends tested at their current position keep that bound (a status counts only where it is > 0); the
            # bounds measured here for the others are as current, so they are remembered too
            l_pt, s_pt = self._point_lb, self._point_st
        mark = np.zeros(k, bool)
        n = segments.shape[0]
        _blocks(n, lambda lo, hi: kb.mark_missing_ends(segments[lo:hi], l_pt, mark))
        miss = np.flatnonzero(mark)
        if miss.size:
            l_pt[miss], s_pt[miss] = self._bounds_at(P, miss, cells)
        # the two end balls (empty, of radius la / lb around the ends) overlap along the whole segment: one
        # connected empty region, one status for all of it
        covered = np.empty(n, bool)
        length = np.empty(n)
        _blocks(n, lambda lo, hi: kb.segment_cover(P, segments[lo:hi], l_pt, s_pt, covered[lo:hi], out[lo:hi],
                                                     length[lo:hi]))
        rest = np.flatnonzero(~covered)
        if rest.size == 0:
            return out
        # the rest exactly: the segment's hits with the filled surface cut it into pieces that each lie wholly on one
        # side; a piece is inside where its middle is (an exact winding number), or where the end it starts from
        # is, when that end's empty ball reaches past the rounding. Hits within ``tol`` of an end are that end
        # touching the surface (a root on the scalp), not a crossing.
        out[rest] = self._pieces_inside(P, segments[rest], l_pt, s_pt, end_tol)
        return out

    def _pieces_inside(self, P, segments, l_pt, s_pt, end_tol):
        """(r,) bool: has any piece of ``segments`` between two consecutive hits of the filled surface (or an end)
        the inside status; ``l_pt, s_pt``: the ends' distance bounds and certified statuses."""
        A, B = P[segments[:, 0]], P[segments[:, 1]]
        r = segments.shape[0]
        tol_a = tol_b = None
        if end_tol is not None and len(end_tol[0]):
            points, value = end_tol
            tol_a, tol_b = (np.where(find_sorted(points, segments[:, e])[1], value, 0.0) for e in (0, 1))
        owner, pos, nh, lo, hi, length, tol = segment_pieces(self.surface, A, B, tol_a, tol_b)
        ta = tol if tol_a is None else np.maximum(tol_a[owner], tol)
        tb = tol if tol_b is None else np.maximum(tol_b[owner], tol)
        status = np.zeros(owner.size, bool)
        decided = (hi - lo) * length[owner] <= tol  # a piece no longer than the rounding (two hits at one place)
        a, b = segments[owner, 0], segments[owner, 1]
        # an end's status holds along its piece where its empty ball reaches past the hits it ignores
        from_a = ~decided & (pos == 0) & (l_pt[a] > ta)
        status[from_a] = s_pt[a[from_a]]
        decided |= from_a
        from_b = ~decided & (pos == nh[owner]) & (l_pt[b] > tb)
        status[from_b] = s_pt[b[from_b]]
        decided |= from_b
        # a piece that lies wholly within an end's tolerance is that end's (a root's offset); so is the piece from a
        # root inside the surface to where its segment leaves (a root tucked within its tolerance, leaving at a slant)
        first, last = pos == 0, pos == nh[owner]
        decided |= first & (hi * length[owner] <= ta) | last & ((1 - lo) * length[owner] <= tb)
        if tol_a is not None:
            for at, end, lim in ((first, a, tol_a), (last, b, tol_b)):
                cand = np.flatnonzero(~decided & at & (lim[owner] > 0))
                if cand.size:
                    ends = end[cand]
                    known = l_pt[ends] > 0
                    ins = np.where(known, s_pt[ends], False)
                    if (~known).any():
                        ins[~known] = self.surface.inside(P[ends[~known]])
                        self.exact += int((~known).sum())
                    decided[cand[ins]] = True
        mid = np.flatnonzero(~decided)
        if mid.size:
            w = 0.5 * (lo[mid] + hi[mid])
            M = A[owner[mid]] + w[:, None] * (B[owner[mid]] - A[owner[mid]])
            status[mid] = self.surface.inside(M)
            self.exact += mid.size
        res = np.zeros(r, bool)
        res[owner[status]] = True
        return res


def crossing_edges(tracker, V, E):
    """Edges of ``E (e, 2)`` over points ``V`` (the points an :class:`InsideTracker` follows) that pass through the
    body of its surface.

    Returns (crossing (e,) bool, the crossing edges whose both ends are outside (c,), a point inside each (c, 3)).
    """
    surface = tracker.surface
    inside = tracker(V)
    e0, e1 = E[:, 0], E[:, 1]
    crossing = inside[e0] | inside[e1]
    p0, p1 = V[e0], V[e1]
    length = np.linalg.norm(p1 - p0, axis=1)
    lower_bound = tracker.lower_bound(V)
    maybe = ~crossing & (lower_bound[e0] + lower_bound[e1] < length)
    if maybe.any():  # the bounds of points that moved are loose: measure those ends afresh, then decide
        ends = np.unique(np.concatenate([e0[maybe], e1[maybe]]))
        tracker.anchor(V, ends)
        lower_bound = tracker.lower_bound(V)
    maybe = np.flatnonzero(~crossing & (lower_bound[e0] + lower_bound[e1] < length))
    if maybe.size:  # a third ball, at the middle, covers most edges that run along the skin at a small height
        dm = surface.distance(0.5 * (p0[maybe] + p1[maybe]), filled=True)
        half = 0.5 * length[maybe]
        covered = (lower_bound[e0[maybe]] + dm >= half) & (dm + lower_bound[e1[maybe]] >= half)
        maybe = maybe[~covered]
    if maybe.size == 0:
        return crossing, np.zeros(0, np.int64), np.zeros((0, 3))
    seg, _, t, _ = surface.segment_hits(p0[maybe], p1[maybe])
    if seg.size == 0:
        return crossing, np.zeros(0, np.int64), np.zeros((0, 3))
    # the first inside stretch of each crossing edge: from its first hit to the next one (or the far end)
    order = np.lexsort((t, seg))
    seg, t = seg[order], t[order]
    first = np.flatnonzero(np.r_[True, seg[1:] != seg[:-1]])
    t_in = t[first]
    has_next = np.r_[first[1:], seg.size] - first > 1
    t_out = np.where(has_next, t[np.minimum(first + 1, seg.size - 1)], 1.0)
    idx = maybe[seg[first]]
    crossing[idx] = True
    a, d = p0[idx], p1[idx] - p0[idx]
    return crossing, idx, a + (0.5 * (t_in + t_out))[:, None] * d


class InsideTracker:
    """Inside status of ``k`` moving points, re-tested only where a point may have crossed the surface.

    The generalized winding number of every point is computed once; afterwards a point that moved farther than its
    distance to the filled surface gets its winding number updated by the signed crossings of the segment it moved
    along (exact for a closed surface, including self-intersecting ones, where the winding number counts shells),
    which costs a ray cast instead of a fresh winding-number evaluation (whose set-up alone is the cost of ~10k
    queries). :meth:`refresh` re-evaluates the winding number of every point whose status came from crossings
    (a ray through an edge or vertex of the surface could count a crossing twice; this catches it).
    """

    def __init__(self, surface, X):
        self.surface = surface
        self.tested = 0
        self.refresh(X)

    def refresh(self, X=None):
        """Recompute from scratch (all points when ``X`` is given, else those whose status came from crossings)."""
        if X is not None:
            self.X = np.array(X, np.float64)
            self.d = self.surface.distance(self.X, filled=True)
            self.w = self.surface.winding(self.X)
            self.touched = np.zeros(self.X.shape[0], bool)
            self.tested += self.X.shape[0]
        else:
            idx = np.flatnonzero(self.touched)
            self.w[idx] = self.surface.winding(self.X[idx])
            self.touched[idx] = False
            self.tested += idx.size
        self.ins = self.w >= 0.5
        return self.ins.copy()

    def __call__(self, X):
        """(k,) bool: which of the points ``X (k, 3)`` are inside."""
        moved = np.linalg.norm(X - self.X, axis=1)
        stale = np.flatnonzero(moved >= self.d)
        if stale.size:
            Q = np.ascontiguousarray(X[stale])
            self.w[stale] += self.surface.winding_change(self.X[stale], Q)
            self.touched[stale] = True
            self.ins[stale] = self.w[stale] >= 0.5
            self.d[stale] = self.surface.distance(Q, filled=True)
            self.X[stale] = Q
            self.tested += stale.size
        return self.ins.copy()

    def anchor(self, X, idx):
        """Measure the distances of points ``idx`` at their current positions ``X[idx]`` (their status is current
        after a call), so their bounds become exact."""
        if idx.size:
            Q = np.ascontiguousarray(X[idx])
            self.d[idx] = self.surface.distance(Q, filled=True)
            self.X[idx] = Q

    def lower_bound(self, X):
        """(k,) lower bounds of the points' distances to the filled surface (call after ``self(X)``)."""
        return np.maximum(self.d - np.linalg.norm(X - self.X, axis=1), 0.0)
