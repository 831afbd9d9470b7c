"""Garment transfer, both steps and the verification (Brouet, Sheffer, Boissieux, Cani 2012).

Data flow::

    bind_garment(source_body, source_skeleton, garment)        once per garment
      scaling = step-1 references (bone + parameter, surface point, offset) of every vertex
    binding.apply(target_body, target_skeleton)                per body (same topology as the source body)
      p^  = step 1 (proportional scaling)
      p~  = step 2: local-global E_shape + E_rl + E_fit with <p~ - p^_m, d_q> >= eps and the real target skin
            projected inside the loop, so both hold when it ends
      verify against the real skin: no vertex inside (winding number), no edge crossing it (edges sampled at
      half the body's mean edge length); offenders are pushed out with a smooth falloff over their piece
      report = QA figures
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import igl
import numpy as np

from ..errors import ValidationError
from ..geometry import check_same_topology, mean_edge_length
from ..geometry.surface import Surface
from ..geometry.pushout import Spreader, push_out, segment_samples
from ..geometry.pieces import PieceStructure
from ..model import Mesh
from .scaling import bind_garment_scaling
from .shape import shape_preserving_solve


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
    timings: dict

    def apply(self, target_body, target_skeleton, *, iterations=10, w_rl=0.05, w_fit=10.0):
        timings = {}
        t = time.perf_counter()
        check_same_topology(self.source_body, target_body, "source body", "target body")
        if tuple(target_skeleton.names) != tuple(self.source_skeleton.names):
            raise ValidationError("target skeleton's bones differ from the source skeleton's (names or order)")
        skin = Surface.from_mesh(target_body, mask=np.ones(target_body.n_faces, bool))
        step1, p_m, d_b, d_q = self.scaling.apply(target_body, target_skeleton, details=True)
        timings["step1"] = time.perf_counter() - t
        t = time.perf_counter()
        G = self.garment
        V, energies = shape_preserving_solve(G.V, G.F, step1, p_m, d_b, d_q, tight=self.tight, margin=self.margin,
                                             w_rl=w_rl, w_fit=w_fit, iterations=iterations, surface=skin)
        timings["step2"] = time.perf_counter() - t
        t = time.perf_counter()
        V, fixes = self._verify(V, skin)
        timings["verify"] = time.perf_counter() - t
        t = time.perf_counter()
        report = self._report(V, step1, skin, d_q, energies, fixes)
        timings["qa"] = time.perf_counter() - t
        report["timings_s"] = {**{f"bind_{k}": v for k, v in self.timings.items()}, **timings}
        return GarmentResult(G.with_points(V), report, step1)

    def _crossing(self, V, skin):
        """Edges with a sample inside the skin: (edge of each inside sample, the inside samples)."""
        seg = self.structure.segments
        if seg.shape[0] == 0:
            return np.zeros(0, np.int64), np.zeros((0, 3))
        Q, s, _ = segment_samples(V, seg, 0.5 * self.body_edge)
        ins = skin.inside(Q)
        return s[ins], Q[ins]

    def _verify(self, V, skin, rounds=10):
        spread = Spreader(self.structure, self.garment.V, 3.0 * self.body_edge)
        pushed_v = pushed_e = 0
        for r in range(rounds):
            bad = np.flatnonzero(skin.inside(V))
            if bad.size:
                V = spread.apply(V, bad, push_out(skin, V[bad], self.margin))
                pushed_v += bad.size
            segs, Q = self._crossing(V, skin)
            if segs.size:
                push = push_out(skin, Q, self.margin)
                order = np.argsort(-np.linalg.norm(push, axis=1), kind="stable")
                uniq, first = np.unique(segs[order], return_index=True)
                d = push[order][first]
                seg = self.structure.segments[uniq]
                V = spread.apply(V, np.concatenate([seg[:, 0], seg[:, 1]]), np.concatenate([d, d]))
                pushed_e += uniq.size
            if not bad.size and not segs.size:
                break
        return V, {"vertices_pushed": int(pushed_v), "edges_pushed": int(pushed_e), "rounds": r + 1}

    def _report(self, V, step1, skin, d_q, energies, fixes):
        G = self.garment

        def normals(P):
            return igl.per_face_normals(np.ascontiguousarray(P), G.F, np.zeros(0))

        n0 = normals(G.V)

        def deviation(P):
            a = np.degrees(np.arccos(np.clip((normals(P) * n0).sum(axis=1), -1.0, 1.0)))
            return {"median": float(np.median(a)), "p95": float(np.percentile(a, 95))}

        sd = igl.signed_distance(np.ascontiguousarray(V), skin.V, skin.F)[0]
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
                                     "step1": int(skin.inside(step1).sum()),
                                     "final": int(skin.inside(V).sum())},
            "crossing_edges": {"step1": int(np.unique(self._crossing(step1, skin)[0]).size),
                               "final": int(np.unique(self._crossing(V, skin)[0]).size)},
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
    return GarmentBinding(source_body, source_skeleton, garment, scaling, idx, margin, PieceStructure.of(garment),
                          body_edge, timings)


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
