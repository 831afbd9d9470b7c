"""Skeleton JSON: ``bones`` (names), ``parents`` (indices, -1 for a root, or parent names), ``heads`` and
``tails`` (bone segment end points); every other key is kept and written back in its place."""

from __future__ import annotations

import json

import numpy as np

from ..errors import FormatError, UnsupportedError
from ..model import Skeleton
from .common import decode_text, read_bytes


def read(path, kind=None):
    text = decode_text(path, read_bytes(path))
    try:
        d = json.loads(text, parse_constant=lambda c: float("nan"))
    except json.JSONDecodeError as e:
        raise FormatError(path, f"invalid JSON: {e.msg}", line=e.lineno) from None
    if not isinstance(d, dict):
        raise FormatError(path, "a skeleton file holds a JSON object with bones, parents, heads and tails")
    missing = [k for k in ("bones", "parents", "heads", "tails") if k not in d]
    if missing:
        raise FormatError(path, f"skeleton JSON lacks {', '.join(missing)}")
    names = d["bones"]
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise FormatError(path, "'bones' must be a list of names")
    parents = d["parents"]
    if not isinstance(parents, list) or len(parents) != len(names):
        raise FormatError(path, f"'parents' must list one parent per bone ({len(names)})")
    by_name = all(p is None or isinstance(p, str) for p in parents)
    if by_name:
        lookup = {n: i for i, n in enumerate(names)}
        try:
            parents = [-1 if p is None or p == "" else lookup[p] for p in parents]
        except KeyError as e:
            raise FormatError(path, f"parent {e.args[0]!r} is not a bone of the file") from None
    elif not all(isinstance(p, int) and not isinstance(p, bool) for p in parents):
        raise FormatError(path, "'parents' must hold bone indices (-1 for a root) or bone names")
    arrays = {}
    for key in ("heads", "tails"):
        try:
            arr = np.asarray(d[key], dtype=np.float64)
        except (TypeError, ValueError):
            raise FormatError(path, f"'{key}' must be a list of [x, y, z] numbers") from None
        if arr.shape != (len(names), 3):
            raise FormatError(path, f"'{key}' has shape {arr.shape}, expected ({len(names)}, 3)")
        bad = ~np.isfinite(arr).all(axis=1)
        if bad.any():
            raise FormatError(path, f"'{key}' of bone {names[int(np.flatnonzero(bad)[0])]!r} is not finite")
        arrays[key] = arr
    extra = {k: v for k, v in d.items() if k not in ("bones", "parents", "heads", "tails")}
    meta = {"json_extra": extra, "json_key_order": list(d.keys()), "json_parents_by_name": by_name}
    return Skeleton(tuple(names), np.asarray(parents, np.int64), arrays["heads"], arrays["tails"], metadata=meta)


def _plain(v):
    if isinstance(v, dict):
        return {k: _plain(x) for k, x in v.items()}
    if isinstance(v, (list, tuple)):
        return [_plain(x) for x in v]
    if isinstance(v, np.ndarray):
        return v.tolist()
    return v


def write(path, skel, *, indent=None):
    if not isinstance(skel, Skeleton):
        raise UnsupportedError(f"{path}: skeleton JSON holds skeletons")
    meta = skel.metadata
    extra = _plain(meta.get("json_extra", {}))
    if meta.get("json_parents_by_name"):
        parents = [skel.names[p] if p >= 0 else None for p in skel.parents.tolist()]
    else:
        parents = skel.parents.tolist()
    core = {"bones": list(skel.names), "parents": parents, "heads": skel.heads.tolist(), "tails": skel.tails.tolist()}
    order = list(meta.get("json_key_order", ())) or list(core) + list(extra)
    out = {}
    for k in order:
        if k in core:
            out[k] = core[k]
        elif k in extra:
            out[k] = extra[k]
    for k in list(core) + list(extra):
        out.setdefault(k, core.get(k, extra.get(k)))
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write(json.dumps(out, indent=indent, allow_nan=False))
    return []
