"""Kernel of the strand repairs' smooth spreading (:meth:`dresser.geometry.pushout.Spreader.apply` on strands).

Each offender's displacement reaches the points of its strand within the falloff radius (in arc length); a point
takes the strongest falloff-weighted displacement that reaches it. numpy does this pass by pass (one index offset at
a time for all offenders: 0, +1, +2, ... then -1, -2, ...) over full-size arrays. Here each offender walks its own
strand outwards (cache-friendly), and a point keeps the candidate numpy would keep: the strongest; among equally
strong ones, the one of the earliest pass, and within one pass the last offender (numpy's last-of-a-stable-sort).
Only the points reached are written, and the scratch arrays are reset there, so one call costs the points reached,
not the groom's size.
"""

from __future__ import annotations

import numpy as np

from . import available, njit

_NONE = np.iinfo(np.int64).max


@njit
def strand_moves(P, idx, delta, mag, piece, coords, pinned, radius, best, key, owner, move, touched):
    """Add to ``P`` (in place) the spread of the displacements ``delta (n, 3)`` (norms ``mag``) of the points
    ``idx (n,)``. ``best`` (zeros), ``key`` (_NONE), ``owner`` and ``move`` (zeros) are full-size scratch arrays,
    ``touched`` a full-size index buffer; all are left as found. Returns the number of points reached.

    A candidate's pass is ``key`` = 0 (the offender itself), 2^40 + m (offset +m) or 2^41 + m (offset -m)."""
    k = piece.size
    n = idx.size
    n_touched = 0
    big = np.int64(1) << 40
    for i in range(n):
        c = idx[i]
        pc = piece[c]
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
                    if j < 0 or j >= k or piece[j] != pc:
                        break
                    dist = abs(coords[j] - coords[c])
                    if not dist < radius:
                        break
                    x = min(max(dist / radius, 0.0), 1.0)
                    w = 0.0 if pinned[j] else 0.5 * (1.0 + np.cos(np.pi * x))
                strength = w * mag[i]
                pass_key = cls * big + off
                if key[j] == _NONE:
                    touched[n_touched] = j
                    n_touched += 1
                    key[j] = _NONE - 1  # reached, nothing kept yet
                if strength > best[j] or (strength > 0 and strength == best[j]
                                           and (pass_key < key[j] or (pass_key == key[j] and i > owner[j]))):
                    best[j] = strength
                    key[j] = pass_key
                    owner[j] = i
                    for d in range(3):
                        move[j, d] = w * delta[i, d]
                if cls == 0:
                    break
    for q in range(n_touched):
        j = touched[q]
        for d in range(3):
            P[j, d] += move[j, d]
            move[j, d] = 0.0
        best[j] = 0.0
        key[j] = _NONE
    return n_touched


class StrandScratch:
    """Full-size scratch arrays of :func:`strand_moves` for one groom, reset by it where it wrote (no full-size
    allocation per call)."""

    def __init__(self, k):
        self.best = np.zeros(k)
        self.key = np.full(k, _NONE, np.int64)
        self.owner = np.zeros(k, np.int64)
        self.move = np.zeros((k, 3))
        self.touched = np.empty(k, np.int64)

    def spread(self, P, piece, coords, pinned, radius, idx, delta):
        """Add the spread displacements to ``P (k, 3)`` in place; returns the number of points reached."""
        idx = np.ascontiguousarray(idx, np.int64)
        delta = np.ascontiguousarray(delta, np.float64).reshape(-1, 3)
        mag = np.linalg.norm(delta, axis=1)
        return strand_moves(P, idx, delta, mag, piece, coords, pinned, float(radius), self.best, self.key,
                            self.owner, self.move, self.touched)


@njit
def rows_differ(A, B, out):
    """out[i] = row i of A differs from row i of B ((k, 3) arrays)."""
    for i in range(A.shape[0]):
        out[i] = A[i, 0] != B[i, 0] or A[i, 1] != B[i, 1] or A[i, 2] != B[i, 2]


if not available():
    StrandScratch = None  # Spreader keeps its numpy passes
    rows_differ = None
