"""Garment transfer, both steps, the surface verification and the QA (Brouet, Sheffer, Boissieux, Cani 2012).

Data flow::

    bind_garment(source_body, source_skeleton, garment)        once per garment
      scaling  = step-1 references (bone + parameter, surface point, offset) of every vertex
      contacts = body vertices under garment faces, layer pairs within the garment (contact.py)
      parts    = small pieces riding rigidly on a host piece (parts.py)
      system   = step-2 stiffness and its factorization (shape.py)
    binding.apply(target_body, target_skeleton)                per body (same topology as the source body)
      p^  = step 1 (proportional scaling)
      p~  = step 2: local-global E_shape + E_rl + E_fit; every contact row that is violated (Brouet et al.'s
            reference constraint, the real skin, coverage, layers) joins an active set of penalties solved with
            the shape (ADMM), so corrections are smoothed by the shape term instead of pushed in afterwards
      parts placed rigidly on their hosts
      verify as surfaces (exact edge-triangle tests both ways: garment edges through body triangles and body
            edges through garment triangles, plus every vertex's inside test): offending faces move outward along
            the body normal with a smooth falloff over their piece, until clean
      layers: new self-intersections (edge-triangle pairs the source does not have) are pushed apart, the outer
            layer outward
      report = QA figures

Per body only the right-hand sides, the directions, the active set (refactored a few times at most) and the
tests change. Inside tests go through one :class:`InsideTracker` per body, which re-tests only vertices that moved
farther than their distance to the skin since their last test.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import igl
import numpy as np

from ..errors import ValidationError
from ..geometry import check_same_topology, mean_edge_length
from ..geometry.edges import polygons_of
from ..geometry.validate import check_near, check_not_collapsed, check_same_bones, check_solid
from ..geometry.intersections import CrossingTracker, mesh_crossings
from ..geometry.pieces import PieceStructure
from ..geometry.pushout import Spreader, push_out, way_out
from ..geometry.surface import Surface
from ..geometry.tracking import InsideTracker
from ..model import Mesh
from .contact import (Contacts, face_normals, find_coverage, find_layers, near_triangle, ring_neighbourhood,
                      vertex_normals)
from .parts import crossings_per_part, find_rigid_parts, seat
from .scaling import bind_garment_scaling
from .shape import ConstrainedSolve, ShapeSystem


W_RL, W_FIT = 0.05, 10.0  # default weights of E_rl and E_fit (E_shape has weight 1)
RHO = 1.0  # contact penalty weight, relative to the shape stiffness of the row's vertices


@dataclass(frozen=True, eq=False)
class GarmentResult:
    garment: Mesh
    report: dict
    step1: np.ndarray | None = field(default=None, repr=False)  # step 1 (proportional scaling) positions
    spots: dict = field(default_factory=dict, repr=False)  # QA spots: name -> (q, 3) points (crossings left)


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


def _inside_stretches(edges, t, k):
    """One (edge, parameter) per crossing edge: the middle between its first crossing and the next one (or its
    far end). ``edges (q, 2)`` with the crossings' parameters ``t (q,)``, possibly several per edge."""
    key = edges[:, 0] * k + edges[:, 1]
    order = np.lexsort((t, key))
    key, edges, t = key[order], edges[order], t[order]
    first = np.flatnonzero(np.r_[True, key[1:] != key[:-1]])
    nxt = np.minimum(first + 1, key.size - 1)
    t_out = np.where((nxt > first) & (key[nxt] == key[first]), t[nxt], 1.0)
    return edges[first], 0.5 * (t[first] + t_out)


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


def _crossing_keys(cr, k, m):
    """One int64 key per self-crossing (edge, triangle) of a garment with ``k`` vertices and ``m`` triangles."""
    e, tri = cr.pairs()
    return (np.minimum(e[:, 0], e[:, 1]) * k + np.maximum(e[:, 0], e[:, 1])) * m + tri


def _crossing_points(V, edges, t):
    """(q, 3) points where the edges ``edges (q, 2)`` (vertices of ``V``) cross, at parameters ``t``."""
    if edges.shape[0] == 0:
        return np.zeros((0, 3))
    a, b = V[edges[:, 0]], V[edges[:, 1]]
    return a + t[:, None] * (b - a)


def _spots(body_V, V, body_cr, self_cr):
    """QA spots: where skin and cloth cross (both ways) and where the cloth crosses itself, (q, 3) each."""
    e_self, _ = self_cr.pairs()
    return {"body_crossings": np.concatenate([_crossing_points(body_V, body_cr.a_edges, body_cr.a_t),
                                              _crossing_points(V, body_cr.b_edges, body_cr.b_t)]),
            "self_intersections": _crossing_points(V, e_self, np.concatenate([self_cr.a_t, self_cr.b_t]))}


@dataclass(frozen=True, eq=False)
class GarmentBinding:
    source_body: Mesh
    source_skeleton: object
    garment: Mesh
    scaling: object
    tight: np.ndarray
    margin: float
    structure: PieceStructure
    body_edge: float
    skin: Surface  # the source body's surface (targets reuse its topology and hole loops)
    timings: dict
    coverage: object  # body vertices under garment faces (contact.Coverage)
    layers: object  # layer pairs within the garment (contact.Layers)
    parts: object  # small pieces riding on their hosts (parts.RigidParts)
    body_distance: np.ndarray  # (k,) source distance of every garment vertex to the body
    source_self: tuple  # (crossing keys (q,) int64 of the source's own self-intersections, count)
    source_body_crossings: int  # body/garment edge-triangle crossings of the source fit
    source_points: dict  # where the source itself lets skin through cloth and cloth through cloth (QA spots)
    part_crossings: np.ndarray  # (parts,) crossings of every rigid part with the rest in the source
    body_F: np.ndarray = None  # (t, 3) the triangles of the body's skin (every target's too)
    body_skin: dict = None  # how the skin was chosen (report)
    systems: dict = field(default_factory=dict, repr=False)  # (w_rl, w_fit) -> ShapeSystem
    cache: dict = field(default_factory=dict, repr=False)  # topology facts built on first use (edge rings)

    #: left out of a saved binding (:mod:`dresser.binding_file`): the garment's pieces and edge rings follow from
    #: the garment, and are rebuilt from it on loading
    _unsaved = ("structure", "cache")

    def _rebuild_unsaved(self):
        object.__setattr__(self, "structure", PieceStructure.of(self.garment))
        object.__setattr__(self, "cache", {("rings", 2): ring_neighbourhood(self.garment.F, self.garment.n_vertices, 2)})

    def spreader(self):
        """The repairs' :class:`Spreader` (built once): a push reaches three body edges over its piece, or one and a
        half garment edges on a garment coarser than that (a push must carry the neighbours of the face it
        moves)."""
        if "spreader" not in self.cache:
            E = self.structure.segments
            garment_edge = float(np.linalg.norm(self.garment.V[E[:, 1]] - self.garment.V[E[:, 0]], axis=1).mean())
            radius = max(3.0 * self.body_edge, 1.5 * garment_edge)
            self.cache["spreader"] = Spreader(self.structure, self.garment.V, radius)
        return self.cache["spreader"]

    def system(self, w_rl, w_fit):
        """The step-2 system for these weights (the binding's own for the defaults; built and kept otherwise)."""
        key = (float(w_rl), float(w_fit))
        if key not in self.systems:
            F = self.garment.F
            rows = (F[self.coverage.face], np.concatenate([self.layers.vertex[:, None], F[self.layers.face]], axis=1))
            self.systems[key] = ShapeSystem(self.garment.V, F, tight=self.tight, w_rl=w_rl, w_fit=w_fit, rows=rows)
        return self.systems[key]

    def apply(self, target_body, target_skeleton, *, iterations=25, w_rl=W_RL, w_fit=W_FIT):
        timings = {}
        t = time.perf_counter()
        check_same_topology(self.source_body, target_body, "source body", "target body")
        check_solid(target_body.V, "target body")
        check_not_collapsed(target_body, "target body")
        if int(iterations) < 1:
            raise ValidationError(f"step 2 needs at least one iteration, got {iterations}")
        check_same_bones(self.source_skeleton, target_skeleton)
        system = self.system(w_rl, w_fit)
        step1, p_m, d_b, d_q = self.scaling.apply(target_body, target_skeleton, details=True)
        timings["step1"] = time.perf_counter() - t
        t = time.perf_counter()
        skin = self.skin.with_positions(target_body.V)
        body_N = vertex_normals(target_body.V, self.body_F)
        tracker = InsideTracker(skin, step1)
        step1_inside = int(tracker.ins.sum())
        timings["skin_index"] = time.perf_counter() - t
        t = time.perf_counter()
        contacts = Contacts(self.coverage, self.layers, self.garment.F, target_body.V, body_N, (p_m, d_q),
                            self.margin, tracker=tracker)
        solver = ConstrainedSolve(system, step1, d_b, d_q, contacts, self.margin, rho=RHO)
        contacts.check_skin(step1)
        solver.activate(np.flatnonzero(solver.violated()))
        solver.run(iterations, checkpoints=_checkpoints(iterations))
        timings["step2"] = time.perf_counter() - t
        t = time.perf_counter()
        V = self.parts.place(self.garment.V, solver.X, self.garment.F)
        lifts = np.zeros(self.parts.count)
        # what the constrained solve left: folds smoothed, layers pushed apart, the body as the last word
        # (the body's pushes can fold or cross cloth again: a few passes, the body check always last)
        layer_fixes = {"passes": 0}
        fixes = None
        # one full check each, side by side (the k-d trees and numpy's passes release the interpreter lock); the
        # repairs re-test only what they move
        # (compiled crossings at every size: the garment's step 2 has started the kernels anyway)
        selfx, bodyx = _side_by_side(lambda: CrossingTracker(self.garment.F, V, compiled=True),
                                     lambda: CrossingTracker(self.garment.F, V, A=(target_body.V, self.body_F),
                                                             compiled=True))
        for p in range(3):
            V, fold_fixes = self._smooth_folds(V, selfx, skin, tracker)
            V, untangled = self._untangle(V, selfx, d_q)
            if self.parts.count:  # the repairs moved the hosts: the parts sit on them again
                V, lifts = seat(self.parts, self.garment.V, self.parts.place(self.garment.V, V, self.garment.F),
                                self.garment.F, self.part_crossings, 0.25 * self.margin, 4.0 * self.margin)
            V, verified, cr_body = self._verify(V, bodyx, target_body, skin, body_N, tracker)
            layer_fixes["passes"] = p + 1
            layer_fixes["part_lifts"] = np.asarray(lifts).tolist()
            if p == 0:
                layer_fixes.update(untangled)
                layer_fixes["folds"] = fold_fixes
                layer_fixes["new_before_repair"] = fold_fixes["new_found"]
                fixes = verified
            else:
                for key in ("vertices_pushed", "garment_edges_pushed", "garment_faces_pushed", "rounds"):
                    fixes[key] += verified[key]
                fixes["left"] = verified["left"]
            moved = verified["vertices_pushed"] + verified["garment_edges_pushed"] + verified["garment_faces_pushed"]
            if moved == 0:
                break
        timings["verify"] = time.perf_counter() - t
        t = time.perf_counter()
        solve_info = solver.info()
        energies = solver.energies
        tracker(V)
        final_in = tracker.refresh()  # fresh winding numbers wherever a status came from crossings
        report, spots = self._report(V, step1, skin, d_q, energies, fixes, layer_fixes, contacts, solve_info,
                                     {"step1_inside": step1_inside, "final_in": final_in,
                                      "inside_tests": tracker.tested, "lower_bound": tracker.lower_bound(V)},
                                     target_body, cr_body, selfx.update(V))
        timings["qa"] = time.perf_counter() - t
        report["body_skin"] = self.body_skin
        report["timings_s"] = {**{f"bind_{k}": v for k, v in self.timings.items()}, **timings}
        return GarmentResult(self.garment.with_points(V), report, step1, spots)

    def _verify(self, V, crossings, body, skin, body_N, tracker, rounds=12):
        """Make the garment clean against the body as surfaces, exactly: no garment vertex inside (winding number),
        no garment edge through a body triangle, no body edge through a garment triangle (both tested by
        :func:`~dresser.geometry.intersections.mesh_crossings`). Offenders move out with a raised-cosine falloff
        over their piece: a vertex to the margin outside its closest skin point; a garment edge by the push that
        takes the middle of its inside stretch out; a garment triangle that a body edge passes through along that
        body edge's normal until both its ends are the margin behind it. The last round recomputes every vertex's
        winding number from scratch.

        Returns (V, counts): counts has the crossings found before the first push ('before'), what was pushed,
        the rounds, and the crossings left ('left': body edges, garment edges, inside vertices)."""
        spread = self.spreader()
        F = self.garment.F
        m = self.margin
        pushed_v = pushed_ge = pushed_bf = 0
        before = None
        fresh = False
        for r in range(rounds):
            if fresh:
                tracker(V)
                ins = tracker.refresh()
            else:
                ins = tracker(V)
            cr = crossings.update(V)
            if before is None:
                before = {"body_edges": int(cr.b_tri.size), "garment_edges": int(cr.a_tri.size),
                          "inside_vertices": int(ins.sum())}
            idx, moves = [], []
            bad = np.flatnonzero(ins)
            if bad.size:
                idx.append(bad)
                moves.append(push_out(skin, V[bad], m))
                pushed_v += bad.size
            # garment edges through the body with both ends outside: the middle of the first inside stretch out
            ge, gt = cr.b_edges, cr.b_t
            both_out = ~ins[ge[:, 0]] & ~ins[ge[:, 1]] if ge.size else np.zeros(0, bool)
            ge, gt = ge[both_out], gt[both_out]
            if ge.shape[0]:
                e, t_mid = _inside_stretches(ge, gt, V.shape[0])
                Q = V[e[:, 0]] + t_mid[:, None] * (V[e[:, 1]] - V[e[:, 0]])
                d = push_out(skin, Q, m)
                idx += [e[:, 0], e[:, 1]]
                moves += [d, d]
                pushed_ge += e.shape[0]
            # body edges through garment triangles: the triangle goes out along the edge's normal
            be, bt = cr.a_edges, cr.b_tri
            if be.shape[0]:
                n = body_N[be[:, 0]] + body_N[be[:, 1]]
                n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-300)
                h = body.V[be[:, 0]] + cr.a_t[:, None] * (body.V[be[:, 1]] - body.V[be[:, 0]])
                depth = np.maximum(np.einsum("qd,qd->q", body.V[be[:, 0]] - h, n),
                                   np.einsum("qd,qd->q", body.V[be[:, 1]] - h, n))
                d = (np.maximum(depth, 0.0) + m)[:, None] * n
                corners = F[bt]
                for j in range(3):
                    idx.append(corners[:, j])
                    moves.append(d)
                pushed_bf += be.shape[0]
            if not idx:
                if fresh:
                    break
                fresh = True  # clean by the tracker: confirm with a full winding-number pass
                continue
            fresh = False
            V = spread.apply(V, np.concatenate(idx), np.concatenate(moves))
        else:
            tracker(V)
            ins = tracker.refresh()
            cr = crossings.update(V)
        left = {"body_edges": int(cr.b_tri.size), "garment_edges": int(cr.a_tri.size),
                "inside_vertices": int(ins.sum())}
        return V, {"before": before, "vertices_pushed": int(pushed_v), "garment_edges_pushed": int(pushed_ge),
                   "garment_faces_pushed": int(pushed_bf), "rounds": r + 1, "left": left}, cr

    def _new_self_crossings(self, V, crossings):
        """The garment's edge-triangle crossings at ``V`` (``crossings`` keeps them current) that the source does not
        have, leaving out rigid parts: (edges (q, 2), triangles (q,), parameters (q,))."""
        F = self.garment.F
        sc = crossings.update(V)
        e, tri = sc.pairs()
        t = np.concatenate([sc.a_t, sc.b_t])
        skip = self.parts.vertex_mask
        new = ~np.isin(_crossing_keys(sc, self.garment.n_vertices, self.garment.F.shape[0]), self.source_self[0]) & ~skip[e].any(axis=1) & ~skip[F[tri]].any(axis=1)
        return e[new], tri[new], t[new]

    def _smooth_folds(self, V, crossings, skin=None, tracker=None, rounds=8, rings=2, sweeps=10):
        """Unfold where the garment folds over itself locally: around every new crossing whose edge and triangle
        are within a few edge rings of each other (a fold, not a layer), the displacement from the source is
        smoothed (Jacobi averaging over neighbours, the rest of the garment held) until no such crossing is left.
        Smoothing the displacement and not the positions keeps the source's own shape there; the region grows by a
        ring every third round for a fold that stays; smoothed vertices that
        come inside the skin or nearer than the margin (``skin``, ``tracker`` given) go to the margin outside it.

        Returns (V, counts)."""
        F = self.garment.F
        V0 = self.garment.V
        k = V0.shape[0]
        A = self.rings(1)
        deg = np.asarray(A.sum(axis=1)).ravel() - 1.0
        found = found_all = smoothed = r = 0
        for r in range(rounds):
            # a fold the first rounds could not take out gets a wider region
            R = self.rings(rings + r // 3)
            e, tri, _ = self._new_self_crossings(V, crossings)
            near = near_triangle(R, e[:, 0], F[tri])
            if r == 0:
                found, found_all = int(near.sum()), int(e.shape[0])
            if not near.any():
                break
            seeds = np.zeros(k, bool)
            seeds[e[near].ravel()] = True
            seeds[F[tri[near]].ravel()] = True
            region = np.asarray(R @ seeds.astype(np.float64) > 0).ravel() & ~self.parts.vertex_mask
            u = V - V0
            for _ in range(sweeps):
                avg = (A @ u - u) / np.maximum(deg, 1.0)[:, None]
                u[region] = avg[region]
            V = V0 + u
            if skin is not None:
                idx = np.flatnonzero(region)
                ins = tracker(V)[idx]
                C, d, u = way_out(skin, V[idx], ins)
                close = ins | (d < self.margin)
                V[idx[close]] = C[close] + self.margin * u[close]
            smoothed += int(region.sum())
        return V, {"new_found": found_all, "folds_found": found, "vertices_smoothed": smoothed, "rounds": r + 1}

    def rings(self, n):
        """(k, k) bool CSR: garment vertices within ``n`` edge rings (cached)."""
        key = ("rings", n)
        if key not in self.cache:
            self.cache[key] = ring_neighbourhood(self.garment.F, self.garment.n_vertices, n)
        return self.cache[key]

    def _untangle(self, V, crossings, outward, rounds=6):
        """Push apart the layers that cross each other where the source does not. For every edge-triangle pair
        crossing on the target and not in the source, the outer of the two (farther from the body in the source)
        moves outward (``outward (k, 3)``: away from the body at every vertex) until the edge is back on the side of
        the triangle it had in the source, plus half the margin; the falloff spreads the move over its piece. Pairs
        whose source side and layer order disagree (no clear order) are left alone, and a round that leaves as many
        new crossings as it found is not taken (near the source's own intersections, where a crossing only moves, a
        push often does not pay). Moving only outward never pushes cloth into the body.

        Returns (V, counts)."""
        F = self.garment.F
        V0 = self.garment.V
        spread = self.spreader()
        found = pushed = r = 0
        db = self.body_distance
        R = self.rings(2)
        e, tri, t = self._new_self_crossings(V, crossings)
        for r in range(rounds):
            # folds are the smoothing's; a layer is an edge and a triangle more than two rings apart
            far = ~(near_triangle(R, e[:, 0], F[tri]))
            count = int(e.shape[0])
            e, tri, t = e[far], tri[far], t[far]
            if r == 0:
                found = int(e.shape[0])
            if e.shape[0] == 0:
                break
            # the edge's side of the triangle in the source
            P0 = V0[F[tri]]
            mid0 = 0.5 * (V0[e[:, 0]] + V0[e[:, 1]])
            side = np.sign(np.einsum("qd,qd->q", mid0 - P0.mean(axis=1), face_normals(V0, F[tri])))
            n = face_normals(V, F[tri]) * side[:, None]  # toward where the edge belongs
            h = V[e[:, 0]] + t[:, None] * (V[e[:, 1]] - V[e[:, 0]])
            wrong = np.maximum(-np.einsum("qd,qd->q", V[e[:, 0]] - h, n), -np.einsum("qd,qd->q", V[e[:, 1]] - h, n))
            need = np.maximum(wrong, 0.0) + 0.5 * self.margin
            edge_outer = db[e].mean(axis=1) >= db[F[tri]].mean(axis=1)
            idx, moves = [], []
            u_e = outward[e].mean(axis=1)
            u_f = outward[F[tri]].mean(axis=1)
            u = np.where(edge_outer[:, None], u_e, u_f)
            u /= np.maximum(np.linalg.norm(u, axis=1, keepdims=True), 1e-300)
            # the mover must go the way the order asks: the edge toward +n, the triangle toward -n
            along = np.einsum("qd,qd->q", u, n) * np.where(edge_outer, 1.0, -1.0)
            ok = (side != 0) & (along > 0.3)
            d = (need / np.maximum(along, 0.3))[:, None] * u
            eo, fo = ok & edge_outer, ok & ~edge_outer
            if eo.any():
                idx += [e[eo, 0], e[eo, 1]]
                moves += [d[eo], d[eo]]
            if fo.any():
                for j in range(3):
                    idx.append(F[tri[fo], j])
                    moves.append(d[fo])
            if not idx:
                break
            V_try = spread.apply(V, np.concatenate(idx), np.concatenate(moves))
            e_try, tri_try, t_try = self._new_self_crossings(V_try, crossings)
            if e_try.shape[0] >= count:  # a push that tangles more than it frees is not taken
                crossings.update(V)
                break
            V, e, tri, t = V_try, e_try, tri_try, t_try
            pushed += int(ok.sum())
        return V, {"new_found": found, "pushed": pushed, "rounds": r + 1}

    def _report(self, V, step1, skin, d_q, energies, fixes, layer_fixes, contacts, solve_info, checks, body, cr_body,
                cr_self):
        G = self.garment

        def normals(P):
            return igl.per_face_normals(np.ascontiguousarray(P), G.F, np.zeros(0))

        n0 = normals(G.V)

        def deviation(P):
            a = np.degrees(np.arccos(np.clip((normals(P) * n0).sum(axis=1), -1.0, 1.0)))
            return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95))}

        min_clearance = _min_clearance(skin, V, checks["final_in"], checks["lower_bound"])
        E = self.structure.segments
        l0 = np.linalg.norm(G.V[E[:, 1]] - G.V[E[:, 0]], axis=1)
        l1 = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
        ratio = l1[l0 > 0] / l0[l0 > 0]
        tight_res = 0.0
        if self.tight.size:
            r = np.einsum("ki,ki->k", V[self.tight] - step1[self.tight], d_q[self.tight])
            tight_res = float(np.sqrt(np.mean(r * r)))
        keys = _crossing_keys(cr_self, G.n_vertices, G.F.shape[0])
        new_self = int((~np.isin(keys, self.source_self[0])).sum())
        violations = contacts.count_violations(V, tol=1e-6 * self.margin)
        spots = _spots(body.V, V, cr_body, cr_self)
        before = fixes["before"]
        left = fixes["left"]
        report = {
            "vertices": int(V.shape[0]),
            "penetrating_vertices": {"source": int(self.scaling.inside_source.sum()),
                                     "step1": checks["step1_inside"],
                                     "final": int(checks["final_in"].sum())},
            "crossing_edges": {"final": left["garment_edges"]},
            "body_garment_crossings": {
                "source": self.source_body_crossings,
                "before_repair": before["body_edges"] + before["garment_edges"],
                "final": left["body_edges"] + left["garment_edges"],
                "body_edges_through_garment": {"before_repair": before["body_edges"], "final": left["body_edges"]},
                "garment_edges_through_body": {"before_repair": before["garment_edges"],
                                               "final": left["garment_edges"]}},
            "self_intersections": {"source": self.source_self[1], "final": cr_self.count, "new": new_self,
                                   "new_before_repair": layer_fixes["new_before_repair"]},
            "layer_pairs": {"pairs": int(self.layers.face.size), "violated": violations["layers"]},
            "covered_body_vertices": {"pairs": int(self.coverage.face.size), "violated": violations["coverage"]},
            "rigid_parts": {"count": int(self.parts.count),
                            "lifted": int(np.count_nonzero(layer_fixes.get("part_lifts", [])))},
            "inside_tests": {"vertex_tests": checks["inside_tests"], "vertices": int(V.shape[0])},
            "min_clearance": min_clearance,
            "margin": self.margin,
            "normal_deviation_deg": deviation(V),
            "normal_deviation_deg_step1": deviation(step1),
            "tight_vertices": int(self.tight.size),
            "tight_fit_residual": tight_res,
            "edge_length_ratio": {"p05": float(np.percentile(ratio, 5)), "median": float(np.median(ratio)),
                                  "p95": float(np.percentile(ratio, 95))},
            "energy": energies,
            "solve": solve_info,
            "verification": {k: v for k, v in fixes.items() if k not in ("before", "left")},
            "layer_repair": layer_fixes,
            "reference_bones": {"kept": int(self.scaling.refs.bone.size), "dropped": list(self.scaling.refs.dropped)},
            "off_ray_vertices": int(self.scaling.off_ray.sum()),
        }
        return report, spots


def bind_garment(source_body, source_skeleton, garment, *, tight=None, tight_group=None, margin=None,
                 body_group=None):
    """Bind a garment fitted on ``source_body`` (with ``source_skeleton``) once; apply it to many bodies.

    Parameters
    ----------
    tight : sequence of int, optional
        Garment vertices that must hug the body (E_fit).
    tight_group : str, optional
        OBJ group of the garment whose vertices are tight.
    margin : float, optional
        Minimum distance from the skin (eps), in the body's units; default 0.3 x the body's mean edge length
        (2.7 mm on the MakeHuman bodies, in decimetres).
    body_group : str or list of str, optional
        OBJ group(s) of the body that are its skin. Default: found by itself
        (:func:`~dresser.geometry.skin.find_skin`: coincident vertices welded, the large piece the garment lies on;
        eyes, teeth, lashes or another garment delivered in the body's file are left out). Every target body uses
        the same polygons (the bodies share their topology).
    """
    t0 = time.perf_counter()
    if not isinstance(garment, Mesh):
        raise ValidationError("the garment must be a mesh")
    from ..kernels import available

    available()  # the garment's step 2 runs the compiled kernels: started now, so every check may use them
    check_solid(source_body.V, "source body")
    check_near(garment.V, source_body.V, "the garment", "the source body")
    body_mask, body_skin = _body_skin(source_body, garment, body_group)
    body_F = np.ascontiguousarray(source_body.F[np.flatnonzero(body_mask[source_body.triangle_face])])
    body_edge = mean_edge_length(polygons_of(source_body, body_mask))
    margin = 0.3 * body_edge if margin is None else float(margin)
    if not margin >= 0 or not np.isfinite(margin):
        raise ValidationError(f"margin must be a finite number >= 0, got {margin}")
    idx = np.zeros(0, np.int64)
    if tight is not None:
        idx = np.unique(np.asarray(tight, np.int64))
        if idx.size and (idx.min() < 0 or idx.max() >= garment.n_vertices):
            raise ValidationError(f"tight vertex indices must lie in [0, {garment.n_vertices - 1}]")
    if tight_group is not None:
        faces = garment.face_mask(tight_group)
        corners = np.repeat(faces, garment.face_sizes)
        idx = np.union1d(idx, garment.face_vertices[corners])
    scaling = bind_garment_scaling(source_body, source_skeleton, garment.V, margin=margin, skin_mask=body_mask)
    timings = {"references": time.perf_counter() - t0}
    t = time.perf_counter()
    G_F = garment.F
    from ..parallel import pool

    p = pool()
    # the source's own crossings (the longest bind step) beside the contacts
    source_job = p.submit(_source_checks, source_body.V, body_F, garment.V, G_F) if p is not None else None
    structure = PieceStructure.of(garment)
    parts = find_rigid_parts(garment.V, G_F, structure.piece, reach=3.0 * body_edge)
    cover_faces = np.flatnonzero(~parts.vertex_mask[G_F].any(axis=1))
    coverage = find_coverage(source_body.V, body_F, garment.V, G_F, depth=1.5 * body_edge,
                             reach=6.0 * body_edge, faces=cover_faces)
    body_distance = scaling.body.distance(garment.V)
    rings2 = ring_neighbourhood(G_F, garment.n_vertices, 2)
    layers = find_layers(garment.V, G_F, reach=4.0 * body_edge, margin=margin, body=scaling.body,
                         exclude=parts.vertex_mask, neighbourhood=rings2)
    timings["contacts"] = time.perf_counter() - t
    t = time.perf_counter()
    # the default weights' system and factorization, once per garment (still beside the source checks)
    rows = (G_F[coverage.face], np.concatenate([layers.vertex[:, None], G_F[layers.face]], axis=1))
    system = ShapeSystem(garment.V, G_F, tight=idx, w_rl=W_RL, w_fit=W_FIT, rows=rows)
    timings["step2_system"] = time.perf_counter() - t
    t = time.perf_counter()
    src_self, src_body_cr = (source_job.result() if source_job is not None
                             else _source_checks(source_body.V, body_F, garment.V, G_F))
    src_body = src_body_cr.count
    timings["source_checks"] = time.perf_counter() - t  # what was left of them after the contacts and the system
    binding = GarmentBinding(source_body, source_skeleton, garment, scaling, idx, margin, structure, body_edge,
                             scaling.body, timings, coverage, layers, parts, body_distance,
                             (np.sort(_crossing_keys(src_self, garment.n_vertices, G_F.shape[0])), src_self.count),
                             src_body, _spots(source_body.V, garment.V, src_body_cr, src_self),
                             crossings_per_part(parts, garment.V, G_F), body_F, body_skin,
                             systems={(float(W_RL), float(W_FIT)): system}, cache={("rings", 2): rings2})
    return binding


def _source_checks(body_V, body_F, V, F):
    """The source fit's own self-intersections and body/garment crossings."""
    return mesh_crossings(V, F, compiled=True), mesh_crossings(body_V, body_F, V, F, compiled=True)


def _body_skin(body, garment, group):
    """(polygon mask, report) of the body's skin: the groups named, or the welded piece the garment lies on."""
    from ..geometry.skin import find_skin
    from ..geometry.surface import skin_face_mask

    if group is not None:
        mask = skin_face_mask(body, group)
        names = [group] if isinstance(group, str) else list(group)
        return mask, {"by": "groups", "groups": names, "faces": int(mask.sum())}
    choice = find_skin(body, near=garment.V, near_name="garment vertices", share=0.3)
    return choice.mask, {**choice.report(), "summary": choice.summary()}


def read_tight(path):
    """Vertex indices from a file: one per line, or a JSON list."""
    import json

    from ..errors import FormatError
    from ..io._common import decode_text, read_bytes

    text = decode_text(path, read_bytes(path))
    try:
        if text.lstrip().startswith("["):
            values = json.loads(text)
        else:
            values = [int(line.split("#")[0]) for line in text.splitlines() if line.split("#")[0].strip()]
    except (ValueError, json.JSONDecodeError) as e:
        raise FormatError(path, f"tight vertices must be integers, one a line, or a JSON list ({e})") from None
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        raise FormatError(path, "tight vertices must be integers")
    return values
