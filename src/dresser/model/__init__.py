"""The data model: :class:`Mesh`, :class:`Curves`, :class:`Skeleton`.

All three are frozen dataclasses holding read-only numpy arrays, so a loaded asset can be shared between
bindings, threads and worker processes without copies or surprises. Build a changed copy with
``obj.with_points(P)`` or :func:`dataclasses.replace`.
"""

from .curves import CURVE_KINDS, Curves
from .mesh import FACE_SET_KINDS, FaceSet, Mesh
from .skeleton import Skeleton

__all__ = ["Mesh", "FaceSet", "FACE_SET_KINDS", "Curves", "CURVE_KINDS", "Skeleton", "hair_points"]


def hair_points(hair):
    """The points a hair retarget moves: control points of :class:`Curves`, vertices of a card :class:`Mesh`.

    Returns
    -------
    P : (k, 3) float64 read-only array
    """
    if isinstance(hair, Curves):
        return hair.P
    if isinstance(hair, Mesh):
        return hair.V
    raise TypeError(f"hair must be Curves or a Mesh of hair cards, got {type(hair).__name__}")
