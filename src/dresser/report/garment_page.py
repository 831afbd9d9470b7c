"""The QA page of a garment transferred onto bodies: source and results in 3D, clearance, normals, edge lengths and
the crossings the QA counts."""

from __future__ import annotations

import numpy as np

from ..geometry.normals import face_normals
from ..geometry.surface import Surface
from .measures import angles, per_vertex_mean, signed_clearance
from .page import Layer, Page, Result, clearance_coloring, degrees_coloring, ratio_coloring
from .palette import BODY, CLOTH_THROUGH, GARMENT, INSIDE, SKIN_THROUGH, STEP1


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
    n0 = face_normals(G.V, G.F)
    l0 = np.linalg.norm(G.V[E[:, 1]] - G.V[E[:, 0]], axis=1)
    for label, target, res in results:
        V = np.asarray(res.garment.V, np.float64)
        rep = res.report
        skin = Surface.from_mesh(target, mask=np.ones(target.n_faces, bool))
        clearance = signed_clearance(skin, V)
        dev = angles(n0, face_normals(V, G.F))
        l1 = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
        ratio = np.where(l0 > 0, l1 / np.where(l0 > 0, l0, 1), 1.0)
        inside = np.flatnonzero(clearance < 0)
        garment = Layer("res-garment", "transferred garment", "mesh", V, G.F, GARMENT)
        garment.values = {"clearance": clearance, "deviation": per_vertex_mean(V.shape[0], G.F, dev),
                          "length": per_vertex_mean(V.shape[0], E, ratio)}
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
                          angles(n0, face_normals(step1, G.F)), None))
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
