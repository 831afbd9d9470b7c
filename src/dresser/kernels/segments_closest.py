"""Kernel of the garment's step 1 (:func:`dresser.garment.scaling._closest_on_segments`): the closest point of a
set of segments (the skeleton's reference bones) to every garment vertex, all pairs in one pass."""

from __future__ import annotations

import numpy as np

from . import available, njit


@njit
def closest_on_segments(P, A, B, index, param, point):
    """For every point P[k]: the segment i (``index``), the parameter t in [0, 1] (``param``) and the point
    A_i + t (B_i - A_i) (``point``) nearest to it; the first segment wins a tie."""
    r = A.shape[0]
    AB = np.empty((r, 3))
    L2 = np.empty(r)
    AA = np.empty(r)
    for i in range(r):
        for d in range(3):
            AB[i, d] = B[i, d] - A[i, d]
        L2[i] = max(AB[i, 0] * AB[i, 0] + AB[i, 1] * AB[i, 1] + AB[i, 2] * AB[i, 2], 1e-300)
        AA[i] = A[i, 0] * AB[i, 0] + A[i, 1] * AB[i, 1] + A[i, 2] * AB[i, 2]
    for k in range(P.shape[0]):
        q0, q1, q2 = P[k, 0], P[k, 1], P[k, 2]
        best, bi, bt = np.inf, 0, 0.0
        for i in range(r):
            t = (q0 * AB[i, 0] + q1 * AB[i, 1] + q2 * AB[i, 2] - AA[i]) / L2[i]
            t = min(max(t, 0.0), 1.0)
            e0 = A[i, 0] + t * AB[i, 0] - q0
            e1 = A[i, 1] + t * AB[i, 1] - q1
            e2 = A[i, 2] + t * AB[i, 2] - q2
            dist = e0 * e0 + e1 * e1 + e2 * e2
            if dist < best:
                best, bi, bt = dist, i, t
        index[k] = bi
        param[k] = bt
        for d in range(3):
            point[k, d] = A[bi, d] + bt * AB[bi, d]


def _np_closest_on_segments(P, A, B, index, param, point):
    AB = B - A
    L2 = np.maximum((AB * AB).sum(axis=1), 1e-300)
    for chunk in np.array_split(np.arange(P.shape[0]), max(1, P.shape[0] // 4096)):
        Q = P[chunk]
        t = np.clip((Q @ AB.T - (A * AB).sum(axis=1)[None, :]) / L2[None, :], 0.0, 1.0)
        d = ((A[None] + t[:, :, None] * AB[None] - Q[:, None, :]) ** 2).sum(axis=2)
        i = np.argmin(d, axis=1)
        index[chunk] = i
        param[chunk] = t[np.arange(chunk.size), i]
    point[:] = A[index] + param[:, None] * AB[index]


if not available():
    closest_on_segments = _np_closest_on_segments
