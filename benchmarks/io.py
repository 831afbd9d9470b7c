"""Read/write throughput of every curve format on a synthetic groom, next to numpy's raw I/O of the same bytes.

    python benchmarks/io.py [--strands 100000] [--points 32] [--repeat 3]

Prints, per format: file size, median write and read time, points/s, and the ratio to ``np.tofile`` /
``np.fromfile`` of a byte array of the same size measured in the same run. Also times the acceptance case:
read the 3942-strand TressFX sample and write it as .hair.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path

import numpy as np

from dresser import Curves, io

ROOT = Path(__file__).resolve().parents[1]


def synthetic_groom(strands, points, seed=0):
    rng = np.random.default_rng(seed)
    theta = rng.uniform(0, 2 * np.pi, strands)
    phi = rng.uniform(0, 0.45 * np.pi, strands)
    roots = np.stack([np.sin(phi) * np.cos(theta), np.cos(phi), np.sin(phi) * np.sin(theta)], 1) * 10.0
    t = np.linspace(0, 1, points)
    growth = roots / 10.0 * 15.0
    P = roots[:, None, :] + t[None, :, None] * growth[:, None, :] + np.array([0, -20.0, 0]) * t[None, :, None] ** 2
    P = P.reshape(-1, 3).astype(np.float32).astype(np.float64)  # float32 values: every format holds them exactly
    return Curves(P, np.full(strands, points, np.int64),
                  curve_attributes={"root_uv": rng.random((strands, 2)).astype(np.float32).astype(np.float64)})


def timed(fn, repeat):
    times = []
    for _ in range(repeat):
        t = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t)
    return statistics.median(times)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strands", type=int, default=100_000)
    ap.add_argument("--points", type=int, default=32)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args(argv)
    groom = synthetic_groom(args.strands, args.points)
    k = groom.n_points
    print(f"synthetic groom: {args.strands} strands x {args.points} points = {k} points; median of {args.repeat}")
    print(f"{'format':<12}{'MB':>8}{'write s':>10}{'read s':>9}{'write pts/s':>14}{'read pts/s':>13}"
          f"{'np.tofile x':>13}{'np.fromfile x':>15}")
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for label, ext, opts in [("tfx binary", ".tfx", {"ascii": False}), ("tfx ascii", ".tfx", {"ascii": True}),
                                 (".hair", ".hair", {}), ("obj", ".obj", {}), ("usdc", ".usdc", {}),
                                 ("usda", ".usda", {})]:
            path = tmp / f"groom{ext}"
            tw = timed(lambda: io.write(path, groom, **opts), args.repeat)
            tr = timed(lambda: io.read(path), args.repeat)
            back = io.read(path)
            assert np.array_equal(back.P, groom.P), label
            size = path.stat().st_size
            raw = np.frombuffer(path.read_bytes(), np.uint8)
            raw_path = tmp / "raw.bin"
            tw_np = timed(lambda: raw.tofile(raw_path), args.repeat)
            tr_np = timed(lambda: np.fromfile(raw_path, np.uint8), args.repeat)
            print(f"{label:<12}{size / 1e6:8.1f}{tw:10.3f}{tr:9.3f}{k / tw:14.3g}{k / tr:13.3g}"
                  f"{tw / tw_np:13.1f}{tr / tr_np:15.1f}")
    src = ROOT / "tests/data/hair/tressfx_head_max4/hair_free_16_guide.tfx"
    with tempfile.TemporaryDirectory() as tmp:
        t = timed(lambda: io.write(Path(tmp) / "h.hair", io.read(src)), max(args.repeat, 5))
    print(f"read {src.name} (3942 strands) + write .hair: {t:.3f} s (median)")


if __name__ == "__main__":
    main()
