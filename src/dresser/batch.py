"""``dresser batch JOBS.csv -o DIR``: many hair and garment jobs, each asset bound once, on every core, resumable.

Data flow::

    read_jobs      CSV (header) or JSON Lines; every row is the command line of one ``dresser hair`` / ``dresser
                   garment`` run with one target (columns named after its options), parsed by the command line's own
                   parser, paths relative to the job file, what it writes relative to DIR; a row that does not parse,
                   writes outside DIR (unless --allow-outside), or writes a file another row reads or writes is a
                   failed job with its one-line error (refused: it never runs)
    select, plan   --shard K/N keeps every N-th job; --resume drops the jobs whose recorded state
                   (DIR/.batch/<job>.json: the input files' digests, the options, the output's digest) still matches
                   the files; the rest is grouped by what its binding depends on (kind, source, asset, options)
    run            one task per group (split so that every worker has one when there are fewer groups than workers):
                   read the source and the asset once, then per job read its target, check it as the command line
                   does, bring it into the asset's units, bind once per distinct input, apply, write the output
                   atomically (making its missing folders only then), and record the job's state file atomically; an
                   error fails that job alone (one line) and takes away the files and folders it added
    summary        DIR/summary.json (every job: status, error, output, QA headline numbers, time, ran or skipped)
                   and DIR/index.html, rewritten atomically as jobs finish; exit status 1 when a job failed or its QA
                   found a guarantee broken

Every output is byte-identical to the single command-line run of the same row: the same readers, checks, units,
binding and apply (:mod:`dresser.jobs`), and the same writer. ``engine='ray'`` sends the same tasks (one per
binding group) to a Ray cluster; Ray is imported by that engine only.
"""

from __future__ import annotations

import csv
import hashlib
import json
import os
import time
from dataclasses import dataclass, field
from pathlib import Path

from .errors import DresserError, FormatError
from .io.common import file_digest
from .jobs import options as job_options

KINDS = ("hair", "garment")
#: the options that name files a row reads (relative to the job file)
PATH_OPTIONS = {name for kind in KINDS for name in job_options.names(kind, role="read")}
#: the options that name files a row writes: relative to DIR, and inside it unless --allow-outside
WRITE_OPTIONS = tuple(dict.fromkeys(name for kind in KINDS for name in job_options.names(kind, role="write")))
#: the options that take several values after one flag (a CSV cell holds them separated by ";")
MANY_OPTIONS = {o.name for kind in KINDS for o in job_options.of(kind) if o.many == "+"}
#: the batch's own files in DIR, which no row may write
OWN_FILES = ("summary.json", "index.html")
STATE = ".batch"
VERSION = 1


@dataclass
class Job:
    index: int
    row: dict
    kind: str = ""
    args: object = None  # the row's job (a HairJob or GarmentJob), its outputs resolved to the row's one target
    page: bool = False  # a report page beside the output (--report-html)
    error: str = ""
    key: tuple = ()
    inputs: list = field(default_factory=list)
    writes: list = field(default_factory=list)  # (what, cell, path): every file the job writes, as it writes it


def _one_line(text):
    return " ".join(str(text).split())


def read_jobs(path, out_dir, *, allow_outside=False, report_html=False):
    """The jobs of a CSV (with a header) or JSON Lines file. A row that cannot be a command, or may not write what it
    names (see :func:`_refusal` and :func:`_refuse_clashes`), is a job with an error.

    ``report_html``: every job also writes its page beside its output (``<output>.html``)."""
    from .io.common import read_bytes

    path = Path(path)
    raw = read_bytes(path)
    try:
        text = raw.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise FormatError(path, f"not UTF-8 text (byte {e.start})") from None
    rows = []
    if path.suffix.lower() in (".jsonl", ".ndjson", ".json"):
        for n, line in enumerate(text.splitlines(), 1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except json.JSONDecodeError as e:
                raise FormatError(path, f"line {n}: not JSON ({e.msg})") from None
            if not isinstance(row, dict):
                raise FormatError(path, f"line {n}: expected an object of option: value")
            rows.append(row)
    else:
        reader = csv.DictReader(text.splitlines())
        if not reader.fieldnames or "kind" not in [f.strip() for f in reader.fieldnames]:
            raise FormatError(path, "expected a header row with a 'kind' column (hair or garment)")
        for row in reader:
            clean = {str(k).strip(): (v.strip() if isinstance(v, str) else v) for k, v in row.items() if k}
            if any(v not in ("", None) for v in clean.values()):
                rows.append(clean)
    if not rows:
        raise FormatError(path, "holds no jobs")
    base = path.resolve().parent
    root = os.path.realpath(out_dir)
    jobs = [_job(i, row, base, root, allow_outside, report_html) for i, row in enumerate(rows)]
    _refuse_clashes(jobs)
    return jobs


def _argv(row, base, out_dir):
    """The command line of a row: ``kind`` is the command, every other non-empty column an option; what it reads is
    relative to ``base`` (the job file's folder), what it writes to ``out_dir``."""
    kind = str(row.get("kind", "")).strip()
    if kind not in ("hair", "garment"):
        raise DresserError(f"kind {kind!r}: expected hair or garment")
    argv = [kind]
    for key, value in row.items():
        if key == "kind" or value in ("", None):
            continue
        name = str(key).strip().replace("-", "_")
        opt = "--" + name.replace("_", "-")
        if name in WRITE_OPTIONS:  # what a job writes goes under DIR (an absolute path stays as it is, checked later)
            # joined as text: a trailing separator keeps meaning a folder, as on the command line
            argv += ["-o" if name == "output" else opt, os.path.join(str(out_dir), str(value))]
            continue
        if isinstance(value, bool) or str(value).strip().lower() in ("true", "false", "yes", "no"):
            if isinstance(value, bool) and value or str(value).strip().lower() in ("true", "yes"):
                argv.append(opt)
            continue
        values = value if isinstance(value, list) else [value]
        if name in MANY_OPTIONS and not isinstance(value, list):
            values = [x.strip() for x in str(value).split(";") if x.strip()]
        given = []
        for v in values:
            v = str(v)
            if name in PATH_OPTIONS:
                from .io.common import split_object

                file, obj = split_object(v)
                p = Path(file)
                v = os.path.normpath(p if p.is_absolute() else base / p) + (f":{obj}" if obj else "")
            given.append(v)
        if name in MANY_OPTIONS:
            argv += [opt, *given]
        else:
            for v in given:
                argv += [opt, v]
    if "-o" not in argv:
        raise DresserError("no output column")
    return kind, argv


def _job(index, row, base, root, allow_outside=False, report_html=False):
    from .jobs import GarmentJob, HairJob
    from .jobs.options import UsageError

    job = Job(index, dict(row), page=bool(report_html))
    try:
        job.kind, argv = _argv(row, base, root)
        job.args = (HairJob if job.kind == "hair" else GarmentJob).from_args(job_options.row_parser().parse_args(argv))
        targets = job.args.target_head if job.kind == "hair" else job.args.target_body
        if len(targets) != 1:
            raise DresserError(f"{len(targets)} targets in one row: a batch row has one target")
        job.key = (job.kind,) + tuple(str(getattr(job.args, k)) for k in job_options.names(job.kind, binding=True))
        job.inputs = _inputs(job)
        job.writes = _writes(job, {str(k).strip().replace("-", "_"): v for k, v in row.items()}, root)
        for what, cell, path in job.writes:
            reason = _refusal(what, cell, path, root, allow_outside)
            if reason:
                raise DresserError(reason)
    except UsageError as e:
        job.error = f"row {index + 1}: {_one_line(e)}"
    except SystemExit:
        job.error = f"row {index + 1}: not a valid command line"
    except DresserError as e:
        job.error = f"row {index + 1}: {_one_line(e)}"
    return job


def _inputs(job):
    return [path for _, path in _named_inputs(job)]


def _named_inputs(job):
    """(option, path) of every file the job reads."""
    a = job.args
    out = []
    for n in job_options.names(job.kind, role="read"):
        v = getattr(a, n, None)
        for item in (v if isinstance(v, list) else [v] if v else []):
            out.append((n, str(item)))
    return out


def _writes(job, cells, root):
    """(what, cell, path) of every file the job writes, and the job's options set to those paths: a ``{target}``
    pattern or a folder in ``output``, ``report`` or ``report_html`` becomes the file the command line would write
    for the row's one target; ``cells`` are the row's columns by option name, ``root`` the output folder."""
    import dataclasses

    from .jobs.paths import output_paths

    a = job.args
    targets = a.target_head if job.kind == "hair" else a.target_body
    if job.kind == "garment" and a.outfit:  # an outfit: a folder or a {garment} pattern, one file per garment
        from .jobs.paths import outfit_paths, target_names

        outfit_paths(a.output, a.garment, targets)  # (refused here when it names no file per garment)
        one = {"output": a.output.replace("{target}", target_names(targets)[0])}
    else:
        one = {"output": str(output_paths(a.output, a.hair if job.kind == "hair" else a.garment[0], targets)[0])}
    for name in ("report", "report_html"):
        pattern = getattr(a, name, None)
        if pattern and "{target}" in pattern:
            one[name] = str(output_paths(pattern, pattern, targets)[0])
    a = job.args = dataclasses.replace(a, **one)
    writes = [(name, str(cells.get(name, "")), path) for name in WRITE_OPTIONS
              if getattr(a, name, None) and name != "output"
              for path in (getattr(a, name) if isinstance(getattr(a, name), list) else [getattr(a, name)])]
    writes[:0] = [("output", str(cells.get("output", "")), p) for p in _outputs(job)]
    if job.page:
        page = str(page_path(_outputs(job)[0]))
        writes.append(("report page", os.path.relpath(page, root), page))
    return writes


def _outputs(job):
    """The files a job's output option makes: the one file, or an outfit's file per garment."""
    a = job.args
    if job.kind == "garment" and a.outfit:
        from .jobs.paths import outfit_paths

        return [str(p) for p in outfit_paths(a.output, a.garment, a.target_body)[0]]
    return [str(a.output)]


def _refusal(what, cell, path, root, allow_outside=False):
    """Why a row may not write ``path`` (its ``what`` cell says ``cell``), or ''. Its real path (the symlinks of the
    part that exists followed, the rest taken as written) must lie in the output folder ``root`` (a real path), or
    anywhere with ``allow_outside``; never on ``root`` itself, in its state folder or on the batch's own files."""
    real = os.path.realpath(path)
    via = [f"it resolves to {real}"] if real != os.path.normpath(path) else []  # a symlink led elsewhere: say where
    state = os.path.join(root, STATE)
    if real == root:
        return f"{what} {cell} is the output folder {root} itself"
    if _within(real, state):
        return f"{what} {cell} is in the batch's state folder {state}" + "".join(f" ({v})" for v in via)
    if os.path.dirname(real) == root and os.path.basename(real) in OWN_FILES:
        return f"{what} {cell} is the batch's own {real}"
    if not allow_outside and not _within(real, root):
        hint = "; ".join(via + ["pass --allow-outside to allow it"])
        return f"{what} {cell} is outside the output folder {root} ({hint})"
    return ""


def _within(path, folder):
    """``path`` is ``folder`` or lies under it (both absolute and normalised)."""
    return path == folder or path.startswith(folder.rstrip(os.sep) + os.sep)


def _refuse_clashes(jobs):
    """Fail each job that would write a file another job writes or reads, or one of its own inputs; files are compared
    by real path (and by device and inode where they exist), so a symlinked folder or a hard link is the same file.

    A job writing a file that another job reads fails whichever comes first (that file is an input: it is kept, and
    the reader runs); of two jobs writing one file the later fails (the first keeps it)."""
    from .io.common import split_object

    readers = {}
    for job in jobs:
        if job.args is not None and job.kind:  # refused jobs still protect their inputs
            for name, path in _named_inputs(job):
                readers.setdefault(_file_key(split_object(path)[0]), []).append((job, name, path))
    writers = {}
    for job in jobs:
        if job.error:
            continue
        mine = {}
        for what, _, path in job.writes:
            key = _file_key(path)
            reason = _clash(job, what, path, readers.get(key, ()), mine.get(key), writers.get(key))
            if reason:
                job.error = f"row {job.index + 1}: {reason}"
                break
            mine[key] = what
        else:
            writers.update((key, (job, path)) for key, path in ((_file_key(p), p) for _, _, p in job.writes))


def _clash(job, what, path, readers, mine, writer):
    """Why ``job`` may not write ``path`` (its ``what``), given the jobs that read that file, what of its own the job
    already writes there, and the earlier job that writes it; or ''."""
    for other, name, inp in readers:
        if other is job:
            return f"{what} {path} is the input {inp}: refusing to overwrite an input"
    for other, name, _ in readers:
        return f"writes {path}, which row {other.index + 1} reads (its {name})"
    if mine:
        return f"{what} {path} is also its {mine}"
    if writer:
        other, theirs = writer
        return f"writes {path}, as row {other.index + 1} does" + (f" (as {theirs})" if theirs != path else "")
    return ""


def _file_key(path):
    """What identifies the file at ``path``: its device and inode where it exists, else its real path."""
    real = os.path.realpath(path)
    try:
        st = os.stat(real)
    except OSError:
        return ("path", real)
    return ("file", st.st_dev, st.st_ino)


def _options(job):
    """The job's options as recorded (everything but the paths, which are digested)."""
    import dataclasses

    values = {f.name: getattr(job.args, f.name) for f in dataclasses.fields(job.args) if f.name not in PATH_OPTIONS}
    return {k: (v if isinstance(v, (int, float, str, bool, type(None))) else str(v)) for k, v in sorted(values.items())}


def _output_text(job):
    outs = _outputs(job)
    return outs[0] if len(outs) == 1 else ", ".join(outs)


def _output_digest(job):
    """The output's digest (an outfit: of every file, in order)."""
    outs = _outputs(job)
    return file_digest(outs[0]) if len(outs) == 1 else [file_digest(o) for o in outs]


def _state_path(out_dir, job):
    return Path(out_dir) / STATE / f"job-{job.index:06d}.json"


def _fresh(out_dir, job):
    """The recorded state of a finished job whose inputs, options and output are unchanged, else None."""
    path = _state_path(out_dir, job)
    try:
        state = json.loads(path.read_text())
        outs = _outputs(job)
        if state.get("version") != VERSION or state.get("status") not in ("ok", "qa-failed") or \
                not all(Path(o).exists() for o in [*outs, *(getattr(job.args, "hair_out", None) or [])]):
            return None
        if state.get("options") != _options(job) or state.get("output") != _output_text(job):
            return None
        if state.get("inputs") != {p: file_digest(p) for p in job.inputs}:
            return None
        if state.get("output_digest") != _output_digest(job):
            return None
        return state
    except (OSError, ValueError, TypeError, AttributeError, DresserError):  # (the job then runs and says what is wrong)
        return None


# ---------------------------------------------------------------------------------------------------------------------
# running one group (in a worker process)

def bind_group(job, out_dir):
    """The saved-binding bytes of a job's binding (for the Ray engine to share through its object store), or None
    when that job cannot bind (the tasks then bind themselves and report the error job by job)."""
    added = _Added()
    try:
        data, _ = (_hair_job if job.kind == "hair" else _garment_job)(job, {"only_bind": True}, added)
        return data
    except Exception:  # the apply tasks meet the same error and record it per job
        added.undo()
        return None


def run_group(jobs, out_dir, shared_binding=None):
    """Run the jobs of one binding group in order; returns their records (and writes each one's state file).
    ``shared_binding``: the group's binding as saved-binding bytes (checked against the inputs like a file)."""
    from .report.overview import headline

    records = []
    shared = {"shared_binding": shared_binding} if shared_binding else {}
    for job in jobs:
        t0 = time.perf_counter()
        added = _Added()
        try:
            rep, failures = (_hair_job if job.kind == "hair" else _garment_job)(job, shared, added)
            status = "qa-failed" if failures else "ok"
            rec = {"status": status, "error": "; ".join(failures) if failures else "", "qa": headline(job.kind, rep)}
        except DresserError as e:
            rec = {"status": "failed", "error": _one_line(e), "qa": None}
        except OSError as e:
            rec = {"status": "failed", "error": _one_line(f"{e.filename or ''}: {e.strerror or e}"), "qa": None}
        except Exception as e:  # a bug must not stop the other jobs; it is named as one
            rec = {"status": "failed", "error": _one_line(f"internal error: {type(e).__name__}: {e}"), "qa": None}
        rec.update(job=job.index, kind=job.kind, output=_output_text(job), seconds=round(time.perf_counter() - t0, 3),
                   binding="shared" if shared_binding else ("file" if job.args.binding else "bound"))
        if rec["status"] == "failed":
            added.undo()
        else:
            page = page_path(_outputs(job)[0]) if job.page else job.args.report_html
            if page:
                rec["page"] = os.path.relpath(page, out_dir)
            _record_state(out_dir, job, rec)
        records.append(rec)
    return records


class _Added:
    """What a job adds to the disk: the folders it makes for its files (only just before writing into them) and the
    files that were not there; :meth:`undo` takes them away again when the job fails."""

    def __init__(self):
        self.folders, self.files = [], []

    def before_writing(self, path):
        """Make the missing folders of ``path``, a file about to be written, and note the file if it is new."""
        path = Path(path)
        missing, folder = [], path.parent
        while not folder.is_dir() and folder != folder.parent:
            missing.append(folder)
            folder = folder.parent
        for folder in reversed(missing):
            try:
                folder.mkdir()
            except FileExistsError:  # made by a job beside this one in the meantime: that job's, not this one's
                continue
            self.folders.append(folder)
        if not os.path.lexists(path):
            self.files.append(path)

    def undo(self):
        """Remove the new files, then the folders made, deepest first, each only while it is empty (a job beside this
        one may have written into it since)."""
        for path in reversed(self.files):
            try:
                path.unlink()
            except FileNotFoundError:
                pass
        for folder in reversed(self.folders):
            try:
                folder.rmdir()
            except OSError:
                pass


def _check_writes(job):
    """Before any work: every file the job writes can be made where it goes (see
    :func:`dresser.jobs.paths.check_writable`)."""
    from .jobs.paths import check_writable

    for _, _, path in job.writes:
        check_writable(path)


def _record_state(out_dir, job, rec):
    from .io.common import write_json

    state = dict(rec, version=VERSION, options=_options(job),
                 inputs={p: file_digest(p) for p in job.inputs}, output_digest=_output_digest(job))
    path = _state_path(out_dir, job)
    path.parent.mkdir(parents=True, exist_ok=True)
    write_json(path, state)


def _cached(shared, key, make):
    if key not in shared:
        try:
            shared[key] = (make(), None)
        except DresserError as e:
            shared[key] = (None, e)
    value, err = shared[key]
    if err is not None:
        raise err
    return value


def _hair_job(job, shared, added):
    """One hair row: its source head and groom read once per worker, its binding made once per distinct input
    (``shared`` holds them), its one target retargeted and written (the folders made by ``added``)."""
    from . import io
    from .jobs import hair as steps

    a = job.args
    _check_writes(job)
    source = _cached(shared, ("source", a.source_head), lambda: io.read(a.source_head, kind="mesh"))
    groom = _cached(shared, ("hair", a.hair), lambda: io.read(a.hair, prefer="curves"))
    prepared = steps.prepare(a, source, groom, [io.read(a.target_head[0], kind="mesh")], make_folders=True)
    key = ("binding", id(source), id(groom), _geometry_key(prepared.source), _geometry_key(prepared.hair))
    binding = _binding(shared, key, a, added, lambda: steps.bind(prepared, load_from=shared.get("shared_binding")))
    if shared.get("only_bind"):
        return _shared(binding, "hair", steps.binding_inputs(prepared), a), None
    res, rep = steps.onto(prepared, binding, 0)
    added.before_writing(prepared.outputs[0])
    steps.write(prepared, 0, res)
    label = Path(a.target_head[0]).stem
    _reports(job, rep, prepared.inputs, lambda: steps.page(prepared, binding, [(label, prepared.targets[0], res)]),
             added)
    return rep, steps.failures(rep)


def _garment_job(job, shared, added):
    """One garment row (see :func:`_hair_job`)."""
    from . import io
    from .jobs import garment as steps

    a = job.args
    _check_writes(job)
    source = _cached(shared, ("source", a.source_body), lambda: io.read(a.source_body, kind="mesh"))
    skel = _cached(shared, ("skel", a.source_skeleton), lambda: io.read(a.source_skeleton, kind="skeleton"))
    garment = [_cached(shared, ("garment", g), lambda g=g: io.read(g, kind="mesh")) for g in a.garment]
    body = io.read(a.target_body[0], kind="mesh")
    prepared = steps.prepare(a, source, skel, garment, [body], [io.read(a.target_skeleton[0], kind="skeleton")],
                             make_folders=True)
    key = ("binding", id(source), *map(id, garment), _geometry_key(prepared.source), _geometry_key(prepared.garment),
           _geometry_key(prepared.skeleton))
    binding = _binding(shared, key, a, added, lambda: steps.bind(prepared, load_from=shared.get("shared_binding")))
    if shared.get("only_bind"):
        return _shared(binding, "garment", steps.binding_inputs(prepared), a), None
    res, rep = steps.onto(prepared, binding, 0)
    for path in [*(prepared.outputs[0] if a.outfit else [prepared.outputs[0]]), *(a.hair_out or [])]:
        added.before_writing(path)
    steps.write(prepared, 0, res)
    label = steps.label(a.target_body[0])
    _reports(job, rep, prepared.inputs, lambda: steps.page(prepared, binding, [(label, prepared.bodies[0], res)]),
             added)
    return rep, steps.failures(rep)


def _binding(shared, key, a, added, make):
    """The binding of ``key``, made by ``make()`` once per worker (and saved, its folders made, where the row asks)."""
    if a.save_binding and key not in shared:  # the binding is made, and saved, in this call
        added.before_writing(a.save_binding)
    return _cached(shared, key, make)


def _shared(binding, kind, inputs, a):
    """The binding as saved-binding bytes, for the Ray engine to hand to the group's other tasks."""
    from .binding_file import dumps

    return dumps(binding, kind, inputs, options=job_options.binding_options(a))


def _reports(job, rep, inputs, page, added):
    """The job's JSON report (a ``report`` column) and its page: where a ``report_html`` column says, and with
    ``--report-html`` beside the output. ``page()`` makes the page; ``added`` (:class:`_Added`) makes the folders."""
    a = job.args
    if a.report:
        from .io.common import write_json

        added.before_writing(a.report)
        write_json(a.report, rep, inputs)
    pages = [p for p in (a.report_html, page_path(_outputs(job)[0]) if job.page else None) if p]
    if pages:
        from .report import write_page

        made = page()
        for path in pages:
            added.before_writing(path)
            write_page(path, made, inputs)


def page_path(output):
    out = Path(output)
    return out.with_name(out.name + ".html")


def _geometry_key(obj):
    """A digest of the geometry an input brings into a binding (positions after units, and the metadata's units)."""
    import numpy as np

    h = hashlib.sha256()
    for name in ("V", "P", "heads", "tails"):
        arr = getattr(obj, name, None)
        if arr is not None:
            h.update(np.ascontiguousarray(arr, np.float64).tobytes())
    return h.hexdigest()


# ---------------------------------------------------------------------------------------------------------------------
# the whole batch (in the parent process)

def select(jobs, shard=None):
    """The jobs a run takes: all, or with ``shard`` (k, n) those whose index is k - 1 modulo n."""
    if shard is None:
        return list(jobs)
    k, n = shard
    return [j for j in jobs if j.index % n == k - 1]


def plan(jobs, workers):
    """Tasks: lists of jobs sharing a binding, in job order; split so that each worker has one when there are fewer
    groups than workers."""
    tasks = _groups(jobs)
    while len(tasks) < workers:
        big = max(range(len(tasks)), key=lambda i: len(tasks[i]), default=None)
        if big is None or len(tasks[big]) < 2:
            break
        g = tasks.pop(big)
        half = (len(g) + 1) // 2
        tasks[big:big] = [g[:half], g[half:]]
    return tasks


def run(job_file, out_dir, *, workers=None, resume=False, shard=None, report_html=False, progress=None,
        engine="local", address=None, allow_outside=False):
    """Run a batch; returns the summary (also written to DIR/summary.json and DIR/index.html).

    ``engine``: 'local' (a process pool of ``workers``) or 'ray' (the tasks on the Ray cluster at ``address``, one
    task per binding group: every node needs dresser installed and the job's files at the same paths).
    ``allow_outside``: rows may write outside DIR (absolute paths as given, relative ones from DIR)."""
    from concurrent.futures import ProcessPoolExecutor, as_completed
    import multiprocessing

    from .jobs.paths import check_writable

    out_dir = Path(out_dir).resolve()
    out_dir.mkdir(parents=True, exist_ok=True)
    for own in ("summary.json", f"{STATE}/job.json"):  # before any work, not when the first job is recorded
        check_writable(out_dir / own)
    t0 = time.perf_counter()
    jobs = read_jobs(job_file, out_dir, allow_outside=allow_outside, report_html=report_html)
    workers = max(1, int(workers or os.cpu_count() or 1))
    chosen = select(jobs, shard)
    records = {}
    todo = []
    for job in chosen:
        if job.error:  # refused: its row is no command, or may not write what it names
            records[job.index] = {"job": job.index, "kind": job.kind or str(job.row.get("kind", "")), "status": "failed",
                                  "error": job.error, "output": str(getattr(job.args, "output", "") or ""),
                                  "qa": None, "seconds": 0.0, "ran": False, "refused": True}
            if progress:
                progress(f"job {job.index + 1}: refused")
            continue
        state = _fresh(out_dir, job) if resume else None
        if state is not None:
            records[job.index] = {k: state[k] for k in ("job", "kind", "status", "error", "output", "qa", "seconds")
                                  if k in state}
            if state.get("page"):
                records[job.index]["page"] = state["page"]
            records[job.index]["ran"] = False
            records[job.index]["skipped"] = "resumed: output and inputs unchanged"
            if progress:
                progress(f"job {job.index + 1}: skipped")
        else:
            todo.append(job)
    tasks = plan(todo, workers)
    summary_path = out_dir / "summary.json"
    overview = _Overview(out_dir, jobs)

    def publish(final=False):
        summary = _summary(jobs, chosen, records, shard, time.perf_counter() - t0)
        from .io.common import write_json

        write_json(summary_path, summary)
        overview.write(summary, final)
        return summary

    publish()
    done = {"n": 0}

    def collect(recs):
        for rec in recs:
            rec["ran"] = True
            records[rec["job"]] = rec
            done["n"] += 1
            if progress:
                progress(f"job {rec['job'] + 1}: {rec['status']}")
        publish()

    if engine == "ray":
        _run_ray(_groups(todo), out_dir, address, collect)
    elif workers == 1 or len(tasks) <= 1:
        for task in tasks:
            collect(run_group(task, out_dir))
    else:
        ctx = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(max_workers=min(workers, len(tasks)), mp_context=ctx) as pool:
            futures = [pool.submit(run_group, task, out_dir) for task in tasks]
            for f in as_completed(futures):
                collect(f.result())
    summary = publish(final=True)
    overview.close()
    return summary


def _groups(jobs):
    """Jobs sharing a binding (the same key), in job order."""
    groups = {}
    for job in jobs:
        groups.setdefault(job.key, []).append(job)
    return list(groups.values())


def _run_ray(tasks, out_dir, address, collect):
    """The tasks on a Ray cluster (Ray imported here only), collected as they finish: one remote task per binding
    group; when the cluster has more CPUs than groups, a group is bound once by a task of its own and its parts apply
    that binding from the object store (saved-binding bytes, checked against the inputs like a file). The state
    files make a resumed run skip what any node finished."""
    from .errors import MissingDependencyError

    try:
        import ray
    except ImportError:
        raise MissingDependencyError("--engine ray needs Ray: pip install 'dresser[ray]'") from None
    if not address:
        raise DresserError("--engine ray needs --address HOST:PORT of a running Ray cluster")
    try:
        ray.init(address=address, logging_level="ERROR", log_to_driver=False, configure_logging=False)
    except Exception as e:  # Ray's own errors (ConnectionError, RuntimeError, ...) say why in their text
        raise DresserError(f"--address {address}: cannot join the Ray cluster: {_one_line(e)}") from None
    try:
        apply_task = ray.remote(num_cpus=1, max_retries=0)(run_group)
        bind_task = ray.remote(num_cpus=1, max_retries=0)(bind_group)
        cpus = max(1, int(ray.cluster_resources().get("CPU", 1)))
        pending = []
        for group in tasks:
            parts = min(len(group), max(1, cpus // max(1, len(tasks))))
            if parts < 2:
                pending.append(apply_task.remote(group, out_dir))
                continue
            # bound once, shared through the object store by every part of the group
            shared = bind_task.remote(group[0], out_dir)
            size = -(-len(group) // parts)
            pending += [apply_task.remote(group[i:i + size], out_dir, shared) for i in range(0, len(group), size)]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            collect(ray.get(done[0]))
    finally:
        ray.shutdown()


def _summary(jobs, chosen, records, shard, seconds):
    rows = [records[j.index] for j in chosen if j.index in records]
    counts = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    return {"jobs": len(jobs), "chosen": len(chosen), "shard": None if shard is None else f"{shard[0]}/{shard[1]}",
            "finished": len(rows), "counts": counts, "ran": sum(1 for r in rows if r.get("ran")),
            "skipped": sum(1 for r in rows if r.get("skipped")), "refused": sum(1 for r in rows if r.get("refused")),
            "seconds": round(seconds, 3),
            "results": sorted(rows, key=lambda r: r["job"])}


class _Overview:
    """DIR/index.html (:func:`_page`), rewritten as jobs finish, with a thumbnail of every job's report page: taken
    once, when the job has finished with a page, in one Chromium for the whole run, and kept in
    DIR/.batch/thumbs/job-NNNNNN.png, which later rewrites and a --resume reuse while it is newer than its page.

    A rewrite holds every thumbnail, so the page grows with the batch: while jobs run it is rewritten only when its
    last rewrite is ten times its writing time old (a big batch spends at most about a tenth of the parent's time on
    it); the final one is always written."""

    def __init__(self, out_dir, jobs):
        self.out_dir = Path(out_dir)
        self.folder = self.out_dir / STATE / "thumbs"
        # the JSON report of a job with a ``report`` column, relative to DIR
        self.reports = {j.index: os.path.relpath(j.args.report, self.out_dir) for j in jobs
                        if j.args is not None and getattr(j.args, "report", None)}
        self.pictures = {}  # job index -> (PNG bytes or None, why there is none)
        self.stills = None  # report.overview.Stills, made at the first job with a page
        self.written, self.took = None, 0.0

    def write(self, summary, final=False):
        from .io.common import write_text

        for rec in summary["results"]:
            self._picture(rec)
        now = time.perf_counter()
        if final or self.written is None or now - self.written >= 10 * self.took:
            note = self.stills.note if self.stills is not None else ""
            write_text(self.out_dir / "index.html", _page(summary, self.out_dir, self.pictures, self.reports, note))
            self.written, self.took = time.perf_counter(), time.perf_counter() - now

    def _picture(self, rec):
        """The thumbnail of a finished job's page: reused from disk where a skipped job's is newer than its page,
        else taken (and kept) now."""
        from .io.common import atomic_path
        from .report.overview import Stills

        job, page = rec["job"], rec.get("page")
        if job in self.pictures or not page or rec["status"] == "failed":
            return
        page, path = self.out_dir / page, self.folder / f"job-{job:06d}.png"
        try:
            if not rec.get("ran") and path.stat().st_mtime_ns >= page.stat().st_mtime_ns:
                self.pictures[job] = (path.read_bytes(), "")
                return
        except OSError:  # no thumbnail kept (or no page): take it
            pass
        if not page.is_file():
            self.pictures[job] = (None, "no picture: its page is missing")
            return
        if self.stills is None:
            self.stills = Stills()
        png = self.stills.take(page)
        self.pictures[job] = (png, self.stills.last_error)
        try:
            if png is None:
                path.unlink(missing_ok=True)
            else:
                path.parent.mkdir(parents=True, exist_ok=True)
                with atomic_path(path) as tmp:
                    Path(tmp).write_bytes(png)
        except OSError:  # the page shows it anyway; a later run takes it again
            pass

    def close(self):
        if self.stills is not None:
            self.stills.close()


def _page(summary, out_dir=None, pictures=None, reports=None, note=""):
    """DIR/index.html (``report.overview``): a card per job (failed and refused ones with their one-line error), with
    its QA headline numbers, links to its output, JSON report and page, and the picture of its page. ``out_dir``:
    DIR, which paths are relative to; ``pictures``: job index -> (PNG bytes or None, why there is none);
    ``reports``: job index -> its JSON report, relative to DIR; ``note``: one line on the pictures."""
    from .report.overview import Card, overview_page

    pictures, reports = pictures or {}, reports or {}
    cards = []
    for r in summary["results"]:
        output = str(r.get("output") or "")
        if out_dir is not None and os.path.isabs(output):
            output = os.path.relpath(output, out_dir)
        done = r["status"] != "failed"  # a failed job's files are taken away again
        png, why = pictures.get(r["job"], (None, ""))
        if r.get("refused"):
            state = "refused: never ran"
        elif r.get("skipped"):
            state = f"skipped ({r['skipped']})"
        else:
            state = f"{r.get('seconds', 0)} s"
        cards.append(Card(name=output or f"row {r['job'] + 1}", kind=str(r.get("kind") or ""), status=r["status"],
                          error=str(r.get("error") or ""), numbers=r.get("qa") or {},
                          detail=f"job {r['job'] + 1}, {state}", output=output if done else "",
                          report=reports.get(r["job"], "") if done else "", page=r.get("page") or "",
                          picture=png, picture_note=why))
    counts = ", ".join(f"{k} {v}" for k, v in sorted(summary["counts"].items())) or "none yet"
    text = (f"{summary['finished']} of {summary['chosen']} jobs finished ({counts}); {summary['ran']} ran, "
            f"{summary['skipped']} skipped; {summary['seconds']} s.",
            "A picture is a still of the job's report page (the source on the left, the result on the right); a job "
            "without a page shows its numbers only.")
    return overview_page("dresser batch", text, cards, note)
