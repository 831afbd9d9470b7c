"""Outfit benchmark: four garments worn together (about 35k vertices in all) onto one body, as one outfit against the
four single-garment transfers one after another (the baseline, measured in the same run).

    python benchmarks/outfit.py [--repeat 3]

Garments (tests/data, MakeHuman CC0 fits on neutral_default): male_worksuit01 and male_casualsuit04 subdivided once
(every n-gon into n quads; a multi-layer suit and a second suit worn over it), shoes02 subdivided once, the fedora
twice. Prints, median of the repeats: bind and apply of the outfit, of the four singles summed, their ratio (target:
the outfit no slower, ratio <= 1), and the crossings between every two garments of the outfit and of the singles
(pipeline's exact count).
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from garment import subdivide  # noqa: E402

from dresser import io  # noqa: E402
from dresser.garment import bind_garment  # noqa: E402
from dresser.geometry.intersections import mesh_crossings  # noqa: E402

DATA = ROOT / "tests/data"
PIECES = (("male_worksuit01", 1), ("male_casualsuit04", 1), ("shoes02", 1), ("fedora", 2))


def garments():
    out = []
    for name, times in PIECES:
        g = io.read(DATA / f"garments/neutral_default/{name}.obj")
        for _ in range(times):
            g = subdivide(g)
        out.append(g)
    return out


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
    G = garments()
    print(f"garments: {', '.join(f'{n} ({g.n_vertices})' for (n, _), g in zip(PIECES, G))}; "
          f"{sum(g.n_vertices for g in G)} vertices in all")
    bind_garment(src, skel, G[3]).apply(body, bskel)  # warm the compiled kernels
    rows = {"outfit": [], "singles": []}
    for _ in range(args.repeat):
        t = time.perf_counter()
        singles = [bind_garment(src, skel, g).apply(body, bskel) for g in G]
        t_single = time.perf_counter() - t
        t = time.perf_counter()
        binding = bind_garment(src, skel, G)
        t_bind = time.perf_counter() - t
        res = binding.apply(body, bskel)
        t_outfit = time.perf_counter() - t
        rows["singles"].append(t_single)
        rows["outfit"].append((t_outfit, t_bind))
    outfit = statistics.median(t for t, _ in rows["outfit"])
    bind = statistics.median(b for _, b in rows["outfit"])
    single = statistics.median(rows["singles"])
    parts = [m.V for m in binding.split(res, G)]
    print(f"outfit: bind + apply {outfit:.2f} s (bind {bind:.2f} s); four singles one after another {single:.2f} s; "
          f"ratio {outfit / single:.2f} (target <= 1); medians of {args.repeat}")
    print(f"crossings between the garments: outfit {pair_crossings(parts, G)}, singles "
          f"{pair_crossings([r.garment.V for r in singles], G)}, source {pair_crossings([g.V for g in G], G)}")
    rep = res.report
    print(f"outfit QA: inside {rep['penetrating_vertices']['final']}, body crossings "
          f"{rep['body_garment_crossings']['final']}, per garment self-intersections "
          f"{[g['self_intersections']['final'] for g in rep['garments']]} (source "
          f"{[g['self_intersections']['source'] for g in rep['garments']]})")


if __name__ == "__main__":
    main()
