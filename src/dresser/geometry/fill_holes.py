"""Close boundary loops so inside/outside tests (winding numbers, ray parity) see a closed surface."""

from __future__ import annotations

import numpy as np

from .topology import boundary_loops


def fill_holes(mesh, max_loop=None):
    """Triangulate the mesh and close each boundary loop with a fan around the loop's centroid.

    The original vertices keep their indices; one centroid vertex per filled loop is appended.
    Fan triangles run opposite to the boundary sides, so a consistently oriented open mesh becomes
    a consistently oriented closed one.

    Parameters
    ----------
    mesh : Mesh
    max_loop : int, optional
        Leave loops longer than this open (e.g. a garment's hem that is not a hole).

    Returns
    -------
    V : (n + h, 3) float64
    F : (f + added, 3) int64
    filled : int
        Number of loops closed.
    """
    V = np.asarray(mesh.V, dtype=np.float64)
    F = np.asarray(mesh.F)
    new_v, new_f = [V], [F]
    count = V.shape[0]
    filled = 0
    for loop in boundary_loops(mesh):
        if loop.size < 3 or (max_loop is not None and loop.size > max_loop):
            continue
        centroid = V[loop].mean(axis=0)
        new_v.append(centroid[None])
        a = loop
        b = np.roll(loop, -1)
        # boundary side a->b lies on an existing face; the filling face uses b->a
        new_f.append(np.stack([b, a, np.full(loop.size, count, np.int64)], axis=1))
        count += 1
        filled += 1
    return np.concatenate(new_v), np.concatenate(new_f).astype(np.int64), filled
