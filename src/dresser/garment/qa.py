"""The QA report of a transferred garment: penetrating vertices, body/garment crossings both ways and
self-intersections (source, before the repairs, final), contacts violated, clearance, normal deviation, edge-length
ratios, the tight fit, the solve and the repairs; and the QA spots, where crossings are left."""

from __future__ import annotations

import numpy as np

from ..geometry.normals import face_normals
from .repair import crossing_keys


def qa_report(binding, V, step1, skin, d_q, energies, fixes, layer_fixes, contacts, solve_info, checks, body, cr_body,
              cr_self, before_keys=None):
    """The QA figures of the garment at ``V (k, 3)`` on ``body`` (with its ``skin``), and its QA spots.

    ``step1 (k, 3)``: step 1's positions; ``d_q (k, 3)``: step 1's offset directions; ``fixes`` /
    ``layer_fixes``: the repairs' counts (:func:`~dresser.garment.repair.run_repairs`); ``checks``: the inside
    tests (``step1_inside``, ``final_in (k,) bool``, ``inside_tests``, ``lower_bound (k,)``); ``cr_body`` /
    ``cr_self``: the body/garment and self crossings at ``V``; ``before_keys``: the self crossings' keys before the
    repairs. An outfit's report has a part per garment and per garment pair (:func:`.outfit.breakdown`).

    Returns (report, spots): the report dict, and name -> (q, 3) points where crossings are left."""
    G = binding.garment

    def normals(P):
        return face_normals(np.ascontiguousarray(P, np.float64), G.F)

    n0 = normals(G.V)

    def deviation(P):
        a = np.degrees(np.arccos(np.clip((normals(P) * n0).sum(axis=1), -1.0, 1.0)))
        return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95))}

    min_clearance = _min_clearance(skin, V, checks["final_in"], checks["lower_bound"])
    E = binding.structure.segments
    l0 = np.linalg.norm(G.V[E[:, 1]] - G.V[E[:, 0]], axis=1)
    l1 = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
    ratio = l1[l0 > 0] / l0[l0 > 0]
    tight_res = 0.0
    if binding.tight.size:
        r = np.einsum("ki,ki->k", V[binding.tight] - step1[binding.tight], d_q[binding.tight])
        tight_res = float(np.sqrt(np.mean(r * r)))
    keys = crossing_keys(cr_self, G.n_vertices, G.F.shape[0])
    new_self = int((~np.isin(keys, binding.source_self[0])).sum())
    violations = contacts.count_violations(V, tol=1e-6 * binding.margin)
    spots = qa_spots(body.V, V, cr_body, cr_self)
    before = fixes["before"]
    left = fixes["left"]
    report = {
        "vertices": int(V.shape[0]),
        "penetrating_vertices": {"source": int(binding.scaling.inside_source.sum()),
                                 "step1": checks["step1_inside"],
                                 "final": int(checks["final_in"].sum())},
        "crossing_edges": {"final": left["garment_edges"]},
        "body_garment_crossings": {
            "source": binding.source_body_crossings,
            "before_repair": before["body_edges"] + before["garment_edges"],
            "final": left["body_edges"] + left["garment_edges"],
            "body_edges_through_garment": {"before_repair": before["body_edges"], "final": left["body_edges"]},
            "garment_edges_through_body": {"before_repair": before["garment_edges"],
                                           "final": left["garment_edges"]}},
        "self_intersections": {"source": binding.source_self[1], "final": cr_self.count, "new": new_self,
                               "new_before_repair": layer_fixes["new_before_repair"]},
        "layer_pairs": {"pairs": int(binding.layers.face.size), "violated": violations["layers"]},
        "covered_body_vertices": {"pairs": int(binding.coverage.face.size), "violated": violations["coverage"]},
        "rigid_parts": {"count": int(binding.parts.count),
                        "lifted": int(np.count_nonzero(layer_fixes.get("part_lifts", [])))},
        "inside_tests": {"vertex_tests": checks["inside_tests"], "vertices": int(V.shape[0])},
        "min_clearance": min_clearance,
        "margin": binding.margin,
        "normal_deviation_deg": deviation(V),
        "normal_deviation_deg_step1": deviation(step1),
        "tight_vertices": int(binding.tight.size),
        "tight_fit_residual": tight_res,
        "edge_length_ratio": {"p05": float(np.percentile(ratio, 5)), "median": float(np.median(ratio)),
                              "p95": float(np.percentile(ratio, 95))},
        "energy": energies,
        "solve": solve_info,
        "verification": {k: v for k, v in fixes.items() if k not in ("before", "left")},
        "layer_repair": layer_fixes,
        "reference_bones": {"kept": int(binding.scaling.refs.bone.size), "dropped": list(binding.scaling.refs.dropped)},
        "off_ray_vertices": int(binding.scaling.off_ray.sum()),
    }
    if binding.owner is not None:
        from .outfit import breakdown, layer_order

        bad_layers = contacts.violated(V, 1e-6 * binding.margin, contacts.layer_rows)
        report["garments"], report["garment_pairs"] = breakdown(binding, V, cr_self, cr_body, checks["final_in"],
                                                                bad_layers, before_keys)
        report["layer_order"] = layer_order(binding)
        spots["between_garments"] = between_points(binding.owner, binding.garment.F, V, cr_self)
    return report, spots


def between_points(owner, F, V, self_cr):
    """(q, 3) points where an outfit's garments cross each other (an edge of one through a triangle of another)."""
    e, tri = self_cr.pairs()
    t = np.concatenate([self_cr.a_t, self_cr.b_t])
    across = owner[e[:, 0]] != owner[F[tri, 0]] if e.size else np.zeros(0, bool)
    return _crossing_points(V, e[across], t[across])


def _min_clearance(skin, V, inside, lower_bound, first=256):
    """The smallest signed distance of the points ``V`` to the skin (negative inside), exact: the points inside and
    the ``first`` with the smallest lower bounds (``lower_bound``: bounds of the distance to the hole-filled skin,
    which is never farther than the skin) are measured, then every other point whose bound is below the best found."""
    idx = np.union1d(np.flatnonzero(inside), np.argsort(lower_bound, kind="stable")[:first])
    d = skin.distance(V[idx])
    d[inside[idx]] *= -1.0
    best = float(d.min())
    more = np.setdiff1d(np.flatnonzero(lower_bound < best), idx)
    if more.size:
        best = min(best, float(skin.distance(V[more]).min()))
    return best


def qa_spots(body_V, V, body_cr, self_cr):
    """QA spots: where skin and cloth cross (both ways) and where the cloth crosses itself, (q, 3) each."""
    e_self, _ = self_cr.pairs()
    return {"body_crossings": np.concatenate([_crossing_points(body_V, body_cr.a_edges, body_cr.a_t),
                                              _crossing_points(V, body_cr.b_edges, body_cr.b_t)]),
            "self_intersections": _crossing_points(V, e_self, np.concatenate([self_cr.a_t, self_cr.b_t]))}


def _crossing_points(V, edges, t):
    """(q, 3) points where the edges ``edges (q, 2)`` (vertices of ``V``) cross, at parameters ``t``."""
    if edges.shape[0] == 0:
        return np.zeros((0, 3))
    a, b = V[edges[:, 0]], V[edges[:, 1]]
    return a + t[:, None] * (b - a)
