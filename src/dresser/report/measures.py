"""Per-element measures the pages colour and plot: angles between rows, per-vertex means, signed clearance."""

from __future__ import annotations

import numpy as np


def angles(A, B):
    """Angles in degrees between the rows of ``A`` and ``B`` (zero-length rows give 0)."""
    na, nb = np.linalg.norm(A, axis=1), np.linalg.norm(B, axis=1)
    ok = (na > 0) & (nb > 0)
    c = np.ones(A.shape[0])
    c[ok] = (A[ok] * B[ok]).sum(axis=1) / (na[ok] * nb[ok])
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def per_vertex_mean(n, index, values):
    """Mean over the elements (rows of ``index``) touching each vertex of per-element ``values``."""
    idx = np.asarray(index)
    w = np.repeat(np.asarray(values, np.float64), idx.shape[1])
    s = np.bincount(idx.ravel(), weights=w, minlength=n)
    c = np.bincount(idx.ravel(), minlength=n)
    return np.where(c > 0, s / np.maximum(c, 1), 0.0)


def signed_clearance(surface, Q):
    """Distance of ``Q (q, 3)`` to ``surface`` (:class:`~dresser.geometry.surface.Surface`), negative inside it."""
    d = surface.closest(Q)[0]
    d[surface.inside(Q)] *= -1.0
    return d
