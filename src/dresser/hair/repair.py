"""Repairs after the read-back: roots back onto the scalp, tucked points at their depth, then the points and the
segments that entered the skin pushed out with a smooth falloff along their strand or card, retested until clean."""

from __future__ import annotations

import time

import numpy as np

from ..geometry.pushout import Spreader, lower_bounds, push_out, segment_samples
from ..geometry.tracking import segment_pieces


def run_repairs(binding, P, skin_t, balls, scale, h, counts, rounds, inside_before, seg_before, skin_frame, timings):
    """Roots, tucked depth, then points and segments; ``inside_before`` / ``seg_before`` are the inside tests of
    the read-back positions ``P``, which stay valid for every point that the steps below do not move."""
    s = binding.structure
    moved = np.zeros(P.shape[0], bool)  # points moved since the last retest (P is moved in place)
    pinned = np.zeros(P.shape[0], bool)
    pinned[binding.root_points] = True
    # strands: the source arc lengths, scaled where compared (see Spreader); cards: their read-back positions
    coords, arc_scale = (binding.source_arc, scale) if s.is_strands else (P.copy(), 1.0)
    radius = binding.params["falloff"] * h
    clearance = binding.params["clearance"] * h
    # the remembered distance bounds of the tested points are lowered by every move (plus its rounding), so a point
    # that moved less than its bound is still on the same side: only the others are tested again (see retest)
    bounds = balls.point_bounds
    # (the hair lies in the deformed cage, and moves a few edge lengths at most: the rounding of a move is below this)
    extent = float(np.abs(balls.V).max()) if balls.V is not None else float(np.abs(P).max(initial=0.0))
    margin = 1e-9 * h + 16 * np.finfo(np.float64).eps * (extent + 10 * h)
    root_in = root_known = root_dist = None
    t = time.perf_counter()
    # (a) roots back onto the target scalp at the same surface location and proportional offset
    if binding.root_points.size:
        frame = skin_frame.frames(binding.root_tri)
        base = skin_frame.at(binding.root_tri, binding.root_bary)
        if skin_t is not skin_frame:  # the stand-in's scalp point, onto the real scalp
            base = skin_t.closest(base)[2]
        off = scale * np.einsum("qk,qkd->qd", binding.root_offset, frame)
        # a root counted on the source scalp (within root_tolerance of its diagonal) stays within it on the
        # target: the scaled offset is capped there (a head that grows more than its bounding box would else
        # carry a root just past it)
        lim = binding.params["root_tolerance"] * skin_t.diagonal
        n_off = np.linalg.norm(off, axis=1)
        far = n_off > lim
        off[far] *= (lim / n_off[far])[:, None]
        target = base + off
        # a placed root's distance to the skin is at most its offset from its own scalp point (a skin point): the
        # QA's root figures, by construction (NaN for the roots pushed out just below: measured there)
        root_dist = np.linalg.norm(off, axis=1)
        root_dist[far] = np.nan  # capped at the tolerance: measured, so that rounding of the cap cannot pass it
        # a root that was outside the source skin and lands inside a concave bit of the target: onto it
        was_out = ~binding.inside_src[binding.root_points]
        root_in = balls.inside(target, binding.tets[binding.root_points])
        ins = was_out & root_in
        # roots stay pinned from here on: their status is final, except for those pushed out just below
        root_known = ~ins
        if ins.any():
            root_dist[ins] = np.nan
            target[ins] += push_out(skin_t, target[ins], 1e-4 * skin_t.diagonal)
            # near a filled hole the closest skin point may not lead out: leave through the filled surface
            again = np.flatnonzero(ins)[skin_t.inside(target[ins])]
            if again.size:
                target[again] += push_out(skin_t, target[again], 1e-4 * skin_t.diagonal, filled=True)
        delta = target - P[binding.root_points]
        free_roots = Spreader(s, coords, radius, pinned=np.zeros_like(pinned), scale=arc_scale)
        free_roots.apply_in_place(P, binding.root_points, delta, moved, bounds, margin)
        counts["roots_moved"] = int((np.linalg.norm(delta, axis=1) > 0).sum())
    spread = Spreader(s, coords, radius, pinned=pinned, scale=arc_scale)
    timings["repair_roots"] = time.perf_counter() - t
    t = time.perf_counter()
    # (b) points tucked inside the source skin: no deeper than their source depth times the head's scale
    tucked = np.flatnonzero(binding.inside_src & ~pinned)
    # per tucked point: inside state and skin distance where measured at its final position (NaN: not), for the QA
    tucked_in = np.zeros(tucked.size, bool)
    tucked_dist = np.full(tucked.size, np.nan)

    def clamp_depth(P, at):
        """Clamp the tucked points ``tucked[at]``; returns how many were too deep."""
        if at.size == 0:
            return 0
        idx = tucked[at]
        inside_t = balls.inside_at(P, idx, binding.tets)
        tucked_in[at] = inside_t
        dist, tri, C, _ = skin_t.closest(P[idx])
        tucked_dist[at] = dist
        allowed = binding.depth_src[idx] * scale
        deep = inside_t & (dist > allowed * (1 + 1e-6) + 1e-12)
        if deep.any():
            i = idx[deep]
            direction = (C[deep] - P[i]) / np.maximum(dist[deep], 1e-300)[:, None]
            P[i] = C[deep] - direction * allowed[deep, None]
            moved[i] = True
            balls.forget(i)
            tucked_dist[at[deep]] = np.nan
        return int(deep.sum())

    counts["depth_clamped"] = clamp_depth(P, np.arange(tucked.size))
    P_tucked = P[tucked].copy()
    timings["repair_depth"] = time.perf_counter() - t
    t = time.perf_counter()
    # (c) points and (d) segments that were outside the source skin must be outside the target skin.
    # The target skin does not move, so only points that moved (and segments with a moved end) can change
    # state: starting from the read-back's tests, every step re-tests just those, and the state stays exact.
    outside_src = ~binding.inside_src
    check = binding.candidates[outside_src[binding.candidates] & ~pinned[binding.candidates]]
    point_in = inside_before.copy()
    seg_in = seg_before.copy()
    retest(binding, P, moved, balls, h, check, point_in, seg_in)
    for k in range(rounds):
        bad = check[point_in[check]]
        if k == rounds - 1 and bad.size:
            # last round: move what is still inside on its own, with a larger gap
            _add(P, bad, push_out(skin_t, P[bad], 2.0 * clearance), moved, bounds, margin)
            counts["points_pushed"] += int(bad.size)
        elif bad.size:
            spread.apply_in_place(P, bad, push_out(skin_t, P[bad], clearance), moved, bounds, margin)
            counts["points_pushed"] += int(bad.size)
        pushes = segment_pushes(binding, P, skin_t, np.flatnonzero(seg_in), h, clearance)
        if pushes is not None:
            uniq, d = pushes
            seg = s.segment_pairs(uniq)
            ends = np.concatenate([seg[:, 0], seg[:, 1]])
            spread.apply_in_place(P, ends, np.concatenate([d, d]), moved, bounds, margin)
            counts["segments_pushed"] += int(uniq.size)
        if not retest(binding, P, moved, balls, h, check, point_in, seg_in):
            break
    # what the rounds left (a segment's spread push of the last round can carry a point back in): each point
    # and each crossing segment's ends out on their own, without spreading, until nothing is left
    for _ in range(8):
        bad = check[point_in[check]]
        crossing = np.flatnonzero(seg_in)
        if not bad.size and not crossing.size:
            break
        if bad.size:
            _add(P, bad, push_out(skin_t, P[bad], 2.0 * clearance), moved, bounds, margin)
            counts["points_pushed"] += int(bad.size)
        flaps, crossing = _flap_moves(binding, P, skin_t, crossing, 2.0 * clearance)
        if flaps is not None:
            rows, move = flaps
            free = ~pinned[rows]
            _add(P, rows[free], move[free], moved, bounds, margin)
            counts["segments_pushed"] += int(free.sum())
        pushes = segment_pushes(binding, P, skin_t, crossing, h, 2.0 * clearance, with_exit=True)
        if pushes is not None:
            uniq, d, exit_point = pushes
            seg = s.segment_pairs(uniq)
            for end in (0, 1):
                free = ~pinned[seg[:, end]]
                rows = seg[free, end]
                _add(P, rows, _to_exit_side(P[rows], d[free], exit_point[free], 2.0 * clearance), moved, bounds,
                     margin)
            counts["segments_pushed"] += int(uniq.size)
        if not retest(binding, P, moved, balls, h, check, point_in, seg_in):
            break
    # a push spread along a card can carry a tucked neighbour deeper again: clamp those once more (tucked points
    # end no segment that is checked, and outside points do not move here, so the states above stay exact)
    counts["depth_clamped"] += clamp_depth(P, np.flatnonzero(_rows_differ(P[tucked], P_tucked)))
    timings["repair_push"] = time.perf_counter() - t
    state = {"point_in": point_in, "seg_in": seg_in, "root_in": root_in, "root_known": root_known, "root_dist": root_dist,
             "tucked": tucked, "tucked_in": tucked_in, "tucked_dist": tucked_dist}
    return P, counts, state

def segment_pushes(binding, P, skin_t, crossing, h, gap, with_exit=False):
    """The segments ``segments_to_check[crossing]`` whose samples lie inside the skin (segment indices, (u,)) and,
    per segment, the largest push of its inside samples to ``gap`` outside ((u, 3)), the push both of its ends
    take; None when no sample is inside. ``with_exit``: also the point where that sample leaves the skin ((u, 3))."""
    if crossing.size == 0:
        return None
    seg_check = binding.segments_to_check
    pairs = binding.checked_segments[crossing]
    Q, which, _ = segment_samples(P, pairs, 0.5 * h)
    # and the middle of every piece between two hits of the filled surface (the pieces that the exact segment test
    # judges: a chord that clips the skin between two samples, an ear's rim, has its inside piece's middle here);
    # a piece that reaches an end is inside only where that end is, and the end is pushed as a point (pushing its
    # segment as well would carry it twice as far, behind an ear into the ear)
    A, B = P[pairs[:, 0]], P[pairs[:, 1]]
    owner, _, _, lo, hi, length, tol = segment_pieces(skin_t, A, B)
    real = ((hi - lo) * length[owner] > tol) & (lo > 0) & (hi < 1)
    owner, mid = owner[real], 0.5 * (lo[real] + hi[real])
    Q = np.concatenate([Q, A[owner] + mid[:, None] * (B[owner] - A[owner])])
    which = np.concatenate([which, owner])
    ins = skin_t.inside(Q)
    if not ins.any():
        return None
    push = push_out(skin_t, Q[ins], gap)
    segs = seg_check[crossing[which[ins]]]
    order = np.argsort(-np.linalg.norm(push, axis=1), kind="stable")
    uniq, first = np.unique(segs[order], return_index=True)
    if not with_exit:
        return uniq, push[order][first]
    d = push[order][first]
    n = np.linalg.norm(d, axis=1, keepdims=True)
    exit_point = Q[ins][order][first] + d - gap * d / np.maximum(n, 1e-300)
    return uniq, d, exit_point

def _flap_moves(binding, P, skin_t, crossing, gap):
    """Segments ``segments_to_check[crossing]`` that pass through a thin flap of skin (an ear), in on one face and
    out of the opposite one with both ends outside: the end nearer the flap is carried through it to the other end's
    side, ``gap`` beyond the face there (pushing the segment off either face alone puts it back through the flap,
    round after round). Returns ((point rows, moves) or None, the crossing segments left to the other pushes)."""
    if crossing.size == 0:
        return None, crossing
    pairs = binding.checked_segments[crossing]
    A, B = P[pairs[:, 0]], P[pairs[:, 1]]
    owner, _, _, lo, hi, length, _, t_lo, t_hi = segment_pieces(skin_t, A, B, with_triangles=True)
    inner = np.flatnonzero((t_lo >= 0) & (t_hi >= 0))
    if inner.size == 0:
        return None, crossing
    W = A[owner[inner]] + (0.5 * (lo[inner] + hi[inner]))[:, None] * (B[owner[inner]] - A[owner[inner]])
    inner = inner[skin_t.inside(W)]
    T = skin_t._triangle_index().P
    def normal(t):
        n = np.cross(T[t, 1] - T[t, 0], T[t, 2] - T[t, 0])
        return n / np.maximum(np.linalg.norm(n, axis=1), 1e-300)[:, None]
    n_in, n_out = normal(t_lo[inner]), normal(t_hi[inner])
    through = np.einsum("kd,kd->k", n_in, n_out) < -0.5  # opposite faces of a flap
    inner, n_in, n_out = inner[through], n_in[through], n_out[through]
    # one flap per segment (its first): the segment's other pushes handle what else it crosses
    seg_of, first = np.unique(owner[inner], return_index=True)
    inner, n_in, n_out = inner[first], n_in[first], n_out[first]
    if inner.size == 0:
        return None, crossing
    a_side = lo[inner] * length[seg_of] <= (1 - hi[inner]) * length[seg_of]  # a nearer: a goes to b's side
    D = B[seg_of] - A[seg_of]
    exit_pt = np.where(a_side[:, None], A[seg_of] + hi[inner][:, None] * D, A[seg_of] + lo[inner][:, None] * D)
    # the face the far end is on: the exit face (outward normal n_out) for a, the entry face (n_in, whose outward
    # side faces a) for b
    u = np.where(a_side[:, None], n_out, n_in)
    rows = np.where(a_side, pairs[seg_of, 0], pairs[seg_of, 1])
    behind = np.einsum("kd,kd->k", P[rows] - exit_pt, u)
    move = u * np.maximum(gap - behind, 0.0)[:, None]
    left = np.ones(crossing.size, bool)
    left[seg_of] = False
    return (rows, move), crossing[left]


def _to_exit_side(X, d, exit_point, gap):
    """The moves of the ends ``X (k, 3)`` of pushed segments: their segment's push ``d``, longer along it for an end
    still behind the plane through the skin point where the segment's deepest sample leaves (``exit_point``, normal
    along ``d``) than ``gap`` beyond it. Both ends then lie on the exit side: a segment through a thin flap (an ear)
    with an end either side leaves it to one side, where moving both by the push alone would leave it through the
    flap, pushed back and forth round after round."""
    n = np.linalg.norm(d, axis=1)
    u = d / np.maximum(n, 1e-300)[:, None]
    behind = np.einsum("kd,kd->k", X - exit_point, u)
    step = np.maximum(n, gap - behind)
    return np.where(n[:, None] > 0, u * step[:, None], d)


def retest(binding, P, moved, balls, h, check, point_in, seg_in):
    """Update, in place, the inside state of checked points and segments that moved (``moved (k,) bool``, cleared
    here).

    Returns whether anything moved.
    """
    dirty = moved.copy()
    moved[:] = False
    if not dirty.any():
        return False
    # a moved point whose lowered bound is still positive cannot have crossed the skin: it keeps its state and bound
    # (3.2M points: most of the ~1M points the roots' placement moves); the others are tested afresh
    bounds = balls.point_bounds
    moved_idx = np.flatnonzero(dirty)
    balls.forget(moved_idx if bounds is None else moved_idx[~(bounds[moved_idx] > 0)])
    recheck = check[dirty[check]]
    if bounds is not None:
        recheck = recheck[np.isnan(bounds[recheck])]
    point_in[recheck] = balls.inside_at(P, recheck, binding.tets, remember=True)
    seg = binding.checked_segments
    sd = np.flatnonzero(dirty[seg[:, 0]] | dirty[seg[:, 1]])
    seg_in[sd] = segments_inside(binding, P, balls, h, sd)
    return True

def segments_inside(binding, P, balls, h, which_checked):
    """(len(which_checked),) bool: does segment ``segments_to_check[i]`` reach inside the skin anywhere (exact:
    :meth:`~dresser.geometry.tracking.CellBalls.segments_inside`)."""
    seg = binding.checked_segments[which_checked]
    return balls.segments_inside(P, seg, binding.tets, end_tol=root_segment_tolerance(binding, balls.surface))


def root_segment_tolerance(binding, skin):
    """(roots on the scalp, distance): a segment from such a root is judged from this distance along it on, the
    root's tolerance on the scalp (``root_tolerance`` of the skin's diagonal), within which the root may sit either
    side of the skin and its segment cross it there."""
    return binding.root_points, binding.params["root_tolerance"] * skin.diagonal

# ------------------------------------------------------------------------------------------------

def _add(P, rows, d, moved, bounds=None, margin=0.0):
    """``P[rows] += d`` (numpy's semantics: a row listed twice takes one of its sums), marking the rows that changed
    and lowering their distance ``bounds`` by how far they went (plus ``margin``)."""
    old = P[rows]
    P[rows] = old + d
    new = np.ascontiguousarray(P[rows])
    changed = _rows_differ(new, np.ascontiguousarray(old))
    moved[rows[changed]] = True
    if bounds is not None and changed.any():
        # a row listed twice went once, to one of its sums: lowered once, by that step
        at, first = np.unique(rows[changed], return_index=True)
        lower_bounds(bounds, at, (new[changed] - old[changed])[first], margin)


def _rows_differ(A, B):
    """(k,) bool: rows of ``A`` and ``B (k, 3)`` that differ (compiled: one pass; else three column compares, several
    times faster than ``(A != B).any(axis=1)`` on millions of rows)."""
    from ..kernels.spread import rows_differ

    if rows_differ is not None and A.flags.c_contiguous and B.flags.c_contiguous:
        out = np.empty(A.shape[0], bool)
        rows_differ(A, B, out)
        return out
    return (A[:, 0] != B[:, 0]) | (A[:, 1] != B[:, 1]) | (A[:, 2] != B[:, 2])


