"""What a saved binding may hold: the classes, their fields and the checks on every value.

A binding file is untrusted data (it travels between machines). Its tree (:mod:`dresser.binding_file`) is decoded
against this schema alone: every object node must be the class the schema expects at that place (its name is a key
of a fixed table; nothing is imported, constructed or called by a name the file gives), with exactly the declared
fields, built by setting them. Every array is checked before anything uses it: its dtype, its shape (named sizes
that must agree across the whole binding and with the inputs it was made from), finite values, value ranges, and for
index arrays the range of the size they index; sparse matrices for their structure (pointers that start at 0,
never decrease and end at the number of entries, indices inside the matrix); numbers and options for their valid
ranges (those of the command line where it has the option). Then each class's own relations are checked and what it
rebuilds on loading (:attr:`_unsaved` and ``_rebuild_unsaved``) is rebuilt from the checked fields.

Classes are named in a file by the short names of this table (``"HairBinding"``, ``"Cage"``): the name says which
spec applies, never where a class lives. Sizes are named: ``"points"`` is global (one value for the whole binding),
``".F"`` is local to one object (a surface's triangle count) unless the field that holds the object maps it onto a
global one (``Obj("surface", {".F": "skin_F"})``).

A check that fails raises :class:`dresser.errors.FormatError` naming the file and the field: ``binding.cage.T: values
up to 36151, expected below 36151 (cage_V)``.
"""

from __future__ import annotations

import math

import numpy as np
import scipy.sparse as sp

from .errors import FormatError

#: dtypes an array of a binding may have (numbers and booleans only)
DTYPES = {"f8": np.float64, "f4": np.float32, "i8": np.int64, "i4": np.int32, "b1": np.bool_, "i1": np.int8,
          "u1": np.uint8}
#: numpy scalar types a tree may name ($np, $type)
NP_TYPES = {t.__name__: t for t in (np.float64, np.float32, np.int64, np.int32, np.int16, np.int8, np.uint8,
                                    np.uint32, np.uint64, np.bool_)}
MAX_DEPTH = 40  # nesting of the tree (a binding's is below 12)
#: no number of a binding is larger in magnitude (far beyond any geometry's value in any unit; products and cubes of
#: such numbers stay finite, where 1e300 would overflow on the first multiplication)
MAX_MAGNITUDE = 1e30
MAX_ITEMS = 1_000_000  # elements of any one list, tuple or dict of the tree


class Invalid(Exception):
    """A value that does not match its spec (turned into a FormatError naming the file and the field)."""


# ---------------------------------------------------------------------------------------------------------------------
# the decoding context: the file's arrays, the inputs, the named sizes, the checks waiting for a size

class Scope:
    """Named sizes: global ones live in the root scope, ``.name`` ones in the object's own scope unless mapped."""

    def __init__(self, parent=None, alias=None):
        self.parent, self.alias, self.dims = parent, dict(alias or {}), {}

    def resolve(self, name):
        """(scope, name) where ``name`` is stored."""
        if name in self.alias:
            return self.parent.resolve(self.alias[name])
        if name.startswith(".") or self.parent is None:
            return self, name
        return self.parent.resolve(name)

    def get(self, name):
        scope, key = self.resolve(name)
        return scope.dims.get(key)

    def bind(self, name, value, what):
        scope, key = self.resolve(name)
        value = int(value)
        have = scope.dims.get(key)
        if have is None:
            scope.dims[key] = value
        elif have != value:
            raise Invalid(f"{what} {value}, expected {have} ({key.lstrip('.')})")


class Context:
    """One decoding: ``arrays`` name -> array (read or mapped, its .npy header checked), ``inputs`` name -> object,
    ``budget`` the bytes the binding's arrays may take in all, ``pending`` factorizations already started."""

    def __init__(self, path, arrays, inputs, budget, pending=None, factor=None):
        self.path, self.arrays, self.inputs = path, arrays, inputs
        self.budget = budget
        self.pending = pending or {}
        self.factor = factor  # (node, matrix) -> the factorization of a $cholesky node not started before
        self.schema = {}  # class name -> ClassSpec (see load_tree)
        self.root = Scope()
        self.waiting = []  # (scope, size name, check, where): index checks whose size is not known yet
        self.used = set()  # the entries the tree refers to
        self.nodes = 0
        self.trace = None  # {entry: {"where", "index"}} where asked (the fuzzing campaign: which entry indexes what)
        self._entry = {}  # id(array) -> its entry, while tracing

    def fail(self, where, what):
        raise FormatError(self.path, f"not a valid dresser binding: {where}: {what}")

    def spend(self, nbytes, where):
        self.budget -= int(nbytes)
        if self.budget < 0:
            self.fail(where, "holds more data than a binding of these inputs can")

    def later(self, scope, name, check, where):
        """Run ``check(size)`` once the size ``name`` is known (now if it is)."""
        value = scope.get(name)
        if value is not None:
            check(value)
        else:
            self.waiting.append((scope, name, check, where))

    def settle(self, start=0, allow=None):
        """Run the waiting checks from ``start`` on whose sizes are known now. Those whose size is still unknown stay
        waiting where ``allow`` is None or names it; otherwise that is an error (a check that must run by now)."""
        left = self.waiting[:start]
        for scope, name, check, where in self.waiting[start:]:
            value = scope.get(name)
            if value is not None:
                try:
                    check(value)
                except Invalid as e:
                    self.fail(where, e)
            elif allow is None or name.lstrip(".") in allow:
                left.append((scope, name, check, where))
            else:
                self.fail(where, f"its size {name.lstrip('.')} is not given anywhere")
        self.waiting = left


# ---------------------------------------------------------------------------------------------------------------------
# specs: each decodes one node of the tree into a checked value

class Spec:
    optional = False

    def decode(self, node, ctx, scope, where):
        if node is None and self.optional:
            return None
        if node is None:
            ctx.fail(where, "is missing (null)")
        return self.value(node, ctx, scope, where)

    def value(self, node, ctx, scope, where):
        raise NotImplementedError


def _number(node):
    """A plain number node: int, {"$float": text} or {"$np": type, "v": value} (as a numpy scalar)."""
    if isinstance(node, bool):
        raise Invalid("a boolean where a number belongs")
    if isinstance(node, int):
        return node
    if isinstance(node, dict) and set(node) == {"$float"} and isinstance(node["$float"], str):
        if len(node["$float"]) > 40:
            raise Invalid("a number written with too many characters")
        try:
            return float(node["$float"])
        except ValueError:
            raise Invalid(f"{node['$float']!r} is not a number") from None
    if isinstance(node, dict) and set(node) == {"$np", "v"}:
        typ = NP_TYPES.get(node["$np"]) if isinstance(node["$np"], str) else None
        v = node["v"]
        if typ is None or isinstance(v, bool) and typ is not np.bool_ or not isinstance(v, (int, str, bool)):
            raise Invalid(f"a numpy number of type {str(node['$np'])[:40]!r}")
        if isinstance(v, str) and len(v) > 40:
            raise Invalid("a number written with too many characters")
        try:
            if np.issubdtype(typ, np.floating):
                return typ(float(v))
            if np.issubdtype(typ, np.integer):
                if isinstance(v, str):
                    raise ValueError
                info = np.iinfo(typ)
                if not info.min <= v <= info.max:
                    raise ValueError
            return typ(v)
        except (ValueError, OverflowError):
            raise Invalid(f"{str(v)[:40]!r} is not a {node['$np']}") from None
    raise Invalid("not a number")


class Num(Spec):
    """A number: ``integer`` or float, finite, within [low, high] (``strict``: above low), optionally binding the
    size ``dim``; ``choices`` lists the only values allowed."""

    def __init__(self, integer=False, low=None, high=None, strict=False, dim=None, optional=False, choices=None):
        self.integer, self.low, self.high, self.strict, self.dim = integer, low, high, strict, dim
        self.optional, self.choices = optional, choices

    def value(self, node, ctx, scope, where):
        try:
            v = _number(node)
        except Invalid as e:
            ctx.fail(where, e)
        if self.integer and not isinstance(v, (int, np.integer)):
            ctx.fail(where, f"{v!r} where an integer belongs")
        if not math.isfinite(float(v)) or abs(float(v)) > MAX_MAGNITUDE:
            ctx.fail(where, f"{v!r} is not finite" if not math.isfinite(float(v)) else
                     f"{v!r}, larger than any number of a binding")
        low, high = self._bound(self.low, scope), self._bound(self.high, scope)
        if low is not None and (v <= low if self.strict else v < low) or high is not None and v > high:
            need = " and ".join(s for s in (low is not None and f"{'>' if self.strict else '>='} {low:g}",
                                            high is not None and f"<= {high:g}") if s)
            ctx.fail(where, f"{v!r}, expected a number {need}")
        if self.choices is not None and v not in self.choices:
            ctx.fail(where, f"{v!r}, expected one of {', '.join(map(repr, self.choices))}")
        if self.dim is not None:
            try:
                scope.bind(self.dim, v, "the value")
            except Invalid as e:
                ctx.fail(where, e)
        return v

    @staticmethod
    def _bound(b, scope):
        return b(scope) if callable(b) else b


class Bool(Spec):
    def __init__(self, optional=False):
        self.optional = optional

    def value(self, node, ctx, scope, where):
        if not isinstance(node, bool):
            ctx.fail(where, "expected true or false")
        return node


class Str(Spec):
    def __init__(self, optional=False, choices=None, max_len=4096):
        self.optional, self.choices, self.max_len = optional, choices, max_len

    def value(self, node, ctx, scope, where):
        if not isinstance(node, str) or len(node) > self.max_len:
            ctx.fail(where, f"expected a text of at most {self.max_len} characters")
        if self.choices is not None and node not in self.choices:
            ctx.fail(where, f"{node[:60]!r}, expected one of {', '.join(map(repr, self.choices))}")
        return node


class Either(Spec):
    """The first of ``specs`` whose node kind fits (a text or a list of texts, say)."""

    def __init__(self, *specs, optional=False):
        self.specs, self.optional = specs, optional

    def value(self, node, ctx, scope, where):
        for spec in self.specs:
            if spec.fits(node):
                return spec.decode(node, ctx, scope, where)
        ctx.fail(where, "a value of another kind than the binding holds here")


def _fits(spec, node):
    return {Str: isinstance(node, str), Bool: isinstance(node, bool)}.get(type(spec), isinstance(node, (list, dict)))


Str.fits = Bool.fits = lambda self, node: _fits(self, node)


class Plain(Spec):
    """Report data (timings, statistics, how the skin was chosen): texts, numbers, booleans, None, and lists,
    tuples and dicts of them; no arrays and no objects. Used only for what the report prints."""

    def __init__(self, kind=None, optional=False):
        self.kind, self.optional = kind, optional

    def fits(self, node):
        return True

    def decode(self, node, ctx, scope, where, depth=0):
        if node is None and self.optional:
            return None
        out = self._decode(node, ctx, scope, where, depth)
        if depth == 0 and self.kind is not None and not isinstance(out, self.kind):
            ctx.fail(where, f"expected a {self.kind.__name__}")
        return out

    def _decode(self, node, ctx, scope, where, depth=0):
        if depth > MAX_DEPTH:
            ctx.fail(where, "nested too deeply")
        ctx.nodes += 1
        if node is None or isinstance(node, (bool, str)):
            return node
        if isinstance(node, int):
            return node
        if isinstance(node, list):
            _count(ctx, node, where)
            return [self._decode(x, ctx, scope, where, depth + 1) for x in node]
        if isinstance(node, dict):
            keys = set(node)
            if keys == {"$float"} or keys == {"$np", "v"}:
                try:
                    return _number(node)
                except Invalid as e:
                    ctx.fail(where, e)
            if keys == {"$tuple"} and isinstance(node["$tuple"], list):
                _count(ctx, node["$tuple"], where)
                return tuple(self._decode(x, ctx, scope, where, depth + 1) for x in node["$tuple"])
            if keys == {"$dict"} and isinstance(node["$dict"], list):
                _count(ctx, node["$dict"], where)
                out = {}
                for item in node["$dict"]:
                    if not isinstance(item, list) or len(item) != 2:
                        ctx.fail(where, "a damaged dict")
                    k = self._decode(item[0], ctx, scope, where, depth + 1)
                    if isinstance(k, list):
                        k = tuple(k)
                    if not isinstance(k, (str, int, float, bool, tuple, type(None))) or isinstance(k, tuple) and any(
                            isinstance(x, (list, dict)) for x in k):
                        ctx.fail(where, "a dict key that is not a text or a number")
                    out[k] = self._decode(item[1], ctx, scope, where, depth + 1)
                return out
        ctx.fail(where, "holds something other than report data (texts, numbers, lists)")


def _count(ctx, items, where):
    if len(items) > MAX_ITEMS:
        ctx.fail(where, f"{len(items)} items, more than a binding holds")


class Record(Spec):
    """A dict with text keys: ``fields`` name -> spec (every one present), others decoded by ``extra`` (refused
    without it)."""

    def __init__(self, fields, extra=None, optional=False, required=None, check=None):
        self.fields, self.extra, self.optional, self.check = fields, extra, optional, check
        self.required = set(fields) if required is None else set(required)

    def value(self, node, ctx, scope, where):
        if not isinstance(node, dict) or set(node) != {"$dict"} or not isinstance(node["$dict"], list):
            ctx.fail(where, "expected a dict")
        _count(ctx, node["$dict"], where)
        out = {}
        for item in node["$dict"]:
            if not isinstance(item, list) or len(item) != 2 or not isinstance(item[0], str):
                ctx.fail(where, "a dict key that is not a text")
            key, v = item
            spec = self.fields.get(key, self.extra)
            if spec is None:
                ctx.fail(where, f"holds {key[:60]!r}, which a binding does not have")
            if key in out:
                ctx.fail(where, f"holds {key[:60]!r} twice")
            out[key] = spec.decode(v, ctx, scope, f"{where}[{key[:60]!r}]")
        missing = sorted(self.required - set(out))
        if missing:
            ctx.fail(where, f"has no {missing[0]!r}")
        if self.check is not None:
            try:
                self.check(out)
            except Invalid as e:
                ctx.fail(where, e)
        return out


class Tuple(Spec):
    """A tuple of fixed length, one spec per item; ``local``: each decoded in a scope of its own."""

    def __init__(self, items, optional=False, local=False):
        self.items, self.optional, self.local = items, optional, local

    def value(self, node, ctx, scope, where):
        if not isinstance(node, dict) or set(node) != {"$tuple"} or not isinstance(node["$tuple"], list):
            ctx.fail(where, f"expected a tuple of {len(self.items)}")
        if len(node["$tuple"]) != len(self.items):
            ctx.fail(where, f"a tuple of {len(node['$tuple'])}, expected {len(self.items)}")
        inner = Scope(scope) if self.local else scope
        return tuple(s.decode(x, ctx, inner, f"{where}[{i}]") for i, (s, x) in enumerate(zip(self.items,
                                                                                            node["$tuple"])))


class Seq(Spec):
    """A tuple (``list_``: a list) of any length up to ``max_len`` (a number, or a size name) of ``item``s;
    ``dim`` binds its length; ``local``: each item decoded in a scope of its own."""

    def __init__(self, item, max_len=None, dim=None, list_=False, local=False, optional=False):
        self.item, self.max_len, self.dim, self.list_, self.local = item, max_len, dim, list_, local
        self.optional = optional

    def fits(self, node):
        return isinstance(node, list) if self.list_ else isinstance(node, dict) and set(node) == {"$tuple"}

    def value(self, node, ctx, scope, where):
        if self.list_:
            items = node if isinstance(node, list) else None
        else:
            ok = isinstance(node, dict) and set(node) == {"$tuple"} and isinstance(node["$tuple"], list)
            items = node["$tuple"] if ok else None
        if items is None:
            ctx.fail(where, f"expected a {'list' if self.list_ else 'tuple'}")
        _count(ctx, items, where)
        limit = scope.get(self.max_len) if isinstance(self.max_len, str) else self.max_len
        if limit is not None and len(items) > limit:
            ctx.fail(where, f"{len(items)} items, expected at most {limit}")
        if self.dim is not None:
            try:
                scope.bind(self.dim, len(items), "length")
            except Invalid as e:
                ctx.fail(where, e)
        out = [self.item.decode(x, ctx, Scope(scope) if self.local else scope, f"{where}[{i}]")
               for i, x in enumerate(items)]
        return out if self.list_ else tuple(out)


class Map(Spec):
    """A dict of at most ``max_items`` entries, keys and values by their specs."""

    def __init__(self, key, value, max_items=64, optional=False):
        self.key, self.val, self.max_items, self.optional = key, value, max_items, optional

    def value(self, node, ctx, scope, where):
        if not isinstance(node, dict) or set(node) != {"$dict"} or not isinstance(node["$dict"], list):
            ctx.fail(where, "expected a dict")
        if len(node["$dict"]) > self.max_items:
            ctx.fail(where, f"{len(node['$dict'])} entries, expected at most {self.max_items}")
        out = {}
        for i, item in enumerate(node["$dict"]):
            if not isinstance(item, list) or len(item) != 2:
                ctx.fail(where, "a damaged dict")
            k = self.key.decode(item[0], ctx, scope, f"{where} key {i}")
            if k in out:
                ctx.fail(where, f"holds the key {k!r} twice")
            out[k] = self.val.decode(item[1], ctx, Scope(scope), f"{where}[{k!r}]")  # its own local sizes
        return out


class Arr(Spec):
    """An array: ``dtype`` (a key of :data:`DTYPES`, or a tuple of them), ``shape`` (ints, size names, or None for
    any length), finite values (floats, within :data:`MAX_MAGNITUDE`), values within [low, high]; ``index``: the
    values index the size of that name (``neg1``: -1 allowed too, for 'none'); ``perm``: a permutation of its own
    length; ``ascending``: values never decrease; ``near``: points (rows of the last axis) within the inputs' box
    grown by its diagonal."""

    def __init__(self, dtype, shape, index=None, neg1=False, low=None, high=None, strict_low=False, finite=True,
                 perm=False, ascending=False, near=False, optional=False):
        self.near = near
        self.dtypes = (dtype,) if isinstance(dtype, str) else tuple(dtype)
        self.shape, self.index, self.neg1, self.low, self.high = tuple(shape), index, neg1, low, high
        self.strict_low, self.finite, self.perm, self.ascending, self.optional = strict_low, finite, perm, \
            ascending, optional

    def value(self, node, ctx, scope, where):
        a = array_node(node, ctx, where, self.shape, scope)
        check_array(a, self, ctx, scope, where)
        return a


def array_node(node, ctx, where, shape=None, scope=None):
    """The array a node stores: an entry ({"$a": key}, optionally {"as": "int64"} for int32 stored), an arithmetic
    sequence ({"$arange": [start, step, n]}) or a mostly-zero float array ({"$zeros": n, "at": ..., "v": ...});
    sizes are checked against the budget (and the expected length where known) before anything is allocated."""
    if not isinstance(node, dict):
        ctx.fail(where, "expected an array")
    keys = set(node)
    if "$a" in node and keys <= {"$a", "as"}:
        key = node["$a"]
        if not isinstance(key, str) or key not in ctx.arrays:
            ctx.fail(where, f"refers to the entry {str(key)[:40]!r}, which the file does not hold")
        ctx.used.add(key)
        a = ctx.arrays[key]
        if "as" in node:
            if node["as"] != "int64" or a.dtype != np.int32:
                ctx.fail(where, f"an entry of {a.dtype} stored for {str(node['as'])[:20]!r}")
            ctx.spend(a.size * 8, where)
            a = a.astype(np.int64)
        if ctx.trace is not None:
            ctx._entry[id(a)] = key
            ctx.trace.setdefault(key, {"where": where, "index": None})
        return a
    if "$arange" in node and keys == {"$arange", "dtype"}:
        typ = _np_type(node.get("dtype"), ctx, where, integer=True)
        spec = node["$arange"]
        if not isinstance(spec, list) or len(spec) != 3 or not all(isinstance(x, int) and not isinstance(x, bool)
                                                                   for x in spec):
            ctx.fail(where, "a damaged arithmetic sequence")
        start, step, n = spec
        _check_length(n, typ, ctx, where, shape, scope)
        info = np.iinfo(typ)
        last = start + step * (n - 1) if n else start
        if not (info.min <= start <= info.max and info.min <= last <= info.max):
            ctx.fail(where, f"an arithmetic sequence beyond the range of {typ.__name__}")
        return np.arange(start, start + step * n, step, typ) if step else np.full(n, start, typ)
    if "$zeros" in node and keys == {"$zeros", "dtype", "at", "v"}:
        typ = _np_type(node.get("dtype"), ctx, where, integer=False)
        n = node["$zeros"]
        if not isinstance(n, int) or isinstance(n, bool):
            ctx.fail(where, "a damaged mostly-zero array")
        _check_length(n, typ, ctx, where, shape, scope)
        at = array_node(node["at"], ctx, where + " (places)")
        v = array_node(node["v"], ctx, where + " (values)")
        if at.ndim != 1 or v.ndim != 1 or at.size != v.size or at.dtype.kind not in "iu" or v.dtype != typ:
            ctx.fail(where, "a damaged mostly-zero array")
        if at.size and (int(at.min()) < 0 or int(at.max()) >= n):
            ctx.fail(where, f"places up to {int(at.max())} in an array of {n}")
        out = np.zeros(n, typ)
        out[at] = v
        return out
    ctx.fail(where, "expected an array")


def _np_type(name, ctx, where, integer):
    typ = NP_TYPES.get(name) if isinstance(name, str) else None
    if typ is None or typ is np.bool_ or np.issubdtype(typ, np.integer) != integer:
        ctx.fail(where, f"an array of type {str(name)[:40]!r} in this form")
    return typ


def _check_length(n, typ, ctx, where, shape, scope):
    if n < 0:
        ctx.fail(where, f"a length of {n}")
    if shape is not None and scope is not None and len(shape) == 1:
        want = shape[0] if isinstance(shape[0], int) else scope.get(shape[0]) if isinstance(shape[0], str) else None
        if want is not None and n != want:
            ctx.fail(where, f"{n} items, expected {want} ({str(shape[0]).lstrip('.')})")
    ctx.spend(n * np.dtype(typ).itemsize, where)


def check_array(a, spec, ctx, scope, where):
    """Check ``a`` against the :class:`Arr` ``spec`` (index ranges once their size is known)."""
    if a.dtype.str[1:] not in spec.dtypes or a.dtype.byteorder not in "=|<":
        ctx.fail(where, f"an array of {a.dtype}, expected {' or '.join(np.dtype(DTYPES[d]).name for d in spec.dtypes)}")
    if a.ndim != len(spec.shape):
        ctx.fail(where, f"an array of shape {a.shape}, expected {len(spec.shape)} dimensions")
    for n, want in zip(a.shape, spec.shape):
        if isinstance(want, int):
            if n != want:
                ctx.fail(where, f"an array of shape {a.shape}, expected {want} in one dimension")
        elif isinstance(want, str):
            try:
                scope.bind(want, n, f"an array of shape {a.shape}:")
            except Invalid as e:
                ctx.fail(where, e)
    if a.size == 0:
        return
    if a.dtype.kind == "f":
        if spec.finite:
            lo, hi = a.min(), a.max()  # NaN makes both NaN: it fails the comparisons below
            if not (-MAX_MAGNITUDE <= lo and hi <= MAX_MAGNITUDE):
                ctx.fail(where, "holds values that are not finite" if not np.isfinite(a).all() else
                         f"holds values up to {max(abs(lo), abs(hi)):.3g}, larger than any number of a binding")
        if spec.near:
            box = scope.get("box")
            lo, hi = a.reshape(-1, a.shape[-1]).min(axis=0), a.reshape(-1, a.shape[-1]).max(axis=0)
            if (lo < box[0]).any() or (hi > box[1]).any():
                ctx.fail(where, "holds points far outside the inputs it was made from")
    if spec.low is not None or spec.high is not None:
        lo, hi = a.min(), a.max()
        if spec.low is not None and (lo <= spec.low if spec.strict_low else lo < spec.low) or \
                spec.high is not None and hi > spec.high:
            ctx.fail(where, f"values from {lo} to {hi}, expected {'above' if spec.strict_low else 'at least'} "
                            f"{spec.low}" + ("" if spec.high is None else f" and at most {spec.high}"))
    if spec.ascending and a.ndim == 1 and (np.diff(a) < 0).any():
        ctx.fail(where, "values that decrease, expected ascending")
    if spec.index is not None or spec.perm:
        lo, hi = int(a.min()), int(a.max())
        floor = -1 if spec.neg1 else 0
        if lo < floor:
            ctx.fail(where, f"index {lo}, expected {floor} or more")
        if spec.perm:
            if lo != 0 or hi != a.size - 1 or np.bincount(a, minlength=a.size).max() != 1:
                ctx.fail(where, f"not a permutation of 0 to {a.size - 1}")
        if spec.index is not None:
            name = spec.index

            key = ctx._entry.get(id(a)) if ctx.trace is not None else None

            def in_range(size, hi=hi, name=name):
                if key is not None:
                    ctx.trace[key]["index"] = int(size)
                if hi >= size:
                    raise Invalid(f"index {hi}, expected below {size} ({name.lstrip('.')})")

            try:
                ctx.later(scope, name, in_range, where)
            except Invalid as e:
                ctx.fail(where, e)


class Sparse(Spec):
    """A scipy sparse matrix in ``fmt`` ('csr' or 'csc') of ``shape`` (size names or ints), entries of ``dtype``,
    finite; its structure checked before scipy or a solver sees it."""

    def __init__(self, fmt, shape, dtype="f8", optional=False):
        self.fmt, self.shape, self.dtype, self.optional = fmt, tuple(shape), dtype, optional

    def value(self, node, ctx, scope, where):
        if not isinstance(node, dict) or set(node) != {"$sparse", "shape", "data", "indices", "indptr"}:
            ctx.fail(where, "expected a sparse matrix")
        if node["$sparse"] != self.fmt:
            ctx.fail(where, f"a sparse matrix in {str(node['$sparse'])[:10]!r}, expected {self.fmt}")
        shape = node["shape"]
        if not isinstance(shape, list) or len(shape) != 2 or not all(isinstance(x, int) and not isinstance(x, bool)
                                                                     and 0 <= x < 2 ** 31 for x in shape):
            ctx.fail(where, "a sparse matrix of a damaged shape")
        for n, want in zip(shape, self.shape):
            try:
                if isinstance(want, int):
                    if n != want:
                        raise Invalid(f"a {shape[0]} x {shape[1]} matrix, expected {want} in one dimension")
                else:
                    scope.bind(want, n, f"a {shape[0]} x {shape[1]} matrix:")
            except Invalid as e:
                ctx.fail(where, e)
        parts = [array_node(node[k], ctx, f"{where} ({k})") for k in ("data", "indices", "indptr")]
        return sparse_matrix(self.fmt, tuple(shape), *parts, dtype=self.dtype, ctx=ctx, where=where)


def sparse_matrix(fmt, shape, data, indices, indptr, *, dtype="f8", ctx, where):
    """A CSR or CSC matrix from its arrays, after checking that they make one: 1-D index arrays of int32 or int64,
    ``indptr`` of (major + 1,) from 0, never decreasing, to the number of entries, ``indices`` below the minor size,
    ``data`` finite and as long as ``indices``."""
    major, minor = (shape[0], shape[1]) if fmt == "csr" else (shape[1], shape[0])
    if data.dtype != DTYPES[dtype] or data.ndim != 1:
        ctx.fail(where, f"sparse entries of {data.dtype} {data.shape}, expected 1-D {np.dtype(DTYPES[dtype]).name}")
    for name, a in (("indices", indices), ("indptr", indptr)):
        if a.ndim != 1 or a.dtype not in (np.int32, np.int64):
            ctx.fail(where, f"sparse {name} of {a.dtype} {a.shape}, expected 1-D int32 or int64")
    if indptr.size != major + 1:
        ctx.fail(where, f"{indptr.size} index pointers for {major} {'rows' if fmt == 'csr' else 'columns'}")
    if indices.size != data.size:
        ctx.fail(where, f"{indices.size} indices for {data.size} entries")
    if int(indptr[0]) != 0 or int(indptr[-1]) != data.size or (major and (np.diff(indptr) < 0).any()):
        ctx.fail(where, "index pointers that do not run from 0 up to the number of entries")
    if ctx.trace is not None and id(indices) in ctx._entry:
        ctx.trace[ctx._entry[id(indices)]]["index"] = int(minor)
    if indices.size and (int(indices.min()) < 0 or int(indices.max()) >= minor):
        ctx.fail(where, f"indices from {int(indices.min())} to {int(indices.max())}, expected 0 to {minor - 1}")
    if data.dtype.kind == "f" and data.size and not (-MAX_MAGNITUDE <= data.min() and data.max() <= MAX_MAGNITUDE):
        ctx.fail(where, "entries that are not finite" if not np.isfinite(data).all() else
                 "entries larger than any number of a binding")
    ctor = sp.csr_matrix if fmt == "csr" else sp.csc_matrix
    return ctor((data, indices, indptr), shape=shape)


class Type(Spec):
    """A numpy scalar type named by ``{"$type": name}``, one of ``choices``."""

    def __init__(self, choices, optional=False):
        self.choices, self.optional = choices, optional

    def value(self, node, ctx, scope, where):
        name = node.get("$type") if isinstance(node, dict) and set(node) == {"$type"} else None
        if name not in self.choices:
            ctx.fail(where, f"the type {str(name)[:40]!r}, expected one of {', '.join(self.choices)}")
        return NP_TYPES[name]


class Input(Spec):
    """The object read from one of the binding's input files (``{"$input": name}``)."""

    def __init__(self, name):
        self.name = name

    def value(self, node, ctx, scope, where):
        if not isinstance(node, dict) or set(node) != {"$input"} or node["$input"] != self.name:
            ctx.fail(where, f"expected the {self.name.replace('_', ' ')}")
        if self.name not in ctx.inputs:
            ctx.fail(where, f"refers to the {self.name.replace('_', ' ')}, which this run does not give")
        return ctx.inputs[self.name]


class Factor(Spec):
    """A sparse Cholesky factorization stored as its matrix (``{"$cholesky": sparse}``; ``{"$qdldl": sparse}`` where
    qdldl's own was used), of ``shape``; factored again on loading (``cage``: the cage's system, see
    :func:`dresser.deform.factor_process.factor_cage_system`), or taken from the factorization started earlier."""

    def __init__(self, shape, cage=False):
        self.matrix = Sparse("csc", shape)
        self.cage = cage

    def value(self, node, ctx, scope, where):
        if not isinstance(node, dict) or len(node) != 1 or next(iter(node)) not in ("$cholesky", "$qdldl"):
            ctx.fail(where, "expected a factorization")
        kind = next(iter(node))
        A = self.matrix.decode(node[kind], ctx, scope, where)
        if A.shape[0] != A.shape[1] or A.shape[0] == 0:
            ctx.fail(where, f"a factorization of a {A.shape[0]} x {A.shape[1]} matrix")
        started = ctx.pending.pop(id(node), None)
        try:
            if started is not None:
                return started.result()
            return ctx.factor(kind, A, self.cage)
        except (ValueError, RuntimeError, np.linalg.LinAlgError, ArithmeticError) as e:
            ctx.fail(where, f"its matrix cannot be factored ({' '.join(str(e).split())[:120]})")


class Obj(Spec):
    """One of dresser's own objects, the class ``name`` (a key of the schema), its local sizes mapped by
    ``alias``."""

    def __init__(self, name, alias=None, optional=False):
        self.names = (name,) if isinstance(name, str) else tuple(name)
        self.alias, self.optional = alias or {}, optional

    def value(self, node, ctx, scope, where):
        if not isinstance(node, dict) or "$obj" not in node or not set(node) <= {"$obj", "fields", "skipped"}:
            ctx.fail(where, "expected an object")
        name = node["$obj"]
        if name not in self.names:
            ctx.fail(where, f"names the class {str(name)[:80]!r}, expected {' or '.join(map(repr, self.names))}")
        return ctx.schema[name].build(node, ctx, Scope(scope, self.alias), where)


class ClassSpec:
    """A class a binding may hold: ``cls`` (the class object itself), ``fields`` name -> spec (each stored one
    present, nothing else), ``defaults`` name -> the value of a field it leaves out (a fresh one per object, from
    a callable), and the fields the class itself lists in ``_unsaved`` and rebuilds in ``_rebuild_unsaved`` from
    the checked rest; ``check(obj, scope)`` its relations (raising :class:`Invalid`) before that rebuild,
    ``after(obj, scope)`` those that need the rebuilt fields, ``rebuilt_sizes`` the sizes only its rebuild gives."""

    def __init__(self, cls, fields, defaults=None, check=None, after=None, rebuilt_sizes=()):
        self.cls, self.fields, self.defaults = cls, fields, dict(defaults or {})
        self.unsaved = frozenset(getattr(cls, "_unsaved", ()))
        self.check, self.after, self.rebuilt_sizes = check, after, tuple(rebuilt_sizes)

    def build(self, node, ctx, scope, where):
        fields = node.get("fields", {})
        skipped = node.get("skipped", [])
        if not isinstance(fields, dict) or not isinstance(skipped, list):
            ctx.fail(where, "a damaged object")
        extra = sorted(set(fields) - set(self.fields), key=str)
        if extra:
            ctx.fail(where, f"holds the field {str(extra[0])[:60]!r}, which a {self.cls.__name__} does not have")
        if not all(isinstance(k, str) for k in skipped) or not set(skipped) <= self.unsaved | set(self.defaults) \
                or len(set(skipped)) != len(skipped):
            ctx.fail(where, f"leaves out fields a {self.cls.__name__} does not leave out")
        missing = sorted(set(self.fields) - set(fields))
        if missing:
            ctx.fail(where, f"has no field {missing[0]!r}")
        obj = object.__new__(self.cls)
        start = len(ctx.waiting)
        for k in sorted(self.fields):  # every object's fields decoded in one order, whatever the file's
            object.__setattr__(obj, k, self.fields[k].decode(fields[k], ctx, scope, f"{where}.{k}"))
        for k, make in self.defaults.items():
            object.__setattr__(obj, k, make())
        # an object that rebuilds something from its fields has every index among them checked first
        ctx.settle(start, allow=self.rebuilt_sizes if self.unsaved else None)
        try:
            if self.check is not None:
                self.check(obj, scope)
            if self.unsaved:  # what the class leaves out of a saved binding, it rebuilds from the checked rest
                obj._rebuild_unsaved()
            if self.after is not None:
                self.after(obj, scope)
        except Invalid as e:
            ctx.fail(where, e)
        except (ValueError, ArithmeticError, np.linalg.LinAlgError) as e:
            ctx.fail(where, f"cannot be completed ({' '.join(str(e).split())[:120]})")
        ctx.settle(start)
        return obj


def decode(tree, ctx, root):
    """The binding the ``tree`` stores, its root class ``root`` (a key of ``ctx.schema``), every check passed."""
    _check_depth(tree, ctx)
    obj = Obj(root).decode(tree, ctx, ctx.root, "binding")
    ctx.settle(0, allow=())
    return obj


def _check_depth(tree, ctx):
    """Refuse a tree nested deeper than :data:`MAX_DEPTH` or with more than a few million nodes, before decoding."""
    stack = [(tree, 0)]
    count = 0
    while stack:
        t, d = stack.pop()
        count += 1
        if d > MAX_DEPTH or count > 20 * MAX_ITEMS:
            ctx.fail("binding", "nested too deeply" if d > MAX_DEPTH else "too many nodes")
        if isinstance(t, dict):
            stack.extend((v, d + 1) for v in t.values())
        elif isinstance(t, list):
            stack.extend((v, d + 1) for v in t)


# ---------------------------------------------------------------------------------------------------------------------
# the two kinds of binding

F8, I8, B1, IDX = "f8", "i8", "b1", ("i4", "i8")


def _structure_ok(indptr, indices, major, minor, what):
    """Raise :class:`Invalid` unless ``indptr, indices`` are the structure of a sparse matrix with ``major`` rows
    (CSR) or columns (CSC) and ``minor`` of the other."""
    for name, a in (("indices", indices), ("indptr", indptr)):
        if a.ndim != 1 or a.dtype not in (np.int32, np.int64):
            raise Invalid(f"{what} {name} of {a.dtype} {a.shape}, expected 1-D int32 or int64")
    if indptr.size != major + 1 or int(indptr[0]) != 0 or int(indptr[-1]) != indices.size or (
            major and (np.diff(indptr) < 0).any()):
        raise Invalid(f"{what}: index pointers that do not run from 0 up to its {indices.size} entries")
    if indices.size and (int(indices.min()) < 0 or int(indices.max()) >= minor):
        raise Invalid(f"{what}: indices from {int(indices.min())} to {int(indices.max())}, expected 0 to {minor - 1}")


def _skin_report():
    """How a skin was chosen (:meth:`dresser.geometry.skin.SkinChoice.report`): printed and reported."""
    def check(r):
        if r.get("left_out") and not isinstance(r.get("summary"), str):
            raise Invalid("leaves pieces out without saying which")

    return Record({"by": Str(max_len=200), "summary": Str(), "left_out": Seq(Plain(dict), list_=True)},
                  extra=Plain(), required={"by"}, check=check)


#: the seconds each step of the bind took (reported)
TIMINGS = Map(Str(max_len=200), Num(low=0), max_items=1000)


def _same(a, b, what):
    if a.shape != b.shape or not np.array_equal(a, b):
        raise Invalid(f"{what} differ")


def _surface(cls):
    return ClassSpec(cls, {
        "V": Arr(F8, (".V", 3), near=True),
        "F": Arr(I8, (".F", 3), index=".V"),
        "Vc": Arr(F8, (".Vc", 3), near=True),
        "Fc": Arr(I8, (".Fc", 3), index=".Vc"),
        "N": Arr(F8, (".F", 3)),
        "loops": Seq(Arr(I8, (None,), index=".V"), max_len=".V"),
    }, defaults={"_trees": dict})


def _hair_schema():
    from .cage.build_cage import Cage
    from .deform.arap import ArapSolver
    from .geometry.surface import Surface
    from .hair.bind import HairBinding

    def solver_check(s, scope):
        n = s.X0.shape[0]
        if s.fixed.size + s.free.size != n or np.bincount(np.concatenate([s.fixed, s.free]), minlength=n).max() != 1:
            raise Invalid(f"its fixed and free vertices are not the {n} cage vertices once each")
        scope.bind(".T3", 3 * s.T.shape[0], "gradient rows")

    def cage_check(c, scope):
        if c.n_head > c.X.shape[0]:
            raise Invalid(f"{c.n_head} head vertices in a cage of {c.X.shape[0]}")

    def binding_check(b, scope):
        _same(b.cage.X, b.solver.X0, "the cage's and the solver's vertices")
        _same(b.cage.T, b.solver.T, "the cage's and the solver's tets")
        _same(b.skin.V, b.source_head.V, "the skin's and the source head's vertices")
        if b.cage.n_head != b.solver.fixed.size:
            raise Invalid(f"{b.cage.n_head} head vertices in the cage, {b.solver.fixed.size} fixed in its solver")

    def binding_after(b, scope):
        s = b.structure
        n = int(s.offsets[-1]) - (s.offsets.size - 1) if s.is_strands else s.segments.shape[0]
        scope.bind("segments", n, "segments")
        scope.bind("pieces", s.offsets.size - 1 if s.is_strands else int(s.piece.max()) + 1, "pieces")

    edge = Num(low=0, strict=True, high=lambda scope: scope.get("head_size") / 4)
    classes = {
        "HairBinding": ClassSpec(HairBinding, {
            "source_head": Input("source_head"),
            "hair": Input("hair"),
            "skin_mask": Arr(B1, ("head_faces",)),
            "skin": Obj("Surface", {".V": "head_V", ".F": "skin_F"}),
            "cage": Obj("Cage"),
            "W": Sparse("csr", ("points", "cage_V")),
            "solver": Obj("ArapSolver"),
            "tets": Arr(I8, ("points",), index="cage_T"),
            "hair_tets": Arr(B1, ("cage_T",)),
            "candidates": Arr(I8, (None,), index="points", ascending=True),
            "segments_to_check": Arr(I8, (None,), index="segments", ascending=True),
            "inside_src": Arr(B1, ("points",)),
            "depth_src": Arr(F8, ("points",), low=0),
            "root_points": Arr(I8, ("roots",), index="points", ascending=True),
            "root_tri": Arr(I8, ("roots",), index="skin_F"),
            "root_bary": Arr(F8, ("roots", 3)),
            "root_offset": Arr(F8, ("roots", 3)),
            "source_lengths": Arr(F8, ("pieces",), low=0),
            "params": Record({
                "edge_length": edge,
                "head_group": Either(Str(), Seq(Str(), max_len=10_000, list_=True),
                                     Seq(Str(), max_len=10_000), optional=True),
                "levels": Num(integer=True, low=0, high=12),
                "root_tolerance": Num(low=0, strict=True, high=0.5),
                "falloff": Num(low=0, strict=True, high=1000),
                "clearance": Num(low=0, high=100),
                "reassigned_points": Num(integer=True, low=0),
                "skin": _skin_report(),
            }),
            "timings": TIMINGS,
        }, check=binding_check, after=binding_after,
            rebuilt_sizes=("segments", "pieces")),
        "Surface": _surface(Surface),
        "Cage": ClassSpec(Cage, {
            "X": Arr(F8, ("cage_V", 3), near=True),
            "T": Arr(I8, ("cage_T", 4), index="cage_V"),
            "n_head": Num(integer=True, low=1, dim="cage_head"),
            "head_vertex": Arr(I8, ("head_V",), index="cage_head"),
            "tet_of_simplex": Arr(I8, (None,), index="cage_T", neg1=True),
            "stats": Record({k: Num() for k in ("vertices", "tets", "min_quality", "p01_quality", "removed_slivers",
                                                "removed_head_only_tets", "edge_length", "near_head_edge_median")},
                            extra=Plain()),
        }, defaults={"tri": lambda: None, "point_simplex": lambda: None}, check=cage_check),
        "ArapSolver": ClassSpec(ArapSolver, {
            "X0": Arr(F8, ("cage_V", 3), near=True),
            "T": Arr(I8, ("cage_T", 4), index="cage_V"),
            "fixed": Arr(I8, (".fixed",), index="cage_V"),
            "free": Arr(I8, (".free",), index="cage_V"),
            "vol": Arr(F8, ("cage_T",), low=0, strict_low=True),
            "G": Arr(F8, ("cage_T", 4, 3)),
            "K_fc": Sparse("csr", (".free", ".fixed")),
            "K_ff": Sparse("csc", (".free", ".free")),
            "grad_op": Sparse("csr", (".T3", "cage_V")),
            "rhs_op": Sparse("csr", ("cage_V", ".T3")),
            "factor": Factor((".free", ".free"), cage=True),
        }, check=solver_check),
    }
    return "HairBinding", classes


def _hair_sizes(inputs, scope):
    from .model import hair_points

    head, hair = inputs["source_head"], inputs["hair"]
    scope.bind("head_V", head.V.shape[0], "head vertices")
    scope.bind("head_faces", head.n_faces, "head faces")
    scope.bind("points", hair_points(hair).shape[0], "hair points")
    scope.dims["head_size"] = float(np.linalg.norm(np.ptp(head.V, axis=0))) if head.V.size else 0.0
    scope.dims["box"] = _box(head.V, hair_points(hair))


def _garment_schema():
    from .deform.sparse_cholesky import PatternedLDL
    from .garment.contact import Coverage, Layers
    from .garment.parts import RigidParts
    from .garment.reference import ReferenceBones
    from .garment.scaling import ProportionalScaling
    from .garment.shape import ShapeSystem
    from .garment.bind import GarmentBinding
    from .garment.rigid import RigidPieces
    from .geometry.surface import Surface

    def ldl_check(ldl, scope):
        _structure_ok(ldl.indptr, ldl.indices, ldl.n, ldl.n, "its pattern")
        if ldl._index not in (np.int32, np.int64):
            raise Invalid("its index type")

    def system_check(s, scope):
        if s.pattern.nnz != s.ldl.indices.size or not np.array_equal(s.pattern.indptr, s.ldl.indptr) or \
                not np.array_equal(s.pattern.indices, s.ldl.indices):
            raise Invalid("its pattern and its factorization's pattern differ")
        if s.base_data.size != s.pattern.nnz:
            raise Invalid(f"{s.base_data.size} matrix entries for a pattern of {s.pattern.nnz}")

    def scaling_check(s, scope):
        _same(s.body_F, s.body.F, "the step-1 body triangles and its surface's")

    def binding_check(b, scope):
        _same(b.skin.V, b.source_body.V, "the skin's and the source body's vertices")
        _same(b.scaling.body.V, b.source_body.V, "the body surface's and the source body's vertices")
        _same(b.body_F, b.skin.F, "the body's and the skin's triangles")
        for key, system in b.systems.items():
            _same(system.F, b.garment.F, "the shape system's and the garment's triangles")
        n = scope.get("garments")
        if (b.owner is None) != (n == 1) or (b.owner is not None and np.unique(b.owner).size != n):
            raise Invalid(f"a binding of {1 if b.owner is None else np.unique(b.owner).size} garments for {n}")
        sizes = scope.get("garment_sizes")
        if b.owner is not None and sizes is not None and tuple(np.bincount(b.owner, minlength=n)) != tuple(sizes):
            raise Invalid("its garments' vertices and the garments this run gives differ")
        if b.rigid is not None and b.rigid.vertex_mask.size != b.garment.n_vertices:
            raise Invalid("its rigid pieces' mask and the garment differ in size")
        size = scope.get("body_size")
        if b.margin > size / 10:
            raise Invalid(f"a margin of {b.margin:g}, larger than a tenth of the source body ({size:.3g} across)")

    def rigid_check(r, scope):
        seen = np.zeros(r.vertex_mask.size, np.int64)
        for verts in r.pieces:
            if verts.size and np.any(np.diff(verts) == 0):
                raise Invalid("a stiff piece names a vertex twice")
            np.add.at(seen, verts, 1)
        if np.any(seen > 1):
            raise Invalid("two stiff pieces share a vertex")
        if not np.array_equal(seen > 0, r.vertex_mask):
            raise Invalid("the stiff pieces' vertices and their mask differ")

    row3 = Arr(F8, (".n", 3))
    classes = {
        "GarmentBinding": ClassSpec(GarmentBinding, {
            "source_body": Input("source_body"),
            "source_skeleton": Input("source_skeleton"),
            "garment": Input("garment"),
            "scaling": Obj("ProportionalScaling"),
            "tight": Arr(I8, (None,), index="garment_V"),
            "margin": Num(low=0),
            "body_edge": Num(low=0, strict=True, high=lambda scope: scope.get("body_size")),
            "skin": Obj("Surface", {".V": "body_V", ".F": "skin_F"}),
            "timings": TIMINGS,
            "coverage": Obj("Coverage"),
            "layers": Obj("Layers"),
            "parts": Obj("RigidParts"),
            "body_distance": Arr(F8, ("garment_V",)),
            "source_self": Tuple([Arr(I8, (None,), low=0, ascending=True), Num(integer=True, low=0)]),
            "source_body_crossings": Num(integer=True, low=0),
            "source_points": Record({"body_crossings": Arr(F8, (".b", 3), near=True),
                                     "self_intersections": Arr(F8, (".s", 3), near=True)}),
            "part_crossings": Arr(I8, ("parts",), low=0),
            "body_F": Arr(I8, ("skin_F", 3), index="body_V"),
            "body_skin": _skin_report(),
            "systems": Map(Tuple([Num(low=0, high=1e6), Num(low=0, high=1e6)]),
                           Obj("ShapeSystem"), max_items=16),
            "owner": Arr(I8, ("garment_V",), index="garments", ascending=True, optional=True),
            "rigid": Obj("RigidPieces", optional=True),
        }, check=binding_check),
        "RigidPieces": ClassSpec(RigidPieces, {
            "pieces": Seq(Arr(I8, (None,), index="garment_V", ascending=True), max_len="garment_V", dim="rigid"),
            "named": Arr(B1, ("rigid",)),
            "vertex_mask": Arr(B1, ("garment_V",)),
        }, check=rigid_check),
        "Surface": _surface(Surface),
        "ProportionalScaling": ClassSpec(ProportionalScaling, {
            "body_F": Arr(I8, ("skin_F", 3), index="body_V"),
            "refs": Obj("ReferenceBones"),
            "ref_index": Arr(I8, ("garment_V",), index="refs"),
            "ref_t": Arr(F8, ("garment_V",)),
            "tri": Arr(I8, ("garment_V",), index="skin_F"),
            "bary": Arr(F8, ("garment_V", 3)),
            "offset": Arr(F8, ("garment_V",), low=0),
            "inside_source": Arr(B1, ("garment_V",)),
            "off_ray": Arr(B1, ("garment_V",)),
            "frame_offset": Arr(F8, ("garment_V", 3)),
            "source_body": Input("source_body"),
            "body": Obj("Surface", {".V": "body_V", ".F": "skin_F"}),
        }, check=scaling_check),
        "ReferenceBones": ClassSpec(ReferenceBones, {
            "bone": Arr(I8, ("refs",), index="bones"),
            "t_max": Arr(F8, ("refs",)),
            "dropped": Seq(Str(max_len=1024), max_len="bones"),
        }),
        "Coverage": ClassSpec(Coverage, {
            "body_vertex": Arr(I8, (".n",), index="body_V"),
            "face": Arr(I8, (".n",), index="garment_T"),
            "bary": row3,
            "height": Arr(F8, (".n",)),
        }),
        "Layers": ClassSpec(Layers, {
            "vertex": Arr(I8, (".n",), index="garment_V"),
            "face": Arr(I8, (".n",), index="garment_T"),
            "bary": row3,
            "side": Arr(I8, (".n",), low=-1, high=1),
            "gap": Arr(F8, (".n",), low=0),
        }),
        "RigidParts": ClassSpec(RigidParts, {
            "pieces": Seq(Tuple([Arr(I8, (".n",), index="garment_V"), Arr(I8, (".n",), index="garment_T"), row3],
                                local=True), max_len="garment_V", dim="parts"),
            "vertex_mask": Arr(B1, ("garment_V",)),
        }),
        "ShapeSystem": ClassSpec(ShapeSystem, {
            "k": Num(integer=True, dim="garment_V"),
            "F": Arr(I8, ("garment_T", 3), index="garment_V"),
            "w_rl": Num(low=0, high=1e6), "w_fit": Num(low=0, high=1e6),
            "n_src": Arr(F8, ("garment_T", 3)),
            "plane_basis": Tuple([Arr(F8, ("garment_T", 3)), Arr(F8, ("garment_T", 3))]),
            "area2": Arr(F8, ("garment_T",)),
            "g": Arr(F8, ("garment_T", 4, 3)),
            "a": Arr(F8, ("garment_T",)),
            "area_total": Num(low=0),
            "k44": Arr(F8, ("garment_T",)),
            "k34": Arr(F8, ("garment_T", 3)),
            "vert_area": Arr(F8, ("garment_V",), low=0),
            "is_tight": Arr(B1, ("garment_V",)),
            "b": Arr(F8, ("garment_V",)),
            "reg": Num(low=0, high=1e6),
            "L": Sparse("csr", ("garment_V", "garment_V")),
            "base": Sparse("csr", ("garment_V", "garment_V")),
            "pattern": Sparse("csc", ("garment_V", "garment_V")),
            "ldl": Obj("PatternedLDL", {".n": "garment_V"}),
            "base_data": Arr(F8, (None,)),
            "ag4": Arr(F8, ("garment_T", 3)),
            "G": Arr(F8, ("garment_T", 3, 3)),
        }, check=system_check),
        "PatternedLDL": ClassSpec(PatternedLDL, {
            "n": Num(integer=True, dim=".n"),
            "indptr": Arr(IDX, (None,)),
            "indices": Arr(IDX, (None,)),
            "backend": Str(choices=("qdldl", "cholespy")),
            "_index": Type(("int32", "int64")),
            "_perm": Arr(I8, (".n",), perm=True, optional=True),
        }, check=ldl_check),
    }
    return "GarmentBinding", classes


def _garment_sizes(inputs, scope):
    body, skel, garment = inputs["source_body"], inputs["source_skeleton"], inputs["garment"]
    scope.bind("body_V", body.V.shape[0], "body vertices")
    scope.bind("body_T", body.F.shape[0], "body triangles")
    scope.bind("bones", len(skel.names), "bones")
    scope.bind("garment_V", garment.V.shape[0], "garment vertices")
    scope.bind("garment_T", garment.F.shape[0], "garment triangles")
    more = [inputs[name] for name in sorted((n for n in inputs if n.startswith("garment_")),
                                            key=lambda n: int(n.split("_", 1)[1]) if n.split("_", 1)[1].isdigit()
                                            else 0)]
    scope.bind("garments", 1 + len(more), "garments")
    if more:  # an outfit: the joined garment's vertices, garment by garment
        others = [int(g.V.shape[0]) for g in more]
        scope.dims["garment_sizes"] = (int(garment.V.shape[0]) - sum(others), *others)
    scope.dims["body_size"] = float(np.linalg.norm(np.ptp(body.V, axis=0))) if body.V.size else 0.0
    scope.dims["box"] = _box(body.V, garment.V)


def _box(*points):
    """(low, high) corners of the points' bounding box grown by its diagonal: where a binding's points lie."""
    from .kernels.bounds import box

    boxes = [box(np.asarray(p, np.float64).reshape(-1, 3)) for p in points if len(p)]
    if not boxes:
        return np.zeros(3), np.zeros(3)
    lo, hi = np.min([b[0] for b in boxes], axis=0), np.max([b[1] for b in boxes], axis=0)
    d = float(np.linalg.norm(hi - lo))
    return lo - d, hi + d


#: kind -> (the schema's classes, the sizes its inputs give)
KINDS = {"hair": (_hair_schema, _hair_sizes), "garment": (_garment_schema, _garment_sizes)}
_BUILT = {}


def schema(kind):
    """(root class name, {class name: ClassSpec}) of a binding kind, built once."""
    if kind not in _BUILT:
        _BUILT[kind] = KINDS[kind][0]()
    return _BUILT[kind]


def class_name(kind, cls):
    """The name a binding of ``kind`` stores ``cls`` under, or None where it may not hold one."""
    for name, spec in schema(kind)[1].items():
        if spec.cls is cls:
            return name
    return None


def load_tree(kind, tree, ctx):
    """The binding of ``kind`` that ``tree`` stores (see :func:`decode`), the sizes bound from ``ctx.inputs``."""
    root, classes = schema(kind)
    ctx.schema = classes
    KINDS[kind][1](ctx.inputs, ctx.root)
    return decode(tree, ctx, root)
