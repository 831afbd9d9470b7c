"""Checks shared by the pipelines: one place that says clearly what is wrong with an input."""

from __future__ import annotations

import numpy as np

from ..errors import TopologyError


def same_topology(a, b):
    """None when meshes ``a`` and ``b`` share vertex count and faces, else a sentence saying what differs."""
    if a.n_vertices != b.n_vertices:
        return f"{a.n_vertices} vertices against {b.n_vertices}"
    if a.n_faces != b.n_faces:
        return f"{a.n_faces} faces against {b.n_faces}"
    if not np.array_equal(a.face_sizes, b.face_sizes):
        i = int(np.flatnonzero(a.face_sizes != b.face_sizes)[0])
        return f"face {i} has {a.face_sizes[i]} corners against {b.face_sizes[i]}"
    if not np.array_equal(a.face_vertices, b.face_vertices):
        c = int(np.flatnonzero(a.face_vertices != b.face_vertices)[0])
        i = int(np.searchsorted(a.face_offsets, c, side="right") - 1)
        return f"face {i} uses vertices {a.polygons()[i].tolist()} against {b.polygons()[i].tolist()}"
    return None


def check_same_topology(a, b, name_a="source", name_b="target", hint=""):
    """TopologyError when ``a`` and ``b`` differ, naming both and what differs.

    >>> import numpy as np
    >>> from dresser.model import Mesh
    >>> t = Mesh.from_triangles(np.eye(3), [[0, 1, 2]])
    >>> check_same_topology(t, t)
    """
    diff = same_topology(a, b)
    if diff is not None:
        msg = f"{name_b} and {name_a} differ in topology: {diff}"
        raise TopologyError(msg + (f"; {hint}" if hint else ""))
