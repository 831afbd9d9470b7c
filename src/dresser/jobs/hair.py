"""A hair job: a groom from its source head onto target heads, as every front end runs it.

Data flow::

    HairJob                     the files and options (from argv, a batch row, a Python call, the Blender operator)
    read(job)                   the source head, the groom, the targets
    prepare(job, ...)           one unit and frame, every up-front check, the output paths  -> PreparedHair
    bind(prepared)              bound, or loaded from a saved binding (and saved)            -> HairBinding
    onto(prepared, binding, i)  target i: registered first where its topology differs         -> (result, report)
    write / finish              the outputs, then the JSON reports and the report pages
    run(job)                    all of it for the command line                                -> HairRun

Nothing is written before every target has been computed; the verdict (:mod:`.verdict`) says what the QA found.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar

from . import checks, paths
from .options import JobFields, TransferRun, binding_options
from .verdict import hair_failures


@dataclass(frozen=True)
class HairJob(JobFields):
    """The files and options of one hair job (one source head and groom, one or more target heads); the fields are
    the options of :data:`dresser.jobs.options.HAIR`, with their defaults."""

    kind: ClassVar[str] = "hair"
    source_head: str
    target_head: list
    hair: str
    output: str
    units: str | None = None
    save_binding: str | None = None
    binding: str | None = None
    report: str | None = None
    report_html: str | None = None
    head_group: list | None = None
    target_group: str | None = None
    correspondence: list | None = None
    edge_length: float | None = None
    levels: int = 5
    energy: str = "arap"
    iterations: int = 20
    tol: float = 1e-4
    no_repair: bool = False
    allow_imperfect: bool = False



@dataclass
class PreparedHair:
    """A hair job's inputs read, in one frame and checked: ``targets`` and ``stand_ins`` (the source head already
    registered onto a target of another topology, from ``--correspondence``, or None) per target, ``units`` the
    units report, ``inputs`` every file read (never overwritten), ``outputs`` the output path per target."""

    job: HairJob
    source: object
    hair: object
    targets: list
    stand_ins: list
    units: dict
    inputs: list
    outputs: list


class HairRun(TransferRun):
    """What a hair job did (:class:`~dresser.jobs.options.TransferRun`)."""


def read(job, targets=True):
    """(source head, groom, target heads) read from the job's files (a scene with the head and the groom: its
    groom)."""
    from .. import io

    source = io.read(job.source_head, kind="mesh")
    hair = io.read(job.hair, prefer="curves")
    return source, hair, [io.read(t, kind="mesh") for t in job.target_head] if targets else []


def prepare(job, source, hair, targets, *, note=None, make_folders=False):
    """The job's inputs in one frame, checked as every front end checks them, and its outputs checked:
    :class:`PreparedHair`. ``make_folders``: the outputs' missing folders will be made (a batch)."""
    from ..geometry import same_topology

    other = [same_topology(source, t) is not None for t in targets]
    stand_ins = _correspondences(job, source, targets, other)
    made = [s for s in stand_ins if s is not None]  # correspondences read from files: the same frame too
    objs, units = checks.harmonize(job.units, [(job.hair, hair), (job.source_head, source),
                                               *zip(job.target_head, targets),
                                               *zip([c for c, s in zip(job.correspondence or [], stand_ins)
                                                     if s is not None], made)], note,
                                   infer_from={i: "head" for i in range(1, 2 + len(targets))})
    hair, source, targets = objs[0], objs[1], objs[2:2 + len(targets)]
    moved = iter(objs[2 + len(targets):])
    stand_ins = [None if s is None else next(moved) for s in stand_ins]
    _check_heads(job, source, hair, targets, other)
    inputs = [job.source_head, job.hair, *job.target_head, *(job.correspondence or [])]
    if job.output is None:  # computed, not written (the Blender operator makes objects of the results)
        return PreparedHair(job, source, hair, targets, stand_ins, units, inputs,
                            [None] * len(job.target_head))
    outputs = paths.output_paths(job.output, job.hair, job.target_head)
    paths.check_outputs(outputs, inputs, hair, job.hair, make_folders=make_folders)
    if not make_folders:  # (a batch checks what its rows write itself, and makes their folders as it writes)
        paths.check_reports((job.report, job.report_html), job.target_head, inputs)
        paths.check_binding_paths(job, inputs)
    return PreparedHair(job, source, hair, targets, stand_ins, units, inputs, outputs)


def _check_heads(job, source, hair, targets, other):
    """The heads are solids, the hair sits on the source head, the cage spacing fits the head."""
    import numpy as np

    from ..errors import ValidationError
    from ..geometry.validate import check_near
    from ..model import hair_points

    checks.solids([job.source_head], [source], targets=False)
    checks.solids(job.target_head, targets)
    checks.groups([job.source_head], [source], job.head_group)
    checks.groups([p for p, o in zip(job.target_head, other) if o], [t for t, o in zip(targets, other) if o],
                  job.target_group)
    check_near(hair_points(hair), source.V, str(job.hair), f"the source head {job.source_head}")
    size = float(np.linalg.norm(np.ptp(source.V, axis=0)))
    if job.edge_length is not None and job.edge_length > size / 4:
        raise ValidationError(f"--edge-length {job.edge_length:g}: larger than a quarter of the source head "
                              f"{job.source_head} ({size:.3g} across); the cage needs several cells across the head")


def _correspondences(job, source, targets, other):
    """Per target: None (same topology, or registered later) or the source head already registered onto it
    (``--correspondence``, one file per target in order; it must have the source head's topology)."""
    from .. import io
    from ..errors import ValidationError

    if not job.correspondence:
        return [None] * len(targets)
    if len(job.correspondence) != len(targets):
        raise ValidationError(f"{len(job.correspondence)} --correspondence files for {len(targets)} target heads: "
                              "give one per target, in the same order")
    out = []
    for path, is_other in zip(job.correspondence, other):
        mesh = io.read(path, kind="mesh")
        checks.same_topology(source, [path], [mesh], "head", " (a correspondence is the source head registered onto "
                                                             "a target: dresser register)")
        out.append(mesh if is_other else None)
    return out


def binding_inputs(prepared):
    """The files a hair binding is made from, with what was read from them (see :mod:`dresser.binding_file`)."""
    job = prepared.job
    return {"source_head": (job.source_head, prepared.source), "hair": (job.hair, prepared.hair)}


def bind(prepared, progress=None, load_from=None):
    """The job's binding: made, or loaded from ``--binding`` (or ``load_from``, a saved binding's bytes), saved to
    ``--save-binding``."""
    from ..binding_file import obtain
    from ..hair import bind_hair

    job = prepared.job
    return obtain("hair", binding_inputs(prepared), binding_options(job),
                  lambda: bind_hair(prepared.source, prepared.hair, edge_length=job.edge_length,
                                    head_group=job.head_group, levels=job.levels, progress=progress),
                  load_from=job.binding or load_from, save_to=job.save_binding, protect=prepared.inputs)


def _quiet_bar(total, desc):
    from ..progress import bar

    return bar(total, desc, False)


def onto(prepared, binding, i, *, bar=None, say=None):
    """Retarget onto target ``i``: (:class:`~dresser.hair.HairResult`, its report with the job's files and units,
    ``registration`` and ``target_skin`` where they apply). A target of another topology is registered first (the
    source's skin as the binding chose it, onto the target's, found by itself unless a group is named), then the
    hair follows the registered source head and is checked against the target's own skin. ``bar(total, desc)``: a
    context manager yielding a step callback; ``say(line)``: notes on the target (the skin chosen)."""
    from ..geometry import same_topology

    job, source, target = prepared.job, prepared.source, prepared.targets[i]
    stand_in, name = prepared.stand_ins[i], Path(job.target_head[i]).name
    bar = bar or _quiet_bar
    other = same_topology(source, target) is not None
    reg_report = skin = target_skin = None
    if other:
        from ..geometry.skin import find_skin
        from ..geometry.surface import Surface

        if stand_in is None:
            from ..register import register

            with bar(6, f"registering the source head onto {name}") as step:
                reg = register(source, target, source_group=job.head_group or binding.skin_mask,
                               target_group=job.target_group, progress=step)
            stand_in, reg_report = reg.mesh, reg.report
        if job.target_group is None:
            choice = find_skin(target)
            skin = Surface.from_mesh(target, mask=choice.mask)
            target_skin = {**choice.report(), "summary": choice.summary()}
            if say and target_skin["left_out"]:
                say(target_skin["summary"])
        else:
            skin = Surface.from_mesh(target, group=job.target_group)
    with bar(job.iterations, f"retargeting onto {name}") as step:
        result = binding.apply(stand_in if other else target, energy=job.energy, iterations=job.iterations,
                               tol=job.tol, repair=not job.no_repair, progress=step, target_skin=skin)
    rep = dict(result.report)
    if reg_report is not None:
        rep["registration"] = reg_report
    if target_skin is not None:
        rep["target_skin"] = target_skin
    rep.update(source_head=str(job.source_head), target_head=str(job.target_head[i]), hair=str(job.hair),
               output=str(prepared.outputs[i]), units=prepared.units)
    return result, rep


def write(prepared, i, result):
    """Write target ``i``'s output: (what its format could not hold, the writer's notes)."""
    import dataclasses

    from .. import io

    hair = result.hair
    if dict(hair.metadata) != dict(prepared.hair.metadata):  # a shared binding made from an input with other units
        hair = dataclasses.replace(hair, metadata=prepared.hair.metadata)
    notes = []
    lost = io.write(prepared.outputs[i], hair, inputs=prepared.inputs, notes=notes)
    return lost, notes


def page(prepared, binding, items):
    """The report page of the results ``items`` [(label, target, result)]."""
    from ..report import hair_page

    return hair_page(binding, items, title=f"{Path(prepared.job.hair).name}: hair retarget",
                     target_group=prepared.job.target_group)


def finish(prepared, binding, results, reports):
    """The job's JSON reports and report pages (where it asks for them); returns the pages written."""
    job = prepared.job
    if job.report:
        paths.write_reports(job.report, reports, job.target_head, prepared.inputs)
    if job.report_html:
        return paths.write_pages(job.report_html, lambda items: page(prepared, binding, items), job.target_head,
                                 prepared.targets, results, prepared.inputs)
    return []


def run(job, *, note=None, say=None, bar=None):
    """The whole job as the command line runs it: read, prepare, bind, every target, then (nothing written before
    every target worked) the outputs, reports and pages. ``note(line)``: what was assumed or scaled; ``say(line)``:
    what was chosen (the skin); ``bar(total, desc)``: progress. Returns :class:`HairRun`."""
    from ..deform.factor_process import use_child_processes

    paths.needs_output(job)
    # the cage's factorization in a child started now, beside this process's reading (cholespy holds the
    # interpreter lock while it factors: in a thread it would stop this one)
    use_child_processes(start=True)
    if job.binding:
        from ..binding_file import prefetch

        prefetch(job.binding)  # its cage factored from now on, while the inputs are read and checked
    t0 = time.perf_counter()
    prepared = prepare(job, *read(job), note=note)
    bar = bar or _quiet_bar
    with bar(5, "binding the hair") as step:
        binding = bind(prepared, progress=step)
    skin = binding.params["skin"]
    if say and skin.get("left_out"):  # a head in several pieces: say what was taken as its skin
        say(f"{job.source_head}: {skin['summary']}")
    results, reports = [], {}
    for i, path in enumerate(job.target_head):
        res, rep = onto(prepared, binding, i, bar=bar, say=say and (lambda line, p=path: say(f"{p}: {line}")))
        results.append(res)
        reports[str(path)] = rep
    outputs = [(out, *write(prepared, i, res)) for i, (out, res) in enumerate(zip(prepared.outputs, results))]
    pages = finish(prepared, binding, results, reports)
    return HairRun(job, binding, results, reports, outputs, pages, time.perf_counter() - t0)


def failures(rep):
    """The guarantees a result's QA found broken, in words (see :mod:`.verdict`)."""
    return hair_failures(rep)
