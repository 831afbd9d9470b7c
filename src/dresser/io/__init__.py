"""Readers and writers, one module per format, behind one :func:`read` / :func:`write` pair.

The format follows the file extension (``.obj``, ``.ply``, ``.tfx``, ``.hair``, ``.usd``/``.usda``/``.usdc``,
``.abc``, ``.json`` for skeletons). Writers go to a temporary file beside the output and rename it when complete,
so a failed write leaves nothing behind and an existing file is replaced only by a finished one.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import FormatError, UnsupportedError, ValidationError
from ..model import Curves, Mesh, Skeleton
from ..kernels.bounds import box
from .common import Note, atomic_path, check_file, split_object

__all__ = ["read", "write", "objects", "register_format", "formats", "format_for", "kind_of"]

KINDS = {Mesh: "mesh", Curves: "curves", Skeleton: "skeleton"}


@dataclass(frozen=True)
class Format:
    """A registered file format.

    ``reader(path, kind=None) -> Mesh | Curves | Skeleton``;
    ``writer(path, obj, **options) -> list[str]`` of what the format could not hold (empty when lossless).
    """

    name: str
    extensions: tuple
    kinds: tuple
    reader: object
    writer: object
    scene: bool = False  # files hold several objects, named FILE:PATH
    accepts: tuple = ()  # keyword arguments the reader takes besides ``kind``: 'object' (scenes), 'prefer'


_FORMATS: dict[str, Format] = {}
_BY_EXTENSION: dict[str, str] = {}


def register_format(name, extensions, kinds, reader, writer, scene=False, accepts=()):
    """Register a format for the given extensions (lower case, with the dot); ``scene``: its files hold several
    objects; ``accepts``: the keywords the reader takes besides ``kind`` ('object': a path inside a scene file,
    'prefer': the kind to take from a file holding both)."""
    fmt = Format(name, tuple(extensions), tuple(kinds), reader, writer, scene, tuple(accepts))
    _FORMATS[name] = fmt
    for ext in extensions:
        _BY_EXTENSION[ext] = name
    return fmt


def formats():
    """The registered formats, by name."""
    return dict(_FORMATS)


def format_for(path):
    """The :class:`Format` that handles ``path``, by its extension."""
    ext = Path(path).suffix.lower()
    name = _BY_EXTENSION.get(ext)
    if name is None:
        known = ", ".join(sorted(_BY_EXTENSION))
        raise UnsupportedError(f"{path}: unknown file extension {ext or '(none)'!r}; known: {known}")
    return _FORMATS[name]


def kind_of(obj):
    """``'mesh'``, ``'curves'`` or ``'skeleton'``."""
    for cls, kind in KINDS.items():
        if isinstance(obj, cls):
            return kind
    raise TypeError(f"not a dresser data object: {type(obj).__name__}")


def read(path, kind=None, prefer=None):
    """Read a mesh, curves or skeleton from ``path``.

    Parameters
    ----------
    path : str or Path
        A file, or ``FILE:PATH`` for one object of a scene file (``scene.usda:/Root/Groom``).
    kind : {'mesh', 'curves', 'skeleton'}, optional
        What to read when a file could hold several (an OBJ with faces and curves). Checked when given.
    prefer : {'mesh', 'curves'}, optional
        For a file holding both kinds and no ``kind`` asked: take its one object of this kind (the hair of a scene
        that also holds the head; the strands of an OBJ that also has faces).

    Raises
    ------
    FormatError
        The file is missing or malformed; the message names the file and line or byte offset.
    """
    path, obj_path = split_object(path)
    check_file(path)  # a folder, a named pipe or a device is refused before any reader opens it
    fmt = format_for(path)
    if kind is not None and kind not in fmt.kinds:
        raise UnsupportedError(f"{path}: {fmt.name} files hold {' or '.join(fmt.kinds)}, not {kind}")
    if obj_path is not None and not fmt.scene:
        raise UnsupportedError(f"{path}:{obj_path}: {fmt.name} files hold one object; FILE:PATH names an object "
                               "of a scene file (USD)")
    extra = {key: value for key, value in (("object", obj_path), ("prefer", prefer))
             if key in fmt.accepts and value is not None}
    try:
        # readers check every value they keep; numpy's warnings on the way (a NaN cast, an overflow in a sum of
        # corrupt counts) would only reach the user's terminal
        with np.errstate(all="ignore"):
            obj = fmt.reader(path, kind=kind, **extra)
    except FormatError:
        raise
    except ValidationError as e:
        raise FormatError(path, str(e)) from None
    except (MemoryError, RecursionError, OverflowError) as e:
        raise FormatError(path, f"cannot be read: {type(e).__name__}") from None
    if kind is not None and kind_of(obj) != kind:
        raise FormatError(path, f"holds {kind_of(obj)}, expected {kind}")
    _check_plausible(path, obj)
    return obj


def objects(path):
    """The objects of a scene file (USD): one dict each (``path`` inside the file, ``kind``, ``points``, ``faces``
    or ``curves``), in the file's order; None for formats that hold one object."""
    path, _ = split_object(path)
    if Path(path).is_dir():
        raise FormatError(path, "is a folder, not a file")
    fmt = format_for(path)
    if not fmt.scene:
        return None
    from . import abc, usd

    return (abc if fmt.name == "alembic" else usd).list_objects(path)


#: Coordinates beyond this magnitude are taken as corrupt data or nonsensical units (1e8 mm = 100 km).
MAX_COORDINATE = 1e8


def _check_plausible(path, obj):
    """Refuse geometry no asset can have: every point in one spot, or coordinates of absurd magnitude."""
    if isinstance(obj, Skeleton):
        P = obj.heads
    else:
        P = obj.V if isinstance(obj, Mesh) else obj.P
    if P.shape[0] == 0:
        raise FormatError(path, "holds no points")
    lo, hi = box(P)
    big = float(max(np.abs(lo).max(), np.abs(hi).max()))
    if big > MAX_COORDINATE:
        raise FormatError(path, f"coordinates reach {big:.3g}: corrupt data or units that make no sense "
                                f"(limit {MAX_COORDINATE:.0e})")
    if isinstance(obj, Mesh) and obj.n_faces == 0:
        raise FormatError(path, "mesh has no faces")
    if P.shape[0] > 1 and float((hi - lo).max()) == 0.0:
        raise FormatError(path, f"all {P.shape[0]} points coincide at {P[0].tolist()}: empty geometry")


def write(path, obj, *, inputs=(), on_loss="report", notes=None, **options):
    """Write ``obj`` to ``path`` atomically; the format follows the extension.

    Parameters
    ----------
    path : str or Path
    obj : Mesh, Curves or Skeleton
    inputs : sequence of paths
        Files this output was made from; writing onto one of them is refused.
    on_loss : {'report', 'raise'}
        With ``'raise'``, an output that cannot hold everything is not written (UnsupportedError).
    notes : list, optional
        Receives the writer's remarks that are not losses (e.g. that the units are unknown, so none were written).
    **options
        Format options (e.g. ``ascii=True`` for PLY or TressFX).

    Returns
    -------
    lost : list of str
        What the format could not hold (e.g. "point attribute 'width'"); empty when nothing was lost.
    """
    fmt = format_for(path)
    kind = kind_of(obj)
    if kind not in fmt.kinds:
        raise UnsupportedError(f"{path}: {fmt.name} files hold {' or '.join(fmt.kinds)}, not {kind}")
    with atomic_path(path, inputs) as tmp:
        try:
            said = list(fmt.writer(tmp, obj, **options) or [])
        except (UnsupportedError, ValidationError) as e:  # writers name the file they write: the temporary one
            if str(tmp) not in str(e):
                raise
            raise type(e)(str(e).replace(str(tmp), str(path))) from None
        lost = [x for x in said if not isinstance(x, Note)]
        if notes is not None:
            notes.extend(str(x) for x in said if isinstance(x, Note))
        if lost and on_loss == "raise":
            raise UnsupportedError(f"{path}: {fmt.name} cannot hold {'; '.join(lost)}")
    return lost


def _register_builtin():
    from . import abc, cyhair, obj, ply, skeleton_json, tfx, usd

    register_format("obj", [".obj"], ("mesh", "curves"), obj.read, obj.write, accepts=("prefer",))
    register_format("ply", [".ply"], ("mesh",), ply.read, ply.write)
    register_format("tfx", [".tfx"], ("curves",), tfx.read, tfx.write)
    register_format("cyhair", [".hair"], ("curves",), cyhair.read, cyhair.write)
    register_format("usd", [".usd", ".usda", ".usdc"], ("mesh", "curves"), usd.read, usd.write, scene=True,
                    accepts=("object", "prefer"))
    register_format("skeleton-json", [".json"], ("skeleton",), skeleton_json.read, skeleton_json.write)
    register_format("alembic", [".abc"], ("mesh", "curves"), abc.read, abc.write, scene=True,
                    accepts=("object", "prefer"))


_register_builtin()
