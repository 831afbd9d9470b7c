"""Step 1 of Brouet et al. 2012: proportional scaling of a garment from a source body to a target body.

For each garment vertex p_g: p_b is the closest point on the (clipped) reference bones, kept as bone + parameter;
p_m is the body surface point closest to the segment [p_b, p_g], kept as triangle + barycentric coordinates (not the
closest *vertex*: snapping neighbouring garment vertices to one body vertex sends them along one ray and tears the
garment); o = |p_g - p_m|. On the target: p_hat_g = p_hat_m + o * unit(p_hat_m - p_hat_b), with p_hat_b and p_hat_m the
same bone parameter and the same surface point on the target skeleton and body.

p_m is found by casting the segment from p_g towards p_b: where p_g is outside the body the segment crosses the
skin and the crossing nearest p_g is the closest surface point (distance 0). Garment vertices inside the source skin
(MakeHuman hides skin under clothes instead of avoiding it) get the closest surface point to p_g and an offset
equal to the margin: on the target they sit just outside the skin, as a tight region would.
"""

from __future__ import annotations

from dataclasses import dataclass

import igl
import numpy as np

from ..errors import ValidationError
from ..geometry import check_same_topology, mean_edge_length
from ..geometry.edges import polygons_of
from ..geometry.normals import face_normals
from ..geometry.surface import Surface, triangle_frames
from .reference import reference_bones


def _closest_on_segments(P, A, B):
    """For points P (k,3) and segments A,B (r,3): index (k,), parameter (k,), point (k,3) of the closest (compiled:
    every pair in one pass, :mod:`dresser.kernels.segments_closest`)."""
    from ..kernels.segments_closest import closest_on_segments

    P = np.ascontiguousarray(P, np.float64)
    index, param, point = np.zeros(P.shape[0], np.int64), np.zeros(P.shape[0]), np.zeros((P.shape[0], 3))
    if A.shape[0]:
        closest_on_segments(P, np.ascontiguousarray(A, np.float64), np.ascontiguousarray(B, np.float64), index,
                            param, point)
    return index, param, point


@dataclass(frozen=True, eq=False)
class ProportionalScaling:
    """The per-vertex references of a garment on its source body (bind once, apply to many bodies)."""

    body_F: np.ndarray
    refs: object
    ref_index: np.ndarray  # (k,) which reference bone
    ref_t: np.ndarray  # (k,) parameter along the clipped reference segment
    tri: np.ndarray  # (k,) body triangle of p_m
    bary: np.ndarray  # (k, 3)
    offset: np.ndarray  # (k,) o = |p_g - p_m| (the margin for vertices that start inside the skin)
    inside_source: np.ndarray  # (k,) bool
    off_ray: np.ndarray  # (k,) bool: the segment [p_b, p_g] does not cross the skin (p_m = closest point to p_g)
    frame_offset: np.ndarray  # (k, 3) for off-ray vertices: p_g - p_m in the frame of p_m's triangle
    source_body: object
    body: Surface  # the source body as a surface (all faces)

    def apply(self, target_body, target_skeleton, details=False):
        """(k, 3) step-1 positions p_hat_g on ``target_body`` / ``target_skeleton``.

        With ``details``, also the target surface points p_hat_m, bone directions d_b and offset directions d_q.
        """
        check_same_topology(self.source_body, target_body, "source body", "target body")
        seg = self.refs.segments(target_skeleton)
        a, b = seg[self.ref_index, 0], seg[self.ref_index, 1]
        p_b = a + self.ref_t[:, None] * (b - a)
        V = target_body.V
        p_m = np.einsum("kc,kcd->kd", self.bary, V[self.body_F[self.tri]])
        d = p_m - p_b
        n = np.linalg.norm(d, axis=1, keepdims=True)
        # a surface point on its bone (degenerate): fall back to the surface normal
        N = face_normals(V, self.body_F)[self.tri]
        u = np.where(n > 1e-12, d / np.maximum(n, 1e-300), N)
        P = p_m + self.offset[:, None] * u
        if self.off_ray.any():
            k = np.flatnonzero(self.off_ray)
            frame = triangle_frames(V, self.body_F, self.tri[k], N[k])
            P[k] = p_m[k] + np.einsum("kc,kcd->kd", self.frame_offset[k], frame)
        if not details:
            return P
        d_b = b - a
        d_b = d_b / np.maximum(np.linalg.norm(d_b, axis=1, keepdims=True), 1e-300)
        return P, p_m, d_b, u


def bind_garment_scaling(source_body, source_skeleton, garment_V, *, margin, skin_mask=None):
    """Compute step-1 references of garment vertices ``garment_V (k, 3)`` on the source body (on its polygons
    ``skin_mask``, all by default)."""
    garment_V = np.asarray(garment_V, np.float64)
    if len(source_skeleton.names) == 0:
        raise ValidationError("skeleton has no bones")
    if skin_mask is None:
        skin_mask = np.ones(source_body.n_faces, bool)
    body = Surface.from_mesh(source_body, mask=skin_mask)
    refs = reference_bones(source_skeleton, body, depth=0.5 * mean_edge_length(polygons_of(source_body, skin_mask)))
    seg = refs.segments(source_skeleton)
    idx, t, p_b = _closest_on_segments(garment_V, seg[:, 0], seg[:, 1])
    inside = body.inside(garment_V)
    tri = np.zeros(garment_V.shape[0], np.int64)
    hit_point = np.zeros_like(garment_V)
    out = np.flatnonzero(~inside)
    if out.size:
        tree = igl.AABB()
        tree.init(body.V, body.F)
        direction = p_b[out] - garment_V[out]
        f, tt, _ = tree.intersect_ray_first(body.V, body.F, np.ascontiguousarray(garment_V[out]),
                                            np.ascontiguousarray(direction))
        hit = (f >= 0) & (tt <= 1.0)
        tri[out[hit]] = f[hit]
        hit_point[out[hit]] = garment_V[out[hit]] + tt[hit, None] * direction[hit]
        miss = out[~hit]
    else:
        miss = out
    # no crossing (segment outside, or the vertex inside the skin): the closest surface point to p_g
    rest = np.concatenate([miss, np.flatnonzero(inside)])
    if rest.size:
        _, ftri, C, _ = body.closest(garment_V[rest])
        tri[rest] = ftri
        hit_point[rest] = C
    A, B, Cc = (np.ascontiguousarray(body.V[body.F[tri, j]]) for j in range(3))
    bary = igl.barycentric_coordinates(np.ascontiguousarray(hit_point), A, B, Cc)
    offset = np.linalg.norm(garment_V - hit_point, axis=1)
    offset[inside] = margin
    # a vertex whose segment to its bone does not cross the skin has no ray to scale along: it keeps its offset
    # from its closest surface point in that triangle's frame (exact when the body does not change)
    off_ray = np.zeros(garment_V.shape[0], bool)
    off_ray[miss] = True
    frame_offset = np.zeros_like(garment_V)
    if miss.size:
        frame = body.frames(tri[miss])
        frame_offset[miss] = np.einsum("kd,kcd->kc", garment_V[miss] - hit_point[miss], frame)
    return ProportionalScaling(body.F, refs, idx, t, tri, bary, offset, inside, off_ray, frame_offset, source_body,
                               body)

