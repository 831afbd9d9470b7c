"""Which points of a groom or garment form one strand, card or piece, and the segments between them."""

from __future__ import annotations

from dataclasses import dataclass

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
    """

    piece: np.ndarray
    segments: np.ndarray
    roots: np.ndarray
    offsets: np.ndarray | None

    @property
    def is_strands(self):
        return self.offsets is not None

    @classmethod
    def of(cls, hair):
        if isinstance(hair, Curves):
            return cls(hair.curve_of_point, hair.segments(), hair.offsets[:-1].copy(), np.asarray(hair.offsets))
        if isinstance(hair, Mesh):
            _, labels = connected_pieces(hair)
            return cls(labels, unique_edges(hair), np.zeros(0, np.int64), None)
        raise TypeError(f"expected Curves or a Mesh, got {type(hair).__name__}")

    def lengths(self, P):
        """Total segment length of every piece (strand length, or summed card edges)."""
        e = self.segments
        seg = np.linalg.norm(P[e[:, 1]] - P[e[:, 0]], axis=1)
        return np.bincount(self.piece[e[:, 0]], weights=seg, minlength=int(self.piece.max()) + 1)

    def arc_length(self, P):
        """(k,) distance along its strand from the root (strands), or zeros (cards)."""
        if not self.is_strands:
            return np.zeros(P.shape[0])
        seg = np.linalg.norm(np.diff(P, axis=0), axis=1)
        seg[self.offsets[1:-1] - 1] = 0.0
        s = np.concatenate([[0.0], np.cumsum(seg)])
        return s - s[self.offsets[:-1]][self.piece]
