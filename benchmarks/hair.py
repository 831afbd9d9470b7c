"""Hair retargeting benchmark: synthetic grooms on the MakeHuman base head onto the wide/fat head.

    python benchmarks/hair.py [--strands 10000 100000] [--points 32] [--iterations 20] [--repeat 3]

For each groom size: time of every bind and apply step (median of ``--repeat`` runs), peak memory (tracemalloc, numpy included), and, in the
same run, libigl's ``arap_precomputation`` + ``arap_solve`` on the same cage with the same constrained vertices
(the head vertices are cage vertices, so "nearest cage vertices" are exact) and the same iteration count.
Prints the ratio of libigl's ARAP time to ours.
"""

from __future__ import annotations

import argparse
import time
import tracemalloc
from pathlib import Path

import igl
import numpy as np

from dresser import Curves, io
from dresser.geometry.surface import Surface
from dresser.hair import bind_hair

ROOT = Path(__file__).resolve().parents[1]


def grow_groom(head, strands, points, length=1.6, seed=0):
    """Strands rooted on the scalp (upper back of the head), growing out along the normal and falling."""
    rng = np.random.default_rng(seed)
    skin = Surface.from_mesh(head)
    V, F = skin.V, skin.F
    c = V.mean(axis=0)
    cent = V[F].mean(axis=1)
    scalp = (cent[:, 1] > c[1] + 0.1 * np.ptp(V[:, 1])) & (cent[:, 2] < c[2] + 0.25 * np.ptp(V[:, 2]))
    tri = np.flatnonzero(scalp)
    area = np.linalg.norm(np.cross(V[F[tri, 1]] - V[F[tri, 0]], V[F[tri, 2]] - V[F[tri, 0]]), axis=1)
    pick = tri[rng.choice(tri.size, strands, p=area / area.sum())]
    b = rng.dirichlet([1, 1, 1], strands)
    roots = np.einsum("sk,skd->sd", b, V[F[pick]])
    n = skin.N[pick]
    t = np.linspace(0, 1, points)[None, :, None]
    down = np.array([0, -1.0, 0])
    P = roots[:, None, :] + length * t * (0.35 * n[:, None, :] + 0.2 * t * down) \
        + 0.08 * length * t ** 2 * n[:, None, :]
    return Curves(P.reshape(-1, 3), np.full(strands, points, np.int64))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strands", type=int, nargs="+", default=[10_000, 100_000])
    ap.add_argument("--points", type=int, default=32)
    ap.add_argument("--iterations", type=int, default=20, help="ARAP iterations (the apply stops earlier at --tol "
                    "1e-4; the libigl comparison runs exactly this many)")
    ap.add_argument("--skip-libigl", action="store_true")
    ap.add_argument("--repeat", type=int, default=3, help="bind + apply + apply again this many times; medians printed")
    args = ap.parse_args(argv)
    data = ROOT / "tests/data/heads"
    head = io.read(data / "mh_head_00_base.obj")
    target = io.read(data / "mh_head_05_wide_fat.obj")
    for strands in args.strands:
        groom = grow_groom(head, strands, args.points)
        print(f"\n== {strands} strands x {args.points} points = {groom.n_points} points")
        runs = []
        for k in range(args.repeat):
            if k == 0:
                tracemalloc.start()
            t0 = time.perf_counter()
            binding = bind_hair(head, groom)
            t1 = time.perf_counter()
            res = binding.apply(target, iterations=args.iterations)
            t2 = time.perf_counter()
            binding.apply(target, iterations=args.iterations)
            t3 = time.perf_counter()
            if k == 0:
                _, peak = tracemalloc.get_traced_memory()
                tracemalloc.stop()
            runs.append({"bind": t1 - t0, "apply": t2 - t1, "again": t3 - t2, "e2e": t2 - t0,
                         **{f"bind_{n}": v for n, v in binding.timings.items()},
                         **{n: v for n, v in res.report["timings_s"].items() if not n.startswith("bind_")}})
            print(f"  run {k + 1}: bind {t1 - t0:.2f} s, apply {t2 - t1:.2f} s, again {t3 - t2:.2f} s")
        med = {n: float(np.median([r[n] for r in runs])) for n in runs[0]}
        rep = res.report
        print(f"cage: {rep['cage']['vertices']} vertices, {rep['cage']['tets']} tets, min quality "
              f"{rep['cage']['min_quality']:.3f}")
        print(f"median of {len(runs)} runs:")
        print(f"bind {med['bind']:.2f} s: " + ", ".join(f"{n[5:]} {med[n]:.2f}" for n in med if n.startswith("bind_")))
        print(f"apply {med['apply']:.2f} s ({rep['iterations']} ARAP iterations): "
              + ", ".join(f"{n} {med[n]:.2f}" for n in med if n not in ("bind", "apply", "again", "e2e")
                          and not n.startswith("bind_")))
        print(f"apply again {med['again']:.2f} s; end to end (bind + apply) {med['e2e']:.2f} s (target 3 s: "
              f"{med['e2e'] / 3:.1f}x); further target {med['again']:.2f} s (target 1 s); peak memory "
              f"{peak / 2**30:.2f} GiB (first run; target 3 GB)")
        print(f"QA: new penetrations {rep['penetrating_points']['new']}, crossing segments "
              f"{rep['crossing_segments']['after_repair']}, inverted tets {rep['inverted_tets']}, roots on scalp "
              f"{rep['root_offset']['on_scalp']} (max offset {rep['root_offset']['max_relative_to_diagonal']:.2e} of "
              f"the diagonal), length ratio / head scale {rep['length_ratio']['median_over_head_scale']:.3f}")
        t = time.perf_counter()
        ff = binding.apply(target, energy="flipfree", iterations=args.iterations).report
        print(f"flipfree apply {time.perf_counter() - t:.2f} s (untangle {ff['timings_s']['untangle']:.2f} s): inverted "
              f"tets {rep['inverted_tets']} -> {ff['inverted_tets']}, released head constraints "
              f"{ff['untangle']['released_constraints'] if ff['untangle'] else 0}, residual max "
              f"{ff['constraint_residual']['max']:.3g} ({ff['constraint_residual']['max'] / binding.params['edge_length']:.2f}"
              f" cage edges), new penetrations {ff['penetrating_points']['new']}")
        # ours vs libigl on the same cage, same constraints, same iterations
        solver = binding.solver
        cage = binding.cage
        hv = cage.head_vertex
        Xc = np.zeros((cage.n_head, 3))
        np.add.at(Xc, hv, target.V)
        Xc /= np.bincount(hv, minlength=cage.n_head)[:, None]
        from dresser.deform import ArapSolver

        times = {"ours": [], "ours_pre": [], "igl": [], "igl_pre": []}
        for _ in range(args.repeat):
            t = time.perf_counter()
            X_ours, info = solver.solve(Xc, iterations=args.iterations, tol=0.0)
            times["ours"].append(time.perf_counter() - t)
            t = time.perf_counter()
            ArapSolver.build(cage.X, cage.T, np.arange(cage.n_head))
            times["ours_pre"].append(time.perf_counter() - t)
            if args.skip_libigl:
                continue
            data_ = igl.ARAPData()
            data_.max_iter = args.iterations
            b = np.arange(cage.n_head, dtype=np.int32)
            t = time.perf_counter()
            igl.arap_precomputation(cage.X, cage.T, 3, b, data_)
            times["igl_pre"].append(time.perf_counter() - t)
            t = time.perf_counter()
            X_igl = igl.arap_solve(Xc, data_, cage.X.copy())
            times["igl"].append(time.perf_counter() - t)
        if args.skip_libigl:
            continue
        ours, ours_pre, ig, ig_pre = (float(np.median(times[n])) for n in ("ours", "ours_pre", "igl", "igl_pre"))
        e_igl = solver.energy(X_igl, info["scale"])
        print(f"ARAP solve ({args.iterations} iterations, median of {args.repeat}): ours {ours:.2f} s, libigl {ig:.2f} s, ratio {ig / ours:.1f}x; "
              f"precomputation ours {ours_pre:.2f} s, libigl {ig_pre:.2f} s, ratio {ig_pre / ours_pre:.1f}x; "
              f"energy ours {info['final_energy']:.4g}, libigl's result {e_igl:.4g}")


if __name__ == "__main__":
    main()
