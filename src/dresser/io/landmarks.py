"""Landmark files (``--landmarks``): pairs of corresponding points on a source and a target head, in JSON."""

from __future__ import annotations

import json

from ..errors import FormatError
from .common import read_bytes


def read_landmarks(path):
    """Landmark pairs from JSON: ``[[source, target], ...]`` or ``{"pairs": [...]}``; each side a vertex index,
    ``{"triangle": t, "barycentric": [a, b, c]}`` or ``[x, y, z]``.

    Returns
    -------
    list of [source, target]
        As written; :func:`dresser.register.register` checks each side against its head.

    Raises
    ------
    FormatError
        The file is not UTF-8 JSON, or does not hold a list of pairs.
    """
    try:
        data = json.loads(read_bytes(path).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise FormatError(path, f"not JSON: {e}") from None
    pairs = data.get("pairs") if isinstance(data, dict) else data
    if not isinstance(pairs, list) or not all(isinstance(p, list) and len(p) == 2 for p in pairs):
        raise FormatError(path, "expected a list of [source, target] pairs")
    return pairs
