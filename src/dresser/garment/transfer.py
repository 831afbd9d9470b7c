"""Garment transfer, both steps and the verification (Brouet, Sheffer, Boissieux, Cani 2012).

Data flow::

    bind_garment(source_body, source_skeleton, garment)        once per garment
      scaling = step-1 references (bone + parameter, surface point, offset) of every vertex
    binding.apply(target_body, target_skeleton)                per body (same topology as the source body)
      p^  = step 1 (proportional scaling)
      p~  = step 2: local-global E_shape + E_rl + E_fit with <p~ - p^_m, d_q> >= eps and the real target skin
            projected inside the loop, so both hold when it ends
      verify against the real skin: no vertex inside (winding number), no edge crossing it (exact: rays along
      the edges that are not certified clear, see geometry/tracking.py); offenders are pushed out with a smooth
      falloff over their piece
      report = QA figures

The step-2 system (shape stiffness, factorization) is built at bind time; per body only the right-hand sides, the
directions and the inside tests change. Inside tests go through one :class:`InsideTracker` per body, which re-tests
only vertices that moved farther than their distance to the skin since their last test.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import igl
import numpy as np

from ..errors import ValidationError
from ..geometry import check_same_topology, mean_edge_length
from ..geometry.surface import Surface
from ..geometry.pushout import Spreader, push_out
from ..geometry.pieces import PieceStructure
from ..geometry.tracking import EdgeChecker, InsideTracker, crossing_edges
from ..model import Mesh
from .scaling import bind_garment_scaling
from .shape import ShapeSystem


W_RL, W_FIT = 0.05, 10.0  # default weights of E_rl and E_fit (E_shape has weight 1)


@dataclass(frozen=True, eq=False)
class GarmentResult:
    garment: Mesh
    report: dict
    step1: np.ndarray | None = field(default=None, repr=False)  # step 1 (proportional scaling) positions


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
    systems: dict = field(default_factory=dict, repr=False)  # (w_rl, w_fit) -> ShapeSystem

    def system(self, w_rl, w_fit):
        """The step-2 system for these weights (the binding's own for the defaults; built and kept otherwise)."""
        key = (float(w_rl), float(w_fit))
        if key not in self.systems:
            self.systems[key] = ShapeSystem(self.garment.V, self.garment.F, tight=self.tight, w_rl=w_rl, w_fit=w_fit)
        return self.systems[key]

    def apply(self, target_body, target_skeleton, *, iterations=10, w_rl=W_RL, w_fit=W_FIT):
        timings = {}
        t = time.perf_counter()
        check_same_topology(self.source_body, target_body, "source body", "target body")
        if tuple(target_skeleton.names) != tuple(self.source_skeleton.names):
            raise ValidationError("target skeleton's bones differ from the source skeleton's (names or order)")
        system = self.system(w_rl, w_fit)
        step1, p_m, d_b, d_q = self.scaling.apply(target_body, target_skeleton, details=True)
        timings["step1"] = time.perf_counter() - t
        t = time.perf_counter()
        skin = self.skin.with_positions(target_body.V)
        tracker = InsideTracker(skin, step1)
        step1_inside = int(tracker.ins.sum())
        step1_crossing = int(crossing_edges(tracker, step1, self.structure.segments)[0].sum())
        timings["skin_index"] = time.perf_counter() - t
        t = time.perf_counter()

        def push(x, idx):
            return push_out(skin, x[idx], self.margin)

        V, energies = system.solve(step1, p_m, d_b, d_q, margin=self.margin, iterations=iterations, inside=tracker,
                                   push=push)
        timings["step2"] = time.perf_counter() - t
        t = time.perf_counter()
        V, fixes, crossing = self._verify(V, skin, tracker)
        timings["verify"] = time.perf_counter() - t
        t = time.perf_counter()
        tracker(V)
        final_in = tracker.refresh()  # fresh winding numbers wherever a status came from crossings
        report = self._report(V, step1, skin, d_q, energies, fixes,
                              {"step1_inside": step1_inside, "step1_crossing": step1_crossing,
                               "final_in": final_in, "final_crossing": crossing, "inside_tests": tracker.tested})
        timings["qa"] = time.perf_counter() - t
        report["timings_s"] = {**{f"bind_{k}": v for k, v in self.timings.items()}, **timings}
        return GarmentResult(self.garment.with_points(V), report, step1)

    def _verify(self, V, skin, tracker, rounds=10):
        """Push out vertices inside the skin and edges through it until none is left (or ``rounds`` run out); the
        last check recomputes every vertex's winding number from scratch, so the tracker's bookkeeping is checked too.

        Returns (V, counts, number of crossing edges left)."""
        spread = Spreader(self.structure, self.garment.V, 3.0 * self.body_edge)
        E = self.structure.segments
        edges = EdgeChecker(tracker, E)
        pushed_v = pushed_e = 0
        fresh = False
        for r in range(rounds):
            if fresh:
                tracker(V)
                ins = tracker.refresh()
            else:
                ins = tracker(V)
            bad = np.flatnonzero(ins)
            if bad.size:
                V = spread.apply(V, bad, push_out(skin, V[bad], self.margin))
                pushed_v += bad.size
            crossing, segs, Q = edges(V)
            if segs.size:
                d = push_out(skin, Q, self.margin)
                seg = E[segs]
                V = spread.apply(V, np.concatenate([seg[:, 0], seg[:, 1]]), np.concatenate([d, d]))
                pushed_e += segs.size
            if not bad.size and not segs.size:
                if fresh:
                    break
                fresh = True  # clean by the tracker: confirm with a full winding-number pass
        left = int(edges(V)[0].sum())
        return V, {"vertices_pushed": int(pushed_v), "edges_pushed": int(pushed_e), "rounds": r + 1}, left

    def _report(self, V, step1, skin, d_q, energies, fixes, checks):
        G = self.garment

        def normals(P):
            return igl.per_face_normals(np.ascontiguousarray(P), G.F, np.zeros(0))

        n0 = normals(G.V)

        def deviation(P):
            a = np.degrees(np.arccos(np.clip((normals(P) * n0).sum(axis=1), -1.0, 1.0)))
            return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95))}

        sd = skin.distance(V)
        sd[checks["final_in"]] *= -1.0
        E = self.structure.segments
        l0 = np.linalg.norm(G.V[E[:, 1]] - G.V[E[:, 0]], axis=1)
        l1 = np.linalg.norm(V[E[:, 1]] - V[E[:, 0]], axis=1)
        ratio = l1[l0 > 0] / l0[l0 > 0]
        tight_res = 0.0
        if self.tight.size:
            r = np.einsum("ki,ki->k", V[self.tight] - step1[self.tight], d_q[self.tight])
            tight_res = float(np.sqrt(np.mean(r * r)))
        return {
            "vertices": int(V.shape[0]),
            "penetrating_vertices": {"source": int(self.scaling.inside_source.sum()),
                                     "step1": checks["step1_inside"],
                                     "final": int(checks["final_in"].sum())},
            "crossing_edges": {"step1": checks["step1_crossing"], "final": checks["final_crossing"]},
            "inside_tests": {"vertex_tests": checks["inside_tests"], "vertices": int(V.shape[0])},
            "min_clearance": float(sd.min()),
            "margin": self.margin,
            "normal_deviation_deg": deviation(V),
            "normal_deviation_deg_step1": deviation(step1),
            "tight_vertices": int(self.tight.size),
            "tight_fit_residual": tight_res,
            "edge_length_ratio": {"p05": float(np.percentile(ratio, 5)), "median": float(np.median(ratio)),
                                  "p95": float(np.percentile(ratio, 95))},
            "energy": energies,
            "verification": fixes,
            "reference_bones": {"kept": int(self.scaling.refs.bone.size), "dropped": list(self.scaling.refs.dropped)},
            "off_ray_vertices": int(self.scaling.off_ray.sum()),
        }


def bind_garment(source_body, source_skeleton, garment, *, tight=None, tight_group=None, margin=None):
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
    """
    t0 = time.perf_counter()
    if not isinstance(garment, Mesh):
        raise ValidationError("the garment must be a mesh")
    body_edge = mean_edge_length(source_body)
    margin = 0.3 * body_edge if margin is None else float(margin)
    if not margin >= 0:
        raise ValidationError(f"margin must be >= 0, got {margin}")
    idx = np.zeros(0, np.int64)
    if tight is not None:
        idx = np.unique(np.asarray(tight, np.int64))
        if idx.size and (idx.min() < 0 or idx.max() >= garment.n_vertices):
            raise ValidationError(f"tight vertex indices must lie in [0, {garment.n_vertices - 1}]")
    if tight_group is not None:
        faces = garment.face_mask(tight_group)
        corners = np.repeat(faces, garment.face_sizes)
        idx = np.union1d(idx, garment.face_vertices[corners])
    scaling = bind_garment_scaling(source_body, source_skeleton, garment.V, margin=margin)
    timings = {"references": time.perf_counter() - t0}
    t = time.perf_counter()
    binding = GarmentBinding(source_body, source_skeleton, garment, scaling, idx, margin, PieceStructure.of(garment),
                             body_edge, scaling.body, timings)
    binding.system(W_RL, W_FIT)  # the default weights' factorization, once per garment
    timings["step2_system"] = time.perf_counter() - t
    return binding


def read_tight(path):
    """Vertex indices from a file: one per line, or a JSON list."""
    import json
    from pathlib import Path

    from ..errors import FormatError

    text = Path(path).read_text()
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
