"""Stiff garments and pieces that move as a whole: shoes, hats, helmets, glasses, a buckle the size of a fist.

Solved as cloth, a shoe bends around the target's foot: its sole warps, its toe cap creases. A stiff thing may scale
and move, not bend. A **stiff piece** is a cluster of one garment's connected pieces (pieces closer than ``reach`` to
each other are one cluster: a sole and its upper; the left and the right shoe are two):

- named: every cluster with a face in a ``--rigid-group``;
- found by its shape (``auto``): compact and bulky, at most ``MAX_SIZE`` of the body's height across, its thinnest
  principal extent at least ``MIN_BULK`` of its longest (a shoe, a hat, a helmet; never a suit, a sleeve, a skirt,
  a belt, a collar band or a flat pocket).

On a target (:meth:`RigidPieces.place`) each piece takes the scale and translation (no rotation: source and target
share their pose) that best carry its source positions onto step 1's, refitted with the vertices that came inside
the skin or nearer than the margin pulled out of it, so the piece clears the body as a whole where it can. Step 2
starts from that copy (:mod:`.apply`): the piece's shape term is at rest there, and the real skin alone (not step
1's per-vertex references) holds its vertices, so it bends only where the skin still comes through. An automatic
piece whose step 1 is no scaled copy (a p95 residual above ``MAX_RESIDUAL`` of its size: the body under it changes
shape, a bra on another chest) stays cloth on that target; a named piece is always placed. The report says which
pieces were placed, their scale and how far the body made them bend.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp

from ..geometry.rigid_fit import scale_fit

MAX_SIZE = 0.3  # largest diagonal of an automatic rigid piece, as a share of the body's height
MIN_BULK = 0.25  # smallest ratio of its thinnest to its longest principal extent
MAX_RESIDUAL = 0.05  # largest p95 distance of step 1 from the fitted scaled copy, as a share of the piece's diagonal


@dataclass(frozen=True, eq=False)
class RigidPieces:
    """``pieces``: tuple of (v,) int64 vertex sets; ``named (p,)`` bool: the piece was named (always placed) rather
    than found by its shape; ``vertex_mask (k,)``: every vertex of a piece."""

    pieces: tuple
    named: np.ndarray
    vertex_mask: np.ndarray

    @property
    def count(self):
        return len(self.pieces)

    def place(self, V_source, step1, V, clearance=None, rounds=8):
        """``V (k, 3)`` copied with every piece moved by its scale and translation onto ``step1``; returns (V, info),
        info one dict per piece: placed (bool), scale, residual_p95 (share of its diagonal), the vertices still too
        near the body after the fit (``clearance`` given).

        ``clearance()`` gives, for each piece, a fresh ``clear(P) -> (q,) bool, (q, 3)``: the points of the piece at
        ``P`` inside the skin or nearer than the margin, and where each should be (the margin outside). The fit is
        then redone with those targets, heavily weighted, a few rounds: the piece moves and scales as a whole off the
        body where it can, before any repair bends it."""
        out = np.array(V, np.float64, copy=True)
        info = []
        for verts, named in zip(self.pieces, self.named):
            A, B = V_source[verts], step1[verts]
            s, t = scale_fit(A, B)
            fit = s * A + t
            size = float(np.linalg.norm(np.ptp(A, axis=0))) or 1.0
            residual = float(np.percentile(np.linalg.norm(fit - B, axis=1), 95)) / size
            placed = bool(named) or residual <= MAX_RESIDUAL
            near = 0
            if placed and clearance is not None:
                fit, near = _clear_fit(A, B, fit, clearance(), rounds)
            if placed:
                out[verts] = fit
            info.append({"vertices": int(verts.size), "named": bool(named), "placed": placed, "scale": float(s),
                         "residual_p95": residual, "near_body_after_fit": int(near)})
        return out, info

    def placed_mask(self, info):
        """(k,) bool: the vertices of the pieces ``info`` (from :meth:`place`) says were placed."""
        mask = np.zeros(self.vertex_mask.size, bool)
        for verts, i in zip(self.pieces, info):
            if i["placed"]:
                mask[verts] = True
        return mask


def _clear_fit(A, B, fit, clear, rounds, weight=100.0):
    """The scale-and-translation fit of ``A`` onto ``B`` redone with the points that ``clear`` finds too near the
    body pulled to where it says (weighted ``weight`` times the others), keeping every target found so far,
    ``rounds`` times at most; returns (the fitted points, how many are still too near)."""
    target = B.copy()
    w = np.ones(A.shape[0])
    bad, where = clear(fit)
    for _ in range(rounds):
        if not bad.any():
            break
        target[bad] = where[bad]
        w[bad] = weight
        s, t = scale_fit(A, target, w)
        fit = s * A + t
        bad, where = clear(fit)
    return fit, int(bad.sum())


def clusters(V, piece, owner, reach):
    """(k,) int64 cluster of every vertex: the connected pieces of one garment (``owner``) that come within
    ``reach`` of each other; -1 where ``piece`` is -1 (a vertex no face uses)."""
    from scipy.spatial import cKDTree

    k = V.shape[0]
    used = piece >= 0
    n = int(piece.max()) + 1 if used.any() else 0
    if n == 0:
        return np.full(k, -1, np.int64)
    idx = np.flatnonzero(used)
    pairs = cKDTree(V[idx]).query_pairs(reach, output_type="ndarray")
    a, b = idx[pairs[:, 0]], idx[pairs[:, 1]]
    keep = (piece[a] != piece[b]) & (owner[a] == owner[b])
    A = sp.coo_matrix((np.ones(int(keep.sum())), (piece[a[keep]], piece[b[keep]])), shape=(n, n))
    _, label = sp.csgraph.connected_components(A, directed=False)
    out = np.full(k, -1, np.int64)
    out[used] = label[piece[used]]
    return out


def find_rigid_pieces(garment, piece, owner, body_height, *, reach, auto=True, groups=None):
    """The rigid pieces of a garment (see the module docstring).

    ``piece (k,)``: connected piece of every vertex; ``owner (k,)``: garment of every vertex (an outfit: several);
    ``groups``: names of the garment's groups whose clusters are rigid."""
    V = garment.V
    k = V.shape[0]
    label = clusters(V, piece, owner, reach)
    named_vertices = np.zeros(k, bool)
    for name in groups or ():
        faces = garment.face_mask(name)
        named_vertices[garment.face_vertices[np.repeat(faces, garment.face_sizes)]] = True
    pieces, named = [], []
    for c in range(int(label.max()) + 1 if label.size else 0):
        verts = np.flatnonzero(label == c)
        if verts.size < 4:
            continue
        is_named = bool(named_vertices[verts].any())
        if not is_named and not (auto and _stiff_shape(V[verts], body_height)):
            continue
        pieces.append(verts.astype(np.int64))
        named.append(is_named)
    mask = np.zeros(k, bool)
    for verts in pieces:
        mask[verts] = True
    return RigidPieces(tuple(pieces), np.array(named, bool), mask)


def _stiff_shape(P, body_height):
    """Compact and bulky: at most MAX_SIZE of the body's height across, thinnest principal extent at least MIN_BULK
    of the longest."""
    size = float(np.linalg.norm(np.ptp(P, axis=0)))
    if not size > 0 or size > MAX_SIZE * body_height:
        return False
    s = np.linalg.svd(P - P.mean(axis=0), compute_uv=False)
    return bool(s[0] > 0 and s[-1] >= MIN_BULK * s[0])
