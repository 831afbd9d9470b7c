"""Outfit benchmark: garments worn together onto one body, as one outfit against the single-garment transfers one
after another (the baseline, measured in the same run).

    python benchmarks/outfit.py [--repeat 3]

Three outfits from tests/data (MakeHuman CC0 fits on neutral_default, subdivided: every n-gon into n quads):
- four garments (the issue's case, about 35k vertices): male_casualsuit04's trousers and shirt as two garments (its two
  pieces, subdivided twice), shoes02 once, the fedora once (34994 vertices): trousers, shirt over them, shoes over
  the hems, a hat;
- worn: male_worksuit01 subdivided once, shoes02 once, the fedora twice (30766 vertices);
- two suits: the same and male_casualsuit04 subdivided once over the work suit (37401 vertices, four garments; the
  two suits cross each other in 6346 places in the source, a hard case for the repairs, not an outfit one wears).
Prints, median of the repeats: bind and apply of the outfit, of the singles summed, their ratio (target: the outfit
no slower, ratio <= 1), the crossings between its garments (outfit, singles, source; the pipeline's exact count)
and the outfit's QA.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from garment import subdivide  # noqa: E402

from dresser import Mesh, io  # noqa: E402
from dresser.garment import bind_garment  # noqa: E402
from dresser.geometry.intersections import mesh_crossings  # noqa: E402
from dresser.jobs.verdict import garment_failures  # noqa: E402

DATA = ROOT / "tests/data"
OUTFITS = {"four garments": (("male_casualsuit04:0", 2), ("male_casualsuit04:1", 2), ("shoes02", 1), ("fedora", 1)),
           "worn": (("male_worksuit01", 1), ("shoes02", 1), ("fedora", 2)),
           "two suits": (("male_worksuit01", 1), ("male_casualsuit04", 1), ("shoes02", 1), ("fedora", 2))}
PIECES = OUTFITS["two suits"]


def garments(pieces=PIECES):
    out = []
    for name, times in pieces:
        name, _, piece = name.partition(":")
        g = io.read(DATA / f"garments/neutral_default/{name}.obj")
        if piece:
            g = connected_piece(g, int(piece))
        for _ in range(times):
            g = subdivide(g)
        out.append(g)
    return out


def connected_piece(mesh, rank):
    """The ``rank``-th largest connected piece of ``mesh`` as a mesh of its own (vertex order kept): a suit's
    trousers and shirt as two garments."""
    fv, k = mesh.face_vertices, mesh.n_vertices
    first = np.repeat(fv[mesh.face_offsets[:-1]], mesh.face_sizes)
    _, label = connected_components(coo_matrix((np.ones(fv.size), (fv, first)), shape=(k, k)), directed=False)
    keep = label == np.argsort(-np.bincount(label), kind="stable")[rank]
    faces = keep[fv[mesh.face_offsets[:-1]]]
    corners = fv[np.repeat(faces, mesh.face_sizes)]
    return Mesh(mesh.V[keep], (np.cumsum(keep) - 1)[corners], mesh.face_sizes[faces])


def pair_crossings(Vs, G):
    return sum(mesh_crossings(Vs[i], G[i].F, Vs[j], G[j].F).count
               for i in range(len(G)) for j in range(i + 1, len(G)))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    src = io.read(DATA / "bodies/neutral_default/body_skin.obj")
    skel = io.read(DATA / "bodies/neutral_default/skeleton_default.json")
    body = io.read(DATA / "bodies/male_heavy/body_skin.obj")
    bskel = io.read(DATA / "bodies/male_heavy/skeleton_default.json")
    bind_garment(src, skel, garments(OUTFITS["worn"])[2]).apply(body, bskel)  # warm the compiled kernels
    for label, pieces in OUTFITS.items():
        G = garments(pieces)
        print(f"{label}: {', '.join(f'{n} ({g.n_vertices})' for (n, _), g in zip(pieces, G))}; "
              f"{sum(g.n_vertices for g in G)} vertices in all")
        measure(G, src, skel, body, bskel, args.repeat)


def measure(G, src, skel, body, bskel, repeat):
    rows = {"outfit": [], "singles": []}
    for _ in range(repeat):
        t = time.perf_counter()
        singles = [bind_garment(src, skel, g).apply(body, bskel) for g in G]
        rows["singles"].append(time.perf_counter() - t)
        t = time.perf_counter()
        binding = bind_garment(src, skel, G)
        t_bind = time.perf_counter() - t
        res = binding.apply(body, bskel)
        rows["outfit"].append((time.perf_counter() - t, t_bind))
    outfit = statistics.median(t for t, _ in rows["outfit"])
    bind = statistics.median(b for _, b in rows["outfit"])
    single = statistics.median(rows["singles"])
    parts = [m.V for m in binding.split(res, G)]
    print(f"  outfit: bind + apply {outfit:.2f} s (bind {bind:.2f} s); the singles one after another {single:.2f} s; "
          f"ratio {outfit / single:.2f} (target <= 1); medians of {repeat}")
    print(f"  crossings between the garments: outfit {pair_crossings(parts, G)}, singles "
          f"{pair_crossings([r.garment.V for r in singles], G)}, source {pair_crossings([g.V for g in G], G)}")
    rep = res.report
    print(f"  outfit QA: inside {rep['penetrating_vertices']['final']}, body crossings "
          f"{rep['body_garment_crossings']['final']}, per garment self-intersections "
          f"{[g['self_intersections']['final'] for g in rep['garments']]} (source "
          f"{[g['self_intersections']['source'] for g in rep['garments']]}), failures: "
          f"{garment_failures(rep) or 'none'}")


if __name__ == "__main__":
    main()
