"""Reference bones: the parts of a rig's bone segments that lie inside the body.

Real rigs carry bones that leave the skin (62 of the 163 bones of the MakeHuman default rig end outside it:
breasts, eyes, jaw, face muscles, finger tips). A garment vertex referenced to such a bone would be pushed along a
direction that has nothing to do with the body. Each bone is therefore *clipped* to its inside part: the segment is
sampled from head to tail, and the reference is the sub-segment from the head to the last sample of the first run
of samples that are inside and at least ``depth`` from the skin. Bones whose head is already outside are dropped. The clip parameter is measured on the source and
reused on the target, so the reference moves with the bone.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import ValidationError


@dataclass(frozen=True, eq=False)
class ReferenceBones:
    """Clipped bones: bone index (r,) in the order of the bones' names, clip parameter t_max in (0, 1] (r,)."""

    bone: np.ndarray
    t_max: np.ndarray
    dropped: tuple

    def segments(self, skeleton):
        """(r, 2, 3) end points of the clipped reference segments on ``skeleton``."""
        a = skeleton.heads[self.bone]
        b = skeleton.tails[self.bone]
        return np.stack([a, a + self.t_max[:, None] * (b - a)], axis=1)


def reference_bones(skeleton, body_surface, depth, samples=33):
    """Clip every bone of ``skeleton`` to its part at least ``depth`` inside the body.

    The depth keeps reference points off the skin itself: a bone point on the skin (joints are placed from skin
    helper vertices) would make the direction from bone to surface point degenerate.
    """
    t = np.linspace(0.0, 1.0, samples)
    a, b = skeleton.heads, skeleton.tails
    P = (a[:, None, :] + t[None, :, None] * (b - a)[:, None, :]).reshape(-1, 3)
    inside = (body_surface.inside(P) & (body_surface.closest(P)[0] >= depth)).reshape(len(skeleton.names), samples)
    keep = inside[:, 0]
    # first outside sample along each bone (samples if none)
    first_out = np.where(inside.all(axis=1), samples, np.argmin(inside, axis=1))
    t_max = np.where(first_out >= samples, 1.0, t[np.maximum(first_out - 1, 0)])
    keep &= t_max > 0
    if not keep.any():
        raise ValidationError("no bone of the skeleton lies inside the body: skeleton and body do not match")
    dropped = tuple(skeleton.names[i] for i in np.flatnonzero(~keep))
    # in the order of the bones' names: where two bones are equally close to a garment vertex (at the joint they
    # share) step 1 takes the first, so a rig's own bone order (parents first, or by name) changes nothing
    kept = np.asarray(sorted(np.flatnonzero(keep), key=lambda i: skeleton.names[i]), np.int64)
    return ReferenceBones(kept, t_max[kept], dropped)
