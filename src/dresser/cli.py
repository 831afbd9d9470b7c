"""The ``dresser`` command line: a thin shell of handlers over :mod:`dresser.jobs`.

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
from .jobs.options import Parser as _Parser, UsageError as _UsageError, number as _number

EXIT_USAGE = 2
EXIT_INTERNAL = 3
EXIT_PIPE = 141  # 128 + SIGPIPE, what a shell reports for a program that died writing to a closed pipe


# ---------------------------------------------------------------------------------------------------------------------
# what the handlers print

def _note(args):
    """What a job says it assumed or scaled: ``dresser: note:`` lines on stderr (none with ``--quiet``)."""
    return None if args.quiet else (lambda line: print(f"dresser: note: {line}", file=sys.stderr))


def _out(args):
    """What a job says it chose: lines on stdout (none with ``--quiet``)."""
    return None if args.quiet else print


def _bars(args):
    """Progress bars on a terminal (none with ``--quiet`` or when stderr is redirected)."""
    from .progress import bar, enabled

    show = enabled(args.quiet)
    return lambda total, desc: bar(total, desc, show)


def _print_lost(out, lost, notes=()):
    """One note per thing the output format could not hold, and the writer's other remarks."""
    for item in lost:
        print(f"dresser: note: {out} cannot hold {item}: left out", file=sys.stderr)
    for item in notes:
        print(f"dresser: note: {out}: {item}", file=sys.stderr)


def _print_run(args, run, summary):
    """A transfer's outputs (what each could not hold, its one-line summary), its pages and its time."""
    if args.quiet:
        return
    for (out, lost, notes), rep in zip(run.outputs, run.reports.values()):
        _print_lost(out, lost, notes)
        print(f"{out}: {summary(rep)}")
    for page in run.pages:
        print(f"report page: {page}")
    print(f"done in {run.seconds:.2f} s")


def _verdict(v):
    """The verdict's lines as the last ones on stderr; its exit status."""
    for line in v.lines:
        _say(line)
    return v.status


# ---------------------------------------------------------------------------------------------------------------------
# the handlers

def _cmd_info(args):
    from . import io
    from .info import describe, format_text
    from .io.common import split_object

    results = []
    for path in args.files:
        # a scene of several objects: each one, named FILE:PATH (what --hair scene.usd:/Root/Groom takes)
        objects = io.objects(path) if split_object(path)[1] is None else None
        if objects is not None and args.kind is not None:
            objects = [o for o in objects if o["kind"] == args.kind]
        names = [f"{path}:{o['path']}" for o in objects] if objects is not None and len(objects) > 1 else [path]
        for name in names:
            d = describe(io.read(name, kind=args.kind))
            d["file"] = str(name)
            results.append(d)
    if args.json:
        print(json.dumps(results[0] if len(results) == 1 else results, indent=1, sort_keys=False))
    else:
        print("\n".join(format_text(d["file"], d) for d in results))
    return 0


def _cmd_convert(args):
    from . import io
    from .jobs.checks import harmonize

    if args.ascii or args.binary:
        fmt = io.format_for(args.output)
        if fmt.name not in ("ply", "tfx"):
            from .errors import UnsupportedError

            raise UnsupportedError(f"{'--ascii' if args.ascii else '--binary'}: {args.output} is {fmt.name.upper()}, "
                                   "which has no ASCII and binary variants (PLY and TressFX have)")
    (obj,), _ = harmonize(args.units, [(args.input, io.read(args.input, kind=args.kind))], _note(args))
    variant = {"ascii": True} if args.ascii else {"ascii": False} if args.binary else {}
    notes = []
    lost = io.write(args.output, obj, inputs=[args.input], on_loss="raise" if args.strict else "report", notes=notes,
                    **variant)
    if not args.quiet:
        _print_lost(args.output, lost, notes)
    return 0


def _cmd_hair(args):
    from .jobs import HairJob, hair, verdict

    run = hair.run(HairJob.from_args(args), note=_note(args), say=_out(args), bar=_bars(args))
    _print_run(args, run, verdict.hair_summary)
    return _verdict(verdict.verdict("hair", run.reports, args.allow_imperfect))


def _cmd_garment(args):
    from .jobs import GarmentJob, garment, verdict

    run = garment.run(GarmentJob.from_args(args), note=_note(args), say=_out(args), bar=_bars(args))
    _print_run(args, run, verdict.garment_summary)
    return _verdict(verdict.verdict("garment", run.reports, args.allow_imperfect))


def _cmd_register(args):
    from .jobs import RegisterJob, register, verdict

    run = register.run(RegisterJob.from_args(args), note=_note(args), bar=_bars(args))
    if not args.quiet:
        _print_lost(args.output, run.lost, run.notes)
        print(f"{args.output}: {verdict.register_summary(run.report, run.seconds)}")
    return _verdict(verdict.verdict("register", {args.output: run.report}, args.allow_imperfect))


def _cmd_render(args):
    from .report.render import render_stills

    render_stills(args.inputs, args.output, size=args.size, view=args.view, mode=args.layout, layers_off=args.hide,
                  layers_on=args.show, color=args.color, result=args.result, xray=args.xray)
    if not args.quiet:
        print(args.output)
    return 0


def _cmd_batch(args):
    from . import batch
    from .jobs.options import check_batch
    from .progress import bar, enabled

    shard = check_batch(args)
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
    from pathlib import Path

    from .demo import check_folder, run_demo

    check_folder(args.output)
    progress = (lambda msg: None) if args.quiet else (lambda msg: print(msg, file=sys.stderr))
    progress(f"dresser demo: retargeting the bundled sample hair into {args.output}/")
    run_demo(args.output, progress=progress)
    print(f"open {Path(args.output).resolve() / 'index.html'}")
    return 0


# ---------------------------------------------------------------------------------------------------------------------
# the parser

def build_parser():
    """The ``dresser`` parser: the tools' own commands, and the jobs' with the options of
    :mod:`dresser.jobs.options`."""
    from .jobs.options import add_command

    p = _Parser(prog="dresser",
                description="Move hair and garments authored on one character onto characters of other shapes.")
    p.add_argument("--version", action="version", version=f"dresser {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks instead of one-line errors")
    p.add_argument("-q", "--quiet", action="store_true", help="print only errors")
    # the same two switches after the command too (dresser info --debug x.obj); SUPPRESS keeps the global value
    common = _Parser(add_help=False)
    common.add_argument("--debug", action="store_true", default=argparse.SUPPRESS,
                        help="show tracebacks, warnings and the debug log instead of one-line errors")
    common.add_argument("-q", "--quiet", action="store_true", default=argparse.SUPPRESS, help="print only errors")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    _info_parser(sub, common)
    _convert_parser(sub, common)
    for kind, func in (("hair", _cmd_hair), ("garment", _cmd_garment), ("register", _cmd_register),
                       ("batch", _cmd_batch)):
        add_command(sub, kind, [common]).set_defaults(func=func)
    _tool_parsers(sub, common)
    return p


def _info_parser(sub, common):
    info = sub.add_parser("info", parents=[common], help="print what a file holds (counts, bounding box, holes, "
                                                          "attributes)")
    info.add_argument("files", nargs="+", metavar="FILE")
    info.add_argument("--json", action="store_true", help="print JSON instead of text")
    info.add_argument("--kind", choices=("mesh", "curves", "skeleton"), help="what to read from a mixed file")
    info.set_defaults(func=_cmd_info)


def _convert_parser(sub, common):
    from .jobs.options import UNITS

    conv = sub.add_parser("convert", parents=[common], help="convert a mesh or curves between formats (by extension)")
    conv.add_argument("input", metavar="IN")
    conv.add_argument("output", metavar="OUT")
    UNITS.add_to(conv)
    conv.add_argument("--kind", choices=("mesh", "curves"), help="what to read from a mixed file")
    enc = conv.add_mutually_exclusive_group()
    enc.add_argument("--ascii", action="store_true", help="ASCII variant (PLY, TressFX)")
    enc.add_argument("--binary", action="store_true", help="binary variant (PLY, TressFX 4)")
    conv.add_argument("--strict", action="store_true",
                      help="fail (and write nothing) if the output format cannot hold everything")
    conv.set_defaults(func=_cmd_convert)


def _tool_parsers(sub, common):
    bla = sub.add_parser("blender-addon", parents=[common], help="build the Blender extension (a .zip to install "
                                                                 "in Blender 4.2+): the add-on and its wheels")
    bla.add_argument("-o", "--output", required=True, metavar="ZIP", help="the extension file (.zip)")
    bla.add_argument("--platform", action="append", metavar="P",
                     help="Blender platform(s) to bundle wheels for (linux-x64, windows-x64, macos-arm64, macos-x64; "
                          "repeat or separate by commas; default: this machine's)")
    bla.add_argument("--wheels", metavar="DIR",
                     help="take the wheels from this folder instead of the package index (offline)")
    bla.set_defaults(func=_cmd_blender_addon)
    _render_parser(sub, common)
    demo = sub.add_parser("demo", parents=[common], help="retarget the bundled sample grooms; write results, QA "
                                                         "reports, index.html")
    demo.add_argument("-o", "--output", default="dresser-demo", metavar="DIR", help="output folder (dresser-demo)")
    demo.set_defaults(func=_cmd_demo)


def _render_parser(sub, common):
    ren = sub.add_parser("render", parents=[common], help="a still picture (PNG) of a report page or of result "
                                                          "files (headless Chromium)")
    ren.add_argument("inputs", nargs="+", metavar="RESULT",
                     help="a report page (.html) written by dresser, or mesh / hair files to show together")
    ren.add_argument("-o", "--output", required=True, metavar="OUT.png")
    ren.add_argument("--view", choices=("front", "side", "back"), default="front")
    ren.add_argument("--layout", choices=("side", "overlay"), help="source and result side by side or overlaid")
    ren.add_argument("--color", metavar="NAME", help="colour by a QA measure of the page: clearance, length, "
                                                     "deviation")
    ren.add_argument("--hide", action="append", default=[], metavar="LAYER", help="layer id to hide (repeat)")
    ren.add_argument("--show", action="append", default=[], metavar="LAYER", help="layer id to show (repeat)")
    ren.add_argument("--result", type=_number("--result", low=0, integer=True), metavar="N",
                     help="which target of a page with several (0-based)")
    ren.add_argument("--xray", action="store_true", help="see-through skin")
    ren.add_argument("--size", default="1280x800", metavar="WxH", help="picture size in pixels (1280x800)")
    ren.set_defaults(func=_cmd_render)


# ---------------------------------------------------------------------------------------------------------------------
# running, and the last word on every error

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
        return _handle(args, debug)


def _handle(args, debug):
    """The command's handler, every error it raises turned into one line and its exit status (or, with ``debug``,
    left to show its traceback)."""
    from .errors import DresserError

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
    down the interpreter's objects one by one (the operating system takes the whole address space back at once;
    docs/design.md, "What is measured"). The exit handlers still run (the factorization child reaped, temporary
    folders removed, Ray's shutdown, logging's flush), then Python's and C's standard streams are flushed and the
    process ends with :func:`main`'s status. With ``--debug`` an exception leaves the usual way, with its traceback.
    Library callers use :func:`main`, which returns."""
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
