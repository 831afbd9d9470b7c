"""Hair retargeting between heads of the same topology (tetrahedral cage + ARAP, barycentric read-back).

Data flow::

    bind_hair(source_head, hair)                               once per groom
      skin      = Surface(source head, groups or find_skin)     inside tests, closest points (the roots' piece)
      cage      = build_cage(head vertices, hair points, h)     head vertices are cage vertices
      W         = embed(cage, hair points)                      (k, n) barycentric weights
      solver    = ArapSolver(cage, fixed = head vertices)       Cholesky of K_ff, once (dresser hair: in a child)
      source    = per-point facts: inside the source skin and how deep, roots on the scalp (triangle, bary)
    binding.apply(target_head)                                  per target (apply.py)
      X         = solver.solve(target head vertices)            exact at the head vertices
      P         = W @ X                                         read-back; knots, weights, UVs unchanged
      repair    = roots -> tucked depth -> penetration (points, then segments), with smooth falloff (repair.py)
      report    = QA figures (qa.py)
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import scipy.sparse as sp

from ..cage import build_cage, embed, grow_rings
from ..deform import ArapSolver
from ..errors import ValidationError
from ..geometry import mean_edge_length
from ..geometry.validate import check_near, check_solid
from ..geometry.skin import find_skin, hair_roots
from ..geometry.lookup import find_sorted
from ..geometry.normals import vertex_normals
from ..geometry.surface import Surface, skin_face_mask
from ..model import Mesh, hair_points
from ..geometry.pieces import PieceStructure
from ..geometry.tracking import CellBalls


@dataclass(frozen=True, eq=False)
class HairBinding:
    """Everything about a groom on its source head that does not depend on the target (see module docstring)."""

    source_head: Mesh
    hair: object
    skin_mask: np.ndarray
    skin: Surface
    cage: object
    W: sp.csr_matrix
    solver: ArapSolver
    structure: PieceStructure
    tets: np.ndarray  # cage tet of every hair point
    hair_tets: np.ndarray  # (t,) bool: tets holding hair points and their 2-ring neighbours
    candidates: np.ndarray  # points close enough to the head to need inside tests
    segments_to_check: np.ndarray  # segments outside the source skin, near it
    inside_src: np.ndarray  # (k,) bool: inside the source skin (tucked in on purpose)
    depth_src: np.ndarray  # (k,) distance to the source skin of inside points (0 elsewhere)
    root_points: np.ndarray  # strand roots that sit on the source scalp
    root_tri: np.ndarray
    root_bary: np.ndarray
    root_offset: np.ndarray  # (r, 3) offset from the closest skin point in its triangle's frame
    source_lengths: np.ndarray
    params: dict
    timings: dict
    source_arc: np.ndarray = None  # (k,) arc length of every strand point on the source (None for cards)

    #: left out of a saved binding (:mod:`dresser.binding_file`): rebuilt from the groom on loading, faster than
    #: reading them (segments, pieces and arc lengths: arrays of the groom's size)
    _unsaved = ("structure", "source_arc", "checked_segments")

    def _rebuild_unsaved(self):
        structure = PieceStructure.of(self.hair)
        object.__setattr__(self, "structure", structure)
        object.__setattr__(self, "source_arc", structure.arc_length(hair_points(self.hair)) if structure.is_strands
                           else None)

    @cached_property
    def checked_segments(self):
        """(c, 2) the point pairs of ``segments_to_check`` (gathered once per binding)."""
        return np.ascontiguousarray(self.structure.segment_pairs(self.segments_to_check))

    # ------------------------------------------------------------------------------------------------
    def apply(self, target_head, *, energy="arap", iterations=20, tol=1e-4, repair=True, repair_rounds=10,
              progress=None, target_skin=None):
        """Retarget onto ``target_head`` (same topology as the source head). Returns :class:`HairResult`; see
        :func:`dresser.hair.apply.apply`."""
        from .apply import apply

        return apply(self, target_head, energy=energy, iterations=iterations, tol=tol, repair=repair,
                     repair_rounds=repair_rounds, progress=progress, target_skin=target_skin)


def _grow_tets(cage, seed_vertices, rings):
    """(t,) bool: tets with a vertex within ``rings`` vertex rings of the marked vertices."""
    return grow_rings(cage.T, seed_vertices, rings)[cage.T].any(axis=1)


def _near_points(cage, tets, rings=2):
    """Points in tets within ``rings`` vertex rings of the head vertices (the only ones that can touch it)."""
    mark = np.zeros(cage.X.shape[0], bool)
    mark[: cage.n_head] = True
    return _grow_tets(cage, mark, rings)[tets]


def bind_hair(source_head, hair, *, edge_length=None, head_group=None, levels=5, root_tolerance=1e-3,
              falloff=3.0, clearance=0.1, min_quality=0.02, progress=None):
    """Bind a groom to its source head once; apply the binding to many targets.

    Parameters
    ----------
    source_head : Mesh
    hair : Curves or Mesh
        Strands (polylines, Bezier, B-spline, NURBS: control points move) or hair cards (vertices move).
    edge_length : float, optional
        Cage edge length near the head; default the source head's mean edge length.
    head_group : str, optional
        OBJ group(s) that are the skin (inside tests, scalp); default the skin found by itself
        (:func:`~dresser.geometry.skin.find_skin`: the welded piece the hair's roots lie on). Every head vertex
        constrains the cage either way.
    levels : int
        Cage grading: doublings of the spacing away from the head (0 for a uniform cage).
    root_tolerance : float
        How close a strand root must be to the scalp to count as on it, relative to the skin's bounding-box
        diagonal. Such roots keep their offset from the scalp (scaled with the head), so they stay within the
        same tolerance of the target scalp.
    falloff, clearance : float
        In units of the edge length: the radius over which repairs fade along a strand or card; the gap left
        between a pushed-out point and the skin.
    progress : callable(str), optional
        Called after each step (skin, cage, embed, factorize, source queries) with the step's name.
    """
    timings = {}
    t_start = time.perf_counter()
    if not isinstance(source_head, Mesh):
        raise ValidationError("source head must be a mesh")
    P0 = hair_points(hair)
    if P0.shape[0] == 0:
        raise ValidationError("the groom has no points")
    check_solid(source_head.V, "source head")
    check_near(P0, source_head.V, "the hair", "the source head")
    h = float(edge_length) if edge_length is not None else mean_edge_length(source_head)
    from concurrent.futures import ThreadPoolExecutor

    def make_cage():
        t = time.perf_counter()
        # outward vertex normals tell the cage which lattice points lie inside the head, where it may be coarser
        normals = vertex_normals(np.ascontiguousarray(source_head.V, np.float64),
                                 np.ascontiguousarray(source_head.F, np.int64), libigl=True)
        cage = build_cage(source_head.V, P0, h, levels=levels, min_quality=min_quality, head_normals=normals)
        return cage, time.perf_counter() - t

    # the cage depends on the head and the hair only (not on the skin): it is built on a side thread (Qhull and
    # numba's location release the interpreter lock) while this one finds the skin and measures the roots and
    # strands; the cage's factorization then runs beside the queries that need the cage
    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="dresser-cage") as side:
        caged = side.submit(make_cage)
        t = time.perf_counter()
        if head_group is None:
            # the skin found by itself: welded pieces (seam-split groups joined), the one the roots lie on
            choice = find_skin(source_head, hair_roots(hair))
            mask = choice.mask
            # the same skin as naming its groups: a seam's two sides stay separate vertices, their hole fillings
            # cancel in the winding numbers (opposite orientations over the same loop)
            skin = Surface.from_mesh(source_head, mask=mask)
            skin_info = {**choice.report(), "summary": choice.summary()}
        else:
            mask = skin_face_mask(source_head, head_group)
            skin = Surface.from_mesh(source_head, mask=mask)
            skin_info = {"by": "groups", "groups": [head_group] if isinstance(head_group, str) else list(head_group),
                         "faces": int(mask.sum())}
        structure = PieceStructure.of(hair)
        timings["skin"] = time.perf_counter() - t
        if progress is not None:
            progress("skin")
        t = time.perf_counter()
        roots = _root_queries(skin, structure, P0, root_tolerance)
        timings["root_queries"] = time.perf_counter() - t
        if not caged.done():  # while the cage is built: what the source queries after it would build first
            skin.prepare()
        cage, timings["cage"] = caged.result()
    if progress is not None:
        progress("cage")
    t = time.perf_counter()
    W, tets, reassigned = embed(cage, P0, cage.point_simplex)
    timings["embed"] = time.perf_counter() - t
    if progress is not None:
        progress("embed")
    # the factorization runs beside the source queries below (cholespy holds the interpreter lock for much of it, so
    # the overlap is partial); after the embedding, not before it: beside the embedding it holds up its kernels

    def factorize():
        t = time.perf_counter()
        solver = ArapSolver.build(cage.X, cage.T, np.arange(cage.n_head))
        return solver, time.perf_counter() - t

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="dresser-factorize") as side:
        factorized = side.submit(factorize)
        t = time.perf_counter()
        source = _source_queries(skin, cage, structure, tets, P0, h, roots, root_tolerance)
        timings["source_queries"] = time.perf_counter() - t
        solver, timings["factorize"] = factorized.result()
    if progress is not None:
        progress("factorize")
        progress("source_queries")
    timings["total"] = time.perf_counter() - t_start  # the steps above overlap (cage, factorize, source_queries)
    params = {"edge_length": h, "head_group": head_group, "levels": levels, "root_tolerance": root_tolerance,
              "falloff": falloff, "clearance": clearance, "reassigned_points": reassigned, "skin": skin_info}
    return HairBinding(source_head, hair, mask, skin, cage, W, solver, structure, tets, **source, params=params,
                       timings=timings)


def _root_queries(skin, structure, P0, root_tolerance):
    """Strand roots on the source scalp, and what the cage does not change about them or the strands: the roots'
    closest skin points (kept for the inside points that are roots too), those on the scalp with their triangle,
    barycentric coordinates and offset, and the strands' arc lengths and lengths."""
    roots = structure.roots
    dist, tri, C, bary = skin.closest(P0[roots])
    on = dist <= root_tolerance * skin.diagonal
    root_points = roots[on]
    root_tri, root_bary = tri[on], bary[on]
    # the root's offset from its closest skin point, in the frame of that triangle (exact under similarities)
    root_off = np.einsum("qd,qkd->qk", P0[root_points] - C[on], skin.frames(root_tri))
    if structure.is_strands:
        source_arc = structure.arc_length(P0)
        source_lengths = structure.lengths(P0, arc=source_arc)
    else:
        source_arc, source_lengths = None, structure.lengths(P0)
    return {"root_dist": dist, "root_points": root_points, "root_tri": root_tri, "root_bary": root_bary,
            "root_offset": root_off, "source_lengths": source_lengths, "source_arc": source_arc}


def _source_queries(skin, cage, structure, tets, P0, h, roots, root_tolerance):
    """Per-point facts about the groom on its source head (see :class:`HairBinding`); ``roots``: what
    :func:`_root_queries` found."""
    near = _near_points(cage, tets)
    hair_vertices = np.zeros(cage.X.shape[0], bool)
    hair_vertices[cage.T[np.bincount(tets, minlength=cage.T.shape[0]) > 0].ravel()] = True
    hair_tets = _grow_tets(cage, hair_vertices, 2)
    # points deep inside the head (cards tuck their roots in) are found through their tet's centroid
    balls = CellBalls(skin, cage.X[cage.T].mean(axis=1), cage.X, cage.T)
    candidates = np.flatnonzero(near | balls.center_inside(tets))
    inside_src = np.zeros(P0.shape[0], bool)
    depth_src = np.zeros(P0.shape[0])
    if candidates.size:
        balls.remember(P0.shape[0])  # the segment tests below reuse these points' bounds
        inside_src[candidates] = balls.inside_at(P0, candidates, tets, remember=True)
        ins = np.flatnonzero(inside_src)
    else:
        ins = np.zeros(0, np.int64)
    # segments that must stay outside: both ends outside the source skin, near the head, and not already
    # crossing the source skin between their ends (cards may pass an edge through the ear on purpose)
    # A root on the scalp counts as outside here, either side of it: its segment must leave the scalp and stay
    # out, judged from the root's tolerance on (see root_segment_tolerance)
    near_pt = np.zeros(P0.shape[0], bool)
    near_pt[candidates] = True
    outside = ~inside_src
    outside[roots["root_points"]] = True
    seg_check = structure.segments_where(outside, near_pt)
    if seg_check.size:
        crossing_src = balls.segments_inside(P0, structure.segment_pairs(seg_check), tets,
                                             end_tol=(roots["root_points"], root_tolerance * skin.diagonal))
        seg_check = seg_check[~crossing_src]
    # the depth of inside points: roots (on the scalp, often inside) were measured already
    root_dist = roots.pop("root_dist")
    all_roots = structure.roots  # ascending (a strand's first point), like ins
    at, is_root = find_sorted(all_roots, ins)
    depth_src[ins[is_root]] = root_dist[at[is_root]]
    rest = ins[~is_root]
    if rest.size:
        depth_src[rest] = skin.closest(P0[rest])[0]
    return {"hair_tets": hair_tets, "candidates": candidates, "segments_to_check": seg_check, "inside_src": inside_src,
            "depth_src": depth_src, **roots}


def retarget_hair(source_head, target_head, hair, **kwargs):
    """One-shot form: ``bind_hair(source_head, hair, ...).apply(target_head, ...)``."""
    apply_keys = {"energy", "iterations", "tol", "repair", "repair_rounds"}
    apply_kw = {k: kwargs.pop(k) for k in list(kwargs) if k in apply_keys}
    return bind_hair(source_head, hair, **kwargs).apply(target_head, **apply_kw)
