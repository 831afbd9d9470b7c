"""Read-only containers used by the data model (safe to share and to pickle to worker processes)."""

from __future__ import annotations

import numpy as np


class FrozenDict(dict):
    """A ``dict`` that refuses mutation and pickles as a plain mapping."""

    def _refuse(self, *args, **kwargs):
        raise TypeError("dresser data objects are immutable: build a new one (dataclasses.replace)")

    __setitem__ = __delitem__ = clear = pop = popitem = setdefault = update = _refuse  # type: ignore[assignment]
    __ior__ = _refuse  # type: ignore[assignment]

    def __reduce__(self):
        return (FrozenDict, (dict(self),))

    def __hash__(self):  # dataclass(frozen) eq/hash: identity is enough for a container of arrays
        return id(self)


def readonly(a, dtype=None, ndim=None, name="array"):
    """Return a read-only view of ``a`` converted to ``dtype`` (no copy when it already fits).

    The caller's array keeps its own flags: only the view is locked.
    """
    arr = np.asarray(a, dtype=dtype)
    if ndim is not None and arr.ndim != ndim:
        from ..errors import ValidationError

        raise ValidationError(f"{name} must have {ndim} dimension(s), got shape {arr.shape}")
    view = arr.view()
    view.flags.writeable = False
    return view


def freeze_arrays(d, name):
    """Freeze a mapping of name -> array-like into a FrozenDict of read-only arrays."""
    if d is None:
        return FrozenDict()
    out = {}
    for key, value in d.items():
        if not isinstance(key, str) or not key:
            from ..errors import ValidationError

            raise ValidationError(f"{name}: attribute names must be non-empty strings, got {key!r}")
        arr = np.asarray(value)
        if arr.dtype == object:
            from ..errors import ValidationError

            raise ValidationError(f"{name}[{key!r}]: attributes must be numeric or string arrays, got objects")
        out[key] = readonly(arr)
    return FrozenDict(out)


def freeze_meta(d):
    """Deep-freeze JSON-like metadata (dicts become FrozenDict, lists become tuples)."""
    if isinstance(d, dict):
        return FrozenDict({k: freeze_meta(v) for k, v in d.items()})
    if isinstance(d, (list, tuple)):
        return tuple(freeze_meta(v) for v in d)
    if isinstance(d, np.ndarray):
        return readonly(d)
    return d
