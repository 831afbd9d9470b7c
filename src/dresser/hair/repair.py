"""Guarantees after read-back: roots on the scalp, no new penetration, tucked points no deeper than in proportion.

Every correction is a displacement of some points spread to their neighbours on the same strand or card with
a smooth (raised-cosine) falloff, so strands stay smooth; strand roots that sit on the scalp are pinned.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def falloff(d, radius):
    """Raised cosine: 1 at distance 0, 0 from ``radius`` on, smooth at both ends."""
    x = np.clip(np.asarray(d) / radius, 0.0, 1.0)
    return 0.5 * (1.0 + np.cos(np.pi * x))


class Spreader:
    """Spreads displacements of chosen points to their neighbours (same piece, within ``radius``)."""

    def __init__(self, structure, coords, radius, pinned=None):
        self.s = structure
        self.coords = coords  # arc length (strands) or rest positions (cards)
        self.radius = radius
        self.pinned = np.zeros(structure.piece.size, bool) if pinned is None else pinned
        self._tree = None if structure.is_strands else cKDTree(coords)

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
        if len(idx) == 0:
            return P
        best = np.zeros(P.shape[0])
        move = np.zeros_like(P)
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
        return P + move


def segment_samples(P, segments, spacing, max_samples=8):
    """Interior sample points of segments: (samples (q, 3), segment of each sample (q,), parameter (q,))."""
    a, b = P[segments[:, 0]], P[segments[:, 1]]
    length = np.linalg.norm(b - a, axis=1)
    m = np.clip(np.ceil(length / spacing).astype(np.int64), 1, max_samples)
    seg = np.repeat(np.arange(segments.shape[0]), m)
    k = np.arange(seg.size) - np.repeat(np.cumsum(m) - m, m)
    t = (k + 1) / (m[seg] + 1)
    return a[seg] + t[:, None] * (b[seg] - a[seg]), seg, t


def push_out(surface, Q, clearance):
    """Displacements that move inside points ``Q`` to the surface plus ``clearance`` along the way out."""
    dist, tri, C, _ = surface.closest(Q)
    out = C - Q
    n = np.linalg.norm(out, axis=1, keepdims=True)
    # a point exactly on the surface leaves along the face normal
    direction = np.where(n > 1e-12, out / np.maximum(n, 1e-300), surface.N[tri])
    return C + clearance * direction - Q
