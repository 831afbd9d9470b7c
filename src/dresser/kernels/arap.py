"""Kernels of the hair cage's ARAP local step (:meth:`dresser.deform.ArapSolver.solve`).

The numpy form runs the local step as whole-array passes over the cage's tets (gradients through a sparse product,
the scaled Newton polar iteration on nine rows, the energy, the right-hand side through a second sparse product).
Here one pass per tet computes its deformation gradient, its rotation (the same scaled Newton iteration, stopped
per matrix instead of per block; an SVD for inverted or degenerate tets) and its energy term, over fixed ranges of
tets side by side on the cores; a serial pass scatters the right-hand side in tet order (deterministic).
"""

from __future__ import annotations

import numpy as np

from . import available, njit


@njit
def local_rotations(X, T, G, vol, s, tol, max_iter, lo, hi, R9, e_t):
    """For tets lo..hi-1: R9[:, t] = the rotation of F_t (rows = entries, row-major), e_t[t] = vol_t |F_t - s R_t|^2.

    F_t[i, j] = sum_a X[T[t, a], i] G[t, a, j]."""
    F = np.empty(9)
    A = np.empty(9)
    C = np.empty(9)
    for t in range(lo, hi):
        for i in range(3):
            for j in range(3):
                acc = 0.0
                for a in range(4):
                    acc += X[T[t, a], i] * G[t, a, j]
                F[3 * i + j] = acc
        det = (F[0] * (F[4] * F[8] - F[5] * F[7]) - F[1] * (F[3] * F[8] - F[5] * F[6])
               + F[2] * (F[3] * F[7] - F[4] * F[6]))
        scale = 0.0
        for q in range(9):
            scale = max(scale, abs(F[q]))
        if det > 1e-12 * scale ** 3:
            for q in range(9):
                A[q] = F[q]
            for k in range(max_iter):
                # cofactors: X^-T = cof(X) / det(X)
                C[0] = A[4] * A[8] - A[5] * A[7]
                C[1] = A[5] * A[6] - A[3] * A[8]
                C[2] = A[3] * A[7] - A[4] * A[6]
                C[3] = A[2] * A[7] - A[1] * A[8]
                C[4] = A[0] * A[8] - A[2] * A[6]
                C[5] = A[1] * A[6] - A[0] * A[7]
                C[6] = A[1] * A[5] - A[2] * A[4]
                C[7] = A[2] * A[3] - A[0] * A[5]
                C[8] = A[0] * A[4] - A[1] * A[3]
                d = A[0] * C[0] + A[1] * C[1] + A[2] * C[2]
                na = 0.0
                nc = 0.0
                for q in range(9):
                    na += A[q] * A[q]
                    nc += C[q] * C[q]
                g = np.sqrt(np.sqrt(nc / na) / abs(d))
                delta = 0.0
                for q in range(9):
                    new = A[q] * (0.5 * g) + C[q] * (0.5 / (g * d))
                    delta = max(delta, abs(new - A[q]))
                    A[q] = new
                if k > 0 and delta < tol:  # the first step mostly removes the scale
                    break
            for q in range(9):
                R9[q, t] = A[q]
        else:  # inverted or degenerate: the closest proper rotation, through the SVD
            M = F.reshape(3, 3).copy()
            U, _, Vt = np.linalg.svd(M)
            Rm = U @ Vt
            dr = (Rm[0, 0] * (Rm[1, 1] * Rm[2, 2] - Rm[1, 2] * Rm[2, 1])
                  - Rm[0, 1] * (Rm[1, 0] * Rm[2, 2] - Rm[1, 2] * Rm[2, 0])
                  + Rm[0, 2] * (Rm[1, 0] * Rm[2, 1] - Rm[1, 1] * Rm[2, 0]))
            if dr < 0:
                for i in range(3):
                    U[i, 2] = -U[i, 2]
                Rm = U @ Vt
            for i in range(3):
                for j in range(3):
                    R9[3 * i + j, t] = Rm[i, j]
        e = 0.0
        for q in range(9):
            r = F[q] - s * R9[q, t]
            e += r * r
        e_t[t] = vol[t] * e


@njit
def scatter_rhs(T, G, vol, s, R9, rhs):
    """rhs[v, i] = s sum over tets t and corners a with T[t, a] = v of vol_t sum_j G[t, a, j] R_t[i, j]."""
    rhs[:] = 0.0
    for t in range(T.shape[0]):
        w = s * vol[t]
        for a in range(4):
            v = T[t, a]
            for i in range(3):
                acc = 0.0
                for j in range(3):
                    acc += G[t, a, j] * R9[3 * i + j, t]
                rhs[v, i] += w * acc


BLOCK = 16384


def local_step(solver, X, s, tol=1e-6, max_iter=30):
    """(R9 (9, t), energy) of positions ``X`` for an :class:`~dresser.deform.ArapSolver`: fixed blocks of tets on
    the shared pool (the blocks do not depend on the machine, so neither do the results)."""
    from ..parallel import for_blocks

    T, G, vol = solver.T, solver.G, solver.vol
    t = T.shape[0]
    X = np.ascontiguousarray(X, np.float64)
    R9 = np.empty((9, t))
    e_t = np.empty(t)
    for_blocks(lambda lo: local_rotations(X, T, G, vol, float(s), tol, max_iter, lo, min(lo + BLOCK, t), R9, e_t),
               range(0, t, BLOCK))
    return R9, float(e_t.sum())


def rhs(solver, R9, s):
    out = np.empty((solver.X0.shape[0], 3))
    scatter_rhs(solver.T, solver.G, solver.vol, float(s), R9, out)
    return out


if not available():
    local_step = None  # ArapSolver keeps its numpy local step
