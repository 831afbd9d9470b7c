"""Skeleton: named bones as segments head -> tail, with a parent hierarchy."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import ValidationError
from ._frozen import FrozenDict, freeze_meta, readonly


@dataclass(frozen=True, eq=False)
class Skeleton:
    """Bones of a rig as line segments.

    Parameters
    ----------
    names : tuple of str
        Unique bone names.
    parents : (b,) int64
        Index of each bone's parent, -1 for a root.
    heads, tails : (b, 3) float64
        End points of each bone segment, in the body's units.
    metadata : mapping
        Further keys of the source file, written back unchanged.
    """

    names: tuple
    parents: np.ndarray
    heads: np.ndarray
    tails: np.ndarray
    metadata: FrozenDict = field(default_factory=FrozenDict)

    def __post_init__(self):
        s = object.__setattr__
        names = tuple(str(n) for n in self.names)
        b = len(names)
        if b == 0:
            raise ValidationError("skeleton has no bones")
        if len(set(names)) != b:
            dup = next(n for n in names if names.count(n) > 1)
            raise ValidationError(f"bone name {dup!r} appears more than once")
        parents = readonly(self.parents, np.int64, 1, "parents")
        if parents.size != b:
            raise ValidationError(f"parents has {parents.size} entries for {b} bones")
        if (parents < -1).any() or (parents >= b).any():
            bad = int(np.flatnonzero((parents < -1) | (parents >= b))[0])
            raise ValidationError(f"bone {names[bad]!r} has parent index {parents[bad]}, not in [-1, {b - 1}]")
        # every chain of parents must reach a root within b steps, or there is a cycle
        cur = parents.copy()
        for _ in range(b):
            cur = np.where(cur >= 0, parents[np.maximum(cur, 0)], -1)
        if (cur >= 0).any():
            bad = int(np.flatnonzero(cur >= 0)[0])
            raise ValidationError(f"bone {names[bad]!r} is in a parent cycle")
        heads = readonly(self.heads, np.float64, 2, "heads")
        tails = readonly(self.tails, np.float64, 2, "tails")
        for arr, nm in ((heads, "heads"), (tails, "tails")):
            if arr.shape != (b, 3):
                raise ValidationError(f"{nm} must have shape ({b}, 3), got {arr.shape}")
            if not np.isfinite(arr).all():
                bad = int(np.flatnonzero(~np.isfinite(arr).all(axis=1))[0])
                raise ValidationError(f"bone {names[bad]!r} has a non-finite {nm[:-1]}")
        s(self, "names", names)
        s(self, "parents", parents)
        s(self, "heads", heads)
        s(self, "tails", tails)
        s(self, "metadata", freeze_meta(dict(self.metadata)))

    @property
    def n_bones(self):
        return len(self.names)

    def index(self, name):
        """Index of bone ``name``."""
        try:
            return self.names.index(name)
        except ValueError:
            raise ValidationError(f"no bone named {name!r} in the skeleton") from None
