"""Garment transfer benchmark: male_casualsuit02 and a twice-subdivided copy (about 30k vertices) onto male_heavy.

    python benchmarks/garment.py

Prints the median over REPEATS runs of: bind, the first apply (male_heavy) and the next one (female_avg), the time of
every apply step, and in the same run the step-1-only baseline, with the issue's targets (30k-vertex garment: bind +
first apply within 3 s, each further body within 1.5 s, on 2 cores). Then the same bind + first apply in a fresh
process (what a command-line run pays on top: numba's start and the cached kernels' load, ~1 s).
"""

from __future__ import annotations

import subprocess
import sys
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


REPEATS = 3


def run(label, garment, src, src_skel, targets, target=None):
    binds, firsts, nexts, steps_all, b1s, a1s = [], [], [], [], [], []
    for _ in range(REPEATS):
        t = time.perf_counter()
        binding = bind_garment(src, src_skel, garment)
        binds.append(time.perf_counter() - t)
        times = []
        for body, skel in targets:
            t = time.perf_counter()
            res = binding.apply(body, skel)
            times.append(time.perf_counter() - t)
        firsts.append(times[0])
        nexts.append(times[1])
        rep = res.report
        steps_all.append({k: v for k, v in rep["timings_s"].items() if not k.startswith("bind_")})
        t = time.perf_counter()
        scaling = bind_garment_scaling(src, src_skel, garment.V, margin=binding.margin)
        b1s.append(time.perf_counter() - t)
        t = time.perf_counter()
        scaling.apply(*targets[0])
        a1s.append(time.perf_counter() - t)
    med = float(np.median(binds)), float(np.median(firsts)), float(np.median(nexts))
    steps = {k: round(float(np.median([s[k] for s in steps_all])), 2) for k in steps_all[0]}
    print(f"{label}: {garment.n_vertices} vertices; median of {REPEATS}: bind {med[0]:.2f} s, first apply "
          f"{med[1]:.2f} s (bind + first {med[0] + med[1]:.2f} s), next body {med[2]:.2f} s; steps of the last "
          f"target {steps}")
    dev, dev1 = rep["normal_deviation_deg"], rep["normal_deviation_deg_step1"]
    print(f"  final: inside {rep['penetrating_vertices']['final']}, skin/cloth crossings "
          f"{rep['body_garment_crossings']['final']} (source {rep['body_garment_crossings']['source']}), "
          f"self-intersections {rep['self_intersections']['final']} (source {rep['self_intersections']['source']}), "
          f"normal deviation median / p95 {dev['median']:.2f} / {dev['p95']:.1f} deg "
          f"(step 1 {dev1['median']:.2f} / {dev1['p95']:.1f}); solve {rep['solve']}")
    bind_steps = {k[5:]: round(v, 2) for k, v in rep["timings_s"].items() if k.startswith("bind_")}
    print(f"  bind steps of the last run {bind_steps}")
    b1, a1 = float(np.median(b1s)), float(np.median(a1s))
    print(f"  step-1-only baseline: bind {b1:.2f} s, apply {a1:.3f} s; full transfer / step 1 only: "
          f"bind {med[0] / b1:.1f}x, apply {med[2] / a1:.0f}x")
    if target:
        total, each = target
        print(f"  target: bind + first apply <= {total} s: {'met' if med[0] + med[1] <= total else 'MISSED'} "
              f"({med[0] + med[1]:.2f} s); each further body <= {each} s: "
              f"{'met' if med[2] <= each else 'MISSED'} ({med[2]:.2f} s)")


FRESH = """
import time, sys
sys.path.insert(0, {bench!r})
from garment import ROOT, subdivide
from dresser import io
from dresser.garment import bind_garment
src = io.read(ROOT / "bodies/neutral_default/body_skin.obj")
skel = io.read(ROOT / "bodies/neutral_default/skeleton_default.json")
body = io.read(ROOT / "bodies/male_heavy/body_skin.obj")
body_skel = io.read(ROOT / "bodies/male_heavy/skeleton_default.json")
suit = subdivide(subdivide(io.read(ROOT / "garments/neutral_default/male_casualsuit02.obj")))
t = time.perf_counter()
bind_garment(src, skel, suit).apply(body, body_skel)
print(time.perf_counter() - t)
"""


def fresh_process(repeats=REPEATS):
    """Median wall time of bind + first apply of the 33k-vertex garment in a fresh interpreter (inputs read before
    the clock starts; the kernels' cache is what the in-process runs left)."""
    code = FRESH.format(bench=str(Path(__file__).resolve().parent))
    times = [float(subprocess.run([sys.executable, "-c", code], check=True, capture_output=True,
                                  text=True).stdout.split()[-1]) for _ in range(repeats)]
    return float(np.median(times))


def main():
    src = io.read(ROOT / "bodies/neutral_default/body_skin.obj")
    src_skel = io.read(ROOT / "bodies/neutral_default/skeleton_default.json")
    targets = [(io.read(ROOT / f"bodies/{b}/body_skin.obj"), io.read(ROOT / f"bodies/{b}/skeleton_default.json"))
               for b in ("male_heavy", "female_avg")]
    suit = io.read(ROOT / "garments/neutral_default/male_casualsuit02.obj")
    run("male_casualsuit02", suit, src, src_skel, targets)
    run("male_casualsuit02 subdivided twice", subdivide(subdivide(suit)), src, src_skel, targets, target=(3.0, 1.5))
    print(f"  in a fresh process (numba started and the cached kernels loaded in the run): bind + first apply "
          f"{fresh_process():.2f} s (median of {REPEATS})")


if __name__ == "__main__":
    main()
