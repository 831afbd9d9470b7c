"""Hair across head topologies checked exactly (issue 35): after a retarget, no hair point is newly inside the target
skin and no hair segment newly passes through it, by the tests' own exact segment-triangle test
(tests/crossings.py, orientation predicates) and winding numbers, not the pipeline's report. The pipeline's own QA
must agree with that test."""

from __future__ import annotations

import igl
import numpy as np
import pytest

from crossings import segment_crossings
from dresser.model import Curves, hair_points


def _segments(hair):
    if isinstance(hair, Curves):
        return hair.segments()
    F = np.asarray(hair.F)
    return np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1), axis=0)


def _closed(V, F):
    """The skin with every hole capped by a fan from its boundary loop's centroid (the solid the inside test is
    about: heads are open at the neck, the eyes, the mouth), its pieces welded where their vertices coincide (a
    head split along UV seams)."""
    V, weld = np.unique(np.asarray(V, np.float64), axis=0, return_inverse=True)
    F = weld.ravel()[F]
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 2] != F[:, 0])]
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    key = np.sort(E, axis=1)
    _, inv, count = np.unique(key, axis=0, return_inverse=True, return_counts=True)
    border = E[count[inv.ravel()] == 1]  # directed as their one triangle has them
    nxt = dict(zip(border[:, 0].tolist(), border[:, 1].tolist()))
    V, caps = [np.asarray(V, np.float64)], []
    n = V[0].shape[0]
    while nxt:
        start = next(iter(nxt))
        loop = [start]
        while nxt.get(loop[-1], start) != start:
            loop.append(nxt.pop(loop[-1]))
        nxt.pop(loop[-1], None)
        c = V[0][loop].mean(axis=0)
        V.append(c[None])
        caps += [[b, a, n] for a, b in zip(loop, loop[1:] + loop[:1])]
        n += 1
    return np.vstack(V), np.vstack([F, np.asarray(caps, np.int64).reshape(-1, 3)])


def _through(V, F, P, E, roots, root_tol):
    """(points inside (k,), segments through the skin V, F or with an end inside (e,)): inside by the winding number
    of the capped skin; each segment a-b tested against the skin's own triangles, its crossings counted
    (tests/crossings.py). Roots are on the scalp within ``root_tol``, either side: their own inside test is the QA's
    root check; a segment from a root is tested from ``root_tol`` along it on (a root touching the scalp), and from a
    root inside the skin it may cross the skin once, on its way out."""
    Vc, Fc = _closed(V, F)
    P = np.ascontiguousarray(P, np.float64)
    inside = igl.fast_winding_number(Vc, Fc, P) > 0.5
    is_root = np.zeros(P.shape[0], bool)
    is_root[roots] = True
    allowed = np.zeros(E.shape[0], np.int64)  # crossings on the way out of a root inside the skin
    for end in (0, 1):
        allowed += is_root[E[:, end]] & inside[E[:, end]]
    inside[roots] = False
    # segments from a root start root_tol along them (shorter ones lie within the root's tolerance: not tested)
    Q = [P]
    S = E.copy()
    keep = np.ones(E.shape[0], bool)
    for end, other in ((0, 1), (1, 0)):
        at = np.flatnonzero(is_root[E[:, end]])
        d = P[E[at, other]] - P[E[at, end]]
        n = np.linalg.norm(d, axis=1)
        keep[at[n <= root_tol]] = False
        S[at, end] = P.shape[0] + sum(q.shape[0] for q in Q[1:]) + np.arange(at.size)
        Q.append(P[E[at, end]] + d * (root_tol / np.maximum(n, 1e-300))[:, None])
    Q = np.vstack(Q)
    sel = np.flatnonzero(keep)
    key = S[sel, 0] * Q.shape[0] + S[sel, 1]
    edges, _ = segment_crossings(Q, S[sel], V, F)
    k_edges, counts = np.unique(edges[:, 0] * Q.shape[0] + edges[:, 1], return_counts=True)
    where = np.minimum(np.searchsorted(k_edges, key), max(k_edges.size - 1, 0))
    found = (k_edges.size > 0) & (k_edges[where] == key) if k_edges.size else np.zeros(key.size, bool)
    crossings = np.zeros(E.shape[0], np.int64)
    crossings[sel[found]] = counts[where[found]]
    return inside, (crossings > allowed) | inside[E[:, 0]] | inside[E[:, 1]]


CASES = [("hair/tressfx_head_max4/head_max4.obj", "hair/tressfx_head_max4/hair_free_16_guide.tfx", "mh_head_01_cauc_male"),
         ("hair/tressfx_head_max4/head_max4.obj", "hair/tressfx_head_max4/hair_free_16_guide.tfx", "mh_head_07_child"),
         ("hair/tressfx_head_max4/head_max4.obj", "hair/tressfx_head_max4/hair_pulled_16_guide.tfx", "ict_head_00_neutral"),
         # a tucked root at the neck cut: its segment was judged by neither the QA nor the repair
         ("hair/tressfx_head_max4/head_max4.obj", "hair/tressfx_head_max4/hair_pulled_16_guide.tfx", "mh_head_07_child"),
         ("heads/mh_head_00_base.obj", "hair/makehuman_cards/short02_on_mh_head_00_base.obj", "ict_head_00_neutral")]


@pytest.mark.parametrize("source, hair, target", CASES, ids=[f"{h.split('/')[-1]}->{t}" for _, h, t in CASES])
def test_hair_onto_a_head_of_another_topology_enters_the_skin_nowhere_new(data, tmp_path, source, hair, target):
    from dresser.geometry.skin import find_skin
    from dresser.jobs import HairJob
    from dresser.jobs import hair as steps

    job = HairJob(source_head=str(data / source), target_head=[str(data / f"heads/{target}.obj")],
                  hair=str(data / hair), output=str(tmp_path / "out.obj"))
    prepared = steps.prepare(job, *steps.read(job))
    binding = steps.bind(prepared)
    res, rep = steps.onto(prepared, binding, 0)
    E = _segments(prepared.hair)
    src = prepared.source
    src_F = src.F[binding.skin_mask[src.triangle_face]]
    tgt = prepared.targets[0]
    tgt_F = tgt.F[find_skin(tgt).mask[tgt.triangle_face]]
    P0, P = np.asarray(hair_points(prepared.hair)), np.asarray(hair_points(res.hair))
    tol = binding.params["root_tolerance"]
    in0, x0 = _through(src.V, src_F, P0, E, binding.root_points, tol * binding.skin.diagonal)
    in1, x1 = _through(tgt.V, tgt_F, P, E, binding.root_points, rep["root_offset"]["tolerance"])
    assert not (in1 & ~in0).any(), f"{int((in1 & ~in0).sum())} hair points newly inside the skin"
    assert not (x1 & ~x0).any(), f"{int((x1 & ~x0).sum())} hair segments newly through the skin"
    assert rep["penetrating_points"]["new"] == 0 and rep["crossing_segments"]["after_repair"] == 0
    assert rep["root_offset"]["off_scalp"] == 0
