"""Kernels of the garment's step 2 (:mod:`dresser.garment.shape`): one local step over the triangles, the
right-hand side scattered to the vertices, the fourth vertices recovered after the solve. The formulas are the
module docstring's of :mod:`dresser.garment.shape`; layout ``D[t, j, i]``: component i of column j of triangle t's
deformation gradient (likewise T)."""

from __future__ import annotations

import numpy as np

from . import available, njit


@njit
def local_step(X, x4, F, g, n, area2, a, D, T, e, flipped):
    """Per triangle t: D_t = sum_a x_a g_a^T (three vertices and the fourth), the area ratio s_t of the triangle
    now over the source's, r = n^T D - s n^T, T = D - n r, e_t = a_t |r|^2, and whether the triangle's area vector
    points against its source normal."""
    for t in range(F.shape[0]):
        f0, f1, f2 = F[t, 0], F[t, 1], F[t, 2]
        for j in range(3):
            for i in range(3):
                D[t, j, i] = (X[f0, i] * g[t, 0, j] + X[f1, i] * g[t, 1, j] + X[f2, i] * g[t, 2, j]
                              + x4[t, i] * g[t, 3, j])
        e1x = X[f1, 0] - X[f0, 0]
        e1y = X[f1, 1] - X[f0, 1]
        e1z = X[f1, 2] - X[f0, 2]
        e2x = X[f2, 0] - X[f0, 0]
        e2y = X[f2, 1] - X[f0, 1]
        e2z = X[f2, 2] - X[f0, 2]
        cx = e1y * e2z - e1z * e2y
        cy = e1z * e2x - e1x * e2z
        cz = e1x * e2y - e1y * e2x
        area_now = np.sqrt(cx * cx + cy * cy + cz * cz)
        s = np.sqrt(max(area_now, 1e-300) / max(area2[t], 1e-300))
        nx, ny, nz = n[t, 0], n[t, 1], n[t, 2]
        acc = 0.0
        for j in range(3):
            r = nx * D[t, j, 0] + ny * D[t, j, 1] + nz * D[t, j, 2] - s * n[t, j]
            acc += r * r
            T[t, j, 0] = D[t, j, 0] - nx * r
            T[t, j, 1] = D[t, j, 1] - ny * r
            T[t, j, 2] = D[t, j, 2] - nz * r
        e[t] = a[t] * acc
        flipped[t] = cx * nx + cy * ny + cz * nz < 0.0


@njit
def vertex_terms(X, step1, B, lag, rhs_fixed, rhs, e):
    """Per vertex p: rhs_p = B_p p^ + (b_p I - B_p) x_p (E_rl + E_fit with the lag) and e_p = d^T B_p d, d = x_p - p^."""
    for p in range(X.shape[0]):
        d0 = X[p, 0] - step1[p, 0]
        d1 = X[p, 1] - step1[p, 1]
        d2 = X[p, 2] - step1[p, 2]
        for i in range(3):
            rhs[p, i] = rhs_fixed[p, i] + lag[p, i, 0] * X[p, 0] + lag[p, i, 1] * X[p, 1] + lag[p, i, 2] * X[p, 2]
        e[p] = (d0 * (B[p, 0, 0] * d0 + B[p, 0, 1] * d1 + B[p, 0, 2] * d2)
                + d1 * (B[p, 1, 0] * d0 + B[p, 1, 1] * d1 + B[p, 1, 2] * d2)
                + d2 * (B[p, 2, 0] * d0 + B[p, 2, 1] * d1 + B[p, 2, 2] * d2))


@njit
def scatter_shape(F, G, T, rhs):
    """rhs_v += sum over the corners (t, a) at v of T_t G_ta (the shape term's right-hand side, fourth vertex
    eliminated), triangles in order."""
    for t in range(F.shape[0]):
        for c in range(3):
            v = F[t, c]
            g0, g1, g2 = G[t, c, 0], G[t, c, 1], G[t, c, 2]
            for i in range(3):
                rhs[v, i] += g0 * T[t, 0, i] + g1 * T[t, 1, i] + g2 * T[t, 2, i]


@njit
def fourth_vertices(X, F, T, ag4, k34, k44, x4):
    """x4_t = (T_t (a_t g_4) - sum_a k34_ta x_a) / k44_t."""
    for t in range(F.shape[0]):
        f0, f1, f2 = F[t, 0], F[t, 1], F[t, 2]
        for i in range(3):
            x4[t, i] = (T[t, 0, i] * ag4[t, 0] + T[t, 1, i] * ag4[t, 1] + T[t, 2, i] * ag4[t, 2]
                        - k34[t, 0] * X[f0, i] - k34[t, 1] * X[f1, i] - k34[t, 2] * X[f2, i]) / k44[t]


def _np_local_step(X, x4, F, g, n, area2, a, D, T, e, flipped):
    P = X[F]
    D[:] = np.einsum("tai,taj->tji", P, g[:, :3]) + x4[:, None, :] * g[:, 3, :, None]
    c = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    s = np.sqrt(np.maximum(np.linalg.norm(c, axis=1), 1e-300) / np.maximum(area2, 1e-300))
    r = np.einsum("ti,tji->tj", n, D) - s[:, None] * n
    T[:] = D - r[:, :, None] * n[:, None, :]
    e[:] = a * np.einsum("tj,tj->t", r, r)
    flipped[:] = np.einsum("ti,ti->t", c, n) < 0.0


def _np_vertex_terms(X, step1, B, lag, rhs_fixed, rhs, e):
    rhs[:] = rhs_fixed + np.einsum("kij,kj->ki", lag, X)
    d = X - step1
    e[:] = np.einsum("ki,kij,kj->k", d, B, d)


def _np_scatter_shape(F, G, T, rhs):
    contrib = np.einsum("tcj,tji->tci", G, T)  # (m, 3 corners, 3)
    for i in range(3):
        rhs[:, i] += np.bincount(F.ravel(), weights=contrib[:, :, i].ravel(), minlength=rhs.shape[0])


def _np_fourth_vertices(X, F, T, ag4, k34, k44, x4):
    x4[:] = (np.einsum("tji,tj->ti", T, ag4) - np.einsum("ta,tai->ti", k34, X[F])) / k44[:, None]


if not available():
    local_step, vertex_terms, scatter_shape, fourth_vertices = (_np_local_step, _np_vertex_terms, _np_scatter_shape,
                                                                _np_fourth_vertices)
