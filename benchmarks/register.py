"""Registration benchmark: the ICT head (11248 vertices) onto the MakeHuman head (4244) and back.

    python benchmarks/register.py [--repeat N]   (trimesh, if installed, is timed on the same pairs as the reference)

For each direction: dresser's time (alignment + non-rigid ICP + projection) and its distance to the target surface
(median / p95 over the overlapping faces, relative to the target's bounding-box diagonal) and flipped triangles; in the
same run trimesh.registration.nricp_amberg on the same pair, started from dresser's similarity alignment (it has no
alignment of its own) with its default schedule, its time and the same distances measured the same way. Target: within
10 s each way on 2 cores, and at least as accurate as the reference. dresser runs ``--repeat`` times (default 3; the
median time is the figure, the results are identical each time), the reference once.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import igl
import numpy as np

from dresser import io
from dresser.geometry.surface import Surface
from dresser.register import register

ROOT = Path(__file__).resolve().parents[1] / "tests/data/heads"


def surface_distance(V, F, target):
    """Median, p95 (relative to the target diagonal) over the vertices and centroids of faces ``F``."""
    samples = np.vstack([V[np.unique(F)], V[F].mean(axis=1)])
    d = target.closest(samples)[0] / target.diagonal
    return float(np.median(d)), float(np.percentile(d, 95))


def flipped(V0, V1, F, R):
    n0 = igl.per_face_normals(np.ascontiguousarray(V0), F, np.zeros(0)) @ R.T
    n1 = igl.per_face_normals(np.ascontiguousarray(V1), F, np.zeros(0))
    return int(((n0 * n1).sum(axis=1) < 0).sum())


def run(name, source, target, repeat):
    tsurf = Surface.from_mesh(target)
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        reg = register(source, target)
        times.append(time.perf_counter() - t)
    ours = float(np.median(times))
    rep = reg.report
    sim = rep["similarity"]
    R = np.array(sim["rotation"])
    aligned = sim["scale"] * source.V @ R.T + np.array(sim["translation"])
    # the overlapping region (faces whose vertices found a target point): both methods are measured on it
    over = source.F[reg.valid[source.F].all(axis=1)]
    med, p95 = surface_distance(reg.mesh.V, over, tsurf)
    amed, ap95 = surface_distance(reg.mesh.V, source.F, tsurf)
    print(f"{name}: dresser {ours:.2f} s (median of {repeat}: {', '.join(f'{x:.2f}' for x in times)}; last run align "
          f"{rep['timings_s']['align']:.2f} s, nicp {rep['timings_s']['nicp']:.2f} s); "
          f"distance over the overlap ({over.shape[0]} of {source.F.shape[0]} faces) median {100 * med:.3f} %, "
          f"p95 {100 * p95:.3f} % of the diagonal (whole skin, non-overlapping parts left off the target by design: "
          f"{100 * amed:.3f} / {100 * ap95:.3f} %); flipped {rep['flipped_triangles']}")
    try:
        import trimesh
        from trimesh.registration import nricp_amberg
    except ImportError:
        print("  reference: trimesh is not installed (pip install trimesh rtree) - not timed")
        return
    src_tm = trimesh.Trimesh(aligned, source.F, process=False)
    tgt_tm = trimesh.Trimesh(target.V, target.F, process=False)
    t = time.perf_counter()
    try:
        V_ref = nricp_amberg(src_tm, tgt_tm)
    except Exception as e:  # noqa: BLE001 - the reference's failure is a result too
        print(f"  reference trimesh {trimesh.__version__} nricp_amberg failed after {time.perf_counter() - t:.1f} s: {e}")
        return
    theirs = time.perf_counter() - t
    rmed, rp95 = surface_distance(V_ref, over, tsurf)
    ramed, rap95 = surface_distance(V_ref, source.F, tsurf)
    print(f"  reference trimesh {trimesh.__version__} nricp_amberg (from our alignment): {theirs:.2f} s; distance over "
          f"the same faces median {100 * rmed:.3f} %, p95 {100 * rp95:.3f} % (whole skin {100 * ramed:.3f} / "
          f"{100 * rap95:.3f} %); flipped {flipped(aligned, V_ref, source.F, np.eye(3))}; "
          f"time ratio dresser / reference {ours / theirs:.2f}")
    print(f"  target: within 10 s: {'met' if ours <= 10 else 'MISSED'}; at least as accurate (median and p95): "
          f"{'met' if med <= rmed and p95 <= rp95 else 'MISSED'}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3, help="dresser runs per direction (median reported)")
    args = ap.parse_args()
    mh = io.read(ROOT / "mh_head_00_base.obj")
    ict = io.read(ROOT / "ict_head_00_neutral.obj")
    run("ICT (11248) onto MH (4244)", ict, mh, max(1, args.repeat))
    run("MH (4244) onto ICT (11248)", mh, ict, max(1, args.repeat))


if __name__ == "__main__":
    main()
