"""Garment transfer benchmark: male_casualsuit02 and a twice-subdivided copy (about 30k vertices) onto male_heavy.

    python benchmarks/garment.py

Prints the time of every step (bind, step 1, step 2, verification, QA), the same for a second target body (bind
once, apply many), and in the same run the step-1-only baseline.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np

from dresser import Mesh, io
from dresser.garment import bind_garment, bind_garment_scaling
from dresser.geometry.edges import polygon_edges

ROOT = Path(__file__).resolve().parents[1] / "tests/data"


def subdivide(mesh):
    """Midpoint subdivision: every n-gon becomes n quads (corner, edge midpoints, face centre); order kept."""
    V, fv, off = mesh.V, mesh.face_vertices, mesh.face_offsets
    E = np.sort(polygon_edges(mesh), axis=1)
    uniq, edge_of_corner = np.unique(E, axis=0, return_inverse=True)
    edge_of_corner = edge_of_corner.reshape(-1)
    n, ne, m = V.shape[0], uniq.shape[0], mesh.n_faces
    face_of_corner = np.repeat(np.arange(m), mesh.face_sizes)
    centres = np.add.reduceat(V[fv], off[:-1]) / mesh.face_sizes[:, None]
    newV = np.vstack([V, 0.5 * (V[uniq[:, 0]] + V[uniq[:, 1]]), centres])
    prev = np.arange(fv.size) - 1
    prev[off[:-1]] = off[1:] - 1
    quads = np.stack([fv, n + edge_of_corner, n + ne + face_of_corner, n + edge_of_corner[prev]], axis=1)
    return Mesh(newV, quads.reshape(-1), np.full(fv.size, 4))


def run(label, garment, src, src_skel, targets):
    t = time.perf_counter()
    binding = bind_garment(src, src_skel, garment)
    bind_s = time.perf_counter() - t
    times = []
    for body, skel in targets:
        t = time.perf_counter()
        res = binding.apply(body, skel)
        times.append(time.perf_counter() - t)
        rep = res.report
    steps = {k: round(v, 2) for k, v in rep["timings_s"].items() if not k.startswith("bind_")}
    print(f"{label}: {garment.n_vertices} vertices; bind {bind_s:.2f} s; apply {times[0]:.2f} s, next body "
          f"{times[1]:.2f} s; last apply by step {steps}")
    print(f"  final: inside {rep['penetrating_vertices']['final']}, crossing edges {rep['crossing_edges']['final']}, "
          f"normal deviation median {rep['normal_deviation_deg']['median']:.2f} deg "
          f"(step 1 {rep['normal_deviation_deg_step1']['median']:.2f})")
    t = time.perf_counter()
    scaling = bind_garment_scaling(src, src_skel, garment.V, margin=binding.margin)
    b1 = time.perf_counter() - t
    t = time.perf_counter()
    scaling.apply(*targets[0])
    a1 = time.perf_counter() - t
    print(f"  step-1-only baseline: bind {b1:.2f} s, apply {a1:.3f} s")


def main():
    src = io.read(ROOT / "bodies/neutral_default/body_skin.obj")
    src_skel = io.read(ROOT / "bodies/neutral_default/skeleton_default.json")
    targets = [(io.read(ROOT / f"bodies/{b}/body_skin.obj"), io.read(ROOT / f"bodies/{b}/skeleton_default.json"))
               for b in ("male_heavy", "female_avg")]
    suit = io.read(ROOT / "garments/neutral_default/male_casualsuit02.obj")
    run("male_casualsuit02", suit, src, src_skel, targets)
    run("male_casualsuit02 subdivided twice", subdivide(subdivide(suit)), src, src_skel, targets)


if __name__ == "__main__":
    main()
