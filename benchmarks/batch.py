"""Batch benchmark (issue 17): ``dresser batch`` over a cast against the sum of the single command-line runs of the
same jobs, as processes, in the same run.

    python benchmarks/batch.py [--repeat N]

Jobs (the shared test data): the MakeHuman short02 cards from the base head and from the wide head onto the three other
heads each (6 hair jobs), the fedora and the casual suit from the neutral body onto three bodies each (6 garment jobs).
Each single run is one `dresser hair` / `dresser garment` process (start-up, reading, binding, one target, writing);
the batch binds each asset once and runs on every core. Prints both wall times (median of --repeat), their ratio (the
issue's target: at most 0.5 on this 2-core machine) and checks that every batch output has the single run's bytes.
"""

from __future__ import annotations

import argparse
import csv
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

DATA = Path(__file__).resolve().parents[1] / "tests/data"
HEADS = ("mh_head_00_base", "mh_head_01_cauc_male", "mh_head_05_wide_fat", "mh_head_07_child")
BODIES = ("male_heavy", "female_avg", "male_avg")


def jobs():
    rows = []
    for src in ("mh_head_00_base", "mh_head_05_wide_fat"):
        for tgt in [h for h in HEADS if h != src]:
            rows.append({"kind": "hair", "source_head": f"{DATA}/heads/{src}.obj",
                         "hair": f"{DATA}/hair/makehuman_cards/short02_on_{src}.obj",
                         "target_head": f"{DATA}/heads/{tgt}.obj", "output": f"{src}_on_{tgt}.obj"})
    for garment in ("fedora", "male_casualsuit02"):
        for body in BODIES:
            rows.append({"kind": "garment", "source_body": f"{DATA}/bodies/neutral_default/body_skin.obj",
                         "source_skeleton": f"{DATA}/bodies/neutral_default/skeleton_default.json",
                         "garment": f"{DATA}/garments/neutral_default/{garment}.obj",
                         "target_body": f"{DATA}/bodies/{body}/body_skin.obj",
                         "target_skeleton": f"{DATA}/bodies/{body}/skeleton_default.json",
                         "output": f"{garment}_on_{body}.obj"})
    return rows


def single_argv(row, out):
    if row["kind"] == "hair":
        return ["hair", "--source-head", row["source_head"], "--hair", row["hair"], "--target-head",
                row["target_head"], "-o", str(out)]
    return ["garment", "--source-body", row["source_body"], "--source-skeleton", row["source_skeleton"], "--garment",
            row["garment"], "--target-body", row["target_body"], "--target-skeleton", row["target_skeleton"], "-o",
            str(out)]


def dresser(*argv):
    proc = subprocess.run([sys.executable, "-m", "dresser", "-q", *map(str, argv)], capture_output=True, text=True)
    if proc.returncode not in (0, 1):
        raise SystemExit(f"dresser {' '.join(map(str, argv[:1]))} failed: {proc.stderr.strip()}")


def main():
    p = argparse.ArgumentParser()
    p.add_argument("--repeat", type=int, default=3)
    args = p.parse_args()
    rows = jobs()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        job_file = tmp / "jobs.csv"
        with open(job_file, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=sorted({k for r in rows for k in r}, key=lambda k: k != "kind"))
            w.writeheader()
            w.writerows(rows)
        dresser("garment", *single_argv(rows[-1], tmp / "warm.obj")[1:])  # numba's on-disk cache is warm for both
        (tmp / "single").mkdir()
        singles, batches = [], []
        for rep in range(args.repeat):
            t0 = time.perf_counter()
            for row in rows:
                dresser(*single_argv(row, tmp / "single" / row["output"]))
            singles.append(time.perf_counter() - t0)
            out = tmp / f"batch{rep}"
            t0 = time.perf_counter()
            dresser("batch", job_file, "-o", out)
            batches.append(time.perf_counter() - t0)
        same = all((tmp / f"batch{args.repeat - 1}" / r["output"]).read_bytes() ==
                   (tmp / "single" / r["output"]).read_bytes() for r in rows)
    s, b = statistics.median(singles), statistics.median(batches)
    print(f"{len(rows)} jobs ({sum(r['kind'] == 'hair' for r in rows)} hair, {sum(r['kind'] == 'garment' for r in rows)} "
          f"garment), median of {args.repeat}")
    print(f"  sum of single runs (processes): {s:7.2f} s   {[round(x, 2) for x in singles]}")
    print(f"  dresser batch (all cores):      {b:7.2f} s   {[round(x, 2) for x in batches]}")
    print(f"  ratio batch / singles:          {b / s:7.3f}   (target <= 0.5)")
    print(f"  outputs byte-identical to the single runs: {same}")


if __name__ == "__main__":
    main()
