"""What every reader and writer shares, and every module that reads or writes a file outside them (reports,
bindings, batch summaries): safe file access, atomic output, digests, JSON, text parsing with locations."""

from __future__ import annotations

import json
import os
import re
import stat
import tempfile
import warnings
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from ..errors import FormatError, OutputError

#: Upper bound on any count a reader accepts before it has checked it against the file size.
MAX_ELEMENTS = 2**31 - 1


#: ``FILE:PATH``, one object of a scene file (``scene.usda:/Root/Groom``)
_OBJECT_RE = re.compile(r"^(.*?\.(?:[A-Za-z0-9]+)):(/.*)$")


def split_object(path):
    """(file, object path or None) of ``FILE:PATH``; a plain path gives (path, None).

    >>> split_object("scene.usda:/Root/Groom")
    ('scene.usda', '/Root/Groom')
    >>> split_object("head.obj")
    ('head.obj', None)
    """
    text = os.fspath(path)
    m = _OBJECT_RE.match(text)
    if m is None or os.path.exists(text):  # a file whose name has ':/' in it is that file
        return path, None
    return m.group(1), m.group(2)


def pick_object(path, meshes, curves, kind, object, prefer, name, noun, types):
    """The object of a scene file to read and its kind (USD, Alembic): the one whose ``name(item)`` is ``object``,
    else the only one of the kind asked (or, in a file holding both kinds, preferred). ``noun``: what the format
    calls its objects ('prim'); ``types``: its schema names per kind, for the message when there is none."""
    def names(items, limit=5):
        text = ", ".join(name(x) for x in items[:limit])
        return text + (f" and {len(items) - limit} more" if len(items) > limit else "")

    if object is not None:
        for items, k in ((meshes, "mesh"), (curves, "curves")):
            for x in items:
                if name(x) == object:
                    if kind is not None and kind != k:
                        raise FormatError(path, f"{object} holds {k}, expected {kind}")
                    return x, k
        held = ", ".join(f"{name(x)} ({k})" for items, k in ((meshes, "mesh"), (curves, "curves")) for x in items[:5])
        raise FormatError(path, f"holds no mesh or curves at {object}; it holds {held or 'no geometry'}")
    if kind is None:
        if meshes and curves:
            if prefer == "curves" and len(curves) == 1:
                kind = "curves"
            elif prefer == "mesh" and len(meshes) == 1:
                kind = "mesh"
            else:
                raise FormatError(path, f"holds meshes ({names(meshes)}) and curves ({names(curves)}): name "
                                        f"one as {path}:{name((curves if prefer == 'curves' else meshes)[0])}")
        else:
            kind = "mesh" if meshes else ("curves" if curves else None)
    items = meshes if kind == "mesh" else curves
    if not items:
        raise FormatError(path, f"holds no {types.get(kind, 'mesh or curves')} {noun}")
    if len(items) > 1:
        raise FormatError(path, f"holds {len(items)} {kind} {noun}s ({names(items)}): name one as "
                                f"{path}:{name(items[0])}")
    return items[0], kind


def check_file(path):
    """``path`` as a Path, if it names a regular file (after symlinks); a clear FormatError for a missing path, a
    folder, or anything else that is not a file (a named pipe would block the read forever, a device never end)."""
    p = Path(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        raise FormatError(p, "no such file") from None
    except OSError as e:
        raise FormatError(p, f"cannot be read ({e.strerror})") from None
    if stat.S_ISDIR(st.st_mode):
        raise FormatError(p, "is a folder, not a file")
    if not stat.S_ISREG(st.st_mode):
        raise FormatError(p, f"is {_file_kind(st.st_mode)}, not a regular file")
    return p


def _file_kind(mode):
    if stat.S_ISFIFO(mode):
        return "a named pipe"
    if stat.S_ISSOCK(mode):
        return "a socket"
    return "a device" if stat.S_ISCHR(mode) or stat.S_ISBLK(mode) else "a special file"


def open_regular(path):
    """A binary file object of ``path``, opened without blocking and checked to be a regular file once open (a file
    replaced by a named pipe between a check and the opening is refused, not waited on)."""
    p = check_file(path)
    try:
        fd = os.open(p, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0))
    except OSError as e:
        raise FormatError(p, f"cannot be read ({e.strerror})") from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        raise FormatError(p, f"is {_file_kind(mode)}, not a regular file")
    return os.fdopen(fd, "rb")


def read_bytes(path):
    """Whole file as bytes; a clear FormatError for a missing path, a folder, a file that is not a regular file or
    an empty file."""
    p = Path(path)
    try:
        with open_regular(p) as f:
            data = f.read()
    except OSError as e:
        raise FormatError(p, f"cannot be read ({e.strerror})") from None
    if not data.strip():
        raise FormatError(p, "file is empty")
    return data


def decode_text(path, data):
    """Decode a text format (UTF-8, latin-1 fallback); binary garbage is refused with its byte offset."""
    nul = data.find(b"\x00")
    if nul >= 0:
        raise FormatError(path, "binary data in a text format (NUL byte)", offset=nul)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError:
        text = data.decode("latin-1")
        bad = sum(1 for ch in text[:4096] if ord(ch) < 32 and ch not in "\t\r\n\f\v")
        if bad:
            raise FormatError(path, "binary data in a text format (control bytes)") from None
        return text


def check_count(path, name, count, item_bytes, available, offset):
    """Refuse a count read from a file unless the file really holds that many items of ``item_bytes``.

    This runs before any allocation sized by the count, so a corrupt header cannot exhaust memory.
    """
    if count < 0 or count > MAX_ELEMENTS:
        raise FormatError(path, f"{name} = {count} is not a valid count", offset=offset)
    need = count * item_bytes
    if need > available:
        raise FormatError(
            path,
            f"{name} = {count} needs {need} bytes but only {available} remain: file truncated or count wrong",
            offset=offset,
        )


#: A number token as the text formats write them: decimal, optional exponent, nan / inf (no Python-only spellings
#: such as ``1_0`` or hexadecimal)
_NUMBER_TOKEN = re.compile(r"[+-]?(?:\d+\.?\d*(?:[eE][+-]?\d+)?|\.\d+(?:[eE][+-]?\d+)?|nan|inf|infinity)", re.I)
_INT_TOKEN = re.compile(r"[+-]?\d+")


def parse_numbers(text, dtype=np.float64):
    """(q,) the whitespace-separated numbers at the start of ``text``, at C speed, or None when numpy refuses it.
    numpy's parser stops, warns or raises at the first bad token depending on its version: the caller compares the
    count it expects (every caller knows it) and, when short or None, finds the culprit and names its line."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            return np.fromstring(text, dtype=dtype, sep=" ")
        except (ValueError, OverflowError):
            return None


def parse_tokens(tokens, dtype=np.float64):
    """(q,) the numbers ``tokens`` (strings) hold, one at a time, or None when one is not a number (of ``dtype``:
    integers must be integers within int64). The careful path of :func:`parse_numbers`: what numpy refused, or a
    spelling it reads differently."""
    pattern = _INT_TOKEN if np.issubdtype(dtype, np.integer) else _NUMBER_TOKEN
    out = np.empty(len(tokens), dtype)
    for i, t in enumerate(tokens):
        if not pattern.fullmatch(t):
            return None
        v = int(t) if pattern is _INT_TOKEN else float(t)
        if pattern is _INT_TOKEN and not -2**63 <= v < 2**63:
            return None
        out[i] = v
    return out


def number_text(x):
    """Shortest text that reads back as exactly ``x`` (float64), written without a trailing ``.0``."""
    t = repr(x)
    return t[:-2] if t.endswith(".0") else t


def floats_text(a):
    """Rows of a 2D float array as lines of shortest round-trip numbers (exact on read back)."""
    a = np.asarray(a, dtype=np.float64)
    return [" ".join(map(number_text, row)) for row in a.tolist()]


def resolve(path):
    return Path(os.path.abspath(os.fspath(path)))


_DIGESTS = {}


def file_digest(path):
    """SHA-256 (hex) of a file, or of the file part of ``FILE:PATH``; remembered per (path, size, modification
    time) within a process, as a batch's jobs and a saved binding's checks share their sources and assets."""
    import hashlib

    file = split_object(path)[0]
    st = os.stat(file)
    key = (os.path.abspath(file), st.st_size, st.st_mtime_ns)
    if key not in _DIGESTS:
        h = hashlib.sha256()
        with open_regular(file) as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                h.update(chunk)
        _DIGESTS[key] = h.hexdigest()
    return _DIGESTS[key]


class Note(str):
    """A writer's remark that is not a loss (what it could not know, such as the data's units): ``io.write`` hands
    these to its ``notes`` list instead of returning them with the losses, and ``on_loss='raise'`` ignores them."""


def refuse_overwriting_inputs(output, inputs):
    """OutputError if ``output`` is one of ``inputs`` (same path or same file through a link)."""
    out = resolve(output)
    for inp in inputs:
        if inp is None:
            continue
        src = resolve(split_object(inp)[0])
        same = out == src
        if not same and out.exists() and src.exists():
            try:
                same = os.path.samefile(out, src)
            except OSError:
                same = False
        if same:
            raise OutputError(f"output {output} is the input {inp}: refusing to overwrite an input")


def check_output(path, inputs=()):
    """Before any work: ``path`` can be written (its folder exists) and is none of ``inputs``."""
    refuse_overwriting_inputs(path, inputs)
    parent = resolve(path).parent
    if parent.exists() and not parent.is_dir():
        raise OutputError(f"output folder {parent} is a file, not a folder (writing {path})")
    if not parent.is_dir():
        raise OutputError(f"output folder {parent} does not exist (writing {path})")


def temp_path_beside(path):
    """A fresh temporary path in the output's folder that keeps its extension (USD picks format by it)."""
    out = resolve(path)
    if not out.parent.is_dir():
        raise OutputError(f"output folder {out.parent} does not exist")
    fd, tmp = tempfile.mkstemp(prefix=f".{out.stem}.", suffix=out.suffix, dir=out.parent)
    os.close(fd)
    return Path(tmp)


def _umask():
    mask = os.umask(0)
    os.umask(mask)
    return mask


_FILE_MODE = 0o666 & ~_umask()


def commit(tmp, path):
    """Move a finished temporary file onto its final path atomically (same folder, so one rename).

    mkstemp creates files readable by the owner only; the output gets the usual umask-based mode.
    """
    os.chmod(tmp, _FILE_MODE)
    os.replace(tmp, resolve(path))


def discard(tmp):
    try:
        os.unlink(tmp)
    except FileNotFoundError:
        pass


@contextmanager
def atomic_path(path, inputs=()):
    """Yield a temporary path beside ``path``; on success it replaces ``path`` in one rename, on failure it goes.

    Writing onto one of ``inputs`` is refused before anything is created.
    """
    refuse_overwriting_inputs(path, inputs)
    tmp = temp_path_beside(path)
    try:
        yield tmp
        commit(tmp, path)
    except BaseException:
        discard(tmp)
        raise


def write_text(path, text, inputs=()):
    """Write UTF-8 text atomically (see :func:`atomic_path`)."""
    with atomic_path(path, inputs) as tmp:
        Path(tmp).write_text(text, encoding="utf-8")


def write_json(path, data, inputs=()):
    """Write a report as sorted, indented JSON, atomically and byte-stable."""
    write_text(path, json.dumps(data, indent=1, sort_keys=True) + "\n", inputs)
