"""The ``dresser`` command line: a thin shell over the library.

This is the only module that prints or maps errors to exit codes: a :class:`~dresser.errors.DresserError`
(or an operating-system error on a file) becomes one line on stderr and exit status 2; ``--debug`` shows
the traceback instead.
"""

from __future__ import annotations

import argparse
import json
import sys
import warnings

from . import __version__

EXIT_USAGE = 2


class _UsageError(Exception):
    """A command line argparse refuses: one line, exit status 2 (argparse would print the usage, then exit)."""


class _Parser(argparse.ArgumentParser):
    def error(self, message):
        raise _UsageError(f"{message} (dresser {self.prog.split(' ', 1)[1] + ' ' if ' ' in self.prog else ''}--help "
                          "for the options)")


def _number(name, *, low=None, high=None, integer=False, strict=False):
    """An argparse type: a finite number (an integer with ``integer``) not below ``low`` (above it with ``strict``)
    and not above ``high``; the error names the option and says what it needs."""
    def parse(text):
        try:
            value = int(text) if integer else float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if integer else 'a number'}") from None
        import math

        bad = not math.isfinite(value) or (low is not None and (value <= low if strict else value < low)) or (
            high is not None and value > high)
        if bad:
            need = []
            if low is not None:
                need.append(f"{'>' if strict else '>='} {low}")
            if high is not None:
                need.append(f"<= {high}")
            raise argparse.ArgumentTypeError(f"needs a finite number {' and '.join(need)}, got {text}")
        return value

    parse.__name__ = name
    return parse


def _cmd_info(args):
    from . import io
    from .info import describe, format_text
    from .io._common import split_object

    results = []
    for path in args.files:
        # a scene of several objects: each one, named FILE:PATH (what --hair scene.usd:/Root/Groom takes)
        objects = io.objects(path) if split_object(path)[1] is None else None
        if objects is not None and args.kind is not None:
            objects = [o for o in objects if o["kind"] == args.kind]
        names = [f"{path}:{o['path']}" for o in objects] if objects is not None and len(objects) > 1 else [path]
        for name in names:
            obj = io.read(name, kind=args.kind)
            d = describe(obj)
            d["file"] = str(name)
            results.append(d)
    if args.json:
        out = results[0] if len(results) == 1 else results
        print(json.dumps(out, indent=1, sort_keys=False))
    else:
        print("\n".join(format_text(d["file"], d) for d in results))
    return 0


def _cmd_convert(args):
    from . import io

    if args.ascii or args.binary:
        fmt = io.format_for(args.output)
        if fmt.name not in ("ply", "tfx"):
            from .errors import UnsupportedError

            raise UnsupportedError(f"{'--ascii' if args.ascii else '--binary'}: {args.output} is {fmt.name.upper()}, "
                                   "which has no ASCII and binary variants (PLY and TressFX have)")
    obj = io.read(args.input, kind=args.kind)
    (obj,), _ = _units(args, [(args.input, obj)])
    options = {}
    if args.ascii:
        options["ascii"] = True
    if args.binary:
        options["ascii"] = False
    notes = []
    lost = io.write(args.output, obj, inputs=[args.input], on_loss="raise" if args.strict else "report", notes=notes,
                    **options)
    if not args.quiet:
        _print_lost(args.output, lost, notes)
    return 0


def _print_lost(out, lost, notes=()):
    """One note per thing the output format could not hold, and the writer's other remarks."""
    for item in lost:
        print(f"dresser: note: {out} cannot hold {item}: left out", file=sys.stderr)
    for item in notes:
        print(f"dresser: note: {out}: {item}", file=sys.stderr)


def _units(args, items):
    """The inputs of a run in one unit and up axis (see :mod:`dresser.units`); ``items`` [(path, object)], the
    asset first. Returns (objects, the units report); says on stderr what was scaled, turned or assumed."""
    from .units import harmonize, parse_units

    given = parse_units(args.units) if getattr(args, "units", None) else None
    objs, info = harmonize([(str(p), o) for p, o in items], given)
    if not args.quiet:
        for note in info["notes"]:
            print(f"dresser: note: {note}", file=sys.stderr)
    return objs, info


def _output_paths(pattern, hair_path, targets):
    """Output path per target: a pattern with {target}, a folder, or (one target) the path itself."""
    from pathlib import Path

    from .errors import OutputError

    from .io._common import split_object

    hair_path = Path(split_object(hair_path)[0])
    out = Path(pattern)
    names = _target_names(targets)
    if "{target}" in pattern:
        paths = [Path(pattern.replace("{target}", n)) for n in names]
    elif out.is_dir() or pattern.endswith(("/", "\\")):
        paths = [out / f"{hair_path.stem}_on_{n}{hair_path.suffix}" for n in names]
    elif len(targets) == 1:
        paths = [out]
    else:
        raise OutputError(f"-o {pattern}: with {len(targets)} target heads, give a folder or a pattern with {{target}}")
    if len(set(paths)) != len(paths):
        raise OutputError(f"-o {pattern}: several targets map to the same output file")
    return paths


def _target_names(targets):
    """A short unique name per target file: its stem, or folder_stem when stems repeat (one folder per body)."""
    from pathlib import Path

    names = [Path(t).stem for t in targets]
    if len(set(names)) != len(names):
        names = [f"{Path(t).parent.name}_{Path(t).stem}" for t in targets]
    return names


def _check_targets(source, paths, meshes, what, hint=""):
    """TopologyError naming the first target file whose topology differs from the source."""
    from .errors import TopologyError
    from .geometry import check_same_topology

    for path, mesh in zip(paths, meshes):
        try:
            check_same_topology(source, mesh, f"source {what}", f"target {what}")
        except TopologyError as e:
            raise TopologyError(f"{path}: {e}{hint}") from None


def _check_outputs(outputs, inputs, obj, obj_path, make_folders=False):
    """Before any work: every output has a known format that holds ``obj``, is not an input, and can be written where
    it goes (its folder exists and may be written into; with ``make_folders``, as a batch makes them when it writes, a
    missing folder is fine where the nearest existing folder above it may be written into)."""
    from . import io
    from .errors import UnsupportedError
    from .io._common import check_output, refuse_overwriting_inputs

    kind = io.kind_of(obj)
    for out in outputs:
        fmt = io.format_for(out)
        if kind not in fmt.kinds:
            raise UnsupportedError(f"{out}: {fmt.name} files hold {' or '.join(fmt.kinds)}, not {kind} "
                                   f"(read from {obj_path})")
        if make_folders:
            refuse_overwriting_inputs(out, inputs)
        else:
            check_output(out, inputs)
        _check_writable(out)


def _check_writable(path):
    """OutputError unless a file can be made at ``path``: the nearest existing folder above it is a folder that this
    process may write into (the folders still missing below it can then be made). The error names that folder."""
    import os

    from .errors import OutputError
    from .io._common import resolve

    folder = resolve(path).parent
    while not os.path.lexists(folder) and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        raise OutputError(f"output folder {folder} is not a folder (writing {path})")
    # access() asks the kernel what the write will meet (permission bits, ACLs, a read-only mount, an immutable
    # folder) without touching the folder; a probe file would change the folder's time and outlive a killed run
    effective = os.access in os.supports_effective_ids
    if not os.access(folder, os.W_OK | os.X_OK, effective_ids=effective):
        why = "read-only file system" if os.statvfs(folder).f_flag & os.ST_RDONLY else "permission denied"
        raise OutputError(f"cannot write into {folder} ({why})")


def _cmd_hair(args):
    import time
    from pathlib import Path

    from . import io
    from .deform.factor_process import use_child_processes

    # the cage's factorization in a child started now, beside this process's reading (cholespy holds the interpreter
    # lock while it factors: in a thread it would stop this one)
    use_child_processes(start=True)
    if args.binding:
        from .binding_file import prefetch

        prefetch(args.binding)  # its cage factored from now on, while the inputs are read and checked

    t0 = time.perf_counter()
    source = io.read(args.source_head, kind="mesh")
    hair = io.read(args.hair, prefer="curves")  # a scene with the head and the groom: the groom
    targets = [io.read(t, kind="mesh") for t in args.target_head]
    hair, source, targets, stand_ins, units, inputs = _hair_inputs(args, source, hair, targets)
    outputs = _output_paths(args.output, args.hair, args.target_head)
    _check_outputs(outputs, inputs, hair, args.hair)
    _check_reports((args.report, args.report_html), args.target_head, inputs)
    _check_binding_paths(args, inputs)
    from .progress import bar, enabled

    show = enabled(args.quiet)
    with bar(5, "binding the hair", show) as step:
        binding = _hair_binding(args, source, hair, inputs, progress=step)
    skin = binding.params["skin"]
    if not args.quiet and skin.get("left_out"):  # a head in several pieces: say what was taken as its skin
        print(f"{args.source_head}: {skin['summary']}")
    from .pipeline import hair_onto, hair_summary

    results, reports = [], {}
    for path, out, t, stand_in in zip(args.target_head, outputs, targets, stand_ins):
        res, rep = hair_onto(binding, source, t, head_group=args.head_group, target_group=args.target_group,
                             stand_in=stand_in, energy=args.energy, iterations=args.iterations, tol=args.tol,
                             repair=not args.no_repair, bar=lambda n, d: bar(n, d, show),
                             say=None if args.quiet else (lambda line, p=path: print(f"{p}: {line}")),
                             name=Path(path).name)
        rep.update(source_head=str(args.source_head), target_head=str(path), hair=str(args.hair), output=str(out),
                   units=units)
        results.append(res)
        reports[str(path)] = rep
    for out, res, rep in zip(outputs, results, reports.values()):  # nothing is written before every target worked
        notes = []
        lost = io.write(out, res.hair, inputs=inputs, notes=notes)
        if not args.quiet:
            _print_lost(out, lost, notes)
            print(f"{out}: {hair_summary(rep)}")
    from .report import hair_page

    _finish(args, reports, args.target_head, targets, results, inputs, t0,
            lambda items: hair_page(binding, items, title=f"{Path(args.hair).name}: hair retarget",
                                    target_group=args.target_group))
    return _hair_qa_status(reports, args.allow_imperfect)


def _hair_inputs(args, source, hair, targets):
    """A hair run's inputs brought into one frame and checked, as ``dresser hair`` and ``dresser batch`` both run
    them: (hair, source, targets, stand-ins per target, units report, input paths)."""
    from .geometry import same_topology

    other = [same_topology(source, t) is not None for t in targets]
    stand_ins = _correspondences(args, source, targets, other)
    made = [s_ for s_ in stand_ins if s_ is not None]  # correspondences read from files: the same frame too
    objs, units = _units(args, [(args.hair, hair), (args.source_head, source), *zip(args.target_head, targets),
                                *zip([c for c, s_ in zip(args.correspondence or [], stand_ins) if s_ is not None],
                                     made)])
    hair, source, targets = objs[0], objs[1], objs[2:2 + len(targets)]
    moved = iter(objs[2 + len(targets):])
    stand_ins = [None if s_ is None else next(moved) for s_ in stand_ins]
    _check_heads(args, source, hair, targets, other)
    inputs = [args.source_head, args.hair, *args.target_head, *(args.correspondence or [])]
    return hair, source, targets, stand_ins, units, inputs


def _hair_binding_inputs(args, source, hair):
    """The files a hair binding is made from, with what was read from them (see :mod:`dresser.binding_file`)."""
    return {"source_head": (args.source_head, source), "hair": (args.hair, hair)}


def _hair_binding(args, source, hair, inputs, progress=None, load_from=None):
    """The run's hair binding: made, or loaded from ``--binding`` (or ``load_from``), saved to ``--save-binding``."""
    from .binding_file import obtain
    from .hair import bind_hair

    return obtain("hair", _hair_binding_inputs(args, source, hair), _binding_options(args, "hair"),
                  lambda: bind_hair(source, hair, edge_length=args.edge_length, head_group=args.head_group,
                                    levels=args.levels, progress=progress),
                  load_from=args.binding or load_from, save_to=args.save_binding, protect=inputs)


#: the options a binding depends on (recorded in a saved binding, checked when it is used)
BINDING_OPTIONS = {"hair": ("edge_length", "head_group", "levels", "units"),
                   "garment": ("tight_group", "margin", "body_group", "units")}


def _check_binding_paths(args, inputs):
    """Before any work: a binding to save can be written, and is not an input; one to use is read only."""
    from .io._common import check_output

    if args.save_binding:
        check_output(args.save_binding, [*inputs, *([args.binding] if args.binding else [])])
        _check_writable(args.save_binding)


def _binding_options(args, kind):
    return {k: getattr(args, k, None) for k in BINDING_OPTIONS[kind]}


def _hair_qa_status(reports, allow_imperfect=False):
    """Exit status of a hair run: 1, with one line per broken guarantee on stderr (see
    :func:`dresser.pipeline.hair_failures`; the outputs are written so the spots can be looked at), else 0."""
    from .pipeline import hair_failures

    broken = [f"dresser: QA failed for {rep['output']}: " + ", ".join(what)
              for rep in reports.values() if (what := hair_failures(rep))]
    return _qa_exit(broken, allow_imperfect)


def _qa_exit(broken, allow_imperfect):
    """The broken guarantees as the last lines on stderr; status 1, or 0 with ``--allow-imperfect`` (then they are
    notes, still printed)."""
    for line in broken:
        _say(line.replace("dresser: QA failed", "dresser: note: QA failed") if allow_imperfect else line)
    return 1 if broken and not allow_imperfect else 0


def _check_solids(paths, meshes, targets=True):
    """Heads and bodies must enclose a volume; targets must not be collapsed: errors name the file."""
    from .geometry.validate import check_not_collapsed, check_solid

    for path, mesh in zip(paths, meshes):
        check_solid(mesh.V, str(path))
        if targets:
            check_not_collapsed(mesh, str(path))


def _check_groups(paths, meshes, group):
    """The skin groups named on the command line exist in each mesh: an error names the file."""
    if not group:
        return
    from .errors import ValidationError
    from .geometry.surface import skin_face_mask

    for path, mesh in zip(paths, meshes):
        try:
            skin_face_mask(mesh, group)
        except ValidationError as e:
            raise ValidationError(f"{path}: {e}") from None


def _check_heads(args, source, hair, targets, other):
    """Before any work: the heads are solids, the hair sits on the source head, the cage spacing fits the head."""
    import numpy as np

    from .errors import ValidationError
    from .geometry.validate import check_near
    from .model import hair_points

    _check_solids([args.source_head], [source], targets=False)
    _check_solids(args.target_head, targets)
    _check_groups([args.source_head], [source], args.head_group)
    _check_groups([p for p, o in zip(args.target_head, other) if o], [t for t, o in zip(targets, other) if o],
                  args.target_group)
    check_near(hair_points(hair), source.V, str(args.hair), f"the source head {args.source_head}")
    size = float(np.linalg.norm(np.ptp(source.V, axis=0)))
    if args.edge_length is not None and args.edge_length > size / 4:
        raise ValidationError(f"--edge-length {args.edge_length:g}: larger than a quarter of the source head "
                              f"{args.source_head} ({size:.3g} across); the cage needs several cells across the head")


def _correspondences(args, source, targets, other):
    """Per target: None (same topology, or registered later) or the source head already registered onto it
    (``--correspondence``, one file per target in order; it must have the source head's topology)."""
    from . import io
    from .errors import ValidationError

    if not args.correspondence:
        return [None] * len(targets)
    if len(args.correspondence) != len(targets):
        raise ValidationError(f"{len(args.correspondence)} --correspondence files for {len(targets)} target heads: "
                              "give one per target, in the same order")
    out = []
    for path, is_other in zip(args.correspondence, other):
        mesh = io.read(path, kind="mesh")
        _check_targets(source, [path], [mesh], "head", " (a correspondence is the source head registered onto a "
                                                       "target: dresser register)")
        out.append(mesh if is_other else None)
    return out


def _check_reports(patterns, targets, inputs):
    """Before any work: report paths (JSON or HTML, maybe {target} patterns) can be written and are no input."""
    from .io._common import check_output

    for pattern in patterns:
        if pattern:
            for out in (_output_paths(pattern, pattern, targets) if "{target}" in pattern else [pattern]):
                check_output(out, inputs)
                _check_writable(out)


def _finish(args, reports, paths, targets, results, inputs, t0, make_page):
    """The end of a transfer command: the JSON reports, the HTML report pages, the total time."""
    import time

    if args.report:
        _write_reports(args.report, reports, paths, inputs)
    if args.report_html:
        _write_pages(args.report_html, make_page, paths, targets, results, inputs, args.quiet)
    if not args.quiet:
        print(f"done in {time.perf_counter() - t0:.2f} s")


def _write_pages(pattern, make_page, paths, targets, results, inputs, quiet):
    """HTML reports: one page per target (a {target} pattern) or one page holding every target."""
    from .report import write_page

    items = list(zip(_target_names(paths), targets, results))
    if "{target}" in pattern:
        outs = _output_paths(pattern, pattern, paths)
        for out, item in zip(outs, items):
            write_page(out, make_page([item]), inputs)
    else:
        outs = [pattern]
        write_page(pattern, make_page(items), inputs)
    if not quiet:
        for out in outs:
            print(f"report page: {out}")


def _cmd_garment(args):
    import time
    from pathlib import Path

    from . import io

    t0 = time.perf_counter()
    if len(args.target_body) != len(args.target_skeleton):
        from .errors import ValidationError

        raise ValidationError(f"{len(args.target_body)} --target-body but {len(args.target_skeleton)} "
                              "--target-skeleton: give them in pairs")
    source = io.read(args.source_body, kind="mesh")
    source_skel = io.read(args.source_skeleton, kind="skeleton")
    garment = io.read(args.garment, kind="mesh")
    bodies = [io.read(b, kind="mesh") for b in args.target_body]
    skels = [io.read(s, kind="skeleton") for s in args.target_skeleton]
    garment, source, source_skel, bodies, skels, units, inputs = _garment_inputs(args, garment, source, source_skel,
                                                                                 bodies, skels)
    outputs = _output_paths(args.output, args.garment, args.target_body)
    _check_outputs(outputs, inputs, garment, args.garment)
    _check_reports((args.report, args.report_html), args.target_body, inputs)
    _check_binding_paths(args, inputs)
    binding = _garment_binding(args, source, source_skel, garment, _read_tight(args, garment), inputs)
    if not args.quiet and binding.body_skin.get("left_out"):
        print(f"{args.source_body}: {binding.body_skin['summary']}")
    from .progress import bar, enabled

    results = []
    with bar(len(bodies), "transferring the garment", enabled(args.quiet)) as step:
        for path, b, s in zip(args.target_body, bodies, skels):
            results.append(binding.apply(b, s, iterations=args.iterations))
            step(Path(path).parent.name or Path(path).stem)
    from .pipeline import garment_summary

    reports = {}
    for path, out, res in zip(args.target_body, outputs, results):
        notes = []
        lost = io.write(out, res.garment, inputs=inputs, notes=notes)
        rep = _garment_report(res, args, path, out, units)
        reports[str(path)] = rep
        if not args.quiet:
            _print_lost(out, lost, notes)
            print(f"{out}: {garment_summary(rep)}")
    from .report import garment_page

    _finish(args, reports, args.target_body, bodies, results, inputs, t0,
            lambda items: garment_page(binding, items, title=f"{Path(args.garment).name}: garment transfer"))
    return _garment_qa_status(reports, args.allow_imperfect)


def _garment_inputs(args, garment, source, source_skel, bodies, skels):
    """A garment run's inputs brought into one frame and checked, as ``dresser garment`` and ``dresser batch`` both
    run them: (garment, source, source skeleton, bodies, skeletons, units report, input paths)."""
    objs, units = _units(args, [(args.garment, garment), (args.source_body, source),
                                (args.source_skeleton, source_skel), *zip(args.target_body, bodies),
                                *zip(args.target_skeleton, skels)])
    garment, source, source_skel = objs[:3]
    bodies, skels = objs[3:3 + len(bodies)], objs[3 + len(bodies):]
    _check_targets(source, args.target_body, bodies, "body")
    _check_groups([args.source_body], [source], args.body_group)
    _check_bodies(args, source, source_skel, garment, bodies, skels)
    inputs = [args.source_body, args.source_skeleton, args.garment, *args.target_body, *args.target_skeleton]
    if args.tight:
        inputs.append(args.tight)
    return garment, source, source_skel, bodies, skels, units, inputs


def _read_tight(args, garment):
    """The ``--tight`` vertices (None without the option), each checked to be a vertex of the garment."""
    from .garment import read_tight

    tight = read_tight(args.tight) if args.tight else None
    if tight is not None and tight and (min(tight) < 0 or max(tight) >= garment.n_vertices):
        from .errors import FormatError

        bad = next(v for v in tight if v < 0 or v >= garment.n_vertices)
        raise FormatError(args.tight, f"tight vertex {bad} is not a vertex of the garment {args.garment} "
                                      f"(0 to {garment.n_vertices - 1})")
    return tight


def _garment_binding_inputs(args, source, source_skel, garment):
    """The files a garment binding is made from, with what was read from them (the tight file: digested only)."""
    return {"source_body": (args.source_body, source), "source_skeleton": (args.source_skeleton, source_skel),
            "garment": (args.garment, garment), **({"tight": (args.tight, None)} if args.tight else {})}


def _garment_binding(args, source, source_skel, garment, tight, inputs, load_from=None):
    """The run's garment binding: made, or loaded from ``--binding`` (or ``load_from``), saved to
    ``--save-binding``."""
    from .binding_file import obtain
    from .garment import bind_garment

    return obtain("garment", _garment_binding_inputs(args, source, source_skel, garment),
                  _binding_options(args, "garment"),
                  lambda: bind_garment(source, source_skel, garment, tight=tight, tight_group=args.tight_group,
                                       margin=args.margin, body_group=args.body_group),
                  load_from=args.binding or load_from, save_to=args.save_binding, protect=inputs)


def _garment_report(res, args, path, out, units):
    """A garment result's report with the run's files and units, as the command line and a batch write it."""
    return dict(res.report, source_body=str(args.source_body), target_body=str(path), garment=str(args.garment),
                output=str(out), units=units)


def _check_bodies(args, source, source_skel, garment, bodies, skels):
    """Before any work: bodies are solids, every target skeleton has the source's bones, the garment is on the
    source body, the margin fits the body."""
    import numpy as np

    from .errors import ValidationError
    from .geometry.validate import check_near, check_same_bones

    _check_solids([args.source_body], [source], targets=False)
    _check_solids(args.target_body, bodies)
    for path, skel in zip(args.target_skeleton, skels):
        check_same_bones(source_skel, skel, f"the source skeleton {args.source_skeleton}", str(path))
    check_near(garment.V, source.V, str(args.garment), f"the source body {args.source_body}")
    _check_groups([args.garment], [garment], args.tight_group)
    size = float(np.linalg.norm(np.ptp(source.V, axis=0)))
    if args.margin is not None and args.margin > size / 10:
        raise ValidationError(f"--margin {args.margin:g}: larger than a tenth of the source body {args.source_body} "
                              f"({size:.3g} across); the margin is a small clearance in the body's units")


def _garment_qa_status(reports, allow_imperfect=False):
    """Exit status of a garment run: 1, with one line per broken guarantee on stderr (see
    :func:`dresser.pipeline.garment_failures`; the outputs are written so the spots can be looked at), else 0."""
    from .pipeline import garment_failures

    broken = [f"dresser: QA failed for {rep['output']}: " + ", ".join(what)
              for rep in reports.values() if (what := garment_failures(rep))]
    return _qa_exit(broken, allow_imperfect)


def _write_reports(pattern, reports, targets, inputs):
    """One JSON (a {target} pattern), or all targets in one file."""
    from .io._common import write_json

    if "{target}" in pattern:
        for out, rep in zip(_output_paths(pattern, pattern, targets), reports.values()):
            write_json(out, rep, inputs)
    else:
        data = next(iter(reports.values())) if len(reports) == 1 else {"targets": reports}
        write_json(pattern, data, inputs)


def _cmd_register(args):
    import time

    from . import io
    from .io._common import check_output, write_json
    from .progress import bar, enabled

    t0 = time.perf_counter()
    source = io.read(args.source, kind="mesh")
    target = io.read(args.target, kind="mesh")
    (source, target), units = _units(args, [(args.source, source), (args.target, target)])
    _check_solids([args.source], [source], targets=False)
    _check_solids([args.target], [target])
    _check_groups([args.source], [source], args.source_group)
    _check_groups([args.target], [target], args.target_group)
    inputs = [args.source, args.target, args.landmarks]
    _check_outputs([args.output], inputs, source, args.source)
    if args.report:
        check_output(args.report, inputs)
    landmarks = None
    if args.landmarks:
        from .register import read_landmarks

        landmarks = read_landmarks(args.landmarks)
    from .register import LandmarkError, register

    try:
        with bar(6, "registering", enabled(args.quiet)) as step:
            reg = register(source, target, source_group=args.source_group, target_group=args.target_group,
                           landmarks=landmarks, progress=step)
    except LandmarkError as e:
        raise LandmarkError(f"{args.landmarks}: {e}") from None
    notes = []
    lost = io.write(args.output, reg.mesh, inputs=inputs, notes=notes)
    rep = dict(reg.report, source=str(args.source), target=str(args.target), output=str(args.output), units=units)
    if args.report:
        write_json(args.report, rep, inputs)
    if not args.quiet:
        _print_lost(args.output, lost, notes)
        d = rep["distance"]
        print(f"{args.output}: {rep['source_vertices']} vertices; distance to the target median "
              f"{100 * d['median_relative']:.3f} % / p95 {100 * d['p95_relative']:.3f} % of its diagonal over "
              f"{rep['overlap_faces']} overlapping faces; flipped triangles {rep['flipped_triangles']}; "
              f"scale {rep['similarity']['scale']:.4g}; {time.perf_counter() - t0:.1f} s")
    broken = [] if rep["check"]["passed"] else [f"dresser: QA failed for {args.output}: " + "; ".join(rep["check"]["failed"])]
    return _qa_exit(broken, args.allow_imperfect)


def _cmd_render(args):
    import re
    import tempfile
    from pathlib import Path

    from .errors import ValidationError
    from .io._common import check_output
    from .render import render_page

    m = re.fullmatch(r"(\d+)x(\d+)", args.size)
    if not m or not (16 <= int(m[1]) <= 8192 and 16 <= int(m[2]) <= 8192):
        raise ValidationError(f"--size {args.size}: expected WIDTHxHEIGHT in pixels, 16 to 8192 each")
    if Path(args.output).suffix.lower() != ".png":
        raise ValidationError(f"-o {args.output}: the picture is a PNG; name it .png")
    check_output(args.output, args.inputs)
    pages = [p for p in args.inputs if Path(p).suffix.lower() in (".html", ".htm")]
    kw = dict(view=args.view, mode=args.layout, layers_off=args.hide, layers_on=args.show, color=args.color,
              result=args.result, xray=args.xray, size=(int(m[1]), int(m[2])))
    if pages:
        if len(args.inputs) > 1:
            raise ValidationError("give one report page, or mesh / hair files, not both")
        if not Path(pages[0]).is_file():
            raise FileNotFoundError(2, "No such file", pages[0])
        render_page(pages[0], args.output, **kw)
    else:
        from .report import files_page, write_page

        page = files_page(args.inputs)
        with tempfile.TemporaryDirectory(prefix="dresser-render-") as tmp:
            path = Path(tmp) / "scene.html"
            write_page(path, page)
            render_page(path, args.output, **kw)
    if not args.quiet:
        print(args.output)
    return 0


def _cmd_batch(args):
    from . import batch
    from .errors import ValidationError
    from .io._common import resolve
    from .progress import bar, enabled

    shard = None
    if args.shard:
        try:
            k, n = (int(x) for x in args.shard.split("/"))
        except ValueError:
            k = n = 0
        if not (n >= 1 and 1 <= k <= n):
            raise ValidationError(f"--shard {args.shard}: expected K/N with 1 <= K <= N, e.g. 2/8")
        shard = (k, n)
    where = resolve(args.output)
    if where.exists() and not where.is_dir():
        from .errors import OutputError

        raise OutputError(f"-o {args.output}: is a file; a batch writes a folder")
    if args.engine == "ray" and not args.address:
        raise ValidationError("--engine ray needs --address HOST:PORT of a running Ray cluster")
    if args.engine != "ray" and args.address:
        raise ValidationError("--address is for --engine ray")
    jobs = batch.read_jobs(args.jobs, args.output)  # the job file is checked before anything is written
    with bar(len(batch.select(jobs, shard)), "batch", enabled(args.quiet)) as step:
        summary = batch.run(args.jobs, args.output, workers=args.workers, resume=args.resume, shard=shard,
                            report_html=args.report_html, progress=step, engine=args.engine, address=args.address,
                            allow_outside=args.allow_outside)
    bad = [r for r in summary["results"] if r["status"] != "ok"]
    if not args.quiet:
        c = summary["counts"]
        print(f"{args.output}/summary.json: {summary['finished']} jobs: {c.get('ok', 0)} ok, {c.get('failed', 0)} "
              f"failed ({summary['refused']} refused), {c.get('qa-failed', 0)} with QA failures; {summary['ran']} ran, "
              f"{summary['skipped']} skipped (resumed); {summary['seconds']:.1f} s")
    for r in bad:
        what = "QA failed" if r["status"] == "qa-failed" else "refused" if r.get("refused") else "failed"
        _say(f"dresser: job {r['job'] + 1} {what}: {r['error']}")
    return 1 if bad else 0


def _cmd_blender_addon(args):
    from .blender.extension import build

    platforms = [p.strip() for item in (args.platform or []) for p in item.split(",") if p.strip()] or None
    wheels = build(args.output, platforms=platforms, wheels_from=args.wheels)
    if not args.quiet:
        print(f"{args.output}: Blender extension with {len(wheels)} wheels ({', '.join(wheels)}); install it in "
              "Blender with Edit > Preferences > Get Extensions > Install from Disk")
    return 0


def _cmd_demo(args):
    from .demo import run_demo

    from .errors import OutputError
    from .io._common import resolve

    out = args.output
    where = resolve(out)
    if where.exists() and not where.is_dir():
        raise OutputError(f"-o {out}: is a file; the demo writes a folder")
    if not where.parent.is_dir():
        raise OutputError(f"-o {out}: its folder {where.parent} does not exist")
    progress = (lambda msg: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr))
    progress(f"dresser demo: retargeting the bundled sample hair into {out}/")
    run_demo(out, progress=progress)
    from pathlib import Path

    print(f"open {Path(out).resolve() / 'index.html'}")
    return 0


def _add_units(parser):
    parser.add_argument("--units", choices=("m", "dm", "cm", "mm", "in"), metavar="U",
                        help="the units of inputs that declare none (OBJ, PLY, TressFX, .hair, JSON): m, dm, cm, mm "
                             "or in; written to outputs that hold units (USD)")


def _add_binding(parser):
    parser.add_argument("--save-binding", metavar="B.npz",
                        help="save the binding (arrays and JSON, no code) for --binding in another run")
    parser.add_argument("--binding", metavar="B.npz",
                        help="use a saved binding instead of binding again (its inputs and options must match)")


def build_parser():
    p = _Parser(
        prog="dresser",
        description="Move hair and garments authored on one character onto characters of other shapes.",
    )
    p.add_argument("--version", action="version", version=f"dresser {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks instead of one-line errors")
    p.add_argument("-q", "--quiet", action="store_true", help="print only errors")
    # the same two switches after the command too (dresser info --debug x.obj); SUPPRESS keeps the global value
    common = _Parser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show tracebacks, warnings and the debug log instead of one-line errors")
    common.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS, help="print only errors")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    info = sub.add_parser("info", parents=[common], help="print what a file holds (counts, bounding box, holes, attributes)")
    info.add_argument("files", nargs="+", metavar="FILE")
    info.add_argument("--json", action="store_true", help="print JSON instead of text")
    info.add_argument("--kind", choices=("mesh", "curves", "skeleton"), help="what to read from a mixed file")
    info.set_defaults(func=_cmd_info)

    conv = sub.add_parser("convert", parents=[common], help="convert a mesh or curves between formats (by extension)")
    conv.add_argument("input", metavar="IN")
    conv.add_argument("output", metavar="OUT")
    _add_units(conv)
    conv.add_argument("--kind", choices=("mesh", "curves"), help="what to read from a mixed file")
    enc = conv.add_mutually_exclusive_group()
    enc.add_argument("--ascii", action="store_true", help="ASCII variant (PLY, TressFX)")
    enc.add_argument("--binary", action="store_true", help="binary variant (PLY, TressFX 4)")
    conv.add_argument("--strict", action="store_true",
                      help="fail (and write nothing) if the output format cannot hold everything")
    conv.set_defaults(func=_cmd_convert)

    hair = sub.add_parser("hair", parents=[common], help="retarget hair (strands or cards) from a source head onto target heads")
    hair.add_argument("--source-head", required=True, metavar="S", help="head the hair was authored on")
    hair.add_argument("--target-head", required=True, nargs="+", metavar="T",
                      help="target heads: the same topology as the source, or another (registered first)")
    hair.add_argument("--hair", required=True, metavar="H", help="strands (.tfx .hair .obj .usd) or hair cards (mesh)")
    hair.add_argument("-o", "--output", required=True, metavar="OUT",
                      help="output file; with several targets a folder or a pattern with {target}")
    _add_units(hair)
    _add_binding(hair)
    hair.add_argument("--report", metavar="R.json", help="QA report (a pattern with {target} for one per target)")
    hair.add_argument("--report-html", metavar="R.html",
                      help="self-contained HTML report with a 3D view (one page for all targets, or a {target} pattern)")
    hair.add_argument("--head-group", metavar="NAME", action="append",
                      help="OBJ group that is the skin; repeat (or separate by commas) for a skin split over groups "
                           "(default: found by itself: seams welded, the piece the hair roots lie on)")
    hair.add_argument("--target-group", metavar="NAME",
                      help="skin group of target heads of another topology (default: found by itself, as the source's)")
    hair.add_argument("--correspondence", nargs="+", metavar="S_ON_T",
                      help="for targets of another topology: the source head registered onto each (dresser register); "
                           "without it they are registered automatically")
    hair.add_argument("--edge-length", type=_number("--edge-length", low=0, strict=True), help="cage edge length near the head (default: head's mean edge)")
    hair.add_argument("--levels", type=_number("--levels", low=0, high=12, integer=True), default=5, help="cage grading: doublings of the spacing (0: uniform)")
    hair.add_argument("--energy", choices=("arap", "laplacian", "flipfree"), default="arap",
                      help="arap (default); laplacian: one linear solve, a fast preview; flipfree: arap, then "
                           "untangle every inverted tet (head constraints give way only where they force an "
                           "inversion: see constraint_residual)")
    hair.add_argument("--iterations", type=_number("--iterations", low=1, high=100000, integer=True), default=20, help="maximum ARAP iterations")
    hair.add_argument("--tol", type=_number("--tol", low=0), default=1e-4, help="stop when the relative energy change is below this")
    hair.add_argument("--no-repair", action="store_true", help="skip root, depth and penetration repair")
    hair.add_argument("--allow-imperfect", action="store_true",
                      help="exit 0 even when the QA finds a guarantee broken (it is still printed)")
    hair.set_defaults(func=_cmd_hair)

    gar = sub.add_parser("garment", parents=[common], help="transfer a garment between bodies of the same topology and pose")
    gar.add_argument("--source-body", required=True, metavar="SB")
    gar.add_argument("--target-body", required=True, action="append", metavar="TB",
                     help="target body; repeat with --target-skeleton for several")
    gar.add_argument("--source-skeleton", required=True, metavar="SS")
    gar.add_argument("--target-skeleton", required=True, action="append", metavar="TS")
    gar.add_argument("--garment", required=True, metavar="G", help="garment fitted on the source body (a mesh)")
    gar.add_argument("-o", "--output", required=True, metavar="OUT",
                     help="output file; with several targets a folder or a pattern with {target}")
    gar.add_argument("--tight", metavar="FILE", help="tight vertices: indices one a line, or a JSON list")
    gar.add_argument("--tight-group", metavar="NAME", help="OBJ group of the garment that is tight")
    gar.add_argument("--body-group", metavar="NAME", action="append",
                     help="OBJ group of the bodies that is the skin; repeat (or separate by commas) for several "
                          "(default: found by itself: seams welded, the piece the garment lies on; eyes, teeth, "
                          "lashes or other clothes in the body's file are left out)")
    gar.add_argument("--margin", type=_number("--margin", low=0), help="minimum distance from the skin, body units "
                                                  "(default 0.3 x the body's mean edge length)")
    gar.add_argument("--iterations", type=_number("--iterations", low=1, high=100000, integer=True), default=25, help="local-global iterations of step 2")
    _add_units(gar)
    _add_binding(gar)
    gar.add_argument("--report", metavar="R.json", help="QA report (a pattern with {target} for one per target)")
    gar.add_argument("--report-html", metavar="R.html",
                     help="self-contained HTML report with a 3D view (one page for all targets, or a {target} pattern)")
    gar.add_argument("--allow-imperfect", action="store_true",
                     help="exit 0 even when the QA finds a guarantee broken (it is still printed)")
    gar.set_defaults(func=_cmd_garment)

    reg = sub.add_parser("register", parents=[common], help="register a source head onto a target head of another topology "
                                          "(non-rigid ICP); writes the source head on the target")
    reg.add_argument("--source", required=True, metavar="S")
    reg.add_argument("--target", required=True, metavar="T")
    reg.add_argument("-o", "--output", required=True, metavar="S_ON_T", help="the source head on the target (any mesh format)")
    reg.add_argument("--landmarks", metavar="L.json", help="pairs [source, target]: vertex index, "
                                                           "{triangle, barycentric} or [x, y, z]")
    reg.add_argument("--source-group", metavar="NAME", action="append",
                     help="skin group(s) of the source (default: its largest connected piece)")
    reg.add_argument("--target-group", metavar="NAME", action="append",
                     help="skin group(s) of the target (default: its largest connected piece)")
    _add_units(reg)
    reg.add_argument("--report", metavar="R.json", help="registration report (distances, flipped triangles, time)")
    reg.add_argument("--allow-imperfect", action="store_true",
                     help="exit 0 even when the registration fails its own check (it is still printed)")
    reg.set_defaults(func=_cmd_register)

    bat = sub.add_parser("batch", parents=[common], help="run many hair and garment jobs from a CSV or JSON Lines file "
                                                       "(each asset bound once, all cores, resumable)")
    bat.add_argument("jobs", metavar="JOBS", help="CSV with a header (or .jsonl): kind, the command's options as "
                                                  "columns (source_head, hair, target_head, output, ...)")
    bat.add_argument("-o", "--output", required=True, metavar="DIR", help="folder for the outputs, summary.json and "
                                                                         "index.html; what a row writes is relative "
                                                                         "to it")
    bat.add_argument("--workers", type=_number("--workers", low=1, high=1024, integer=True), metavar="N",
                     help="worker processes (default: every core)")
    bat.add_argument("--resume", action="store_true",
                     help="skip the jobs whose output exists and whose inputs and options are unchanged")
    bat.add_argument("--shard", metavar="K/N", help="run only the K-th of N deterministic shares of the jobs")
    bat.add_argument("--report-html", action="store_true", help="a report page beside every output, linked from "
                                                                "index.html")
    bat.add_argument("--allow-outside", action="store_true",
                     help="let rows write outside DIR: the columns that name what a row writes (output, report, "
                          "report_html, save_binding) are relative to DIR and, without this, must stay inside it "
                          "(symlinks followed) or the row is refused; with it absolute paths are honoured and relative "
                          "ones may leave DIR")
    bat.add_argument("--engine", choices=("local", "ray"), default="local",
                     help="local worker processes (default) or an existing Ray cluster (extra [ray])")
    bat.add_argument("--address", metavar="HOST:PORT", help="the Ray cluster's head (with --engine ray)")
    bat.set_defaults(func=_cmd_batch)

    bla = sub.add_parser("blender-addon", parents=[common], help="build the Blender extension (a .zip to install "
                                                                 "in Blender 4.2+): the add-on and its wheels")
    bla.add_argument("-o", "--output", required=True, metavar="ZIP", help="the extension file (.zip)")
    bla.add_argument("--platform", action="append", metavar="P",
                     help="Blender platform(s) to bundle wheels for (linux-x64, windows-x64, macos-arm64, macos-x64; "
                          "repeat or separate by commas; default: this machine's)")
    bla.add_argument("--wheels", metavar="DIR",
                     help="take the wheels from this folder instead of the package index (offline)")
    bla.set_defaults(func=_cmd_blender_addon)

    ren = sub.add_parser("render", parents=[common], help="a still picture (PNG) of a report page or of result files (headless Chromium)")
    ren.add_argument("inputs", nargs="+", metavar="RESULT",
                     help="a report page (.html) written by dresser, or mesh / hair files to show together")
    ren.add_argument("-o", "--output", required=True, metavar="OUT.png")
    ren.add_argument("--view", choices=("front", "side", "back"), default="front")
    ren.add_argument("--layout", choices=("side", "overlay"), help="source and result side by side or overlaid")
    ren.add_argument("--color", metavar="NAME", help="colour by a QA measure of the page: clearance, length, deviation")
    ren.add_argument("--hide", action="append", default=[], metavar="LAYER", help="layer id to hide (repeat)")
    ren.add_argument("--show", action="append", default=[], metavar="LAYER", help="layer id to show (repeat)")
    ren.add_argument("--result", type=_number("--result", low=0, integer=True), metavar="N", help="which target of a page with several (0-based)")
    ren.add_argument("--xray", action="store_true", help="see-through skin")
    ren.add_argument("--size", default="1280x800", metavar="WxH", help="picture size in pixels (1280x800)")
    ren.set_defaults(func=_cmd_render)

    demo = sub.add_parser("demo", parents=[common], help="retarget the bundled sample grooms; write results, QA reports, index.html")
    demo.add_argument("-o", "--output", default="dresser-demo", metavar="DIR", help="output folder (dresser-demo)")
    demo.set_defaults(func=_cmd_demo)
    return p


def main(argv=None):
    """Run the command line; returns the exit status.

    0 success; 1 the work ran but its own QA found a guarantee broken; 2 bad input (a ``DresserError`` or a file
    that cannot be opened), one line on stderr; 3 an internal error (a bug: one line naming the exception, the
    traceback with ``--debug``); 130 interrupted; 141 the reader of our output went away (``dresser info | head``),
    quietly. Without ``--debug`` no Python warning reaches the terminal (numpy's and scipy's included); with it,
    tracebacks, warnings and the debug log (USD's own diagnostics) are shown.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except _UsageError as e:
        _say(f"dresser: error: {_one_line(str(e))}")
        return EXIT_USAGE
    except SystemExit as e:  # --help, --version
        return e.code if isinstance(e.code, int) else 0
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    from .errors import DresserError
    from .parallel import small_pages

    small_pages()

    debug = bool(getattr(args, "debug", False))
    if debug:
        import logging

        logging.basicConfig(level=logging.WARNING, format="dresser: %(name)s: %(message)s")
        logging.getLogger("dresser").setLevel(logging.DEBUG)
    with warnings.catch_warnings():
        if not debug:
            warnings.simplefilter("ignore")
        try:
            return args.func(args)
        except BrokenPipeError:
            return _pipe_closed()
        except DresserError as e:
            if debug:
                raise
            _say(f"dresser: error: {_one_line(str(e))}")
            return EXIT_USAGE
        except OSError as e:
            if debug:
                raise
            where = f"{e.filename}: " if getattr(e, "filename", None) else ""
            _say(f"dresser: error: {where}{_one_line(str(e.strerror or e))}")
            return EXIT_USAGE
        except KeyboardInterrupt:
            _say("dresser: interrupted")
            return 130
        except Exception as e:  # noqa: BLE001 - the last word: a bug becomes one line, never a traceback
            if debug:
                raise
            text = _one_line(_message(e))
            _say(f"dresser: internal error: {type(e).__name__}: {text[:300]} (run with --debug for the details)")
            return EXIT_INTERNAL


def run():
    """The ``dresser`` command (console script and ``python -m dresser``): :func:`main`, then leave without tearing
    down the interpreter's objects one by one.

    After the outputs are written, that teardown is all that is left: a production-size retarget holds ~1 GB in
    arrays, and freeing them object by object took 0.11-0.14 s between :func:`main` returning and the process ending,
    against 0.02 s through ``os._exit``, where the operating system takes the whole address space back at once
    (the 100k benchmark groom; alternating runs: 0.06-0.13 s less of a 1.7-3.3 s run). The exit handlers still run
    (the factorization child reaped, temporary folders removed, Ray's shutdown, logging's flush), then Python's and
    C's standard streams are flushed and the process ends with :func:`main`'s status. With ``--debug`` an exception
    leaves the usual way, with its traceback. Library callers use :func:`main`, which returns."""
    code = main()
    _leave(code)


def _leave(code):
    import atexit
    import os

    run_handlers = getattr(atexit, "_run_exitfuncs", None)
    if run_handlers is None:  # not CPython: the ordinary exit
        sys.exit(code)
    run_handlers()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a reader gone (the pipe is pointed at /dev/null by then) or a closed stream
            pass
    try:  # what compiled libraries printed through C's stdio (an ordinary exit flushes it, os._exit does not)
        import ctypes

        ctypes.CDLL(None).fflush(None)
    except (OSError, AttributeError, TypeError):
        pass
    os._exit(code if isinstance(code, int) else 1)


EXIT_INTERNAL = 3
EXIT_PIPE = 141  # 128 + SIGPIPE, what a shell reports for a program that died writing to a closed pipe


def _pipe_closed():
    """The process reading our output went away: stop quietly. stdout is pointed at /dev/null so that the
    interpreter's final flush does not complain about the closed pipe."""
    import os

    try:
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        os.close(devnull)
    except (OSError, ValueError):
        pass
    return EXIT_PIPE


def _say(line):
    """One line on stderr; a closed stderr is not worth a traceback either."""
    try:
        print(line, file=sys.stderr)
    except (OSError, ValueError):
        pass


def _message(exc):
    try:
        return str(exc)
    except Exception:  # noqa: BLE001 - a message that cannot be made is still an answer
        return ""


def _one_line(text):
    return " ".join(text.split())


if __name__ == "__main__":  # pragma: no cover
    run()
