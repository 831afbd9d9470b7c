"""Hair as a layer under a garment (``dresser garment --under-hair``): the target's hair that the transferred garment
covers pressed under it, so that no hair passes through a hat, a hood or a collar.

Data flow::

    press_hair(hair, V, F, skin, gap)
      covered  = the hair points the garment covers: the segment from a point's closest skin point to the point
                 crosses a garment triangle (exact hits); hair below a hat's opening, beside a collar, is not covered
      press    = every covered point down its own line toward the skin, to ``gap`` under the garment's first
                 triangle on that line (or halfway, where the garment lies nearer the skin than twice the gap): as a
                 hat presses hair flat toward the scalp, not sideways
      rounds   = a hair segment or card triangle still through the garment (two pressed points whose chord cuts a
                 curved crown, a card edge under a tight band): its ends pressed further (0.7 of their height a round)
      counts   = the crossings before and after (hair segments through garment triangles, garment edges through card
                 triangles), the points pressed, the largest press, hair points inside the skin before and after

Invariants: the garment does not move (it was transferred and checked; the hair gives way, as hair under a hat does);
a point the garment does not cover and no crossing touches stays bit for bit; a pressed point stays on the line from
its closest skin point, on the outside (a root on the scalp has nowhere to go and stays); hair inside the skin before
is left where it is. ``P (k, 3) float64`` are the hair's points throughout.
"""

from __future__ import annotations

import numpy as np

from ..geometry.edges import unique_edges
from ..geometry.surface import TriangleIndex
from ..model import Curves, Mesh, hair_points


def hair_edges(hair):
    """(e, 2) int64: a strand's consecutive control points, or the unique edges of a card mesh's triangles (its
    polygons' edges and the diagonals that triangulate them: every edge of a triangle the hair shows)."""
    if isinstance(hair, Curves):
        return hair.segments()
    return unique_edges(Mesh.from_triangles(hair.V, hair.F))


class HairCrossings:
    """The crossings of hair and a fixed garment ``V (n, 3)``, ``F (f, 3)``: hair segments through garment triangles,
    and (cards) garment edges through card triangles."""

    def __init__(self, V, F, hair, E):
        self.V, self.F = np.ascontiguousarray(V, np.float64), np.ascontiguousarray(F, np.int64)
        self.index = TriangleIndex(self.V[self.F])
        self.E = E
        self.T = np.ascontiguousarray(hair.F, np.int64) if isinstance(hair, Mesh) else None
        self.GE = unique_edges(Mesh.from_triangles(self.V, self.F))

    def __call__(self, P):
        """(segments: (hair edge (q,), garment triangle (q,), t (q,)), edges: (garment edge (r,), card triangle
        (r,), t (r,)) at hair points ``P``)."""
        seg, tri, t, _ = self.index.segment_hits(P[self.E[:, 0]], P[self.E[:, 1]])
        if self.T is None or self.T.shape[0] == 0:
            none = (np.zeros(0, np.int64), np.zeros(0, np.int64), np.zeros(0))
            return (seg, tri, t), none
        ge, ct, t2, _ = TriangleIndex(P[self.T]).segment_hits(self.V[self.GE[:, 0]], self.V[self.GE[:, 1]])
        return (seg, tri, t), (ge, ct, t2)

    def count(self, P):
        (seg, _, _), (ge, _, _) = self(P)
        return int(seg.size + ge.size)


def press_hair(hair, V, F, skin, gap, rounds=24):
    """The hair ``hair`` (:class:`~dresser.model.Curves` or a card :class:`~dresser.model.Mesh`) pressed under the
    garment ``V, F`` (see the module's notes); ``skin`` the target's :class:`~dresser.geometry.surface.Surface`,
    ``gap`` how far under the garment a pressed point lies.

    Returns (P (k, 3), counts): the crossings before and after, the points pressed, the largest press, the hair
    points inside the skin before and after."""
    P0 = np.array(hair_points(hair), np.float64)
    E = hair_edges(hair)
    cross = HairCrossings(V, F, hair, E)
    inside = skin.inside(P0)
    (seg, _, _), (ge, _, _) = cross(P0)
    before = {"segments": int(seg.size), "garment_edges": int(ge.size)}
    _, _, S, _ = skin.closest(P0)
    height = np.linalg.norm(P0 - S, axis=1)
    up = (P0 - S) / np.maximum(height, 1e-300)[:, None]
    # the points the garment covers: the garment lies between them and the skin
    covered = np.zeros(P0.shape[0], bool)
    under = height.copy()
    out = np.flatnonzero(~inside & (height > 0))
    if out.size:
        s, _, t, _ = cross.index.segment_hits(S[out], P0[out])
        first = np.r_[True, s[1:] != s[:-1]] if s.size else np.zeros(0, bool)
        s, t = s[first], t[first]  # (sorted by segment, then triangle: the nearest hit per segment below)
        if s.size:
            nearest = np.full(out.size, np.inf)
            np.minimum.at(nearest, s, t)
            hit = np.isfinite(nearest)
            covered[out[hit]] = True
            under[out[hit]] = nearest[hit] * height[out[hit]]
    P = P0.copy()
    room = np.maximum(under - gap, 0.5 * under)  # under the garment by the gap, or halfway where it lies closer
    P[covered] = S[covered] + room[covered, None] * up[covered]
    (seg, tri, t), (ge, ct, t2) = cross(P)
    r = 0
    for r in range(rounds):  # a chord of two pressed points through a curved garment: both pressed further
        if seg.size + ge.size == 0:
            break
        ends = np.unique(np.concatenate([E[seg].ravel(), cross.T[ct].ravel() if ge.size else np.zeros(0, np.int64)]))
        ends = ends[~inside[ends]]
        if ends.size == 0:
            break
        covered[ends] = True
        room[ends] = np.where(covered[ends], 0.7 * np.minimum(room[ends], np.linalg.norm(P[ends] - S[ends], axis=1)),
                              0.7 * height[ends])
        P[ends] = S[ends] + room[ends, None] * up[ends]
        (seg, tri, t), (ge, ct, t2) = cross(P)
    after = {"segments": int(seg.size), "garment_edges": int(ge.size)}
    inside_after = skin.inside(P)
    move = np.linalg.norm(P - P0, axis=1)
    return P, {"crossings_before": before, "crossings_after": after, "points_pressed": int((move > 0).sum()),
               "largest_press": float(move.max(initial=0.0)), "rounds": r + 1,
               "inside_skin": {"before": int(inside.sum()), "after": int(inside_after.sum()),
                               "new": int((inside_after & ~inside).sum())}}
