"""Checks shared by the pipelines: one place that says clearly what is wrong with an input."""

from __future__ import annotations

import numpy as np

from ..errors import TopologyError, ValidationError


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


def check_solid(V, what):
    """ValidationError when the points ``V (n, 3)`` do not span a volume (all in one plane or on one line): a head
    or body of no thickness has no inside, so nothing can be kept out of it.

    >>> import numpy as np
    >>> check_solid(np.eye(3).tolist() + [[0, 0, 0]], "head")
    >>> check_solid([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], "head")
    Traceback (most recent call last):
    ...
    dresser.errors.ValidationError: head: all 4 vertices lie in one plane (thickness 0 for a size of 1.41): a head or body needs a volume
    """
    V = np.asarray(V, np.float64)
    if V.shape[0] < 4:
        raise ValidationError(f"{what}: {V.shape[0]} vertices cannot enclose a volume")
    s = np.linalg.svd(V - V.mean(axis=0), compute_uv=False)
    size = float(np.linalg.norm(np.ptp(V, axis=0)))
    if s[2] <= 1e-6 * s[0]:
        thick = float(np.ptp((V - V.mean(axis=0)) @ np.linalg.svd(V - V.mean(axis=0))[2][2]))
        where = "one plane" if s[1] > 1e-6 * s[0] else "one line"
        raise ValidationError(f"{what}: all {V.shape[0]} vertices lie in {where} (thickness {thick:.3g} for a size "
                              f"of {size:.3g}): a head or body needs a volume")


def check_not_collapsed(mesh, what, limit=0.1):
    """ValidationError when more than ``limit`` of the triangles of ``mesh`` have no area (vertices collapsed onto
    each other: a corrupt or degenerate export); a few such triangles are harmless and pass."""
    P = mesh.V[mesh.F]
    area2 = np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
    size = float(np.linalg.norm(np.ptp(mesh.V, axis=0)))
    zero = area2 <= 1e-12 * size * size
    if zero.mean() > limit:
        raise ValidationError(f"{what}: {int(zero.sum())} of its {zero.size} triangles ({100 * zero.mean():.0f} %) "
                              "have no area: collapsed vertices (a degenerate or corrupt mesh)")


def check_near(P, V, what_p, what_v):
    """ValidationError when the points ``P`` are not placed on the surface points ``V`` at all: their boxes lie
    farther apart than ``V``'s own size, or their sizes differ by a factor no asset has (hair and head, a garment
    and its body): a units mismatch (centimetres against metres) or a file from another scene."""
    P, V = np.asarray(P, np.float64), np.asarray(V, np.float64)
    from ..kernels.bounds import box

    (lo_p, hi_p), (lo_v, hi_v) = box(P), box(V)
    size_p, size_v = float(np.linalg.norm(hi_p - lo_p)), float(np.linalg.norm(hi_v - lo_v))
    gap = float(np.linalg.norm(np.maximum(0.0, np.maximum(lo_p - hi_v, lo_v - hi_p))))
    ratio = size_p / max(size_v, 1e-300)
    if gap > size_v or ratio > 20.0 or ratio < 0.01:
        hint = f"; sizes differ {ratio:.3g}x: other units?" if ratio > 5.0 or ratio < 0.2 else ""
        raise ValidationError(f"{what_p} ({size_p:.3g} across) is not placed on {what_v} ({size_v:.3g} across): "
                              f"their bounding boxes are {gap:.3g} apart{hint}")


def check_same_bones(source, target, name_source="the source skeleton", name_target="target skeleton"):
    """ValidationError when skeleton ``target`` does not have the bones of ``source`` in the same order, naming the
    first difference (garment transfer pairs bones by position)."""
    a, b = tuple(source.names), tuple(target.names)
    if a == b:
        return
    if len(a) != len(b):
        what = f"{len(b)} bones against the source's {len(a)}"
    else:
        i = next(i for i, (x, y) in enumerate(zip(b, a)) if x != y)
        what = f"bone {i} is {b[i]!r} where the source has {a[i]!r}"
    raise ValidationError(f"{name_target}: its bones differ from those of {name_source} ({what}); the rigs must "
                          "have the same bones in the same order")
