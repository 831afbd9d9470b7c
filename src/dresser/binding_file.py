"""Saved bindings: ``dresser hair ... --save-binding B`` / ``--binding B`` (garments the same).

A binding file is a zip (``.npz``) that cannot run code: ``binding.json`` (the format's version, the kind, the
SHA-256 digests of the input files it was made from, and the binding as a tree of plain JSON) and one ``.npy``
entry per array (read with ``allow_pickle=False``: numbers only, never Python objects), stored with its data on 64
bytes so that loading maps the file instead of reading it. Never pickle: binding files travel between machines.

The tree encodes the binding's objects field by field: numpy arrays and scipy sparse matrices by reference to their
entries, numbers with their numpy type, tuples, lists and dicts (keys encoded the same way), dresser's own data
classes by module and name (only classes defined in ``dresser`` are rebuilt, and only by setting their fields: no
constructor, no code of the file's choosing runs). Large arrays are stored in a smaller lossless form where one fits
(format version 2; version 1 files still load): an arithmetic sequence as its start, step and length, 64-bit
integers that fit in 32 bits as int32, a mostly-zero float array as its other entries and their places; every bit
comes back. What cannot be stored, or is cheaper to rebuild than to store, is rebuilt on loading: what a class lists
in ``_unsaved`` (a hair binding's segments, pieces and arc lengths, rebuilt by its ``_rebuild_unsaved`` from the
groom); the sparse Cholesky factorizations (the cage's ARAP system among them, from their stored
matrices, read first and factored on a side thread while the other entries are read (the cage's in a child process
where the command line asks, and :func:`prefetch` starts it before the inputs are read); files of the first version
store only the cage, and their solver is rebuilt from it), the skin surfaces' search trees (lazily, as after a fresh
bind); the cage's Delaunay tetrahedralization is used only while binding and is not stored. The source head and asset are not stored
either: they are read again from the files the binding names, after checking their digests.
"""

from __future__ import annotations

import importlib
import io as _io
import json
import mmap
import os
import struct
import zipfile
import zlib

import numpy as np
import scipy.sparse as sp

from .deform.arap import ArapSolver
from .deform.factor_process import factor_cage_system
from .deform.sparse_cholesky import Cholesky, _QdldlFactor
from .errors import FormatError, ValidationError
from .io._common import file_digest

#: version 2: arrays in smaller lossless forms (see _Encoder.node); classes may leave out what they rebuild
VERSION = 2
READS = (1, 2)
KINDS = ("hair", "garment")
#: numpy scalar and type objects a tree may name
_NP_TYPES = {t.__name__: t for t in (np.float64, np.float32, np.int64, np.int32, np.int16, np.int8, np.uint8,
                                      np.uint32, np.uint64, np.bool_)}
#: fields not stored (rebuilt on use or only needed while binding: the cage's tetrahedralization, and the simplex of
#: every hair point in it, which locate the points once; 3.2M points: 13 MB of the file and 26 MB when loaded)
_SKIP = {("dresser.geometry.surface", "Surface"): {"_trees"},
         ("dresser.cage.build_cage", "Cage"): {"tri", "point_simplex"}}


#: arrays from this many entries on are stored in a smaller lossless form where one fits (see _Encoder.node)
_COMPACT_MIN = 4096


class _Encoder:
    def __init__(self, refs):
        self.refs = refs  # id(object) -> input name
        self.arrays = {}
        self._seen = {}  # id(array) -> its node: an array referenced twice is stored once
        self._keep = []  # the arrays seen, alive while encoding (their ids stay theirs)

    def array(self, a):
        """The key of a new entry holding ``a`` as it is."""
        key = f"a{len(self.arrays)}"
        arr = np.asarray(a)
        if arr.dtype == object:
            raise ValidationError("a binding holds an array of Python objects: it cannot be saved")
        self.arrays[key] = np.ascontiguousarray(arr)
        return key

    def node(self, a):
        """The tree node of the array ``a``: an entry of its own, or a smaller lossless form of it, every bit
        restored on loading: an arithmetic sequence (CSR row pointers) as its start, step and length; an int64
        array whose values fit in 32 bits (point, tet and segment indices) as int32; a 1-D float array that is
        mostly zero bits (per-point depths, set for inside points only) as its other entries and their places."""
        if id(a) in self._seen:
            return self._seen[id(a)]
        arr = np.asarray(a)
        node = None
        if arr.ndim == 1 and arr.size >= _COMPACT_MIN and arr.dtype.name in _NP_TYPES:
            if arr.dtype.kind in "iu":
                step = int(arr[1]) - int(arr[0])
                if np.array_equal(arr, np.arange(int(arr[0]), int(arr[0]) + step * arr.size, step, arr.dtype)
                                  if step else np.full(arr.size, arr[0])):
                    node = {"$arange": [int(arr[0]), step, int(arr.size)], "dtype": arr.dtype.name}
            elif arr.dtype.kind == "f":
                bits = arr.view(np.dtype(f"u{arr.dtype.itemsize}"))
                at = np.flatnonzero(bits)  # -0.0 is a value here: every bit comes back
                if at.size * 4 <= arr.size:
                    node = {"$zeros": int(arr.size), "dtype": arr.dtype.name, "at": self.node(at),
                            "v": self.node(arr[at])}
        if node is None and arr.dtype == np.int64 and arr.size >= _COMPACT_MIN:
            if arr.min() >= np.iinfo(np.int32).min and arr.max() <= np.iinfo(np.int32).max:
                node = {"$a": self.array(arr.astype(np.int32)), "as": "int64"}
        if node is None:
            node = {"$a": self.array(arr)}
        self._seen[id(a)] = node
        self._keep.append(a)
        return node

    def __call__(self, o):
        if id(o) in self.refs:
            return {"$input": self.refs[id(o)]}
        if o is None or isinstance(o, (bool, str)):
            return o
        if isinstance(o, (int, float)) and not isinstance(o, np.generic):
            return {"$float": repr(o)} if isinstance(o, float) else o
        if isinstance(o, np.generic):
            return {"$np": type(o).__name__, "v": repr(o.item()) if isinstance(o, np.floating) else o.item()}
        if isinstance(o, np.ndarray):
            return self.node(o)
        if sp.issparse(o):
            c = o.tocsr() if o.format not in ("csr", "csc") else o
            return {"$sparse": c.format, "shape": list(c.shape), "data": self.node(c.data),
                    "indices": self.node(c.indices), "indptr": self.node(c.indptr)}
        if isinstance(o, type):
            if o.__name__ in _NP_TYPES and _NP_TYPES[o.__name__] is o:
                return {"$type": o.__name__}
            raise ValidationError(f"a binding holds the type {o!r}: it cannot be saved")
        # an ArapSolver is stored field by field below (its operators: ~10 % of a groom's binding, and rebuilding
        # them took 0.4 s of each run that loads one); its factorization is a Cholesky, factored again on loading
        if isinstance(o, (Cholesky, _QdldlFactor)):
            if getattr(o, "_matrix", None) is None:
                raise ValidationError("a binding's factorization has no matrix kept: it cannot be saved")
            return {"$cholesky" if isinstance(o, Cholesky) else "$qdldl": self(o._matrix)}
        if isinstance(o, tuple):
            return {"$tuple": [self(x) for x in o]}
        if isinstance(o, list):
            return [self(x) for x in o]
        if isinstance(o, dict):
            out = {"$dict": [[self(k), self(v)] for k, v in o.items()]}
            if type(o) is not dict:
                out["$class"] = self._class(type(o))
            return out
        cls = type(o)
        name = self._class(cls)
        fields = getattr(o, "__dict__", None)
        if fields is None:
            raise ValidationError(f"a binding holds a {cls.__module__}.{cls.__qualname__}: it cannot be saved")
        skip = _SKIP.get((cls.__module__, cls.__qualname__), set()) | set(getattr(cls, "_unsaved", ()))
        return {"$obj": name, "fields": {k: self(v) for k, v in fields.items() if k not in skip},
                "skipped": sorted(skip & set(fields))}

    @staticmethod
    def _class(cls):
        if not cls.__module__.split(".")[0] == "dresser":
            raise ValidationError(f"a binding holds a {cls.__module__}.{cls.__qualname__}: it cannot be saved")
        return f"{cls.__module__}:{cls.__qualname__}"


class _Decoder:
    def __init__(self, path, arrays, inputs, cage_factors=()):
        self.path, self.arrays, self.inputs = path, arrays, inputs
        self.pending = {}  # id(factorization node) -> its factorization, under way (see load)
        self.cage_factors = set(cage_factors)  # ids of the nodes that are an ArapSolver's factor

    def factor(self, t):
        """The factorization a ``$cholesky`` or ``$qdldl`` node stores the matrix of."""
        if "$cholesky" in t:
            A = self(t["$cholesky"])
            return factor_cage_system(A) if id(t) in self.cage_factors else Cholesky(A)
        return _QdldlFactor(self(t["$qdldl"]))  # qdldl's own factorization (a machine without the kernels)

    def fail(self, what):
        raise FormatError(self.path, f"not a dresser binding: {what}")

    def cls(self, name):
        mod, _, qual = str(name).partition(":")
        if mod.split(".")[0] != "dresser" or not qual or "." in qual:
            self.fail(f"names the class {name!r}")
        try:
            c = getattr(importlib.import_module(mod), qual)
        except (ImportError, AttributeError):
            self.fail(f"names the class {name!r}, which this dresser does not have")
        if not isinstance(c, type):
            self.fail(f"{name!r} is not a class")
        return c

    def __call__(self, t):
        if t is None or isinstance(t, (bool, int, str)):
            return t
        if isinstance(t, list):
            return [self(x) for x in t]
        if not isinstance(t, dict):
            self.fail(f"a {type(t).__name__} in its tree")
        if "$input" in t:
            if t["$input"] not in self.inputs:
                self.fail(f"refers to the input {t['$input']!r}")
            return self.inputs[t["$input"]]
        if "$float" in t:
            return float(t["$float"])
        if "$np" in t:
            typ = _NP_TYPES.get(t["$np"]) or self.fail(f"numpy type {t['$np']!r}")
            return typ(float(t["v"]) if np.issubdtype(typ, np.floating) else t["v"])
        if "$a" in t:
            if t["$a"] not in self.arrays:
                self.fail(f"array {t['$a']!r} is missing")
            a = self.arrays[t["$a"]]
            if "as" in t:  # stored in fewer bits (see _Encoder.node)
                if t["as"] != "int64" or a.dtype != np.int32:
                    self.fail(f"array {t['$a']!r} stored as {a.dtype} for {t['as']!r}")
                a = a.astype(np.int64)
            return a
        if "$arange" in t or "$zeros" in t:
            return self._compact(t)
        if "$sparse" in t:
            ctor = {"csr": sp.csr_matrix, "csc": sp.csc_matrix}.get(t["$sparse"]) or self.fail("a sparse format")
            # version 1 names the entries; version 2 holds array nodes
            parts = [self.arrays.get(t.get(k)) if isinstance(t.get(k), str) else self(t.get(k))
                     for k in ("data", "indices", "indptr")]
            try:
                return ctor(tuple(parts), shape=tuple(t["shape"]))
            except (KeyError, ValueError, TypeError):
                self.fail("a damaged sparse matrix")
        if "$type" in t:
            return _NP_TYPES.get(t["$type"]) or self.fail(f"type {t['$type']!r}")
        if "$arap" in t:
            a = t["$arap"]
            try:
                return ArapSolver.build(self(a["X0"]), self(a["T"]), self(a["fixed"]))
            except (KeyError, TypeError, ValueError, ValidationError) as e:
                self.fail(f"its cage cannot be factored again ({e})")
        if "$cholesky" in t or "$qdldl" in t:
            return self.pending.pop(id(t)).result() if id(t) in self.pending else self.factor(t)
        if "$tuple" in t:
            return tuple(self(x) for x in t["$tuple"])
        if "$dict" in t:
            items = [(self(k), self(v)) for k, v in t["$dict"]]
            items = [(tuple(k) if isinstance(k, list) else k, v) for k, v in items]
            return self.cls(t["$class"])(items) if "$class" in t else dict(items)
        if "$obj" in t:
            c = self.cls(t["$obj"])
            obj = object.__new__(c)
            for k, v in t.get("fields", {}).items():
                object.__setattr__(obj, k, self(v))
            unsaved = tuple(getattr(c, "_unsaved", ()))
            for k in t.get("skipped", []):
                if k not in unsaved:
                    object.__setattr__(obj, k, {} if k == "_trees" else None)
            if unsaved:  # what the class leaves out of a saved binding, it rebuilds from the rest
                try:
                    obj._rebuild_unsaved()
                except (AttributeError, KeyError, TypeError, ValueError, IndexError) as e:
                    self.fail(f"its {c.__name__} cannot be completed ({e})")
            return obj
        self.fail("an unknown node in its tree")

    def _compact(self, t):
        """An array stored in a smaller lossless form (see :meth:`_Encoder.node`)."""
        typ = _NP_TYPES.get(t.get("dtype")) or self.fail(f"numpy type {t.get('dtype')!r}")
        try:
            if "$arange" in t:
                start, step, n = (int(x) for x in t["$arange"])
                return np.arange(start, start + step * n, step, typ) if step else np.full(n, start, typ)
            n = int(t["$zeros"])
            at, v = self(t["at"]), self(t["v"])
            out = np.zeros(n, typ)
            out[at] = v
            return out
        except (KeyError, ValueError, TypeError, IndexError):
            self.fail("a damaged array")


def dumps(binding, kind, inputs, *, options=None):
    """The binding file's bytes (see :func:`save`)."""
    buf = _io.BytesIO()
    _write(buf, binding, kind, inputs, options)
    return buf.getvalue()


def _write(fileobj, binding, kind, inputs, options):
    """The binding file into ``fileobj`` (seekable), array by array: no copy of the whole file in memory."""
    if kind not in KINDS:
        raise ValidationError(f"binding kind {kind!r}")
    enc = _Encoder({id(obj): name for name, (_, obj) in inputs.items() if obj is not None})
    tree = enc(binding)
    meta = {"format": "dresser-binding", "version": VERSION, "kind": kind,
            "inputs": {name: {"file": str(p), "sha256": file_digest(p)} for name, (p, _) in inputs.items()},
            "options": options or {}, "tree": tree}
    with zipfile.ZipFile(fileobj, "w", zipfile.ZIP_DEFLATED) as z:
        info = zipfile.ZipInfo("binding.json", (1980, 1, 1, 0, 0, 0))
        info.compress_type = zipfile.ZIP_DEFLATED
        z.writestr(info, json.dumps(meta, sort_keys=True, indent=None))
        for key in sorted(enc.arrays, key=lambda k: int(k[1:])):
            arr = enc.arrays[key]
            info = zipfile.ZipInfo(f"{key}.npy", (1980, 1, 1, 0, 0, 0))
            # stored, not deflated: a 3.2M-point groom's binding is 385-428 MB either way within 40 %, and inflating
            # it took 1.2 s of every run that loads it; stored entries are mapped, not even copied (see load)
            info.compress_type = zipfile.ZIP_STORED
            zip64 = arr.nbytes > 2**31 - 2**20
            info.extra = _alignment_extra(fileobj.tell(), len(info.filename.encode("ascii")), zip64)
            with z.open(info, "w", force_zip64=zip64) as out:
                np.lib.format.write_array(out, arr, allow_pickle=False)


#: the data of every entry starts at a multiple of this in the file (a .npy header pads the data to 64 bytes from
#: the entry's start; the zip's local header before it is padded here), so that the arrays can be mapped as they are
_ALIGN = 64
#: the extra field that pads a local header (the id zipalign uses; zip readers skip extra fields they do not know)
_PAD_ID = 0xD935


def _alignment_extra(offset, name_length, zip64):
    """The extra field that puts the data of an entry whose local header starts at ``offset`` on :data:`_ALIGN`: the
    local header is 30 bytes, the name, this field (4 + n bytes), and zipfile's zip64 field (20 bytes) if any."""
    end = offset + 30 + name_length + 4 + (20 if zip64 else 0)
    n = -end % _ALIGN
    return struct.pack("<HH", _PAD_ID, n) + bytes(n)


def save(path, binding, kind, inputs, *, options=None, protect=()):
    """Write ``binding`` (of ``kind``) to ``path`` atomically. ``inputs``: {name: (file path, the object read from
    it, or None for a file only digested)}: those objects are referenced, not stored, and the files' digests are
    recorded."""
    from .io._common import atomic_path

    with atomic_path(path, protect) as tmp:
        with open(tmp, "wb") as fh:
            _write(fh, binding, kind, inputs, options)


def _open_zip(path):
    """(a ZipFile over the binding, the name to report): ``path`` a file (read entry by entry, never whole) or the
    binding's bytes."""
    if isinstance(path, (bytes, bytearray)):
        return zipfile.ZipFile(_io.BytesIO(path)), "<shared binding>"
    from .io._common import check_file

    p = check_file(path)
    try:
        return zipfile.ZipFile(p), p
    except zipfile.BadZipFile:
        raise FormatError(p, "not a dresser binding (a zip with binding.json)") from None
    except OSError as e:
        raise FormatError(p, f"cannot be read ({e.strerror})") from None


def _meta(z, name):
    try:
        meta = json.loads(z.read("binding.json").decode("utf-8"))
    except (zipfile.BadZipFile, KeyError, UnicodeDecodeError, json.JSONDecodeError, OSError):
        raise FormatError(name, "not a dresser binding (a zip with binding.json)") from None
    if not isinstance(meta, dict) or meta.get("format") != "dresser-binding":
        raise FormatError(name, "not a dresser binding")
    if meta.get("version") not in READS:
        raise FormatError(name, f"binding format version {meta.get('version')!r}; this dresser reads "
                                f"{' and '.join(map(str, READS))}")
    return meta


#: factorizations started by :func:`prefetch`: (the file's identity, the entries of the node) -> the factorization
_PREFETCHED = {}


def _identity(path):
    st = os.stat(path)
    return os.path.realpath(path), st.st_size, st.st_mtime_ns, st.st_ino


def prefetch(path):
    """Start the cage factorization a saved binding stores now, before the inputs are read and checked: where child
    processes factor (:mod:`dresser.deform.factor_process`), it then runs while they are. :func:`load` of the same,
    unchanged file takes it; a file that cannot be read is left to :func:`load` to report."""
    try:
        z, name = _open_zip(path)
        with z:
            tree = _meta(z, name).get("tree")
            cage = _cage_factors(tree)
            nodes = [t for t in _factor_nodes(tree) if id(t) in cage]
            arrays = {}
            for node in nodes:
                for key in _entry_keys(node):
                    with z.open(f"{key}.npy") as f:  # the zip checks the entry's CRC as it is read
                        arrays[key] = np.lib.format.read_array(f, allow_pickle=False)
            dec = _Decoder(name, arrays, {}, cage)
            for node in nodes:
                _PREFETCHED[(_identity(name), frozenset(_entry_keys(node)))] = dec.factor(node)
    except (FormatError, ValidationError, OSError, ValueError, KeyError, TypeError, EOFError, zipfile.BadZipFile):
        return


def read_meta(path):
    """The binding file's header (version, kind, inputs, options) without its arrays; ``path`` may be the bytes."""
    z, name = _open_zip(path)
    with z:
        return _meta(z, name)


def load(path, kind, inputs, *, options=None):
    """The binding saved at ``path``, checked against the files it was made from: ``inputs`` {name: (file path,
    the object read from it)} must have the digests it recorded, and ``options`` the options it was made with.
    The stored entries are mapped (see :class:`_Mapping`; their CRC-32s checked on a side thread before this returns);
    others are read entry by entry straight into their arrays (the zip's CRC checked), never the whole file at once."""
    given = path
    z, path = _open_zip(path)
    with z:
        meta = _meta(z, path)
        if meta.get("kind") != kind:
            raise ValidationError(f"{path}: a {meta.get('kind')} binding, not a {kind} binding")
        recorded = meta.get("inputs", {})
        for name, (p, _) in inputs.items():
            if name not in recorded:
                raise ValidationError(f"{path}: was not made with a {name.replace('_', ' ')}")
            if file_digest(p) != recorded[name]["sha256"]:
                raise ValidationError(f"{path}: was made from another {name.replace('_', ' ')} than {p} (it was made "
                                      f"from {recorded[name]['file']}, whose digest differs): bind again")
        if options is not None:
            for k, v in (meta.get("options") or {}).items():
                if options.get(k) != v:
                    raise ValidationError(f"{path}: was made with {k.replace('_', '-')} {v!r}, this run asks for "
                                          f"{options.get(k)!r}: bind again")
        objects = {n: obj for n, (_, obj) in inputs.items() if obj is not None}
        arrays = {}
        dec = _Decoder(path, arrays, objects, _cage_factors(meta.get("tree")))
        from_file = not isinstance(given, (bytes, bytearray))
        mapped = _Mapping.of(path) if from_file else None
        file_id = _identity(path) if from_file else None  # what a prefetch of this file is filed under
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=2, thread_name_prefix="dresser-load") as side:
            checks = []

            def read(names):
                for name in names:
                    info = z.getinfo(name)
                    a = mapped.array(info) if mapped is not None else None
                    if a is not None:  # mapped: its CRC is checked on a side thread (zlib releases the lock)
                        arrays[name[:-4]] = a
                        checks.append((name, side.submit(mapped.crc_ok, info)))
                        continue
                    try:
                        with z.open(name) as f:
                            arrays[name[:-4]] = np.lib.format.read_array(f, allow_pickle=False)
                    except (ValueError, zipfile.BadZipFile, OSError, EOFError) as e:
                        raise FormatError(path, f"array {name}: {e}") from None

            entries = [n for n in z.namelist() if n.endswith(".npy")]
            # the factorizations first: each is factored on a side thread while the other entries are read and the
            # tree decoded (cholespy holds the interpreter lock for much of it, so the overlap is partial)
            factors = _factor_nodes(meta.get("tree"))
            first = {f"{k}.npy" for node in factors for k in _entry_keys(node)}
            read([n for n in entries if n in first])
            for node in factors:
                ready = _PREFETCHED.pop((file_id, frozenset(_entry_keys(node))), None) if from_file else None
                if ready is not None:  # started by prefetch from this very file
                    dec.pending[id(node)] = side.submit(lambda f=ready: f)
                else:
                    dec.pending[id(node)] = side.submit(dec.factor, node)
            read([n for n in entries if n not in first])
            binding = dec(meta["tree"])
            for name, ok in checks:
                if not ok.result():
                    raise FormatError(path, f"array {name}: damaged (its CRC-32 differs)")
            return binding


class _Mapping:
    """A binding file mapped into memory: its stored, aligned entries become arrays over the file's pages (no copy,
    no fresh memory; reading 246 MB of entries took 0.2-1.9 s here, mostly the first touch of fresh pages).
    Copy-on-write: the arrays are writable as read ones are, and a write never reaches the file. A file replaced
    while mapped keeps its old contents mapped (bindings are saved by rename)."""

    def __init__(self, buf):
        self.buf = buf

    @classmethod
    def of(cls, path):
        """The mapping of the binding file ``path`` (None where it cannot be mapped: then every entry is read)."""
        try:
            with open(path, "rb") as f:
                return cls(mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_COPY))
        except (OSError, ValueError):
            return None

    def _span(self, info):
        """(start, end) of the entry's stored bytes in the file, or None where they are not plainly there."""
        if info.compress_type != zipfile.ZIP_STORED or info.flag_bits & 0x1:
            return None
        h = info.header_offset
        if h + 30 > len(self.buf) or self.buf[h:h + 4] != b"PK\x03\x04":
            return None
        name_length, extra_length = struct.unpack("<HH", self.buf[h + 26:h + 30])
        start = h + 30 + name_length + extra_length
        end = start + info.file_size
        return (start, end) if end <= len(self.buf) else None

    def array(self, info):
        """The entry ``info`` (a .npy) as an array over the mapping, or None where it is not a plain aligned array
        (written before entries were aligned, compressed, or with a header this does not read): read it then."""
        span = self._span(info)
        if span is None:
            return None
        start, end = span
        f = _io.BytesIO(self.buf[start:min(end, start + 65536)])
        try:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(f)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(f)
            else:
                return None
        except (ValueError, SyntaxError, EOFError):
            return None  # read, to fail there with the reader's own words
        offset = start + f.tell()
        count = int(np.prod(shape, dtype=np.int64))
        # (on _ALIGN bytes, the data is aligned for every dtype)
        if dtype.hasobject or offset % _ALIGN or offset + count * dtype.itemsize != end:
            return None
        a = np.frombuffer(self.buf, dtype, count, offset)
        return a.reshape(shape, order="F" if fortran else "C")

    def crc_ok(self, info):
        start, end = self._span(info)
        return zlib.crc32(memoryview(self.buf)[start:end]) & 0xFFFFFFFF == info.CRC


def _dicts(tree):
    """Every dict node of a binding's tree."""
    stack = [tree]
    while stack:
        t = stack.pop()
        if isinstance(t, dict):
            yield t
            stack.extend(t.values())
        elif isinstance(t, list):
            stack.extend(t)


def _factor_nodes(tree):
    """The factorization nodes (``$cholesky``, ``$qdldl``) of a binding's tree."""
    return [t for t in _dicts(tree) if "$cholesky" in t or "$qdldl" in t]


def _cage_factors(tree):
    """The ids of the factorization nodes that are an ArapSolver's ``factor`` (the cage's system)."""
    name = _Encoder._class(ArapSolver)  # as the tree names it
    return {id(t["fields"]["factor"]) for t in _dicts(tree) if t.get("$obj") == name
            and isinstance(t.get("fields"), dict) and isinstance(t["fields"].get("factor"), dict)}


def _entry_keys(tree):
    """The entries (array keys) a subtree refers to."""
    return {v for t in _dicts(tree) for k, v in t.items() if k in ("$a", "data", "indices", "indptr")
            and isinstance(v, str)}


def obtain(kind, inputs, options, bind, *, load_from=None, save_to=None, protect=()):
    """The binding of a run: loaded from ``load_from`` (checked against ``inputs`` and ``options``) or made by
    ``bind()``; saved to ``save_to`` when given."""
    binding = load(load_from, kind, inputs, options=options) if load_from else bind()
    if save_to:
        save(save_to, binding, kind, inputs, options=options, protect=protect)
    return binding
