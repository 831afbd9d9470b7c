"""Registration against a known truth (issue 15.3): MakeHuman heads of one topology, so vertex k of one corresponds
to vertex k of the other, and 280-vertex LODs of them (``tests/test_register._coarse_lod``: kept vertices, so the
truth is their indices).

    python benchmarks/register_truth.py

For every pair (the base head onto cauc_male, wide_fat, child; full -> full, 280 -> full, full -> 280): the error of
the registered vertices against their true positions (median / p95 of the target's diagonal, no landmarks), by region
of the source (crown, back, face, sides and ears, neck: MakeHuman is y-up, +z forward), and two figures that say how
far *any* shape-only registration can get:

- the same full -> full run given the true positions of the 10 marked features as landmarks (nose tip, chin, eye
  corners, ear tops and rims) and, beyond that, 20 true vertices on the crown and the back;
- the as-rigid-as-possible distortion (area-weighted mean of sum (sigma_i / s - 1)^2 over the triangles, sigma the
  singular values of each triangle's map, s the map's global scale) of the true map and of the registered one: a
  registration that keeps the design minimizes distortion; when the truth is more distorted than the fit, no
  regularizer of that kind finds it.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from dresser import io
from dresser.register import register

ROOT = Path(__file__).resolve().parents[1] / "tests"
sys.path.insert(0, str(ROOT))
from test_register import _coarse_lod  # noqa: E402  (the test's LOD builder: one definition)

TARGETS = ("mh_head_01_cauc_male.obj", "mh_head_05_wide_fat.obj", "mh_head_07_child.obj")


def regions(V):
    """Boolean masks of the source's regions from its bounding box (MakeHuman: y up, +z forward)."""
    lo, hi = V.min(axis=0), V.max(axis=0)
    r = (V - lo) / (hi - lo)
    side = np.abs(r[:, 0] - 0.5) > 0.4
    return {"crown": r[:, 1] > 0.8, "back": (r[:, 2] < 0.3) & (r[:, 1] > 0.3), "face": (r[:, 2] > 0.7) & ~side,
            "sides/ears": side & (r[:, 1] > 0.3), "neck": r[:, 1] <= 0.3}


def arap_distortion(V0, V1, F):
    def frames(V):
        a, b = V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]]
        e1 = a / np.linalg.norm(a, axis=1)[:, None]
        n = np.cross(a, b)
        e2 = np.cross(n / np.linalg.norm(n, axis=1)[:, None], e1)
        return np.stack([np.stack([(a * e1).sum(1), (a * e2).sum(1)], 1), np.stack([(b * e1).sum(1),
                                                                                   (b * e2).sum(1)], 1)], 2)
    s = np.linalg.svd(frames(V1) @ np.linalg.inv(frames(V0)), compute_uv=False)
    area = 0.5 * np.linalg.norm(np.cross(V0[F[:, 1]] - V0[F[:, 0]], V0[F[:, 2]] - V0[F[:, 0]]), axis=1)
    scale = np.exp((area * np.log(s).mean(axis=1)).sum() / area.sum())
    return float((area * ((s / scale - 1) ** 2).sum(axis=1)).sum() / area.sum())


def pct(e):
    return f"{100 * np.median(e):5.2f} / {100 * np.percentile(e, 95):5.2f} %"


def main():
    heads = ROOT / "data/heads"
    base = io.read(heads / "mh_head_00_base.obj")
    marked = json.loads((heads / "features.json").read_text())["heads/mh_head_00_base.obj"]
    features = [int(v) for k, v in marked.items() if k != "chin_pogonion"]
    lod, kept = _coarse_lod(base, 280)
    reg_base = regions(base.V)
    rng = np.random.default_rng(0)
    extra = list(rng.choice(np.flatnonzero(reg_base["crown"]), 10, replace=False)) + \
        list(rng.choice(np.flatnonzero(reg_base["back"]), 10, replace=False))
    print("true vertices, median / p95 of the target diagonal (goal 15.3: 280 <-> 4k within 0.3 / 2 %)")
    for name in TARGETS:
        target = io.read(heads / name)
        diag = float(np.linalg.norm(np.ptp(target.V, axis=0)))
        lod_t, kept_t = _coarse_lod(target, 280)
        cases = [("full -> full", base, target, np.arange(base.n_vertices), np.arange(base.n_vertices), {}),
                 ("280 -> full", lod, target, kept, np.arange(target.n_vertices), {}),
                 ("full -> 280", base, lod_t, kept_t, None, {}),
                 ("full -> full, 10 true features", base, target, None, None,
                  {"landmarks": [(i, i) for i in features]}),
                 ("full -> full, 10 features + 20 crown/back", base, target, None, None,
                  {"landmarks": [(int(i), int(i)) for i in features + extra]})]
        print(f"\nbase -> {name}")
        for label, src, tgt, src_ids, _, kw in cases:
            t0 = time.perf_counter()
            reg = register(src, tgt, **kw)
            dt = time.perf_counter() - t0
            if label == "full -> 280":  # base vertex k of the kept ones vs the target's vertex k (an LOD vertex)
                err = np.linalg.norm(reg.mesh.V[src_ids] - lod_t.V, axis=1) / diag
                region = {k: m[src_ids] for k, m in reg_base.items()}
            else:
                ids = np.arange(src.n_vertices) if src_ids is None else src_ids
                err = np.linalg.norm(reg.mesh.V - target.V[ids], axis=1) / diag
                region = {k: m[ids] for k, m in reg_base.items()}
            by = "  ".join(f"{k} {pct(err[m])}" for k, m in region.items() if m.any())
            print(f"  {label:42s} {pct(err)}  ({dt:.1f} s)  |  {by}")
            if label == "full -> full":
                print(f"  {'ARAP distortion of the map':42s} true {arap_distortion(base.V, target.V, base.F):.4f}"
                      f"  registered {arap_distortion(base.V, reg.mesh.V, base.F):.4f}")


if __name__ == "__main__":
    main()
