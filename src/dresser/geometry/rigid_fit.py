"""Least-squares rigid and similarity fits of corresponding point sets (Kabsch 1976, Umeyama 1991).

Both take the rotation from the SVD of the cross-covariance and flip its last singular direction where the SVD
gives a reflection, so the result is always a proper rotation (det +1).
"""

from __future__ import annotations

import numpy as np


def rigid_fit(A, B):
    """Rotation and translation minimizing ``sum |R a + t - b|^2`` over the rows of ``A, B (m, 3) float64``.

    Returns
    -------
    R : (3, 3) float64 rotation
    t : (3,) float64
    """
    ca, cb = A.mean(axis=0), B.mean(axis=0)
    R, _, _ = _rotation((A - ca).T @ (B - cb))
    return R, cb - R @ ca


def similarity_fit(A, B, w=None):
    """Scale, rotation and translation minimizing ``sum w |s R a + t - b|^2`` over the rows of ``A, B (m, 3)``.

    ``w (m,)``: nonnegative weights (normalized here); None weighs every pair alike. The two are separate
    arithmetics (means and the covariance over m, against normalized weights), equal to rounding for equal
    weights: callers that must reproduce earlier results bit for bit keep the form they used.

    Returns
    -------
    s : float (1.0 when ``A``'s points all coincide and ``w`` is None)
    R : (3, 3) float64 rotation
    t : (3,) float64
    """
    if w is None:
        ca, cb = A.mean(axis=0), B.mean(axis=0)
        A0, B0 = A - ca, B - cb
        R, S, D = _rotation(A0.T @ B0 / A.shape[0])
        var = (A0 * A0).sum() / A.shape[0]
        s = float((S * np.diag(D)).sum() / var) if var > 0 else 1.0
        return s, R, cb - s * R @ ca
    w = w / w.sum()
    ca, cb = w @ A, w @ B
    A0, B0 = A - ca, B - cb
    C = (B0 * w[:, None]).T @ A0  # the covariance as b a^T: R = U D V^T directly
    U, S, Vt = np.linalg.svd(C)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))])
    R = U @ D @ Vt
    var = (w * (A0 ** 2).sum(axis=1)).sum()
    s = float((S * np.diag(D)).sum() / max(var, 1e-300))
    return s, R, cb - s * R @ ca


def scale_fit(A, B, w=None):
    """Scale and translation (no rotation) minimizing ``sum w |s a + t - b|^2`` over the rows of ``A, B (m, 3)``:
    (s, t); ``w (m,)`` nonnegative weights, None weighs every pair alike."""
    w = np.full(A.shape[0], 1.0 / A.shape[0]) if w is None else w / w.sum()
    ca, cb = w @ A, w @ B
    A0, B0 = A - ca, B - cb
    var = float((w * (A0 * A0).sum(axis=1)).sum())
    s = float((w * (A0 * B0).sum(axis=1)).sum() / var) if var > 0 else 1.0
    return s, cb - s * ca


def _rotation(H):
    """The proper rotation R maximizing trace(R H) for the covariance ``H = sum a b^T (3, 3)``, the singular values
    of ``H`` and the sign matrix ``D`` that makes R proper: (R, S (3,), D (3, 3))."""
    U, S, Vt = np.linalg.svd(H)
    D = np.diag([1.0, 1.0, np.sign(np.linalg.det(Vt.T @ U.T)) or 1.0])
    return Vt.T @ D @ U.T, S, D
