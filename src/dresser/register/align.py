"""Similarity alignment of a source head onto a target surface: landmarks, or an automatic search.

Automatic: 48 candidate rotations (the 24 proper signed permutations of the principal axes, and of the world axes),
each refined by trimmed similarity ICP on about 400 skin samples against the target's vertices (k-d tree); the best
four get 30 more steps, then 10 against closest surface points, and the lowest trimmed distance wins. Scale is free,
so heads in other units (10x, 100x) align like any other.
"""

from __future__ import annotations

import igl
import numpy as np
from scipy.spatial import cKDTree


def _umeyama(A, B, w=None):
    """Similarity (s, R, t) minimizing sum w |s R a + t - b|^2."""
    w = np.ones(A.shape[0]) if w is None else w
    w = w / w.sum()
    ca, cb = w @ A, w @ B
    A0, B0 = A - ca, B - cb
    C = (B0 * w[:, None]).T @ A0
    U, S, Vt = np.linalg.svd(C)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.diag([1.0, 1.0, d])
    R = U @ D @ Vt
    var = (w * (A0 ** 2).sum(axis=1)).sum()
    s = float((S * np.diag(D)).sum() / max(var, 1e-300))
    return s, R, cb - s * R @ ca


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


def _pca(V):
    c = V.mean(axis=0)
    w, E = np.linalg.eigh(np.cov((V - c).T))
    E = E[:, ::-1]
    if np.linalg.det(E) < 0:
        E[:, 2] *= -1
    return c, E, np.sqrt(np.maximum(w[::-1], 0))


class _Points:
    """Nearest target vertex (k-d tree) with its normal: a fast stand-in for closest points in the coarse search."""

    def __init__(self, V, N):
        self.V, self.N, self.tree = V, N, cKDTree(V)

    def query(self, Q):
        d, i = self.tree.query(Q, eps=0.2, workers=-1)
        return d, self.V[i], self.N[i]


class _Closest:
    """Closest points on the target surface with the triangle's normal."""

    def __init__(self, surface):
        self.surface = surface

    def query(self, Q):
        d, tri, C, _ = self.surface.closest(Q)
        return d, C, self.surface.N[tri]


def _icp(P, N, target, s, R, t, iterations, keep=0.6, cos_min=0.0):
    """Trimmed similarity ICP of points ``P`` (normals ``N``) onto ``target`` (:class:`_Points` or
    :class:`_Closest`); returns s, R, t and the score (mean distance of the best ``keep`` share)."""
    for _ in range(iterations + 1):
        Q = s * P @ R.T + t
        d, C, Nt = target.query(Q)
        ok = (N @ R.T * Nt).sum(axis=1) > cos_min
        if ok.sum() < 10:
            return s, R, t, np.inf
        cut = np.quantile(d[ok], keep)
        use = ok & (d <= cut)
        score = float(d[use].mean()) if use.any() else np.inf
        if _ == iterations:
            break
        s, R, t = _umeyama(P[use], C[use])
    return s, R, t, score


def similarity_align(src_V, src_N, target, *, landmarks=None, samples=1500):
    """Scale, rotation and translation taking source skin points onto the target surface.

    ``landmarks`` = (source points (l, 3), target points (l, 3)) gives a direct fit (three or more), refined by ICP.
    Returns (s, R, t, info).
    """
    n = src_V.shape[0]
    step = max(1, n // samples)
    P, N = src_V[::step], src_N[::step]
    used = np.unique(target.F)
    tV = target.V[used]
    tN = igl.per_vertex_normals(target.V, target.F)[used]
    diag = target.diagonal
    fine = _Closest(target)
    if landmarks is not None and len(landmarks[0]) >= 3:
        s, R, t = _umeyama(*landmarks)
        s, R, t, score = _icp(P, N, fine, s, R, t, 20)
        return s, R, t, {"method": "landmarks", "score": score / diag}
    coarse = _Points(tV, tN)
    cs, Es, rs = _pca(src_V)
    ct, Et, rt = _pca(tV)
    s0 = float(np.sqrt((rt ** 2).sum() / max((rs ** 2).sum(), 1e-300)))
    candidates = [Et @ Pm @ Es.T for Pm in _rotations()] + _rotations()
    few = max(1, P.shape[0] // 400)
    scored = []
    for R0 in candidates:
        t0 = ct - s0 * R0 @ cs
        s, R, t, score = _icp(P[::few], N[::few], coarse, s0, R0, t0, 10)
        scored.append((score, len(scored), s, R, t))
    scored.sort(key=lambda x: x[:2])
    best = None
    for score, _, s, R, t in scored[:4]:
        s, R, t, _ = _icp(P, N, coarse, s, R, t, 30)
        s, R, t, score = _icp(P, N, fine, s, R, t, 10)
        if best is None or score < best[0]:
            best = (score, s, R, t)
    score, s, R, t = best
    return s, R, t, {"method": "automatic", "candidates": len(candidates), "score": score / diag}
