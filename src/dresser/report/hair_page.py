"""The QA page of a groom retargeted onto heads: source and results in 3D, clearance, length and direction."""

from __future__ import annotations

import numpy as np

from ..geometry.normals import face_normals
from ..geometry.surface import Surface
from ..model import Curves
from .measures import angles, per_vertex_mean, signed_clearance
from .page import Layer, Page, Result, clearance_coloring, degrees_coloring, ratio_coloring
from .palette import HAIR, HEAD, INSIDE, TUCKED


def _display_strands(structure, n_points, max_points):
    """Points shown for a groom and the point count of each shown strand: every k-th strand when there are more
    than ``max_points`` points."""
    counts = np.diff(structure.offsets)
    if n_points <= max_points:
        return np.arange(n_points), counts, 1
    k = int(np.ceil(n_points / max_points))
    keep = (structure.piece % k) == 0
    return np.flatnonzero(keep), counts[::k], k


def hair_page(binding, results, *, title="dresser hair retarget", max_points=300_000, target_group=None):
    """Page for one groom on its source head and its retargets ``results`` = [(label, target_head, HairResult)].

    A target head of another topology than the source is measured on its own skin (``target_group``, or the skin
    found by itself, :func:`~dresser.geometry.skin.find_skin`)."""
    from ..geometry import same_topology

    s = binding.structure
    hair = binding.hair
    P0 = np.asarray(hair.P if isinstance(hair, Curves) else hair.V, np.float64)
    strands = s.is_strands
    page = Page(title, "Source head and hair on the left, each target head with the retargeted hair on the right. "
                       "Red points are hair points inside the target skin that were outside the source skin.")
    head = binding.source_head
    page.source_label = "source head"
    page.source.append(Layer("src-head", "source head", "mesh", head.V, head.F, HEAD, skin=True))
    if strands:
        pts, counts, k = _display_strands(s, P0.shape[0], max_points)
        shown = "" if k == 1 else f" (every {k}th strand shown)"
        page.source.append(Layer("src-hair", "source hair" + shown, "strands", P0[pts], counts=counts, color=HAIR))
    else:
        pts, k = np.arange(P0.shape[0]), 1
        page.source.append(Layer("src-hair", "source hair cards", "mesh", P0, hair.F, HAIR))
    diag = binding.skin.diagonal
    ref = 0.01 * diag
    page.colorings = {"clearance": clearance_coloring(ref, " (red: inside)"),
                      "length": ratio_coloring("strand length ratio / head scale"),
                      "deviation": degrees_coloring("segment direction change (deg)" if strands
                                                    else "card normal change (deg)")}
    seg_all = s.segments
    for label, target, res in results:
        P = np.asarray(res.hair.P if isinstance(res.hair, Curves) else res.hair.V, np.float64)
        rep = res.report
        if same_topology(binding.source_head, target) is None:
            skin_t = binding.skin.with_positions(np.asarray(target.V, np.float64))
        else:
            skin_t = Surface.from_mesh(target, group=target_group)
        scale = rep["head_scale"]
        inside = np.zeros(P.shape[0], bool)
        cand = binding.candidates
        inside[cand] = skin_t.inside(P[cand])
        new = np.flatnonzero(inside & ~binding.inside_src)
        tucked = np.flatnonzero(binding.inside_src)
        lengths = s.lengths(P)
        ok = binding.source_lengths > 0
        ratio = np.ones_like(lengths)
        ratio[ok] = lengths[ok] / binding.source_lengths[ok] / scale
        clearance = signed_clearance(skin_t, P[pts])
        if strands:
            dev_el = angles(P0[seg_all[:, 1]] - P0[seg_all[:, 0]], P[seg_all[:, 1]] - P[seg_all[:, 0]])
            dev_pt = per_vertex_mean(P.shape[0], seg_all, dev_el)
            hair_layer = Layer("res-hair", "retargeted hair", "strands", P[pts], counts=counts, color=HAIR)
        else:
            dev_el = angles(face_normals(P0, hair.F), face_normals(P, hair.F))
            dev_pt = per_vertex_mean(P.shape[0], hair.F, dev_el)
            hair_layer = Layer("res-hair", "retargeted hair cards", "mesh", P, hair.F, HAIR)
        hair_layer.values = {"clearance": clearance, "length": ratio[s.piece[pts]], "deviation": dev_pt[pts]}
        layers = [Layer("tgt-head", "target head", "mesh", target.V, target.F, HEAD, skin=True), hair_layer,
                  Layer("res-inside", f"new penetrations ({new.size})", "points", P[new], color=INSIDE, size=7),
                  Layer("res-tucked", f"inside on purpose ({tucked.size})", "points", P[tucked], color=TUCKED,
                        visible=False, size=4)]
        pen, roots = rep["penetrating_points"], rep["root_offset"]
        headline = [
            ("points", rep["points"]), (("strands" if strands else "cards"), rep["strands"]),
            ("new penetrations", pen["new"]), ("inside on purpose (source)", pen["source"]),
            ("crossing segments after repair", rep["crossing_segments"]["after_repair"]),
            ("deeper than proportional", rep["deeper_than_proportional"]),
            ("roots on the scalp", roots["on_scalp"]), ("root offset max / diagonal", roots["max_relative_to_diagonal"]),
            ("length ratio median", rep["length_ratio"]["median"]), ("head scale", scale),
            ("length ratio median / scale", rep["length_ratio"]["median_over_head_scale"]),
            ("inverted tets", rep["inverted_tets"]), ("hair points in inverted tets", rep["hair_points_in_inverted_tets"]),
            ("constraint residual max", rep["constraint_residual"]["max"]),
            ("cage vertices / tets", f"{rep['cage']['vertices']} / {rep['cage']['tets']}"),
            ("cage min quality", rep["cage"]["min_quality"]), ("energy / iterations",
                                                              f"{rep['energy']} / {rep['iterations']}"),
            ("seconds (bind + apply)", round(sum(rep["timings_s"].values()), 3)),
        ]
        where = "displayed points" if k > 1 else "points"
        hists = [("strand length ratio / head scale" if strands else "card edge-length sum ratio / head scale",
                  "ratio", ratio[ok], 1.0),
                 (f"clearance to the target skin ({where}; negative = inside)", "head units", clearance, 0.0),
                 (("segment direction change" if strands else "card normal change") + " vs source", "degrees",
                  dev_el, None)]
        page.results.append(Result(label, layers, headline, rep, hists))
    return page
