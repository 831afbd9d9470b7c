"""Kernels of the hair's inside tests through empty balls (:class:`dresser.geometry.tracking.CellBalls`).

Millions of hair points are answered by the ball around their cell's centre or one of its four vertices; numpy does
that as gathers of every point's cell data and whole-array arithmetic (temporaries of the groom's size). Here each
point is one pass through its cell, without temporaries, reading the points where they are (``P[idx[k]]``) instead
of a gathered copy. The formulas and tie rules are those of the numpy versions below
(the same bounds, the same statuses), so the answers do not depend on which runs.
"""

from __future__ import annotations

import numpy as np

from . import available, njit


@njit
def mark_unknown(cells, idx, d, mark):
    """mark[c] = True for the cells c = cells[idx[k]] whose distance d[c] is unknown (NaN)."""
    for k in range(idx.size):
        c = cells[idx[k]]
        if np.isnan(d[c]):
            mark[c] = True


@njit
def mark_unknown_vertices(cells, idx, lb, T, dv, mark):
    """mark[v] = True for the vertices v of the cells of the points with lb[k] <= 0 whose dv[v] is unknown."""
    for k in range(idx.size):
        if lb[k] <= 0:
            c = cells[idx[k]]
            for a in range(4):
                v = T[c, a]
                if np.isnan(dv[v]):
                    mark[v] = True


@njit
def ball_bounds(P, idx, cells, C, d, ins, lb, st):
    """Lower bound lb[k] of the distance of P[idx[k]] to the surface from the empty ball around its cell's centre,
    and st[k] the status the ball certifies (where lb[k] > 0)."""
    for k in range(idx.size):
        p = idx[k]
        c = cells[p]
        e0, e1, e2 = P[p, 0] - C[c, 0], P[p, 1] - C[c, 1], P[p, 2] - C[c, 2]
        lb[k] = d[c] - np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        st[k] = ins[c]


@njit
def vertex_bounds(P, idx, cells, T, V, dv, insv, lb, st):
    """Where lb[k] <= 0 (the centre's ball leaves P[idx[k]] open): the best of the balls around its cell's four
    vertices (the first of equal ones), where it is better than lb[k], with its status."""
    for k in range(idx.size):
        if lb[k] <= 0:
            p = idx[k]
            c = cells[p]
            x0, x1, x2 = P[p, 0], P[p, 1], P[p, 2]
            best = -np.inf
            bv = -1
            for a in range(4):
                v = T[c, a]
                e0, e1, e2 = x0 - V[v, 0], x1 - V[v, 1], x2 - V[v, 2]
                bb = dv[v] - np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
                if bv < 0 or bb > best:
                    best, bv = bb, v
            if best > lb[k]:
                lb[k] = best
                st[k] = insv[bv]


@njit
def mark_missing_ends(segments, lb_pt, mark):
    """mark[p] = True for the segment ends p whose bound lb_pt[p] is unknown (NaN)."""
    for i in range(segments.shape[0]):
        for e in range(2):
            p = segments[i, e]
            if np.isnan(lb_pt[p]):
                mark[p] = True


@njit
def segment_cover(P, segments, lb_pt, st_pt, covered, status, length):
    """Per segment: its length, and whether its two end balls (radii lb_pt of its ends, both > 0) overlap along all
    of it (``covered``; ``status`` = the first end's status there)."""
    for i in range(segments.shape[0]):
        a, b = segments[i, 0], segments[i, 1]
        e0, e1, e2 = P[b, 0] - P[a, 0], P[b, 1] - P[a, 1], P[b, 2] - P[a, 2]
        n = np.sqrt(e0 * e0 + e1 * e1 + e2 * e2)
        length[i] = n
        la, lb = lb_pt[a], lb_pt[b]
        cov = la > 0 and lb > 0 and la + lb > n
        covered[i] = cov
        status[i] = st_pt[a] if cov else False


# ------------------------------------------------------------------------------------------------
# numpy versions (same arguments and results), bound below when numba is absent

def _np_mark_unknown(cells, idx, d, mark):
    c = cells[idx]
    mark[c[np.isnan(d[c])]] = True


def _np_mark_unknown_vertices(cells, idx, lb, T, dv, mark):
    tv = T[cells[idx[lb <= 0]]].ravel()
    mark[tv[np.isnan(dv[tv])]] = True


def _np_ball_bounds(P, idx, cells, C, d, ins, lb, st):
    c = cells[idx]
    D = P[idx] - C[c]
    lb[:] = d[c] - np.sqrt(np.einsum("ij,ij->i", D, D))
    st[:] = ins[c]


def _np_vertex_bounds(P, idx, cells, T, V, dv, insv, lb, st):
    weak = np.flatnonzero(lb <= 0)
    if weak.size:
        tv = T[cells[idx[weak]]]
        E = P[idx[weak]][:, None, :] - V[tv]
        lbv = dv[tv] - np.sqrt(np.einsum("ijk,ijk->ij", E, E))
        k = np.argmax(lbv, axis=1)
        best = np.take_along_axis(lbv, k[:, None], axis=1)[:, 0]
        better = best > lb[weak]
        lb[weak[better]] = best[better]
        st[weak[better]] = insv[np.take_along_axis(tv, k[:, None], axis=1)[better, 0]]


def _np_mark_missing_ends(segments, lb_pt, mark):
    ends = segments.ravel()
    mark[ends[np.isnan(lb_pt[ends])]] = True


def _np_segment_cover(P, segments, lb_pt, st_pt, covered, status, length):
    a, b = segments[:, 0], segments[:, 1]
    E = P[b] - P[a]
    length[:] = np.sqrt(np.einsum("ij,ij->i", E, E))
    la, lb = lb_pt[a], lb_pt[b]
    covered[:] = (la > 0) & (lb > 0) & (la + lb > length)
    status[:] = covered & st_pt[a]


if not available():
    mark_unknown = _np_mark_unknown
    mark_unknown_vertices = _np_mark_unknown_vertices
    ball_bounds = _np_ball_bounds
    vertex_bounds = _np_vertex_bounds
    mark_missing_ends = _np_mark_missing_ends
    segment_cover = _np_segment_cover
