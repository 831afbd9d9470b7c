"""Saved bindings: ``dresser hair ... --save-binding B`` / ``--binding B`` (garments the same).

A binding file is a zip (``.npz``) of data only: one ``.npy`` entry per array (numbers and booleans, never Python
objects), stored uncompressed with its data on 64 bytes so that loading maps the file instead of reading it, and
``binding.json``: the format's version, the kind, the SHA-256 digests of the input files it was made from, the
options, the binding as a tree of plain JSON, the SHA-256 of every entry, and the SHA-256 of all of that.

A binding file is untrusted: it travels between machines. Loading it checks, in this order and before anything of it
is used: that it is a regular file; the zip's declared entry count and directory size; binding.json's size (read
with a bound), nesting, duplicate keys and non-numbers; the version, kind, inputs and options; the digest of
binding.json; that every entry is a stored, aligned ``.npy`` inside the file, with a sane header and a declared size
that matches its data, and that the tree uses every entry and no other; what the arrays take once decoded is bounded
by the file's and the inputs' sizes (:data:`BUDGET_FILE`). Then the tree is decoded against
:mod:`dresser.binding_schema` (an allow-list of dresser's own binding classes, built by setting declared fields;
every array's dtype, shape, finiteness and index ranges checked) while the entries' digests are verified on a side
thread; a binding whose contents differ from its digests is refused, whatever else it holds.

The tree encodes the binding's objects field by field: arrays by reference to their entries (or in a smaller lossless
form: an arithmetic sequence as its start, step and length, 64-bit integers that fit in 32 bits as int32, a
mostly-zero float array as its other entries and their places; every bit comes back), sparse matrices by their three
arrays, numbers with their numpy type, tuples, lists and dicts. What a class lists in ``_unsaved`` is rebuilt on
loading from the checked rest (a hair binding's segments and arc lengths from the groom; a garment's pieces and edge
rings from the garment; its step-2 factorization from the stored pattern, ordering and matrix); the sparse Cholesky
factorizations are stored as their matrices and factored again (the cage's on a side thread while the other entries
are read, in a child process where the command line asks, and :func:`prefetch` starts it before the inputs are
read). The source head or body and the asset are not stored: they are read again from the files the binding names,
after checking their digests.
"""

from __future__ import annotations

import hashlib
import io as _io
import json
import mmap
import os
import re
import struct
import zipfile
import zlib

import numpy as np
import scipy.sparse as sp

from . import binding_schema as schema
from .deform.factor_process import factor_cage_system
from .deform.sparse_cholesky import Cholesky, _QdldlFactor
from .errors import FormatError, ValidationError
from .io.common import file_digest

#: version 3: an allow-listed schema, entry digests and the file's own digest (versions 1 and 2 are refused)
VERSION = 3
READS = (3,)
KINDS = ("hair", "garment")
_NP_TYPES = schema.NP_TYPES

#: arrays from this many entries on are stored in a smaller lossless form where one fits (see _Encoder.node)
_COMPACT_MIN = 4096
#: the most binding.json may hold once inflated, and the most entries and central directory a file may declare
MAX_META_BYTES = 16 << 20
MAX_ENTRIES = 100_000
MAX_DIRECTORY_BYTES = 16 << 20
#: what a binding's arrays may take once decoded (its entries and what its compact forms inflate to): this many times
#: the file's size, plus this many times the bytes of the input arrays it was made from, plus the floor (a binding's
#: decoded arrays are a little more than its file: design.md, "Saved bindings")
BUDGET_FILE, BUDGET_INPUTS, BUDGET_FLOOR = 4, 64, 256 << 20
_ENTRY = re.compile(r"a(0|[1-9][0-9]{0,8})\.npy")


class _Encoder:
    def __init__(self, kind, refs):
        self.kind = kind
        self.refs = refs  # id(object) -> input name
        self.arrays = {}
        self._seen = {}  # id(array) -> its node: an array referenced twice is stored once
        self._keep = []  # the arrays seen, alive while encoding (their ids stay theirs)

    def array(self, a):
        """The key of a new entry holding ``a`` as it is."""
        key = f"a{len(self.arrays)}"
        arr = np.asarray(a)
        if arr.dtype.str[1:] not in schema.DTYPES:
            raise ValidationError(f"a binding holds an array of {arr.dtype}: it cannot be saved")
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
            if type(o).__name__ not in _NP_TYPES:
                raise ValidationError(f"a binding holds a {type(o).__name__}: it cannot be saved")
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
        # a factorization is stored as its matrix and factored again on loading
        if isinstance(o, (Cholesky, _QdldlFactor)):
            if getattr(o, "_matrix", None) is None:
                raise ValidationError("a binding's factorization has no matrix kept: it cannot be saved")
            return {"$cholesky" if isinstance(o, Cholesky) else "$qdldl": self(o._matrix.tocsc())}
        if isinstance(o, tuple):
            return {"$tuple": [self(x) for x in o]}
        if isinstance(o, list):
            return [self(x) for x in o]
        if type(o) is dict:
            return {"$dict": [[self(k), self(v)] for k, v in o.items()]}
        cls = type(o)
        name = schema.class_name(self.kind, cls)
        fields = getattr(o, "__dict__", None)
        if name is None or fields is None:
            raise ValidationError(f"a {self.kind} binding holds a {cls.__module__}.{cls.__qualname__}: it cannot "
                                  f"be saved")
        spec = schema.schema(self.kind)[1][name]
        skip = set(spec.defaults) | spec.unsaved
        unknown = sorted(set(fields) - skip - set(spec.fields))
        if unknown:
            raise ValidationError(f"a {cls.__qualname__} of a binding holds {unknown[0]!r}, which a saved binding "
                                  f"does not: it cannot be saved")
        return {"$obj": name, "fields": {k: self(v) for k, v in fields.items() if k not in skip},
                "skipped": sorted(skip & set(fields))}


def dumps(binding, kind, inputs, *, options=None):
    """The binding file's bytes (see :func:`save`)."""
    buf = _io.BytesIO()
    _write(buf, binding, kind, inputs, options)
    return buf.getvalue()


class _Hashing:
    """A writable stream that passes its bytes on and digests them."""

    def __init__(self, out):
        self.out, self.sha = out, hashlib.sha256()

    def write(self, b):
        self.sha.update(b)
        return self.out.write(b)


def _write(fileobj, binding, kind, inputs, options):
    """The binding file into ``fileobj`` (seekable), array by array: no copy of the whole file in memory. The
    entries come first, each digested as it is written, then binding.json with their digests."""
    if kind not in KINDS:
        raise ValidationError(f"binding kind {kind!r}")
    enc = _Encoder(kind, {id(obj): name for name, (_, obj) in inputs.items() if obj is not None})
    tree = enc(binding)
    digests = {}
    with zipfile.ZipFile(fileobj, "w", zipfile.ZIP_DEFLATED) as z:
        for key in sorted(enc.arrays, key=lambda k: int(k[1:])):
            arr = enc.arrays[key]
            info = zipfile.ZipInfo(f"{key}.npy", (1980, 1, 1, 0, 0, 0))
            # stored, not deflated: entries are mapped, not even copied, on loading (see _Buffer)
            info.compress_type = zipfile.ZIP_STORED
            zip64 = arr.nbytes > 2**31 - 2**20
            info.extra = _alignment_extra(fileobj.tell(), len(info.filename.encode("ascii")), zip64)
            with z.open(info, "w", force_zip64=zip64) as out:
                h = _Hashing(out)
                np.lib.format.write_array(h, arr, allow_pickle=False)
            digests[info.filename] = h.sha.hexdigest()
        meta = {"format": "dresser-binding", "version": VERSION, "kind": kind,
                "inputs": {name: {"file": str(p), "sha256": file_digest(p)} for name, (p, _) in inputs.items()},
                "options": options or {}, "tree": tree, "entries": digests}
        meta["sha256"] = _meta_digest(meta)
        info = zipfile.ZipInfo("binding.json", (1980, 1, 1, 0, 0, 0))
        info.compress_type = zipfile.ZIP_DEFLATED
        z.writestr(info, json.dumps(meta, sort_keys=True, indent=None))


def _meta_digest(meta):
    """The SHA-256 of binding.json's contents without its own digest, in one canonical text."""
    rest = {k: v for k, v in meta.items() if k != "sha256"}
    return hashlib.sha256(json.dumps(rest, sort_keys=True, separators=(",", ":"), ensure_ascii=True,
                                     allow_nan=False).encode("ascii")).hexdigest()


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
    from .io.common import atomic_path

    with atomic_path(path, protect) as tmp:
        with open(tmp, "wb") as fh:
            _write(fh, binding, kind, inputs, options)


# ---------------------------------------------------------------------------------------------------------------------
# reading: the container, its limits and its header

class _Buffer:
    """The binding's bytes: a file mapped copy-on-write (its arrays are writable as read ones are, and a write never
    reaches the file; a file replaced while mapped keeps its old contents mapped, bindings are saved by rename), or
    a writable copy of the bytes given, aligned as a mapping is."""

    def __init__(self, buf):
        self.buf = buf

    @classmethod
    def of(cls, source, name):
        if isinstance(source, (bytes, bytearray)):
            return cls(_aligned_copy(source))
        try:
            with open(source, "rb") as f:
                if os.fstat(f.fileno()).st_size == 0:
                    raise FormatError(name, "file is empty")
                try:
                    return cls(mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_COPY))
                except (OSError, ValueError):  # a file system that cannot map: read it
                    return cls(_aligned_copy(f.read()))
        except OSError as e:
            raise FormatError(name, f"cannot be read ({e.strerror})") from None

    def span(self, info):
        """(start, end) of a stored entry's bytes in the buffer, or None where they are not plainly there."""
        if info.compress_type != zipfile.ZIP_STORED or info.flag_bits & 0x1 or info.compress_size != info.file_size:
            return None
        h = info.header_offset
        if h < 0 or h + 30 > len(self.buf) or self.buf[h:h + 4] != b"PK\x03\x04":
            return None
        name_length, extra_length = struct.unpack("<HH", self.buf[h + 26:h + 30])
        if bytes(self.buf[h + 30:h + 30 + name_length]) != info.filename.encode("ascii", "replace"):
            return None
        start = h + 30 + name_length + extra_length
        end = start + info.file_size
        return (start, end) if end <= len(self.buf) else None

    def array(self, info):
        """The entry ``info`` (a .npy) as an array over the buffer; raises ValueError naming what is wrong."""
        span = self.span(info)
        if span is None:
            raise ValueError("not a stored entry inside the file (dresser stores its arrays uncompressed)")
        start, end = span
        f = _io.BytesIO(self.buf[start:min(end, start + 4096)])
        try:
            version = np.lib.format.read_magic(f)
            if version == (1, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_1_0(f, max_header_size=2000)
            elif version == (2, 0):
                shape, fortran, dtype = np.lib.format.read_array_header_2_0(f, max_header_size=2000)
            else:
                raise ValueError(f"a .npy version {version}")
        except (SyntaxError, EOFError, TypeError) as e:
            raise ValueError(f"a damaged .npy header ({' '.join(str(e).split())[:80]})") from None
        if dtype.hasobject or dtype.str[1:] not in schema.DTYPES or dtype.byteorder not in "=|<":
            raise ValueError(f"an array of {dtype}")
        if len(shape) > 4 or any(n < 0 for n in shape):
            raise ValueError(f"an array of shape {shape}")
        offset = start + f.tell()
        count = 1
        for n in shape:
            count *= int(n)
        if offset % _ALIGN or offset + count * dtype.itemsize != end:
            raise ValueError(f"{end - offset} bytes of data for an array of shape {shape} and {dtype}"
                             if offset % _ALIGN == 0 else "its data is not aligned as dresser writes it")
        a = np.frombuffer(self.buf, dtype, count, offset)
        return a.reshape(shape, order="F" if fortran else "C")

    def digest_ok(self, info, want):
        start, end = self.span(info)
        return hashlib.sha256(memoryview(self.buf)[start:end]).hexdigest() == want


def _aligned_copy(data):
    """A writable copy of ``data`` starting on :data:`_ALIGN` bytes, as a mapping does: every entry's data then lies
    as it lies in a mapped file (the same alignment, so the same arithmetic wherever alignment picks the code path)."""
    raw = np.empty(len(data) + _ALIGN, np.uint8)
    start = -raw.ctypes.data % _ALIGN
    buf = raw[start:start + len(data)]
    buf[:] = np.frombuffer(data, np.uint8)
    return memoryview(buf)


def _check_directory(buf, name):
    """Refuse a zip whose end record declares more entries or a larger directory than a binding has, before the zip
    reader builds one object per declared entry."""
    tail = bytes(buf[max(0, len(buf) - 65557):])
    at = tail.rfind(b"PK\x05\x06")
    if at < 0 or at + 22 > len(tail):
        raise FormatError(name, "not a dresser binding (a zip with binding.json)")
    entries, size = struct.unpack("<H", tail[at + 10:at + 12])[0], struct.unpack("<I", tail[at + 12:at + 16])[0]
    if entries == 0xFFFF or size == 0xFFFFFFFF:  # zip64: its own end record, named by the locator before this one
        loc = at - 20
        if loc >= 0 and tail[loc:loc + 4] == b"PK\x06\x07":
            end64 = struct.unpack("<Q", tail[loc + 8:loc + 16])[0]
            if end64 + 56 <= len(buf) and bytes(buf[end64:end64 + 4]) == b"PK\x06\x06":
                entries, size = struct.unpack("<QQ", bytes(buf[end64 + 32:end64 + 40]) + bytes(buf[end64 + 40:
                                                                                                    end64 + 48]))
    if entries > MAX_ENTRIES or size > MAX_DIRECTORY_BYTES:
        raise FormatError(name, f"not a dresser binding: its zip directory declares {entries} entries in {size} "
                                f"bytes (a binding holds at most {MAX_ENTRIES})")


def _open(source):
    """(the zip, its buffer, the name to report): ``source`` a path (a regular file, mapped) or the binding's
    bytes."""
    if isinstance(source, (bytes, bytearray)):
        name = "<shared binding>"
    else:
        from .io.common import check_file

        name = check_file(source)
    buf = _Buffer.of(source, name)
    _check_directory(buf.buf, name)
    try:
        z = zipfile.ZipFile(_MapReader(buf.buf))
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, struct.error, OverflowError):
        raise FormatError(name, "not a dresser binding (a zip with binding.json)") from None
    return z, buf, name


class _MapReader(_io.RawIOBase):
    """The mapping as a seekable read-only stream, for the zip reader's directory (no second open of the file)."""

    def __init__(self, buf):
        self.buf, self.pos = buf, 0

    def readable(self):
        return True

    def seekable(self):
        return True

    def seek(self, pos, whence=0):
        self.pos = {0: pos, 1: self.pos + pos, 2: len(self.buf) + pos}[whence]
        return self.pos

    def tell(self):
        return self.pos

    def readinto(self, b):
        chunk = self.buf[self.pos:self.pos + len(b)]
        b[:len(chunk)] = chunk
        self.pos += len(chunk)
        return len(chunk)


def _no_constants(text):
    raise ValueError(f"{text} is not a number")


def _unique_keys(pairs):
    out = dict(pairs)
    if len(out) != len(pairs):
        raise ValueError("a key given twice")
    return out


def _meta(z, name):
    """binding.json, read with a bound and checked (format, version, its own digest)."""
    not_binding = FormatError(name, "not a dresser binding (a zip with binding.json)")
    try:
        info = z.getinfo("binding.json")
        if info.file_size > MAX_META_BYTES:
            raise FormatError(name, f"not a dresser binding: binding.json of {info.file_size} bytes (at most "
                                    f"{MAX_META_BYTES})")
        with z.open(info) as f:
            raw = f.read(MAX_META_BYTES + 1)
        if len(raw) > MAX_META_BYTES:
            raise FormatError(name, f"not a dresser binding: binding.json of more than {MAX_META_BYTES} bytes")
        meta = json.loads(raw.decode("utf-8"), parse_constant=_no_constants, object_pairs_hook=_unique_keys)
    except FormatError:
        raise
    except RecursionError:
        raise FormatError(name, "not a dresser binding: binding.json is nested too deeply") from None
    except (zipfile.BadZipFile, KeyError, UnicodeDecodeError, ValueError, OSError, EOFError, NotImplementedError,
            RuntimeError, zlib.error):
        raise not_binding from None
    if not isinstance(meta, dict) or meta.get("format") != "dresser-binding":
        raise FormatError(name, "not a dresser binding")
    version = meta.get("version")
    if isinstance(version, int) and not isinstance(version, bool) and 1 <= version < VERSION:
        raise FormatError(name, f"a binding of format version {version}, written by an earlier dresser; this one "
                                f"reads version {VERSION} only: bind again (--save-binding)")
    if version not in READS:
        raise FormatError(name, f"binding format version {str(version)[:20]!r}; this dresser reads "
                                f"{' and '.join(map(str, READS))}")
    try:
        ok = isinstance(meta.get("sha256"), str) and _meta_digest(meta) == meta["sha256"]
    except (ValueError, TypeError, RecursionError):
        ok = False
    if not ok:
        raise FormatError(name, "not a valid dresser binding: binding.json differs from its digest (changed after "
                                "it was saved): bind again")
    if meta.get("kind") not in KINDS or not isinstance(meta.get("inputs"), dict) or not isinstance(
            meta.get("options"), dict) or not isinstance(meta.get("entries"), dict) or "tree" not in meta:
        raise FormatError(name, "not a valid dresser binding: a damaged header")
    return meta


def _entries(z, buf, meta, name):
    """{entry name: ZipInfo} of the arrays, every one checked: a name dresser writes, once, stored inside the file, a
    digest recorded, used by the tree (and every entry the tree uses present)."""
    infos = {}
    for info in z.infolist():
        if info.filename == "binding.json":
            continue
        if not _ENTRY.fullmatch(info.filename) or info.filename in infos:
            raise FormatError(name, f"not a valid dresser binding: an entry named {info.filename[:60]!r}"
                                    + (" twice" if info.filename in infos else ""))
        if buf.span(info) is None:
            raise FormatError(name, f"not a valid dresser binding: entry {info.filename} is not stored as dresser "
                                    f"stores its arrays (uncompressed, inside the file)")
        infos[info.filename] = info
    recorded = meta["entries"]
    if set(recorded) != set(infos) or not all(isinstance(v, str) for v in recorded.values()):
        missing = sorted(set(recorded) ^ set(infos))
        raise FormatError(name, f"not a valid dresser binding: entry {missing[0][:60] if missing else '?'} is "
                                f"{'missing' if missing and missing[0] in recorded else 'not recorded'}")
    used = {f"{t['$a']}.npy" for t in _dicts(meta["tree"]) if isinstance(t.get("$a"), str)}
    if used != set(infos):
        extra = sorted(set(infos) - used) or sorted(used - set(infos))
        raise FormatError(name, f"not a valid dresser binding: entry {extra[0][:60]} is "
                                f"{'not used by its tree' if extra[0] in infos else 'missing'}")
    return infos


def _budget(inputs, file_size):
    """The bytes the arrays of a binding file of ``file_size`` bytes, made from these input objects, may take once
    decoded (see :data:`BUDGET_FILE`)."""
    total = 0
    for obj in inputs.values():
        for v in getattr(obj, "__dict__", {}).values():
            if isinstance(v, np.ndarray):
                total += v.nbytes
    return BUDGET_FLOOR + BUDGET_FILE * file_size + BUDGET_INPUTS * total


def read_meta(path):
    """The binding file's header (version, kind, inputs, options) without its arrays; ``path`` may be the bytes."""
    z, _, name = _open(path)
    with z:
        return _meta(z, name)


# ---------------------------------------------------------------------------------------------------------------------
# loading

#: factorizations started by :func:`prefetch`: (the file's identity, the entries of the node) -> the factorization
_PREFETCHED = {}


def _identity(path):
    st = os.stat(path)
    return os.path.realpath(path), st.st_size, st.st_mtime_ns, st.st_ino


def _factor(kind, A, cage):
    """The factorization a ``$cholesky`` (or ``$qdldl``) node stores the checked matrix ``A`` of."""
    if kind == "$qdldl":
        return _QdldlFactor(A)  # qdldl's own factorization (a machine without the kernels)
    return factor_cage_system(A) if cage else Cholesky(A)


def _standalone_matrix(node, arrays, name):
    """The matrix of a factorization node, checked on its own (square, its structure, finite entries), before it is
    factored ahead of the rest of the tree."""
    ctx = schema.Context(name, arrays, {}, BUDGET_FLOOR)
    where = "binding.solver.factor"
    kind = next(iter(node)) if isinstance(node, dict) and len(node) == 1 else None
    m = node.get(kind) if kind in ("$cholesky", "$qdldl") else None
    if not isinstance(m, dict) or set(m) != {"$sparse", "shape", "data", "indices", "indptr"} or \
            m["$sparse"] != "csc":
        ctx.fail(where, "expected a factorization")
    shape = m["shape"]
    if not isinstance(shape, list) or len(shape) != 2 or shape[0] != shape[1] or not isinstance(shape[0], int) or \
            isinstance(shape[0], bool) or not 0 < shape[0] < 2 ** 31:
        ctx.fail(where, "a factorization of a matrix that is not square")
    parts = [schema.array_node(m[k], ctx, where) for k in ("data", "indices", "indptr")]
    return kind, schema.sparse_matrix("csc", tuple(shape), *parts, ctx=ctx, where=where)


def prefetch(path):
    """Start the cage factorization a saved binding stores now, before the inputs are read and checked: where child
    processes factor (:mod:`dresser.deform.factor_process`), it then runs while they are. :func:`load` of the same,
    unchanged file takes it; a file that cannot be read, or whose matrix fails its checks, is left to :func:`load`
    to report."""
    try:
        z, buf, name = _open(path)
        with z:
            meta = _meta(z, name)
            infos = _entries(z, buf, meta, name)
            cage = _cage_factors(meta["tree"])
            for node in [t for t in _factor_nodes(meta["tree"]) if id(t) in cage]:
                keys = _entry_keys(node)
                arrays = {k: buf.array(infos[f"{k}.npy"]) for k in keys}
                kind, A = _standalone_matrix(node, arrays, name)
                _PREFETCHED[(_identity(name), frozenset(keys))] = _factor(kind, A, True)
    except (FormatError, ValidationError, OSError, ValueError, KeyError, TypeError, EOFError, RuntimeError,
            zipfile.BadZipFile):
        return


def load(path, kind, inputs, *, options=None):
    """The binding saved at ``path`` (or given as its bytes), checked as the module docstring says, and against the
    files it was made from: ``inputs`` {name: (file path, the object read from it)} must have the digests it
    recorded, and ``options`` the options it was made with."""
    given = path
    z, buf, path = _open(path)
    with z:
        meta = _meta(z, path)
        if meta.get("kind") != kind:
            raise ValidationError(f"{path}: a {meta.get('kind')} binding, not a {kind} binding")
        recorded = meta["inputs"]
        for name, (p, _) in inputs.items():
            entry = recorded.get(name)
            if not isinstance(entry, dict) or not isinstance(entry.get("sha256"), str):
                raise ValidationError(f"{path}: was not made with a {name.replace('_', ' ')}")
            if file_digest(p) != entry["sha256"]:
                raise ValidationError(f"{path}: was made from another {name.replace('_', ' ')} than {p} (it was made "
                                      f"from {str(entry.get('file'))[:200]}, whose digest differs): bind again")
        extra = sorted(set(recorded) - set(inputs))
        if extra:
            raise ValidationError(f"{path}: was made with a {extra[0][:40].replace('_', ' ')}, which this run does "
                                  f"not give: bind again")
        if options is not None:
            unknown = sorted(set(options) - set(meta["options"]))
            if unknown:
                raise ValidationError(f"{path}: was made by an earlier dresser, without the option "
                                      f"{unknown[0].replace('_', '-')}: bind again (--save-binding)")
            for k, v in meta["options"].items():
                if options.get(k) != v:
                    raise ValidationError(f"{path}: was made with {k[:40].replace('_', '-')} {repr(v)[:80]}, this run "
                                          f"asks for {options.get(k)!r}: bind again")
        infos = _entries(z, buf, meta, path)
        objects = {n: obj for n, (_, obj) in inputs.items() if obj is not None}
        total = sum(i.file_size for i in infos.values())  # (inside the file: the entries' spans are checked)
        budget = _budget(objects, len(buf.buf))
        arrays = {}
        for entry, info in infos.items():
            try:
                arrays[entry[:-4]] = buf.array(info)
            except ValueError as e:
                raise FormatError(path, f"not a valid dresser binding: entry {entry}: {e}") from None
        from concurrent.futures import ThreadPoolExecutor

        with ThreadPoolExecutor(max_workers=2, thread_name_prefix="dresser-load") as side:
            # every entry's digest, on a side thread (hashlib releases the interpreter lock)
            digests = side.submit(lambda: [e for e, i in infos.items() if not buf.digest_ok(i, meta["entries"][e])])

            def changed():
                bad = digests.result()
                if bad:
                    return FormatError(path, f"not a valid dresser binding: entry {bad[0]} differs from its digest "
                                             f"(changed after it was saved): bind again")
                return None

            ctx = schema.Context(path, arrays, objects, budget - total, factor=_factor)
            try:
                # the factorizations first, each checked on its own and factored on a side thread while the tree is
                # decoded (cholespy holds the interpreter lock for much of it, so the overlap is partial)
                from_file = not isinstance(given, (bytes, bytearray))
                file_id = _identity(path) if from_file else None  # what a prefetch of this file is filed under
                cage = _cage_factors(meta["tree"])
                for node in _factor_nodes(meta["tree"]):
                    ready = _PREFETCHED.pop((file_id, frozenset(_entry_keys(node))), None) if from_file else None
                    if ready is not None:  # started by prefetch from this very file
                        ctx.pending[id(node)] = side.submit(lambda f=ready: f)
                    else:
                        fkind, A = _standalone_matrix(node, arrays, path)
                        ctx.pending[id(node)] = side.submit(_factor, fkind, A, id(node) in cage)
                binding = schema.load_tree(kind, meta["tree"], ctx)
            except FormatError:
                err = changed()  # a changed entry is the better reason to give
                if err is not None:
                    raise err from None
                raise
            finally:
                for f in ctx.pending.values():
                    f.cancel()
            err = changed()
            if err is not None:
                raise err
            return binding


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
    return [t for t in _dicts(tree) if len(t) == 1 and ("$cholesky" in t or "$qdldl" in t)]


def _cage_factors(tree):
    """The ids of the factorization nodes that are an ArapSolver's ``factor`` (the cage's system)."""
    return {id(t["fields"]["factor"]) for t in _dicts(tree) if t.get("$obj") == "ArapSolver"
            and isinstance(t.get("fields"), dict) and isinstance(t["fields"].get("factor"), dict)}


def _entry_keys(tree):
    """The entries (array keys) a subtree refers to."""
    return {t["$a"] for t in _dicts(tree) if isinstance(t.get("$a"), str)}


def obtain(kind, inputs, options, bind, *, load_from=None, save_to=None, protect=()):
    """The binding of a run: loaded from ``load_from`` (checked against ``inputs`` and ``options``) or made by
    ``bind()``; saved to ``save_to`` when given."""
    binding = load(load_from, kind, inputs, options=options) if load_from else bind()
    if save_to:
        save(save_to, binding, kind, inputs, options=options, protect=protect)
    return binding
