"""dresser: move hair and garments authored on one character onto characters of other shapes."""

__version__ = "0.1.0"

from .errors import (  # noqa: E402
    DresserError,
    FormatError,
    MissingDependencyError,
    OutputError,
    TopologyError,
    UnsupportedError,
    ValidationError,
)
from .model import Curves, FaceSet, Mesh, Skeleton  # noqa: E402

__all__ = [
    "Mesh", "FaceSet", "Curves", "Skeleton", "read", "write",
    "DresserError", "FormatError", "ValidationError", "TopologyError", "UnsupportedError",
    "MissingDependencyError", "OutputError", "__version__",
]


def read(path, kind=None):
    """Read a mesh, curves or skeleton; see :func:`dresser.io.read`."""
    from .io import read as _read

    return _read(path, kind=kind)


def write(path, obj, **options):
    """Write a mesh, curves or skeleton atomically; see :func:`dresser.io.write`."""
    from .io import write as _write

    return _write(path, obj, **options)
