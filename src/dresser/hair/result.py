"""What applying a hair binding returns (:func:`dresser.hair.apply.apply`)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, eq=False)
class HairResult:
    """A retargeted groom (same type, order and attributes as the input) and its QA report.

    ``cage_positions (n, 3) float64``: the deformed cage's vertices.
    """

    hair: object
    report: dict
    cage_positions: np.ndarray = field(repr=False)
