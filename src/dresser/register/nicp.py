"""Optimal-step non-rigid ICP (Amberg, Romdhani, Vetter 2007): an affine transform per source vertex.

Energy alpha^2 |(M (x) G) X|^2 + |W (D X - U)|^2 + beta^2 |D_L X - U_L|^2 (M: edge incidence, G = diag(1, 1, 1, gamma),
D: one row [x y z 1] per vertex, W: accepted correspondences, U: their target points; D_L, U_L: landmarks), minimized
for a schedule of stiffness alpha from stiff to soft, a few closest-point steps each.

Feature lines: closest points alone let a face slide along the surface wherever it is smooth, and the lid margins are
where two heads differ most in proportion (a wider eye for the head on one than on the other). The openings of both
meshes (small holes: eyes, mouth, nostrils; and chains of sharp crease edges: a closed eye's lid line, lips that meet)
are matched to each other once the fit is soft enough: every source feature vertex is pulled to the nearest target
feature point and every target feature vertex pulls the nearest source feature vertex, both within ``feature_reach``
of the target diagonal.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from ..deform.sparse_cholesky import Cholesky
from ..geometry.edges import unique_edges, unique_pairs
from ..geometry.normals import face_normals, vertex_normals
from ..geometry.topology import boundary_loops
from ..model import Mesh


# A factorization serves the stiffnesses down to REUSE times softer as the preconditioner of conjugate gradients,
# which stop at a relative residual of PCG_TOL (the closest points move by more than that between steps; a tighter
# residual and fewer reuses gave the same distances, flips and feature errors, more slowly).
REUSE = 10.0
PCG_TOL = 1e-6


def _boundary_triangles(V, F):
    """(f,) bool: triangles with a vertex on a boundary loop (hole rims, crop edges)."""
    loops = boundary_loops(Mesh.from_triangles(V, F))
    on = np.zeros(V.shape[0], bool)
    for loop in loops:
        on[loop] = True
    return on[F].any(axis=1)


def feature_edges(V, F, *, angle=50.0, min_chain=5, hole_fraction=0.3):
    """(e, 2) edges of a triangle mesh's feature lines: the rims of its small holes (perimeter under
    ``hole_fraction`` of the diagonal: eyes, mouth, nostrils; not a neck cut or a crop edge) and its crease chains
    (edges whose faces turn by more than ``angle`` degrees, in connected chains of at least ``min_chain`` edges)."""
    V = np.asarray(V, np.float64)
    F = np.asarray(F, np.int64)
    if F.shape[0] == 0:
        return np.zeros((0, 2), np.int64)
    sides = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    face = np.tile(np.arange(F.shape[0]), 3)
    E, inverse, counts = unique_pairs(sides, return_inverse=True, return_counts=True)
    inverse = inverse.reshape(-1)
    order = np.argsort(inverse, kind="stable")
    first = np.searchsorted(inverse[order], np.arange(E.shape[0]))
    two = np.flatnonzero(counts == 2)
    N = face_normals(V, F)
    f1, f2 = face[order][first[two]], face[order][first[two] + 1]
    crease = E[two[(N[f1] * N[f2]).sum(axis=1) < np.cos(np.radians(angle))]]
    if crease.shape[0] and min_chain > 1:
        n = V.shape[0]
        graph = sp.coo_matrix((np.ones(crease.shape[0]), (crease[:, 0], crease[:, 1])), shape=(n, n))
        _, label = connected_components(graph, directed=False)
        size = np.bincount(label[crease[:, 0]], minlength=n)
        crease = crease[size[label[crease[:, 0]]] >= min_chain]
    used = np.unique(F)
    diag = float(np.linalg.norm(np.ptp(V[used], axis=0)))
    rims = [np.stack([L, np.roll(L, -1)], axis=1) for L in boundary_loops(Mesh.from_triangles(V, F))
            if np.linalg.norm(V[L] - V[np.roll(L, -1)], axis=1).sum() < hole_fraction * diag]
    return np.vstack([crease] + rims) if rims else crease


class _FeatureLines:
    """The target's feature lines as points (vertices and samples every quarter median edge) for nearest queries."""

    def __init__(self, V, E):
        self.vertices = np.unique(E)
        self.V = V[self.vertices]
        if E.shape[0] == 0:
            self.points = np.zeros((0, 3))
            return
        L = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
        k = np.maximum(1, np.ceil(L / (0.25 * np.median(L) + 1e-300)).astype(np.int64))
        edge = np.repeat(np.arange(E.shape[0]), k)
        t = (np.arange(edge.size) - np.repeat(np.cumsum(k) - k, k)) / np.repeat(k, k)
        self.points = V[E[edge, 0]] * (1 - t)[:, None] + V[E[edge, 1]] * t[:, None]
        self.tree = cKDTree(self.points)


def _feature_pairs(P, src, lines, reach):
    """Rows (source vertex indices, may repeat) and their target points: each source feature vertex to the nearest
    target feature point, and each target feature vertex to the nearest source feature vertex, within ``reach``."""
    if src.size == 0 or lines.points.shape[0] == 0:
        return np.zeros(0, np.int64), np.zeros((0, 3))
    d, j = lines.tree.query(P[src])
    near = d <= reach
    d2, i2 = cKDTree(P[src]).query(lines.V)
    back = d2 <= reach
    return np.r_[src[near], src[i2[back]]], np.vstack([lines.points[j[near]], lines.V[back]])


def nicp(V, F, target, *, alphas=(100, 50, 20, 10, 5, 2), inner=2, gamma=1.0, landmarks=None,
         beta=10.0, reject_factor=4.0, cos_min=0.5, features=True, feature_reach=0.01, feature_from=0.2,
         progress=None):
    """Optimal-step non-rigid ICP of the mesh ``V, F`` (already similarity-aligned) onto ``target``.

    ``features``: match the feature lines of both (see the module text) at the stiffnesses from ``feature_from``
    times the first one on. Returns (registered V, valid correspondences (n,) bool, info).
    """
    n = V.shape[0]
    E = unique_edges(Mesh.from_triangles(V, F))
    m = E.shape[0]
    M = sp.csr_matrix((np.r_[np.ones(m), -np.ones(m)], (np.r_[np.arange(m), np.arange(m)], np.r_[E[:, 0], E[:, 1]])),
                      shape=(m, n))
    G = sp.diags([1.0, 1.0, 1.0, gamma])
    K = sp.kron(M, G, format="csr")
    KtK = (K.T @ K).tocsr()
    Vh = np.hstack([V, np.ones((n, 1))])
    D = sp.csr_matrix((Vh.ravel(), (np.repeat(np.arange(n), 4), np.arange(4 * n))), shape=(n, 4 * n))
    X = np.tile(np.vstack([np.eye(3), np.zeros((1, 3))]), (n, 1))  # identity affine per vertex
    border = _boundary_triangles(target.V, target.F)
    diag = target.diagonal
    Dl = Ul = None
    if landmarks is not None and len(landmarks[0]):
        li, Ul = landmarks
        Dl = D[li]
    steps = 0
    valid = np.zeros(n, bool)
    src_feat = np.unique(feature_edges(V, F)) if features else np.zeros(0, np.int64)
    lines = _FeatureLines(target.V, feature_edges(target.V, target.F)) if features else None
    n_pairs = 0
    chol, chol_alpha = None, None
    for alpha in alphas:
        if chol is not None and alpha < chol_alpha / REUSE:
            chol = None
        for _ in range(inner):
            P = D @ X
            Nv = vertex_normals(P, F, libigl=True)
            d, tri, C, _ = target.closest(P)
            ok = ~border[tri] & ((Nv * target.N[tri]).sum(axis=1) > cos_min)
            if ok.any():
                # far pairs are rejected; the bound shrinks with the stiffness, so regions that start far (the
                # back of a head the face alignment left behind) are still pulled in while the fit is stiff
                med = float(np.median(d[ok]))
                ok &= d <= max(reject_factor * med, 0.1 * diag * (alpha / alphas[0]) ** (1 / 3))
            w = ok.astype(np.float64)
            rows = None
            if features and alpha <= feature_from * alphas[0]:
                rows, pts = _feature_pairs(P, src_feat, lines, feature_reach * diag)
                n_pairs = rows.size
                w[rows] = 0.0  # feature pairs replace those vertices' surface pairs
            A = alpha ** 2 * KtK + D.T @ sp.diags(w) @ D
            b = D.T @ (w[:, None] * C)
            if rows is not None and rows.size:
                A = A + D[rows].T @ D[rows]
                b = b + D[rows].T @ pts
            if Dl is not None:
                A = A + beta ** 2 * (Dl.T @ Dl)
                b = b + beta ** 2 * (Dl.T @ Ul)
            # a weak pull towards the current transforms keeps pieces with no accepted pair (an ear, a bit of
            # neck beyond the target's cut, a separate skin piece) where they are instead of leaving them free
            A = (A + 1e-4 * sp.identity(4 * n)).tocsr()
            b = b + 1e-4 * X
            Xn = None
            if chol is not None:  # the factorization of a nearby system preconditions conjugate gradients
                Xn, converged = _pcg(A, b, X, chol, tol=PCG_TOL)
                if not converged:
                    Xn = None
            if Xn is None:
                chol, chol_alpha = Cholesky(A.tocsc()), alpha
                Xn = chol.solve(b)
            steps += 1
            change = float(np.abs(Xn - X).max())
            X = Xn
            valid = ok
            if progress:
                progress(f"stiffness {alpha:g}")
            if change < 1e-4:
                break
    P = D @ X
    return P, X, valid, {"steps": steps, "alphas": list(alphas), "feature_vertices": int(src_feat.size),
                         "target_feature_vertices": 0 if lines is None else int(lines.vertices.size),
                         "feature_pairs": int(n_pairs)}


def _pcg(A, b, x0, chol, tol=PCG_TOL, maxiter=60):
    """Conjugate gradients on A x = b (three right-hand sides at once), preconditioned by a factorization of a
    nearby matrix (a stiffness within a factor of REUSE, other correspondence weights). Returns (x, converged)."""
    x = x0.copy()
    r = b - A @ x
    z = chol.solve(r)
    p = z.copy()
    rz = (r * z).sum(axis=0)
    bn = np.linalg.norm(b, axis=0) + 1e-300
    for _ in range(maxiter):
        Ap = A @ p
        a = rz / np.maximum((p * Ap).sum(axis=0), 1e-300)
        x += a * p
        r -= a * Ap
        if not np.isfinite(x).all():
            return x, False
        if np.all(np.linalg.norm(r, axis=0) <= tol * bn):
            return x, True
        z = chol.solve(r)
        rz_new = (r * z).sum(axis=0)
        p = z + (rz_new / np.maximum(rz, 1e-300)) * p
        rz = rz_new
    return x, bool(np.all(np.linalg.norm(b - A @ x, axis=0) <= 1e-6 * bn))
