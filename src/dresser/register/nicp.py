"""Optimal-step non-rigid ICP (Amberg, Romdhani, Vetter 2007): an affine transform per source vertex.

Energy alpha^2 |(M (x) G) X|^2 + |W (D X - U)|^2 + beta^2 |D_L X - U_L|^2 (M: edge incidence, G = diag(1, 1, 1, gamma),
D: one row [x y z 1] per vertex, W: accepted correspondences, U: their target points; D_L, U_L: landmarks), minimized
for a schedule of stiffness alpha from stiff to soft, a few closest-point steps each.
"""

from __future__ import annotations

import igl
import numpy as np
import scipy.sparse as sp

from ..deform.sparse_cholesky import Cholesky
from ..geometry.edges import unique_edges
from ..geometry.topology import boundary_loops
from ..model import Mesh


def vertex_normals(V, F):
    return igl.per_vertex_normals(np.ascontiguousarray(V), np.ascontiguousarray(F))


def _boundary_triangles(V, F):
    """(f,) bool: triangles with a vertex on a boundary loop (hole rims, crop edges)."""
    loops = boundary_loops(Mesh.from_triangles(V, F))
    on = np.zeros(V.shape[0], bool)
    for loop in loops:
        on[loop] = True
    return on[F].any(axis=1)


def nicp(V, F, target, *, alphas=(100, 50, 20, 10, 5, 2), inner=2, gamma=1.0, landmarks=None,
         beta=10.0, reject_factor=4.0, cos_min=0.5, progress=None):
    """Optimal-step non-rigid ICP of the mesh ``V, F`` (already similarity-aligned) onto ``target``.

    Returns (registered V, valid correspondences (n,) bool, info).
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
    chol, chol_alpha = None, None
    for alpha in alphas:
        if chol is not None and alpha < chol_alpha / 4:  # a factorization serves stiffness within a factor of 4
            chol = None
        for _ in range(inner):
            P = D @ X
            Nv = vertex_normals(P, F)
            d, tri, C, _ = target.closest(P)
            ok = ~border[tri] & ((Nv * target.N[tri]).sum(axis=1) > cos_min)
            if ok.any():
                # far pairs are rejected; the bound shrinks with the stiffness, so regions that start far (the
                # back of a head the face alignment left behind) are still pulled in while the fit is stiff
                med = float(np.median(d[ok]))
                ok &= d <= max(reject_factor * med, 0.1 * diag * (alpha / alphas[0]) ** (1 / 3))
            w = ok.astype(np.float64)
            A = alpha ** 2 * KtK + D.T @ sp.diags(w) @ D
            b = D.T @ (w[:, None] * C)
            if Dl is not None:
                A = A + beta ** 2 * (Dl.T @ Dl)
                b = b + beta ** 2 * (Dl.T @ Ul)
            # a weak pull towards the current transforms keeps pieces with no accepted pair (an ear, a bit of
            # neck beyond the target's cut, a separate skin piece) where they are instead of leaving them free
            A = (A + 1e-4 * sp.identity(4 * n)).tocsr()
            b = b + 1e-4 * X
            Xn = None
            if chol is not None:  # the factorization of a nearby system preconditions conjugate gradients
                Xn, converged = _pcg(A, b, X, chol)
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
    return P, X, valid, {"steps": steps, "alphas": list(alphas)}


def _pcg(A, b, x0, chol, tol=1e-8, maxiter=60):
    """Conjugate gradients on A x = b (three right-hand sides at once), preconditioned by a factorization of a
    nearby matrix (a stiffness within a factor of 4, other correspondence weights). Returns (x, converged)."""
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
