"""The ``dresser`` command line: a thin shell over the library.

This is the only module that prints or maps errors to exit codes: a :class:`~dresser.errors.DresserError`
(or an operating-system error on a file) becomes one line on stderr and exit status 2; ``--debug`` shows
the traceback instead.
"""

from __future__ import annotations

import argparse
import json
import sys

from . import __version__

EXIT_USAGE = 2


def _cmd_info(args):
    from . import io
    from .info import describe, format_text

    results = []
    for path in args.files:
        obj = io.read(path, kind=args.kind)
        d = describe(obj)
        d["file"] = str(path)
        results.append(d)
    if args.json:
        out = results[0] if len(results) == 1 else results
        print(json.dumps(out, indent=1, sort_keys=False))
    else:
        print("\n".join(format_text(d["file"], d) for d in results))
    return 0


def _cmd_convert(args):
    from . import io

    obj = io.read(args.input, kind=args.kind)
    options = {}
    if args.ascii:
        options["ascii"] = True
    if args.binary:
        options["ascii"] = False
    lost = io.write(args.output, obj, inputs=[args.input], on_loss="raise" if args.strict else "report", **options)
    if not args.quiet:
        for item in lost:
            print(f"dresser: note: {args.output} cannot hold {item}: left out", file=sys.stderr)
    return 0


def build_parser():
    p = argparse.ArgumentParser(
        prog="dresser",
        description="Move hair and garments authored on one character onto characters of other shapes.",
    )
    p.add_argument("--version", action="version", version=f"dresser {__version__}")
    p.add_argument("--debug", action="store_true", help="show tracebacks instead of one-line errors")
    p.add_argument("-q", "--quiet", action="store_true", help="print only errors")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")

    info = sub.add_parser("info", help="print what a file holds (counts, bounding box, holes, attributes)")
    info.add_argument("files", nargs="+", metavar="FILE")
    info.add_argument("--json", action="store_true", help="print JSON instead of text")
    info.add_argument("--kind", choices=("mesh", "curves", "skeleton"), help="what to read from a mixed file")
    info.set_defaults(func=_cmd_info)

    conv = sub.add_parser("convert", help="convert a mesh or curves between formats (by extension)")
    conv.add_argument("input", metavar="IN")
    conv.add_argument("output", metavar="OUT")
    conv.add_argument("--kind", choices=("mesh", "curves"), help="what to read from a mixed file")
    enc = conv.add_mutually_exclusive_group()
    enc.add_argument("--ascii", action="store_true", help="ASCII variant (PLY, TressFX)")
    enc.add_argument("--binary", action="store_true", help="binary variant (PLY, TressFX 4)")
    conv.add_argument("--strict", action="store_true",
                      help="fail (and write nothing) if the output format cannot hold everything")
    conv.set_defaults(func=_cmd_convert)
    return p


def main(argv=None):
    """Run the command line; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return EXIT_USAGE
    from .errors import DresserError

    try:
        return args.func(args)
    except DresserError as e:
        if args.debug:
            raise
        print(f"dresser: error: {_one_line(str(e))}", file=sys.stderr)
        return EXIT_USAGE
    except OSError as e:
        if args.debug:
            raise
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        print(f"dresser: error: {where}{e.strerror or e}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("dresser: interrupted", file=sys.stderr)
        return 130


def _one_line(text):
    return " ".join(text.split())


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
