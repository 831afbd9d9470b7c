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

from .pushout import segment_samples


class CellBalls:
    """Inside tests of points that each belong to a cell with a centre (a cage tet and its centroid).

    Per cell, once and only for the cells asked about: the centre's distance ``d`` to the hole-filled surface and its
    inside status. The ball of radius ``d`` around the centre holds no surface, so it lies wholly on one side: a point
    closer to the centre than ``d`` has the centre's status, exactly (``d - |q - c|`` is a lower bound of its own
    distance). With ``vertices`` and ``cells`` (the cage's vertex positions and tets), a point that its centre's ball
    does not hold tries the balls around its cell's four vertices too (measured on a 100k-strand groom: 62k of the
    101k points off the scalp that centre balls leave open). Only the remaining points get a winding number of their
    own. Hair points cluster in few cells (3.2M points in 60k tets), so most of them are answered by one query per
    cell. The surface must not move while this is used.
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

    def _measure(self, d, ins, X, idx):
        """Distance and status of the points ``X[idx]`` whose entries in ``d`` are still unknown."""
        unknown = np.isnan(d[idx])
        if not unknown.any():
            return
        mark = np.zeros(d.size, bool)
        mark[idx[unknown]] = True
        need = np.flatnonzero(mark)
        sd = self.surface.signed_distance(X[need])
        d[need] = np.abs(sd)
        ins[need] = sd < 0

    def _ensure(self, cells):
        self._measure(self.d, self.ins, self.C, cells)

    def center_inside(self, cells):
        """(q,) bool: inside status of the centres of ``cells``."""
        cells = np.asarray(cells, np.int64)
        if cells.size:
            self._ensure(cells)
        return self.ins[cells]

    def bounds(self, Q, cells):
        """Lower bounds of the distances of ``Q (q, 3)`` (in ``cells (q,)``) to the filled surface (may be < 0), and the
        status that each positive bound certifies: ((q,), (q,) bool)."""
        cells = np.asarray(cells, np.int64)
        if cells.size == 0:
            return np.zeros(0), np.zeros(0, bool)
        self._ensure(cells)
        D = Q - self.C[cells]
        lb = self.d[cells] - np.sqrt(np.einsum("ij,ij->i", D, D))
        status = self.ins[cells]
        if self.V is not None:
            weak = np.flatnonzero(lb <= 0)
            if weak.size:
                tv = self.T[cells[weak]]
                self._measure(self.dv, self.insv, self.V, tv.ravel())
                E = Q[weak][:, None, :] - self.V[tv]
                lbv = self.dv[tv] - np.sqrt(np.einsum("ijk,ijk->ij", E, E))
                k = np.argmax(lbv, axis=1)
                best = np.take_along_axis(lbv, k[:, None], axis=1)[:, 0]
                better = best > lb[weak]
                lb[weak[better]] = best[better]
                status[weak[better]] = self.insv[np.take_along_axis(tv, k[:, None], axis=1)[better, 0]]
        return lb, status

    def inside(self, Q, cells, points=None):
        """(q,) bool: which of the points ``Q (q, 3)``, in ``cells (q,)``, are inside (exact as a winding number).
        ``points``: their indices, to :meth:`remember` the results."""
        Q = np.asarray(Q, np.float64).reshape(-1, 3)
        cells = np.asarray(cells, np.int64)
        if cells.size == 0:
            return np.zeros(0, bool)
        lb, out = self.bounds(Q, cells)
        unsure = np.flatnonzero(lb <= 0)
        if unsure.size:
            if self.surface.exact_sign:  # the exact distance comes with the sign: a better bound to remember
                sd = self.surface.signed_distance(Q[unsure])
                out[unsure] = sd < 0
                lb[unsure] = np.abs(sd)
            else:
                out[unsure] = self.surface.inside(Q[unsure])
            self.exact += unsure.size
        if points is not None and self._point_lb is not None:
            self._point_lb[points] = lb
            self._point_st[points] = out
        return out

    def segments_inside(self, P, segments, cells, spacing):
        """(s,) bool: has segment ``segments[i]`` (point indices into ``P``; ``cells`` = cell of every point) an
        interior sample (every ``spacing``) inside the surface. A sample within an end's empty ball takes that
        ball's status; the others get a winding number."""
        out = np.zeros(segments.shape[0], bool)
        if segments.shape[0] == 0:
            return out
        a, b = segments[:, 0], segments[:, 1]
        # each end point once (interior points of a strand end two segments)
        mark = np.zeros(P.shape[0], bool)
        mark[a] = True
        mark[b] = True
        ends = np.flatnonzero(mark)
        slot = np.empty(P.shape[0], np.int64)
        slot[ends] = np.arange(ends.size)
        if self._point_lb is None:
            l_end, s_end = self.bounds(P[ends], cells[ends])
        else:  # ends tested at their current position keep that bound (a status counts only where it is > 0)
            l_end, s_end = self._point_lb[ends], self._point_st[ends]
            miss = np.flatnonzero(np.isnan(l_end))
            if miss.size:
                l_end[miss], s_end[miss] = self.bounds(P[ends[miss]], cells[ends[miss]])
        la, sa = l_end[slot[a]], s_end[slot[a]]
        lb, sb = l_end[slot[b]], s_end[slot[b]]
        length = np.linalg.norm(P[b] - P[a], axis=1)
        # the two end balls (empty, of radius la / lb around the ends) overlap along the whole segment: one
        # connected empty region, one status for all of it
        covered = (la > 0) & (lb > 0) & (la + lb > length)
        out[covered] = sa[covered]
        rest = np.flatnonzero(~covered)
        if rest.size == 0:
            return out
        la, lb, sa, sb, length = la[rest], lb[rest], sa[rest], sb[rest], length[rest]
        Q, which, t = segment_samples(P, segments[rest], spacing)
        from_a = la[which] - t * length[which]
        from_b = lb[which] - (1 - t) * length[which]
        ins = np.where(from_a > 0, sa[which], sb[which])
        unsure = np.flatnonzero((from_a <= 0) & (from_b <= 0))
        if unsure.size:
            ins[unsure] = self.surface.inside(Q[unsure])
            self.exact += unsure.size
        out[rest[which[ins]]] = True
        return out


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
