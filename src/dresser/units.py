"""Units and up axes: what each input says it is in, and one frame for a run.

A file declares its units when its format can (USD ``metersPerUnit`` and ``upAxis``, when authored; Alembic is Y-up
by convention and has no units); OBJ, PLY, TressFX, .hair and skeleton JSON declare nothing. The readers put what
was declared in the metadata (``meters_per_unit``, ``up_axis``) and nothing otherwise.

:func:`harmonize` brings the inputs of one run into one frame before any geometry runs: the *working* unit is the
first input's (the asset: hair or garment) when it declares one, else the first declared among the others, else the
one given on the command line (``--units``); inputs that declare another unit are scaled (positions, widths, bone
ends), inputs in another up axis are turned (Z-up (x, y, z) <-> Y-up (x, z, -y)); an input that declares no unit is
in ``--units`` when given, else taken as the working unit; one that declares no up axis is Y-up, the convention of
OBJ, PLY and the hair formats; the run works in the asset's up axis. When no input declares a unit and none is given,
the unit is inferred from the sizes of the run's heads or bodies where it has them (:func:`infer_units`: the one unit
in which each has a human size). Every result then carries the working unit, so a writer that can hold units writes
it (and says when it was inferred); when nothing is known, a writer says so instead of claiming one.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .errors import ValidationError

#: the units ``--units`` accepts, in metres
UNITS = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001, "in": 0.0254}


#: the sizes of a human head (crown to chin, about 20-30 cm; a head mesh's largest side, the neck it keeps included)
#: and of a standing body (its height), in metres: what :func:`infer_units` reads a head's or a body's size against
HUMAN_SIZES = {"head": (0.20, 0.30), "body": (1.5, 2.0)}


def infer_units(V, what):
    """Metres per unit of the points ``V`` (n, 3) of a human ``what`` ('head' or 'body'), inferred from their size,
    or None: the largest side of their bounding box is read in each unit of :data:`UNITS`, and the one unit that puts
    it in the range :data:`HUMAN_SIZES`\\[what] is returned (None when no unit does, or more than one).

    The units are 2.54 times apart or more and each range spans less than that, so at most one unit can fit: a size
    outside every reading (a head with its shoulders, a child's body, a scan in odd units) gives None.

    >>> head = np.array([[-0.88, -1.1, -1.0], [0.88, 1.39, 1.07]])  # a MakeHuman head: 2.49 across, in decimetres
    >>> unit_name(infer_units(head, "head"))
    'dm'
    >>> unit_name(infer_units(head * 10, "head")), unit_name(infer_units(head * 10 / 2.54, "head"))
    ('cm', 'in')
    >>> unit_name(infer_units(np.array([[0.0, 0.0, 0.0], [0.5, 1.7, 0.3]]), "body"))  # 1.7 m tall
    'm'
    >>> infer_units(head * 14, "head") is None  # 34.9: 34.9 cm or 88.6 cm (in) are no head, 3.49 cm neither
    True
    """
    lo, hi = HUMAN_SIZES[what]
    size = largest_side(V)
    fits = [mpu for mpu in UNITS.values() if lo <= size * mpu <= hi]
    return fits[0] if len(fits) == 1 else None


def largest_side(V):
    """The largest side of the bounding box of ``V`` (n, 3) (0 for no points)."""
    V = np.asarray(V, np.float64)
    return float(np.ptp(V, axis=0).max()) if len(V) else 0.0


def _inferred(items, infer_from):
    """(metres per unit or None, the report's ``inferred`` entry or None) of the heads or bodies ``infer_from``
    {index: what} of ``items``: their one unit when every one of them reads as a human size in it; the entry's
    ``how`` says so in words (None when nothing was inferred)."""
    readings = []
    for i, what in infer_from.items():
        label, obj = items[i]
        V = getattr(obj, "V", None)
        if V is not None:
            readings.append((label, what, largest_side(V), infer_units(V, what)))
    if not readings:
        return None, None
    units = {mpu for *_, mpu in readings}
    mpu = units.pop() if len(units) == 1 else None
    how = None
    if mpu is not None:
        label, what, size, _ = readings[0]
        lo, hi = HUMAN_SIZES[what]
        k = len(readings) - 1
        also = "" if k == 0 else f" (so is the other {what})" if k == 1 else f" (so are the {k} other {what}s)"
        how = (f"inferred from the size of {label}, {size:.3g} across: a human {what} ({lo:g}-{hi:g} m) only in "
               f"{unit_name(mpu)}{also}")
    entry = {"units": unit_name(mpu), "how": how,
             "by": [{"input": label, "what": what, "size": size, "reads_as": unit_name(m)}
                    for label, what, size, m in readings]}
    return mpu, entry


def unit_name(mpu):
    """'dm' for 0.1, else the number of metres."""
    if mpu is None:
        return None
    for name, v in UNITS.items():
        if abs(mpu / v - 1) < 1e-9:
            return name
    return f"{mpu:g} m"


def parse_units(text):
    """``--units`` value -> metres per unit."""
    try:
        return UNITS[text]
    except KeyError:
        raise ValidationError(f"--units {text}: use one of {', '.join(UNITS)}") from None


def declared(obj):
    """(metres per unit or None, up axis 'Y' / 'Z' or None) that ``obj``'s file declared."""
    meta = getattr(obj, "metadata", {}) or {}
    mpu = meta.get("meters_per_unit")
    up = meta.get("up_axis")
    return (float(mpu) if mpu is not None else None), (str(up).upper() if up is not None else None)


def _with_meta(obj, mpu, up, inferred=None):
    meta = dict(obj.metadata)
    if mpu is not None:
        meta["meters_per_unit"] = float(mpu)
    if inferred is not None:  # how the unit was found, for the writers that write it to say (USD)
        meta["units_inferred"] = inferred
    if up is not None:
        meta["up_axis"] = up
    return dataclasses.replace(obj, metadata=meta)


def _turn(P, src, dst):
    """Points from up axis ``src`` to ``dst`` (Y-up (x, y, z) is Z-up (x, -z, y))."""
    if src == dst or src is None or dst is None:
        return P
    P = np.asarray(P, np.float64)
    if src == "Y" and dst == "Z":
        return np.stack([P[:, 0], -P[:, 2], P[:, 1]], axis=1)
    return np.stack([P[:, 0], P[:, 2], -P[:, 1]], axis=1)


def transformed(obj, scale=1.0, src_up=None, dst_up=None):
    """``obj`` scaled by ``scale`` (positions, widths, bone ends) and turned from ``src_up`` to ``dst_up``."""
    from .model import Curves, Mesh, Skeleton

    def move(P):
        return _turn(np.asarray(P, np.float64) * scale, src_up, dst_up)

    if isinstance(obj, Mesh):
        normals = obj.normals
        if normals is not None and src_up != dst_up:
            normals = _turn(normals, src_up, dst_up)
        return dataclasses.replace(obj, V=move(obj.V), normals=normals)
    if isinstance(obj, Curves):
        pa, ca = dict(obj.point_attributes), dict(obj.curve_attributes)
        for attrs in (pa, ca):
            if "width" in attrs and scale != 1.0:
                attrs["width"] = np.asarray(attrs["width"], np.float64) * scale
        return dataclasses.replace(obj, P=move(obj.P), point_attributes=pa, curve_attributes=ca)
    if isinstance(obj, Skeleton):
        return dataclasses.replace(obj, heads=move(obj.heads), tails=move(obj.tails))
    raise TypeError(f"cannot move a {type(obj).__name__}")


def harmonize(items, given=None, infer_from=None):
    """``items``: [(label, object)], the asset first. Returns (objects in one frame, report dict).

    ``given``: metres per unit of the inputs that declare none (``--units``), or None. ``infer_from``: {index: 'head'
    or 'body'}, the items that are human heads or bodies (the source's first), whose sizes give the unit
    (:func:`infer_units`) when no item declares one and none is given, if every one of them reads as a human size in
    the same unit (a result lies on the targets: their units are the outputs'); the report's ``inferred`` says what
    each read as, and every object's ``metadata['units_inferred']`` how the unit was found, for the writer that
    writes it to say (no note here: the unit matters where it is written). Inferring scales nothing (every input
    then declares no unit): it only names the unit the data is in."""
    decl = [declared(obj) for _, obj in items]
    eff = [m if m is not None else given for m, _ in decl]
    known = [(label, m) for (label, _), m in zip(items, eff) if m is not None]
    work = eff[0] if eff[0] is not None else (known[0][1] if known else None)
    inferred = None
    if work is None and infer_from:
        work, inferred = _inferred(items, infer_from)
    how = inferred["how"] if inferred else None
    # an input that declares no up axis is Y-up, the convention of OBJ, PLY and the hair formats (and USD's
    # fallback); the run works in the asset's axis
    any_axis = any(u is not None for _, u in decl)
    eff_up = [(u or "Y") if any_axis else None for _, u in decl]
    up = eff_up[0]
    out, rows, notes = [], [], []
    for (label, obj), (mpu, declared_axis), m, axis in zip(items, decl, eff, eff_up):
        row = {"input": label, "declared_units": unit_name(mpu), "declared_up_axis": declared_axis}
        scale = 1.0
        if mpu is None:
            row["taken_as"] = unit_name(m if m is not None else work)
            if m is None and work is not None and known:  # another input said what the units are
                notes.append(f"{label} carries no units: taken as {unit_name(work)}, like {known[0][0]}")
        if m is not None and work is not None and abs(m / work - 1) > 1e-12:
            scale = m / work
            notes.append(f"{label} is in {unit_name(m)}{' (--units)' if mpu is None else ''}: scaled by "
                         f"{scale:g} to {unit_name(work)}")
        turn = axis is not None and up is not None and axis != up
        if turn:
            notes.append(f"{label} is {axis}-up{'' if declared_axis else ' (no up axis declared)'}: turned to "
                         f"{up}-up")
        row["scale"] = scale
        row["turned"] = bool(turn)
        moved = transformed(obj, scale, axis, up) if (scale != 1.0 or turn) else obj
        out.append(_with_meta(moved, work, up, how))
        rows.append(row)
    report = {"units": unit_name(work), "meters_per_unit": work, "up_axis": up, "inputs": rows, "notes": notes}
    if inferred is not None:
        report["inferred"] = inferred
    return out, report
