"""Rotations of many 3x3 matrices at once (the ARAP local step)."""

from __future__ import annotations

import numpy as np


def _newton_polar(F, tol, max_iter):
    """Scaled Newton iteration R <- (g R + R^-T / g) / 2 (Higham 1986) on matrices with det > 0.

    Works on the nine entries as separate (m,) arrays: the cofactor matrix (= det * inverse transpose) is then
    a handful of elementwise products, much cheaper than generic batched linear algebra.
    """
    a = [F[:, i, j].copy() for i in range(3) for j in range(3)]
    for _ in range(max_iter):
        a00, a01, a02, a10, a11, a12, a20, a21, a22 = a
        c = [a11 * a22 - a12 * a21, a12 * a20 - a10 * a22, a10 * a21 - a11 * a20,
             a02 * a21 - a01 * a22, a00 * a22 - a02 * a20, a01 * a20 - a00 * a21,
             a01 * a12 - a02 * a11, a02 * a10 - a00 * a12, a00 * a11 - a01 * a10]
        det = a00 * c[0] + a01 * c[1] + a02 * c[2]
        norm_a = sum(x * x for x in a)
        norm_c = sum(x * x for x in c)
        # gamma = sqrt(|X^-1|_F / |X|_F) with |X^-1|_F = |cof X|_F / det
        g = np.sqrt(np.sqrt(norm_c) / (np.abs(det) * np.sqrt(norm_a)))
        ga, gc = 0.5 * g, 0.5 / (g * det)
        new = [ga * x + gc * y for x, y in zip(a, c)]
        delta = max(float(np.abs(x - y).max()) for x, y in zip(new, a)) if a00.size else 0.0
        a = new
        if delta < tol:
            break
    return np.stack(a, axis=1).reshape(-1, 3, 3)


def polar_rotations(F, tol=1e-9, max_iter=30, guess=None):
    """Rotation factor R of the polar decomposition F = R S for each of ``F (m, 3, 3)``.

    Matrices with det > 0 use a scaled Newton iteration, which needs only cofactors and converges
    quadratically; the rest (inverted or degenerate tets) use an SVD with the sign of the smallest singular
    direction flipped, so every result is a proper rotation (det = +1).
    ``guess (m, 3, 3)``, rotations close to the answer (the previous ARAP iteration's), makes the iteration
    start from ``guess^T F``, which is near the identity, so it converges in two or three steps.

    Returns
    -------
    R : (m, 3, 3) float64
    """
    F = np.asarray(F, dtype=np.float64)
    if guess is not None:
        return np.matmul(guess, polar_rotations(np.matmul(guess.transpose(0, 2, 1), F), tol, max_iter))
    det = (F[:, 0, 0] * (F[:, 1, 1] * F[:, 2, 2] - F[:, 1, 2] * F[:, 2, 1])
           - F[:, 0, 1] * (F[:, 1, 0] * F[:, 2, 2] - F[:, 1, 2] * F[:, 2, 0])
           + F[:, 0, 2] * (F[:, 1, 0] * F[:, 2, 1] - F[:, 1, 1] * F[:, 2, 0]))
    scale = np.abs(F).reshape(-1, 9).max(axis=1)
    good = det > 1e-12 * scale ** 3
    R = np.empty_like(F)
    idx = np.flatnonzero(good)
    if idx.size == F.shape[0]:
        return _newton_polar(F, tol, max_iter)
    R[idx] = _newton_polar(F[idx], tol, max_iter)
    bad = np.flatnonzero(~good)
    if bad.size:
        U, _, Vt = np.linalg.svd(F[bad])
        D = np.ones((bad.size, 3))
        D[:, 2] = np.where(np.linalg.det(U @ Vt) < 0, -1.0, 1.0)
        R[bad] = (U * D[:, None, :]) @ Vt
    return R
