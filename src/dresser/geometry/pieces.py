"""Which points of a groom or garment form one strand, card or piece, and the segments between them."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

from .edges import unique_edges
from .topology import connected_pieces
from ..model import Curves, Mesh


@dataclass(frozen=True, eq=False)
class PieceStructure:
    """Pieces and segments of the points of curves (strands) or a mesh (cards, garment pieces).

    piece : (k,) int64      strand (Curves) or connected card (Mesh) of every point
    segments : (e, 2) int64 control-polygon segments of strands, or card edges
    roots : (s,) int64      first point of every strand (empty for cards)
    offsets : (s + 1,) int64 strand offsets (None for cards)
    consecutive : bool or None  whether ``segments`` are exactly the consecutive in-strand point pairs, where known
                            by construction (strands of :class:`Curves`); None: checked on first use
    """

    piece: np.ndarray
    segments: np.ndarray
    roots: np.ndarray
    offsets: np.ndarray | None
    consecutive: bool | None = None

    @property
    def is_strands(self):
        return self.offsets is not None

    @classmethod
    def of(cls, hair):
        if isinstance(hair, Curves):
            return StrandStructure(hair.offsets)
        if isinstance(hair, Mesh):
            _, labels = connected_pieces(hair)
            return cls(labels, unique_edges(hair), np.zeros(0, np.int64), None)
        raise TypeError(f"expected Curves or a Mesh, got {type(hair).__name__}")

    def segment_pairs(self, which):
        """(len(which), 2) int64: the point pairs of the segments ``which`` (indices into :attr:`segments`)."""
        return self.segments[np.asarray(which, np.int64)]

    def segments_where(self, both, either):
        """Indices of the segments whose two ends are marked in ``both`` and one end at least in ``either`` ((k,)
        bool point masks)."""
        e = self.segments
        a, b = e[:, 0], e[:, 1]
        return np.flatnonzero(both[a] & both[b] & (either[a] | either[b]))

    def lengths(self, P, arc=None):
        """Total segment length of every piece (strand length, or summed card edges). ``arc``: the strands'
        :meth:`arc_length` of ``P`` when already known (a strand's length is then its last point's)."""
        if arc is not None and self.is_strands and self._consecutive_segments:
            counts = np.diff(self.offsets)
            return np.where(counts > 0, arc[np.maximum(self.offsets[1:] - 1, 0)], 0.0)
        if self.is_strands and P.shape[0] > 1 and self._consecutive_segments:
            # strands: the segments are the consecutive point pairs within each strand; differences of neighbours
            # instead of two gathers of every point
            seg = self._steps(P)
            starts = self.offsets[:-1]
            out = np.add.reduceat(np.concatenate([seg, [0.0]]), np.minimum(starts, P.shape[0] - 1))
            out[np.diff(self.offsets) == 0] = 0.0
            return out
        e = self.segments
        seg = np.linalg.norm(P[e[:, 1]] - P[e[:, 0]], axis=1)
        return np.bincount(self.piece[e[:, 0]], weights=seg, minlength=int(self.piece.max()) + 1)

    def _steps(self, P):
        """(k - 1,) distances between neighbouring points, 0 across a strand boundary (strands only)."""
        d = np.diff(P, axis=0)
        seg = np.sqrt(np.einsum("ij,ij->i", d, d))
        seg[self.offsets[1:-1] - 1] = 0.0  # the step from one strand's last point to the next strand's root
        return seg

    @cached_property
    def _consecutive_segments(self):
        """Whether ``segments`` are exactly the consecutive in-strand point pairs (open strands); checked once."""
        if self.consecutive is not None:
            return self.consecutive
        e = self.segments
        if e.shape[0] == 0 or not (np.all(e[:, 1] - e[:, 0] == 1) and np.all(self.piece[e[:, 0]] == self.piece[e[:, 1]])):
            return False
        return e.shape[0] == int(self.piece.size - np.count_nonzero(np.diff(self.offsets) > 0))

    def strand_lengths(self, P):
        """(s,) the strands' lengths as :meth:`lengths` gives them from :meth:`arc_length` (the same sums, bit for bit),
        without the per-point arc lengths (strands only)."""
        from ..kernels.spread import strand_lengths

        if strand_lengths is not None and P.shape[0] >= 1 << 14 and self._consecutive_segments:
            out = np.empty(self.offsets.size - 1)
            strand_lengths(np.ascontiguousarray(P, np.float64), np.ascontiguousarray(self.offsets, np.int64), out)
            return out
        return self.lengths(P, arc=self.arc_length(P))

    def arc_length(self, P):
        """(k,) distance along its strand from the root (strands), or zeros (cards)."""
        if not self.is_strands:
            return np.zeros(P.shape[0])
        from ..kernels.spread import strand_arc

        if strand_arc is not None and P.shape[0] >= 1 << 14:  # compiled: one pass per strand, summed from its root
            out = np.empty(P.shape[0])
            strand_arc(np.ascontiguousarray(P, np.float64), np.ascontiguousarray(self.offsets, np.int64), out)
            return out
        seg = self._steps(P)
        s = np.concatenate([[0.0], np.cumsum(seg)])
        return s - s[self.offsets[:-1]][self.piece]


class StrandStructure(PieceStructure):
    """The structure of strands of :class:`Curves`: every curve has a point (Curves checks it), so its segments are
    the consecutive point pairs of each curve, in order, and everything follows from the offsets. ``piece`` and
    ``segments`` (arrays of the groom's size that a retarget never needs) are built on first use only;
    :meth:`segment_pairs` and :meth:`segments_where` answer without them."""

    def __init__(self, offsets):
        offsets = np.asarray(offsets, np.int64)
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "roots", offsets[:-1].copy())
        object.__setattr__(self, "consecutive", True)

    @cached_property
    def piece(self):
        return np.repeat(np.arange(self.offsets.size - 1, dtype=np.int64), np.diff(self.offsets))

    @cached_property
    def segments(self):
        a = self._segment_starts()
        return np.stack([a, a + 1], axis=1)

    def _segment_starts(self, keep=None):
        """The first point of every segment (of those marked in ``keep (k - 1,) bool``, a mask over the pairs
        (a, a + 1), when given), ascending: every point but a strand's last."""
        n = int(self.offsets[-1])
        keep = np.ones(max(n - 1, 0), bool) if keep is None else keep
        keep[self.offsets[1:-1] - 1] = False
        return np.flatnonzero(keep)

    def _segment_of_start(self, a):
        """The segment index of the pair (a, a + 1), ``a`` on strand c: segment j of strand c joins point j + c to
        the next."""
        return a - (np.searchsorted(self.offsets, a, "right") - 1)

    def segment_pairs(self, which):
        j = np.asarray(which, np.int64)
        # segment j lies on the strand c with offsets[c] - c <= j < offsets[c + 1] - (c + 1); its first point is j + c
        firsts = self.offsets - np.arange(self.offsets.size)
        a = j + (np.searchsorted(firsts, j, "right") - 1)
        return np.stack([a, a + 1], axis=1)

    def segments_where(self, both, either):
        if both.size < 2:
            return np.zeros(0, np.int64)
        keep = both[:-1] & both[1:] & (either[:-1] | either[1:])
        return self._segment_of_start(self._segment_starts(keep))
