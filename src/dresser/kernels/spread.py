"""Kernel of the strand repairs' smooth spreading (:meth:`dresser.geometry.pushout.Spreader.apply` on strands).

Each offender's displacement reaches the points of its strand within the falloff radius (in arc length); a point
takes the strongest falloff-weighted displacement that reaches it. numpy does this pass by pass (one index offset at
a time for all offenders: 0, +1, +2, ... then -1, -2, ...) over full-size arrays. Here each offender walks its own
strand outwards (cache-friendly), and a point keeps the candidate numpy would keep: the strongest; among equally
strong ones, the one of the earliest pass, and within one pass the last offender (numpy's last-of-a-stable-sort).
Offenders of different strands never reach the same point, so the offenders are taken strand by strand with buffers
of one strand's length: one call costs the points reached, not the groom's size.
"""

from __future__ import annotations

import numpy as np

from . import available, njit

_NONE = np.iinfo(np.int64).max


@njit
def strand_moves(P, idx, order, delta, mag, strand_of, offsets, coords, scale, pinned, radius, longest, moved,
                 bounds, margin):
    """Add to ``P`` (in place) the spread of the displacements ``delta (n, 3)`` (norms ``mag``) of the points
    ``idx (n,)`` (on the strands ``strand_of (n,)``), visited strand by strand (``order``: the offenders grouped by
    strand, in their own order within a strand; only offenders of one strand reach the same points). Distances along
    a strand are those of ``coords * scale`` (each product as numpy forms it). ``longest``: the most points of a
    strand; ``moved[j]`` is set where point j gets a nonzero displacement, and (when ``bounds`` is not empty)
    ``bounds[j]``, a lower bound of point j's distance to a surface, drops by the displacement's length plus
    ``margin`` (so it still bounds the distance from where the point went). Returns the number of points reached.

    A candidate's pass is ``key`` = 0 (the offender itself), 2^40 + m (offset +m) or 2^41 + m (offset -m)."""
    n = idx.size
    track = bounds.size > 0
    big = np.int64(1) << 40
    best = np.zeros(longest)
    key = np.full(longest, _NONE, np.int64)
    owner = np.zeros(longest, np.int64)
    move = np.zeros((longest, 3))
    n_touched = 0
    g = 0
    while g < n:
        strand = strand_of[order[g]]
        a, b = offsets[strand], offsets[strand + 1]
        h = g
        while h < n and strand_of[order[h]] == strand:
            h += 1
        for o in range(g, h):
            i = order[o]
            c = idx[i]
            for cls in range(3):
                step = 0 if cls == 0 else (1 if cls == 1 else -1)
                j = c
                off = 0
                while True:
                    if cls == 0:
                        w = 0.0 if pinned[c] else 1.0
                    else:
                        j += step
                        off += 1
                        if j < a or j >= b:
                            break
                        dist = abs(coords[j] * scale - coords[c] * scale)
                        if not dist < radius:
                            break
                        x = min(max(dist / radius, 0.0), 1.0)
                        w = 0.0 if pinned[j] else 0.5 * (1.0 + np.cos(np.pi * x))
                    strength = w * mag[i]
                    pass_key = cls * big + off
                    t = j - a
                    if key[t] == _NONE:
                        n_touched += 1
                        key[t] = _NONE - 1  # reached, nothing kept yet
                    if strength > best[t] or (strength > 0 and strength == best[t]
                                               and (pass_key < key[t] or (pass_key == key[t] and i > owner[t]))):
                        best[t] = strength
                        key[t] = pass_key
                        owner[t] = i
                        for d in range(3):
                            move[t, d] = w * delta[i, d]
                    if cls == 0:
                        break
        for t in range(b - a):  # this strand's moves into P, and the buffers cleared for the next strand
            if key[t] != _NONE:
                if move[t, 0] != 0.0 or move[t, 1] != 0.0 or move[t, 2] != 0.0:
                    moved[a + t] = True
                    if track:
                        bounds[a + t] -= np.sqrt(move[t, 0] * move[t, 0] + move[t, 1] * move[t, 1]
                                                 + move[t, 2] * move[t, 2]) + margin
                for d in range(3):
                    P[a + t, d] += move[t, d]
                    move[t, d] = 0.0
                best[t] = 0.0
                key[t] = _NONE
        g = h
    return n_touched


def spread_strands(P, structure, coords, pinned, radius, idx, delta, moved, scale=1.0, bounds=None, margin=0.0):
    """Add the spread displacements of the points ``idx`` to ``P (k, 3)`` in place, marking ``moved`` and lowering
    ``bounds`` (see :func:`strand_moves`; arc lengths ``coords * scale``); returns the number of points reached."""
    idx = np.ascontiguousarray(idx, np.int64)
    delta = np.ascontiguousarray(delta, np.float64).reshape(-1, 3)
    offsets = np.ascontiguousarray(structure.offsets, np.int64)
    strand_of = np.searchsorted(offsets, idx, "right") - 1  # the offenders' strands (no per-point strand array)
    order = np.argsort(strand_of, kind="stable")
    mag = np.linalg.norm(delta, axis=1)
    longest = int(np.diff(offsets).max()) if offsets.size > 1 else 1
    return strand_moves(P, idx, order, delta, mag, strand_of, offsets, np.ascontiguousarray(coords, np.float64),
                        float(scale), np.ascontiguousarray(pinned, bool), float(radius), max(longest, 1), moved,
                        np.zeros(0) if bounds is None else bounds, float(margin))


@njit
def rows_differ(A, B, out):
    """out[i] = row i of A differs from row i of B ((k, 3) arrays)."""
    for i in range(A.shape[0]):
        out[i] = A[i, 0] != B[i, 0] or A[i, 1] != B[i, 1] or A[i, 2] != B[i, 2]


@njit
def strand_arc(P, offsets, out):
    """out[j] = the distance along its strand from the strand's first point to point j (strands ``offsets``)."""
    for c in range(offsets.size - 1):
        a, b = offsets[c], offsets[c + 1]
        if b > a:
            out[a] = 0.0
        for j in range(a + 1, b):
            e0, e1, e2 = P[j, 0] - P[j - 1, 0], P[j, 1] - P[j - 1, 1], P[j, 2] - P[j - 1, 2]
            out[j] = out[j - 1] + np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)


@njit
def strand_lengths(P, offsets, out):
    """out[c] = the length of strand c: its last point's :func:`strand_arc`, summed in the same order."""
    for c in range(offsets.size - 1):
        acc = 0.0
        for j in range(offsets[c] + 1, offsets[c + 1]):
            e0, e1, e2 = P[j, 0] - P[j - 1, 0], P[j, 1] - P[j - 1, 1], P[j, 2] - P[j - 1, 2]
            acc = acc + np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        out[c] = acc


if not available():
    strand_arc = None
    strand_lengths = None
    spread_strands = None  # Spreader keeps its numpy passes
    rows_differ = None
