"""A head's skin as a queryable surface: inside tests robust to holes, closest points, normals.

The skin is the faces of one OBJ group (``group=``) or, by default, the largest connected piece. Inside tests
use the generalized winding number (Jacobson et al. 2013, via libigl's fast approximation) of the skin with
its holes closed by centroid fans, so the neck cut, eyes and mouth do not leak. Because heads of the same
topology share faces, a target skin is the source skin's faces over the target's vertices.
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np

from ..errors import ValidationError
from ..model import Mesh
from .fill_holes import fill_holes
from .topology import connected_pieces


def triangle_frames(V, F, tri, N):
    """(q, 3, 3) orthonormal frames (first edge, in-plane perpendicular, normal ``N (q, 3)``) of triangles ``tri``.

    Offsets stored in such a frame follow the triangle through any similarity of the surface.
    """
    e1 = V[F[tri, 1]] - V[F[tri, 0]]
    e1 = e1 / np.linalg.norm(e1, axis=1, keepdims=True)
    return np.stack([e1, np.cross(N, e1), N], axis=1)


def skin_face_mask(mesh, group=None):
    """(m,) bool mask of the polygons that make the skin of ``mesh``.

    ``group`` is one OBJ group name, several (a list, or names separated by commas: a skin split over groups),
    or None for the largest connected piece.
    """
    if group is not None:
        names = [g.strip() for g in group.split(",")] if isinstance(group, str) else list(group)
        mask = np.zeros(mesh.n_faces, bool)
        for name in names:
            part = mesh.face_mask(name)
            if not part.any():
                raise ValidationError(f"group {name!r} has no faces")
            mask |= part
        return mask
    n, labels = connected_pieces(mesh)
    if n == 0:
        raise ValidationError("mesh has no faces")
    return labels[mesh.face_vertices[mesh.face_offsets[:-1]]] == 0


@dataclass(frozen=True, eq=False)
class Surface:
    """Skin triangles ``F (f, 3)`` over vertices ``V (n, 3)`` (indices into the whole head), hole-filled copy
    ``Vc, Fc`` for inside tests, and per-triangle unit normals ``N (f, 3)``."""

    V: np.ndarray
    F: np.ndarray
    Vc: np.ndarray
    Fc: np.ndarray
    N: np.ndarray

    @classmethod
    def from_mesh(cls, mesh, group=None, mask=None):
        if mask is None:
            mask = skin_face_mask(mesh, group)
        tri = np.flatnonzero(mask[mesh.triangle_face])
        return cls.build(mesh.V, mesh.F[tri])

    @classmethod
    def build(cls, V, F):
        V = np.ascontiguousarray(V, np.float64)
        F = np.ascontiguousarray(F, np.int64)
        Vc, Fc, _ = fill_holes(Mesh.from_triangles(V, F))
        N = igl.per_face_normals(V, F, np.zeros(0))
        return cls(V, F, np.ascontiguousarray(Vc), np.ascontiguousarray(Fc), N)

    def with_positions(self, V):
        """The same skin over new vertex positions (a head of the same topology)."""
        return Surface.build(V, self.F)

    @property
    def diagonal(self):
        used = self.V[np.unique(self.F)]
        return float(np.linalg.norm(np.ptp(used, axis=0)))

    def winding(self, Q):
        """(q,) generalized winding numbers of points ``Q (q, 3)`` (about 1 inside, 0 outside)."""
        Q = np.ascontiguousarray(Q, np.float64).reshape(-1, 3)
        if Q.shape[0] == 0:
            return np.zeros(0)
        return igl.fast_winding_number(self.Vc, self.Fc, Q)

    def inside(self, Q):
        return self.winding(Q) >= 0.5

    def closest(self, Q):
        """Closest skin points: (distance (q,), triangle (q,), point (q, 3), barycentric (q, 3))."""
        Q = np.ascontiguousarray(Q, np.float64).reshape(-1, 3)
        if Q.shape[0] == 0:
            return np.zeros(0), np.zeros(0, np.int64), np.zeros((0, 3)), np.zeros((0, 3))
        d2, tri, C = igl.point_mesh_squared_distance(Q, self.V, self.F)
        A, B, Cc = (np.ascontiguousarray(self.V[self.F[tri, k]]) for k in range(3))
        bary = igl.barycentric_coordinates(np.ascontiguousarray(C), A, B, Cc)
        return np.sqrt(d2), tri.astype(np.int64), C, bary

    def frames(self, tri):
        """(q, 3, 3) :func:`triangle_frames` of skin triangles ``tri``."""
        return triangle_frames(self.V, self.F, tri, self.N[tri])

    def at(self, tri, bary):
        """Points (q, 3) at triangle ``tri`` and barycentric coordinates ``bary`` (a stored surface location)."""
        P = self.V[self.F[tri]]
        return np.einsum("qk,qkd->qd", bary, P)
