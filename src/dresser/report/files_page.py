"""A page of result files drawn together (``dresser render RESULT [CONTEXT ...]``)."""

from __future__ import annotations

import numpy as np

from ..model import Curves
from .page import Layer, Page, Result
from .palette import GARMENT, HAIR, HEAD, STEP1


def files_page(paths):
    """A page showing result files together (``dresser render RESULT [CONTEXT ...]``): one layer per file. The
    first file is the result (hair brown, or a garment blue unless its name says hair); the others are context
    (heads, bodies) drawn in skin colour."""
    from pathlib import Path

    from .. import io
    from ..errors import UnsupportedError

    page = Page("dresser: " + ", ".join(Path(p).name for p in paths))
    layers = []
    for i, p in enumerate(paths):
        obj = io.read(p)
        name = Path(p).name
        lid = f"file-{i}"
        if isinstance(obj, Curves):
            layers.append(Layer(lid, name, "strands", obj.P, counts=obj.counts, color=HAIR if i == 0 else STEP1))
        elif hasattr(obj, "F"):
            color = (HAIR if "hair" in name.lower() else GARMENT) if i == 0 else HEAD
            # vertices no face uses would only widen the picture's frame
            used, F = np.unique(obj.F, return_inverse=True)
            layers.append(Layer(lid, name, "mesh", np.asarray(obj.V)[used], F.reshape(-1, 3), color, skin=(i > 0)))
        else:
            raise UnsupportedError(f"{p}: holds a {type(obj).__name__}; only meshes and curves can be drawn")
    page.results.append(Result("files", layers, [], {}, []))
    return page
