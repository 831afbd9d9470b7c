"""Moving points out of a surface smoothly: the shared mechanics of the hair repair and the garment verification.

Every correction is a displacement of some points spread to their neighbours on the same strand, card or garment
piece with a smooth (raised-cosine) falloff, so curves and cloth stay smooth; pinned points (scalp roots) stay put.
"""

from __future__ import annotations

from functools import cached_property

import numpy as np


def falloff(d, radius):
    """Raised cosine: 1 at distance 0, 0 from ``radius`` on, smooth at both ends."""
    x = np.clip(np.asarray(d) / radius, 0.0, 1.0)
    return 0.5 * (1.0 + np.cos(np.pi * x))


def lower_bounds(bounds, rows, steps, margin):
    """Lower the distance bounds of the points ``rows`` (distinct) that moved by ``steps (r, 3)``: by each step's
    length plus ``margin`` (its rounding), so that they still bound the distances from where the points went (the ball
    of the lowered radius lies in the old empty ball)."""
    bounds[rows] -= np.sqrt(np.einsum("ij,ij->i", steps, steps)) + margin


class Spreader:
    """Spreads displacements of chosen points to their neighbours (same piece, within ``radius``).

    ``coords``: arc lengths (strands) or rest positions (cards); for strands, ``scale`` multiplies the arc lengths
    (the compiled spread forms each product where it needs it, so no scaled copy of the groom's arcs is made)."""

    def __init__(self, structure, coords, radius, pinned=None, scale=1.0):
        self.s = structure
        self._coords = coords
        self.scale = scale
        if scale != 1.0 and not structure.is_strands:
            raise ValueError("a scale applies to the arc lengths of strands only")
        self.radius = radius
        self.pinned = np.zeros(coords.shape[0], bool) if pinned is None else pinned
        if structure.is_strands:  # strands spread along their arc length; cards by distance, through a tree
            self._tree = None
        else:
            from scipy.spatial import cKDTree

            self._tree = cKDTree(coords)

    @cached_property
    def coords(self):
        """The arc lengths times the scale (strands), or the rest positions (cards)."""
        return self._coords * self.scale if self.scale != 1.0 else self._coords

    def neighbours(self, i):
        if self.s.is_strands:
            c = self.s.piece[i]
            a, b = self.s.offsets[c], self.s.offsets[c + 1]
            j = np.arange(a, b)
            d = np.abs(self.coords[a:b] - self.coords[i])
        else:
            j = np.asarray(self._tree.query_ball_point(self.coords[i], self.radius), np.int64)
            j = j[self.s.piece[j] == self.s.piece[i]]
            d = np.linalg.norm(self.coords[j] - self.coords[i], axis=1)
        keep = d < self.radius
        return j[keep], d[keep]

    def apply(self, P, idx, delta):
        """Return P moved: each point takes the strongest of the falloff-weighted offender displacements."""
        P = P.copy()
        self.apply_in_place(P, idx, delta)
        return P

    def apply_in_place(self, P, idx, delta, moved=None, bounds=None, margin=0.0):
        """Move ``P`` itself as :meth:`apply` would; ``moved (k,) bool``: set where a point gets a nonzero move;
        ``bounds (k,)``: lower bounds of the points' distances to a surface, lowered by each nonzero move's length
        plus ``margin`` (the rounding of the move), so that they still bound the distances where the points went."""
        if len(idx) == 0:
            return
        if moved is None:
            moved = np.zeros(P.shape[0], bool)
        if self.s.is_strands:
            from ..kernels.spread import spread_strands

            if spread_strands is not None:  # compiled (dresser.kernels.spread): only the points reached are written
                spread_strands(P, self.s, self._coords, self.pinned, self.radius, idx, delta, moved, self.scale,
                               bounds, margin)
                return
            move = self._strand_moves(P.shape[0], np.asarray(idx), np.asarray(delta))
        else:
            move = self._card_moves(P.shape[0], idx, delta)
        now = (move[:, 0] != 0) | (move[:, 1] != 0) | (move[:, 2] != 0)
        moved |= now
        if bounds is not None:
            rows = np.flatnonzero(now)
            lower_bounds(bounds, rows, move[rows], margin)
        P += move

    def _card_moves(self, k, idx, delta):
        best = np.zeros(k)
        move = np.zeros((k, 3))
        mag = np.linalg.norm(delta, axis=1)
        for i, d_i, m_i in zip(idx, delta, mag):
            j, dist = self.neighbours(i)
            w = falloff(dist, self.radius)
            w[self.pinned[j]] = 0.0
            if not self.pinned[i]:
                w[j == i] = 1.0
            strength = w * m_i
            take = strength > best[j]
            best[j[take]] = strength[take]
            move[j[take]] = w[take, None] * d_i
        return move


    def _strand_moves(self, k, idx, delta):
        """Vectorized form for strands: neighbours are the points at index offsets -m..m on the same strand.

        Arc length grows monotonically along a strand, so each offender is followed outwards, one index step at a
        time in each direction, only while it still reaches within the radius (a few steps, not the strand length).
        """
        piece, coords = self.s.piece, self.coords
        mag = np.linalg.norm(delta, axis=1)
        best = np.zeros(k)
        move = np.zeros((k, 3))
        n = idx.size
        # within one pass (one index offset) two offenders reach the same point only if an offender is listed twice
        distinct = n == 0 or int(np.bincount(idx).max()) <= 1

        def visit(sel, j2, w):
            strength = w * mag[sel]
            if not distinct:
                # several offenders may reach one point in this pass: keep the strongest (sort, last wins)
                order = np.argsort(strength, kind="stable")
                sel, j2, w, strength = sel[order], j2[order], w[order], strength[order]
            take = strength > best[j2]
            j3 = j2[take]
            best[j3] = strength[take]
            move[j3] = w[take, None] * delta[sel[take]]

        visit(np.arange(n), idx, np.where(self.pinned[idx], 0.0, 1.0))
        for step in (1, -1):
            sel = np.arange(n)
            off = 0
            while sel.size:
                off += step
                j = idx[sel] + off
                ok = (j >= 0) & (j < k)
                sel, j = sel[ok], j[ok]
                same = piece[j] == piece[idx[sel]]
                sel, j = sel[same], j[same]
                d = np.abs(coords[j] - coords[idx[sel]])
                near = d < self.radius
                sel, j, d = sel[near], j[near], d[near]
                if sel.size:
                    w = falloff(d, self.radius)
                    w[self.pinned[j]] = 0.0
                    visit(sel, j, w)
        return move


def segment_samples(P, segments, spacing, max_samples=8):
    """Interior sample points of segments: (samples (q, 3), segment of each sample (q,), parameter (q,))."""
    a, b = P[segments[:, 0]], P[segments[:, 1]]
    length = np.linalg.norm(b - a, axis=1)
    m = np.clip(np.ceil(length / spacing).astype(np.int64), 1, max_samples)
    seg = np.repeat(np.arange(segments.shape[0]), m)
    k = np.arange(seg.size) - np.repeat(np.cumsum(m) - m, m)
    t = (k + 1) / (m[seg] + 1)
    return a[seg] + t[:, None] * (b[seg] - a[seg]), seg, t


def way_out(surface, Q, inside):
    """Closest points ``C (q, 3)`` of points ``Q`` on the hole-filled surface, their distances ``(q,)`` and the unit
    directions ``(q, 3)`` from C toward the outside (away from Q for the points ``inside (q,)`` bool, toward it for
    the others; the triangle's normal for a point on the surface)."""
    Q = np.ascontiguousarray(Q, np.float64)
    C, N = surface.closest_filled(Q)
    out = Q - C
    d = np.linalg.norm(out, axis=1)
    u = np.where(d[:, None] > 1e-12, out / np.maximum(d, 1e-300)[:, None], N)
    u[inside] *= -1.0
    return C, d, u


def push_out(surface, Q, clearance, filled=False):
    """Displacements that move inside points ``Q`` to the surface plus ``clearance`` along the way out.

    ``filled``: leave through the hole-filled copy (the surface the inside test is about), for points whose
    closest skin point does not lead out (inside near a filled hole)."""
    if filled:
        C, N = surface.closest_filled(Q)
    else:
        _, tri, C, _ = surface.closest(Q)
        N = surface.N[tri]
    out = C - Q
    n = np.linalg.norm(out, axis=1, keepdims=True)
    # a point exactly on the surface leaves along the face normal
    direction = np.where(n > 1e-12, out / np.maximum(n, 1e-300), N)
    return C + clearance * direction - Q
