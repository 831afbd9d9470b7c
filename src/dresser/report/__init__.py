"""Self-contained HTML QA reports: a 3D view of source, target and result, the QA numbers, histograms.

``hair_page(binding, [(label, target_head, result), ...])`` and ``garment_page(binding, [(label, target_body,
result), ...])`` build a :class:`~dresser.report.page.Page`; ``write_page(path, page, inputs)`` writes it
atomically. Everything shown is computed here from the geometry (per point or per face), so the colours and the
histograms are the same measures the QA report summarizes.
"""

from __future__ import annotations

import numpy as np
import igl

from ..geometry.surface import Surface
from ..model import Curves
from .page import Layer, Page, Result, clearance_coloring, degrees_coloring, ratio_coloring

__all__ = ["hair_page", "garment_page", "files_page", "write_page", "Page"]

HEAD, HAIR, BODY, GARMENT, STEP1 = "#dcc3ad", "#5b3a24", "#d9c1ad", "#3f6e9e", "#9a7fb8"
INSIDE, TUCKED = "#e0102f", "#f39c12"
SKIN_THROUGH, CLOTH_THROUGH = "#ff00c8", "#00c8ff"  # QA spots of a garment: body/garment and cloth/cloth crossings


def write_page(path, page, inputs=()):
    """Write ``page`` as one HTML file, atomically; refuses to overwrite an input."""
    from ..io._common import refuse_overwriting_inputs, write_text

    refuse_overwriting_inputs(path, inputs)
    write_text(path, page.html())


def _angles(A, B):
    """Angles in degrees between the rows of ``A`` and ``B`` (zero-length rows give 0)."""
    na, nb = np.linalg.norm(A, axis=1), np.linalg.norm(B, axis=1)
    ok = (na > 0) & (nb > 0)
    c = np.ones(A.shape[0])
    c[ok] = (A[ok] * B[ok]).sum(axis=1) / (na[ok] * nb[ok])
    return np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))


def _per_vertex(n, index, values):
    """Mean over the elements (rows of ``index``) touching each vertex of per-element ``values``."""
    idx = np.asarray(index)
    w = np.repeat(np.asarray(values, np.float64), idx.shape[1])
    s = np.bincount(idx.ravel(), weights=w, minlength=n)
    c = np.bincount(idx.ravel(), minlength=n)
    return np.where(c > 0, s / np.maximum(c, 1), 0.0)


def _signed_clearance(surface, Q):
    d = surface.closest(Q)[0]
    d[surface.inside(Q)] *= -1.0
    return d


def _face_normals(V, F):
    return igl.per_face_normals(np.ascontiguousarray(V, np.float64), np.ascontiguousarray(F, np.int64),
                                np.zeros(0))


# ----------------------------------------------------------------------------------------------------------------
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

    A target head of another topology than the source is measured on its own skin (``target_group``, or its
    largest connected piece)."""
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
        clearance = _signed_clearance(skin_t, P[pts])
        if strands:
            dev_el = _angles(P0[seg_all[:, 1]] - P0[seg_all[:, 0]], P[seg_all[:, 1]] - P[seg_all[:, 0]])
            dev_pt = _per_vertex(P.shape[0], seg_all, dev_el)
            hair_layer = Layer("res-hair", "retargeted hair", "strands", P[pts], counts=counts, color=HAIR)
        else:
            dev_el = _angles(_face_normals(P0, hair.F), _face_normals(P, hair.F))
            dev_pt = _per_vertex(P.shape[0], hair.F, dev_el)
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


# ----------------------------------------------------------------------------------------------------------------
def garment_page(binding, results, *, title="dresser garment transfer"):
    """Page for a garment on its source body and its transfers ``results`` = [(label, target_body, GarmentResult)]."""
    G = binding.garment
    body = binding.source_body
    page = Page(title, "Source body and garment on the left, each target body with the transferred garment on the "
                       "right (step 1, proportional scaling, is a hidden layer). Red points are garment vertices "
                       "inside the target skin, magenta points where skin and cloth cross as surfaces (an edge of one "
                       "through a triangle of the other), cyan points where the garment crosses itself; on the "
                       "source they show what the source fit itself does.")
    page.source_label = "source body"
    page.source.append(Layer("src-body", "source body", "mesh", body.V, body.F, BODY, skin=True))
    page.source.append(Layer("src-garment", "source garment", "mesh", G.V, G.F, GARMENT))
    src_spots = binding.source_points
    page.source.append(Layer("src-body-x", f"skin through cloth ({len(src_spots['body_crossings'])})", "points",
                             src_spots["body_crossings"], color=SKIN_THROUGH, size=6))
    page.source.append(Layer("src-self-x", f"cloth through cloth ({len(src_spots['self_intersections'])})", "points",
                             src_spots["self_intersections"], color=CLOTH_THROUGH, size=6))
    page.colorings = {"clearance": clearance_coloring(3 * binding.margin, " (red: inside)"),
                      "deviation": degrees_coloring("normal deviation from the source (deg)"),
                      "length": ratio_coloring("edge length ratio")}
    E = binding.structure.segments
    n0 = _face_normals(G.V, G.F)
    l0 = np.linalg.norm(G.V[E[:, 1]] - G.V[E[:, 0]], axis=1)
    for label, target, res in results:
        V = np.asarray(res.garment.V, np.float64)
        rep = res.report
        skin = Surface.from_mesh(target, mask=np.ones(target.n_faces, bool))
        clearance = _signed_clearance(skin, V)
        dev = _angles(n0, _face_normals(V, G.F))
        l1 = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
        ratio = np.where(l0 > 0, l1 / np.where(l0 > 0, l0, 1), 1.0)
        inside = np.flatnonzero(clearance < 0)
        garment = Layer("res-garment", "transferred garment", "mesh", V, G.F, GARMENT)
        garment.values = {"clearance": clearance, "deviation": _per_vertex(V.shape[0], G.F, dev),
                          "length": _per_vertex(V.shape[0], E, ratio)}
        spots = res.spots
        body_x = spots.get("body_crossings", np.zeros((0, 3)))
        self_x = spots.get("self_intersections", np.zeros((0, 3)))
        layers = [Layer("tgt-body", "target body", "mesh", target.V, target.F, BODY, skin=True), garment,
                  Layer("res-inside", f"inside the skin ({inside.size})", "points", V[inside], color=INSIDE, size=7),
                  Layer("res-body-x", f"skin through cloth ({len(body_x)})", "points", body_x, color=SKIN_THROUGH,
                        size=7),
                  Layer("res-self-x", f"cloth through cloth ({len(self_x)})", "points", self_x, color=CLOTH_THROUGH,
                        size=7)]
        hists = [("normal deviation from the source (final)", "degrees", dev, None)]
        if res.step1 is not None:
            step1 = np.asarray(res.step1, np.float64)
            layers.insert(2, Layer("res-step1", "step 1 (proportional scaling)", "mesh", step1, G.F, STEP1,
                                   visible=False))
            hists.append(("normal deviation from the source (step 1 baseline)", "degrees",
                          _angles(n0, _face_normals(step1, G.F)), None))
        hists += [("edge length ratio (final / source)", "ratio", ratio[l0 > 0], 1.0),
                  ("clearance to the target skin (negative = inside)", "body units", clearance, binding.margin)]
        pen, dev_r, dev1 = rep["penetrating_vertices"], rep["normal_deviation_deg"], rep["normal_deviation_deg_step1"]
        bg, sx = rep["body_garment_crossings"], rep["self_intersections"]
        headline = [
            ("vertices", rep["vertices"]), ("inside the skin: final", pen["final"]), ("inside: step 1", pen["step1"]),
            ("inside: source", pen["source"]),
            ("skin/cloth crossings: final / before repair / source",
             f"{bg['final']} / {bg['before_repair']} / {bg['source']}"),
            ("self-intersections: final / source (new before repair)",
             f"{sx['final']} / {sx['source']} ({sx['new_before_repair']})"),
            ("layer pairs violated / kept", f"{rep['layer_pairs']['violated']} / {rep['layer_pairs']['pairs']}"),
            ("min clearance", rep["min_clearance"]), ("margin", rep["margin"]),
            ("normal deviation median / p95 (deg)", f"{dev_r['median']:.3g} / {dev_r['p95']:.3g}"),
            ("step 1 normal deviation median / p95", f"{dev1['median']:.3g} / {dev1['p95']:.3g}"),
            ("edge length ratio median", rep["edge_length_ratio"]["median"]),
            ("tight vertices / fit residual", f"{rep['tight_vertices']} / {rep['tight_fit_residual']:.3g}"),
            ("seconds (bind + apply)", round(sum(rep["timings_s"].values()), 3)),
        ]
        page.results.append(Result(label, layers, headline, rep, hists))
    return page


# ----------------------------------------------------------------------------------------------------------------
PALETTE = (HEAD, HAIR, GARMENT, STEP1, "#4d8f5a", "#8c6d1f")


def files_page(paths):
    """A page showing result files together (``dresser render RESULT [CONTEXT ...]``): one layer per file. The
    first file is the result (hair brown, or a garment blue unless its name says hair); the others are context
    (heads, bodies) drawn in skin colour."""
    from pathlib import Path

    from .. import io
    from ..errors import UnsupportedError

    page = Page("dresser: " + ", ".join(Path(p).name for p in paths))
    layers = []
    for i, p in enumerate(paths):
        obj = io.read(p)
        name = Path(p).name
        lid = f"file-{i}"
        if isinstance(obj, Curves):
            layers.append(Layer(lid, name, "strands", obj.P, counts=obj.counts, color=HAIR if i == 0 else STEP1))
        elif hasattr(obj, "F"):
            color = (HAIR if "hair" in name.lower() else GARMENT) if i == 0 else HEAD
            # vertices no face uses would only widen the picture's frame
            used, F = np.unique(obj.F, return_inverse=True)
            layers.append(Layer(lid, name, "mesh", np.asarray(obj.V)[used], F.reshape(-1, 3), color, skin=(i > 0)))
        else:
            raise UnsupportedError(f"{p}: holds a {type(obj).__name__}; only meshes and curves can be drawn")
    page.results.append(Result("files", layers, [], {}, []))
    return page
