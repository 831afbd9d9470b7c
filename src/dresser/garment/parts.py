"""Small parts that ride rigidly on the panel they sit on: buttons, buckles, badges, pockets modelled as pieces.

A buckle is a few dozen vertices folded into a small, stiff shape; deformed like cloth (its own step-1 rays, the
shape energy over a handful of triangles, contacts with the strap it sits on) it crumples. A small part is a
connected piece of the garment whose area is a small share of the garment's and that lies on another piece (its
host): most of its vertices are within ``reach`` of the host's surface. At bind time every vertex of the part keeps
its closest host point (triangle + barycentric coordinates); on a target the part moves by the rigid motion that
best carries those host points from the source to the target (Kabsch, least squares), so its shape, thickness and
its relation to the host are kept exactly up to how much the host patch under it bends.
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np

from ..geometry.normals import face_normals
from ..geometry.rigid_fit import rigid_fit


@dataclass(frozen=True, eq=False)
class RigidParts:
    """``pieces``: tuple of (vertices (v,) int64, host triangles (v,) int64, host barycentric (v, 3)) per part,
    host triangles indexing the garment's triangles; ``vertex_mask (k,)`` marks every vertex of a part."""

    pieces: tuple
    vertex_mask: np.ndarray

    @property
    def count(self):
        return len(self.pieces)

    def place(self, V_source, V_target, F):
        """Garment positions with every part moved rigidly with its host: ``V_target`` (k, 3) copied, parts
        replaced."""
        out = np.array(V_target, np.float64, copy=True)
        for verts, tri, bary in self.pieces:
            # host points and, one part-size above each, the point along the host triangle's normal: the normals
            # fix the rotation even where the host points are nearly collinear (a narrow strap)
            size = float(np.linalg.norm(np.ptp(V_source[verts], axis=0))) or 1.0
            a = np.einsum("vk,vkd->vd", bary, V_source[F[tri]])
            b = np.einsum("vk,vkd->vd", bary, V_target[F[tri]])
            a = np.vstack([a, a + size * face_normals(V_source, F[tri])])
            b = np.vstack([b, b + size * face_normals(V_target, F[tri])])
            R, t = rigid_fit(a, b)
            out[verts] = V_source[verts] @ R.T + t
        return out


def _crossings_of(verts, V, F):
    """Edge-triangle crossings of the part with vertices ``verts`` with the rest of the garment at ``V``."""
    from ..geometry.intersections import mesh_crossings

    mine = np.zeros(V.shape[0], bool)
    mine[verts] = True
    return mesh_crossings(V, F, subset=np.flatnonzero(mine[F].any(axis=1)), compiled=True).count


def crossings_per_part(parts, V, F):
    """(parts,) edge-triangle crossings of each part with the rest of the garment at ``V``."""
    return np.array([_crossings_of(verts, V, F) for verts, _, _ in parts.pieces], np.int64)


def seat(parts, V_source, V, F, source_counts, step, max_lift):
    """Lift every part that crosses its host more than in the source off the host, along the host's mean normal on
    the part's side, by ``step`` at a time up to ``max_lift`` (a buckle on a strap that bent under it): the first
    lift that brings its crossings back to the source's count, else the one with the fewest. Returns V (copied)
    and the lifts (parts,)."""
    V = np.array(V, np.float64, copy=True)
    now = crossings_per_part(parts, V, F)
    lifts = np.zeros(parts.count)
    for i, (verts, tri, bary) in enumerate(parts.pieces):
        if now[i] <= source_counts[i]:
            continue
        n0 = face_normals(V_source, F[tri]).mean(axis=0)
        host0 = np.einsum("vk,vkd->vd", bary, V_source[F[tri]])
        side = np.sign(np.dot(V_source[verts].mean(axis=0) - host0.mean(axis=0), n0)) or 1.0
        n = face_normals(V, F[tri]).mean(axis=0)
        n = side * n / (np.linalg.norm(n) or 1.0)
        base = V[verts].copy()
        best, best_count = 0.0, now[i]
        for lift in np.arange(step, max_lift + 0.5 * step, step):
            V[verts] = base + lift * n
            c = _crossings_of(verts, V, F)
            if c < best_count:
                best, best_count = lift, c
            if c <= source_counts[i]:
                break
        V[verts] = base + best * n
        lifts[i] = best
    return V, lifts


def find_rigid_parts(V, F, piece, *, reach, max_share=0.05, min_on_host=0.5, owner=None, skip=None):
    """Small parts of a garment (see the module docstring).

    Parameters
    ----------
    V (k, 3), F (m, 3): the garment's vertices and triangles; piece (k,): connected piece of every vertex.
    reach : float
        How close to its host a part's vertex must be to count as sitting on it (body units).
    max_share : float
        Largest share of the garment's area a part may have.
    min_on_host : float
        Share of the part's vertices that must lie within ``reach`` of the host.
    owner : (k,) int64, optional
        Garment of every vertex (an outfit): a part's host is a piece of its own garment, and its share is of that
        garment's area.
    skip : (k,) bool, optional
        Vertices that move otherwise (rigid pieces, :mod:`.rigid`): never a part, never a host.
    """
    k = V.shape[0]
    mask = np.zeros(k, bool)
    face_piece = piece[F[:, 0]]
    n_pieces = int(piece.max()) + 1 if piece.size else 0
    if n_pieces < 2:
        return RigidParts((), mask)
    area = 0.5 * np.linalg.norm(np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]), axis=1)
    piece_area = np.bincount(face_piece, weights=area, minlength=n_pieces)
    owner = np.zeros(k, np.int64) if owner is None else np.asarray(owner, np.int64)
    skip = np.zeros(k, bool) if skip is None else np.asarray(skip, bool)
    piece_owner = np.zeros(n_pieces, np.int64)
    piece_owner[piece[piece >= 0]] = owner[piece >= 0]
    owner_area = np.bincount(piece_owner, weights=piece_area)
    face_free = ~skip[F].any(axis=1)
    parts = []
    for p in np.flatnonzero((piece_area > 0) & (piece_area <= max_share * owner_area[piece_owner])):
        verts = np.flatnonzero(piece == p)
        if skip[verts].any():
            continue
        others = np.flatnonzero((face_piece != p) & (piece_owner[face_piece] == piece_owner[p]) & face_free)
        if others.size == 0:
            continue
        d2, tri, C = igl.point_mesh_squared_distance(np.ascontiguousarray(V[verts]), V, F[others])
        near = np.sqrt(d2) <= reach
        if near.mean() < min_on_host:
            continue
        tri = others[tri.astype(np.int64)]
        # the host is the piece most of the near vertices sit on; every vertex of the part follows that piece
        host = np.bincount(face_piece[tri[near]]).argmax()
        host_faces = np.flatnonzero((face_piece == host) & face_free)
        _, tri, C = igl.point_mesh_squared_distance(np.ascontiguousarray(V[verts]), V, F[host_faces])
        tri = host_faces[tri.astype(np.int64)]
        P = V[F[tri]]
        bary = igl.barycentric_coordinates(np.ascontiguousarray(C), *(np.ascontiguousarray(P[:, j]) for j in range(3)))
        parts.append((verts, tri, bary))
        mask[verts] = True
    return RigidParts(tuple(parts), mask)
