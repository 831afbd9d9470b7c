"""A garment job: a garment from its source body onto target bodies of the same topology and bones, as every front
end runs it.

Data flow::

    GarmentJob                  the files and options (from argv, a batch row, a Python call, the Blender operator)
    read(job)                   the source body and skeleton, the garment, the target bodies and skeletons
    prepare(job, ...)           one unit and frame, every up-front check, the output paths  -> PreparedGarment
    bind(prepared)              bound, or loaded from a saved binding (and saved)            -> GarmentBinding
    onto(prepared, binding, i)  body i                                                       -> (result, report)
    write / finish              the outputs, then the JSON reports and the report pages
    run(job)                    all of it for the command line                               -> GarmentRun
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import ClassVar

from . import checks, paths
from .options import JobFields, TransferRun, binding_options
from .verdict import garment_failures


@dataclass(frozen=True)
class GarmentJob(JobFields):
    """The files and options of one garment job (one source body, skeleton and garment; one or more target bodies,
    each with its skeleton); the fields are the options of :data:`dresser.jobs.options.GARMENT`."""

    kind: ClassVar[str] = "garment"
    source_body: str
    target_body: list
    source_skeleton: str
    target_skeleton: list
    garment: list
    output: str
    layers: list | None = None
    under_hair: list | None = None
    hair_out: list | None = None
    rigid: str = "auto"
    rigid_group: list | None = None
    tight: str | None = None
    tight_group: str | None = None
    body_group: list | None = None
    margin: float | None = None
    iterations: int = 25
    units: str | None = None
    save_binding: str | None = None
    binding: str | None = None
    report: str | None = None
    report_html: str | None = None
    allow_imperfect: bool = False

    def __post_init__(self):
        if isinstance(self.garment, (str, Path)):  # one garment, named as text
            object.__setattr__(self, "garment", [self.garment])
        super().__post_init__()

    @property
    def outfit(self):
        """Several garments worn together."""
        return len(self.garment) > 1



@dataclass
class PreparedGarment:
    """A garment job's inputs read, in one frame and checked (``bodies`` and ``skeletons`` per target), ``tight`` the
    tight vertices (or None), ``units`` the units report, ``inputs`` every file read, ``outputs`` per target: its
    output file, or for an outfit a tuple of one per garment. ``garment`` is the garment, or the outfit's garments
    joined into one mesh (``garments`` each of them, ``layers`` their order as positions)."""

    job: GarmentJob
    garment: object
    source: object
    skeleton: object
    bodies: list
    skeletons: list
    tight: list | None
    units: dict
    inputs: list
    outputs: list
    garments: list = field(default_factory=list)
    layers: list | None = None
    owner: object = None  # (k,) the garment of every vertex of ``garment`` (an outfit)
    hairs: list | None = None  # per target the hair it wears (--under-hair), in the job's frame


class GarmentRun(TransferRun):
    """What a garment job did (:class:`~dresser.jobs.options.TransferRun`)."""


def read(job, targets=True):
    """(source body, source skeleton, garments [one mesh per --garment], target bodies, target skeletons) read from
    the job's files."""
    from .. import io
    from ..errors import ValidationError

    if len(job.target_body) != len(job.target_skeleton):
        raise ValidationError(f"{len(job.target_body)} --target-body but {len(job.target_skeleton)} "
                              "--target-skeleton: give them in pairs")
    source = io.read(job.source_body, kind="mesh")
    skeleton = io.read(job.source_skeleton, kind="skeleton")
    garment = [io.read(g, kind="mesh") for g in job.garment]
    if not targets:
        return source, skeleton, garment, [], []
    return (source, skeleton, garment, [io.read(b, kind="mesh") for b in job.target_body],
            [io.read(s, kind="skeleton") for s in job.target_skeleton])


def prepare(job, source, skeleton, garment, bodies, skeletons, *, hairs=None, note=None, make_folders=False):
    """The job's inputs in one frame, checked as every front end checks them, its tight vertices read, and its
    outputs checked: :class:`PreparedGarment`. ``garment``: one mesh per ``--garment`` (or the one mesh); ``hairs``:
    what ``--under-hair`` names, read here when not given."""
    from ..errors import ValidationError
    from ..garment.outfit import join

    garments = list(garment) if isinstance(garment, (list, tuple)) else [garment]
    if len(garments) != len(job.garment):
        raise ValidationError(f"{len(garments)} garment meshes for {len(job.garment)} --garment")
    hairs = _read_hairs(job, bodies, hairs)
    n = len(garments)
    objs, units = checks.harmonize(job.units, [*zip(job.garment, garments), (job.source_body, source),
                                               (job.source_skeleton, skeleton), *zip(job.target_body, bodies),
                                               *zip(job.target_skeleton, skeletons),
                                               *zip(job.under_hair or [], hairs or [])], note,
                                   infer_from={i: "body" for i in (n, *range(n + 2, n + 2 + len(bodies)))})
    garments, (source, skeleton) = objs[:n], objs[n:n + 2]
    m = n + 2 + len(bodies)
    bodies, skeletons, hairs = objs[n + 2:m], objs[m:m + len(bodies)], (objs[m + len(bodies):] if hairs else None)
    checks.same_topology(source, job.target_body, bodies, "body")
    checks.groups([job.source_body], [source], job.body_group)
    layers = _layers(job)
    for path, g in zip(job.garment, garments):
        _check_bodies(job, source, skeleton, g, bodies, skeletons, path)
    checks.distinct_inputs(job.garment, "--garment")
    garment, owner = join(garments)
    _check_groups(job, garments)
    inputs = [job.source_body, job.source_skeleton, *job.garment, *job.target_body, *job.target_skeleton,
              *(job.under_hair or [])]
    _check_hairs(job, hairs, bodies)
    if job.tight:
        inputs.append(job.tight)
    tight = _tight(job, garment)
    if job.output is None:  # computed, not written (the Blender operator makes objects of the results)
        return PreparedGarment(job, garment, source, skeleton, bodies, skeletons, tight, units, inputs,
                               [None] * len(job.target_body), garments, layers, owner, hairs)
    if job.outfit:
        outputs = paths.outfit_paths(job.output, job.garment, job.target_body)
        for g, path, outs in zip(garments, job.garment, zip(*outputs)):
            paths.check_outputs(list(outs), inputs, g, path, make_folders=make_folders)
    else:
        outputs = paths.output_paths(job.output, job.garment[0], job.target_body)
        paths.check_outputs(outputs, inputs, garment, job.garment[0], make_folders=make_folders)
    for out, hair, path in zip(job.hair_out or [], hairs or [], job.under_hair or []):
        paths.check_outputs([out], inputs, hair, path, make_folders=make_folders)
    _distinct_outputs(job, outputs)
    if not make_folders:  # (a batch checks what its rows write itself, and makes their folders as it writes)
        paths.check_reports((job.report, job.report_html), job.target_body, inputs)
        paths.check_binding_paths(job, inputs)
    return PreparedGarment(job, garment, source, skeleton, bodies, skeletons, tight, units, inputs, outputs,
                           garments, layers, owner, hairs)


def _read_hairs(job, bodies, hairs):
    """The hair ``--under-hair`` names (one per target body, with a ``--hair-out`` each), read unless given."""
    from ..errors import ValidationError

    if not job.under_hair:
        if job.hair_out:
            raise ValidationError("--hair-out is where --under-hair's pressed hair goes: give --under-hair too")
        return None
    if len(job.under_hair) != len(job.target_body):
        raise ValidationError(f"{len(job.under_hair)} --under-hair for {len(job.target_body)} --target-body: give "
                              "the hair each target body wears, in their order")
    if not job.hair_out or len(job.hair_out) != len(job.under_hair):
        raise ValidationError(f"{len(job.hair_out or [])} --hair-out for {len(job.under_hair)} --under-hair: name "
                              "where each pressed hair goes")
    if hairs is None:
        from .. import io

        hairs = [io.read(h, prefer="curves") for h in job.under_hair]
    if len(hairs) != len(job.under_hair):
        raise ValidationError(f"{len(hairs)} hairs for {len(job.under_hair)} --under-hair")
    return list(hairs)


def _check_hairs(job, hairs, bodies):
    """Each hair is hair (curves or a card mesh) and lies on its target body."""
    if not hairs:
        return
    from ..errors import ValidationError
    from ..geometry.validate import check_near
    from ..model import Curves, Mesh, hair_points

    for path, hair, body, body_path in zip(job.under_hair, hairs, bodies, job.target_body):
        if not isinstance(hair, (Curves, Mesh)):
            raise ValidationError(f"{path}: --under-hair needs hair (strands or cards), got {type(hair).__name__}")
        check_near(hair_points(hair), body.V, str(path), f"the target body {body_path}")


def _distinct_outputs(job, outputs):
    """No two outputs of the job are one file (a garment's and a pressed hair's)."""
    from ..errors import OutputError

    seen = {}
    for out in [o for row in outputs for o in (row if isinstance(row, tuple) else (row,))] + list(job.hair_out or []):
        key = str(Path(str(out)).resolve())
        if key in seen:
            raise OutputError(f"{out}: written twice by this run (as {seen[key]} and again)")
        seen[key] = str(out)


def _layers(job):
    """``--layers`` as positions among the job's garments (each named by its file as given, or its file name or
    stem), or None."""
    from ..errors import ValidationError

    if job.layers is None:
        return None
    if not job.outfit:
        raise ValidationError("--layers is for several garments worn together (--garment A B ...)")
    order = []
    for name in job.layers:
        hits = [i for i, g in enumerate(job.garment)
                if str(name) in (str(g), Path(str(g)).name, Path(str(g)).stem)]
        if len(hits) != 1:
            raise ValidationError(f"--layers {name}: {'names no' if not hits else 'names more than one'} garment of "
                                  f"--garment ({', '.join(Path(str(g)).name for g in job.garment)})")
        if hits[0] in order:
            raise ValidationError(f"--layers {name}: given twice")
        order.append(hits[0])
    return order


def _check_groups(job, garments):
    """--tight-group and --rigid-group name groups of some garment of the job."""
    if not job.outfit:
        checks.groups([job.garment[0]], garments, job.tight_group)
    for option, names in (("--tight-group", [job.tight_group] if job.tight_group and job.outfit else []),
                          ("--rigid-group", job.rigid_group or [])):
        for name in names:
            if not any(_has_group(g, name) for g in garments):
                from ..errors import ValidationError

                raise ValidationError(f"{option} {name}: no garment of {', '.join(map(str, job.garment))} has "
                                      "that group")


def _has_group(mesh, name):
    return any(key in mesh.face_sets and mesh.face_sets[key].mask(name).any() for key in ("group", "object"))


def _check_bodies(job, source, skeleton, garment, bodies, skeletons, garment_path):
    """Bodies are solids, every target skeleton has the source's bones, the garment is on the source body, the margin
    fits the body."""
    import numpy as np

    from ..errors import ValidationError
    from ..geometry.validate import check_near, check_same_bones

    checks.solids([job.source_body], [source], targets=False)
    checks.solids(job.target_body, bodies)
    for path, skel in zip(job.target_skeleton, skeletons):
        check_same_bones(skeleton, skel, f"the source skeleton {job.source_skeleton}", str(path))
    check_near(garment.V, source.V, str(garment_path), f"the source body {job.source_body}")
    size = float(np.linalg.norm(np.ptp(source.V, axis=0)))
    if job.margin is not None and job.margin > size / 10:
        raise ValidationError(f"--margin {job.margin:g}: larger than a tenth of the source body {job.source_body} "
                              f"({size:.3g} across); the margin is a small clearance in the body's units")


def _tight(job, garment):
    """The ``--tight`` vertices (None without the option), each checked to be a vertex of the garment."""
    if not job.tight:
        return None
    from ..errors import FormatError
    from ..io.vertex_list import read_tight

    tight = read_tight(job.tight)
    if tight and (min(tight) < 0 or max(tight) >= garment.n_vertices):
        bad = next(v for v in tight if v < 0 or v >= garment.n_vertices)
        raise FormatError(job.tight, f"tight vertex {bad} is not a vertex of the garment "
                                     f"{', '.join(map(str, job.garment))} (0 to {garment.n_vertices - 1})")
    return tight


def binding_inputs(prepared):
    """The files a garment binding is made from, with what was read from them (the tight file: digested only)."""
    job = prepared.job
    more = {f"garment_{i + 1}": (path, g) for i, (path, g) in enumerate(zip(job.garment, prepared.garments)) if i}
    return {"source_body": (job.source_body, prepared.source),
            "source_skeleton": (job.source_skeleton, prepared.skeleton), "garment": (job.garment[0], prepared.garment),
            **more, **({"tight": (job.tight, None)} if job.tight else {})}


def bind(prepared, load_from=None):
    """The job's binding: made, or loaded from ``--binding`` (or ``load_from``, a saved binding's bytes), saved to
    ``--save-binding``."""
    from ..binding_file import obtain
    from ..garment import bind_garment

    job = prepared.job
    return obtain("garment", binding_inputs(prepared), binding_options(job),
                  lambda: bind_garment(prepared.source, prepared.skeleton, prepared.garment, tight=prepared.tight,
                                       tight_group=job.tight_group, margin=job.margin, body_group=job.body_group,
                                       layers=prepared.layers, rigid=job.rigid, rigid_group=job.rigid_group,
                                       owner=prepared.owner if job.outfit else None),
                  load_from=job.binding or load_from, save_to=job.save_binding, protect=prepared.inputs)


def onto(prepared, binding, i):
    """Transfer onto body ``i``: (:class:`~dresser.garment.GarmentResult`, its report with the job's files and
    units)."""
    job = prepared.job
    res = binding.apply(prepared.bodies[i], prepared.skeletons[i], iterations=job.iterations)
    out = prepared.outputs[i]
    rep = dict(res.report, source_body=str(job.source_body), target_body=str(job.target_body[i]),
               garment=[str(g) for g in job.garment] if job.outfit else str(job.garment[0]),
               output=[str(o) for o in out] if isinstance(out, tuple) else str(out), units=prepared.units)
    if prepared.hairs:
        res = _under_hair(prepared, binding, i, res, rep)
    if job.outfit:
        _name_garments(rep, job)
    return res, rep


def _under_hair(prepared, binding, i, res, rep):
    """Body ``i``'s hair pressed under the transferred garment (:mod:`dresser.garment.hair_layer`): the result with
    the pressed hair, its counts in the report."""
    import dataclasses

    from ..garment.hair_layer import press_hair

    hair = prepared.hairs[i]
    skin = binding.skin.with_positions(prepared.bodies[i].V)
    P, counts = press_hair(hair, res.garment.V, res.garment.F, skin, 0.25 * binding.margin)
    job = prepared.job
    rep["under_hair"] = {"hair": str(job.under_hair[i]), "output": str(job.hair_out[i]), **counts}
    return dataclasses.replace(res, hair=hair.with_points(P))


def _name_garments(rep, job):
    """An outfit report's garments and pairs named by their files."""
    names = [str(g) for g in job.garment]
    for row, name in zip(rep.get("garments", []), names):
        row["garment"] = name
    for key in ("garment_pairs", "layer_order"):
        for row in rep.get(key, []):
            row["a"], row["b"] = names[row["a"]], names[row["b"]]


def write(prepared, i, result):
    """Write body ``i``'s output (an outfit: one file per garment): (what the formats could not hold, the writers'
    notes)."""
    import dataclasses

    from .. import io

    lost, notes = [], []
    if result.hair is not None:  # the pressed hair first: a garment written means the run wrote everything
        path = prepared.job.hair_out[i]
        mine = []
        gone = io.write(path, result.hair, inputs=prepared.inputs, notes=mine)
        lost += [f"{item} ({path})" for item in gone]
        notes += [f"{path}: {item}" for item in mine]
    if not prepared.job.outfit:
        garment = result.garment
        if dict(garment.metadata) != dict(prepared.garment.metadata):  # a shared binding made from another units'
            garment = dataclasses.replace(garment, metadata=prepared.garment.metadata)  # input
        mine = []
        lost += io.write(prepared.outputs[i], garment, inputs=prepared.inputs, notes=mine)
        return lost, notes + mine
    from ..garment.outfit import split

    for path, g, V in zip(prepared.outputs[i], prepared.garments, split(prepared.owner, result.garment.V)):
        mine = []
        gone = io.write(path, g.with_points(V), inputs=prepared.inputs, notes=mine)
        lost += [f"{item} ({path})" for item in gone]
        notes += [f"{path}: {item}" for item in mine]
    return lost, notes


def page(prepared, binding, items):
    """The report page of the results ``items`` [(label, body, result)]."""
    from ..report import garment_page

    names = ", ".join(Path(str(g)).name for g in prepared.job.garment)
    return garment_page(binding, items, title=f"{names}: {'outfit' if prepared.job.outfit else 'garment'} transfer",
                        names=list(prepared.job.garment))


def label(path):
    """How a target body is named on its page: its folder (one folder per body), else its file's stem."""
    return Path(path).parent.name or Path(path).stem


def finish(prepared, binding, results, reports):
    """The job's JSON reports and report pages (where it asks for them); returns the pages written."""
    job = prepared.job
    if job.report:
        paths.write_reports(job.report, reports, job.target_body, prepared.inputs)
    if job.report_html:
        return paths.write_pages(job.report_html, lambda items: page(prepared, binding, items), job.target_body,
                                 prepared.bodies, results, prepared.inputs)
    return []


def _quiet_bar(total, desc):
    from ..progress import bar

    return bar(total, desc, False)


def run(job, *, note=None, say=None, bar=None):
    """The whole job as the command line runs it (see :func:`dresser.jobs.hair.run`): :class:`GarmentRun`."""
    paths.needs_output(job)
    t0 = time.perf_counter()
    prepared = prepare(job, *read(job), note=note)
    binding = bind(prepared)
    if say and binding.body_skin.get("left_out"):
        say(f"{job.source_body}: {binding.body_skin['summary']}")
    results, reports = [], {}
    with (bar or _quiet_bar)(len(job.target_body), "transferring the garment") as step:
        for i, path in enumerate(job.target_body):
            res, rep = onto(prepared, binding, i)
            results.append(res)
            reports[str(path)] = rep
            step(label(path))
    outputs = [(", ".join(map(str, out)) if isinstance(out, tuple) else out, *write(prepared, i, res))
               for i, (out, res) in enumerate(zip(prepared.outputs, results))]
    pages = finish(prepared, binding, results, reports)
    return GarmentRun(job, binding, results, reports, outputs, pages, time.perf_counter() - t0)


def failures(rep):
    """The guarantees a result's QA found broken, in words (see :mod:`.verdict`)."""
    return garment_failures(rep)
