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
    loops = hole_loops(mesh, max_loop)
    V, F = fill_with(mesh.V, mesh.F, loops)
    return V, F, len(loops)


def hole_loops(mesh, max_loop=None):
    """The boundary loops :func:`fill_holes` closes (3 to ``max_loop`` vertices)."""
    return [loop for loop in boundary_loops(mesh)
            if loop.size >= 3 and (max_loop is None or loop.size <= max_loop)]


def fill_with(V, F, loops):
    """Close ``loops`` of the triangles ``F`` over ``V`` with centroid fans (see :func:`fill_holes`); cheap to redo
    for new positions of the same topology."""
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    new_v, new_f = [V], [F]
    count = V.shape[0]
    for loop in loops:
        new_v.append(V[loop].mean(axis=0)[None])
        a = loop
        b = np.roll(loop, -1)
        # boundary side a->b lies on an existing face; the filling face uses b->a
        new_f.append(np.stack([b, a, np.full(loop.size, count, np.int64)], axis=1))
        count += 1
    return np.concatenate(new_v), np.concatenate(new_f).astype(np.int64)
