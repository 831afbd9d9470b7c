"""Hair retargeting benchmark: ``dresser hair`` timed as a user runs it, as separate processes.

    python benchmarks/hair.py [--strands 10000 100000 300000] [--points 32] [--repeat 3] [--skip-libigl]
                              [--only-heldout] [--cold-compile] [--iterations 20]

Grooms. For each ``--strands`` size two synthetic grooms are written as ``.hair`` files in a temporary folder:
the benchmark groom (:func:`grow_groom`: short strands of ``--points`` points on the MakeHuman base head) and a
held-out groom of the same strand count in another style (:func:`grow_heldout`: roots over the whole upper scalp
up to the front hairline, strands about 2.2 head heights long with a small helical curl and lengths (and point
counts) varying per strand), standing in for a groom not used in development. ``--only-heldout`` runs only the
held-out one.

What is measured. Every figure is one child process ``python -m dresser ... -q``: its wall time
(``time.perf_counter`` around ``subprocess.Popen`` .. ``os.wait4``: interpreter start, imports, reading, binding,
retargeting, QA, writing) and its peak resident memory (``ru_maxrss`` of the child from ``os.wait4``, KiB on Linux;
printed in GB = 1e9 bytes). The child is started by a small launcher process (:data:`LAUNCHER`, which does the
Popen, wait4 and timing), not by this script: on Linux a child's ru_maxrss starts at its spawner's peak, which
here would be this script's. Each case runs ``--repeat`` times and the medians are printed:

(a) one target: base head -> wide/fat head (held-out groom: -> child head), ``--report``; the report's per-step
    times (``timings_s``; the ``bind_*`` keys are the bind steps) are printed as medians too, with its QA line;
(b) three targets in one process (wide/fat, caucasian male, child; ``-o`` a folder; ``--report`` as in (a));
    further target = (wall of (b) - wall of (a)) / 2, printed with the report's apply times per target as a
    cross-check;
(c) a binding saved once (``--save-binding`` on a one-target run), then a new process per repeat applying it to
    the target of (a) with ``--binding``;
(d) the baseline measured in the same run: ``dresser convert groom.hair copy.hair``, the floor of starting dresser
    and reading and writing the same file; printed with the ratio (a) / (d);
(e) case (a) without the report and with ``NUMPY_MADVISE_HUGEPAGE=1`` (numpy's own default, which the command line
    turns off: :func:`dresser.parallel.small_pages`), each run right after one of (a); printed with the ratio (e) /
    (a).

Targets (printed PASS or MISS; a miss is reported, not an error): one target end to end <= 5 s, each further
target <= 1.5 s, one target with a saved binding <= 2 s, peak memory of every process < 3 GB. A ``dresser hair``
exit status 1 (its QA found a guarantee broken) is printed as a QA failure next to the figures. Peak memory is
printed per size, and the summary ends with "scaling: 100k->300k wall ratio X (points ratio 3.0)" for every two
consecutive sizes. The figures are wall times: other work on the machine slows them (the load average is printed).

Before the timed runs, one untimed warm-up process per groom style on a small groom fills numba's kernel cache
(``src/dresser/kernels/__pycache__``) should a source have changed since it was written, and Python's bytecode
cache of dresser's modules (the warm-up runs without ``PYTHONDONTWRITEBYTECODE``, which some environments set: an
installed package has its bytecode, an editable one without it compiles ~70 ms of sources in every process), so the
figures are those of a second run. ``--cold-compile`` also times, once, case (a) for the smallest size with
``NUMBA_CACHE_DIR`` set to a fresh empty folder, so every kernel it uses is compiled: the first run after install.

In process, unless ``--skip-libigl``: our ARAP solve against libigl's ``arap_precomputation`` + ``arap_solve`` on
the same cage (from ``bind_hair`` of the benchmark groom, or of the held-out groom with ``--only-heldout``) with
the same constrained vertices (the head vertices are cage vertices, so "nearest cage vertices" are exact) and the
same ``--iterations`` (ours with tol 0, so both run exactly that many); medians of ``--repeat``, the ratio
libigl / ours per iteration.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dresser import Curves, io
from dresser.geometry.surface import Surface

ROOT = Path(__file__).resolve().parents[1]
HEADS = ROOT / "tests/data/heads"
SOURCE = HEADS / "mh_head_00_base.obj"
WIDE_FAT = HEADS / "mh_head_05_wide_fat.obj"
CAUC_MALE = HEADS / "mh_head_01_cauc_male.obj"
CHILD = HEADS / "mh_head_07_child.obj"
THREE_TARGETS = [WIDE_FAT, CAUC_MALE, CHILD]

# the targets, in seconds and bytes
ONE_TARGET_S = 5.0
FURTHER_TARGET_S = 1.5
SAVED_BINDING_S = 2.0
PEAK_BYTES = 3e9
GB = 1e9
WARM_UP_STRANDS = 2000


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


def grow_heldout(head, strands, points, seed=1):
    """A groom in another style than :func:`grow_groom`, for figures on a groom not used in development.

    Roots over the whole upper scalp: above 75% of the head's height all round (the crown and the front
    hairline), above 55% behind the front of the ears (sides and back). Each strand is ``u`` x 2.2 head heights
    long with ``u`` uniform in [0.7, 1.3] and ``round(u * points)`` points (at least 8), so the groom has about
    ``strands * points`` points. A strand leaves the scalp along its normal, swings outward, away from the
    head's vertical axis, and turns down (directions blended with exponential weights over the arc length, the
    points stepped along them), then winds in a helix of radius 0.03 head heights and pitch 0.35 head heights
    around that path, the radius growing from zero over the first 0.2 head heights so the root stays put.
    """
    rng = np.random.default_rng(seed)
    skin = Surface.from_mesh(head)
    V, F, N = skin.V, skin.F, skin.N
    height = np.ptp(V[:, 1])
    cent = V[F].mean(axis=1)
    rel_height = (cent[:, 1] - V[:, 1].min()) / height
    ears_front_z = 0.6  # the MakeHuman head's ears end at z 0.55
    scalp = ((rel_height > 0.75) | ((rel_height > 0.55) & (cent[:, 2] < ears_front_z))) & (N[:, 1] > -0.3)
    tri = np.flatnonzero(scalp)
    area = np.linalg.norm(np.cross(V[F[tri, 1]] - V[F[tri, 0]], V[F[tri, 2]] - V[F[tri, 0]]), axis=1)
    pick = tri[rng.choice(tri.size, strands, p=area / area.sum())]
    roots = np.einsum("sk,skd->sd", rng.dirichlet([1, 1, 1], strands), V[F[pick]])
    normal = N[pick]
    # outward: horizontal, away from the vertical axis through the middle of the crown
    axis_z = cent[rel_height > 0.75, 2].mean()
    out = roots - np.array([0.0, 0.0, axis_z])
    out[:, 1] = 0.0
    out /= np.maximum(np.linalg.norm(out, axis=1), 1e-9)[:, None]
    down = np.array([0.0, -1.0, 0.0])

    u = rng.uniform(0.7, 1.3, strands)
    counts = np.maximum(8, np.rint(points * u)).astype(np.int64)
    length = 2.2 * height * u
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    owner = np.repeat(np.arange(strands), counts)  # the strand of every point
    index = np.arange(counts.sum()) - starts[owner]  # the point's place on its strand, 0 at the root
    step = (length / (counts - 1))[owner]
    arc = index * step  # arc length from the root
    turn = np.exp(-arc / 0.5)[:, None]
    swing = np.exp(-arc / 1.0)[:, None]
    direction = turn * normal[owner] + swing * out[owner] + (1.0 - turn) * down
    direction /= np.linalg.norm(direction, axis=1)[:, None]
    steps = direction * step[:, None]
    steps[starts] = 0.0  # nothing before the root
    P = np.cumsum(steps, axis=0)
    P -= np.repeat(P[starts], counts, axis=0)  # restart the sum at every strand's root
    P += roots[owner]

    # the curl: a helix around the path, in a frame across the path's direction
    tangent = direction.copy()
    tangent[starts] = normal
    across = np.cross(out, down)[owner]  # horizontal, across the strand's swing
    e1 = np.cross(tangent, across)
    e1 /= np.maximum(np.linalg.norm(e1, axis=1), 1e-12)[:, None]
    e2 = np.cross(tangent, e1)
    angle = 2 * np.pi * arc / (0.35 * height) + rng.uniform(0, 2 * np.pi, strands)[owner]
    radius = 0.03 * height * np.minimum(1.0, arc / (0.2 * height)) ** 2
    P += radius[:, None] * (np.cos(angle)[:, None] * e1 + np.sin(angle)[:, None] * e2)
    return Curves(P, counts)


# ---------------------------------------------------------------------------------------------------- processes

@dataclass
class Run:
    """One finished child process."""
    wall: float  # seconds
    peak: int  # bytes (ru_maxrss)
    rc: int  # exit status; minus the signal number if killed
    stderr: str


# Starts the measured process and times it: ``python -S -c LAUNCHER STDOUT STDERR CMD...`` prints one JSON line.
# Linux gives a child the peak resident memory of the process that spawned it (exec records the high-water mark of
# the memory it replaces; subprocess spawns with vfork, so that is the spawner's), so ru_maxrss of a child of this
# script, which holds the grooms and runs the in-process comparison, would show this script's peak. This small
# launcher (about 11 MB) is the spawner instead.
LAUNCHER = """
import json, os, subprocess, sys, time
with open(sys.argv[1], "w") as out, open(sys.argv[2], "w") as err:
    t0 = time.perf_counter()
    proc = subprocess.Popen(sys.argv[3:], stdout=out, stderr=err)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
proc.returncode = os.waitstatus_to_exitcode(status)  # reaped by wait4: Popen must not wait for it again
print(json.dumps({"wall": wall, "maxrss_kib": usage.ru_maxrss, "rc": proc.returncode}))
"""


class Runner:
    """Runs child processes, one at a time, through :data:`LAUNCHER`, and keeps their stdout and stderr in files
    of a folder."""

    def __init__(self, folder):
        self.folder = Path(folder)
        self.count = 0

    def run(self, args, env=None):
        self.count += 1
        out_path = self.folder / f"run{self.count}.out"
        err_path = self.folder / f"run{self.count}.err"
        cmd = [sys.executable, "-m", "dresser", *map(str, args)]
        launch = subprocess.run([sys.executable, "-S", "-c", LAUNCHER, out_path, err_path, *cmd], env=env, cwd=ROOT,
                                capture_output=True, text=True)
        if launch.returncode != 0:
            raise RuntimeError(f"the launcher failed: {launch.stderr.strip()}")
        got = json.loads(launch.stdout)
        return Run(got["wall"], got["maxrss_kib"] * 1024, got["rc"], err_path.read_text())


def hair_args(hair, targets, output, *extra):
    return ["hair", "-q", "--source-head", SOURCE, "--target-head", *targets, "--hair", hair, "-o", output, *extra]


def status_note(run):
    """'' for a run that exited 0, else what went wrong, in words."""
    if run.rc == 0:
        return ""
    lines = [line for line in run.stderr.splitlines() if line.strip()]
    if run.rc == 1:
        what = [line for line in lines if "QA failed" in line] or lines[-3:]
        return "QA FAILED (dresser exit 1): " + " | ".join(what)
    if run.rc < 0:
        return f"KILLED by signal {-run.rc} (out of memory?)"
    return f"ERROR (dresser exit {run.rc}): " + " | ".join(lines[-3:])


def finished(run):
    """Whether the run got to the end and wrote its outputs: exit 0, or 1 (QA failed, outputs still written)."""
    return run.rc in (0, 1)


def median(values):
    return float(np.median(values)) if len(values) else float("nan")


def fmt_runs(runs):
    """'4.10 s, peak 1.23 GB (runs 4.05 4.10 4.31 s)' over the runs that finished."""
    ok = [r for r in runs if finished(r)]
    if not ok:
        return "no finished run"
    text = f"{median([r.wall for r in ok]):.2f} s, peak {max(r.peak for r in ok) / GB:.2f} GB"
    if len(ok) > 1:
        text += " (runs " + " ".join(f"{r.wall:.2f}" for r in ok) + " s)"
    return text


def print_failures(runs, indent="    "):
    notes = sorted({status_note(r) for r in runs} - {""})
    for note in notes:
        print(f"{indent}{note}")


def step_medians(reports):
    """Medians over the reports of every ``timings_s`` entry."""
    keys = sorted({k for rep in reports for k in rep.get("timings_s", {})})
    return {k: median([rep["timings_s"][k] for rep in reports if k in rep.get("timings_s", {})]) for k in keys}


def bind_steps(steps):
    return {k: v for k, v in steps.items() if k.startswith("bind_") and k != "bind_total"}


def apply_total(steps):
    """The time of a report's apply steps: the sum of the top-level ones, whose name does not extend another's
    (repair_roots is inside repair)."""
    apply = [k for k in steps if not k.startswith("bind_")]
    return sum(steps[k] for k in apply if not any(k != p and k.startswith(p + "_") for p in apply))


def print_steps(steps, wall):
    """The per-step medians of case (a), and how much of the wall they cover."""
    if not steps:
        return
    bind = bind_steps(steps)
    bind_total = steps.get("bind_total", sum(bind.values()))
    print(f"    bind steps (report medians): total {bind_total:.2f} s: "
          + ", ".join(f"{k[5:]} {v:.2f}" for k, v in bind.items()))
    print("    apply steps (report medians): " + ", ".join(f"{k} {v:.2f}" for k, v in steps.items()
                                                          if not k.startswith("bind_"))
          + f"; in all {apply_total(steps):.2f} s")
    inside = bind_total + apply_total(steps)
    print(f"    in the report's steps {inside:.2f} s; outside them (interpreter start, imports, reading and writing "
          f"files) {wall - inside:.2f} s")


def print_qa(rep):
    pen, roots = rep["penetrating_points"], rep["root_offset"]
    print(f"    QA: new penetrations {pen['new']}, roots on scalp {roots['on_scalp']}, off scalp {roots['off_scalp']}, "
          f"inverted tets {rep['inverted_tets']}; cage {rep['cage']['vertices']} vertices, {rep['cage']['tets']} tets")


def verdict(value, limit, strict=False):
    if value is None or not np.isfinite(value):
        return "MISS (no figure)"
    ok = value < limit if strict else value <= limit
    return "PASS" if ok else "MISS"


def measure_groom(runner, folder, label, hair, one_target, repeat):
    """Cases (a) to (d) for one groom file; prints them and returns the figures."""
    folder = Path(folder)
    one = [one_target]

    # (d) the baseline first: the floor of starting dresser and reading and writing this file
    base = [runner.run(["convert", "-q", hair, folder / "copy.hair"]) for _ in range(repeat)]

    # (a) one target, with the report; (e) alternating with it, the same with numpy's huge pages
    runs_a, reports, runs_e = [], [], []
    huge = dict(os.environ, NUMPY_MADVISE_HUGEPAGE="1")
    for k in range(repeat):
        report = folder / f"a{k}.json"
        run = runner.run(hair_args(hair, one, folder / "a.hair", "--report", report))
        runs_a.append(run)
        if finished(run) and report.exists():
            reports.append(json.loads(report.read_text()))
        runs_e.append(runner.run(hair_args(hair, one, folder / "e.hair"), env=huge))

    # (b) three targets in one process
    three_dir = folder / "three"
    three_dir.mkdir(exist_ok=True)
    runs_b, reports_b = [], []
    for k in range(repeat):
        report = folder / f"b{k}.json"  # with a report as (a) has, so that (b) - (a) is the further targets
        run = runner.run(hair_args(hair, THREE_TARGETS, three_dir, "--report", report))
        runs_b.append(run)
        if finished(run) and report.exists():
            reports_b.append(json.loads(report.read_text())["targets"])

    # (c) save a binding once, then apply it in new processes
    binding = folder / "b.npz"
    save = runner.run(hair_args(hair, one, folder / "save.hair", "--save-binding", binding))
    runs_c, reports_c = [], []
    if finished(save) and binding.exists():
        for k in range(repeat):
            report = folder / f"c{k}.json"
            run = runner.run(hair_args(hair, one, folder / "c.hair", "--binding", binding, "--report", report))
            runs_c.append(run)
            if finished(run) and report.exists():
                reports_c.append(json.loads(report.read_text()))

    def wall(runs):
        ok = [r.wall for r in runs if finished(r)]
        return median(ok) if ok else None

    def peak(runs):
        ok = [r.peak for r in runs if finished(r)]
        return max(ok) if ok else None

    wall_a, wall_b, wall_c, wall_d = wall(runs_a), wall(runs_b), wall(runs_c), wall(base)
    further = (wall_b - wall_a) / 2 if wall_a is not None and wall_b is not None else None
    peaks = [p for p in (peak(runs_a), peak(runs_b), peak([save]), peak(runs_c)) if p is not None]
    peak_all = max(peaks) if peaks else None

    print(f"(a) one target ({one_target.stem}), --report: {fmt_runs(runs_a)}")
    print_failures(runs_a)
    steps = step_medians(reports)
    if reports:
        print_steps(steps, wall_a)
        print_qa(reports[-1])
    print(f"(b) three targets in one process ({', '.join(t.stem for t in THREE_TARGETS)}): {fmt_runs(runs_b)}")
    print_failures(runs_b)
    if further is not None:
        print(f"    further target = (wall (b) - wall (a)) / 2 = ({wall_b:.2f} - {wall_a:.2f}) / 2 = {further:.2f} s")
    if reports_b:
        per_target = {Path(t).stem: median([apply_total(rep[t]["timings_s"]) for rep in reports_b])
                      for t in reports_b[0]}
        print("    apply steps per target (report medians): "
              + ", ".join(f"{t} {v:.2f} s" for t, v in per_target.items()))
        later = [v for t, v in per_target.items() if t != THREE_TARGETS[0].stem]
        print(f"    cross-check: the report's apply steps of the targets after the first, median {median(later):.2f} s "
              f"(writing the output not included)")
    print(f"(c) save the binding (one run, {one_target.stem}): {fmt_runs([save])}"
          + (f"; binding file {binding.stat().st_size / 1e6:.1f} MB" if binding.exists() else ""))
    print_failures([save])
    print(f"    apply the saved binding in a new process (--binding): {fmt_runs(runs_c)}")
    print_failures(runs_c)
    if reports_c:
        # a loaded binding's report carries the bind_* times of the run that made it: left out here
        applying = median([apply_total(rep["timings_s"]) for rep in reports_c])
        print(f"    apply steps (report medians) {applying:.2f} s; the rest (interpreter start, imports, loading the "
              f"binding, reading and writing files) {wall(runs_c) - applying:.2f} s")
    print(f"(d) baseline, dresser convert {Path(hair).name} copy.hair (start, read, write): {fmt_runs(base)}")
    print_failures(base)
    if wall_a is not None and wall_d:
        print(f"    one target / convert = {wall_a / wall_d:.1f}x")
    wall_e = wall(runs_e)
    print(f"(e) (a) with numpy's huge pages (NUMPY_MADVISE_HUGEPAGE=1, no report; run after each (a)): "
          f"{fmt_runs(runs_e)}")
    print_failures(runs_e)
    if wall_a is not None and wall_e is not None:
        print(f"    huge pages / 4 KiB pages (dresser's choice) = {wall_e / wall_a:.2f}x")

    qa_failed = any(r.rc == 1 for r in [*runs_a, *runs_b, save, *runs_c])
    note = "  (but dresser's QA failed: see above)" if qa_failed else ""
    print(f"targets ({label}):{note}")
    show = lambda v, unit="s": "-" if v is None else (f"{v / GB:.2f} GB" if unit == "GB" else f"{v:.2f} s")
    print(f"    one target end to end   {show(wall_a):>9} <= {ONE_TARGET_S:g} s    {verdict(wall_a, ONE_TARGET_S)}")
    print(f"    each further target     {show(further):>9} <= {FURTHER_TARGET_S:g} s  "
          f"{verdict(further, FURTHER_TARGET_S)}")
    print(f"    with saved binding      {show(wall_c):>9} <= {SAVED_BINDING_S:g} s    {verdict(wall_c, SAVED_BINDING_S)}")
    print(f"    peak memory (a, b, c)   {show(peak_all, 'GB'):>9} < {PEAK_BYTES / GB:g} GB    "
          f"{verdict(peak_all, PEAK_BYTES, strict=True)}")
    return {"one": wall_a, "further": further, "saved": wall_c, "convert": wall_d, "peak": peak_all,
            "qa_failed": qa_failed}


# ---------------------------------------------------------------------------------------------------- in process

def compare_libigl(head, groom, target, iterations, repeat):
    """Our ARAP solve and precomputation against libigl's on the cage ``bind_hair`` builds for ``groom``."""
    import igl

    from dresser.deform import ArapSolver
    from dresser.hair import bind_hair

    t = time.perf_counter()
    binding = bind_hair(head, groom)
    bind_s = time.perf_counter() - t
    solver, cage = binding.solver, binding.cage
    hv = cage.head_vertex
    Xc = np.zeros((cage.n_head, 3))  # constrained cage vertices: the target head's vertices (averaged if shared)
    np.add.at(Xc, hv, target.V)
    Xc /= np.bincount(hv, minlength=cage.n_head)[:, None]
    fixed = np.arange(cage.n_head)
    times = {"ours": [], "ours_pre": [], "igl": [], "igl_pre": []}
    for _ in range(repeat):
        t = time.perf_counter()
        _, info = solver.solve(Xc, iterations=iterations, tol=0.0)
        times["ours"].append(time.perf_counter() - t)
        t = time.perf_counter()
        ArapSolver.build(cage.X, cage.T, fixed)
        times["ours_pre"].append(time.perf_counter() - t)
        data = igl.ARAPData()
        data.max_iter = iterations
        t = time.perf_counter()
        igl.arap_precomputation(cage.X, cage.T, 3, fixed.astype(np.int32), data)
        times["igl_pre"].append(time.perf_counter() - t)
        t = time.perf_counter()
        X_igl = igl.arap_solve(Xc, data, cage.X.copy())
        times["igl"].append(time.perf_counter() - t)
    ours, ours_pre, ig, ig_pre = (median(times[n]) for n in ("ours", "ours_pre", "igl", "igl_pre"))
    done = info["iterations"]
    per_ours, per_igl = ours / max(done, 1), ig / iterations
    print(f"in process, ARAP vs libigl on the same cage ({cage.X.shape[0]} vertices, {cage.T.shape[0]} tets; "
          f"bind_hair {bind_s:.2f} s), median of {repeat}:")
    print(f"    solve: ours {ours:.2f} s ({done} iterations, {1e3 * per_ours:.1f} ms each), libigl {ig:.2f} s "
          f"({iterations} iterations, {1e3 * per_igl:.1f} ms each): libigl / ours per iteration {per_igl / per_ours:.1f}x")
    print(f"    precomputation: ours {ours_pre:.2f} s, libigl {ig_pre:.2f} s, libigl / ours {ig_pre / ours_pre:.1f}x; "
          f"energy ours {info['final_energy']:.4g}, libigl's result {solver.energy(X_igl, info['scale']):.4g}")


# ---------------------------------------------------------------------------------------------------- main

def write_groom(path, curves):
    io.write(path, curves)  # returns the losses: float32 positions in .hair, expected
    return path


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--strands", type=int, nargs="+", default=[10_000, 100_000, 300_000])
    ap.add_argument("--points", type=int, default=32)
    ap.add_argument("--repeat", type=int, default=3, help="runs of every case; medians printed")
    ap.add_argument("--skip-libigl", action="store_true", help="leave out the in-process ARAP comparison")
    ap.add_argument("--only-heldout", action="store_true", help="only the held-out groom")
    ap.add_argument("--cold-compile", action="store_true",
                    help="also time case (a) once for the smallest size with an empty numba cache")
    ap.add_argument("--iterations", type=int, default=20, help="ARAP iterations of the libigl comparison")
    args = ap.parse_args(argv)

    head = io.read(SOURCE)
    styles = [("held-out groom", grow_heldout, CHILD)]
    if not args.only_heldout:
        styles.insert(0, ("benchmark groom", grow_groom, WIDE_FAT))
    print(f"python {sys.version.split()[0]}, {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at the "
          f"start; every figure a child process `{Path(sys.executable).name} -m dresser ... -q`, wall and "
          f"ru_maxrss, median of {args.repeat}")

    results = {}
    with tempfile.TemporaryDirectory(prefix="dresser_hair_bench_") as tmp:
        tmp = Path(tmp)
        runner = Runner(tmp)

        if args.cold_compile:
            name, grow, target = styles[0]
            strands = min(args.strands)
            hair = write_groom(tmp / "cold.hair", grow(head, strands, args.points))
            cache = Path(tempfile.mkdtemp(prefix="numba_cache_", dir=tmp))
            run = runner.run(hair_args(hair, [target], tmp / "cold_out.hair", "--report", tmp / "cold.json"),
                             env=dict(os.environ, NUMBA_CACHE_DIR=str(cache)))
            print(f"\nfirst run after install (compiles the kernels): case (a), {name}, {strands} strands, "
                  f"NUMBA_CACHE_DIR empty: {run.wall:.2f} s, peak {run.peak / GB:.2f} GB")
            print_failures([run])

        print("\nwarm-up, not counted (fills numba's and Python's caches if a source changed):")
        for name, grow, target in styles:
            hair = write_groom(tmp / "warm.hair", grow(head, WARM_UP_STRANDS, args.points))
            run = runner.run(hair_args(hair, [target], tmp / "warm_out.hair", "--report", tmp / "warm.json"),
                             env={k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"})
            print(f"    {name}, {WARM_UP_STRANDS} strands onto {target.stem}: {run.wall:.2f} s")
            print_failures([run])

        for strands in args.strands:
            for name, grow, target in styles:
                groom = grow(head, strands, args.points)
                folder = tmp / f"{name.split()[0]}_{strands}"
                folder.mkdir()
                hair = write_groom(folder / "groom.hair", groom)
                print(f"\n== {name}: {strands} strands, {groom.n_points} points "
                      f"({groom.n_points / strands:.1f} per strand), {hair.stat().st_size / 1e6:.1f} MB .hair, "
                      f"source {SOURCE.stem}")
                figures = measure_groom(runner, folder, f"{name}, {strands} strands", hair, target, args.repeat)
                figures["points"] = groom.n_points
                results[(name, strands)] = figures
                shutil.rmtree(folder)  # the outputs of a big groom add up: free the disk
                if not args.skip_libigl and grow is styles[0][1]:
                    compare_libigl(head, groom, io.read(target), args.iterations, args.repeat)
                del groom

    print("\n== summary (medians of process wall; peak of the largest process)")
    print(f"{'groom':<16} {'strands':>8} {'points':>10} {'one target':>11} {'further':>8} {'saved':>7} "
          f"{'convert':>8} {'peak GB':>8}  QA")
    num = lambda v: "-" if v is None else f"{v:.2f}"
    for (name, strands), f in results.items():
        print(f"{name:<16} {strands:>8} {f['points']:>10} {num(f['one']):>11} {num(f['further']):>8} "
              f"{num(f['saved']):>7} {num(f['convert']):>8} {num(None if f['peak'] is None else f['peak'] / GB):>8}  "
              f"{'FAILED' if f['qa_failed'] else 'ok'}")
    print(f"load average {os.getloadavg()[0]:.2f} at the end (other work on the machine slows the figures)")
    for name, _, _ in styles:
        sizes = sorted(s for (n, s) in results if n == name)
        for small, big in zip(sizes, sizes[1:]):
            a, b = results[(name, small)], results[(name, big)]
            if a["one"] and b["one"]:
                mem = f", peak memory ratio {b['peak'] / a['peak']:.2f}" if a["peak"] and b["peak"] else ""
                print(f"scaling: {small / 1000:g}k->{big / 1000:g}k wall ratio {b['one'] / a['one']:.2f} "
                      f"(points ratio {b['points'] / a['points']:.1f}){mem}; {name}")


if __name__ == "__main__":
    main()
