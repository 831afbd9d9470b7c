"""Hair retargeting between heads of the same topology (tetrahedral cage + ARAP, barycentric read-back).

Data flow::

    bind_hair(source_head, hair)                               once per groom
      skin      = Surface(source head, group or largest piece)  inside tests, closest points
      cage      = build_cage(head vertices, hair points, h)     head vertices are cage vertices
      W         = embed(cage, hair points)                      (k, n) barycentric weights
      solver    = ArapSolver(cage, fixed = head vertices)       Cholesky of K_ff, once
      source    = per-point facts: inside the source skin and how deep, roots on the scalp (triangle, bary)
    binding.apply(target_head)                                  per target
      X         = solver.solve(target head vertices)            exact at the head vertices
      P         = W @ X                                         read-back; knots, weights, UVs unchanged
      repair    = roots -> tucked depth -> penetration (points, then segments), with smooth falloff
      report    = QA figures
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import igl
import numpy as np
import scipy.sparse as sp

from ..cage import build_cage, embed, grow_rings
from ..deform import ArapSolver
from ..deform.untangle import untangle_released
from ..errors import ValidationError
from ..geometry import check_same_topology, mean_edge_length
from ..geometry.validate import check_near, check_not_collapsed, check_solid
from ..geometry.skin import find_skin, hair_roots
from ..geometry.surface import Surface, skin_face_mask
from ..model import Mesh, hair_points
from ..geometry.pushout import Spreader, push_out, segment_samples
from ..geometry.pieces import PieceStructure
from ..geometry.tracking import CellBalls


@dataclass(frozen=True, eq=False)
class HairResult:
    """A retargeted groom (same type, order and attributes as the input) and its QA report."""

    hair: object
    report: dict
    cage_positions: np.ndarray = field(repr=False)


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

    # ------------------------------------------------------------------------------------------------
    def apply(self, target_head, *, energy="arap", iterations=20, tol=1e-4, repair=True, repair_rounds=10,
              progress=None, target_skin=None):
        """Retarget onto ``target_head`` (same topology as the source head). Returns :class:`HairResult`.

        ``target_skin``: the surface the guarantees are about when ``target_head`` stands in for a head of another
        topology (the source head registered onto it): roots keep their place on the stand-in and go onto the real
        skin; inside tests, push-outs and the QA use the real skin.
        """
        timings = {}
        t0 = time.perf_counter()
        check_same_topology(self.source_head, target_head, "source head", "target head",
                            hint="heads of different topology need a correspondence first (dresser register)")
        check_solid(target_head.V, "target head")
        check_not_collapsed(target_head, "target head")
        Vt = np.asarray(target_head.V, np.float64)
        hv = self.cage.head_vertex
        n_head = self.cage.n_head
        Xc = np.zeros((n_head, 3))
        np.add.at(Xc, hv, Vt)
        Xc /= np.bincount(hv, minlength=n_head)[:, None]
        if energy not in ENERGIES:
            raise ValidationError(f"unknown energy {energy!r}; use one of {', '.join(ENERGIES)}")
        X, info = self.solver.solve(Xc, iterations=iterations, tol=tol, energy="laplacian" if energy == "laplacian"
                                    else "arap", callback=(lambda it, e: progress(f"ARAP {it + 1}")) if progress else None)
        timings["deform"] = time.perf_counter() - t0
        # inverted tets near the hair would mirror hair points; 'flipfree' untangles every inverted tet, releasing
        # head constraints only where they force an inversion (the residual report shows where)
        t = time.perf_counter()
        inverted = self.solver.inverted(X)
        info["inverted_tets_near_hair"] = int((inverted & self.hair_tets).sum())
        if energy == "flipfree" and inverted.any():
            X, uinfo = untangle_released(self.solver, X, info["scale"], self.params["edge_length"])
            inverted = self.solver.inverted(X)
            info["untangle"] = uinfo
        info["inverted_tets"] = int(inverted.sum())
        info["energy"] = energy
        info["inverted_tets_near_hair_after"] = int((inverted & self.hair_tets).sum())
        counts_w = np.bincount(self.tets, minlength=self.cage.T.shape[0])
        info["hair_points_in_inverted_tets"] = int(counts_w[inverted].sum())
        timings["untangle"] = time.perf_counter() - t
        t = time.perf_counter()
        P = self.W @ X
        residual = np.linalg.norm(X[hv] - Vt, axis=1)
        timings["read_back"] = time.perf_counter() - t
        t = time.perf_counter()
        skin_frame = self.skin.with_positions(Vt)
        skin_t = skin_frame if target_skin is None else target_skin
        scale = info["scale"]
        h = self.params["edge_length"] * scale
        cand = self.candidates
        # inside tests through the deformed cage: one query per tet centroid answers for the points near it
        balls = CellBalls(skin_t, X[self.cage.T].mean(axis=1), X, self.cage.T)
        inside_before = np.zeros(P.shape[0], bool)
        balls.remember(P.shape[0])
        inside_before[cand] = balls.inside(P[cand], self.tets[cand], points=cand)
        counts = {"roots_moved": 0, "depth_clamped": 0, "points_pushed": 0, "segments_pushed": 0}
        seg_before = self._segments_inside(P, balls, h, np.arange(self.segments_to_check.size))
        timings["inside_tests"] = time.perf_counter() - t
        t = time.perf_counter()
        state = None
        if repair:
            P, counts, state = self._repair(P, skin_t, balls, scale, h, counts, repair_rounds, inside_before,
                                            seg_before, skin_frame, timings)
        timings["repair"] = time.perf_counter() - t
        t = time.perf_counter()
        report = self._report(P, skin_t, balls, scale, h, info, residual, inside_before, seg_before, counts, state)
        timings["qa"] = time.perf_counter() - t
        report["timings_s"] = {**{f"bind_{k}": v for k, v in self.timings.items()}, **timings}
        return HairResult(self.hair.with_points(P), report, X)

    # ------------------------------------------------------------------------------------------------
    def _repair(self, P, skin_t, balls, scale, h, counts, rounds, inside_before, seg_before, skin_frame, timings):
        """Roots, tucked depth, then points and segments; ``inside_before`` / ``seg_before`` are the inside tests of
        the read-back positions ``P``, which stay valid for every point that the steps below do not move."""
        s = self.structure
        P_read = P
        pinned = np.zeros(P.shape[0], bool)
        pinned[self.root_points] = True
        coords = self.source_arc * scale if s.is_strands else P.copy()
        radius = self.params["falloff"] * h
        clearance = self.params["clearance"] * h
        root_in = root_known = None
        t = time.perf_counter()
        # (a) roots back onto the target scalp at the same surface location and proportional offset
        if self.root_points.size:
            frame = skin_frame.frames(self.root_tri)
            base = skin_frame.at(self.root_tri, self.root_bary)
            if skin_t is not skin_frame:  # the stand-in's scalp point, onto the real scalp
                base = skin_t.closest(base)[2]
            off = scale * np.einsum("qk,qkd->qd", self.root_offset, frame)
            # a root counted on the source scalp (within root_tolerance of its diagonal) stays within it on the
            # target: the scaled offset is capped there (a head that grows more than its bounding box would else
            # carry a root just past it)
            lim = self.params["root_tolerance"] * skin_t.diagonal
            n_off = np.linalg.norm(off, axis=1)
            far = n_off > lim
            off[far] *= (lim / n_off[far])[:, None]
            target = base + off
            # a root that was outside the source skin and lands inside a concave bit of the target: onto it
            was_out = ~self.inside_src[self.root_points]
            root_in = balls.inside(target, self.tets[self.root_points])
            ins = was_out & root_in
            # roots stay pinned from here on: their status is final, except for those pushed out just below
            root_known = ~ins
            if ins.any():
                target[ins] += push_out(skin_t, target[ins], 1e-4 * skin_t.diagonal)
                # near a filled hole the closest skin point may not lead out: leave through the filled surface
                again = np.flatnonzero(ins)[skin_t.inside(target[ins])]
                if again.size:
                    target[again] += push_out(skin_t, target[again], 1e-4 * skin_t.diagonal, filled=True)
            delta = target - P[self.root_points]
            free_roots = Spreader(s, coords, radius, pinned=np.zeros_like(pinned))
            P = free_roots.apply(P, self.root_points, delta)
            counts["roots_moved"] = int((np.linalg.norm(delta, axis=1) > 0).sum())
        spread = Spreader(s, coords, radius, pinned=pinned)
        timings["repair_roots"] = time.perf_counter() - t
        t = time.perf_counter()
        # (b) points tucked inside the source skin: no deeper than their source depth times the head's scale
        tucked = np.flatnonzero(self.inside_src & ~pinned)
        # inside state and skin distance of tucked points where measured at their final position (NaN: not), for the QA
        tucked_in = np.zeros(P.shape[0], bool)
        tucked_dist = np.full(P.shape[0], np.nan)

        def clamp_depth(P, idx):
            if idx.size == 0:
                return 0
            inside_t = balls.inside(P[idx], self.tets[idx])
            tucked_in[idx] = inside_t
            dist, tri, C, _ = skin_t.closest(P[idx])
            tucked_dist[idx] = dist
            allowed = self.depth_src[idx] * scale
            deep = inside_t & (dist > allowed * (1 + 1e-6) + 1e-12)
            if deep.any():
                i = idx[deep]
                direction = (C[deep] - P[i]) / np.maximum(dist[deep], 1e-300)[:, None]
                P[i] = C[deep] - direction * allowed[deep, None]
                tucked_dist[i] = np.nan
            return int(deep.sum())

        counts["depth_clamped"] = clamp_depth(P, tucked)
        P_tucked = P[tucked].copy()
        timings["repair_depth"] = time.perf_counter() - t
        t = time.perf_counter()
        # (c) points and (d) segments that were outside the source skin must be outside the target skin.
        # The target skin does not move, so only points that moved (and segments with a moved end) can change
        # state: starting from the read-back's tests, every step re-tests just those, and the state stays exact.
        outside_src = ~self.inside_src
        check = self.candidates[outside_src[self.candidates] & ~pinned[self.candidates]]
        seg = s.segments
        point_in = inside_before.copy()
        seg_in = seg_before.copy()
        self._retest(P, P_read, balls, h, check, point_in, seg_in)
        for k in range(rounds):
            before = P.copy()
            bad = check[point_in[check]]
            if k == rounds - 1 and bad.size:
                # last round: move what is still inside on its own, with a larger gap
                P[bad] += push_out(skin_t, P[bad], 2.0 * clearance)
                counts["points_pushed"] += int(bad.size)
            elif bad.size:
                P = spread.apply(P, bad, push_out(skin_t, P[bad], clearance))
                counts["points_pushed"] += int(bad.size)
            pushes = self._segment_pushes(P, skin_t, np.flatnonzero(seg_in), h, clearance)
            if pushes is not None:
                uniq, d = pushes
                ends = np.concatenate([seg[uniq, 0], seg[uniq, 1]])
                P = spread.apply(P, ends, np.concatenate([d, d]))
                counts["segments_pushed"] += int(uniq.size)
            if not self._retest(P, before, balls, h, check, point_in, seg_in):
                break
        # what the rounds left (a segment's spread push of the last round can carry a point back in): each point
        # and each crossing segment's ends out on their own, without spreading, until nothing is left
        for _ in range(8):
            bad = check[point_in[check]]
            crossing = np.flatnonzero(seg_in)
            if not bad.size and not crossing.size:
                break
            before = P.copy()
            if bad.size:
                P[bad] += push_out(skin_t, P[bad], 2.0 * clearance)
                counts["points_pushed"] += int(bad.size)
            pushes = self._segment_pushes(P, skin_t, crossing, h, 2.0 * clearance)
            if pushes is not None:
                uniq, d = pushes
                for end in (0, 1):
                    free = ~pinned[seg[uniq, end]]
                    P[seg[uniq[free], end]] += d[free]
                counts["segments_pushed"] += int(uniq.size)
            if not self._retest(P, before, balls, h, check, point_in, seg_in):
                break
        # a push spread along a card can carry a tucked neighbour deeper again: clamp those once more (tucked points
        # end no segment that is checked, and outside points do not move here, so the states above stay exact)
        moved = tucked[_rows_differ(P[tucked], P_tucked)]
        counts["depth_clamped"] += clamp_depth(P, moved)
        timings["repair_push"] = time.perf_counter() - t
        state = {"point_in": point_in, "seg_in": seg_in, "root_in": root_in, "root_known": root_known,
                 "tucked_in": tucked_in, "tucked_dist": tucked_dist}
        return P, counts, state

    def _segment_pushes(self, P, skin_t, crossing, h, gap):
        """The segments ``segments_to_check[crossing]`` whose samples lie inside the skin (segment indices, (u,)) and,
        per segment, the largest push of its inside samples to ``gap`` outside ((u, 3)), the push both of its ends
        take; None when no sample is inside."""
        if crossing.size == 0:
            return None
        seg, seg_check = self.structure.segments, self.segments_to_check
        Q, which, _ = segment_samples(P, seg[seg_check[crossing]], 0.5 * h)
        ins = skin_t.inside(Q)
        if not ins.any():
            return None
        push = push_out(skin_t, Q[ins], gap)
        segs = seg_check[crossing[which[ins]]]
        order = np.argsort(-np.linalg.norm(push, axis=1), kind="stable")
        uniq, first = np.unique(segs[order], return_index=True)
        return uniq, push[order][first]

    def _retest(self, P, P_old, balls, h, check, point_in, seg_in):
        """Update, in place, the inside state of checked points and segments that moved since ``P_old``.

        Returns whether anything moved.
        """
        dirty = _rows_differ(P, P_old)
        if not dirty.any():
            return False
        balls.forget(np.flatnonzero(dirty))
        recheck = check[dirty[check]]
        point_in[recheck] = balls.inside(P[recheck], self.tets[recheck], points=recheck)
        seg = self.structure.segments[self.segments_to_check]
        sd = np.flatnonzero(dirty[seg[:, 0]] | dirty[seg[:, 1]])
        seg_in[sd] = self._segments_inside(P, balls, h, sd)
        return True

    def _segments_inside(self, P, balls, h, which_checked):
        """(len(which_checked),) bool: has segment ``segments_to_check[i]`` an interior sample inside the skin."""
        seg = self.structure.segments[self.segments_to_check[which_checked]]
        return balls.segments_inside(P, seg, self.tets, 0.5 * h)

    # ------------------------------------------------------------------------------------------------
    def _report(self, P, skin_t, balls, scale, h, info, residual, inside_before, seg_before, counts, state):
        s = self.structure
        cand = self.candidates
        inside_after = np.zeros(P.shape[0], bool)
        if state is None:
            inside_after[cand] = balls.inside(P[cand], self.tets[cand])
            seg_after = self._segments_inside(P, balls, h, np.arange(self.segments_to_check.size))
        else:
            # the repair kept these exact for the points it checks; the rest (tucked points, pinned roots) here
            inside_after = state["point_in"].copy()
            retest = np.zeros(P.shape[0], bool)
            retest[self.inside_src] = True
            # tucked points tested where they ended (and not moved since)
            known = ~np.isnan(state["tucked_dist"])
            inside_after[known] = state["tucked_in"][known]
            retest[known] = False
            if state["root_in"] is not None:
                # pinned roots do not move after they were placed: their tests then stay final (tucked or not)
                roots = self.root_points
                inside_after[roots] = state["root_in"]
                retest[roots[state["root_known"]]] = False
                retest[roots[~state["root_known"]]] = True
            rest = cand[retest[cand]]
            inside_after[rest] = balls.inside(P[rest], self.tets[rest])
            not_cand = np.ones(P.shape[0], bool)
            not_cand[cand] = False
            inside_after[not_cand] = False
            seg_after = state["seg_in"]
        new = inside_after & ~self.inside_src
        seg_check = self.segments_to_check
        tucked = np.flatnonzero(self.inside_src)
        deeper = 0
        if tucked.size:
            dist = np.full(tucked.size, np.nan) if state is None else state["tucked_dist"][tucked]
            miss = np.flatnonzero(np.isnan(dist))
            if miss.size:
                dist[miss] = skin_t.closest(P[tucked[miss]])[0]
            ins = inside_after[tucked]
            deeper = int((ins & (dist > self.depth_src[tucked] * scale * (1 + 1e-3) + 1e-9)).sum())
        diag = skin_t.diagonal
        if self.root_points.size:
            root_d = skin_t.closest(P[self.root_points])[0]
            tol = self.params["root_tolerance"] * diag
            roots = {"on_scalp": int(self.root_points.size), "median": float(np.median(root_d)),
                     "max": float(root_d.max()), "max_relative_to_diagonal": float(root_d.max() / diag),
                     "tolerance": float(tol), "off_scalp": int((root_d > tol * (1 + 1e-6)).sum())}
        else:
            roots = {"on_scalp": 0, "median": 0.0, "max": 0.0, "max_relative_to_diagonal": 0.0,
                     "tolerance": float(self.params["root_tolerance"] * diag), "off_scalp": 0}
        lengths = s.lengths(P)
        ok = self.source_lengths > 0
        ratio = lengths[ok] / self.source_lengths[ok]
        q = self.cage.stats
        return {
            "points": int(P.shape[0]),
            "strands": int(s.roots.size) if s.is_strands else int(s.piece.max() + 1),
            "hair_kind": "strands" if s.is_strands else "cards",
            "cage": {"vertices": q["vertices"], "tets": q["tets"], "min_quality": q["min_quality"],
                     "p01_quality": q["p01_quality"], "removed_slivers": q["removed_slivers"],
                     "removed_head_only_tets": q["removed_head_only_tets"], "edge_length": q["edge_length"],
                     "near_head_edge_median": q["near_head_edge_median"]},
            "constraint_residual": {"median": float(np.median(residual)), "max": float(residual.max())},
            "energy": info.get("energy", "arap"),
            "iterations": info["iterations"],
            "energies": info["energies"],
            "final_energy": info["final_energy"],
            "inverted_tets": info["inverted_tets"],
            "inverted_tets_near_hair": {"before_untangle": info["inverted_tets_near_hair"],
                                        "after_untangle": info["inverted_tets_near_hair_after"]},
            "hair_points_in_inverted_tets": info["hair_points_in_inverted_tets"],
            "untangle": info.get("untangle"),
            "head_scale": float(scale),
            "penetrating_points": {"source": int(self.inside_src.sum()), "before_repair": int(inside_before.sum()),
                                   "after_repair": int(inside_after.sum()), "new": int(new.sum())},
            "crossing_segments": {"checked": int(seg_check.size), "before_repair": int(seg_before.sum()),
                                  "after_repair": int(seg_after.sum())},
            "deeper_than_proportional": deeper,
            "root_offset": roots,
            "length_ratio": {"p05": float(np.percentile(ratio, 5)), "median": float(np.median(ratio)),
                             "p95": float(np.percentile(ratio, 95)),
                             "median_over_head_scale": float(np.median(ratio) / scale)},
            "repair": counts,
            "head_bbox_diagonal": diag,
            "source_skin": self.params.get("skin"),
        }


ENERGIES = ("arap", "laplacian", "flipfree")


def _rows_differ(A, B):
    """(k,) bool: rows of ``A`` and ``B (k, 3)`` that differ (three column compares: several times faster than
    ``(A != B).any(axis=1)`` on millions of rows)."""
    return (A[:, 0] != B[:, 0]) | (A[:, 1] != B[:, 1]) | (A[:, 2] != B[:, 2])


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
        OBJ group that is the skin (inside tests, scalp); default the largest connected piece.
        Every head vertex constrains the cage either way.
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
    t = time.perf_counter()
    h = float(edge_length) if edge_length is not None else mean_edge_length(source_head)
    if head_group is None:
        # the skin found by itself: welded pieces (seam-split groups joined), the one the roots lie on
        choice = find_skin(source_head, hair_roots(hair))
        mask = choice.mask
        # the same skin as naming its groups: a seam's two sides stay separate vertices, their hole fillings cancel
        # in the winding numbers (opposite orientations over the same loop)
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
    # outward vertex normals tell the cage which lattice points lie inside the head, where it may be coarser
    normals = igl.per_vertex_normals(np.ascontiguousarray(source_head.V, np.float64),
                                     np.ascontiguousarray(source_head.F, np.int64))
    cage = build_cage(source_head.V, P0, h, levels=levels, min_quality=min_quality, head_normals=normals)
    timings["cage"] = time.perf_counter() - t
    if progress is not None:
        progress("cage")
    t = time.perf_counter()
    W, tets, reassigned = embed(cage, P0, cage.point_simplex)
    timings["embed"] = time.perf_counter() - t
    if progress is not None:
        progress("embed")
    # the factorization (its solver releases the interpreter lock) runs beside the source queries below
    from concurrent.futures import ThreadPoolExecutor

    def factorize():
        t = time.perf_counter()
        solver = ArapSolver.build(cage.X, cage.T, np.arange(cage.n_head))
        return solver, time.perf_counter() - t

    with ThreadPoolExecutor(max_workers=1, thread_name_prefix="dresser-factorize") as side:
        factorized = side.submit(factorize)
        t = time.perf_counter()
        source = _source_queries(skin, cage, structure, W, tets, P0, h, root_tolerance)
        timings["source_queries"] = time.perf_counter() - t
        solver, timings["factorize"] = factorized.result()
    if progress is not None:
        progress("factorize")
        progress("source_queries")
    timings["total"] = time.perf_counter() - t_start  # the steps above overlap (factorize, source_queries)
    params = {"edge_length": h, "head_group": head_group, "levels": levels, "root_tolerance": root_tolerance,
              "falloff": falloff, "clearance": clearance, "reassigned_points": reassigned, "skin": skin_info}
    return HairBinding(source_head, hair, mask, skin, cage, W, solver, structure, tets, **source, params=params,
                       timings=timings)


def _source_queries(skin, cage, structure, W, tets, P0, h, root_tolerance):
    """Per-point facts about the groom on its source head (see :class:`HairBinding`)."""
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
        inside_src[candidates] = balls.inside(P0[candidates], tets[candidates], points=candidates)
        ins = np.flatnonzero(inside_src)
        depth_src[ins] = skin.closest(P0[ins])[0]
    # segments that must stay outside: both ends outside the source skin, near the head, and not already
    # crossing the source skin between their ends (cards may pass an edge through the ear on purpose)
    seg = structure.segments
    near_pt = np.zeros(P0.shape[0], bool)
    near_pt[candidates] = True
    seg_check = np.flatnonzero(~inside_src[seg[:, 0]] & ~inside_src[seg[:, 1]] & (near_pt[seg[:, 0]] | near_pt[seg[:, 1]]))
    if seg_check.size:
        crossing_src = balls.segments_inside(P0, seg[seg_check], tets, 0.5 * h)
        seg_check = seg_check[~crossing_src]
    roots = structure.roots
    root_points = np.zeros(0, np.int64)
    root_tri = np.zeros(0, np.int64)
    root_bary = np.zeros((0, 3))
    root_off = np.zeros((0, 3))
    if roots.size:
        dist, tri, C, bary = skin.closest(P0[roots])
        on = dist <= root_tolerance * skin.diagonal
        root_points = roots[on]
        root_tri, root_bary = tri[on], bary[on]
        # the root's offset from its closest skin point, in the frame of that triangle (exact under similarities)
        root_off = np.einsum("qd,qkd->qk", P0[root_points] - C[on], skin.frames(root_tri))
    source_lengths = structure.lengths(P0)
    source_arc = structure.arc_length(W @ cage.X) if structure.is_strands else None
    return {"hair_tets": hair_tets, "candidates": candidates, "segments_to_check": seg_check, "inside_src": inside_src,
            "depth_src": depth_src, "root_points": root_points, "root_tri": root_tri, "root_bary": root_bary,
            "root_offset": root_off, "source_lengths": source_lengths, "source_arc": source_arc}


def retarget_hair(source_head, target_head, hair, **kwargs):
    """One-shot form: ``bind_hair(source_head, hair, ...).apply(target_head, ...)``."""
    apply_keys = {"energy", "iterations", "tol", "repair", "repair_rounds"}
    apply_kw = {k: kwargs.pop(k) for k in list(kwargs) if k in apply_keys}
    return bind_hair(source_head, hair, **kwargs).apply(target_head, **apply_kw)
