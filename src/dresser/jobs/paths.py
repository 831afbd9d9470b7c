"""Where a job writes, checked before any work: output paths per target, and that each can be written and is not an
input."""

from __future__ import annotations

import os
from pathlib import Path

from ..errors import OutputError, UnsupportedError


def needs_output(job):
    """ValidationError unless ``job`` names its output (a job made without one computes, and writes nothing)."""
    if job.output is None:
        from ..errors import ValidationError

        raise ValidationError("--output: a job that writes its results needs one")


def output_paths(pattern, asset_path, targets):
    """Output path per target: a pattern with ``{target}``, a folder (``asset_on_target.ext``), or (one target) the
    path itself.

    >>> [str(p) for p in output_paths("out/{target}.obj", "hair.obj", ["a/t1.obj", "b/t2.obj"])]
    ['out/t1.obj', 'out/t2.obj']
    """
    from ..io.common import split_object

    asset = Path(split_object(asset_path)[0])
    pattern = pattern.replace("{garment}", asset.stem)  # (one garment: an outfit's pattern names it too)
    out = Path(pattern)
    names = target_names(targets)
    if "{target}" in pattern:
        paths = [Path(pattern.replace("{target}", n)) for n in names]
    elif out.is_dir() or pattern.endswith(("/", "\\")):
        paths = [out / f"{asset.stem}_on_{n}{asset.suffix}" for n in names]
    elif len(targets) == 1:
        paths = [out]
    else:
        raise OutputError(f"-o {pattern}: with {len(targets)} target heads, give a folder or a pattern with {{target}}")
    if len(set(paths)) != len(paths):
        raise OutputError(f"-o {pattern}: several targets map to the same output file")
    return paths


def outfit_paths(pattern, garments, targets):
    """Output paths per target of an outfit, a tuple of one per garment: a pattern with ``{garment}`` (the garment's
    file stem) and, for several targets, ``{target}``; or a folder (``garment_on_target.ext``).

    >>> outs = outfit_paths("out/{target}/{garment}.obj", ["a/shirt.obj", "jeans.obj"], ["b1.obj"])
    >>> [[str(p) for p in t] for t in outs]
    [['out/b1/shirt.obj', 'out/b1/jeans.obj']]
    """
    from ..io.common import split_object

    assets = [Path(split_object(str(g))[0]) for g in garments]
    stems = target_names([str(a) for a in assets])
    names = target_names(targets)
    out = Path(pattern)
    if "{garment}" in pattern:
        if len(targets) > 1 and "{target}" not in pattern:
            raise OutputError(f"-o {pattern}: with {len(targets)} target bodies, the pattern needs {{target}} too")
        paths = [tuple(Path(pattern.replace("{garment}", g).replace("{target}", t)) for g in stems) for t in names]
    elif out.is_dir() or pattern.endswith(("/", "\\")):
        paths = [tuple(out / f"{g}_on_{t}{a.suffix}" for g, a in zip(stems, assets)) for t in names]
    else:
        raise OutputError(f"-o {pattern}: with {len(garments)} garments, give a folder or a pattern with {{garment}}")
    flat = [p for t in paths for p in t]
    if len(set(flat)) != len(flat):
        raise OutputError(f"-o {pattern}: several garments or targets map to the same output file")
    return paths


def target_names(targets):
    """A short unique name per target file: its stem, or folder_stem when stems repeat (one folder per body).

    >>> target_names(["a/body.obj", "b/body.obj"])
    ['a_body', 'b_body']
    """
    names = [Path(t).stem for t in targets]
    if len(set(names)) != len(names):
        names = [f"{Path(t).parent.name}_{Path(t).stem}" for t in targets]
    return names


def check_outputs(outputs, inputs, obj, obj_path, make_folders=False):
    """Every output has a known format that holds ``obj``, is not an input, and can be written where it goes (its
    folder exists and may be written into; with ``make_folders``, as a batch makes them when it writes, a missing
    folder is fine where the nearest existing folder above it may be written into)."""
    from .. import io
    from ..io.common import check_output, refuse_overwriting_inputs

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
        check_writable(out)


def check_writable(path):
    """OutputError unless a file can be made at ``path``: the nearest existing folder above it is a folder that this
    process may write into (the folders still missing below it can then be made). The error names that folder."""
    from ..io.common import resolve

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


def check_reports(patterns, targets, inputs):
    """Report paths (JSON or HTML, maybe ``{target}`` patterns) can be written and are no input."""
    from ..io.common import check_output

    for pattern in patterns:
        if pattern:
            for out in (output_paths(pattern, pattern, targets) if "{target}" in pattern else [pattern]):
                check_output(out, inputs)
                check_writable(out)


def check_binding_paths(job, inputs):
    """A binding to save can be written, and is not an input (the binding to use among them)."""
    from ..io.common import check_output

    if job.save_binding:
        check_output(job.save_binding, [*inputs, *([job.binding] if job.binding else [])])
        check_writable(job.save_binding)


def write_reports(pattern, reports, targets, inputs):
    """The JSON reports: one per target (a ``{target}`` pattern), or all targets in one file."""
    from ..io.common import write_json

    if "{target}" in pattern:
        for out, rep in zip(output_paths(pattern, pattern, targets), reports.values()):
            write_json(out, rep, inputs)
    else:
        data = next(iter(reports.values())) if len(reports) == 1 else {"targets": reports}
        write_json(pattern, data, inputs)


def write_pages(pattern, make_page, paths, targets, results, inputs):
    """HTML reports: one page per target (a ``{target}`` pattern) or one page holding every target; returns the
    pages written."""
    from ..report import write_page

    items = list(zip(target_names(paths), targets, results))
    if "{target}" in pattern:
        outs = output_paths(pattern, pattern, paths)
        for out, item in zip(outs, items):
            write_page(out, make_page([item]), inputs)
        return outs
    write_page(pattern, make_page(items), inputs)
    return [pattern]
