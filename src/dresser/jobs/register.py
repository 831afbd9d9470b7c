"""A registration job: a source head onto a target head of another topology (``dresser register``).

Data flow::

    RegisterJob         the files and options
    prepare(job)        read, one unit and frame, checks, landmarks read           -> PreparedRegister
    run(job)            registered, the source head on the target written, the report -> RegisterRun
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import ClassVar

from . import checks, paths
from .options import JobFields


@dataclass(frozen=True)
class RegisterJob(JobFields):
    """The files and options of one registration (the options of :data:`dresser.jobs.options.REGISTER`)."""

    kind: ClassVar[str] = "register"
    source: str
    target: str
    output: str
    landmarks: str | None = None
    source_group: list | None = None
    target_group: list | None = None
    units: str | None = None
    report: str | None = None
    allow_imperfect: bool = False



@dataclass
class RegisterRun:
    """What a registration did: the report (with the job's files and units), what the output's format could not
    hold (``lost``, ``notes``), the time it took."""

    job: RegisterJob
    report: dict
    lost: list
    notes: list
    seconds: float


def run(job, *, note=None, bar=None):
    """Read, check, register, write the source head on the target and the report: :class:`RegisterRun`."""
    from .. import io
    from ..io.common import check_output, write_json
    from ..io.landmarks import read_landmarks
    from ..register import LandmarkError, register

    t0 = time.perf_counter()
    source = io.read(job.source, kind="mesh")
    target = io.read(job.target, kind="mesh")
    (source, target), units = checks.harmonize(job.units, [(job.source, source), (job.target, target)], note,
                                               infer_from={0: "head", 1: "head"})
    checks.solids([job.source], [source], targets=False)
    checks.solids([job.target], [target])
    checks.groups([job.source], [source], job.source_group)
    checks.groups([job.target], [target], job.target_group)
    inputs = [job.source, job.target, job.landmarks]
    paths.check_outputs([job.output], inputs, source, job.source)
    if job.report:
        check_output(job.report, inputs)
    landmarks = read_landmarks(job.landmarks) if job.landmarks else None
    from ..progress import bar as _bar

    try:
        with (bar or (lambda total, desc: _bar(total, desc, False)))(6, "registering") as step:
            reg = register(source, target, source_group=job.source_group, target_group=job.target_group,
                           landmarks=landmarks, progress=step)
    except LandmarkError as e:
        raise LandmarkError(f"{job.landmarks}: {e}") from None
    notes = []
    lost = io.write(job.output, reg.mesh, inputs=inputs, notes=notes)
    rep = dict(reg.report, source=str(job.source), target=str(job.target), output=str(job.output), units=units)
    if job.report:
        write_json(job.report, rep, inputs)
    return RegisterRun(job, rep, lost, notes, time.perf_counter() - t0)
