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
            # every curve has a point (Curves checks it), so its segments are the consecutive pairs of each curve
            return cls(hair.curve_of_point, hair.segments(), hair.offsets[:-1].copy(), np.asarray(hair.offsets), True)
        if isinstance(hair, Mesh):
            _, labels = connected_pieces(hair)
            return cls(labels, unique_edges(hair), np.zeros(0, np.int64), None)
        raise TypeError(f"expected Curves or a Mesh, got {type(hair).__name__}")

    def lengths(self, P, arc=None):
        """Total segment length of every piece (strand length, or summed card edges). ``arc``: the strands'
        :meth:`arc_length` of ``P`` when already known (a strand's length is then its last point's)."""
        e = self.segments
        n_pieces = int(self.piece.max()) + 1
        if arc is not None and self.is_strands and self._consecutive_segments:
            counts = np.diff(self.offsets)
            return np.where(counts > 0, arc[np.maximum(self.offsets[1:] - 1, 0)], 0.0)
        if self.is_strands and P.shape[0] > 1 and self._consecutive_segments:
            # strands: the segments are the consecutive point pairs within each strand; differences of neighbours
            # instead of two gathers of every point (3.2M points: 0.1 s instead of 0.33 s)
            seg = self._steps(P)
            starts = self.offsets[:-1]
            out = np.add.reduceat(np.concatenate([seg, [0.0]]), np.minimum(starts, P.shape[0] - 1))
            out[np.diff(self.offsets) == 0] = 0.0
            return out
        seg = np.linalg.norm(P[e[:, 1]] - P[e[:, 0]], axis=1)
        return np.bincount(self.piece[e[:, 0]], weights=seg, minlength=n_pieces)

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
