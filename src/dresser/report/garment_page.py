"""The QA page of a garment transferred onto bodies: source and results in 3D, clearance, normals, edge lengths and
the crossings the QA counts."""

from __future__ import annotations

import numpy as np

from ..geometry.normals import face_normals
from ..geometry.surface import Surface
from .measures import angles, per_vertex_mean, signed_clearance
from .page import Layer, Page, Result, clearance_coloring, degrees_coloring, ratio_coloring
from .palette import BODY, CLOTH_THROUGH, GARMENT, GARMENT_THROUGH, HAIR, INSIDE, SKIN_THROUGH, STEP1


def garment_page(binding, results, *, title="dresser garment transfer", names=None):
    """Page for a garment on its source body and its transfers ``results`` = [(label, target_body, GarmentResult)];
    an outfit's garments each in a colour of their own (``names``: theirs, in order)."""
    G = binding.garment
    body = binding.source_body
    page = Page(title, "Source body and garment on the left, each target body with the transferred garment on the "
                       "right (step 1, proportional scaling, is a hidden layer). Red points are garment vertices "
                       "inside the target skin, magenta points where skin and cloth cross as surfaces (an edge of one "
                       "through a triangle of the other), cyan points where the garment crosses itself; on the "
                       "source they show what the source fit itself does.")
    page.source_label = "source body"
    page.source.append(Layer("src-body", "source body", "mesh", body.V, body.F, BODY, skin=True))
    page.source += _garment_layers(binding, "src-garment", "source garment", G.V, {}, names)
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
        values = {"clearance": clearance, "deviation": per_vertex_mean(V.shape[0], G.F, dev),
                  "length": per_vertex_mean(V.shape[0], E, ratio)}
        garment = _garment_layers(binding, "res-garment", "transferred garment", V, values, names)
        spots = res.spots
        body_x = spots.get("body_crossings", np.zeros((0, 3)))
        self_x = spots.get("self_intersections", np.zeros((0, 3)))
        layers = [Layer("tgt-body", "target body", "mesh", target.V, target.F, BODY, skin=True), *garment,
                  Layer("res-inside", f"inside the skin ({inside.size})", "points", V[inside], color=INSIDE, size=7),
                  Layer("res-body-x", f"skin through cloth ({len(body_x)})", "points", body_x, color=SKIN_THROUGH,
                        size=7),
                  Layer("res-self-x", f"cloth through cloth ({len(self_x)})", "points", self_x, color=CLOTH_THROUGH,
                        size=7)]
        if "between_garments" in spots:  # an outfit: where its garments cross each other
            between = spots["between_garments"]
            layers.append(Layer("res-between-x", f"garment through garment ({len(between)})", "points", between,
                                color=GARMENT_THROUGH, size=8))
        if res.hair is not None:  # --under-hair: the hair the garment goes over, pressed under it
            layers.insert(2, _hair_layer(res.hair))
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
        headline += _outfit_lines(rep)
        if "under_hair" in rep:
            h = rep["under_hair"]
            b, a = h["crossings_before"], h["crossings_after"]
            headline += [("hair through the garment: pressed / before",
                          f"{a['segments'] + a['garment_edges']} / {b['segments'] + b['garment_edges']}"),
                         ("hair points pressed (largest move)", f"{h['points_pressed']} ({h['largest_press']:.3g})")]
        page.results.append(Result(label, layers, headline, rep, hists))
    return page


def _hair_layer(hair, max_points=200_000):
    """The pressed hair as a layer: cards as a mesh, strands as polylines (every k-th strand past ``max_points``)."""
    from ..model import Curves

    if not isinstance(hair, Curves):
        return Layer("res-hair", "hair under the garment (pressed)", "mesh", hair.V, hair.F, HAIR)
    k = max(1, -(-hair.n_points // max_points))
    keep = np.arange(hair.n_curves)[::k]
    off = hair.offsets
    pts = np.concatenate([np.arange(off[c], off[c + 1]) for c in keep]) if keep.size else np.zeros(0, np.int64)
    shown = "" if k == 1 else f" (every {k}th strand shown)"
    return Layer("res-hair", "hair under the garment (pressed)" + shown, "strands", hair.P[pts],
                 counts=np.diff(off)[keep], color=HAIR)


def _garment_layers(binding, key, label, V, values, names):
    """The garment as one layer, or an outfit as one layer per garment (its own vertices and colour)."""
    G = binding.garment
    if binding.owner is None:
        return [Layer(key, label, "mesh", V, G.F, GARMENT, values=values)]
    from pathlib import Path

    from .palette import OUTFIT

    out = []
    for i in range(binding.n_garments):
        verts = np.flatnonzero(binding.owner == i)
        local = np.full(G.n_vertices, -1, np.int64)
        local[verts] = np.arange(verts.size)
        F = local[G.F[binding.owner[G.F[:, 0]] == i]]
        name = Path(str(names[i])).stem if names and i < len(names) else f"garment {i + 1}"
        out.append(Layer(f"{key}-{i + 1}", f"{label}: {name}", "mesh", V[verts], F, OUTFIT[i % len(OUTFIT)],
                         values={k: v[verts] for k, v in values.items()}))
    return out


def _outfit_lines(rep):
    """Headline rows of an outfit (per garment, per pair) and of its stiff pieces."""
    from pathlib import Path

    def name(x):
        return Path(str(x)).name

    rows = []
    for g in rep.get("garments", []):
        sx, dev = g["self_intersections"], g["normal_deviation_deg"]
        rows.append((f"{name(g.get('garment', '?'))}: self-intersections final / source, inside, p95 deviation",
                     f"{sx['final']} / {sx['source']}, {g['inside_skin']}, {dev['p95']:.3g} deg"))
    for p in rep.get("garment_pairs", []):
        c, lp = p["crossings"], p["layer_pairs"]
        rows.append((f"{name(p['a'])} + {name(p['b'])}: crossings final / before repair / source, layer pairs "
                     "violated / kept", f"{c['final']} / {c.get('before_repair', '-')} / {c['source']}, "
                                       f"{lp.get('violated', '-')} / {lp['pairs']}"))
    for i, piece in enumerate(rep.get("rigid_pieces", [])):
        rows.append((f"stiff piece {i + 1} ({piece['vertices']} vertices): placed, scale, bent",
                     f"{'yes' if piece['placed'] else 'no (cloth)'}, {piece['scale']:.3f}, "
                     f"{piece.get('bent_vertices', 0)} vertices up to {100 * piece.get('bent_max', 0):.1f} % of its "
                     "size"))
    return rows
