"""USD (``.usda``, ``.usdc``, ``.usd``) through ``usd-core`` (install ``dresser[usd]``).

Meshes are ``UsdGeomMesh``: points, faceVertexCounts/Indices, normals, ``primvars:st`` (vertex or
faceVarying, indexed), further primvars with their interpolation, and face sets as ``UsdGeomSubset``\\ s
(family ``materialBind`` for materials, ``group``/``object``/``smoothing`` for the others; the original label
is kept in the subset's customData). Curves are ``UsdGeomBasisCurves`` (linear; cubic bezier, bspline,
catmullRom) or ``UsdGeomNurbsCurves`` (order, knots, ranges, pointWeights), with ``widths`` and primvars.
A file is a scene: one of its geometry prims is read, named as ``FILE:/Prim/Path``, or the one prim of the kind
asked or preferred (:func:`list_objects` lists them); its world transform is applied on reading, the stage's
``metersPerUnit`` and ``upAxis`` are kept where authored. USD stores points as float32: a float64 source loses precision
(reported by the writer).
"""

from __future__ import annotations

import contextlib
import io
import logging
import os
import sys
import tempfile

import numpy as np

from ..errors import FormatError, MissingDependencyError, UnsupportedError
from ..model import Curves, FaceSet, Mesh
from .common import Note, pick_object, read_bytes

_FAMILY_OF_SET = {"group": "group", "object": "object", "material": "materialBind", "smoothing": "smoothing"}
_SET_OF_FAMILY = {v: k for k, v in _FAMILY_OF_SET.items()}
_SPECIAL_PRIMVARS = {"st", "normals", "widths", "displayColor", "displayOpacity"}
#: a strand's root UV: written as Blender's hair attribute (``surface_uv_coordinate``, texCoord2f per curve); read
#: under that name, Unreal's groom name, or dresser's own earlier one
ROOT_UV = "surface_uv_coordinate"
ROOT_UV_NAMES = ("surface_uv_coordinate", "groom_root_uv", "root_uv")


def _pxr():
    try:
        from pxr import Gf, Sdf, Tf, Usd, UsdGeom, Vt
    except ImportError:
        raise MissingDependencyError("USD support needs usd-core: pip install 'dresser[usd]'") from None
    return Usd, UsdGeom, Sdf, Vt, Gf, Tf


def _np(value, dtype=None):
    if value is None:
        return None
    arr = np.array(value)
    return arr.astype(dtype) if dtype is not None else arr


def read(path, kind=None, object=None, prefer=None):
    _pxr()
    return _guarded(path, lambda: _read(path, kind, object, prefer))


def _guarded(path, work):
    """``work()`` (which opens ``path`` with USD) behind every defence against damaged files. USD reports a damaged
    file three ways: Tf.ErrorException (a RuntimeError with a multi-line text), a Python error while that text is
    decoded, and diagnostics printed straight onto the process's stderr. All three become one FormatError; what USD
    printed goes to the debug log, never onto the user's terminal. Before that, the bytes are checked
    (:func:`_checked_bytes`), a binary file is read once in a child process (:func:`_probe`), and the address space is
    capped while USD reads."""
    data = _checked_bytes(path)
    size = len(data)
    if data.startswith(b"PXR-USDC"):
        _probe(path, data)
    with diagnostics_captured(), _address_space_guard(size):
        try:
            return work()
        except FormatError:
            raise
        except MemoryError:
            raise _too_big(path, size) from None
        except (RuntimeError, UnicodeError, ValueError, TypeError, IndexError, OverflowError) as e:
            if "bad_alloc" in _text(e):
                raise _too_big(path, size) from None
            raise _usd_error(path, e) from None


def _open(path):
    from pxr import Usd

    stage = Usd.Stage.Open(str(path), Usd.Stage.LoadAll)
    if stage is None:
        raise FormatError(path, "USD cannot open it")
    return stage


#: the crate file's structural sections: each starts with a count of its entries
_CRATE_COUNTED = {b"TOKENS", b"STRINGS", b"FIELDS", b"FIELDSETS", b"PATHS", b"SPECS"}
#: entries a byte of a section can hold at most: LZ4 compresses at most ~255:1 and USD's integer coding packs four
#: small integers in a byte, so more than this many per byte is a damaged count
_CRATE_ENTRIES_PER_BYTE = 1024


def _check_crate(path, data):
    """The table of contents of a binary USD (crate) file, checked before USD reads it: every section inside the
    file and no section claiming more entries than its bytes can encode. USD trusts these numbers: a flipped bit in a
    section size makes it map what the size says, one in a spec count makes it build an error message that large.
    Layout (USD's crateFile.cpp): magic, 8 version bytes, the table's offset; the table is a count and 32-byte
    entries (name, start, size); a section of version 0.4 and later starts with its entry count."""
    import struct

    n = len(data)
    if n < 24:
        raise FormatError(path, "binary USD file shorter than its header", offset=n)
    major, minor = data[8], data[9]
    (toc,) = struct.unpack_from("<q", data, 16)
    if not 24 <= toc <= n - 8:
        raise FormatError(path, f"table of contents at {toc} lies outside the file ({n} bytes)", offset=16)
    (count,) = struct.unpack_from("<Q", data, toc)
    if count > (n - toc - 8) // 32:
        raise FormatError(path, f"table of contents lists {count} sections; the file has room for "
                                f"{(n - toc - 8) // 32}", offset=toc)
    for i in range(count):
        at = toc + 8 + 32 * i
        name, start, size = struct.unpack_from("<16sqq", data, at)
        name = name.split(b"\0", 1)[0]
        label = name.decode("ascii", "replace")
        if start < 0 or size < 0 or start + size > n:
            raise FormatError(path, f"section {label!r} ({size} bytes at {start}) lies outside the file ({n} bytes)",
                              offset=at + 16)
        if name in _CRATE_COUNTED and (major, minor) >= (0, 4) and size >= 8:
            (entries,) = struct.unpack_from("<Q", data, start)
            if entries > _CRATE_ENTRIES_PER_BYTE * size:
                raise FormatError(path, f"section {label!r} claims {entries} entries in {size} bytes "
                                        "(a damaged count)", offset=start)


def _checked_bytes(path):
    """The file's bytes, refused before USD sees them where USD would mishandle them: missing, a folder, empty (the
    same errors as every format), text that is not UTF-8, a crate whose table of contents is damaged."""
    data = read_bytes(path)
    if data.startswith(b"#usda"):  # text layers are UTF-8; USD's own message would quote the bad bytes undecodably
        try:
            data.decode("utf-8")
        except UnicodeDecodeError as u:
            raise FormatError(path, f"USD text holds byte 0x{data[u.start]:02x}, which is not UTF-8",
                              line=data.count(b"\n", 0, u.start) + 1) from None
    if data.startswith(b"PXR-USDC"):
        _check_crate(path, data)
    return data


#: what the probe process does: everything the reader will, and more (every attribute of every prim)
_PROBE = """
import sys
try:
    import resource
    soft, hard = resource.getrlimit(resource.RLIMIT_AS)
    want = int(sys.argv[2])
    if hard == resource.RLIM_INFINITY or want < hard:
        resource.setrlimit(resource.RLIMIT_AS, (want, hard))
except (ImportError, ValueError, OSError):
    pass
from pxr import Usd, UsdGeom
stage = Usd.Stage.Open(sys.argv[1], Usd.Stage.LoadAll)
for prim in stage.Traverse():
    for attr in prim.GetAttributes():
        attr.Get()
    prim.GetCustomData()
    if prim.IsA(UsdGeom.Imageable):
        for pv in UsdGeom.PrimvarsAPI(prim).GetPrimvars():
            pv.ComputeFlattened()
    if prim.IsA(UsdGeom.Xformable):
        UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default())
"""


_PROBED = {}  # sha256 of a file's bytes -> the probe's verdict (None: fine, else the FormatError's message)


def _probe(path, data):
    """Read a binary USD file once in a child process before this process reads it: a damaged crate file can make
    USD itself crash (a segmentation fault in its composition, found by fuzzing), which no exception handler here
    survives. A child that dies by a signal means the file is refused; any other ending (USD's own error, a missing
    interpreter) lets the real read answer. Costs one interpreter start with USD; ``DRESSER_USD_PROBE=0`` skips it
    for trusted files (the same bytes are probed once per process)."""
    import hashlib

    if os.environ.get("DRESSER_USD_PROBE", "1") == "0":
        return
    key = hashlib.sha256(data).hexdigest()  # the same bytes read again (info, then convert): probed once
    if key not in _PROBED:
        _PROBED[key] = _run_probe(path, len(data))
    if _PROBED[key] is not None:
        raise FormatError(path, _PROBED[key])


def _run_probe(path, size):
    import signal
    import subprocess

    limit = 10.0 + 3.0 * size / 1e6
    # the child's address space is capped like this process's own read (the interpreter and USD's libraries first)
    memory = 2 * USD_READ_ALLOWANCE + USD_READ_ALLOWANCE_PER_THREAD * (os.cpu_count() or 1) + USD_READ_FACTOR * size
    try:
        proc = subprocess.run([sys.executable, "-c", _PROBE, os.fspath(path), str(memory)], stdin=subprocess.DEVNULL,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=limit)
    except subprocess.TimeoutExpired:
        return f"USD did not finish reading it in {limit:.0f} s (corrupt data)"
    except OSError:  # no interpreter to start: the read itself answers
        return None
    if proc.returncode < 0:
        try:
            name = signal.Signals(-proc.returncode).name
        except ValueError:
            name = f"signal {-proc.returncode}"
        return f"not valid USD: USD crashed reading it ({name}; corrupt data)"
    return None


def _too_big(path, size):
    return FormatError(path, f"not valid USD: its counts ask for more memory than {size} bytes of USD can hold "
                             "(corrupt data)")


#: what a USD read may add to the process's address space: a fixed allowance (USD's own caches and threads: a stack
#: and a malloc arena each), plus this many times the file's size (a crate file's arrays are compressed)
USD_READ_ALLOWANCE = 2**30
USD_READ_ALLOWANCE_PER_THREAD = 96 * 2**20
USD_READ_FACTOR = 64


@contextlib.contextmanager
def _address_space_guard(nbytes):
    """Cap the address space while USD reads a file of ``nbytes``: a corrupt crate file can make USD allocate what
    its damaged counts say (gigabytes for a file of a few kB, faulted in page by page before USD finds the read out
    of bounds). Under the cap the allocation fails at once and USD reports ``std::bad_alloc``. A lower limit already
    set is kept; where the resource module or /proc is missing (not Linux) nothing is capped."""
    try:
        import resource

        soft, hard = resource.getrlimit(resource.RLIMIT_AS)
        with open("/proc/self/statm") as f:
            used = int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
    except (ImportError, OSError, ValueError):
        yield
        return
    cap = used + USD_READ_ALLOWANCE + USD_READ_ALLOWANCE_PER_THREAD * (os.cpu_count() or 1) + USD_READ_FACTOR * nbytes
    if hard != resource.RLIM_INFINITY:
        cap = min(cap, hard)
    if soft != resource.RLIM_INFINITY and soft <= cap:
        yield
        return
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_AS, (soft, hard))


def _geometry(stage):
    """(meshes, curves): the geometry prims of a stage, in traversal order."""
    from pxr import UsdGeom

    meshes, curves = [], []
    for prim in stage.Traverse():
        if prim.IsA(UsdGeom.Mesh):
            meshes.append(prim)
        elif prim.IsA(UsdGeom.BasisCurves) or prim.IsA(UsdGeom.NurbsCurves):
            curves.append(prim)
    return meshes, curves


def _pick(path, meshes, curves, kind, object, prefer):
    """The prim to read and its kind: the one named ``object``, else the only one of the kind asked (or preferred)."""
    from pxr import Sdf

    if object is not None and not Sdf.Path.IsValidPathString(object):
        raise FormatError(path, f"{object!r} is not a USD prim path (FILE:/Root/Name)")
    return pick_object(path, meshes, curves, kind, object, prefer, lambda p: str(p.GetPath()), "prim",
                       {"mesh": "UsdGeomMesh", "curves": "BasisCurves or NurbsCurves"})


def list_objects(path):
    """Every mesh and curves prim of a USD file: dicts of ``path``, ``kind``, ``points`` and ``faces`` / ``curves``,
    meshes first, each in traversal order (errors as :func:`read`'s)."""
    _pxr()
    return _guarded(path, lambda: _objects(path))


def _objects(path):
    from pxr import UsdGeom

    stage = _open(path)  # kept while its prims are read: they hold only a weak reference to it
    meshes, curves = _geometry(stage)
    out = []
    for prim in meshes:
        m = UsdGeom.Mesh(prim)
        pts, counts = m.GetPointsAttr().Get(), m.GetFaceVertexCountsAttr().Get()
        out.append({"path": str(prim.GetPath()), "kind": "mesh", "points": len(pts or ()), "faces": len(counts or ())})
    for prim in curves:
        c = UsdGeom.Curves(prim)
        pts, counts = c.GetPointsAttr().Get(), c.GetCurveVertexCountsAttr().Get()
        out.append({"path": str(prim.GetPath()), "kind": "curves", "points": len(pts or ()),
                    "curves": len(counts or ())})
    return out


def _read(path, kind, object=None, prefer=None):
    from pxr import Usd, UsdGeom

    stage = _open(path)
    meshes, curves = _geometry(stage)
    prim, kind = _pick(path, meshes, curves, kind, object, prefer)
    meta = {"usd_prim_path": str(prim.GetPath())}
    # units and up axis only where the file says them (unauthored, USD's fallbacks 0.01 and Y are guesses)
    if stage.HasAuthoredMetadata(UsdGeom.Tokens.metersPerUnit):
        meta["meters_per_unit"] = float(UsdGeom.GetStageMetersPerUnit(stage))
    if stage.HasAuthoredMetadata(UsdGeom.Tokens.upAxis):
        meta["up_axis"] = str(UsdGeom.GetStageUpAxis(stage))
    xf = UsdGeom.Xformable(prim).ComputeLocalToWorldTransform(Usd.TimeCode.Default())
    M = np.array(xf, dtype=np.float64).T  # Gf matrices are row-vector convention
    if not np.isfinite(M).all():
        raise FormatError(path, f"prim {prim.GetPath()}: its transform is not finite")
    transform = None if np.allclose(M, np.eye(4), atol=0, rtol=0) else M
    if transform is not None:
        meta["usd_applied_transform"] = transform.tolist()
    try:
        if kind == "mesh":
            return _read_mesh(path, prim, meta, transform)
        return _read_curves(path, prim, meta, transform)
    except (ValueError, TypeError, IndexError) as e:
        raise FormatError(path, f"prim {prim.GetPath()}: {_text(e)}") from None


def _text(exc):
    """The message of an exception from USD, whatever bytes it holds: its text, or (when that cannot be decoded:
    the parser quotes the damaged bytes) the errors of it that can."""
    try:
        return str(exc)
    except Exception:  # noqa: BLE001 - a message that cannot be decoded is still an answer
        pass
    parts = []
    for err in getattr(exc, "args", ()):
        try:
            parts.append(str(err))
        except Exception:  # noqa: BLE001
            continue
    return "\n".join(parts) or type(exc).__name__


@contextlib.contextmanager
def diagnostics_captured():
    """Collect what USD prints on the process's stderr (file descriptor 2) while the block runs: its warnings
    (``Warning: in ...``, ``failed call to posix_madvise``) are written by C++ straight to the descriptor, past
    Python. Yields a list that holds the captured lines once the block ends; they also go to the ``dresser.usd``
    debug log. Nested use captures once."""
    global _capturing
    lines = []
    if _capturing:
        yield lines
        return
    _capturing = True
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError):  # no usable descriptor 2 (an embedding host): nothing to capture
        _capturing = False
        yield lines
        return
    try:
        with tempfile.TemporaryFile() as tmp:
            os.dup2(tmp.fileno(), 2)
            python_side = io.StringIO()  # errors the bindings print through sys.stderr (PyErr_Print)
            try:
                with contextlib.redirect_stderr(python_side):
                    yield lines
            finally:
                os.dup2(saved, 2)
                tmp.seek(0)
                text = tmp.read().decode("utf-8", "replace") + python_side.getvalue()
                lines.extend(line for line in text.splitlines() if line.strip())
                for line in lines:
                    _log.debug("USD: %s", line)
    finally:
        os.close(saved)
        _capturing = False


_capturing = False
_log = logging.getLogger("dresser.usd")


def _usd_error(path, exc):
    """A one-line FormatError from USD's multi-line diagnostics, keeping the parser's line number."""
    import re

    text = _text(exc)
    messages = re.findall(r"Error in '[^']*' at line \d+ in file [^:]+ : '(.*?)'\s*(?=\n\s*Error in|$)",
                          text, flags=re.S)
    first = " ".join((messages[0] if messages else text).split())
    m = re.match(r".*?:(\d+):(\d+): (.*)", first)
    if m:
        return FormatError(path, f"not valid USD: {m.group(3)}", line=int(m.group(1)))
    first = re.sub(r"@[^@]*@", "", first).strip()
    return FormatError(path, f"not valid USD ({first[:200] or type(exc).__name__})")


def _points(path, prim, transform):
    from pxr import UsdGeom

    pts = UsdGeom.PointBased(prim).GetPointsAttr().Get()
    if pts is None or len(pts) == 0:
        raise FormatError(path, f"prim {prim.GetPath()} has no points")
    P = _np(pts, np.float64).reshape(-1, 3)
    if not np.isfinite(P).all():
        bad = int(np.flatnonzero(~np.isfinite(P).all(axis=1))[0])
        raise FormatError(path, f"prim {prim.GetPath()}: point {bad} is not finite")
    if transform is not None:
        P = P @ transform[:3, :3].T + transform[:3, 3]
    return P


def _primvars(prim, skip):
    """(name, interpolation, values, type name) of every authored primvar not in ``skip``."""
    from pxr import UsdGeom

    out = []
    for pv in UsdGeom.PrimvarsAPI(prim).GetPrimvars():
        name = pv.GetPrimvarName()
        if name in skip or not pv.HasAuthoredValue():
            continue
        values = pv.ComputeFlattened()
        if values is None:
            continue
        tname = str(pv.GetTypeName())
        arr = np.array(list(values)) if tname.startswith("string") or tname.startswith("token") else np.array(values)
        if tname.startswith("token"):
            arr = arr.astype(str)
        out.append((str(name), str(pv.GetInterpolation()), arr, tname))
    return out


def _read_mesh(path, prim, meta, transform):
    from pxr import UsdGeom

    mesh = UsdGeom.Mesh(prim)
    V = _points(path, prim, transform)
    counts = _np(mesh.GetFaceVertexCountsAttr().Get(), np.int64)
    idx = _np(mesh.GetFaceVertexIndicesAttr().Get(), np.int64)
    if counts is None or idx is None or counts.size == 0:
        raise FormatError(path, f"mesh {prim.GetPath()} has no faces")
    n, m, c = V.shape[0], counts.size, idx.size
    if int(counts.sum()) != c:
        raise FormatError(path, f"faceVertexCounts add up to {int(counts.sum())}, faceVertexIndices has {c}")
    if idx.min() < 0 or idx.max() >= n:
        raise FormatError(path, f"faceVertexIndices refer past the {n} points")
    types = {}
    uv = face_uv = None
    pv_api = UsdGeom.PrimvarsAPI(prim)
    st = pv_api.GetPrimvar("st")
    if st and st.HasAuthoredValue():
        vals = _np(st.Get(), np.float64).reshape(-1, 2)
        interp = st.GetInterpolation()
        ind = _np(st.GetIndices(), np.int64) if st.IsIndexed() else None
        types["st"] = str(st.GetTypeName())
        if interp == UsdGeom.Tokens.faceVarying:
            uv, face_uv = vals, (ind if ind is not None else np.arange(c, dtype=np.int64))
            meta["usd_st_indexed"] = ind is not None
        elif interp in (UsdGeom.Tokens.vertex, UsdGeom.Tokens.varying):
            uv = vals[ind] if ind is not None else vals
        else:
            raise FormatError(path, f"primvars:st with {interp} interpolation is not supported")
    normals = face_normals = None
    nattr = mesh.GetNormalsAttr()
    npv = pv_api.GetPrimvar("normals")
    nind = None
    if npv and npv.HasAuthoredValue():
        ninterp = npv.GetInterpolation()
        if npv.IsIndexed() and ninterp == UsdGeom.Tokens.faceVarying:
            nvals, nind = _np(npv.Get(), np.float64), _np(npv.GetIndices(), np.int64)
        else:
            nvals = _np(npv.ComputeFlattened(), np.float64)
    elif nattr.HasAuthoredValue():
        nvals, ninterp = _np(nattr.Get(), np.float64), mesh.GetNormalsInterpolation()
    else:
        nvals = None
    if nvals is not None:
        nvals = nvals.reshape(-1, 3)
        if transform is not None:
            nvals = nvals @ np.linalg.inv(transform[:3, :3])  # normals transform by the inverse transpose
        if ninterp == UsdGeom.Tokens.faceVarying:
            normals, face_normals = nvals, (nind if nind is not None else np.arange(c, dtype=np.int64))
        elif ninterp in (UsdGeom.Tokens.vertex, UsdGeom.Tokens.varying):
            normals = nvals
        elif ninterp == UsdGeom.Tokens.uniform:
            normals, face_normals = nvals, np.repeat(np.arange(m, dtype=np.int64), counts)
    vattr, fattr, other = {}, {}, []
    for name, interp, arr, tname in _primvars(prim, _SPECIAL_PRIMVARS):
        types[name] = tname
        if interp in ("vertex", "varying") and arr.shape[:1] == (n,):
            vattr[name] = arr
        elif interp == "uniform" and arr.shape[:1] == (m,):
            fattr[name] = arr
        else:
            other.append({"name": name, "interpolation": interp, "values": arr, "type": tname})
    sets = {}
    for subset in UsdGeom.Subset.GetAllGeomSubsets(mesh):
        family = str(subset.GetFamilyNameAttr().Get() or "")
        key = _SET_OF_FAMILY.get(family)
        if key is None or str(subset.GetElementTypeAttr().Get()) != "face":
            continue
        label = subset.GetPrim().GetCustomDataByKey("dresser:name")
        if label is None:  # a subset another tool wrote: its prim name is the label
            label = subset.GetPrim().GetName()
        faces = _np(subset.GetIndicesAttr().Get(), np.int64)
        if faces.size and (faces.min() < 0 or faces.max() >= m):
            raise FormatError(path, f"subset {subset.GetPath()} refers past the {m} faces")
        sets.setdefault(key, []).append((str(label), faces))
    face_sets = {}
    for key, items in sets.items():
        index = np.full(m, -1, np.int64)
        for i, (_, faces) in enumerate(items):
            index[faces] = i
        face_sets[key] = FaceSet(tuple(lbl for lbl, _ in items), index)
    if types:
        meta["usd_types"] = types
    if other:
        meta["usd_other_primvars"] = other
    return Mesh(V, idx, counts, uv=uv, face_uv=face_uv, normals=normals, face_normals=face_normals,
                face_sets=face_sets, vertex_attributes=vattr, face_attributes=fattr, metadata=meta)


def _read_curves(path, prim, meta, transform):
    from pxr import UsdGeom

    P = _points(path, prim, transform)
    k = P.shape[0]
    cv = UsdGeom.Curves(prim)
    counts = _np(cv.GetCurveVertexCountsAttr().Get(), np.int64)
    if counts is None or counts.size == 0:
        raise FormatError(path, f"curves {prim.GetPath()} have no curveVertexCounts")
    if int(counts.sum()) != k:
        raise FormatError(path, f"curveVertexCounts add up to {int(counts.sum())}, prim has {k} points")
    ns = counts.size
    degrees = knots = weights = ranges = None
    periodic = False
    if prim.IsA(UsdGeom.BasisCurves):
        bc = UsdGeom.BasisCurves(prim)
        ctype, basis, wrap = (str(a.Get()) for a in (bc.GetTypeAttr(), bc.GetBasisAttr(), bc.GetWrapAttr()))
        periodic = wrap == "periodic"
        if wrap == "pinned":
            meta["usd_wrap"] = "pinned"
        if ctype == "linear":
            kind = "polyline"
        else:
            kind = {"bezier": "bezier", "bspline": "bspline", "catmullRom": "catmull_rom"}.get(basis)
            if kind is None:
                raise FormatError(path, f"cubic basis {basis!r} is not supported")
            degrees = np.full(ns, 3, np.int64)
    else:
        nc = UsdGeom.NurbsCurves(prim)
        order = _np(nc.GetOrderAttr().Get(), np.int64)
        if order is None or order.size != ns:
            raise FormatError(path, f"NURBS curves need one order per curve ({ns})")
        degrees = order - 1
        knots = _np(nc.GetKnotsAttr().Get(), np.float64)
        if knots is None or knots.size != int((counts + order).sum()):
            raise FormatError(path, f"NURBS knots: expected {int((counts + order).sum())} values")
        r = nc.GetRangesAttr().Get()
        ranges = _np(r, np.float64).reshape(-1, 2) if r is not None and len(r) else None
        w = nc.GetPointWeightsAttr().Get()
        weights = _np(w, np.float64) if w is not None and len(w) else None
        kind = "nurbs" if weights is not None else "bspline"
    pattr, cattr, types, interps, other = {}, {}, {}, {}, []
    wattr = cv.GetWidthsAttr()
    if wattr.HasAuthoredValue():
        widths = _np(wattr.Get(), np.float64)
        winterp = str(cv.GetWidthsInterpolation())
        types["widths"] = str(wattr.GetTypeName())
        if winterp in ("vertex", "varying") and widths.size == k:
            pattr["width"] = widths
            interps["width"] = winterp
        elif winterp == "uniform" and widths.size == ns:
            cattr["width"] = widths
        elif winterp == "constant" and widths.size == 1:
            cattr["width"] = np.full(ns, widths[0])
            interps["width"] = "constant"
        else:
            other.append({"name": "widths", "interpolation": winterp, "values": widths, "type": types["widths"]})
    for name, interp, arr, tname in _primvars(prim, {"widths"}):
        types[name] = tname
        if interp in ("vertex", "varying") and arr.shape[:1] == (k,):
            pattr[name] = arr
            interps[name] = interp
        elif interp == "uniform" and arr.shape[:1] == (ns,):
            cattr[name] = arr
        elif interp == "constant" and arr.shape[:1] in ((1,), ()) and arr.dtype.kind in "iufb":
            cattr[name] = np.repeat(arr.reshape(1, *arr.shape[1:]), ns, axis=0)
            interps[name] = "constant"
        else:
            other.append({"name": name, "interpolation": interp, "values": arr, "type": tname})
    if "root_uv" not in cattr:  # a strand's root UV under the names the clients give it
        for alias in ROOT_UV_NAMES:
            if alias in cattr and np.asarray(cattr[alias]).ndim == 2 and np.asarray(cattr[alias]).shape[1] == 2:
                cattr["root_uv"] = cattr.pop(alias)
                if alias in types:
                    types["root_uv"] = types.pop(alias)
                if alias in interps:
                    interps["root_uv"] = interps.pop(alias)
                meta["usd_root_uv_name"] = alias
                break
    if types:
        meta["usd_types"] = types
    if interps:
        meta["usd_interpolation"] = interps
    if other:
        meta["usd_other_primvars"] = other
    return Curves(P, counts, kind=kind, degrees=degrees, knots=knots, weights=weights, ranges=ranges,
                  periodic=periodic, point_attributes=pattr, curve_attributes=cattr, metadata=meta)


# ----------------------------------------------------------------------------------------------------
# writing


#: the array types of float32 values, whatever their role (texCoord2f[] and float2[] are both VtArray<GfVec2f>)
_FLOAT32_ARRAYS = {"VtArray<float>", "VtArray<GfVec2f>", "VtArray<GfVec3f>", "VtArray<GfVec4f>"}


def _role(name):
    """The USD role a primvar's name suggests: texture coordinates, colours, normals (or None)."""
    low = name.lower()
    if low in ("st", "uvs", "surface_uv_coordinate") or low.endswith("uv"):
        return "texcoord"
    if low in ("cd", "colors") or low.endswith(("color", "colour")):
        return "color"
    if low in ("n", "normal", "normals"):
        return "normal"
    return None


def _value_type(Sdf, arr, hint=None, name=""):
    """The Sdf type of a primvar: the one the file had (``hint``), else the one DCCs read: float32 types with their
    role (texCoord2f[], color3f[], normal3f[]; Blender drops double primvars), int[] where the values fit 32 bits
    (else int64[]), bool[], string[]."""
    if hint:
        t = Sdf.ValueTypeNames.Find(hint)
        if t:
            return t
    arr = np.asarray(arr)
    if arr.dtype.kind in "US":
        return Sdf.ValueTypeNames.StringArray
    if arr.dtype.kind == "b":
        return Sdf.ValueTypeNames.BoolArray
    width = 1 if arr.ndim == 1 else arr.shape[1]
    if arr.ndim > 2 or width > 4:
        return None
    T = Sdf.ValueTypeNames
    if arr.dtype.kind in "iu":
        if arr.size and (arr.min() < -2**31 or arr.max() >= 2**31):
            return {1: T.Int64Array}.get(width)
        return {1: T.IntArray, 2: T.Int2Array, 3: T.Int3Array, 4: T.Int4Array}[width]
    role = _role(name)
    if role == "texcoord" and width == 2:
        return T.TexCoord2fArray
    if role == "color" and width in (3, 4):
        return T.Color3fArray if width == 3 else T.Color4fArray
    if role == "normal" and width == 3:
        return T.Normal3fArray
    return {1: T.FloatArray, 2: T.Float2Array, 3: T.Float3Array, 4: T.Float4Array}[width]


def _vt(tname, arr):
    """A Vt array for the Sdf type ``tname`` holding ``arr``."""
    arr = np.asarray(arr)
    if arr.dtype.kind in "US":
        return list(arr.tolist())
    cls = tname.type.pythonClass
    if arr.dtype.kind == "b":
        return cls(arr.tolist())
    try:
        return cls.FromNumpy(np.ascontiguousarray(arr))
    except (AttributeError, TypeError, ValueError):
        return cls(arr.tolist())


def _stage(obj, lost):
    """A stage with the units and up axis the data is known to be in (a note says how units that no input declared
    were inferred); unknown units are not written, and the note says what that means (USD's fallback for an
    unauthored metersPerUnit is 0.01: every client reads centimetres)."""
    Usd, UsdGeom, Sdf, Vt, Gf, Tf = _pxr()
    stage = Usd.Stage.CreateInMemory()
    meta = obj.metadata
    mpu = meta.get("meters_per_unit")
    if mpu is not None and np.isfinite(float(mpu)) and float(mpu) > 0:
        UsdGeom.SetStageMetersPerUnit(stage, float(mpu))
        if meta.get("units_inferred"):  # no input said the units: dresser.units.harmonize found them
            lost.append(Note(f"metersPerUnit {float(mpu):g}, the units {meta['units_inferred']}; give --units to say "
                             "otherwise"))
    else:
        lost.append(Note("units unknown: written without metersPerUnit, which USD clients read as centimetres; "
                         "give --units to say which"))
    # the up axis as known, else Y (USD's own fallback, and what OBJ, PLY and the hair formats are by convention)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z if meta.get("up_axis") == "Z" else UsdGeom.Tokens.y)
    return stage


def _prim_path(obj, default):
    from pxr import Sdf, Tf

    p = obj.metadata.get("usd_prim_path", default)
    parts = [Tf.MakeValidIdentifier(x) for x in str(p).split("/") if x]
    return Sdf.Path("/" + "/".join(parts or [default.strip("/")]))


def _define_parents(stage, path):
    from pxr import UsdGeom

    for anc in reversed(path.GetParentPath().GetPrefixes()):
        if not stage.GetPrimAtPath(anc):
            UsdGeom.Xform.Define(stage, anc)


def _write_primvar(prim, name, arr, interp, types, lost, what, key=None):
    """``key``: the attribute's name in dresser when the primvar is named otherwise (root_uv)."""
    from pxr import Sdf, Tf, UsdGeom

    key = key or name
    tname = _value_type(Sdf, arr, types.get(key), key)
    if tname is None or Tf.MakeValidIdentifier(name) != name:
        lost.append(f"{what} {key!r}")
        return
    arr = np.asarray(arr)
    if arr.dtype.kind == "f" and tname.cppTypeName in _FLOAT32_ARRAYS:
        if not np.array_equal(arr.astype(np.float32).astype(np.float64), arr.astype(np.float64)):
            lost.append(f"float64 precision of {what} {key!r} (USD {tname} is float32)")
        arr = arr.astype(np.float32)
    pv = UsdGeom.PrimvarsAPI(prim).CreatePrimvar(name, tname, interp)
    pv.Set(_vt(tname, arr))


def _finish(stage, prim, path):
    stage.SetDefaultPrim(stage.GetPrimAtPath(prim.GetPath().GetPrefixes()[0]))
    if not stage.GetRootLayer().Export(str(path)):
        raise UnsupportedError(f"{path}: USD could not write the layer")


def write(path, obj, **options):
    Usd, UsdGeom, Sdf, Vt, Gf, Tf = _pxr()
    if options:
        raise UnsupportedError(f"{path}: USD writer takes no options, got {', '.join(options)}")
    with diagnostics_captured():
        return _write(path, obj)


def _write(path, obj):
    lost = []
    stage = _stage(obj, lost)
    # positions were read in world space (any prim transform applied): they are written under an identity
    if isinstance(obj, Mesh):
        prim = _write_mesh(stage, obj, lost)
    else:
        prim = _write_curves(stage, obj, lost)
    for item in obj.metadata.get("usd_other_primvars", ()):
        try:
            _write_primvar(prim.GetPrim(), item["name"], np.asarray(item["values"]), item["interpolation"],
                           {item["name"]: item["type"]}, lost, "primvar")
        except Exception:  # a primvar USD refuses to author is reported, not fatal
            lost.append(f"primvar {item['name']!r}")
    _finish(stage, prim.GetPrim(), path)
    return lost


def _f32_lost(P, lost):
    if not np.array_equal(np.asarray(P, np.float32).astype(np.float64), P):
        lost.append("float64 precision of positions (USD points are float32)")


def _write_mesh(stage, mesh, lost):
    from pxr import Sdf, Tf, UsdGeom, Vt

    path = _prim_path(mesh, "/Mesh")
    _define_parents(stage, path)
    um = UsdGeom.Mesh.Define(stage, path)
    um.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(mesh.V, np.float32)))
    _f32_lost(mesh.V, lost)
    um.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(mesh.face_sizes.astype(np.int32)))
    um.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(mesh.face_vertices.astype(np.int32)))
    um.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    types = dict(mesh.metadata.get("usd_types", {}))
    prim = um.GetPrim()
    if mesh.uv is not None:
        tname = Sdf.ValueTypeNames.Find(types.get("st", "texCoord2f[]")) or Sdf.ValueTypeNames.TexCoord2fArray
        if mesh.face_uv is None:
            pv = UsdGeom.PrimvarsAPI(prim).CreatePrimvar("st", tname, UsdGeom.Tokens.vertex)
            pv.Set(_vt(tname, mesh.uv.astype(np.float32)))
        else:
            if (mesh.face_uv < 0).any():
                lost.append("texture coordinates on only some face corners")
            else:
                pv = UsdGeom.PrimvarsAPI(prim).CreatePrimvar("st", tname, UsdGeom.Tokens.faceVarying)
                pv.Set(_vt(tname, mesh.uv.astype(np.float32)))
                pv.SetIndices(Vt.IntArray.FromNumpy(mesh.face_uv.astype(np.int32)))
        if not np.array_equal(mesh.uv.astype(np.float32).astype(np.float64), mesh.uv):
            lost.append("float64 precision of texture coordinates (USD st is float32)")
    if mesh.normals is not None:
        if mesh.face_normals is not None and (mesh.face_normals < 0).any():
            lost.append("normals on only some face corners")
        else:
            pv = UsdGeom.PrimvarsAPI(prim).CreatePrimvar("normals", Sdf.ValueTypeNames.Normal3fArray,
                                                         UsdGeom.Tokens.vertex if mesh.face_normals is None
                                                         else UsdGeom.Tokens.faceVarying)
            pv.Set(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(mesh.normals, np.float32)))
            if mesh.face_normals is not None:
                pv.SetIndices(Vt.IntArray.FromNumpy(mesh.face_normals.astype(np.int32)))
    for name, arr in mesh.vertex_attributes.items():
        _write_primvar(prim, name, arr, UsdGeom.Tokens.vertex, types, lost, "vertex attribute")
    for name, arr in mesh.face_attributes.items():
        _write_primvar(prim, name, arr, UsdGeom.Tokens.uniform, types, lost, "face attribute")
    for key, fset in mesh.face_sets.items():
        family = _FAMILY_OF_SET.get(key)
        if family is None:
            lost.append(f"face set {key!r}")
            continue
        used = set()
        for i, label in enumerate(fset.names):
            faces = np.flatnonzero(fset.index == i).astype(np.int32)
            ident = Tf.MakeValidIdentifier(f"{key}_{label}")
            while ident in used:
                ident += "_"
            used.add(ident)
            sub = UsdGeom.Subset.Define(stage, path.AppendChild(ident))
            sub.CreateElementTypeAttr(UsdGeom.Tokens.face)
            sub.CreateFamilyNameAttr(family)
            sub.CreateIndicesAttr(Vt.IntArray.FromNumpy(faces))
            if "\x00" in label:  # USD strings end at a NUL
                lost.append(f"{key} label {label!r} as {label.replace(chr(0), '')!r} (USD strings hold no NUL)")
                label = label.replace("\x00", "")
            sub.GetPrim().SetCustomDataByKey("dresser:name", label)
        # every face has at most one label: the family does not overlap (a partition when every face has one),
        # which USD's validators require of materialBind and clients may rely on for the others
        if fset.names:
            ftype = UsdGeom.Tokens.partition if (fset.index >= 0).all() else UsdGeom.Tokens.nonOverlapping
            UsdGeom.Subset.SetFamilyType(um, family, ftype)
    return um


def _write_curves(stage, curves, lost):
    from pxr import Sdf, UsdGeom, Vt

    path = _prim_path(curves, "/Hair")
    _define_parents(stage, path)
    kind = curves.kind
    deg3 = bool((curves.degrees == 3).all())
    as_nurbs = kind == "nurbs" or (kind == "bspline" and (curves.knots is not None or not deg3))
    if kind in ("bezier", "catmull_rom") and not deg3:
        raise UnsupportedError(f"USD BasisCurves hold cubic {kind} curves only, these have degree "
                               f"{int(curves.degrees.max())}")
    if as_nurbs:
        uc = UsdGeom.NurbsCurves.Define(stage, path)
        uc.CreateOrderAttr(Vt.IntArray.FromNumpy((curves.degrees + 1).astype(np.int32)))
        if curves.knots is not None:
            knots = curves.knots
        else:
            knots = np.concatenate([np.arange(n + d + 1, dtype=np.float64)
                                    for n, d in zip(curves.counts.tolist(), curves.degrees.tolist())])
            lost.append("implicit uniform knots (written as explicit knots 0, 1, 2, ...)")
        uc.CreateKnotsAttr(Vt.DoubleArray.FromNumpy(np.ascontiguousarray(knots)))
        if curves.ranges is not None:
            uc.CreateRangesAttr(Vt.Vec2dArray.FromNumpy(np.ascontiguousarray(curves.ranges)))
        if curves.weights is not None:
            uc.CreatePointWeightsAttr(Vt.DoubleArray.FromNumpy(np.ascontiguousarray(curves.weights)))
    else:
        uc = UsdGeom.BasisCurves.Define(stage, path)
        if kind == "polyline":
            uc.CreateTypeAttr(UsdGeom.Tokens.linear)
        else:
            uc.CreateTypeAttr(UsdGeom.Tokens.cubic)
            uc.CreateBasisAttr({"bezier": "bezier", "bspline": "bspline", "catmull_rom": "catmullRom"}[kind])
        if curves.ranges is not None:
            lost.append("parameter ranges (BasisCurves have none)")
    wrap = "periodic" if curves.periodic else curves.metadata.get("usd_wrap", "nonperiodic")
    if wrap != "nonperiodic":
        if as_nurbs:
            lost.append(f"{wrap} wrap (NurbsCurves have none)")
        else:
            uc.CreateWrapAttr(wrap)
    uc.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(np.ascontiguousarray(curves.P, np.float32)))
    _f32_lost(curves.P, lost)
    uc.CreateCurveVertexCountsAttr(Vt.IntArray.FromNumpy(curves.counts.astype(np.int32)))
    types = dict(curves.metadata.get("usd_types", {}))
    interps = dict(curves.metadata.get("usd_interpolation", {}))
    prim = uc.GetPrim()
    pa, ca = dict(curves.point_attributes), dict(curves.curve_attributes)
    width = pa.pop("width", None)
    interp = None
    if width is not None and width.ndim == 1:
        interp = interps.get("width", "vertex")
        values = width
    elif "width" in ca and ca["width"].ndim == 1:
        width = ca.pop("width")
        if interps.get("width") == "constant" and (width == width[0]).all():
            interp, values = "constant", width[:1]
        else:
            interp, values = "uniform", width
    if interp is not None:
        tname = Sdf.ValueTypeNames.FloatArray  # what every client reads (USD's schema type for widths)
        values = np.asarray(values, np.float64)
        if not np.array_equal(values.astype(np.float32).astype(np.float64), values):
            lost.append("float64 precision of widths (USD widths are float32)")
        uc.CreateWidthsAttr(_vt(tname, values.astype(np.float32)))
        uc.SetWidthsInterpolation(interp)
    for name, arr in pa.items():
        _write_primvar(prim, name, arr, interps.get(name, "vertex"), types, lost, "point attribute")
    for name, arr in ca.items():
        primvar = curves.metadata.get("usd_root_uv_name", ROOT_UV) if name == "root_uv" else name
        if interps.get(name) == "constant" and arr.shape[:1] and (arr == arr[:1]).all():
            _write_primvar(prim, primvar, arr[:1], "constant", types, lost, "curve attribute", key=name)
        else:
            _write_primvar(prim, primvar, arr, "uniform", types, lost, "curve attribute", key=name)
    return uc
