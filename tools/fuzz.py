"""Fuzzing dresser's readers: seeds, coverage-guided targets (atheris) and a campaign of damaged files.

    python tools/fuzz.py seeds                      # (re)write the seed corpus tests/data/fuzz/ from tests/data
    python tools/fuzz.py atheris FORMAT [-runs=N -max_total_time=S ...] [CORPUS_DIR ...]
    python tools/fuzz.py campaign [--files 2000] [--seed 1] [--formats obj,ply] [--findings DIR]
    python tools/fuzz.py check FILE ...             # what a user would see, one verdict per file
    python tools/fuzz.py bindings [--variants 600]  # damaged and forged saved bindings through --binding
    python tools/fuzz.py atheris binding [-max_total_time=S ...] [CORPUS_DIR]   # the binding loader, in process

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


# -- bindings ------------------------------------------------------------------------------------------------------

def read_binding(data):
    """(entries {name: bytes} in the file's order, binding.json as a dict) of a saved binding's bytes."""
    import zipfile

    with zipfile.ZipFile(_io.BytesIO(data)) as z:
        entries = {i.filename: z.read(i.filename) for i in z.infolist()}
    return {k: v for k, v in entries.items() if k != "binding.json"}, json.loads(entries["binding.json"])


def write_binding(entries, meta, redigest=True, compress=(), misalign=(), patch=None):
    """A binding file's bytes from ``entries`` {name: .npy bytes} and ``meta`` as dresser writes one (entries
    stored and aligned, then binding.json deflated). ``redigest``: the entries' and binding.json's digests made to
    match, as a forger who knows the format would; otherwise kept as ``meta`` has them. ``compress``, ``misalign``:
    entries written deflated, or without the alignment; ``patch`` (text, replacement): a change of binding.json's
    text after it is made (nesting too deep for Python's own JSON writer)."""
    import hashlib
    import zipfile

    from dresser import binding_file

    meta = json.loads(json.dumps(meta))
    if redigest:
        meta["entries"] = {k: hashlib.sha256(v).hexdigest() for k, v in entries.items()}
        meta["sha256"] = binding_file._meta_digest(meta)
    buf = _io.BytesIO()
    with zipfile.ZipFile(buf, "w") as z:
        for name, data in entries.items():
            info = zipfile.ZipInfo(name, (1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED if name in compress else zipfile.ZIP_STORED
            if name not in compress and name not in misalign:
                info.extra = binding_file._alignment_extra(buf.tell(), len(name), False)
            z.writestr(info, data)
        info = zipfile.ZipInfo("binding.json", (1980, 1, 1, 0, 0, 0))
        info.compress_type = zipfile.ZIP_DEFLATED
        text = json.dumps(meta, sort_keys=True)
        if patch is not None:
            text = text.replace(*patch)
        z.writestr(info, text)
    return buf.getvalue()


def binding_cases(workdir):
    """Small real bindings to damage, made here: strands and hair cards on a sphere head, and the fedora on the
    bundled neutral body. Each case: name, kind, the command (without ``-o`` and ``--binding``), the binding's path,
    the output extension and the output bytes the undamaged binding gives."""
    import numpy as np

    from dresser import Curves, Mesh, io
    from dresser.cli import main

    workdir = Path(workdir)
    workdir.mkdir(parents=True, exist_ok=True)
    V, F = _sphere(320)
    io.write(workdir / "head.obj", Mesh.from_triangles(V, F))
    io.write(workdir / "target.obj", Mesh.from_triangles(V * np.array([1.2, 1.0, 1.1]), F))
    top = np.flatnonzero(V[:, 1] > 0.35)[:24]
    d = V[top] / np.linalg.norm(V[top], axis=1, keepdims=True)
    k = 6
    P = (V[top][:, None] + (0.02 + np.linspace(0, 0.5, k))[None, :, None] * d[:, None]).reshape(-1, 3)
    io.write(workdir / "strands.tfx", Curves(P, np.full(top.size, k)), ascii=True)
    # cards: a strip of quads along each strand, offset sideways
    side = np.cross(d, [0.0, 0.0, 1.0])
    side /= np.maximum(np.linalg.norm(side, axis=1, keepdims=True), 1e-9)
    rows = P.reshape(top.size, k, 3)
    CV = np.concatenate([rows - 0.02 * side[:, None], rows + 0.02 * side[:, None]], axis=1).reshape(-1, 3)
    quads = [[c * 2 * k + j, c * 2 * k + j + 1, c * 2 * k + k + j + 1, c * 2 * k + k + j]
             for c in range(top.size) for j in range(k - 1)]
    cards = Mesh(CV, np.asarray(quads, np.int64).ravel(), np.full(len(quads), 4, np.int64))
    io.write(workdir / "cards.obj", cards)
    data = ROOT / "tests/data"
    hair = ["hair", "--source-head", workdir / "head.obj", "--target-head", workdir / "target.obj"]
    garment = ["garment", "--source-body", data / "bodies/neutral_default/body_skin.obj", "--source-skeleton",
               data / "bodies/neutral_default/skeleton_default.json", "--garment",
               data / "garments/neutral_default/fedora.obj", "--target-body", data / "bodies/female_avg/body_skin.obj",
               "--target-skeleton", data / "bodies/female_avg/skeleton_default.json"]
    outfit = list(garment)
    outfit.insert(outfit.index("--garment") + 2, data / "garments/neutral_default/shoes02.obj")
    cases = []
    for name, kind, argv, ext in (("strands", "hair", hair + ["--hair", workdir / "strands.tfx"], ".tfx"),
                                  ("cards", "hair", hair + ["--hair", workdir / "cards.obj"], ".obj"),
                                  ("fedora", "garment", garment, ".obj"),
                                  ("outfit", "garment", outfit, "/")):  # a folder: a file per garment
        argv = [str(a) for a in argv]
        binding, out = workdir / f"{name}.npz", Path(str(workdir / f"{name}-reference") + ext)
        if ext == "/":
            out.mkdir(exist_ok=True)
        with contextlib.redirect_stdout(_io.StringIO()), contextlib.redirect_stderr(_io.StringIO()):
            status = main(["-q", *argv, "-o", str(out) + ("/" if ext == "/" else ""), "--save-binding",
                           str(binding)])
        if status != 0:
            raise RuntimeError(f"the {name} case does not bind (status {status})")
        cases.append({"name": name, "kind": kind, "argv": argv, "binding": str(binding), "ext": ext,
                      "reference": _output_bytes(out)})
    return cases


def _output_bytes(out):
    """The bytes of an output: a file's, or a folder's files one after another (sorted by name)."""
    out = Path(out)
    if out.is_dir():
        return b"".join(p.read_bytes() for p in sorted(out.iterdir()) if p.is_file())
    return out.read_bytes()


def _remove_output(out):
    out = Path(out)
    if out.is_dir():
        for p in out.iterdir():
            p.unlink()
        out.rmdir()
    elif out.exists():
        out.unlink()


def binding_trace(case):
    """{entry: {"where": field, "index": the size its values index, or None}} of a case's binding, as the loader's
    checks see it (which array indexes what, so that damage can go one past the end)."""
    from dresser import binding_file, binding_schema, io

    a = case["argv"]
    names = ({"source_head": ("--source-head", "mesh"), "hair": ("--hair", None)} if case["kind"] == "hair" else
             {"source_body": ("--source-body", "mesh"), "source_skeleton": ("--source-skeleton", "skeleton"),
              "garment": ("--garment", "mesh")})
    inputs = {n: io.read(a[a.index(opt) + 1], kind=kind, **({} if kind else {"prefer": "curves"}))
              for n, (opt, kind) in names.items()}
    if case["kind"] == "garment":  # an outfit: every garment after --garment, joined as the job joins them
        from dresser.garment.outfit import join

        i = a.index("--garment") + 1
        files = []
        while i < len(a) and not a[i].startswith("--"):
            files.append(a[i])
            i += 1
        garments = [io.read(f, kind="mesh") for f in files]
        inputs["garment"] = join(garments)[0]
        inputs.update({f"garment_{j + 1}": g for j, g in enumerate(garments) if j})
    z, buf, name = binding_file._open(case["binding"])
    with z:
        meta = binding_file._meta(z, name)
        infos = binding_file._entries(z, buf, meta, name)
        arrays = {e[:-4]: buf.array(i) for e, i in infos.items()}
    ctx = binding_schema.Context(name, arrays, inputs, 1 << 40, factor=binding_file._factor)
    ctx.trace = {}
    binding_schema.load_tree(case["kind"], meta["tree"], ctx)
    return {f"{k}.npy": v for k, v in ctx.trace.items()}


_FOREIGN = ["os:system", "dresser.batch:Path", "dresser.register:cKDTree", "dresser.__main__:main",
            "dresser.cli:main", "builtins:eval", "Surface", "Mesh", "dresser.hair.bind:HairBinding", "Cholesky",
            "dresser.hair.result:HairResult", "subprocess:Popen", "dresser.binding_file:_Encoder"]
_ARRAY_DAMAGES = ("index_by_one", "index_2_31", "negative", "int_min", "nan", "inf", "neg_inf", "huge", "drop_row",
                  "extra_dim", "transpose", "reinterpret", "int32_to_64", "header_1e12", "truncated_entry")
_TREE_DAMAGES = ("class", "dict_class", "arange_1e12", "arange_step", "zeros_1e12", "zeros_at", "float_nan",
                 "float_inf", "float_huge", "np_type", "missing_field", "extra_field", "field_string", "field_array",
                 "field_input", "sparse_shape", "sparse_format", "input_name", "deep_list", "deep_dict", "wide_list",
                 "tuple_length", "skipped", "negative_option", "margin", "levels", "edge_length", "plausible",
                 "header")
_FILE_DAMAGES = ("json_padding", "unused_bomb", "entry_deflated", "entry_misaligned", "duplicate_entry",
                 "entry_renamed", "entry_missing", "no_json", "directory_count", "truncated", "bit_flips",
                 "meta_digest", "entry_digest")


def _npy(a):
    import numpy as np

    buf = _io.BytesIO()
    np.lib.format.write_array(buf, np.ascontiguousarray(a), allow_pickle=False)
    return buf.getvalue()


def _damage_array(name, data, what, rng, trace):
    """The .npy bytes of entry ``name`` damaged by ``what`` (None where that damage does not apply to it)."""
    import numpy as np

    a = np.load(_io.BytesIO(data), allow_pickle=False).copy()
    flat = a.reshape(-1)
    at = int(rng.integers(0, flat.size)) if flat.size else 0
    size = (trace.get(name) or {}).get("index")
    ints, floats = a.dtype.kind in "iu", a.dtype.kind == "f"
    info = np.iinfo(a.dtype) if ints else None
    if what in ("index_by_one", "index_2_31", "negative", "int_min"):
        if not ints or not flat.size:
            return None
        value = {"index_by_one": size if size is not None else int(flat.max()) + 1,
                 "index_2_31": (size or 0) + 2 ** 31, "negative": -1, "int_min": -2 ** 31}[what]
        flat[at] = min(max(value, info.min), info.max)
    elif what in ("nan", "inf", "neg_inf", "huge"):
        if not floats or not flat.size:
            return None
        flat[at] = {"nan": np.nan, "inf": np.inf, "neg_inf": -np.inf, "huge": 1e300}[what]
    elif what == "drop_row":
        if not a.size:
            return None
        a = a[:-1]
    elif what == "extra_dim":
        a = a[..., None]
    elif what == "transpose":
        if a.ndim != 2 or a.shape[0] == a.shape[1]:
            return None
        a = np.ascontiguousarray(a.T)
    elif what == "reinterpret":
        to = {"f8": "i8", "i8": "f8", "i4": "f4", "f4": "i4", "b1": "u1"}.get(a.dtype.str[1:])
        if to is None:
            return None
        a = a.view(to)
    elif what == "int32_to_64":
        if a.dtype != np.int32:
            return None
        a = a.astype(np.int64)
    elif what == "header_1e12":
        header = {"descr": a.dtype.str, "fortran_order": False, "shape": (10 ** 12,)}
        buf = _io.BytesIO()
        np.lib.format.write_array_header_1_0(buf, header)
        return buf.getvalue() + np.ascontiguousarray(a).tobytes()
    elif what == "truncated_entry":
        return data[:max(0, len(data) - 1 - int(rng.integers(0, max(1, len(data) // 2))))]
    return _npy(a)


def _nodes(tree, pred):
    """Every dict node of ``tree`` for which ``pred(node)`` holds."""
    out, stack = [], [tree]
    while stack:
        t = stack.pop()
        if isinstance(t, dict):
            if pred(t):
                out.append(t)
            stack.extend(t.values())
        elif isinstance(t, list):
            stack.extend(t)
    return out


def _damage_tree(meta, what, rng):
    """``meta`` (a copy, changed in place) damaged by ``what``; False where that damage does not apply."""
    if what == "header":  # a key of binding.json itself missing or of another kind
        key = ["format", "version", "kind", "inputs", "options", "tree", "entries"][int(rng.integers(0, 7))]
        if rng.random() < 0.5:
            del meta[key]
        else:
            meta[key] = [None, 3, "x", [], {"$a": "a0"}, 1e300][int(rng.integers(0, 6))]
        return True
    tree = meta["tree"]

    def pick(pred):
        found = _nodes(tree, pred)
        return found[int(rng.integers(0, len(found)))] if found else None

    objs = _nodes(tree, lambda t: "$obj" in t)
    obj = objs[int(rng.integers(0, len(objs)))]
    fields = obj["fields"]
    field = sorted(fields)[int(rng.integers(0, len(fields)))] if fields else None
    if what == "class":
        obj["$obj"] = _FOREIGN[int(rng.integers(0, len(_FOREIGN)))]
    elif what == "dict_class":
        d = pick(lambda t: "$dict" in t)
        if d is None:
            return False
        d["$class"] = ["dresser.model._frozen:FrozenDict", "collections:OrderedDict", "dresser.batch:Job"][
            int(rng.integers(0, 3))]
    elif what in ("arange_1e12", "arange_step"):
        d = pick(lambda t: "$arange" in t)
        if d is None:
            return False
        if what == "arange_1e12":
            d["$arange"][2] = 10 ** 12
        else:
            d["$arange"][1] = 2 ** 40
    elif what in ("zeros_1e12", "zeros_at"):
        d = pick(lambda t: "$zeros" in t)
        if d is None:
            return False
        if what == "zeros_1e12":
            d["$zeros"] = 10 ** 12
        else:
            d["$zeros"] = 1
    elif what in ("float_nan", "float_inf", "float_huge"):
        d = pick(lambda t: "$float" in t)
        if d is None:
            return False
        d["$float"] = {"float_nan": "nan", "float_inf": "inf", "float_huge": "1e300"}[what]
    elif what == "np_type":
        d = pick(lambda t: "$np" in t or "$type" in t or "dtype" in t)
        if d is None:
            return False
        key = "$np" if "$np" in d else "$type" if "$type" in d else "dtype"
        d[key] = ["object", "float128", "O", "str_", "void"][int(rng.integers(0, 5))]
    elif what == "missing_field":
        if field is None:
            return False
        del fields[field]
    elif what == "extra_field":
        fields[["__class__", "__dict__", "_x", "factor_"][int(rng.integers(0, 4))]] = {"$a": "a0"}
    elif what in ("field_string", "field_array", "field_input"):
        if field is None:
            return False
        fields[field] = {"field_string": "x", "field_array": {"$a": "a0"},
                         "field_input": {"$input": "hair"}}[what]
    elif what in ("sparse_shape", "sparse_format"):
        d = pick(lambda t: "$sparse" in t)
        if d is None:
            return False
        if what == "sparse_shape":
            d["shape"][int(rng.integers(0, 2))] += int(rng.choice([1, -1, 2 ** 31]))
        else:
            d["$sparse"] = ["coo", "bsr", "dia", "csr" if d["$sparse"] == "csc" else "csc"][int(rng.integers(0, 4))]
    elif what == "input_name":
        d = pick(lambda t: "$input" in t)
        if d is None:
            return False
        d["$input"] = ["target_head", "../hair", "garment" if d["$input"] != "garment" else "hair"][
            int(rng.integers(0, 3))]
    elif what in ("deep_list", "deep_dict", "wide_list"):
        # the deep ones are written as text (see write_binding's patch): 100000 levels
        deep = list(range(2_000_000)) if what == "wide_list" else f"@@{what}@@"
        d = pick(lambda t: "$dict" in t) or obj
        if "$dict" in d:
            d["$dict"].append(["deep", deep])
        else:
            d["fields"]["timings"] = deep
    elif what == "tuple_length":
        d = pick(lambda t: "$tuple" in t)
        if d is None:
            return False
        d["$tuple"].append(0)
    elif what == "skipped":
        if field is None:
            return False
        obj.setdefault("skipped", []).append(field)
        del fields[field]
    elif what == "plausible":  # a value in its valid range, another than saved: only the digests can tell
        for o in objs:
            for k in ("margin", "body_edge"):
                if k in o["fields"]:
                    o["fields"][k] = {"$float": repr(float(o["fields"][k]["$float"]) * 0.5)}
                    return True
            params = o["fields"].get("params")
            if isinstance(params, dict) and "$dict" in params:
                for item in params["$dict"]:
                    if item[0] == "clearance":
                        item[1] = {"$float": "0.05"}
                        return True
        return False
    elif what in ("negative_option", "margin", "levels", "edge_length"):
        name = {"negative_option": None, "margin": "margin", "levels": "levels", "edge_length": "edge_length"}[what]
        hit = False
        for o in objs:
            for k, v in list(o["fields"].items()):
                if (name is None and isinstance(v, dict) and "$float" in v) or k == name:
                    o["fields"][k] = {"$float": ["-1.0", "inf", "1e300", "-0.5"][int(rng.integers(0, 4))]}
                    hit = True
            params = o["fields"].get("params")
            if isinstance(params, dict) and "$dict" in params:
                for item in params["$dict"]:
                    if item[0] == name or (name is None and isinstance(item[1], dict) and "$float" in item[1]):
                        item[1] = {"$float": ["-1.0", "inf", "1e300", "-0.5"][int(rng.integers(0, 4))]} \
                            if name != "levels" else int(rng.choice([-1, 99, 10 ** 9]))
                        hit = True
        return hit
    return True


def _bomb(size=1_600_000_000):
    """(the deflated bytes, the size, the CRC-32) of an entry of ``size`` zero bytes (1.5 MB deflated), made once per
    process."""
    if size not in _BOMB:
        import zlib

        # one 16 MiB block, flushed so that it refers to nothing before it, repeated: a valid stream, made at once
        c = zlib.compressobj(9, zlib.DEFLATED, -15)
        block = c.compress(bytes(1 << 24)) + c.flush(zlib.Z_FULL_FLUSH)
        n = size >> 24
        crc, zeros = 0, bytes(1 << 24)
        for _ in range(n):
            crc = zlib.crc32(zeros, crc)
        _BOMB[size] = (block * n + c.flush(), n << 24, crc)
    return _BOMB[size]


_BOMB = {}


def _with_bomb(data):
    """The binding's bytes with an unused entry that inflates to 1.6 GB added (its zip record written by hand)."""
    import zipfile

    comp, size, crc = _bomb()
    z = zipfile.ZipFile(_io.BytesIO(data))
    infos = z.infolist()
    z.close()
    out = _io.BytesIO()
    with zipfile.ZipFile(_io.BytesIO(data)) as src, zipfile.ZipFile(out, "w") as dst:
        for info in infos:
            dst.writestr(info, src.read(info.filename))
        info = zipfile.ZipInfo("a999.npy", (1980, 1, 1, 0, 0, 0))
        info.compress_type = zipfile.ZIP_DEFLATED
        # the compressed bytes as they are: zipfile would inflate nothing, so its record is written by hand
        dst.fp.write(b"")
        offset = dst.fp.tell()
        info.header_offset = offset
        info.CRC, info.compress_size, info.file_size = crc, len(comp), size
        info.flag_bits = 0
        dst.fp.write(info.FileHeader(zip64=False))
        dst.fp.write(comp)
        dst.start_dir = dst.fp.tell()
        dst.filelist.append(info)
        dst.NameToInfo[info.filename] = info
    return out.getvalue()


def binding_variants(case, count, seed, trace=None):
    """``count`` damaged copies of a case's binding (deterministic for a seed): (label, flavour, bytes). Flavour
    'forged': the digests made to match (as a forger who knows the format would: only the loader's checks stand);
    'stale': the digests left as saved; 'raw': the bytes damaged as they are; 'plausible': forged, a value changed
    within its valid range (only the digests tell such a file from a saved one: any honest result is right)."""
    import numpy as np
    import struct

    rng = np.random.default_rng(seed)
    data = Path(case["binding"]).read_bytes()
    entries, meta = read_binding(data)
    trace = binding_trace(case) if trace is None else trace
    kinds = [("array", w) for w in _ARRAY_DAMAGES] + [("tree", w) for w in _TREE_DAMAGES] + \
            [("file", w) for w in _FILE_DAMAGES]
    out = []
    tries = 0
    while len(out) < count and tries < 50 * count:
        tries += 1
        group, what = kinds[int(rng.integers(0, len(kinds)))]
        flavour = "forged" if rng.random() < 0.7 else "stale"
        if group == "array":
            name = sorted(entries)[int(rng.integers(0, len(entries)))]
            if what.startswith("index") and (trace.get(name) or {}).get("index") is None and rng.random() < 0.8:
                continue  # most index damage on arrays that index something
            damaged = _damage_array(name, entries[name], what, rng, trace)
            if damaged is None:
                continue
            out.append((f"{what} in {name} ({(trace.get(name) or {}).get('where', '?')})", flavour,
                        write_binding({**entries, name: damaged}, meta, redigest=flavour == "forged")))
        elif group == "tree":
            m = json.loads(json.dumps(meta))
            if not _damage_tree(m, what, rng) or m == meta:
                continue
            if what == "plausible":
                flavour = "plausible"
            patch = None
            if what in ("deep_list", "deep_dict"):
                opened, closed = ("[", "]") if what == "deep_list" else ('{"$tuple": [', "]}")
                patch = (f'"@@{what}@@"', opened * 100_000 + closed * 100_000)
            out.append((what, flavour, write_binding(entries, m, redigest=flavour != "stale", patch=patch)))
        else:
            name = sorted(entries)[int(rng.integers(0, len(entries)))]
            if what == "json_padding":
                text = json.dumps(meta, sort_keys=True)
                blob = write_binding(entries, meta)
                out.append((what, "forged", _replace_json(blob, text[:-1] + " " * 200_000_000 + "}")))
            elif what == "unused_bomb":
                out.append((what, "forged", _with_bomb(write_binding(entries, meta))))
            elif what in ("entry_deflated", "entry_misaligned"):
                arg = {"compress" if what == "entry_deflated" else "misalign": {name}}
                out.append((f"{what} {name}", "forged", write_binding(entries, meta, **arg)))
            elif what == "duplicate_entry":
                blob = write_binding(entries, meta)
                out.append((f"{what} {name}", "forged", _append_entry(blob, name, entries[name])))
            elif what == "entry_renamed":
                new = ["../x.npy", "a0.npy.npy", "/tmp/x.npy", "binding.json.npy", "a-1.npy"][int(rng.integers(0, 5))]
                e = {(new if k == name else k): v for k, v in entries.items()}
                out.append((f"{what} {name} -> {new}", flavour, write_binding(e, meta, redigest=flavour == "forged")))
            elif what == "entry_missing":
                e = {k: v for k, v in entries.items() if k != name}
                out.append((f"{what} {name}", flavour, write_binding(e, meta, redigest=flavour == "forged")))
            elif what == "no_json":
                import zipfile

                buf = _io.BytesIO()
                with zipfile.ZipFile(buf, "w") as z:
                    for k, v in entries.items():
                        z.writestr(k, v)
                out.append((what, "raw", buf.getvalue()))
            elif what == "directory_count":
                blob = bytearray(data)
                at = bytes(blob).rfind(b"PK\x05\x06")
                blob[at + 8:at + 12] = struct.pack("<HH", 0xFFFF, 0xFFFF)
                blob[at + 12:at + 16] = struct.pack("<I", 0x7FFFFFFF)
                out.append((what, "raw", bytes(blob)))
            elif what == "truncated":
                out.append((what, "raw", data[:int(rng.integers(0, len(data)))]))
            elif what == "bit_flips":
                blob = bytearray(data)
                for _ in range(int(rng.integers(1, 9))):
                    i = int(rng.integers(0, len(blob)))
                    blob[i] ^= 1 << int(rng.integers(0, 8))
                out.append((what, "raw", bytes(blob)))
            elif what == "meta_digest":
                m = dict(meta, sha256="0" * 64)
                out.append((what, "stale", write_binding(entries, m, redigest=False)))
            elif what == "entry_digest":
                m = json.loads(json.dumps(meta))
                m["entries"][name] = "0" * 64
                m["sha256"] = __import__("dresser.binding_file", fromlist=["_meta_digest"])._meta_digest(m)
                out.append((f"{what} {name}", "stale", write_binding(entries, m, redigest=False)))
    return out


def _replace_json(blob, text):
    import zipfile

    out = _io.BytesIO()
    with zipfile.ZipFile(_io.BytesIO(blob)) as src, zipfile.ZipFile(out, "w") as dst:
        for info in src.infolist():
            dst.writestr(info, text if info.filename == "binding.json" else src.read(info.filename))
    return out.getvalue()


def _append_entry(blob, name, data):
    import warnings
    import zipfile

    out = _io.BytesIO(blob)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # zipfile warns of the duplicate name: that is the damage
        with zipfile.ZipFile(out, "a") as z:
            z.writestr(name, data[::-1])
    return out.getvalue()


def _binding_worker():
    """Read variants (JSON: argv, binding, output) on stdin, run each through the command line in this process, and
    answer one JSON verdict per line on stdout (the binding campaign's child process)."""
    import resource

    limit = int(os.environ.get("DRESSER_FUZZ_AS_BYTES", 6 * 2**30))
    resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    from dresser.cli import main

    out = os.fdopen(os.dup(1), "w")
    os.dup2(os.open(os.devnull, os.O_WRONLY), 1)
    for line in sys.stdin:
        job = json.loads(line)
        if job["output"].endswith("/"):  # an outfit's folder
            Path(job["output"]).mkdir(exist_ok=True)
        with _captured_stderr() as err:
            try:
                status = main(["-q", *job["argv"], "-o", job["output"], "--binding", job["binding"]])
            except SystemExit as e:
                status = e.code
            except BaseException as e:  # noqa: BLE001 - a leak is what this looks for
                status = f"raised {type(e).__name__}: {e}"
        result = Path(job["output"])
        folder = job["output"].endswith("/")
        made = result.exists() and (not folder or any(result.iterdir()))
        size = (sum(p.stat().st_size for p in result.iterdir()) if folder else result.stat().st_size) if made else 0
        verdict = {"status": status, "stderr": err.getvalue()[-3000:],
                   "output": _output_bytes(result).hex() if made and size < 50_000_000 else None, "left": made,
                   "peak_mib": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}
        _remove_output(result)
        out.write(json.dumps(verdict) + "\n")
        out.flush()


def judge_binding(verdict, case, flavour, path):
    """What is wrong with the command's answer to a damaged binding, or '' when it is right: refused in one line
    naming the binding (exit 2, nothing written), or, for a forged damage that does not matter, the undamaged
    result."""
    status, lines = verdict["status"], [x for x in verdict["stderr"].splitlines() if x.strip()]
    if status == 2:
        if len(lines) != 1 or not lines[0].startswith(f"dresser: error: {path}: "):
            return f"refused with {len(lines)} lines: {lines[-1] if lines else ''}"
        if verdict["left"]:
            return "refused but left an output"
        return ""
    if status in (0, 1):
        same = verdict["output"] is not None and bytes.fromhex(verdict["output"]) == case["reference"]
        if flavour == "plausible":  # a valid value in a forged binding: any result of it, honestly reported
            return ""
        if flavour != "forged":
            return f"ran (status {status}) although its digests do not match"
        if status == 1 or not same:
            return f"status {status} with {'the same' if same else 'a changed'} output"
        return ""
    return f"status {status}: {lines[-1] if lines else ''}"


class _BindingWorker(_Worker):
    def __init__(self):
        self.proc = subprocess.Popen([sys.executable, __file__, "binding-worker"], stdin=subprocess.PIPE,
                                     stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True, bufsize=1)
        self.job = None
        self.started = 0.0
        self.first = True

    def give(self, job, size):
        self.job = job
        self.started = time.monotonic()
        self.proc.stdin.write(json.dumps({k: job[k] for k in ("argv", "binding", "output")}) + "\n")
        self.proc.stdin.flush()

    def deadline(self):
        return self.started + BINDING_SECONDS + (60.0 if self.first else 0.0)


#: seconds a damaged binding's run may take before it counts as a hang
BINDING_SECONDS = 60.0


def binding_campaign(count, seed, findings=None, workers=2, cases=None, quiet=False):
    """``count`` damaged bindings, spread over the cases (:func:`binding_cases`), each run through ``dresser hair``
    or ``dresser garment --binding`` in worker processes; a finding is a death by a signal, an internal error, a
    hang, a refusal that is not one line naming the binding or that leaves an output, or a run (exit 0 or 1) that
    does not give the undamaged result. Returns the summary (counts per damage and flavour, the findings)."""
    scratch = Path(tempfile.mkdtemp(prefix="dresser-bindings-"))
    try:
        cases = cases or binding_cases(scratch / "cases")
        jobs = []
        for i, case in enumerate(cases):
            share = count // len(cases) + (i < count % len(cases))
            for j, (label, flavour, data) in enumerate(binding_variants(case, share, seed + i)):
                jobs.append({"case": case["name"], "label": label, "flavour": flavour, "data": data,
                             "argv": case["argv"], "binding": str(scratch / f"{case['name']}-{j:04d}.npz"),
                             "output": str(scratch / f"{case['name']}-{j:04d}-out") + case["ext"]})
        by_name = {c["name"]: c for c in cases}
        summary = {"variants": len(jobs), "seed": seed, "status": {}, "flavours": {}, "findings": []}
        pool = [_BindingWorker() for _ in range(max(1, workers))]
        todo, busy, t0 = list(reversed(jobs)), {}, time.monotonic()

        def record(job, verdict):
            Path(job["binding"]).unlink(missing_ok=True)
            key = str(verdict.get("status"))
            summary["status"][key] = summary["status"].get(key, 0) + 1
            fl = summary["flavours"].setdefault(job["flavour"], {})
            fl[key] = fl.get(key, 0) + 1
            problem = verdict.get("what") or judge_binding(verdict, by_name[job["case"]], job["flavour"],
                                                           job["binding"])
            if problem:
                kept = None
                if findings is not None:
                    Path(findings).mkdir(parents=True, exist_ok=True)
                    kept = Path(findings) / Path(job["binding"]).name
                    kept.write_bytes(job["data"])
                summary["findings"].append({"case": job["case"], "damage": job["label"], "flavour": job["flavour"],
                                            "problem": problem, "kept": str(kept) if kept else None})

        try:
            while todo or busy:
                for w in pool:
                    if w.job is None and todo:
                        job = todo.pop()
                        Path(job["binding"]).write_bytes(job["data"])
                        w.give(job, len(job["data"]))
                        busy[w.proc.stdout.fileno()] = w
                ready, _, _ = select.select(list(busy), [], [], 1.0)
                for fd in ready:
                    w = busy.pop(fd)
                    line = w.proc.stdout.readline()
                    if line:
                        verdict = json.loads(line)
                        w.first = False
                    else:  # the process died: a signal (a crash of compiled code) or the address-space limit
                        code = w.proc.wait()
                        verdict = {"status": code, "what": f"process died (status {code})"}
                        pool[pool.index(w)] = _BindingWorker()
                    record(w.job, verdict)
                    w.job = None
                now = time.monotonic()
                for fd, w in list(busy.items()):
                    if now > w.deadline():
                        busy.pop(fd)
                        w.kill()
                        record(w.job, {"status": "hang", "what": f"hang: no answer in {now - w.started:.0f} s"})
                        pool[pool.index(w)] = _BindingWorker()
                if not quiet and sys.stderr.isatty():
                    done = len(jobs) - len(todo) - len(busy)
                    print(f"\r{done}/{len(jobs)} bindings, {len(summary['findings'])} findings", end="",
                          file=sys.stderr)
        finally:
            for w in pool:
                w.kill()
        summary["seconds"] = round(time.monotonic() - t0, 1)
        if not quiet and sys.stderr.isatty():
            print(file=sys.stderr)
        return summary
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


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


def run_atheris_bindings(argv):
    """libFuzzer through atheris on the binding loader: each input is a binding.json (the corpus: those of the
    cases of :func:`binding_cases`, written to the corpus folder given, or to ./binding-corpus), with the entries of
    its case and the digests made to match where it parses as JSON, loaded in process. Anything but a DresserError
    (or a numpy warning on the way) is a crash."""
    import hashlib
    import warnings

    import atheris

    with atheris.instrument_imports(include=["dresser"]):
        from dresser import binding_file, io
        from dresser.errors import DresserError
    workdir = Path(tempfile.mkdtemp(prefix="dresser-atheris-binding-"))
    cases = binding_cases(workdir / "cases")
    corpora = [a for a in argv if not a.startswith("-")] or ["binding-corpus"]
    corpus = Path(corpora[0])
    seeds = not corpus.is_file()  # a file given: an input to run again (libFuzzer's replay), not a corpus
    if seeds:
        corpus.mkdir(parents=True, exist_ok=True)
    loaded = []
    for case in cases:
        entries, meta = read_binding(Path(case["binding"]).read_bytes())
        if seeds:
            (corpus / f"{case['name']}.json").write_text(json.dumps(meta, sort_keys=True))
        a = case["argv"]
        names = ({"source_head": ("--source-head", "mesh"), "hair": ("--hair", None)} if case["kind"] == "hair" else
                 {"source_body": ("--source-body", "mesh"), "source_skeleton": ("--source-skeleton", "skeleton"),
                  "garment": ("--garment", "mesh")})
        inputs = {n: (a[a.index(opt) + 1], io.read(a[a.index(opt) + 1], kind=kind,
                                                  **({} if kind else {"prefer": "curves"})))
                  for n, (opt, kind) in names.items()}
        loaded.append((case["kind"], entries, inputs))
    counter = [0]

    def one_input(data):
        counter[0] += 1
        kind, entries, inputs = loaded[counter[0] % len(loaded)]
        text = data.decode("utf-8", "replace")
        try:
            meta = json.loads(text)
        except (ValueError, RecursionError):
            meta = None
        if isinstance(meta, dict):
            meta["entries"] = {k: hashlib.sha256(v).hexdigest() for k, v in entries.items()}
            try:
                meta["sha256"] = binding_file._meta_digest(meta)
                text = json.dumps(meta, sort_keys=True)
            except (ValueError, TypeError, RecursionError):
                pass
        path = workdir / f"input{counter[0]}.npz"
        path.write_bytes(write_binding(entries, {}, redigest=False, patch=("{}", text)))
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("error")
                try:
                    binding_file.load(path, kind, inputs)
                except DresserError:
                    pass
        finally:
            path.unlink()

    atheris.Setup([sys.argv[0], *argv], one_input)
    atheris.Fuzz()


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = p.add_subparsers(dest="cmd", required=True)
    sub.add_parser("seeds", help="write the seed corpus tests/data/fuzz/")
    a = sub.add_parser("atheris", help="coverage-guided fuzzing of one reader, or of the binding loader "
                                       "(libFuzzer options after the target)")
    a.add_argument("target", choices=sorted(TARGETS) + ["binding"])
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
    b = sub.add_parser("bindings", help="damaged saved bindings through dresser hair / garment --binding")
    b.add_argument("--variants", type=int, default=600)
    b.add_argument("--seed", type=int, default=1)
    b.add_argument("--workers", type=int, default=os.cpu_count() or 2)
    b.add_argument("--findings", default="fuzz-findings-bindings")
    b.add_argument("--json", help="write the summary here")
    sub.add_parser("worker")
    sub.add_parser("binding-worker")
    args, rest = p.parse_known_args(argv)
    if args.cmd == "seeds":
        print("\n".join(write_seeds()))
    elif args.cmd == "atheris":
        if args.target == "binding":
            run_atheris_bindings(rest)
        else:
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
    elif args.cmd == "binding-worker":
        _binding_worker()
    elif args.cmd == "bindings":
        s = binding_campaign(args.variants, args.seed, Path(args.findings), args.workers)
        if args.json:
            Path(args.json).write_text(json.dumps(s, indent=1))
        print(f"{s['variants']} damaged bindings in {s['seconds']} s: exit status {s['status']}; by flavour "
              f"{s['flavours']}; {len(s['findings'])} findings")
        for f in s["findings"]:
            print(f"  {f['case']} {f['flavour']} {f['damage']}: {f['problem'][:200]}  kept {f['kept']}")
        return 1 if s["findings"] else 0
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
