"""Vertex lists (``--tight``): garment vertex indices, one integer a line (``#`` starts a comment) or a JSON list."""

from __future__ import annotations

import json

from ..errors import FormatError
from .common import decode_text, read_bytes


def read_tight(path):
    """Vertex indices from a file: one per line, or a JSON list.

    Returns
    -------
    list of int
        In the file's order, repeats kept; the caller checks them against its mesh.

    Raises
    ------
    FormatError
        The file cannot be read, or holds anything other than integers.
    """
    text = decode_text(path, read_bytes(path))
    try:
        if text.lstrip().startswith("["):
            values = json.loads(text)
        else:
            values = [int(line.split("#")[0]) for line in text.splitlines() if line.split("#")[0].strip()]
    except (ValueError, json.JSONDecodeError) as e:
        raise FormatError(path, f"tight vertices must be integers, one a line, or a JSON list ({e})") from None
    if not all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        raise FormatError(path, "tight vertices must be integers")
    return values
