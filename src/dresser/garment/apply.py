"""Applying a garment binding to one body: step 1, step 2, the rigid parts, then the repairs (:mod:`.repair`) and the
QA (:mod:`.qa`) (Brouet, Sheffer, Boissieux, Cani 2012).

Data flow::

    apply(binding, target_body, target_skeleton)               per body (same topology as the source body)
      p^      = step 1 (proportional scaling)
      p~      = step 2: local-global E_shape + E_rl + E_fit; every contact row that is violated (Brouet et al.'s
                reference constraint, the real skin, coverage, layers) joins an active set of penalties solved
                with the shape (ADMM), so corrections are smoothed by the shape term instead of pushed in afterwards
      parts   placed rigidly on their hosts
      repairs = folds smoothed, new self-intersections pushed apart (the outer layer outward), the parts seated
                again, then the body as surfaces until clean, in a few passes with the body last (repair.py)
      report  = QA figures (qa.py)

Per body only the right-hand sides, the directions, the active set (refactored a few times at most) and the
tests change. Inside tests go through one :class:`InsideTracker` per body, which re-tests only vertices that moved
farther than their distance to the skin since their last test.
"""

from __future__ import annotations

import time

import numpy as np

from ..errors import ValidationError
from ..geometry import check_same_topology
from ..geometry.intersections import CrossingTracker
from ..geometry.tracking import InsideTracker
from ..geometry.validate import check_not_collapsed, check_same_bones, check_solid
from .contact import Contacts, vertex_normals
from .qa import qa_report
from .repair import crossing_keys, run_repairs
from .result import GarmentResult
from .shape import ConstrainedSolve

W_RL, W_FIT = 0.05, 10.0  # default weights of E_rl and E_fit (E_shape has weight 1)
#: contact penalty weight relative to the shape stiffness of the row's vertices, times the square of the garment's
#: mean edge over the body's (at most RHO_MAX): see contact_weight
RHO, RHO_MAX = 0.07, 0.3


def apply(binding, target_body, target_skeleton, *, iterations=25, w_rl=W_RL, w_fit=W_FIT):
    """Transfer the bound garment onto ``target_body`` (same topology as the source body) posed by
    ``target_skeleton`` (same bones as the source skeleton). Returns :class:`GarmentResult`.

    Parameters
    ----------
    binding : GarmentBinding
    iterations : int
        Local-global iterations of step 2 (at least one).
    w_rl, w_fit : float
        Weights of E_rl and E_fit (E_shape has weight 1); a system for weights other than the binding's is built
        and kept on first use.
    """
    timings = {}
    t = time.perf_counter()
    check_same_topology(binding.source_body, target_body, "source body", "target body")
    check_solid(target_body.V, "target body")
    check_not_collapsed(target_body, "target body")
    if int(iterations) < 1:
        raise ValidationError(f"step 2 needs at least one iteration, got {iterations}")
    check_same_bones(binding.source_skeleton, target_skeleton)
    system = binding.system(w_rl, w_fit)
    step1, p_m, d_b, d_q = binding.scaling.apply(target_body, target_skeleton, details=True)
    timings["step1"] = time.perf_counter() - t
    t = time.perf_counter()
    skin = binding.skin.with_positions(target_body.V)
    body_N = vertex_normals(target_body.V, binding.body_F)
    # stiff pieces: step 1 replaced by each piece's scaled copy, off the body as a whole where it can be; step 2 then
    # keeps that shape and bends it only where the body still comes through
    stiff = binding.rigid
    start, rigid_info = step1, []
    if stiff is not None and stiff.count:
        start, rigid_info = stiff.place(binding.garment.V, step1, step1,
                                        clearance=lambda: _clearance(skin, binding.margin))
    tracker = InsideTracker(skin, step1)
    step1_inside = int(tracker.ins.sum())
    if rigid_info:
        tracker(start)  # (only the stiff pieces moved: only they are tested again)
    timings["skin_index"] = time.perf_counter() - t
    t = time.perf_counter()
    contacts = Contacts(binding.coverage, binding.layers, binding.garment.F, target_body.V, body_N, (p_m, d_q),
                        binding.margin, tracker=tracker)
    if rigid_info:
        contacts.skin_only = stiff.placed_mask(rigid_info)
    solver = ConstrainedSolve(system, start, d_b, d_q, contacts, binding.margin, rho=contact_weight(binding))
    contacts.check_skin(start)
    solver.activate(np.flatnonzero(solver.violated()))
    solver.run(iterations, checkpoints=_checkpoints(iterations))
    timings["step2"] = time.perf_counter() - t
    t = time.perf_counter()
    V = binding.parts.place(binding.garment.V, solver.X, binding.garment.F)
    # one full check each, side by side (the k-d trees and numpy's passes release the interpreter lock); the
    # repairs re-test only what they move
    # (compiled crossings at every size: the garment's step 2 has started the kernels anyway)
    selfx, bodyx = _side_by_side(lambda: CrossingTracker(binding.garment.F, V, compiled=True),
                                 lambda: CrossingTracker(binding.garment.F, V, A=(target_body.V, binding.body_F),
                                                         compiled=True))
    before_keys = None  # an outfit's report gives the crossings between garments before the repairs
    if binding.owner is not None:
        before_keys = crossing_keys(selfx.update(V), binding.garment.n_vertices, binding.garment.F.shape[0])
    V, fixes, layer_fixes, cr_body = run_repairs(binding, V, selfx, bodyx, target_body, skin, body_N, tracker, d_q)
    if rigid_info:
        _bent(stiff, rigid_info, start, V)
    timings["verify"] = time.perf_counter() - t
    t = time.perf_counter()
    solve_info = solver.info()
    energies = solver.energies
    tracker(V)
    final_in = tracker.refresh()  # fresh winding numbers wherever a status came from crossings
    report, spots = qa_report(binding, V, step1, skin, d_q, energies, fixes, layer_fixes, contacts, solve_info,
                              {"step1_inside": step1_inside, "final_in": final_in,
                               "inside_tests": tracker.tested, "lower_bound": tracker.lower_bound(V)},
                              target_body, cr_body, selfx.update(V), before_keys=before_keys)
    if rigid_info:
        report["rigid_pieces"] = rigid_info
    timings["qa"] = time.perf_counter() - t
    report["body_skin"] = binding.body_skin
    report["timings_s"] = {**{f"bind_{k}": v for k, v in binding.timings.items()}, **timings}
    return GarmentResult(binding.garment.with_points(V), report, step1, spots)


def _clearance(skin, margin):
    """``clear(P)`` for one piece in :meth:`~dresser.garment.rigid.RigidPieces.place`: the points inside ``skin`` or
    within the margin of it, and the points the margin (and a half) outside it, straight out. Called on the piece a
    few times as its fit moves it a little: a point is measured again only where it may have come near the skin
    since it was last measured (it moved farther than its distance less twice the margin), so the rounds cost a
    fraction of the first."""
    from ..geometry.pushout import way_out

    last = {}

    def clear(P):
        n = P.shape[0]
        if not last:
            side = near = np.arange(n)
            ins, d, C, u = np.zeros(n, bool), np.full(n, np.inf), np.zeros((n, 3)), np.zeros((n, 3))
            at = P.copy()  # where each point's side of the skin was last tested
        else:
            ins, d, C, u, at = (last[k].copy() for k in ("ins", "d", "C", "u", "at"))
            moved = np.linalg.norm(P - last["P"], axis=1)
            near = np.flatnonzero(ins | (moved >= d - 2.0 * margin))  # its distance may now be under the margin
            side = np.flatnonzero(np.linalg.norm(P - at, axis=1) >= last["d_at"])  # it may have crossed the skin
            near = np.union1d(near, side)
        if side.size:
            ins[side] = skin.inside(P[side])
            at[side] = P[side]
        if near.size:
            C[near], d[near], u[near] = way_out(skin, P[near], ins[near])
        d_at = last["d_at"].copy() if last else d.copy()
        d_at[side] = d[side]
        last.update(P=P.copy(), ins=ins, d=d, C=C, u=u, at=at, d_at=d_at)
        bad = ins | (d < margin)
        return bad, C + 1.5 * margin * u

    return clear


def _bent(stiff, info, placed, V):
    """Record in ``info`` how far step 2 and the repairs moved each placed stiff piece off its scaled copy (where
    the body forced them): the largest move as a share of the piece's size, and how many vertices moved more than
    0.1 % of it."""
    for verts, i in zip(stiff.pieces, info):
        if not i["placed"]:
            continue
        move = np.linalg.norm(V[verts] - placed[verts], axis=1)
        size = float(np.linalg.norm(np.ptp(placed[verts], axis=0))) or 1.0
        i["bent_vertices"] = int(np.count_nonzero(move > 1e-3 * size))  # moved by more than 0.1 % of its size
        i["bent_max"] = float(move.max()) / size


def contact_weight(binding):
    """(k,) the contact rows' penalty weight at every garment vertex, relative to its shape stiffness: ``RHO`` times
    the square of the vertex's mean edge over the body's mean edge, at most ``RHO_MAX`` (per vertex, so the pieces
    of an outfit at other resolutions each get their own). The shape stiffness of a vertex does not change when a
    mesh is refined, but a push of one vertex against it then bends a smaller patch: at a fixed weight a finer
    garment kinks under its contacts and folds into the layer beside it (a suit subdivided once crossed itself in
    836-3171 new places after step 2 at the weight 1, in 13-33 at 0.1)."""
    key = "contact_weight"
    if key not in binding.cache:
        E = binding.structure.segments
        k = binding.garment.n_vertices
        length = np.linalg.norm(binding.garment.V[E[:, 1]] - binding.garment.V[E[:, 0]], axis=1)
        total = np.bincount(E.ravel(), weights=np.repeat(length, 2), minlength=k)
        count = np.bincount(E.ravel(), minlength=k)
        edge = np.where(count > 0, total / np.maximum(count, 1), binding.body_edge)
        binding.cache[key] = np.minimum(RHO_MAX, RHO * (edge / binding.body_edge) ** 2)
    return binding.cache[key]


def _side_by_side(*jobs):
    """The results of the calls ``jobs``, run on the shared pool beside each other (in order when there is none)."""
    from ..parallel import pool

    p = pool()
    if p is None:
        return [job() for job in jobs]
    futures = [p.submit(job) for job in jobs[1:]]
    first = jobs[0]()
    return [first] + [f.result() for f in futures]


def _checkpoints(iterations):
    """Steps of the main solve at which the active set is updated: early and often while step 1's violations
    settle, then rarely, so most steps run with one factorization and Anderson's history intact."""
    return {it for it in (2, 6, 14, 30, 50) if it < iterations - 2}
