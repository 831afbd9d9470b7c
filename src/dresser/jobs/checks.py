"""The up-front checks every job shares, before any work: its inputs in one unit and frame, heads and bodies that
are solids, targets of the source's topology, the skin groups named."""

from __future__ import annotations

from ..errors import TopologyError, ValidationError


def harmonize(units, items, note=None, infer_from=None):
    """The inputs ``items`` [(path, object)] (the asset first) in one unit and up axis (see :mod:`dresser.units`):
    (objects, the units report); ``units`` the job's ``--units`` or None; ``note(line)`` is told what was scaled,
    turned or assumed. ``infer_from``: {index: 'head' or 'body'}, the items that are the run's human heads or bodies
    (the source first, then the targets), whose sizes name the unit when nothing declares or gives one and they all
    agree (:func:`dresser.units.infer_units`; the report's ``inferred``, and the USD writer's note, say so)."""
    from ..units import harmonize as bring, parse_units

    given = parse_units(units) if units else None
    objs, info = bring([(str(p), o) for p, o in items], given, infer_from=infer_from)
    if note is not None:
        for line in info["notes"]:
            note(line)
    return objs, info


def solids(paths, meshes, targets=True):
    """Heads and bodies enclose a volume; targets are not collapsed: errors name the file."""
    from ..geometry.validate import check_not_collapsed, check_solid

    for path, mesh in zip(paths, meshes):
        check_solid(mesh.V, str(path))
        if targets:
            check_not_collapsed(mesh, str(path))


def groups(paths, meshes, group):
    """The skin groups named exist in each mesh: an error names the file."""
    if not group:
        return
    from ..geometry.surface import skin_face_mask

    for path, mesh in zip(paths, meshes):
        try:
            skin_face_mask(mesh, group)
        except ValidationError as e:
            raise ValidationError(f"{path}: {e}") from None


def same_topology(source, paths, meshes, what, hint=""):
    """Every target mesh has the source's topology (an error names the target file)."""
    from ..geometry import check_same_topology

    for path, mesh in zip(paths, meshes):
        try:
            check_same_topology(source, mesh, f"source {what}", f"target {what}")
        except TopologyError as e:
            raise TopologyError(f"{path}: {e}{hint}") from None


def distinct_inputs(paths, option):
    """No file given twice to ``option`` (by its real path)."""
    import os

    seen = {}
    for p in paths:
        key = os.path.realpath(str(p))
        if key in seen:
            raise ValidationError(f"{option}: {p} is given twice (as {seen[key]})")
        seen[key] = p
