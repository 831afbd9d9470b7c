"""Fuzzing dresser's readers: seeds, coverage-guided targets (atheris) and a campaign of damaged files.

    python tools/fuzz.py seeds                      # (re)write the seed corpus tests/data/fuzz/ from tests/data
    python tools/fuzz.py atheris FORMAT [-runs=N -max_total_time=S ...] [CORPUS_DIR ...]
    python tools/fuzz.py campaign [--files 2000] [--seed 1] [--formats obj,ply] [--findings DIR]
    python tools/fuzz.py check FILE ...             # what a user would see, one verdict per file

A file passes when the command line answers it the way the README promises: ``dresser info FILE`` and
``dresser convert FILE OUT`` either succeed (exit 0, nothing on stderr but ``dresser: note:`` lines) or refuse with
exactly one line ``dresser: error: FILE...`` and exit status 2, leave no output behind, stay within a few times the
file's size in memory and a few seconds per megabyte. Anything else (a traceback, an internal error, a warning on
the terminal, a hang, a crash of the process, memory beyond the bound) is a finding.

The campaign runs each damaged file in a worker process with an address-space limit and a deadline, so a hang or
an out-of-memory condition is seen as such instead of stopping the campaign; a finding is copied to ``--findings``
with what happened. The atheris targets run in process: a reader raising anything but a ``DresserError``, or
letting a numpy warning out, is a crash, and libFuzzer keeps the input (``crash-*``).
"""

from __future__ import annotations

import argparse
import contextlib
import io as _io
import json
import os
import re
import select
import shutil
import subprocess
import sys
import tempfile
import time
import tracemalloc
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
SEEDS = ROOT / "tests/data/fuzz"

#: fuzz target -> (file extension, output extension for the convert check)
TARGETS = {
    "obj": (".obj", ".ply"),
    "ply": (".ply", ".obj"),
    "tfx": (".tfx", ".hair"),
    "hair": (".hair", ".tfx"),
    "usda": (".usda", ".obj"),
    "usdc": (".usdc", ".obj"),
    "json": (".json", ".json"),
}

#: memory a check may take: this many times the file's size, beyond a fixed floor (the interpreter's own churn)
MEMORY_FACTOR = 16
MEMORY_FLOOR = 48 * 2**20
#: files at least this large show memory and time per size in the summary
LARGE = 256 * 1024
#: time a check may take: a floor plus this much per megabyte of file
SECONDS_FLOOR = 10.0
SECONDS_PER_MB = 3.0


def target_of(path):
    ext = Path(path).suffix.lower()
    for name, (e, _) in TARGETS.items():
        if e == ext:
            return name
    return None


# -- seeds ---------------------------------------------------------------------------------------------------------

def write_seeds(out=SEEDS):
    """Small files of every format and variant, cut from the real data in tests/data (so a mutation meets real
    structure), with UVs, normals, groups and curve attributes where the format holds them."""
    import numpy as np

    from dresser import Curves, Mesh, io
    from dresser.model import FaceSet

    out.mkdir(parents=True, exist_ok=True)
    data = ROOT / "tests/data"
    hat = io.read(data / "garments/neutral_default/fedora.obj")
    off = hat.face_offsets
    keep = 40
    fv = hat.face_vertices[:off[keep]]
    used, local = np.unique(fv, return_inverse=True)
    V = hat.V[used]
    lo, hi = V.min(axis=0), V.max(axis=0)
    uv = (V[:, [0, 2]] - lo[[0, 2]]) / (hi - lo)[[0, 2]]
    normals = np.tile([0.0, 1.0, 0.0], (V.shape[0], 1))
    groups = FaceSet(("crown", "brim"), (np.arange(keep) >= keep // 2).astype(np.int64))
    mesh = Mesh(V, local, hat.face_sizes[:keep], uv=uv, face_uv=local, normals=normals, face_normals=local,
                face_sets={"group": groups})
    io.write(out / "mesh.obj", mesh)
    io.write(out / "mesh_ascii.ply", Mesh(V, local, hat.face_sizes[:keep], uv=uv), ascii=True)
    io.write(out / "mesh_binary.ply", Mesh(V, local, hat.face_sizes[:keep], uv=uv), ascii=False)
    io.write(out / "mesh.usda", Mesh(V, local, hat.face_sizes[:keep], uv=uv, face_uv=local,
                                     face_sets={"group": groups}))
    io.write(out / "mesh.usdc", Mesh(V, local, hat.face_sizes[:keep], uv=uv, face_uv=local))
    groom = io.read(data / "hair/tressfx_head_max4/hair_front_16_guide.tfx")
    s = 4
    k = int(groom.counts[:s].sum())
    P = groom.P[:k]
    counts = groom.counts[:s]
    strands = Curves(P, counts, point_attributes={"width": np.linspace(0.01, 0.02, k)},
                     curve_attributes={"root_uv": np.tile([0.25, 0.5], (s, 1))})
    io.write(out / "groom.usda", strands)
    io.write(out / "groom.usdc", strands)
    io.write(out / "groom.hair", Curves(P, counts, point_attributes={"width": np.linspace(0.01, 0.02, k)}))
    io.write(out / "groom_ascii.tfx", Curves(P, counts), ascii=True)
    io.write(out / "groom_binary.tfx", Curves(P, counts), ascii=False)
    io.write(out / "strands.obj", Curves(P, counts))
    spline = Curves(P[:8], np.array([8]), kind="bspline", degrees=np.array([3]),
                    knots=np.array([0, 0, 0, 0, 1, 2, 3, 4, 5, 5, 5, 5], float))
    io.write(out / "bspline.obj", spline)
    skel = json.loads((data / "bodies/neutral_default/skeleton_default.json").read_text())
    names = skel["bones"]
    first = [i for i, p in enumerate(skel["parents"]) if p < 6][:6]
    small = {key: value for key, value in skel.items() if not isinstance(value, list)}
    remap = {old: new for new, old in enumerate(first)}
    small["bones"] = [names[i] for i in first]
    small["parents"] = [remap.get(skel["parents"][i], -1) for i in first]
    for key in ("heads", "tails"):
        small[key] = [skel[key][i] for i in first]
    (out / "skeleton.json").write_text(json.dumps(small, indent=1) + "\n")
    return sorted(p.name for p in out.iterdir() if target_of(p))


# -- one file as the command line sees it --------------------------------------------------------------------------

@contextlib.contextmanager
def _captured_stderr():
    """Everything written to the process's stderr (Python and C++ alike: USD prints its diagnostics on fd 2)."""
    sys.stderr.flush()
    saved = os.dup(2)
    with tempfile.TemporaryFile() as tmp:
        os.dup2(tmp.fileno(), 2)
        text = _io.StringIO()
        try:
            with contextlib.redirect_stderr(text):
                yield text
        finally:
            sys.stderr.flush()
            os.dup2(saved, 2)
            os.close(saved)
            tmp.seek(0)
            text.write(tmp.read().decode("utf-8", "replace"))


def check_file(path, workdir):
    """Run ``info`` and ``convert`` on ``path`` as a user would; returns a verdict dict (``ok`` bool, ``what``)."""
    from dresser.cli import main

    path = Path(path)
    size = path.stat().st_size
    verdict = {"file": str(path), "bytes": size, "ok": True, "what": "", "seconds": 0.0, "peak_mib": 0.0}
    out_ext = _output_extension(path)
    out_dir = Path(tempfile.mkdtemp(dir=workdir))
    out = out_dir / f"converted{out_ext}"
    before = path.read_bytes()
    t = time.perf_counter()
    tracemalloc.start()
    try:
        for argv in (["info", str(path)], ["convert", str(path), str(out)]):
            with _captured_stderr() as err:
                try:
                    status = main(argv)
                except SystemExit as e:  # argparse
                    status = e.code
                except BaseException as e:  # noqa: BLE001 - a leak is what this looks for
                    status = f"raised {type(e).__name__}: {e}"
            text = err.getvalue()
            problem = judge(argv[0], status, text, path, out)
            if problem:
                verdict.update(ok=False, what=problem, status=str(status), stderr=text[-2000:])
                break
            if status != 0:
                verdict["refused"] = True
                if any(out_dir.iterdir()):
                    verdict.update(ok=False, what=f"{argv[0]} failed but left {sorted(os.listdir(out_dir))}")
                break
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
        shutil.rmtree(out_dir, ignore_errors=True)
    verdict["seconds"] = time.perf_counter() - t
    verdict["peak_mib"] = peak / 2**20
    if verdict["ok"] and path.read_bytes() != before:
        verdict.update(ok=False, what="the input file was modified")
    if verdict["ok"] and peak > MEMORY_FLOOR + MEMORY_FACTOR * size:
        verdict.update(ok=False, what=f"took {peak / 2**20:.0f} MiB for a {size}-byte file")
    if verdict["ok"] and verdict["seconds"] > SECONDS_FLOOR + SECONDS_PER_MB * size / 1e6:
        verdict.update(ok=False, what=f"took {verdict['seconds']:.1f} s for a {size}-byte file")
    return verdict


def _output_extension(path):
    """Another format that holds what ``path`` holds (so convert is tried, not refused for the kind)."""
    from dresser import io
    from dresser.errors import DresserError

    ext = Path(path).suffix.lower()
    try:
        with _captured_stderr():
            kind = io.kind_of(io.read(path))
    except DresserError:
        kind = None
    except Exception:  # noqa: BLE001 - a leak: the commands themselves will show it
        kind = None
    if kind == "curves":
        return ".tfx" if ext == ".hair" else ".hair"
    if kind == "skeleton" or ext == ".json":
        return ".json"
    return ".ply" if ext == ".obj" else ".obj"


def judge(command, status, stderr, path, out=None):
    """What is wrong with one command's answer, or '' when it is what the README promises (a refusal names the
    input, or for convert the output that cannot hold what the input holds)."""
    lines = [line for line in stderr.splitlines() if line.strip()]
    if status == 0:
        other = [line for line in lines if not line.startswith("dresser: note: ")]
        return f"{command} succeeded but printed {other[0]!r}" if other else ""
    if status != 2:
        return f"{command} ended with status {status}: {lines[-1] if lines else ''}"
    if len(lines) != 1:
        return f"{command} printed {len(lines)} lines: {lines[-1] if lines else ''}"
    line = lines[0]
    if not line.startswith("dresser: error: "):
        return f"{command} printed {line!r}"
    if "MemoryError" in line:
        return f"{command} ran out of memory: {line}"
    if path.name not in line and not (out is not None and f"{out}:" in line):
        return f"{command}'s error does not name the file: {line}"
    return ""


# -- damage --------------------------------------------------------------------------------------------------------

_NUMBER = re.compile(rb"[-+]?(?:\d+\.?\d*(?:[eE][-+]?\d+)?|\.\d+(?:[eE][-+]?\d+)?)")
_TOKENS = [b"nan", b"-nan", b"inf", b"1e309", b"-1", b"//", b"", b"0", b"1e-320", b"0x10", b"3.4e38", b"99999999999",
           b"1/2/3", b"-0"]
_HUGE = [b"2147483647", b"2147483648", b"4294967295", b"4294967296", b"9223372036854775807", b"1000000000000",
         b"-2147483648"]
_WORDS = [b"\xff\xff\xff\xff", b"\xff\xff\xff\x7f", b"\x00\x00\x00\x80", b"\x00\x00\xc0\x7f", b"\x00\x00\x80\x7f",
          b"\x00\x00\x00\x00", b"\x01\x00\x00\x00"]


def mutate(data, rng):
    """One to three random damages of ``data`` (bytes): bit flips, truncation, random byte runs, duplicated or
    deleted chunks, a number token replaced (nan, 1e309, -1, //, huge counts), a 4-byte word overwritten."""
    data = bytearray(data)
    for _ in range(int(rng.integers(1, 4))):
        n = len(data)
        if n == 0:
            data += bytes(rng.integers(0, 256, 8, dtype="u1"))
            continue
        op = int(rng.integers(0, 9))
        if op == 0:  # bit flips
            for _ in range(int(rng.integers(1, 9))):
                i = int(rng.integers(0, n))
                data[i] ^= 1 << int(rng.integers(0, 8))
        elif op == 1:  # truncation
            del data[int(rng.integers(0, n)):]
        elif op == 2:  # random bytes, overwritten or inserted
            i, k = int(rng.integers(0, n)), int(rng.integers(1, 65))
            run = bytes(rng.integers(0, 256, k, dtype="u1"))
            data[i:i + (k if rng.random() < 0.5 else 0)] = run
        elif op == 3:  # duplicated chunk
            i = int(rng.integers(0, n))
            k = int(rng.integers(1, max(2, min(4096, n - i) + 1)))
            data[i:i] = data[i:i + k]
        elif op == 4:  # deleted chunk
            i = int(rng.integers(0, n))
            del data[i:i + int(rng.integers(1, 257))]
        elif op in (5, 6):  # a number token replaced
            spans = [m.span() for m in _NUMBER.finditer(bytes(data[:200_000]))]
            if not spans:
                continue
            a, b = spans[int(rng.integers(0, len(spans)))]
            pool = _HUGE if op == 6 else _TOKENS
            data[a:b] = pool[int(rng.integers(0, len(pool)))]
        elif op == 7:  # a 4-byte word overwritten (counts, offsets, floats of binary formats)
            i = int(rng.integers(0, max(1, n - 3)))
            data[i:i + 4] = _WORDS[int(rng.integers(0, len(_WORDS)))]
        else:  # a whole line duplicated many times or removed (counts stop matching)
            lines = bytes(data).split(b"\n")
            j = int(rng.integers(0, len(lines)))
            if rng.random() < 0.5:
                lines[j:j + 1] = [lines[j]] * int(rng.integers(2, 200))
            else:
                del lines[j]
            data = bytearray(b"\n".join(lines))
    return bytes(data)


# -- campaign ------------------------------------------------------------------------------------------------------

def _worker():
    """Read file paths on stdin, answer one JSON verdict per line on stdout (the campaign's child process)."""
    import resource
    import warnings

    limit = int(os.environ.get("DRESSER_FUZZ_AS_BYTES", 6 * 2**30))
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    warnings.simplefilter("default")
    import dresser.cli  # noqa: F401 - loaded once, not per file
    with contextlib.suppress(ImportError):
        import pxr.Usd  # noqa: F401
    workdir = tempfile.mkdtemp(prefix="dresser-fuzz-")
    out = os.fdopen(os.dup(1), "w")
    os.dup2(os.open(os.devnull, os.O_WRONLY), 1)  # what the commands print to stdout is not the answer channel
    for line in sys.stdin:
        path = line.strip()
        try:
            verdict = check_file(path, workdir)
        except BaseException as e:  # noqa: BLE001
            verdict = {"file": path, "ok": False, "what": f"harness: {type(e).__name__}: {e}"}
        out.write(json.dumps(verdict) + "\n")
        out.flush()


class _Worker:
    def __init__(self):
        self.proc = subprocess.Popen([sys.executable, __file__, "worker"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, bufsize=1)
        self.job = None
        self.started = 0.0

    def give(self, path, size):
        self.job = (path, size)
        self.started = time.monotonic()
        self.proc.stdin.write(str(path) + "\n")
        self.proc.stdin.flush()

    def deadline(self):
        # the first job also pays for importing dresser and USD
        return self.started + 30.0 + SECONDS_FLOOR + SECONDS_PER_MB * self.job[1] / 1e6

    def kill(self):
        with contextlib.suppress(OSError):
            self.proc.kill()
        self.proc.wait()


def campaign(files, seed, formats, findings, workers=2, corpus=None, quiet=False):
    """Damage seeds ``files`` times (deterministic for a seed) and check each damaged file; returns the summary."""
    import numpy as np

    rng = np.random.default_rng(seed)
    corpus = Path(corpus) if corpus else SEEDS
    seeds = sorted(p for p in corpus.rglob("*") if p.is_file() and target_of(p) in formats)
    if not seeds:
        raise SystemExit(f"no seed files for {', '.join(formats)} under {corpus}")
    scratch = Path(tempfile.mkdtemp(prefix="dresser-campaign-"))
    jobs = []
    for i in range(files):
        src = seeds[int(rng.integers(0, len(seeds)))]
        dst = scratch / f"{i:06d}_{src.stem}{src.suffix}"
        dst.write_bytes(mutate(src.read_bytes(), rng))
        jobs.append(dst)
    summary = {"files": files, "seed": seed, "formats": {}, "findings": []}
    pool = [_Worker() for _ in range(max(1, workers))]
    todo = list(reversed(jobs))
    busy = {}
    done = 0
    t0 = time.monotonic()
    try:
        while todo or busy:
            for w in pool:
                if w.job is None and todo:
                    path = todo.pop()
                    w.give(path, path.stat().st_size)
                    busy[w.proc.stdout.fileno()] = w
            ready, _, _ = select.select(list(busy), [], [], 1.0)
            now = time.monotonic()
            for fd in ready:
                w = busy.pop(fd)
                line = w.proc.stdout.readline()
                if line:
                    verdict = json.loads(line)
                else:  # the process died: a crash (signal) or the address-space limit hit outside Python
                    code = w.proc.wait()
                    verdict = {"file": str(w.job[0]), "ok": False, "what": f"process died (status {code})"}
                    pool[pool.index(w)] = _Worker()
                _record(summary, verdict, findings)
                w.job = None
                done += 1
            for fd, w in list(busy.items()):
                if now > w.deadline():
                    busy.pop(fd)
                    w.kill()
                    _record(summary, {"file": str(w.job[0]), "ok": False,
                                      "what": f"hang: no answer in {now - w.started:.0f} s"}, findings)
                    pool[pool.index(w)] = _Worker()
                    done += 1
            if not quiet and sys.stderr.isatty():
                print(f"\r{done}/{files} files, {len(summary['findings'])} findings", end="", file=sys.stderr)
    finally:
        for w in pool:
            w.kill()
        shutil.rmtree(scratch, ignore_errors=True)
    summary["seconds"] = round(time.monotonic() - t0, 1)
    if not quiet and sys.stderr.isatty():
        print(file=sys.stderr)
    return summary


def _record(summary, verdict, findings):
    fmt = target_of(verdict["file"]) or "?"
    row = summary["formats"].setdefault(fmt, {"files": 0, "read": 0, "refused": 0, "findings": 0,
                                              "max_peak_per_byte": 0.0, "max_peak_per_byte_large": None,
                                              "max_seconds": 0.0, "max_seconds_per_mb_large": None})
    row["files"] += 1
    if not verdict["ok"]:
        row["findings"] += 1
        kept = None
        if findings is not None and Path(verdict["file"]).exists():
            findings.mkdir(parents=True, exist_ok=True)
            kept = findings / Path(verdict["file"]).name
            shutil.copyfile(verdict["file"], kept)
        summary["findings"].append({**verdict, "kept": str(kept) if kept else None})
        return
    row["refused" if verdict.get("refused") else "read"] += 1
    row["max_seconds"] = max(row["max_seconds"], round(verdict["seconds"], 3))
    if verdict["bytes"]:
        per_byte = round(verdict["peak_mib"] * 2**20 / verdict["bytes"], 1)
        row["max_peak_per_byte"] = max(row["max_peak_per_byte"], per_byte)
        if verdict["bytes"] >= LARGE:  # where the fixed floor no longer dominates: memory and time per size
            row["max_peak_per_byte_large"] = max(row["max_peak_per_byte_large"] or 0.0, per_byte)
            per_mb = round(verdict["seconds"] / (verdict["bytes"] / 1e6), 2)
            row["max_seconds_per_mb_large"] = max(row["max_seconds_per_mb_large"] or 0.0, per_mb)


# -- damaged geometry through the algorithms -----------------------------------------------------------------------

def _sphere(n, squash=(1.0, 1.0, 1.0)):
    """A closed, outward-oriented triangle mesh on a Fibonacci point set, as (V, F)."""
    import numpy as np
    from scipy.spatial import ConvexHull

    i = np.arange(n) + 0.5
    phi, theta = np.arccos(1 - 2 * i / n), np.pi * (1 + 5 ** 0.5) * i
    P = np.stack([np.cos(theta) * np.sin(phi), np.cos(phi), np.sin(theta) * np.sin(phi)], axis=1) * squash
    F = ConvexHull(P).simplices.astype(np.int64)
    c, nrm = P[F].mean(axis=1), np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]])
    F[(nrm * c).sum(axis=1) < 0] = F[(nrm * c).sum(axis=1) < 0][:, ::-1]
    return P, F


_GEOMETRY_DAMAGES = ("duplicate_vertices", "zero_area_faces", "flipped_faces", "non_manifold_fin", "holes",
                     "stray_vertices", "spikes", "tiny_units", "huge_units", "other_topology", "far_piece",
                     "zero_length_segments", "hair_inside")


def damage_geometry(rng, workdir):
    """One case of valid files with broken geometry: (argv of a dresser command, what was damaged)."""
    import numpy as np

    from dresser import Curves, Mesh, io

    V, F = _sphere(int(rng.integers(150, 400)))
    Vt, Ft = V * np.array([1.25, 1.0, 1.1]), F.copy()
    top = np.flatnonzero(V[:, 1] > 0.4)[:int(rng.integers(5, 40))]
    k = int(rng.integers(3, 8))
    d = V[top] / np.linalg.norm(V[top], axis=1, keepdims=True)
    P = (V[top][:, None] + (0.02 + np.linspace(0, 0.6, k))[None, :, None] * d[:, None]).reshape(-1, 3)
    counts = np.full(top.size, k)
    what = [str(x) for x in rng.choice(_GEOMETRY_DAMAGES, size=int(rng.integers(1, 3)), replace=False)]
    target_side = bool(rng.integers(0, 2))
    for w in what:
        A, B = (Vt, Ft) if target_side else (V, F)
        m = B.shape[0]
        pick = rng.choice(m, size=max(1, m // 20), replace=False)
        if w == "duplicate_vertices":
            extra = B[pick].ravel()
            newi = A.shape[0] + np.arange(extra.size)
            A = np.vstack([A, A[extra]])
            B = B.copy()
            B[pick] = newi.reshape(-1, 3)
        elif w == "zero_area_faces":
            A = A.copy()
            A[B[pick, 1]] = A[B[pick, 0]]
        elif w == "flipped_faces":
            B = B.copy()
            B[pick] = B[pick][:, ::-1]
        elif w == "non_manifold_fin":
            far = int(np.argmax(np.linalg.norm(A - A[B[0, 0]], axis=1)))
            B = np.vstack([B, [[B[0, 0], B[0, 1], far]]])
        elif w == "holes":
            B = np.delete(B, pick, axis=0)
        elif w == "stray_vertices":
            A = np.vstack([A, rng.normal(size=(5, 3)) * 3])
        elif w == "spikes":
            A = A.copy()
            A[B[pick[:3], 0]] *= 3.0
        elif w == "tiny_units":
            A = A * 1e-3
        elif w == "huge_units":
            A = A * 1e3
        elif w == "other_topology" and target_side:
            A, B = _sphere(int(rng.integers(100, 500)), (1.2, 1.0, 1.1))
        elif w == "far_piece":
            Vf, Ff = _sphere(60)
            B = np.vstack([B, Ff + A.shape[0]])
            A = np.vstack([A, Vf * 0.2 + np.array([5.0, 0, 0])])
        elif w == "zero_length_segments":
            P = P.copy()
            P[1::k] = P[0::k]
        elif w == "hair_inside":
            P = P * 0.5
        if target_side:
            Vt, Ft = A, B
        else:
            V, F = A, B
    io.write(workdir / "head.obj", Mesh.from_triangles(V, F))
    io.write(workdir / "target.obj", Mesh.from_triangles(Vt, Ft))
    io.write(workdir / "hair.tfx", Curves(P, counts), ascii=True)
    argv = ["hair", "--source-head", workdir / "head.obj", "--hair", workdir / "hair.tfx", "--target-head",
            workdir / "target.obj", "-o", workdir / "out" / "result.tfx"]
    (workdir / "out").mkdir(exist_ok=True)
    return [str(a) for a in argv], ("target: " if target_side else "source: ") + ", ".join(what)


def geometry_campaign(cases, seed, findings=None, timeout=120.0):
    """``cases`` damaged-geometry runs of ``dresser hair`` in child processes (a crash of a compiled library is seen
    as such); a finding is an internal error, a death by a signal, a hang, more than one error line, or an error
    exit that left an output. Returns the summary."""
    import numpy as np

    rng = np.random.default_rng(seed)
    summary = {"cases": cases, "seed": seed, "status": {}, "findings": []}
    for i in range(cases):
        work = Path(tempfile.mkdtemp(prefix="dresser-geometry-"))
        try:
            argv, what = damage_geometry(rng, work)
            try:
                proc = subprocess.run([sys.executable, "-m", "dresser", "-q", *argv], capture_output=True, text=True,
                                      timeout=timeout)
                status, err = proc.returncode, proc.stderr
            except subprocess.TimeoutExpired:
                status, err = "hang", ""
            lines = [line for line in err.splitlines() if line.strip()]
            problem = ""
            if status == "hang" or not isinstance(status, int) or status < 0 or status == 3 or status > 3:
                problem = f"status {status}: {lines[-1] if lines else ''}"
            elif status == 2 and (len(lines) != 1 or not lines[0].startswith("dresser: error: ")):
                problem = f"refused with {len(lines)} lines: {lines[-1] if lines else ''}"
            elif status == 2 and any((work / "out").iterdir()):
                problem = "refused but left an output"
            elif status in (0, 1) and any(not line.startswith("dresser: ") for line in lines):
                problem = f"printed {next(line for line in lines if not line.startswith('dresser: '))!r}"
            summary["status"][str(status)] = summary["status"].get(str(status), 0) + 1
            if problem:
                kept = None
                if findings is not None:
                    kept = Path(findings) / f"case{i:04d}"
                    shutil.copytree(work, kept)
                summary["findings"].append({"case": i, "damage": what, "problem": problem, "kept": str(kept)})
        finally:
            shutil.rmtree(work, ignore_errors=True)
    return summary


# -- regression corpus ---------------------------------------------------------------------------------------------

BROKEN = ROOT / "tests/data/broken"
_CONVERT_TO = {".obj": ".hair", ".tfx": ".obj", ".hair": ".tfx", ".usda": ".obj", ".usdc": ".tfx", ".ply": ".obj",
               ".json": ".json"}


def answers(path, convert_to):
    """What ``dresser info`` and ``dresser convert`` answer for ``path`` now, as the regression test checks it: the
    text after ``dresser: error: PATH`` for info (None: read fine), the whole line for convert with ``{input}`` /
    ``{output}`` in place of the paths (None: converted)."""
    from dresser.cli import main

    path = Path(path)
    work = Path(tempfile.mkdtemp())
    try:
        err = _io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(_io.StringIO()):
            status = main(["info", str(path)])
        line = err.getvalue().strip()
        info = None if status == 0 else line[len(f"dresser: error: {path}"):]
        out = work / f"converted{convert_to}"
        err = _io.StringIO()
        with contextlib.redirect_stderr(err), contextlib.redirect_stdout(_io.StringIO()):
            status = main(["convert", str(path), str(out)])
        line = err.getvalue().strip()
        convert = None if status == 0 else line.replace(str(out), "{output}").replace(str(path), "{input}")
    finally:
        shutil.rmtree(work, ignore_errors=True)
    return info, convert


def keep(file, name, was, found_by, convert_to=None, refresh=False):
    """Copy a finding into tests/data/broken/ under ``name`` and record what dresser answers now (or, with
    ``refresh``, recompute every entry after a deliberate change of wording, keeping 'was' and 'found_by')."""
    manifest_path = BROKEN / "expected.json"
    manifest = json.loads(manifest_path.read_text()) if manifest_path.exists() else {}
    if not refresh:
        BROKEN.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(file, BROKEN / name)
        manifest[name] = {"was": was, "found_by": found_by,
                          "convert_to": convert_to or _CONVERT_TO.get(Path(name).suffix.lower(), ".obj")}
    for key, entry in manifest.items():
        if refresh or key == name:
            work = Path(tempfile.mkdtemp())
            copy = work / key  # answers name the file as the test will: by its own name in a fresh folder
            shutil.copyfile(BROKEN / key, copy)
            entry["info"], entry["convert"] = answers(copy, entry["convert_to"])
            shutil.rmtree(work, ignore_errors=True)
    manifest_path.write_text(json.dumps(dict(sorted(manifest.items())), indent=1) + "\n")
    return manifest


# -- atheris -------------------------------------------------------------------------------------------------------

def run_atheris(target, argv):
    """libFuzzer through atheris on one format's reader (and a write of what it read, to another format)."""
    import warnings

    import atheris

    with atheris.instrument_imports(include=["dresser"]):
        from dresser import io
        from dresser.errors import DresserError
        from dresser.info import describe
    ext, out_ext = TARGETS[target]
    workdir = Path(tempfile.mkdtemp(prefix=f"dresser-atheris-{target}-"))
    counter = [0]

    def one_input(data):
        counter[0] += 1
        # a new name every time: USD keeps layers by identifier
        path = workdir / f"input{counter[0]}{ext}"
        path.write_bytes(data)
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")  # a numpy warning on the way is a leak to the terminal
                try:
                    obj = io.read(path)
                    describe(obj)
                    io.write(workdir / f"out{counter[0]}{out_ext}", obj)
                except DresserError:
                    pass
        finally:
            for p in workdir.iterdir():
                p.unlink()

    atheris.Setup([sys.argv[0], *argv], one_input)
    atheris.Fuzz()


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    sub.add_parser("seeds", help="write the seed corpus tests/data/fuzz/")
    a = sub.add_parser("atheris", help="coverage-guided fuzzing of one reader (libFuzzer options after FORMAT)")
    a.add_argument("target", choices=sorted(TARGETS))
    c = sub.add_parser("campaign", help="damaged copies of the seeds through the command line")
    c.add_argument("--files", type=int, default=2000)
    c.add_argument("--seed", type=int, default=1)
    c.add_argument("--formats", default=",".join(TARGETS))
    c.add_argument("--corpus", help="folder of files to damage (default tests/data/fuzz)")
    c.add_argument("--workers", type=int, default=os.cpu_count() or 2)
    c.add_argument("--findings", default="fuzz-findings", help="where offending files are copied")
    c.add_argument("--json", help="write the summary here")
    k = sub.add_parser("check", help="check files as the campaign does and print the verdicts")
    k.add_argument("files", nargs="+")
    r = sub.add_parser("keep", help="add a finding to the regression corpus tests/data/broken/ with its answer")
    r.add_argument("file", nargs="?")
    r.add_argument("--name", help="file name in tests/data/broken/ (format-what.ext)")
    r.add_argument("--was", help="what went wrong before the fix")
    r.add_argument("--found-by", default="tools/fuzz.py campaign")
    r.add_argument("--convert-to", help="output extension of the convert check")
    r.add_argument("--refresh", action="store_true", help="recompute every entry's answers (after a wording change)")
    gc_ = sub.add_parser("geometry", help="valid files with broken geometry through dresser hair (child processes)")
    gc_.add_argument("--cases", type=int, default=60)
    gc_.add_argument("--seed", type=int, default=1)
    gc_.add_argument("--findings", default="fuzz-findings-geometry")
    sub.add_parser("worker")
    args, rest = p.parse_known_args(argv)
    if args.cmd == "seeds":
        print("\n".join(write_seeds()))
    elif args.cmd == "atheris":
        run_atheris(args.target, rest)
    elif args.cmd == "keep":
        if not args.refresh and not (args.file and args.name and args.was):
            p.error("keep needs FILE, --name and --was (or --refresh)")
        for key, entry in keep(args.file, args.name, args.was, args.found_by, args.convert_to,
                               args.refresh).items():
            print(f"{key}: info {entry['info']!r}; convert {entry['convert']!r}")
    elif args.cmd == "geometry":
        s = geometry_campaign(args.cases, args.seed, Path(args.findings))
        print(f"{s['cases']} cases: exit status {s['status']}; {len(s['findings'])} findings")
        for f in s["findings"]:
            print(f"  case {f['case']} ({f['damage']}): {f['problem'][:200]}  kept {f['kept']}")
        return 1 if s["findings"] else 0
    elif args.cmd == "worker":
        _worker()
    elif args.cmd == "check":
        workdir = tempfile.mkdtemp()
        bad = 0
        for f in args.files:
            v = check_file(f, workdir)
            bad += not v["ok"]
            print(json.dumps(v))
        return 1 if bad else 0
    else:
        formats = [f for f in args.formats.split(",") if f]
        unknown = sorted(set(formats) - set(TARGETS))
        if unknown:
            p.error(f"unknown formats {unknown}; known: {', '.join(TARGETS)}")
        s = campaign(args.files, args.seed, formats, Path(args.findings), args.workers, args.corpus)
        if args.json:
            Path(args.json).write_text(json.dumps(s, indent=1))
        for fmt, row in sorted(s["formats"].items()):
            large = ""
            if row["max_peak_per_byte_large"] is not None:
                large = (f"; files over {LARGE // 1024} kB: memory up to {row['max_peak_per_byte_large']:.1f} x "
                         f"their size, up to {row['max_seconds_per_mb_large']:.2f} s per MB")
            print(f"{fmt:5s} {row['files']:6d} files ({row['read']} read, {row['refused']} refused), "
                  f"{row['findings']} findings, slowest {row['max_seconds']:.2f} s{large}")
        kinds = {}
        for f in s["findings"]:
            kinds.setdefault(f["what"].split(":")[0], []).append(f)
        for what, fs in sorted(kinds.items(), key=lambda kv: -len(kv[1])):
            print(f"  {len(fs):4d} x {fs[0]['what'][:160]}  e.g. {fs[0].get('kept')}")
        print(f"{s['files']} files in {s['seconds']} s: {len(s['findings'])} findings")
        return 1 if s["findings"] else 0
    return 0


if __name__ == "__main__":
    sys.exit(main())
