"""Similarity alignment of a source head onto a target surface: landmarks, or an automatic search.

Automatic: both skins subdivided to at least 4000 points (a coarse head's vertices are too few and crowd where its
detail is); 48 candidate rotations (the 24 proper signed permutations of the principal axes, and of the world axes)
from the point moments of both, and 48 more from their surface moments when the source is a surface (a coarse head's
evenly spread vertices misplace its point moments; the surface moments alone mislead a bust against a head), each
screened by trimmed similarity ICP of about 500 source points against at most ~4000 target points (k-d tree),
two-sided (target points pull their nearest source point too, so a pose shrunk onto part of the target scores
badly); the best four get 30 more such steps, then 10 against closest surface points (one-sided pulls, two-sided
score), and the lowest score wins. Scale is free, so heads in other units (10x, 100x) align like any other.

Mirror symmetry: heads are close to mirror-symmetric, and a surface fit alone leaves the rotation about the vertical
axis loosely determined (a few degrees between two symmetric heads). When both skins have a mirror plane
(:func:`mirror_plane`: median mirror distance under 0.5 % of their diagonal), the winner is refined under the
constraint that the source's plane lands on the target's: rotation about the plane's normal free, scale free,
translation within the plane.
"""

from __future__ import annotations

import copy

import numpy as np
from scipy.spatial import cKDTree

from ..geometry.normals import vertex_normals
from ..geometry.rigid_fit import similarity_fit


def _rotations():
    """The 24 proper signed permutation matrices."""
    out = []
    for perm in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)):
        for signs in np.ndindex(2, 2, 2):
            P = np.zeros((3, 3))
            for i, j in enumerate(perm):
                P[i, j] = 1.0 if signs[i] == 0 else -1.0
            if np.linalg.det(P) > 0:
                out.append(P)
    return out


def _pca(V, F=None):
    """Centroid, principal axes (columns, right-handed) and radii of points ``V``, or of the surface ``(V, F)``
    (area-weighted triangle centroids: a mesh whose vertices crowd in the face, a full head beside a uniform game
    LOD, has the moments of its surface, not of its vertex distribution)."""
    if F is not None:
        P = V[F]
        w = 0.5 * np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
        X = P.mean(axis=1)
        w = w / max(float(w.sum()), 1e-300)
        c = w @ X
        w_, E = np.linalg.eigh(((X - c) * w[:, None]).T @ (X - c))
        E = E[:, ::-1]
        if np.linalg.det(E) < 0:
            E[:, 2] *= -1
        return c, E, np.sqrt(np.maximum(w_[::-1], 0))
    c = V.mean(axis=0)
    w, E = np.linalg.eigh(np.cov((V - c).T))
    E = E[:, ::-1]
    if np.linalg.det(E) < 0:
        E[:, 2] *= -1
    return c, E, np.sqrt(np.maximum(w[::-1], 0))


class _Points:
    """Nearest target point (k-d tree) with its normal: a fast stand-in for closest points in the coarse search."""

    def __init__(self, V, N):
        self.V, self.N, self.tree = V, N, cKDTree(V)

    def query(self, Q):
        d, i = self.tree.query(Q, eps=0.2)  # a few hundred points: threads cost more than they save
        return d, self.V[i], self.N[i]


class _Closest:
    """Closest points on the target surface with the triangle's normal."""

    def __init__(self, surface):
        self.surface = surface

    def query(self, Q):
        d, tri, C, _ = self.surface.closest(Q)
        return d, C, self.surface.N[tri]


class _Back:
    """Target sample points (with normals) that pull their nearest source point: the reverse half of a two-sided
    ICP. One-sided trimmed ICP with a free scale can shrink the source onto part of the target and score better
    than the right pose (a coarse head does: a pose a fraction of the right scale); the reverse pairs see that most
    of the target is then far from the source."""

    def __init__(self, V, N, count=1000, pull=True):
        pick = np.unique(np.linspace(0, V.shape[0] - 1, min(V.shape[0], count)).round().astype(np.int64))
        self.V, self.N, self.pull = V[pick], N[pick], pull

    def scoring_only(self):
        """The same points, counted in the score but not pulling (the final, closest-point stages: a target with
        more surface than the source, a bust or a neck, would pull the source's pose off its best fit)."""
        out = copy.copy(self)
        out.pull = False
        return out


def _pairs(P, N, Q, NQ, target, back, keep, cos_min):
    """Source points ``P`` (normals ``N``) placed at ``Q`` (normals ``NQ``): the trimmed pairs (source points,
    target points, weights) of both directions and the score (trimmed mean distance, summed over the directions)."""
    d, C, Nt = target.query(Q)
    ok = (NQ * Nt).sum(axis=1) > cos_min
    if ok.sum() < 10:
        return None
    use = ok & (d <= np.quantile(d[ok], keep))
    A, B, w = P[use], C[use], np.full(int(use.sum()), 1.0 / max(int(use.sum()), 1))
    score = float(d[use].mean())
    if back is not None:
        e, k = cKDTree(Q).query(back.V)
        ok2 = (NQ[k] * back.N).sum(axis=1) > cos_min
        if ok2.sum() >= 10:
            use2 = ok2 & (e <= np.quantile(e[ok2], keep))
            if back.pull:
                m = int(use2.sum())
                A, B, w = np.vstack([A, P[k[use2]]]), np.vstack([B, back.V[use2]]), np.r_[w, np.full(m, 1.0 / m)]
            score += float(e[use2].mean())
    return A, B, w, score


def _icp(P, N, target, s, R, t, iterations, keep=0.6, cos_min=0.0, back=None):
    """Trimmed similarity ICP of points ``P`` (normals ``N``) onto ``target`` (:class:`_Points` or
    :class:`_Closest`), two-sided with ``back`` (:class:`_Back`); returns s, R, t and the score (mean distance of the
    best ``keep`` share, both directions summed)."""
    score = np.inf
    for it in range(iterations + 1):
        got = _pairs(P, N, s * P @ R.T + t, N @ R.T, target, back, keep, cos_min)
        if got is None:
            return s, R, t, np.inf
        A, B, w, score = got
        if it == iterations:
            break
        s, R, t = similarity_fit(A, B, w)
    return s, R, t, score


MIRROR_TOLERANCE = 0.005  # median mirror distance / diagonal under which a skin counts as mirror-symmetric


def _frame(n):
    """Orthonormal rows (n, u, v) with a right-handed orientation."""
    a = np.eye(3)[int(np.argmin(np.abs(n)))]
    u = np.cross(n, a)
    u /= np.linalg.norm(u)
    return np.vstack([n, u, np.cross(n, u)])


def mirror_plane(V, N=None, *, samples=1000):
    """The mirror plane of a point set (a head skin's vertices, normals ``N`` optional): (normal, offset, score).

    Starts from the centroid with the three principal axes and the three world axes (once each) as normals; each
    start alternates nearest neighbours of the mirrored points (the best 80 %, with compatible mirrored normals)
    with the plane those pairs imply (normal = main direction of p - q, offset = mean of their midpoints); five
    steps each, then the best start goes on until it settles. ``score`` = median distance from a mirrored point to
    its nearest vertex over the diagonal (0 for an exactly symmetric mesh).
    """
    V = np.asarray(V, np.float64)
    Nf = None if N is None else np.asarray(N, np.float64)
    step = max(1, V.shape[0] // samples)
    P = V[::step]
    Np = None if Nf is None else Nf[::step]
    tree = cKDTree(V)
    diag = float(np.linalg.norm(np.ptp(V, axis=0))) or 1.0

    def mirrored(n, d):
        return P - 2.0 * (P @ n - d)[:, None] * n

    def refine(n, d, steps):
        for _ in range(steps):
            dist, j = tree.query(mirrored(n, d))
            ok = dist <= np.quantile(dist, 0.8)
            if Nf is not None:
                ok &= ((Np - 2.0 * (Np @ n)[:, None] * n) * Nf[j]).sum(axis=1) > 0.5
            if ok.sum() < 10:
                break
            delta = P[ok] - V[j[ok]]
            n_new = np.linalg.eigh(delta.T @ delta)[1][:, -1]
            n_new = n_new if n_new @ n >= 0 else -n_new
            d_new = float((0.5 * (P[ok] + V[j[ok]]) @ n_new).mean())
            moved = float(np.linalg.norm(n_new - n)) + abs(d_new - d) / diag
            n, d = n_new, d_new
            if moved < 1e-9:
                break
        return n, d, float(np.median(tree.query(mirrored(n, d))[0])) / diag

    c, E, _ = _pca(V)
    normals = []
    for n0 in list(E.T) + list(np.eye(3)):  # a world axis that is also a principal axis starts once
        if all(abs(n0 @ m) < 0.9998 for m in normals):
            normals.append(n0)
    starts = [refine(n0, float(n0 @ c), 5) for n0 in normals]
    n, d, _ = min(starts, key=lambda x: x[2])
    return refine(n, d, 30)


def _mirror_similarity(A, B, sign, w=None):
    """Similarity that keeps the plane x = 0 of ``A`` on the plane x = 0 of ``B``: b ~ s Bm a + (0, ty, tz), with
    Bm = diag(sign, R2) a proper rotation (det R2 = sign). Closed form: 2D Procrustes within the plane, the scale
    over all three coordinates."""
    w = np.full(A.shape[0], 1.0 / A.shape[0]) if w is None else w / w.sum()
    cp, cq = w @ A[:, 1:], w @ B[:, 1:]
    Ay, By = A[:, 1:] - cp, B[:, 1:] - cq
    C = (By * w[:, None]).T @ Ay
    U, _, Vt = np.linalg.svd(C)
    R2 = U @ np.diag([1.0, sign * np.sign(np.linalg.det(U @ Vt))]) @ Vt
    den = float(w @ (A[:, 0] ** 2) + w @ (Ay ** 2).sum(axis=1))
    s = float((sign * (w @ (A[:, 0] * B[:, 0])) + np.trace(R2.T @ C)) / max(den, 1e-300))
    Bm = np.zeros((3, 3))
    Bm[0, 0] = sign
    Bm[1:, 1:] = R2
    return s, Bm, np.r_[0.0, cq - s * R2 @ cp]


def _icp_mirror(P, N, target, plane_s, plane_t, s, R, t, iterations, keep=0.6, cos_min=0.0, back=None):
    """Trimmed similarity ICP like :func:`_icp`, with the source's mirror plane held on the target's. Starts from the
    constrained pose nearest (s, R, t): R's image of the source normal turned onto +-the target normal."""
    (ns, ds, _), (nt, dt, _) = plane_s, plane_t
    Fs, Ft = _frame(ns), _frame(nt)  # canonical coordinates: rows (normal, u, v), plane at x = 0
    os_, ot = ds * ns, dt * nt
    B0 = Ft @ R @ Fs.T
    sign = 1.0 if B0[0, 0] >= 0 else -1.0
    U, _, Vt = np.linalg.svd(B0[1:, 1:])
    Bm = np.zeros((3, 3))
    Bm[0, 0] = sign
    Bm[1:, 1:] = U @ np.diag([1.0, sign * np.sign(np.linalg.det(U @ Vt))]) @ Vt
    Pc = (P - os_) @ Fs.T
    tc = Ft @ (s * R @ os_ + t - ot)
    tc[0] = 0.0
    score = np.inf
    for it in range(iterations + 1):
        Rw = Ft.T @ Bm @ Fs
        got = _pairs(Pc, N, ot + (s * Pc @ Bm.T + tc) @ Ft, N @ Rw.T, target, back, keep, cos_min)
        if got is None:
            return s, R, t, np.inf
        A, B, w, score = got
        if it == iterations:
            break
        s, Bm, tc = _mirror_similarity(A, (B - ot) @ Ft.T, sign, w)
    Rw = Ft.T @ Bm @ Fs
    return s, Rw, ot + Ft.T @ tc - s * Rw @ os_, score


def _dense(V, F, count=4000):
    """Vertices and vertex normals of ``(V, F)`` after midpoint subdivision (the same surface) to ``count`` points."""
    V, F = np.asarray(V, np.float64), np.asarray(F, np.int64)
    while np.unique(F).size < count:
        V, F = _midpoint_subdivision(V, F)
    used = np.unique(F)
    return V[used], vertex_normals(V, F, libigl=True)[used]


def _midpoint_subdivision(V, F):
    """Every triangle into four through its edge midpoints, in ``igl.upsample``'s order (new vertices by the edges'
    first appearance, face by face; the children of a triangle together). Written here because ``igl.upsample``
    corrupts memory on a mesh with a non-manifold edge (a segmentation fault later, at a garbage collection, seen on a
    decimated head); this needs nothing but the edges.

    >>> V, F = _midpoint_subdivision(np.eye(3), np.array([[0, 1, 2]]))
    >>> V.shape, F.tolist()
    ((6, 3), [[0, 3, 5], [1, 4, 3], [3, 4, 5], [4, 2, 5]])
    """
    E = np.sort(np.stack([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]], axis=1).reshape(-1, 2), axis=1)
    edges, first, which = np.unique(E, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first, kind="stable")  # edges by first appearance
    rank = np.empty(order.size, np.int64)
    rank[order] = np.arange(order.size)
    mid = V.shape[0] + rank[which.reshape(-1)].reshape(-1, 3)  # midpoints of edges ab, bc, ca of every triangle
    a, b, c = F[:, 0], F[:, 1], F[:, 2]
    ab, bc, ca = mid[:, 0], mid[:, 1], mid[:, 2]
    F2 = np.stack([np.stack([a, ab, ca], 1), np.stack([b, bc, ab], 1), np.stack([ab, bc, ca], 1),
                   np.stack([bc, c, ca], 1)], axis=1).reshape(-1, 3)
    new = edges[order]
    return np.vstack([V, 0.5 * (V[new[:, 0]] + V[new[:, 1]])]), F2


def similarity_align(src_V, src_N, target, *, src_F=None, landmarks=None, samples=1500):
    """Scale, rotation and translation taking source skin points onto the target surface.

    ``src_F`` (faces over ``src_V``): a source of few vertices is subdivided first, so its points cover its surface
    evenly; its normals then come from the faces and ``src_N`` is not used. ``landmarks`` = (source points (l, 3), target points (l, 3)) gives a direct fit (three or more), refined
    by ICP. Returns (s, R, t, info).
    """
    moments_src = None
    if src_F is not None:
        moments_src = _pca(np.asarray(src_V, np.float64), np.asarray(src_F, np.int64))
        src_V, src_N = _dense(src_V, src_F)
    n = src_V.shape[0]
    pick = np.unique(np.linspace(0, n - 1, min(n, samples)).round().astype(np.int64))  # evenly over the vertex order
    P, N = src_V[pick], src_N[pick]
    # the coarse stages match nearest target points: a target of a few hundred vertices (a game head) is too sparse
    # for that, and the vertices of a coarse source crowd where its detail is; with either, the trimmed ICP with free
    # scale settles on a shrunken pose. Both are subdivided to at least 4000 points.
    tV, tN = _dense(target.V, target.F)
    diag = target.diagonal
    fine = _Closest(target)
    back = _Back(tV, tN, 1000)
    if landmarks is not None and len(landmarks[0]) >= 3:
        s, R, t = similarity_fit(*landmarks, w=np.ones(len(landmarks[0])))  # equal weights, the weighted arithmetic
        s, R, t, score = _icp(P, N, fine, s, R, t, 20, back=back.scoring_only())
        return s, R, t, {"method": "landmarks", "score": score / diag}
    coarse = _Points(tV, tN)
    # starts: every axis-aligned rotation and every match of the principal axes, at the scale and centres of the
    # point moments; when the source is a surface, the same again from the surface moments of both (a coarse LOD's
    # vertices are spread evenly, a full head's crowd in the face: their point moments start 25 % too small and no
    # start reached the right basin on a 280-vertex MakeHuman head; the surface moments alone mislead where the two
    # cover different parts, a bust against a head)
    moments = [(_pca(src_V), _pca(tV))]
    if moments_src is not None:
        moments.append((moments_src, _pca(target.V, target.F)))
    starts = []
    for (cs, Es, rs), (ct, Et, rt) in moments:
        s0 = float(np.sqrt((rt ** 2).sum() / max((rs ** 2).sum(), 1e-300)))
        for R0 in [Et @ Pm @ Es.T for Pm in _rotations()] + _rotations():
            starts.append((s0, R0, ct - s0 * R0 @ cs))
    # screening: ~500 source points against at most ~4000 target points; four steps for every candidate, six more
    # for the best dozen (a wrong start is plain after four), then the best four go on at full resolution
    few = max(1, P.shape[0] // 400)
    sparse = max(1, tV.shape[0] // 4000)
    screen = _Points(tV[::sparse], tN[::sparse])
    back_screen = _Back(tV, tN, 400)
    scored = []
    for s0, R0, t0 in starts:
        s, R, t, score = _icp(P[::few], N[::few], screen, s0, R0, t0, 4, back=back_screen)
        scored.append((score, len(scored), s, R, t))
    scored.sort(key=lambda x: x[:2])
    longer = []
    for _, i, s, R, t in scored[:12]:
        s, R, t, score = _icp(P[::few], N[::few], screen, s, R, t, 6, back=back_screen)
        longer.append((score, i, s, R, t))
    scored = sorted(longer, key=lambda x: x[:2])
    best = None
    distinct = []  # the best four that differ by more than 5 deg (candidates in one basin end alike)
    for item in scored:
        if all(np.arccos(np.clip((np.trace(item[3] @ o[3].T) - 1) / 2, -1, 1)) > np.radians(5) for o in distinct):
            distinct.append(item)
        if len(distinct) == 4:
            break
    for score, _, s, R, t in distinct:
        s, R, t, _ = _icp(P, N, coarse, s, R, t, 30, back=back)
        s, R, t, score = _icp(P, N, fine, s, R, t, 10, back=back.scoring_only())
        if best is None or score < best[0]:
            best = (score, s, R, t)
    score, s, R, t = best
    info = {"method": "automatic", "candidates": len(starts), "score": score / diag}
    plane_s = mirror_plane(src_V, src_N)
    plane_t = mirror_plane(tV, tN)
    info["mirror"] = {"source": plane_s[2], "target": plane_t[2], "tolerance": MIRROR_TOLERANCE, "used": False}
    if max(plane_s[2], plane_t[2]) < MIRROR_TOLERANCE:
        s2, R2, t2, _ = _icp_mirror(P, N, fine, plane_s, plane_t, s, R, t, 10, back=back.scoring_only())
        s2, R2, t2, score2 = _icp_mirror(P, N, fine, plane_s, plane_t, s2, R2, t2, 10, back=back.scoring_only())
        info["mirror"]["constrained_score"] = score2 / diag
        # the constrained fit is a restriction: for two symmetric heads it scores about as well (it removes a loosely
        # determined yaw); if it scores clearly worse, the planes were not what they seemed and it is not taken
        if np.isfinite(score2) and score2 <= 1.2 * score:
            info["mirror"].update(used=True, unconstrained_score=score / diag)
            s, R, t, info["score"] = s2, R2, t2, score2 / diag
    return s, R, t, info
