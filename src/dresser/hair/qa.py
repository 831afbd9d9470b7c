"""The QA report of a retargeted groom: penetrating points and crossing segments (before and after the repair),
roots on the scalp, length ratios, inverted cage tets, timings."""

from __future__ import annotations

import numpy as np

from ..geometry.lookup import find_sorted
from .repair import segments_inside


def qa_report(binding, P, skin_t, balls, scale, h, info, residual, inside_before, seg_before, counts, state):
    s = binding.structure
    cand = binding.candidates
    inside_after = np.zeros(P.shape[0], bool)
    if state is None:
        inside_after[cand] = balls.inside_at(P, cand, binding.tets)
        seg_after = segments_inside(binding, P, balls, h, np.arange(binding.segments_to_check.size))
    else:
        # the repair kept these exact for the points it checks; the rest (tucked points, pinned roots) here
        inside_after = state["point_in"].copy()
        retest = np.zeros(P.shape[0], bool)
        retest[binding.inside_src] = True
        # tucked points tested where they ended (and not moved since)
        known = ~np.isnan(state["tucked_dist"])
        inside_after[state["tucked"][known]] = state["tucked_in"][known]
        retest[state["tucked"][known]] = False
        if state["root_in"] is not None:
            # pinned roots do not move after they were placed: their tests then stay final (tucked or not)
            roots = binding.root_points
            inside_after[roots] = state["root_in"]
            retest[roots[state["root_known"]]] = False
            retest[roots[~state["root_known"]]] = True
        rest = cand[retest[cand]]
        inside_after[rest] = balls.inside_at(P, rest, binding.tets)
        not_cand = np.ones(P.shape[0], bool)
        not_cand[cand] = False
        inside_after[not_cand] = False
        seg_after = state["seg_in"]
    new = inside_after & ~binding.inside_src
    seg_check = binding.segments_to_check
    tucked = np.flatnonzero(binding.inside_src)
    deeper = 0
    known_roots = state is not None and state.get("root_dist") is not None
    if tucked.size:
        dist = np.full(tucked.size, np.nan)
        if state is not None:  # the repair's tucked points are QA's but the pinned roots, both ascending
            dist[np.searchsorted(tucked, state["tucked"])] = state["tucked_dist"]
        if known_roots:  # tucked roots: their offset from their scalp point bounds their depth
            dist = np.where(np.isnan(dist), _root_distances(binding, state, tucked), dist)
        miss = np.flatnonzero(np.isnan(dist))
        if miss.size:
            dist[miss] = skin_t.closest(P[tucked[miss]])[0]
        ins = inside_after[tucked]
        deeper = int((ins & (dist > binding.depth_src[tucked] * scale * (1 + 1e-3) + 1e-9)).sum())
    diag = skin_t.diagonal
    if binding.root_points.size:
        root_d = state["root_dist"].copy() if known_roots else np.full(binding.root_points.size, np.nan)
        miss = np.flatnonzero(np.isnan(root_d))
        if miss.size:
            root_d[miss] = skin_t.closest(P[binding.root_points[miss]])[0]
        tol = binding.params["root_tolerance"] * diag
        roots = {"on_scalp": int(binding.root_points.size), "median": float(np.median(root_d)),
                 "max": float(root_d.max()), "max_relative_to_diagonal": float(root_d.max() / diag),
                 "tolerance": float(tol), "off_scalp": int((root_d > tol * (1 + 1e-6)).sum())}
    else:
        roots = {"on_scalp": 0, "median": 0.0, "max": 0.0, "max_relative_to_diagonal": 0.0,
                 "tolerance": float(binding.params["root_tolerance"] * diag), "off_scalp": 0}
    lengths = s.strand_lengths(P) if s.is_strands else s.lengths(P)
    ok = binding.source_lengths > 0
    ratio = lengths[ok] / binding.source_lengths[ok]
    q = binding.cage.stats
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
        "penetrating_points": {"source": int(binding.inside_src.sum()), "before_repair": int(inside_before.sum()),
                               "after_repair": int(inside_after.sum()), "new": int(new.sum())},
        "crossing_segments": {"checked": int(seg_check.size), "before_repair": int(seg_before.sum()),
                              "after_repair": int(seg_after.sum())},
        "deeper_than_proportional": deeper,
        "root_offset": roots,
        # strands of one point have no length: then there is no ratio to give (None)
        "length_ratio": {"p05": _percentile(ratio, 5), "median": _percentile(ratio, 50),
                         "p95": _percentile(ratio, 95),
                         "median_over_head_scale": None if not ratio.size else float(np.median(ratio) / scale),
                         "pieces": int(ratio.size)},
        "repair": counts,
        "head_bbox_diagonal": diag,
        "source_skin": binding.params.get("skin"),
    }


def _root_distances(binding, state, idx):
    """(len(idx),) per point ``idx`` (ascending): the distance bound of each placed root (its offset from its own scalp
    point, which bounds its distance to the skin), NaN for other points and for roots the repair pushed out or
    capped at the tolerance (those are measured)."""
    out = np.full(idx.size, np.nan)
    roots = binding.root_points  # ascending (strand roots)
    if roots.size and idx.size:
        at, hit = find_sorted(roots, idx)
        out[hit] = state["root_dist"][at[hit]]
    return out


def _percentile(values, q):
    """The ``q``-th percentile of ``values``, or None for none."""
    return float(np.percentile(values, q)) if values.size else None
