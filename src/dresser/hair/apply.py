"""Applying a hair binding to one target head: deform the cage, read the hair back, test it against the skin, then
repair (:mod:`.repair`) and measure (:mod:`.qa`).

Data flow::

    apply(binding, target_head)
      X         = solver.solve(target head vertices)            exact at the head vertices (ARAP, Laplacian)
      untangle  = inverted tets released ('flipfree' only)
      P         = W @ X                                         read-back; knots, weights, UVs unchanged
      inside    = the read-back points and segments against the target skin, through the deformed cage's cells
      repair    = roots -> tucked depth -> penetration (points, then segments), with smooth falloff (repair.py)
      report    = QA figures (qa.py)
"""

from __future__ import annotations

import time

import numpy as np

from ..deform.untangle import untangle_released
from ..errors import ValidationError
from ..geometry import check_same_topology
from ..geometry.validate import check_not_collapsed, check_solid
from ..geometry.tracking import CellBalls
from ..kernels.locate import read_back
from .qa import qa_report
from .repair import run_repairs, segments_inside
from .result import HairResult

ENERGIES = ("arap", "laplacian", "flipfree")


def apply(binding, target_head, *, energy="arap", iterations=20, tol=1e-4, repair=True, repair_rounds=10,
          progress=None, target_skin=None):
    """Retarget onto ``target_head`` (same topology as the source head). Returns :class:`HairResult`.

    ``target_skin``: the surface the guarantees are about when ``target_head`` stands in for a head of another
    topology (the source head registered onto it): roots keep their place on the stand-in and go onto the real
    skin; inside tests, push-outs and the QA use the real skin.
    """
    timings = {}
    t0 = time.perf_counter()
    check_same_topology(binding.source_head, target_head, "source head", "target head",
                        hint="heads of different topology need a correspondence first (dresser register)")
    check_solid(target_head.V, "target head")
    check_not_collapsed(target_head, "target head")
    Vt = np.asarray(target_head.V, np.float64)
    hv = binding.cage.head_vertex
    n_head = binding.cage.n_head
    Xc = np.zeros((n_head, 3))
    np.add.at(Xc, hv, Vt)
    Xc /= np.bincount(hv, minlength=n_head)[:, None]
    if energy not in ENERGIES:
        raise ValidationError(f"unknown energy {energy!r}; use one of {', '.join(ENERGIES)}")
    X, info = binding.solver.solve(Xc, iterations=iterations, tol=tol, energy="laplacian" if energy == "laplacian"
                                else "arap", callback=(lambda it, e: progress(f"ARAP {it + 1}")) if progress else None)
    timings["deform"] = time.perf_counter() - t0
    # inverted tets near the hair would mirror hair points; 'flipfree' untangles every inverted tet, releasing
    # head constraints only where they force an inversion (the residual report shows where)
    t = time.perf_counter()
    inverted = binding.solver.inverted(X)
    info["inverted_tets_near_hair"] = int((inverted & binding.hair_tets).sum())
    if energy == "flipfree" and inverted.any():
        X, uinfo = untangle_released(binding.solver, X, info["scale"], binding.params["edge_length"])
        inverted = binding.solver.inverted(X)
        info["untangle"] = uinfo
    info["inverted_tets"] = int(inverted.sum())
    info["energy"] = energy
    info["inverted_tets_near_hair_after"] = int((inverted & binding.hair_tets).sum())
    counts_w = np.bincount(binding.tets, minlength=binding.cage.T.shape[0])
    info["hair_points_in_inverted_tets"] = int(counts_w[inverted].sum())
    timings["untangle"] = time.perf_counter() - t
    t = time.perf_counter()
    P = read_back(binding.W, X)  # W @ X (compiled on both cores: dresser.kernels.locate)
    residual = np.linalg.norm(X[hv] - Vt, axis=1)
    timings["read_back"] = time.perf_counter() - t
    t = time.perf_counter()
    skin_frame = binding.skin.with_positions(Vt)
    skin_t = skin_frame if target_skin is None else target_skin
    scale = info["scale"]
    h = binding.params["edge_length"] * scale
    cand = binding.candidates
    # inside tests through the deformed cage: one query per tet centroid answers for the points near it
    balls = CellBalls(skin_t, X[binding.cage.T].mean(axis=1), X, binding.cage.T)
    inside_before = np.zeros(P.shape[0], bool)
    balls.remember(P.shape[0])
    inside_before[cand] = balls.inside_at(P, cand, binding.tets, remember=True)
    counts = {"roots_moved": 0, "depth_clamped": 0, "points_pushed": 0, "segments_pushed": 0}
    seg_before = segments_inside(binding, P, balls, h, np.arange(binding.segments_to_check.size))
    timings["inside_tests"] = time.perf_counter() - t
    t = time.perf_counter()
    state = None
    if repair:
        P, counts, state = run_repairs(binding, P, skin_t, balls, scale, h, counts, repair_rounds, inside_before,
                                        seg_before, skin_frame, timings)
    timings["repair"] = time.perf_counter() - t
    t = time.perf_counter()
    report = qa_report(binding, P, skin_t, balls, scale, h, info, residual, inside_before, seg_before, counts, state)
    timings["qa"] = time.perf_counter() - t
    report["timings_s"] = {**{f"bind_{k}": v for k, v in binding.timings.items()}, **timings}
    return HairResult(binding.hair.with_points(P), report, X)

