"""Step 2 of Brouet et al. 2012: design preservation by local-global optimization.

Unknowns: the garment vertices and, per triangle, a fourth vertex (as in deformation transfer), so the frame
P~_t = (p~4 - p~1, p~4 - p~2, p~4 - p~3) is linear in them. With P_t the same frame on the source garment
(p4 = p1 + n_t sqrt(|e1 x e2|), n_t the source normal), D_t = P~_t P_t^-1 is the triangle's deformation gradient and

    E = sum_t a_t |D_t - T_t|^2                                   E_shape
      + sum_p alpha_p (<p~ - p^, d_b>^2 + <p~ - p^, d_t>^2)      E_rl   (p^ the step-1 position)
      + beta sum_{p in tight} <p~ - p^, d_q>^2                    E_fit

Local step: T_t = (I - n n^T) D_t + s_t n n^T, the current gradient projected onto the plane of the *source* normal
n_t (p' = p~ - <p~, n> n) plus the normal kept, scaled by the triangle's area change: a normal-preserving in-plane
transform. Global step: one sparse solve, factored once per target (E_rl and E_fit couple the coordinates through d_b,
d_t, d_q); the fourth vertices are eliminated exactly first (each appears in one triangle's term only), so the system
has 3k unknowns, and recovered after each solve. Constraint <p~ - p^_m, d_q> >= eps: after every global step violating vertices are
projected onto the half-space along d_q (projection inside the loop keeps one factorization; an active set would
refactor whenever the set changes). d_b is the reference bone's direction, d_q = unit(p^_m - p^_b) the offset direction,
d_t = d_b x d_q normalized.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from ..deform.sparse_cholesky import Cholesky
from ..geometry.pushout import push_out


def _frames(V, F, n):
    P = V[F]
    area2 = np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
    p4 = P[:, 0] + n * np.sqrt(area2)[:, None]
    M = np.stack([p4 - P[:, 0], p4 - P[:, 1], p4 - P[:, 2]], axis=2)  # columns
    return M, area2


def _unit(v):
    n = np.linalg.norm(v, axis=1, keepdims=True)
    return v / np.maximum(n, 1e-300)


def shape_preserving_solve(src_V, F, step1, p_m, d_b, d_q, *, tight=None, margin=0.0, w_rl=0.05, w_fit=10.0,
                           iterations=10, tol=1e-5, surface=None):
    """Minimize E_shape + E_rl + E_fit from the step-1 result ``step1 (k, 3)`` (see module docstring).

    Returns (V (k, 3), energies per iteration).
    """
    k = src_V.shape[0]
    m = F.shape[0]
    P = src_V[F]
    n_src = _unit(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]))
    M, area2 = _frames(src_V, F, n_src)
    Minv = np.linalg.inv(M)
    # D_t = sum_a x_a g_a^T over the 4 nodes (3 vertices, then the 4th vertex, index k + t)
    g = np.empty((m, 4, 3))
    g[:, :3, :] = -Minv  # row j of M^-1 multiplies -(p~_j)
    g[:, 3, :] = Minv.sum(axis=1)
    nodes = np.concatenate([F, (k + np.arange(m))[:, None]], axis=1)
    a = 0.5 * area2
    # scalar stiffness of E_shape per triangle over its 4 nodes (the same for x, y, z)
    Kt = a[:, None, None] * np.einsum("tik,tjk->tij", g, g)
    # the fourth vertex of a triangle appears in that triangle's term only: eliminate it exactly (Schur complement),
    # so the system is 3k instead of 3(k + m) unknowns; it is recovered after each solve
    k44 = Kt[:, 3, 3]
    k34 = Kt[:, :3, 3]
    Kr = Kt[:, :3, :3] - np.einsum("ti,tj->tij", k34, k34) / k44[:, None, None]
    L = sp.csr_matrix((Kr.ravel(), (np.repeat(F, 3, axis=1).ravel(), np.tile(F, (1, 3)).ravel())), shape=(k, k))
    # per-vertex 3x3 blocks of E_rl and E_fit
    vert_area = np.bincount(F.ravel(), weights=np.repeat(a / 3.0, 3), minlength=k)
    d_t = _unit(np.cross(d_b, d_q))
    B = w_rl * vert_area[:, None, None] * (np.einsum("ki,kj->kij", d_b, d_b) + np.einsum("ki,kj->kij", d_t, d_t))
    if tight is not None and len(tight):
        is_t = np.zeros(k, bool)
        is_t[np.asarray(tight)] = True
        B[is_t] += w_fit * vert_area[is_t, None, None] * np.einsum("ki,kj->kij", d_q[is_t], d_q[is_t])
    A = sp.kron(L, sp.identity(3), format="csr")
    rows = (3 * np.arange(k))[:, None, None] + np.arange(3)[None, :, None]
    cols = (3 * np.arange(k))[:, None, None] + np.arange(3)[None, None, :]
    Bm = sp.csr_matrix((B.ravel(), (np.broadcast_to(rows, B.shape).ravel(), np.broadcast_to(cols, B.shape).ravel())),
                       shape=(3 * k, 3 * k))
    # a tiny regularization pins the (otherwise free) translation of pieces with no E_rl (degenerate d_b)
    reg = 1e-9 * float(a.mean()) * sp.identity(3 * k, format="csr")
    chol = Cholesky(A + Bm + reg)
    rhs_fixed = np.einsum("kij,kj->ki", B, step1)  # B p^
    scatter = sp.csr_matrix((np.ones(F.size), (F.ravel(), np.arange(F.size))), shape=(k, F.size))
    n_u = k + m
    x = np.zeros((n_u, 3))
    x[:k] = step1
    # initial 4th vertices from the step-1 triangles
    Q = step1[F]
    nq = _unit(np.cross(Q[:, 1] - Q[:, 0], Q[:, 2] - Q[:, 0]))
    x[k:] = Q[:, 0] + nq * np.sqrt(np.linalg.norm(np.cross(Q[:, 1] - Q[:, 0], Q[:, 2] - Q[:, 0]), axis=1))[:, None]
    energies = []
    prev = None
    for _ in range(iterations):
        D = np.einsum("tai,taj->tij", x[nodes], g)
        nn = np.einsum("ti,tj->tij", n_src, n_src)
        Pn = np.eye(3)[None] - nn
        Dq = x[nodes[:, :3]]
        area_now = np.linalg.norm(np.cross(Dq[:, 1] - Dq[:, 0], Dq[:, 2] - Dq[:, 0]), axis=1)
        s_t = np.sqrt(np.maximum(area_now, 1e-300) / np.maximum(area2, 1e-300))
        T = Pn @ D + s_t[:, None, None] * nn
        R = D - T
        e_shape = float((a * np.einsum("tij,tij->t", R, R)).sum())
        dv = x[:k] - step1
        e_rest = float(np.einsum("ki,kij,kj->", dv, B, dv))
        e = e_shape + e_rest
        energies.append(e)
        if prev is not None and abs(prev - e) <= tol * max(prev, 1e-300):
            break
        prev = e
        Mrhs = a[:, None, None] * np.einsum("taj,tij->tai", g, T)  # (t, 4, 3): a_t g_a T^T rows
        reduced = Mrhs[:, :3, :] - (k34 / k44[:, None])[:, :, None] * Mrhs[:, 3:4, :]
        rhs = scatter @ reduced.reshape(-1, 3) + rhs_fixed
        x[:k] = chol.solve(rhs.reshape(-1)).reshape(k, 3)
        x[k:] = (Mrhs[:, 3, :] - np.einsum("tj,tjd->td", k34, x[F])) / k44[:, None]
        # no penetration of the reference surface: project onto <x - p_m, d_q> >= eps
        gap = np.einsum("ki,ki->k", x[:k] - p_m, d_q) - margin
        low = gap < 0
        x[:k][low] -= gap[low, None] * d_q[low]
        if surface is not None:
            # and of the real skin: vertices inside go to the closest skin point plus the margin
            ins = np.flatnonzero(surface.inside(x[:k]))
            if ins.size:
                x[ins] += push_out(surface, x[ins], margin)
    return x[:k], energies
