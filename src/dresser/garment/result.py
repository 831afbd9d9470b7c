"""What applying a garment binding returns (:func:`dresser.garment.apply.apply`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..model import Mesh


@dataclass(frozen=True, eq=False)
class GarmentResult:
    """A transferred garment (the input's topology, order, groups and UVs, new positions) and its QA report."""

    garment: Mesh
    report: dict
    step1: np.ndarray | None = field(default=None, repr=False)  # (k, 3) step 1 (proportional scaling) positions
    spots: dict = field(default_factory=dict, repr=False)  # QA spots: name -> (q, 3) points (crossings left)
    hair: object = field(default=None, repr=False)  # the target's hair pressed under the garment (--under-hair)
