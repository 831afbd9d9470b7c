"""Loading a saved binding, checked: what the checks of a binding file cost (issue 30), against a baseline dresser.

    python benchmarks/binding_load.py [--strands 100000] [--repeat 7] [--baseline-src DIR]

A groom of ``--strands`` strands (32 points each, :func:`hair.grow_groom` on the MakeHuman base head) and the casual
suit are bound once and saved by the dresser under test, and, with ``--baseline-src`` (the ``src`` folder of another
dresser checkout, e.g. a ``git worktree`` of the commit before), by that dresser too, each writing its own format.
Then, alternating between the two, a fresh process per run (1) loads its own binding (``binding_file.load`` with
the inputs read beforehand; the cage factorization in this process) and reports the load's wall time, and (2) runs
the command a user runs, ``dresser hair`` / ``dresser garment ... --binding B`` onto one target, timed as a whole
process; medians of ``--repeat`` and their ratios (under test / baseline) are printed, and the load's parts for the
dresser under test: opening and checking the container, the entries' digests, and decoding the tree against the
schema with its checks and rebuilds.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests/data"

#: run in a child process: KIND BINDING INPUTS_JSON -> prints {"load": seconds}
CHILD = r"""
import json, sys, time
kind, path, names = sys.argv[1], sys.argv[2], json.loads(sys.argv[3])
from dresser import binding_file, io
inputs = {}
for name, (file, k) in names.items():
    inputs[name] = (file, io.read(file, **({"kind": k} if k else {"prefer": "curves"})))
t = time.perf_counter()
binding_file.load(path, kind, inputs)
print(json.dumps({"load": time.perf_counter() - t}))
"""


def command(src, argv):
    """Wall seconds of one ``python -m dresser`` process with ``src`` first on the path."""
    import time

    env = dict(os.environ, PYTHONPATH=str(src))
    t = time.perf_counter()
    proc = subprocess.run([sys.executable, "-m", "dresser", "-q", *map(str, argv)], capture_output=True, text=True,
                          env=env, cwd=ROOT)
    if proc.returncode not in (0, 1):
        raise SystemExit(proc.stderr[-2000:])
    return time.perf_counter() - t


def child(src, *args):
    env = dict(os.environ, PYTHONPATH=str(src))
    proc = subprocess.run([sys.executable, "-c", CHILD, *map(str, args)], capture_output=True, text=True, env=env)
    if proc.returncode:
        raise SystemExit(proc.stderr[-2000:])
    return json.loads(proc.stdout.strip().splitlines()[-1])


def parts(kind, path, names, repeat):
    """Medians of the loader's parts for the dresser under test, in this process: the container (open, header,
    entries, digests) and the tree decoded with its checks."""
    import time

    from dresser import binding_file, binding_schema, io

    inputs = {n: (f, io.read(f, **({"kind": k} if k else {"prefer": "curves"}))) for n, (f, k) in names.items()}
    objects = {n: o for n, (_, o) in inputs.items()}
    container, decode, digests = [], [], []
    for _ in range(repeat):
        t = time.perf_counter()
        z, buf, name = binding_file._open(path)
        meta = binding_file._meta(z, name)
        infos = binding_file._entries(z, buf, meta, name)
        arrays = {e[:-4]: buf.array(i) for e, i in infos.items()}
        t1 = time.perf_counter()
        assert all(buf.digest_ok(i, meta["entries"][e]) for e, i in infos.items())
        t2 = time.perf_counter()
        ctx = binding_schema.Context(name, arrays, objects, 1 << 40, factor=binding_file._factor)
        binding_schema.load_tree(kind, meta["tree"], ctx)
        t3 = time.perf_counter()
        container.append(t1 - t)
        digests.append(t2 - t1)
        decode.append(t3 - t2)
        z.close()
    return statistics.median(container), statistics.median(digests), statistics.median(decode)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--strands", type=int, default=100_000)
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--baseline-src", help="src folder of the dresser to compare with")
    args = ap.parse_args(argv)
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from hair import grow_groom, write_groom

    from dresser import io

    import shutil

    work = Path(tempfile.mkdtemp(prefix="dresser-binding-load-"))
    head = DATA / "heads/mh_head_00_base.obj"
    groom = work / "groom.hair"
    write_groom(groom, grow_groom(io.read(head), args.strands, 32))
    body = DATA / "bodies/neutral_default"
    suit = DATA / "garments/neutral_default/male_casualsuit02.obj"
    cases = {"hair": ("hair", {"source_head": (str(head), "mesh"), "hair": (str(groom), None)},
                      ["hair", "--source-head", head, "--hair", groom, "--target-head",
                       DATA / "heads/mh_head_05_wide_fat.obj"]),
             "casual suit": ("garment", {"source_body": (str(body / "body_skin.obj"), "mesh"),
                                         "source_skeleton": (str(body / "skeleton_default.json"), "skeleton"),
                                         "garment": (str(suit), "mesh")},
                             ["garment", "--source-body", body / "body_skin.obj", "--source-skeleton",
                              body / "skeleton_default.json", "--garment", suit, "--target-body",
                              DATA / "bodies/male_heavy/body_skin.obj", "--target-skeleton",
                              DATA / "bodies/male_heavy/skeleton_default.json"])}
    dressers = {"test": ROOT / "src"}
    if args.baseline_src:
        dressers["baseline"] = Path(args.baseline_src).resolve()
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}; "
          f"{args.strands} strands x 32 points; medians of {args.repeat} processes, alternating")
    for label, (kind, names, argv) in cases.items():
        ext = ".hair" if kind == "hair" else ".obj"  # the groom written as it was read (binary), the garment as OBJ
        files = {}
        for who, src in dressers.items():
            files[who] = work / f"{kind}-{who}.npz"
            command(src, [*argv, "-o", work / f"{kind}-{who}-saved{ext}", "--save-binding", files[who]])
        times = {who: [] for who in dressers}
        runs = {who: [] for who in dressers}
        for _ in range(args.repeat):
            for who, src in dressers.items():
                times[who].append(child(src, kind, files[who], json.dumps(names))["load"])
                runs[who].append(command(src, [*argv, "-o", work / f"{kind}-{who}{ext}", "--binding", files[who]]))
        med = {who: statistics.median(t) for who, t in times.items()}
        run = {who: statistics.median(t) for who, t in runs.items()}
        size = files["test"].stat().st_size / 1e6
        line = (f"{label}: binding {size:.1f} MB; load {med['test']:.3f} s, the command with --binding "
                f"{run['test']:.2f} s")
        if "baseline" in med:
            line += (f"; baseline ({files['baseline'].stat().st_size / 1e6:.1f} MB) {med['baseline']:.3f} s and "
                     f"{run['baseline']:.2f} s: ratios {med['test'] / med['baseline']:.2f} and "
                     f"{run['test'] / run['baseline']:.2f}")
        print(line)
        c, d, t = parts(kind, files["test"], names, args.repeat)
        print(f"  parts (in one process): container and headers {c:.3f} s, entry digests {d:.3f} s (a side thread "
              f"in the load), tree decoded with its checks and rebuilds {t:.3f} s")
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
