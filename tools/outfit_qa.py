"""Outfits worn together onto every body: crossings between every two garments (exact, both ways) against the source
pair and MakeHuman's fits of both, each garment's own guarantees, stiff pieces' p95 normal deviation.

    python tools/outfit_qa.py DATA [--outfits suit+shoes02+fedora ...]

DATA holds bodies/<body>/{body_skin.obj,skeleton_default.json} and garments/<body>/<garment>.obj (the layout of the
shared data and of tests/data); the source is neutral_default (``--source`` another body: MakeHuman's fits on it
become the source garments).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from dresser import io
from dresser.garment import bind_garment
from dresser.geometry.intersections import mesh_crossings
from dresser.geometry.normals import face_normals
from dresser.jobs.verdict import garment_failures

DEFAULT = [f"{s}+{shoes}+fedora" for s in ("male_casualsuit02", "male_casualsuit04", "male_worksuit01",
                                          "female_elegantsuit01", "female_sportsuit01")
           for shoes in ("shoes02", "shoes03")]


def p95(G, V):
    a = np.degrees(np.arccos(np.clip((face_normals(G.V, G.F) * face_normals(np.ascontiguousarray(V), G.F)).sum(1),
                                     -1.0, 1.0)))
    return float(np.percentile(a, 95))


def pairs(Vs, G):
    return {(i, j): mesh_crossings(Vs[i], G[i].F, Vs[j], G[j].F).count
            for i in range(len(G)) for j in range(i + 1, len(G))}


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", type=Path)
    ap.add_argument("--outfits", nargs="+", default=DEFAULT)
    ap.add_argument("--bodies", nargs="+", default=None, help="targets (default: every other body of the three)")
    ap.add_argument("--source", default="neutral_default")
    args = ap.parse_args()
    D = args.data
    src = io.read(D / f"bodies/{args.source}/body_skin.obj")
    skel = io.read(D / f"bodies/{args.source}/skeleton_default.json")
    if args.bodies is None:
        args.bodies = [b for b in ("female_avg", "male_avg", "male_heavy", "neutral_default") if b != args.source]
    bodies = {b: (io.read(D / f"bodies/{b}/body_skin.obj"), io.read(D / f"bodies/{b}/skeleton_default.json"))
              for b in args.bodies}
    worse_src = worse_mh = runs = fails = 0
    for outfit in args.outfits:
        names = outfit.split("+")
        G = [io.read(D / f"garments/{args.source}/{n}.obj") for n in names]
        source = pairs([g.V for g in G], G)
        t = time.perf_counter()
        binding = bind_garment(src, skel, G)
        for b, (body, bskel) in bodies.items():
            res = binding.apply(body, bskel)
            Vs = [m.V for m in binding.split(res, G)]
            mh = [io.read(D / f"garments/{b}/{n}.obj").V for n in names]
            ours, peer = pairs(Vs, G), pairs(mh, G)
            failed = garment_failures(res.report)
            runs += 1
            fails += bool(failed)
            cells = []
            for (i, j), c in ours.items():
                if source[(i, j)] or c or peer[(i, j)]:
                    worse_src += c > source[(i, j)]
                    worse_mh += c > peer[(i, j)]
                    cells.append(f"{names[i][:12]}+{names[j][:12]} {c} (src {source[(i, j)]}, MH {peer[(i, j)]})")
            stiff = [f"{n} {p95(g, v):.1f} (MH {p95(g, m):.1f})" for n, g, v, m in zip(names, G, Vs, mh)
                     if n.startswith(("shoes", "fedora"))]
            rep = res.report
            own = [f"{g['self_intersections']['final']}/{g['self_intersections']['source']}"
                   for g in rep["garments"]]
            print(f"{outfit} on {b}: {'; '.join(cells)} | inside {rep['penetrating_vertices']['final']}, body "
                  f"{rep['body_garment_crossings']['final']}, self {' '.join(own)} | p95 {', '.join(stiff)} | "
                  f"{'FAILS: ' + '; '.join(failed) if failed else 'exit 0'}", flush=True)
        print(f"  ({time.perf_counter() - t:.1f} s for the outfit's bind and {len(bodies)} bodies)")
    print(f"{runs} runs: {fails} fail their own QA; garment pairs crossing more than the source {worse_src}, more "
          f"than MakeHuman's fits {worse_mh}")


if __name__ == "__main__":
    main()
