"""Hair strands and other curves: polylines, Bezier, B-spline, NURBS, Catmull-Rom."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

from ..errors import ValidationError
from ._frozen import FrozenDict, freeze_arrays, freeze_meta, readonly

#: Curve kinds. ``polyline`` has degree 1; ``bezier`` is piecewise Bezier of ``degree`` with
#: ``counts = degree * segments + 1``; ``bspline`` is a non-rational B-spline (uniform when ``knots`` is None);
#: ``nurbs`` is rational (``weights``) with explicit knots; ``catmull_rom`` is the cardinal spline.
CURVE_KINDS = ("polyline", "bezier", "bspline", "nurbs", "catmull_rom")


@dataclass(frozen=True, eq=False)
class Curves:
    """A set of curves, typically hair strands (root first).

    Parameters
    ----------
    P : (k, 3) float64
        Control points of all curves, one curve after another.
    counts : (s,) int64
        Control points per curve (>= 1; hair strands have >= 2).
    kind : str
        One of :data:`CURVE_KINDS`.
    degrees : (s,) int64, optional
        Degree of every curve; defaults to 1 for polylines and 3 otherwise.
    knots : (sum(counts + degrees + 1),) float64, optional
        Knot vectors of all curves, one after another (B-spline, NURBS). None means uniform.
    weights : (k,) float64, optional
        Rational weight of every control point (NURBS).
    ranges : (s, 2) float64, optional
        Parameter range of every curve (OBJ ``curv u0 u1``, USD ``ranges``).
    periodic : bool
        Closed curves (USD ``wrap = periodic``).
    point_attributes : mapping str -> (k, ...) array
        Per-control-point data, e.g. ``width``, ``color``, ``inv_mass``, ``uv``.
    curve_attributes : mapping str -> (s, ...) array
        Per-curve data, e.g. ``width``, ``id``, ``group``, ``guide``, ``root_uv``.
    metadata : mapping
        Format details kept for writing back (TressFX header values, .hair defaults and info string).
    """

    P: np.ndarray
    counts: np.ndarray
    kind: str = "polyline"
    degrees: np.ndarray | None = None
    knots: np.ndarray | None = None
    weights: np.ndarray | None = None
    ranges: np.ndarray | None = None
    periodic: bool = False
    point_attributes: FrozenDict = field(default_factory=FrozenDict)
    curve_attributes: FrozenDict = field(default_factory=FrozenDict)
    metadata: FrozenDict = field(default_factory=FrozenDict)

    def __post_init__(self):
        s = object.__setattr__
        P = readonly(self.P, np.float64, 2, "P")
        if P.shape[1] != 3:
            raise ValidationError(f"P must have shape (k, 3), got {P.shape}")
        if not np.isfinite(P).all():
            bad = int(np.flatnonzero(~np.isfinite(P).all(axis=1))[0])
            raise ValidationError(f"control point {bad} has a non-finite coordinate {P[bad].tolist()}")
        counts = readonly(self.counts, np.int64, 1, "counts")
        if counts.size and counts.min() < 1:
            bad = int(np.flatnonzero(counts < 1)[0])
            raise ValidationError(f"curve {bad} has {counts[bad]} points; a curve needs at least 1")
        if int(counts.sum()) != P.shape[0]:
            raise ValidationError(f"counts add up to {int(counts.sum())} points but P has {P.shape[0]}")
        if self.kind not in CURVE_KINDS:
            raise ValidationError(f"curve kind must be one of {', '.join(CURVE_KINDS)}, got {self.kind!r}")
        s(self, "P", P)
        s(self, "counts", counts)
        ns = counts.size
        if self.degrees is None:
            degrees = np.full(ns, 1 if self.kind == "polyline" else 3, np.int64)
        else:
            degrees = np.asarray(self.degrees, np.int64)
            if degrees.ndim == 0:
                degrees = np.full(ns, int(degrees), np.int64)
        degrees = readonly(degrees, np.int64, 1, "degrees")
        if degrees.size != ns:
            raise ValidationError(f"degrees has {degrees.size} entries for {ns} curves")
        if ns and degrees.min() < 1:
            raise ValidationError("curve degrees must be >= 1")
        if self.kind == "polyline" and ns and (degrees != 1).any():
            raise ValidationError("polyline curves have degree 1")
        if self.kind in ("bspline", "nurbs") and ns and not self.periodic and (counts <= degrees).any():
            bad = int(np.flatnonzero(counts <= degrees)[0])
            raise ValidationError(f"curve {bad}: degree {degrees[bad]} needs at least {degrees[bad] + 1} points")
        if self.kind == "bezier" and ns and not self.periodic and ((counts - 1) % degrees).any():
            bad = int(np.flatnonzero((counts - 1) % degrees)[0])
            raise ValidationError(
                f"Bezier curve {bad} of degree {degrees[bad]} has {counts[bad]} points; "
                "needs degree * segments + 1"
            )
        s(self, "degrees", degrees)
        if self.knots is not None:
            knots = readonly(self.knots, np.float64, 1, "knots")
            want = int((counts + degrees + 1).sum())
            if knots.size != want:
                raise ValidationError(f"knots has {knots.size} values, curves need {want} (points + degree + 1 each)")
            if not np.isfinite(knots).all():
                raise ValidationError("knots hold non-finite values")
            off = np.concatenate([[0], np.cumsum(counts + degrees + 1)])
            step = np.diff(knots)
            boundary = np.zeros(step.size, bool)
            boundary[off[1:-1] - 1] = True
            if (step[~boundary] < 0).any():
                raise ValidationError("knot vectors must be non-decreasing")
            s(self, "knots", knots)
        elif self.kind == "nurbs":
            raise ValidationError("NURBS curves need knots")
        if self.weights is not None:
            w = readonly(self.weights, np.float64, 1, "weights")
            if w.size != P.shape[0]:
                raise ValidationError(f"weights has {w.size} values for {P.shape[0]} control points")
            if not np.isfinite(w).all() or (w <= 0).any():
                raise ValidationError("NURBS weights must be finite and positive")
            s(self, "weights", w)
        if self.ranges is not None:
            r = readonly(self.ranges, np.float64, 2, "ranges")
            if r.shape != (ns, 2):
                raise ValidationError(f"ranges must have shape ({ns}, 2), got {r.shape}")
            s(self, "ranges", r)
        s(self, "periodic", bool(self.periodic))
        s(self, "point_attributes", freeze_arrays(self.point_attributes, "point_attributes"))
        s(self, "curve_attributes", freeze_arrays(self.curve_attributes, "curve_attributes"))
        k = P.shape[0]
        for key, arr in self.point_attributes.items():
            if arr.shape[:1] != (k,):
                raise ValidationError(f"point attribute {key!r} has {arr.shape[0] if arr.ndim else 0} rows for {k} points")
        for key, arr in self.curve_attributes.items():
            if arr.shape[:1] != (ns,):
                raise ValidationError(f"curve attribute {key!r} has {arr.shape[0] if arr.ndim else 0} rows for {ns} curves")
        s(self, "metadata", freeze_meta(dict(self.metadata)))

    @property
    def n_curves(self):
        return self.counts.size

    @property
    def n_points(self):
        return self.P.shape[0]

    @cached_property
    def offsets(self):
        """(s + 1,) int64: points of curve i are ``P[offsets[i]:offsets[i + 1]]``; ``offsets[:-1]`` are the roots."""
        off = np.zeros(self.counts.size + 1, np.int64)
        np.cumsum(self.counts, out=off[1:])
        off.flags.writeable = False
        return off

    @cached_property
    def curve_of_point(self):
        """(k,) int64: the curve each control point belongs to."""
        out = np.repeat(np.arange(self.counts.size, dtype=np.int64), self.counts)
        out.flags.writeable = False
        return out

    @cached_property
    def knot_offsets(self):
        """(s + 1,) int64 offsets of each curve's knots in :attr:`knots`."""
        off = np.zeros(self.counts.size + 1, np.int64)
        np.cumsum(self.counts + self.degrees + 1, out=off[1:])
        off.flags.writeable = False
        return off

    @property
    def roots(self):
        """(s, 3) float64: the first control point of every curve."""
        return self.P[self.offsets[:-1]]

    def segments(self):
        """(e, 2) int64: consecutive control-point pairs within each curve (the control polygon)."""
        idx = np.arange(self.P.shape[0] - 1, dtype=np.int64)
        keep = np.ones(idx.size, bool)
        keep[self.offsets[1:-1] - 1] = False
        idx = idx[keep]
        return np.stack([idx, idx + 1], axis=1)

    def with_points(self, P):
        """A copy with new control points; counts, knots, weights and every attribute unchanged."""
        P = np.asarray(P, dtype=np.float64)
        if P.shape != self.P.shape:
            raise ValidationError(f"new control points have shape {P.shape}, curves have {self.P.shape}")
        return dataclasses.replace(self, P=P)
