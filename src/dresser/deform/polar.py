"""Rotations of many 3x3 matrices at once (the ARAP local step).

Matrices are handled as nine rows of entries, ``(9, m)`` with row ``3 i + j`` = entry (i, j): the scaled Newton
iteration then needs only elementwise products on whole rows, processed in blocks that stay in the CPU cache and
run side by side on the shared pool (:mod:`dresser.parallel`).
"""

from __future__ import annotations

import numpy as np

from ..parallel import for_blocks

# cofactor (i, j) = a[_C1] a[_C2] - a[_C3] a[_C4], entries numbered row-major
_C1 = np.array([4, 5, 3, 2, 0, 1, 1, 2, 0])
_C2 = np.array([8, 6, 7, 7, 8, 6, 5, 3, 4])
_C3 = np.array([5, 3, 4, 1, 2, 0, 2, 0, 1])
_C4 = np.array([7, 8, 6, 8, 6, 7, 4, 5, 3])
_BLOCK = 8192


def _newton_polar(A, tol, max_iter):
    """Scaled Newton iteration X <- (g X + X^-T / g) / 2 (Higham 1986) on a block ``A (9, b)`` of matrices with
    det > 0. X^-T = cof(X) / det(X), and g = sqrt(|X^-1|_F / |X|_F) removes the scale in the first steps."""
    for k in range(max_iter):
        C = A[_C1] * A[_C2]
        C -= A[_C3] * A[_C4]
        det = np.einsum("in,in->n", A[:3], C[:3])
        na = np.einsum("in,in->n", A, A)
        nc = np.einsum("in,in->n", C, C)
        g = np.sqrt(np.sqrt(nc / na) / np.abs(det))
        new = A * (0.5 * g)
        C *= 0.5 / (g * det)
        new += C
        delta = float(np.abs(new - A).max()) if k else np.inf  # the first step mostly removes the scale
        A = new
        if delta < tol:
            break
    return A


def det9(A):
    """(m,) determinants of the matrices ``A (9, m)`` (rows = entries, row-major)."""
    return (A[0] * (A[4] * A[8] - A[5] * A[7]) - A[1] * (A[3] * A[8] - A[5] * A[6])
            + A[2] * (A[3] * A[7] - A[4] * A[6]))


def polar_rotations9(A, tol=1e-6, max_iter=30):
    """Rotation factors of the polar decompositions of the matrices ``A (9, m)`` (rows = entries, row-major).

    Matrices with det > 0 use the scaled Newton iteration, which converges quadratically; the rest (inverted or
    degenerate tets) use an SVD with the sign of the smallest singular direction flipped, so every result is a
    proper rotation (det = +1). The iteration stops when a step changes no entry by more than ``tol``; convergence is
    quadratic there, so the result is accurate to about ``tol ** 2``. Returns ``(9, m)`` float64.
    """
    A = np.asarray(A, dtype=np.float64)
    det = det9(A)
    scale = np.abs(A).max(axis=0)
    good = det > 1e-12 * scale ** 3
    bad = np.flatnonzero(~good)
    F_bad = A[:, bad].T.reshape(-1, 3, 3)
    if bad.size:  # the iteration runs on contiguous blocks; inverted matrices take the identity there
        A = A.copy()
        A[:, bad] = np.eye(3).reshape(9, 1)
    R = np.empty_like(A)

    def block(b):
        R[:, b:b + _BLOCK] = _newton_polar(A[:, b:b + _BLOCK], tol, max_iter)

    for_blocks(block, range(0, A.shape[1], _BLOCK))  # blocks side by side on the cores
    if bad.size:
        U, _, Vt = np.linalg.svd(F_bad)
        D = np.ones((bad.size, 3))
        D[:, 2] = np.where(np.linalg.det(U @ Vt) < 0, -1.0, 1.0)
        R[:, bad] = ((U * D[:, None, :]) @ Vt).reshape(-1, 9).T
    return R


def polar_rotations(F, tol=1e-6, max_iter=30):
    """Rotation factor R of the polar decomposition F = R S for each of ``F (m, 3, 3)``; see
    :func:`polar_rotations9`. Returns ``(m, 3, 3)`` float64."""
    F = np.asarray(F, dtype=np.float64)
    return np.ascontiguousarray(polar_rotations9(F.reshape(-1, 9).T, tol, max_iter).T).reshape(-1, 3, 3)
