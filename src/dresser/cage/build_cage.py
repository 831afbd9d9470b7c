"""The tetrahedral cage around a head and its hair.

A cage is the Delaunay tetrahedralization of (1) every source head vertex, so that "head vertex i lands on
target vertex i" becomes an exact vertex constraint, and (2) a graded body-centred-cubic (BCC) lattice that fills
the convex hull of head and hair grown by a margin: spacing ``h`` (the head's mean edge length) near the head,
doubling in shells farther out. BCC levels are nested (every coarse point is a fine point), so shells meet
without near-duplicate points. A small deterministic jitter breaks the lattice's co-spherical configurations,
which a Delaunay tetrahedralization would otherwise fill with zero-volume tets. Lattice points closer than
``exclusion * h`` to a head vertex are dropped (they would make slivers against the surface).

After tetrahedralization, tets of quality below ``min_quality`` that hold no embedded point are removed
(the "repair" the report counts); poor tets that do hold points stay and are reported.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ValidationError
from ..kernels.bounds import box
from ..parallel import for_blocks
from .quality import mean_ratio, tet_volumes

# 6 axis and 8 diagonal directions: growing the hull by pushing its vertices along each keeps at least
# cos(35.3 deg) ~ 0.82 of the margin everywhere
_DIRS = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1]]
                 + [[a, b, c] for a in (-1, 1) for b in (-1, 1) for c in (-1, 1)], float)
_DIRS /= np.linalg.norm(_DIRS, axis=1, keepdims=True)
_CORNERS = np.array([[a, b, c] for a in (0, 1) for b in (0, 1) for c in (0, 1)], np.int64)


@dataclass(frozen=True, eq=False)
class Cage:
    """A tetrahedral cage.

    Attributes
    ----------
    X : (n, 3) float64
        Rest positions; the first ``n_head`` rows are the (deduplicated) head vertices.
    T : (t, 4) int64
        Positively oriented tets.
    n_head : int
        Number of cage vertices that are head vertices.
    head_vertex : (h,) int64
        Cage vertex of every source head vertex (coincident head vertices share one).
    tri : scipy.spatial.Delaunay
        The tetrahedralization before repair, for point location.
    tet_of_simplex : (d,) int64
        Kept tet of every Delaunay simplex, -1 for removed ones.
    stats : dict
        vertices, tets, min_quality, p01_quality, removed_slivers, poor_tets_kept, levels, edge_length.
    point_simplex : (q,) int64
        Delaunay simplex of every kept point (``keep_points``, by default the hair points), located once while
        building; :func:`embed` takes it instead of locating the same points again.
    """

    X: np.ndarray
    T: np.ndarray
    n_head: int
    head_vertex: np.ndarray
    tri: object
    tet_of_simplex: np.ndarray
    stats: dict = field(default_factory=dict)
    point_simplex: np.ndarray = None


def _bcc(lo, hi, s):
    """BCC lattice points of spacing ``s`` aligned to the origin, covering the box [lo, hi]."""
    ax = [np.arange(np.floor(lo[i] / s) * s, hi[i] + s, s) for i in range(3)]
    g = np.stack(np.meshgrid(*ax, indexing="ij"), -1).reshape(-1, 3)
    return np.vstack([g, g + s / 2])


def _inside_hull(hull, Q):
    """(q,) bool: points ``Q`` inside (or on) the convex hull ``hull`` (a scipy ConvexHull), by its facet planes."""
    eq = hull.equations
    tol = 1e-9 * float(np.abs(hull.points).max())
    from ..kernels import locate

    if locate.inside_planes is not None:  # compiled: stops at the first plane a point lies beyond
        return locate.inside_planes(Q, eq, tol)
    out = np.zeros(Q.shape[0], bool)
    for i in range(0, Q.shape[0], 4096):
        q = Q[i:i + 4096]
        out[i:i + 4096] = (q @ eq[:, :3].T + eq[:, 3]).max(axis=1) <= tol
    return out


_LOCATE_CHUNK = 1 << 18
_WALK_MIN = 1 << 14  # points from which the compiled walk pays the kernels' start in a process


def barycentric_transforms(X, S):
    """(s, 4, 3) barycentric transforms of the tets ``S (s, 4)`` over ``X``, in scipy's ``Delaunay.transform`` layout:
    ``[:3]`` is the inverse of ``T = [x0 - x3, x1 - x3, x2 - x3]`` (columns), ``[3]`` is ``x3``; NaN for tets whose
    ``T`` has a reciprocal 1-norm condition number below ``1000 eps`` (as scipy marks degenerate simplices)."""
    P = X[S]
    r = P[:, 3]
    a, b, c = (P[:, j] - r for j in range(3))  # the columns of T
    # rows of T^-1 are the cross products of column pairs over det(T)
    inv = np.stack([np.cross(b, c), np.cross(c, a), np.cross(a, b)], axis=1)
    det = np.einsum("sd,sd->s", a, inv[:, 0])
    ok = det != 0
    inv /= np.where(ok, det, 1.0)[:, None, None]
    norm_t = np.abs(np.stack([a, b, c], axis=2)).sum(axis=1).max(axis=1)
    norm_inv = np.abs(inv).sum(axis=1).max(axis=1)
    ok &= norm_t * norm_inv * (1000 * np.finfo(np.float64).eps) < 1
    out = np.empty((S.shape[0], 4, 3))
    out[:, :3] = inv
    out[:, 3] = r
    out[~ok] = np.nan
    return out


def set_transforms(tri):
    """Give a fresh ``scipy.spatial.Delaunay`` its barycentric transforms from :func:`barycentric_transforms`
    (one batched pass instead of scipy's per-simplex LAPACK calls). Where scipy keeps them elsewhere than its
    documented cache slot, scipy computes them itself."""
    if getattr(tri, "_transform", False) is None:
        tri._transform = np.ascontiguousarray(barycentric_transforms(tri.points, tri.simplices))
    return tri.transform


def find_simplex(tri, Q):
    """``tri.find_simplex(Q)`` over fixed chunks of 262144 points, on up to as many threads as cores (Qhull's walk
    releases the interpreter lock); from ``_WALK_MIN`` points the compiled walk (:mod:`dresser.kernels.locate`)
    first, Qhull for what it leaves. The chunks do not depend on the machine, so neither do the answers."""
    Q = np.ascontiguousarray(Q, np.float64)
    # the barycentric transforms are computed on first use: once here, not by every thread at once
    transform = set_transforms(tri)
    out = np.empty(Q.shape[0], np.int64)
    from ..kernels import locate

    if locate.walk is not None and Q.shape[0] >= _WALK_MIN:
        # compiled walk from the previous point's tet (dresser.kernels.locate); Qhull for what it leaves
        transform = np.ascontiguousarray(transform, np.float64)
        neighbors = np.ascontiguousarray(tri.neighbors, np.int64)
        hints = locate.grid_hints(tri, Q)
        for_blocks(lambda i: locate.walk(Q, i, min(i + _LOCATE_CHUNK, Q.shape[0]), transform, neighbors, locate.EPS,
                                         256, *hints, out), range(0, Q.shape[0], _LOCATE_CHUNK))
        rest = np.flatnonzero(out < 0)
        if rest.size:
            out[rest] = tri.find_simplex(Q[rest])
        return out

    def chunk(i):
        out[i:i + _LOCATE_CHUNK] = tri.find_simplex(Q[i:i + _LOCATE_CHUNK])

    for_blocks(chunk, range(0, Q.shape[0], _LOCATE_CHUNK))
    return out


def _hull_points(parts, v):
    """Points whose convex hull contains the points of ``parts`` (arrays (k_i, 3), taken together without stacking
    them): their own hull vertices for small sets; for large ones the corners of the lowest and highest occupied voxel
    (size ``v``, from the corner of the parts' common box) of every vertical column, whose hull holds every voxel of
    the column between them, hence every point, and lies within ``sqrt(3) v`` of the points' hull (and has far fewer
    vertices than it, which makes the growing and the lattice clipping cheaper too)."""
    from scipy.spatial import ConvexHull  # here, as below: loading a saved binding needs Cage, not scipy.spatial

    parts = [np.asarray(p, np.float64) for p in parts if len(p)]
    if sum(p.shape[0] for p in parts) < 50000:
        P = np.vstack(parts)
        return P[ConvexHull(P).vertices]
    from ..kernels import locate

    boxes = [box(p) for p in parts]
    lo = np.min([b[0] for b in boxes], axis=0)
    hi = np.max([b[1] for b in boxes], axis=0)
    ny = int(np.floor((hi[1] - lo[1]) / v)) + 1
    n_col = (int(np.floor((hi[0] - lo[0]) / v)) + 1) * ny
    zmin = zmax = None
    for p in parts:  # the extremes of all the parts are those of each, combined
        if locate.column_extremes is not None:  # compiled: one pass, no (k, 3) index array
            _, lo_p, hi_p = locate.column_extremes(p, lo, hi, v)
        else:
            I = np.floor((p - lo) / v).astype(np.int64)
            col = I[:, 0] * ny + I[:, 1]
            lo_p = np.full(n_col, np.iinfo(np.int64).max)
            hi_p = np.full(n_col, -1, np.int64)
            np.minimum.at(lo_p, col, I[:, 2])
            np.maximum.at(hi_p, col, I[:, 2])
        zmin = lo_p if zmin is None else np.minimum(zmin, lo_p)
        zmax = hi_p if zmax is None else np.maximum(zmax, hi_p)
    occ = np.flatnonzero(zmax >= 0)
    ix, iy = occ // ny, occ % ny
    cells = np.concatenate([np.stack([ix, iy, zmin[occ]], axis=1), np.stack([ix, iy, zmax[occ]], axis=1)])
    corners = (cells[:, None, :] + _CORNERS[None]).reshape(-1, 3)
    C = lo + corners * v
    return C[ConvexHull(C).vertices]


def graded_lattice(head_V, others, h, *, levels=5, band=1.5, margin=2.0, exclusion=0.5, jitter=0.15, seed=0,
                   head_normals=None, inner=2.0):
    """Lattice points of the cage (without the head vertices).

    Level ``l`` (spacing ``h * 2**l``) fills the shell of distances to the head in
    ``[band*h*(2**l - 1), band*h*(2**(l+1) - 1))``; the last level fills everything else inside the hull of
    head and ``others`` grown by ``margin * h``, plus one coarse layer outside it so the hull is covered.
    With ``head_normals`` (outward, per head vertex), points behind their nearest head vertex (inside the head)
    count as ``inner * d + band * h`` away: the head's inside starts one level coarser and coarsens faster. Only the
    spacing depends on that side test, never whether a point is covered, so a rough test is enough.
    """
    from scipy.spatial import ConvexHull, cKDTree

    hv = _hull_points([head_V] if others is None else [head_V, others], 0.5 * h)
    m = margin * h
    s_max = h * 2 ** levels

    def grow(by):
        g = (hv[:, None, :] + by * _DIRS[None]).reshape(-1, 3)
        return ConvexHull(g)

    grown_hull = grow(m)
    grown = grown_hull.points[grown_hull.vertices]
    outer = grow(m + s_max)
    outer = outer.points[outer.vertices]
    lo, hi = outer.min(axis=0), outer.max(axis=0)
    tree = cKDTree(head_V)
    hlo, hhi = head_V.min(axis=0), head_V.max(axis=0)
    chunks = []
    for level in range(levels + 1):
        s = h * 2 ** level
        r_in = band * h * (2 ** level - 1)
        r_out = band * h * (2 ** (level + 1) - 1)
        last = level == levels
        blo = lo if last else np.maximum(lo, hlo - r_out)
        bhi = hi if last else np.minimum(hi, hhi + r_out)
        g = _bcc(blo, bhi, s)
        d, near = tree.query(g, distance_upper_bound=np.inf if last else r_out)
        d_eff = d
        if head_normals is not None:
            ok = np.flatnonzero(np.isfinite(d))
            behind = np.zeros(d.size, bool)
            behind[ok] = np.einsum("qd,qd->q", g[ok] - head_V[near[ok]], head_normals[near[ok]]) < 0
            d_eff = np.where(behind, inner * d + band * h, d)
        sel = (d_eff >= r_in) & (d > exclusion * h) & (True if last else d_eff < r_out)
        g = g[sel]
        if r_out > m or last:
            # each level also keeps one layer of its points beyond the grown hull, so that the convex hull of
            # the cage points covers the grown hull wherever this level is the one that fills it
            g = g[_inside_hull(grow(m + s), g)]
        chunks.append(g)
    L = np.vstack(chunks)
    # nested levels can produce the same point twice at a shell boundary: keep one (in a stable order)
    key = np.round(L / (h * 1e-3)).astype(np.int64)
    _, first = np.unique(key, axis=0, return_index=True)
    L = L[np.sort(first)]
    if jitter:
        rng = np.random.default_rng(seed)
        L = L + rng.uniform(-jitter * h, jitter * h, L.shape)
    return L, grown


def build_cage(head_V, hair_P, edge_length, *, levels=5, band=1.5, margin=2.0, exclusion=1.0, jitter=0.15,
               min_quality=0.02, keep_points=None, head_only_min=4, head_normals=None, inner=2.0):
    """Tetrahedral cage of a head and its hair (see module docstring).

    Parameters
    ----------
    head_V : (h, 3) float64
        Source head vertices; all become cage vertices.
    hair_P : (k, 3) float64
        Hair control points; the cage covers them.
    edge_length : float
        Target edge length near the head (the head's mean edge length).
    levels : int
        Number of doublings of the spacing away from the head (0: uniform cage).
    min_quality : float
        Tets with a mean ratio below this that hold none of ``keep_points`` are removed.
    keep_points : (q, 3) float64, optional
        Points that must stay inside kept tets (default: ``hair_P``).

    Returns
    -------
    Cage
    """
    from scipy.spatial import Delaunay

    h = float(edge_length)
    if not np.isfinite(h) or h <= 0:
        raise ValidationError(f"cage edge length must be positive, got {edge_length}")
    head_V = np.asarray(head_V, np.float64)
    hair_P = np.asarray(hair_P, np.float64)
    lo, hi = box(head_V)
    if hair_P.size:
        hair_lo, hair_hi = box(hair_P)
        lo, hi = np.minimum(lo, hair_lo), np.maximum(hi, hair_hi)
    extent = float(np.linalg.norm(hi - lo))
    if extent / h > 5000:
        raise ValidationError(f"cage edge length {h:.3g} is too small for hair and head spanning {extent:.3g}: "
                              "the cage would have billions of tets")
    # coincident head vertices (UV seams) become one cage vertex
    key = np.round(head_V / (h * 1e-6)).astype(np.int64)
    _, first, inverse = np.unique(key, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    head_vertex = rank[inverse.reshape(-1)]
    H = head_V[np.sort(first)]
    HN = None if head_normals is None else np.asarray(head_normals, np.float64)[np.sort(first)]
    L, grown = graded_lattice(H, hair_P, h, levels=levels, band=band, margin=margin, exclusion=exclusion,
                              jitter=jitter, head_normals=HN, inner=inner)
    X = np.vstack([H, L])
    tri = Delaunay(X)
    if len(tri.coplanar):
        raise ValidationError(f"cage tetrahedralization dropped {len(tri.coplanar)} points (coincident input)")
    T = tri.simplices.astype(np.int64)
    vol = tet_volumes(X, T)
    flip = vol < 0
    T[flip] = T[flip][:, [0, 2, 1, 3]]
    q = mean_ratio(X, T)
    pts = hair_P if keep_points is None else keep_points
    point_simplex = find_simplex(tri, pts)
    holds = np.zeros(T.shape[0], bool)
    holds[point_simplex[point_simplex >= 0]] = True
    poor = q < min_quality
    # tets between head vertices only are fixed by the target head itself: they add a constant to the energy
    # and would only report the target's own folds (lips, eyelids) as inverted; without points they go
    inert = ((T < H.shape[0]).sum(axis=1) >= head_only_min) & ~holds
    remove = poor & ~holds | (np.abs(vol) == 0) | inert
    kept = np.flatnonzero(~remove)
    tet_of_simplex = np.full(T.shape[0], -1, np.int64)
    tet_of_simplex[kept] = np.arange(kept.size)
    T = T[kept]
    qk = q[kept]
    near = (T < H.shape[0]).any(axis=1)
    edges = np.concatenate([T[near][:, [i, j]] for i, j in ((0, 1), (0, 2), (0, 3), (1, 2), (1, 3), (2, 3))])
    stats = {
        "near_head_edge_median": float(np.median(np.linalg.norm(X[edges[:, 0]] - X[edges[:, 1]], axis=1))),
        "vertices": int(X.shape[0]),
        "head_vertices": int(H.shape[0]),
        "tets": int(T.shape[0]),
        "min_quality": float(qk.min()),
        "p01_quality": float(np.percentile(qk, 1)),
        "median_quality": float(np.median(qk)),
        "removed_slivers": int((remove & ~inert).sum()),
        "removed_head_only_tets": int(inert.sum()),
        "poor_tets_kept": int((qk < min_quality).sum()),
        "edge_length": h,
        "levels": int(levels),
    }
    return Cage(X, T, int(H.shape[0]), head_vertex, tri, tet_of_simplex, stats, point_simplex)
