"""Looking values up in an ascending array: roots among point indices, half-edge keys, sparse pattern entries."""

from __future__ import annotations

import numpy as np


def find_sorted(keys, queries):
    """(position (q,) int64, found (q,) bool) of every value of ``queries`` in the ascending array ``keys``:
    ``keys[position] == query`` where found; elsewhere position is some valid index (or 0 for empty ``keys``) and
    must not be used."""
    keys = np.asarray(keys)
    queries = np.asarray(queries)
    if keys.size == 0:
        return np.zeros(queries.shape, np.int64), np.zeros(queries.shape, bool)
    pos = np.minimum(np.searchsorted(keys, queries), keys.size - 1)
    return pos, keys[pos] == queries
