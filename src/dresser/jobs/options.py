"""The options of every job, declared once: the command line's parsers, a batch row's columns, the Python call and
the Blender operator all read this table.

Each :class:`Option` names a job field, how its text is read and checked (:func:`number`: finite, within its range),
its default, whether it names a file the job reads (``role='read'``) or writes (``role='write'``), and whether it
decides the job's binding (``binding=True``: recorded in a saved binding, checked when it is used; jobs that agree on
these share one binding in a batch).
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
from dataclasses import dataclass, field


class UsageError(Exception):
    """A command line (or a batch row's) that argparse refuses: one line, exit status 2 (argparse would print the
    usage, then exit)."""


class Parser(argparse.ArgumentParser):
    """An argparse parser that raises :class:`UsageError` with one line instead of printing the usage and exiting."""

    def error(self, message):
        raise UsageError(f"{message} (dresser {self.prog.split(' ', 1)[1] + ' ' if ' ' in self.prog else ''}--help "
                         "for the options)")


def number(name, *, low=None, high=None, integer=False, strict=False):
    """A reader of a number option's text: finite (an integer with ``integer``), not below ``low`` (above it with
    ``strict``), not above ``high``; its error names the option and says what it needs.

    >>> number("--levels", low=0, high=12, integer=True)("5")
    5
    """
    def parse(text):
        try:
            value = int(text) if integer else float(text)
        except (TypeError, ValueError):
            raise argparse.ArgumentTypeError(f"{text!r} is not {'an integer' if integer else 'a number'}") from None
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


@dataclass(frozen=True)
class Option:
    """One option of a job: ``name`` the job's field, ``flags`` on the command line, ``type`` the reader of its text,
    ``many`` '+' (several values after the flag) or 'append' (the flag repeated), ``role`` 'read' / 'write' for
    files, ``binding`` whether it decides the binding, ``switch`` a flag without a value."""

    name: str
    flags: tuple
    help: str = ""
    type: object = None
    default: object = None
    required: bool = False
    many: str | None = None
    choices: tuple | None = None
    metavar: str | None = None
    role: str | None = None
    binding: bool = False
    switch: bool = False

    def add_to(self, parser):
        kw = {"help": self.help, "dest": self.name}
        if self.switch:
            parser.add_argument(*self.flags, action="store_true", **kw)
            return
        if self.many == "+":
            kw["nargs"] = "+"
        elif self.many == "append":
            kw["action"] = "append"
        for key in ("type", "choices", "metavar"):
            if getattr(self, key) is not None:
                kw[key] = getattr(self, key)
        if self.required:
            kw["required"] = True
        if self.default is not None:
            kw["default"] = self.default
        parser.add_argument(*self.flags, **kw)


UNITS = Option("units", ("--units",), choices=("m", "dm", "cm", "mm", "in"), metavar="U", binding=True,
               help="the units of inputs that declare none (OBJ, PLY, TressFX, .hair, JSON): m, dm, cm, mm or in; "
                    "written to outputs that hold units (USD)")
SAVE_BINDING = Option("save_binding", ("--save-binding",), metavar="B.npz", role="write",
                      help="save the binding (arrays and JSON, no code) for --binding in another run")
BINDING = Option("binding", ("--binding",), metavar="B.npz", role="read", binding=True,
                 help="use a saved binding instead of binding again (its inputs and options must match)")
REPORT = Option("report", ("--report",), metavar="R.json", role="write",
                help="QA report (a pattern with {target} for one per target)")
REPORT_HTML = Option("report_html", ("--report-html",), metavar="R.html", role="write",
                     help="self-contained HTML report with a 3D view (one page for all targets, or a {target} "
                          "pattern)")
ALLOW_IMPERFECT = Option("allow_imperfect", ("--allow-imperfect",), switch=True,
                         help="exit 0 even when the QA finds a guarantee broken (it is still printed)")
OUTPUT = Option("output", ("-o", "--output"), required=True, metavar="OUT", role="write",
                help="output file; with several targets a folder or a pattern with {target}")

HAIR = (
    Option("source_head", ("--source-head",), required=True, metavar="S", role="read", binding=True,
           help="head the hair was authored on"),
    Option("target_head", ("--target-head",), required=True, many="+", metavar="T", role="read",
           help="target heads: the same topology as the source, or another (registered first)"),
    Option("hair", ("--hair",), required=True, metavar="H", role="read", binding=True,
           help="strands (.tfx .hair .obj .usd) or hair cards (mesh)"),
    OUTPUT, UNITS, SAVE_BINDING, BINDING, REPORT, REPORT_HTML,
    Option("head_group", ("--head-group",), metavar="NAME", many="append", binding=True,
           help="OBJ group that is the skin; repeat (or separate by commas) for a skin split over groups (default: "
                "found by itself: seams welded, the piece the hair roots lie on)"),
    Option("target_group", ("--target-group",), metavar="NAME",
           help="skin group of target heads of another topology (default: found by itself, as the source's)"),
    Option("correspondence", ("--correspondence",), many="+", metavar="S_ON_T", role="read",
           help="for targets of another topology: the source head registered onto each (dresser register); without "
                "it they are registered automatically"),
    Option("edge_length", ("--edge-length",), type=number("--edge-length", low=0, strict=True), binding=True,
           help="cage edge length near the head (default: head's mean edge)"),
    Option("levels", ("--levels",), type=number("--levels", low=0, high=12, integer=True), default=5, binding=True,
           help="cage grading: doublings of the spacing (0: uniform)"),
    Option("energy", ("--energy",), choices=("arap", "laplacian", "flipfree"), default="arap",
           help="arap (default); laplacian: one linear solve, a fast preview; flipfree: arap, then untangle every "
                "inverted tet (head constraints give way only where they force an inversion: see "
                "constraint_residual)"),
    Option("iterations", ("--iterations",), type=number("--iterations", low=1, high=100000, integer=True),
           default=20, help="maximum ARAP iterations"),
    Option("tol", ("--tol",), type=number("--tol", low=0), default=1e-4,
           help="stop when the relative energy change is below this"),
    Option("no_repair", ("--no-repair",), switch=True, help="skip root, depth and penetration repair"),
    ALLOW_IMPERFECT,
)

GARMENT = (
    Option("source_body", ("--source-body",), required=True, metavar="SB", role="read", binding=True),
    Option("target_body", ("--target-body",), required=True, many="append", metavar="TB", role="read",
           help="target body; repeat with --target-skeleton for several"),
    Option("source_skeleton", ("--source-skeleton",), required=True, metavar="SS", role="read", binding=True),
    Option("target_skeleton", ("--target-skeleton",), required=True, many="append", metavar="TS", role="read"),
    Option("garment", ("--garment",), required=True, many="+", metavar="G", role="read", binding=True,
           help="garment fitted on the source body (a mesh); several: an outfit, worn together, transferred as one "
                "(each stays in its layer; -o a folder or a pattern with {garment})"),
    Option("output", ("-o", "--output"), required=True, metavar="OUT", role="write",
           help="output file; with several targets a folder or a pattern with {target}; with several garments a "
                "folder or a pattern with {garment} (and {target})"),
    Option("layers", ("--layers",), many="+", metavar="G", binding=True,
           help="an outfit's garments from the inner to the outer layer (their files or file names, as given to "
                "--garment): which lies over which wherever two meet (default: the source's order, region by "
                "region)"),
    Option("under_hair", ("--under-hair",), many="+", metavar="H", role="read",
           help="the hair each target wears (strands or cards, already on it: dresser hair), one per --target-body in "
                "their order: the garment goes over it, and the hair it covers is pressed under it (a hat over hair, "
                "a hood or collar over long hair), written to --hair-out"),
    Option("hair_out", ("--hair-out",), many="+", metavar="H_OUT", role="write",
           help="where the pressed hair goes, one per --under-hair (a format that holds that hair)"),
    Option("rigid", ("--rigid",), choices=("auto", "none"), default="auto", binding=True,
           help="auto (default): stiff pieces (shoes, hats, helmets: compact and bulky) move as a whole, scaled, "
                "bent only where the body forces it; none: every piece is cloth"),
    Option("rigid_group", ("--rigid-group",), metavar="NAME", many="append", binding=True,
           help="OBJ group of the garment whose pieces are rigid; repeat for several"),
    Option("tight", ("--tight",), metavar="FILE", role="read", binding=True,
           help="tight vertices: indices one a line, or a JSON list (an outfit: its garments' vertices one after "
                "another, in --garment order)"),
    Option("tight_group", ("--tight-group",), metavar="NAME", binding=True,
           help="OBJ group of the garment that is tight"),
    Option("body_group", ("--body-group",), metavar="NAME", many="append", binding=True,
           help="OBJ group of the bodies that is the skin; repeat (or separate by commas) for several (default: "
                "found by itself: seams welded, the piece the garment lies on; eyes, teeth, lashes or other clothes "
                "in the body's file are left out)"),
    Option("margin", ("--margin",), type=number("--margin", low=0), binding=True,
           help="minimum distance from the skin, body units (default 0.3 x the body's mean edge length)"),
    Option("iterations", ("--iterations",), type=number("--iterations", low=1, high=100000, integer=True),
           default=25, help="local-global iterations of step 2"),
    UNITS, SAVE_BINDING, BINDING, REPORT, REPORT_HTML, ALLOW_IMPERFECT,
)

REGISTER = (
    Option("source", ("--source",), required=True, metavar="S", role="read"),
    Option("target", ("--target",), required=True, metavar="T", role="read"),
    Option("output", ("-o", "--output"), required=True, metavar="S_ON_T", role="write",
           help="the source head on the target (any mesh format)"),
    Option("landmarks", ("--landmarks",), metavar="L.json", role="read",
           help="pairs [source, target]: vertex index, {triangle, barycentric} or [x, y, z]"),
    Option("source_group", ("--source-group",), metavar="NAME", many="append",
           help="skin group(s) of the source (default: found by itself: seams welded, its head's piece)"),
    Option("target_group", ("--target-group",), metavar="NAME", many="append",
           help="skin group(s) of the target (default: found by itself, as the source's)"),
    UNITS,
    Option("report", ("--report",), metavar="R.json", role="write",
           help="registration report (distances, flipped triangles, time)"),
    Option("allow_imperfect", ("--allow-imperfect",), switch=True,
           help="exit 0 even when the registration fails its own check (it is still printed)"),
)

BATCH = (
    Option("jobs", ("jobs",), metavar="JOBS", role="read",
           help="CSV with a header (or .jsonl): kind, the command's options as columns (source_head, hair, "
                "target_head, output, ...)"),
    Option("output", ("-o", "--output"), required=True, metavar="DIR", role="write",
           help="folder for the outputs, summary.json and index.html; what a row writes is relative to it"),
    Option("workers", ("--workers",), type=number("--workers", low=1, high=1024, integer=True), metavar="N",
           help="worker processes (default: every core)"),
    Option("resume", ("--resume",), switch=True,
           help="skip the jobs whose output exists and whose inputs and options are unchanged"),
    Option("shard", ("--shard",), metavar="K/N", help="run only the K-th of N deterministic shares of the jobs"),
    Option("report_html", ("--report-html",), switch=True, help="a report page beside every output, linked from "
                                                                "index.html"),
    Option("allow_outside", ("--allow-outside",), switch=True,
           help="let rows write outside DIR: the columns that name what a row writes (output, report, report_html, "
                "save_binding) are relative to DIR and, without this, must stay inside it (symlinks followed) or the "
                "row is refused; with it absolute paths are honoured and relative ones may leave DIR"),
    Option("engine", ("--engine",), choices=("local", "ray"), default="local",
           help="local worker processes (default) or an existing Ray cluster (extra [ray])"),
    Option("address", ("--address",), metavar="HOST:PORT", help="the Ray cluster's head (with --engine ray)"),
)

#: the options of each kind of job
JOBS = {"hair": HAIR, "garment": GARMENT, "register": REGISTER, "batch": BATCH}
#: what each command does, as ``dresser --help`` says it
HELP = {"hair": "retarget hair (strands or cards) from a source head onto target heads",
        "garment": "transfer a garment between bodies of the same topology and pose",
        "register": "register a source head onto a target head of another topology (non-rigid ICP); writes the "
                    "source head on the target",
        "batch": "run many hair and garment jobs from a CSV or JSON Lines file (each asset bound once, all cores, "
                 "resumable)"}


def of(kind, role=None, binding=None):
    """The options of a job ``kind``, those of a ``role`` ('read', 'write') or that decide the binding."""
    return tuple(o for o in JOBS[kind] if (role is None or o.role == role)
                 and (binding is None or o.binding == binding))


def names(kind, role=None, binding=None):
    """The field names of :func:`of`."""
    return tuple(o.name for o in of(kind, role, binding))


def add_options(parser, kind):
    """Every option of ``kind`` on an argparse parser (the command line's subcommand, a batch row's parser)."""
    for option in JOBS[kind]:
        if option.flags[0].startswith("-"):
            option.add_to(parser)
        else:  # a positional argument
            parser.add_argument(option.name, metavar=option.metavar, help=option.help)


def add_command(sub, kind, parents=()):
    """The subcommand ``kind`` with its options on the subparsers ``sub``; returns its parser."""
    p = sub.add_parser(kind, parents=list(parents), help=HELP[kind])
    add_options(p, kind)
    return p


def row_parser():
    """The parser of a batch row's command line (``hair ...`` or ``garment ...``): the command line's own options
    and wording."""
    p = Parser(prog="dresser")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    for kind in ("hair", "garment"):
        add_command(sub, kind)
    return p


def check_batch(args):
    """The batch command's settings: (shard (k, n) or None); ValidationError for a shard that is not K/N, an output
    that is a file, an engine and address that do not go together."""
    from ..errors import OutputError, ValidationError

    shard = None
    if args.shard:
        try:
            k, n = (int(x) for x in args.shard.split("/"))
        except ValueError:
            k = n = 0
        if not (n >= 1 and 1 <= k <= n):
            raise ValidationError(f"--shard {args.shard}: expected K/N with 1 <= K <= N, e.g. 2/8")
        shard = (k, n)
    if os.path.exists(args.output) and not os.path.isdir(args.output):
        raise OutputError(f"-o {args.output}: is a file; a batch writes a folder")
    if args.engine == "ray" and not args.address:
        raise ValidationError("--engine ray needs --address HOST:PORT of a running Ray cluster")
    if args.engine != "ray" and args.address:
        raise ValidationError("--address is for --engine ray")
    return shard


def binding_options(job):
    """{name: value} of the options that decide ``job``'s binding and are recorded in a saved binding (the files
    are recorded by their digests instead)."""
    return {o.name: getattr(job, o.name) for o in of(job.kind, binding=True) if o.role is None}


def check_values(job):
    """ValidationError unless every option of ``job`` that has a reader or choices holds a value they accept (a job
    made in Python or by the Blender operator is checked as the command line checks its text); the files it reads
    must be given (its output may be left out: the Blender operator's jobs write no file), files named as text."""
    from ..errors import ValidationError

    for option in JOBS[job.kind]:
        value = getattr(job, option.name)
        flag = option.flags[-1]
        if value is None:
            if option.required and option.role != "write":  # a job with no output computes and writes nothing
                raise ValidationError(f"{flag} is required")
            continue
        values = value if option.many else [value]
        if option.many and not isinstance(value, (list, tuple)):
            raise ValidationError(f"{flag}: expected a list, got {value!r}")
        for v in values:
            if option.switch:
                if not isinstance(v, bool):
                    raise ValidationError(f"{flag}: expected true or false, got {v!r}")
                continue
            if option.type is not None:
                try:
                    option.type(str(v))
                except argparse.ArgumentTypeError as e:
                    raise ValidationError(f"{flag}: {e}") from None
            elif not isinstance(v, (str, os.PathLike)):
                raise ValidationError(f"{flag}: expected a text, got {v!r}")
            if option.choices is not None and v not in option.choices:
                raise ValidationError(f"{flag} {v}: use one of {', '.join(option.choices)}")


class JobFields:
    """What every job class (a frozen dataclass of one kind's options) shares: its values are checked when it is made
    (:func:`check_values`), and it can be made from a parsed command line or batch row."""

    def __post_init__(self):
        check_values(self)

    @classmethod
    def from_args(cls, args):
        """The job of a parsed command line or batch row (an argparse namespace)."""
        return cls(**{f.name: getattr(args, f.name) for f in dataclasses.fields(cls)})


@dataclass
class TransferRun:
    """What a hair or garment job did: per target its result and report (``reports`` by target path), per output
    what its format could not hold (``outputs``: (path, lost, notes)), the report pages written and the time it
    took."""

    job: object
    binding: object
    results: list
    reports: dict
    outputs: list = field(default_factory=list)
    pages: list = field(default_factory=list)
    seconds: float = 0.0
