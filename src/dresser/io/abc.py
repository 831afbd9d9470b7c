"""Alembic (``.abc``): curves (grooms) and polygon meshes, read and written with ``alembic3d`` (the ``[alembic]``
extra: unofficial builds of the official PyAlembic bindings, with ``imath``).

What is read: every ``ICurves`` and ``IPolyMesh`` of the archive at its first sample, in world space (the ``IXform``
chain above it applied; the applied matrix is kept in ``metadata['abc_applied_transform']`` and the object's full
name in ``metadata['abc_object_path']``, so a file with several objects is read one object at a time as
``FILE:/Groom/GroomShape``).

- Curves: positions, vertex counts, type (linear, cubic: Bezier, B-spline or Catmull-Rom basis), wrap, orders and
  knots when present (B-spline / NURBS), position weights, widths (per point, per curve or constant) and every
  arbitrary geometry parameter (``.arbGeomParams``: per point for vertex/varying scope, per curve for uniform
  scope, constant scope kept per curve with its scope remembered). Unreal's groom attributes are parameters of this
  kind: ``groom_root_uv`` is dresser's ``root_uv``; ``groom_id``, ``groom_group_id``, ``groom_guide``,
  ``groom_color`` keep their names.
- Meshes: positions, faces (Alembic winds polygons clockwise: every face is reversed on reading and again on
  writing, so vertex order and face order never change), texture coordinates (``uv``, per vertex or per corner,
  indexed or not), normals (``N``), face sets (as the mesh's ``group`` face set). A mesh's arbitrary parameters are
  not read yet; its vertex and face attributes are reported as lost when written.

Alembic is Y-up by convention and has no units; dresser does not convert either. Alembic stores positions as
float32: the float64 precision they cannot hold is reported, as for USD. A damaged archive can make the Alembic
library crash; a file is first read in a child process (like binary USD) and refused in one line if that dies.
"""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

from ..errors import FormatError, MissingDependencyError
from .common import pick_object
from ..model import Curves, FaceSet, Mesh

ROOT_UV = "groom_root_uv"  # Unreal's name for the root UV of a strand (dresser: root_uv)
#: Unreal's groom schema: its version, int16 properties of the topmost node (written on every groom as user properties
#: of the top transform; read from there, the curves' own properties or parameters, into the metadata)
GROOM_VERSION = ("groom_version_major", "groom_version_minor")
GROOM_VERSION_WRITTEN = (1, 5)


def _abc():
    try:
        import imath
        from alembic3d import Abc, AbcGeom
    except ImportError:
        raise MissingDependencyError("Alembic files need the alembic3d package: pip install 'dresser[alembic]'") \
            from None
    return Abc, AbcGeom, imath


# ----------------------------------------------------------------------------------------------- reading


def read(path, kind=None, object=None, prefer=None):
    _abc()
    _probe(path)
    try:
        return _read(path, kind, object, prefer)
    except FormatError:
        raise
    except (RuntimeError, ValueError, TypeError, IndexError, OverflowError, MemoryError) as e:
        raise FormatError(path, f"not a readable Alembic archive: {_one_line(e)}") from None


def list_objects(path):
    """Every curves and mesh object of the archive: dicts of ``path``, ``kind``, ``points`` and ``curves`` /
    ``faces``, meshes first, each in the archive's order."""
    Abc, AbcGeom, _ = _abc()
    _probe(path)
    try:
        meshes, curves = _geometry(path)
    except (RuntimeError, ValueError, TypeError) as e:
        raise FormatError(path, f"not a readable Alembic archive: {_one_line(e)}") from None
    out = []
    for obj, _, _ in meshes:
        s = AbcGeom.IPolyMesh(obj, Abc.WrapExistingFlag.kWrapExisting).getSchema().getValue()
        out.append({"path": obj.getFullName(), "kind": "mesh", "points": len(s.getPositions()),
                    "faces": len(s.getFaceCounts())})
    for obj, _, _ in curves:
        s = AbcGeom.ICurves(obj, Abc.WrapExistingFlag.kWrapExisting).getSchema().getValue()
        out.append({"path": obj.getFullName(), "kind": "curves", "points": len(s.getPositions()),
                    "curves": len(s.getCurvesNumVertices())})
    return out


def _one_line(e):
    return " ".join(str(e).split())[:300] or type(e).__name__


def _geometry(path):
    """(meshes, curves): lists of (object, world matrix (4, 4) column-vector convention, the transforms above it:
    [(name, local matrix (4, 4), inherits)]), in the archive's order."""
    Abc, AbcGeom, _ = _abc()
    archive = Abc.IArchive(os.fspath(path))
    meshes, curves = [], []
    stack = [(archive.getTop(), np.eye(4), ())]
    while stack:
        obj, M, chain = stack.pop()
        md = obj.getMetaData()
        if AbcGeom.IXform.matches(md):
            sample = AbcGeom.IXform(obj, Abc.WrapExistingFlag.kWrapExisting).getSchema().getValue()
            m = sample.getMatrix()
            local = np.array([[m[i][j] for j in range(4)] for i in range(4)], np.float64).T  # imath: row vectors
            inherits = sample.getInheritsXforms() is not False
            M = M @ local if inherits else local
            chain = chain + ((obj.getName(), local, inherits),)
        elif AbcGeom.IPolyMesh.matches(md):
            meshes.append((obj, M, chain))
        elif AbcGeom.ICurves.matches(md):
            curves.append((obj, M, chain))
        for i in reversed(range(obj.getNumChildren())):
            stack.append((obj.getChild(i), M, chain))
    return meshes, curves


def _read(path, kind, object, prefer):
    meshes, curves = _geometry(path)
    (obj, M, chain), kind = pick_object(path, meshes, curves, kind, object, prefer, lambda x: x[0].getFullName(),
                                        "object", {"mesh": "IPolyMesh", "curves": "ICurves"})
    if not np.isfinite(M).all():
        raise FormatError(path, f"object {obj.getFullName()}: its transform is not finite")
    meta = {"abc_object_path": obj.getFullName(), "up_axis": "Y"}
    transform = None if np.array_equal(M, np.eye(4)) else M
    if transform is not None:
        meta["abc_applied_transform"] = transform.tolist()
        # the transforms above it, to write the object back under them (positions back in its own space)
        meta["abc_transforms"] = [{"name": n, "matrix": m.tolist(), "inherits": bool(i)} for n, m, i in chain]
    if kind == "mesh":
        return _read_mesh(path, obj, meta, transform)
    return _read_curves(path, obj, meta, transform)


def _points(path, obj, P, transform):
    P = np.asarray(memoryview(P), np.float64).reshape(-1, 3)
    if not np.isfinite(P).all():
        raise FormatError(path, f"object {obj.getFullName()}: non-finite positions")
    if transform is not None:
        P = P @ transform[:3, :3].T + transform[:3, 3]
    return P


def _array(values):
    """An imath / Alembic array as numpy (a copy)."""
    try:
        return np.array(memoryview(values))
    except TypeError:  # types without a buffer (colours): element by element
        return np.array([[c[i] for i in range(len(c))] if hasattr(c, "__len__") else c for c in values])


def _arb(path, obj, schema, skip=()):
    """The arbitrary geometry parameters: ({name: (values, scope name)}, {name: type name})."""
    Abc, AbcGeom, _ = _abc()
    out, types = {}, {}
    arb = schema.getArbGeomParams()
    if not arb.valid():
        return out, types
    skipped = []
    for i in range(arb.getNumProperties()):
        header = arb.getPropertyHeader(i)
        name = header.getName()
        if name in skip:
            continue
        scope = header.getMetaData().get("geoScope") or "con"
        try:
            if header.isArray():
                values = _array(arb.getProperty(name).getValue())
                types[name] = str(header.getDataType())
            elif header.isCompound():  # an indexed parameter: .vals gathered by .indices
                comp = Abc.ICompoundProperty(arb, name)
                vals = comp.getProperty(".vals")
                values = _array(vals.getValue())
                index = np.asarray(_array(comp.getProperty(".indices").getValue()), np.int64).reshape(-1)
                if index.size and (index.min() < 0 or index.max() >= values.shape[0]):
                    raise FormatError(path, f"object {obj.getFullName()}: parameter {name!r} indexes past its values")
                values = values[index]
                types[name] = str(comp.getPropertyHeader(".vals").getDataType())
            else:
                skipped.append(name)
                continue
        except (RuntimeError, TypeError, ValueError, KeyError):
            skipped.append(name)  # a type the bindings cannot hand over (strings, boxes): named in the metadata
            continue
        out[name] = (values, scope)
    if skipped:
        types["(not read)"] = skipped
    return out, types


def _groom_version(obj, schema, arbs):
    """Unreal's groom schema version [major, minor] where a file has it: parameters of the curves (taken out of
    ``arbs``), or properties (user properties first) of the curves or of a transform above them; else None."""
    Abc, _, _ = _abc()
    found = [arbs.pop(v)[0] for v in GROOM_VERSION if v in arbs]
    if len(found) == 2 and all(np.asarray(v).size == 1 for v in found):
        return [int(np.asarray(v).reshape(-1)[0]) for v in found]
    node = obj
    while node is not None and node.valid():
        for props in _property_sets(Abc, node):
            try:
                if all(props.getPropertyHeader(v) is not None for v in GROOM_VERSION):
                    return [int(props.getProperty(v).getValue()) for v in GROOM_VERSION]
            except (RuntimeError, TypeError, ValueError, AttributeError):
                pass
        parent = node.getParent()
        node = parent if parent is not None and parent.getFullName() != node.getFullName() else None
    return None


def _property_sets(Abc, node):
    out = []
    props = node.getProperties()
    for i in range(props.getNumProperties()):
        header = props.getPropertyHeader(i)
        if header.isCompound():  # the schema's compound: its user properties, then itself
            schema = Abc.ICompoundProperty(props, header.getName())
            for j in range(schema.getNumProperties()):
                if schema.getPropertyHeader(j).getName() == ".userProperties":
                    out.append(Abc.ICompoundProperty(schema, ".userProperties"))
            out.append(schema)
    out.append(props)
    return out


def _read_curves(path, obj, meta, transform):
    Abc, AbcGeom, _ = _abc()
    schema = AbcGeom.ICurves(obj, Abc.WrapExistingFlag.kWrapExisting).getSchema()
    s = schema.getValue()
    P = _points(path, obj, s.getPositions(), transform)
    counts = np.asarray(_array(s.getCurvesNumVertices()), np.int64).reshape(-1)
    if counts.size == 0 or counts.min() < 1 or int(counts.sum()) != P.shape[0]:
        raise FormatError(path, f"object {obj.getFullName()}: curve vertex counts add up to {int(counts.sum())} "
                                f"but it has {P.shape[0]} positions")
    ctype, basis, wrap = str(s.getType()), str(s.getBasis()), str(s.getWrap())
    meta["abc_type"], meta["abc_basis"] = ctype, basis
    orders = s.getOrders()
    knots = s.getKnots()
    orders = None if orders is None or len(orders) == 0 else np.asarray(_array(orders), np.int64).reshape(-1)
    knots = None if knots is None or len(knots) == 0 else np.asarray(_array(knots), np.float64).reshape(-1)
    degrees = None
    if ctype == "kLinear":
        kind = "polyline"
    elif ctype == "kVariableOrder" or orders is not None:
        if orders is None or orders.size != counts.size:
            raise FormatError(path, f"object {obj.getFullName()}: variable-order curves need one order per curve")
        degrees = orders - 1
        kind = "bspline"
    else:
        kind = {"kBezierBasis": "bezier", "kBsplineBasis": "bspline", "kCatmullromBasis": "catmull_rom"}.get(basis)
        if kind is None:
            raise FormatError(path, f"object {obj.getFullName()}: curve basis {basis} is not supported")
    weights = s.getPositionWeights()
    weights = None if weights is None or len(weights) == 0 else np.asarray(_array(weights), np.float64)
    if weights is not None:
        kind = "nurbs"
    point_attr, curve_attr, interp = {}, {}, {}
    wp = schema.getWidthsParam()
    if wp.valid() and wp.getNumSamples():
        w = np.asarray(_array(wp.getExpandedValue().getVals()), np.float64).reshape(-1)
        scope = str(wp.getScope())
        if w.size == P.shape[0]:
            point_attr["width"] = w
        elif w.size == counts.size:
            curve_attr["width"] = w
        elif w.size == 1:
            curve_attr["width"] = np.full(counts.size, w[0])
            interp["width"] = "constant"
        else:
            raise FormatError(path, f"object {obj.getFullName()}: {w.size} widths for {P.shape[0]} points and "
                                    f"{counts.size} curves")
        meta["abc_widths_scope"] = scope
    arbs, types = _arb(path, obj, schema)
    version = _groom_version(obj, schema, arbs)
    if version is not None:
        meta["abc_groom_version"] = version
    for name, (values, scope) in arbs.items():
        key = "root_uv" if name == ROOT_UV else name
        values = np.asarray(values)
        if values.shape[:1] == (P.shape[0],) and scope in ("vtx", "var", "fvr"):
            point_attr[key] = values
        elif values.shape[:1] == (counts.size,):
            curve_attr[key] = values
        elif values.shape[:1] == (1,) and scope == "con":
            curve_attr[key] = np.repeat(values, counts.size, axis=0)
            interp[key] = "constant"
        else:
            raise FormatError(path, f"object {obj.getFullName()}: parameter {name!r} has {values.shape[0]} values "
                                    f"for {P.shape[0]} points and {counts.size} curves")
    meta["abc_types"] = types
    meta["abc_interpolation"] = interp
    try:
        return Curves(P, counts, kind=kind, degrees=degrees, knots=knots, weights=weights,
                      periodic=wrap == "kPeriodic", point_attributes=point_attr, curve_attributes=curve_attr,
                      metadata=meta)
    except ValueError as e:
        raise FormatError(path, f"object {obj.getFullName()}: {e}") from None


def _read_mesh(path, obj, meta, transform):
    Abc, AbcGeom, _ = _abc()
    schema = AbcGeom.IPolyMesh(obj, Abc.WrapExistingFlag.kWrapExisting).getSchema()
    s = schema.getValue()
    V = _points(path, obj, s.getPositions(), transform)
    counts = np.asarray(_array(s.getFaceCounts()), np.int64).reshape(-1)
    fv = np.asarray(_array(s.getFaceIndices()), np.int64).reshape(-1)
    if counts.size == 0 or counts.min() < 1 or int(counts.sum()) != fv.size:
        raise FormatError(path, f"object {obj.getFullName()}: face counts add up to {int(counts.sum())} but it has "
                                f"{fv.size} face indices")
    if fv.size and (fv.min() < 0 or fv.max() >= V.shape[0]):
        raise FormatError(path, f"object {obj.getFullName()}: a face index is outside its {V.shape[0]} positions")
    flip = _reversal(counts)  # Alembic winds clockwise: dresser's corner c is the file's corner flip[c]
    fv = fv[flip]
    uv = face_uv = normals = face_normals = None
    for param, which in ((schema.getUVsParam(), "uv"), (schema.getNormalsParam(), "N")):
        if not param.valid() or not param.getNumSamples():
            continue
        sample = param.getIndexedValue()
        vals = np.asarray(_array(sample.getVals()), np.float64)
        idx = np.asarray(_array(sample.getIndices()), np.int64).reshape(-1)
        scope = str(param.getScope())
        if scope == "kFacevaryingScope":
            if idx.size != fv.size:
                raise FormatError(path, f"object {obj.getFullName()}: {which} has {idx.size} corners for {fv.size}")
            index = idx[flip]
        elif scope in ("kVertexScope", "kVaryingScope"):
            if idx.size != V.shape[0]:
                raise FormatError(path, f"object {obj.getFullName()}: {which} has {idx.size} values for "
                                        f"{V.shape[0]} positions")
            vals, index = vals[idx], None
        else:
            continue
        if index is not None and index.size and (index.min() < 0 or index.max() >= vals.shape[0]):
            raise FormatError(path, f"object {obj.getFullName()}: a {which} index is outside its values")
        if which == "uv":
            uv, face_uv = vals.reshape(-1, 2), index
        else:
            normals, face_normals = vals.reshape(-1, 3), index
    face_sets = {}
    names = list(schema.getFaceSetNames())
    if names:
        members = []
        for name in names:
            faces = np.asarray(_array(schema.getFaceSet(name).getSchema().getValue().getFaces()), np.int64)
            faces = faces.reshape(-1)
            if faces.size and (faces.min() < 0 or faces.max() >= counts.size):
                raise FormatError(path, f"object {obj.getFullName()}: face set {name!r} names a face it does not have")
            members.append(faces)
        # names in the order their faces first appear (the model's order; the archive lists them by name)
        order = sorted(range(len(names)), key=lambda k: (int(members[k].min()) if members[k].size else counts.size, k))
        index = np.full(counts.size, -1, np.int64)
        for rank, k in enumerate(order):
            index[members[k]] = rank
        face_sets["group"] = FaceSet(tuple(names[k] for k in order), index)
    try:
        return Mesh(V, fv, counts, uv=uv, face_uv=face_uv, normals=normals, face_normals=face_normals,
                    face_sets=face_sets, metadata=meta)
    except ValueError as e:
        raise FormatError(path, f"object {obj.getFullName()}: {e}") from None


def _reversal(counts):
    """(c,) the corner order that reverses every face: [o, o+n-1, ..., o+1] (the first corner stays first)."""
    off = np.concatenate([[0], np.cumsum(counts)[:-1]])
    c = np.arange(int(counts.sum()))
    face = np.repeat(np.arange(counts.size), counts)
    local = c - off[face]
    return off[face] + np.where(local == 0, 0, counts[face] - local)


# ------------------------------------------------------------------------------------------------- probe

_PROBED = {}
_PROBE = """
import sys
from alembic3d import Abc, AbcGeom
a = Abc.IArchive(sys.argv[1])
stack = [a.getTop()]
while stack:
    o = stack.pop()
    md = o.getMetaData()
    if AbcGeom.ICurves.matches(md):
        s = AbcGeom.ICurves(o, Abc.WrapExistingFlag.kWrapExisting).getSchema()
        v = s.getValue(); v.getPositions(); v.getCurvesNumVertices()
        if s.getWidthsParam().valid(): s.getWidthsParam().getExpandedValue()
    elif AbcGeom.IPolyMesh.matches(md):
        s = AbcGeom.IPolyMesh(o, Abc.WrapExistingFlag.kWrapExisting).getSchema()
        v = s.getValue(); v.getPositions(); v.getFaceCounts(); v.getFaceIndices()
    elif AbcGeom.IXform.matches(md):
        AbcGeom.IXform(o, Abc.WrapExistingFlag.kWrapExisting).getSchema().getValue().getMatrix()
    stack.extend(o.getChild(i) for i in range(o.getNumChildren()))
"""


def _probe(path):
    """Read the archive once in a child process first: the Alembic library can crash on a damaged file, which no
    handler here survives. A child that dies by a signal means the file is refused; ``DRESSER_ABC_PROBE=0`` skips
    this for trusted files (each file's bytes are probed once per process)."""
    import hashlib
    import signal

    if os.environ.get("DRESSER_ABC_PROBE", "1") == "0":
        return
    try:
        with open(path, "rb") as f:
            data = f.read()
    except OSError as e:
        raise FormatError(path, e.strerror or str(e)) from None
    if not data.startswith(b"Ogawa"):
        raise FormatError(path, "not an Alembic archive (no Ogawa header; HDF5 archives are not read)")
    key = hashlib.sha256(data).hexdigest()
    if key not in _PROBED:
        limit = 10.0 + 3.0 * len(data) / 1e6
        try:
            proc = subprocess.run([sys.executable, "-c", _PROBE, os.fspath(path)], stdin=subprocess.DEVNULL,
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=limit)
            reason = None
            if proc.returncode < 0:
                try:
                    name = signal.Signals(-proc.returncode).name
                except ValueError:
                    name = f"signal {-proc.returncode}"
                reason = f"not a readable Alembic archive: the Alembic library crashed reading it ({name})"
        except subprocess.TimeoutExpired:
            reason = f"the Alembic library did not finish reading it in {limit:.0f} s (corrupt data)"
        except OSError:
            reason = None
        _PROBED[key] = reason
    if _PROBED[key] is not None:
        raise FormatError(path, _PROBED[key])


# ----------------------------------------------------------------------------------------------- writing


def write(path, obj, **options):
    if options:
        raise TypeError(f"Alembic takes no options, got {', '.join(options)}")
    _abc()
    lost = []
    name = str(obj.metadata.get("abc_object_path", "/Groom/GroomShape" if isinstance(obj, Curves)
                                else "/Mesh/MeshShape"))
    parts = [p for p in name.split("/") if p] or ["Shape"]
    if len(parts) == 1:
        parts = [parts[0], parts[0] + "Shape"]
    chain = _transforms_back(obj, parts, lost)
    if chain is not None:  # under the transforms it was read from: positions back into the object's own space
        inv = np.linalg.inv(np.array(obj.metadata["abc_applied_transform"], np.float64))
        obj = _moved(obj, inv)
    _write_archive(os.fspath(path), obj, parts, chain, lost)
    return lost


def _transforms_back(obj, parts, lost):
    """The transforms read above the object, when they still match its path and invert; else None (and the note)."""
    meta = obj.metadata
    if "abc_applied_transform" not in meta:
        return None
    chain = meta.get("abc_transforms")
    try:
        ok = (chain is not None and [c["name"] for c in chain] == parts[:-1]
              and np.isfinite(np.linalg.cond(np.array(meta["abc_applied_transform"], np.float64))))
    except (TypeError, KeyError, ValueError, np.linalg.LinAlgError):
        ok = False
    if not ok:
        lost.append("the transform above the object (written into its positions, under identity transforms)")
        return None
    return chain


def _moved(obj, M):
    """``obj`` with its positions (and normals) taken through the 4x4 matrix ``M``."""
    import dataclasses

    R, t = M[:3, :3], M[:3, 3]
    if isinstance(obj, Curves):
        return dataclasses.replace(obj, P=obj.P @ R.T + t)
    normals = obj.normals
    if normals is not None:
        normals = normals @ np.linalg.inv(R)  # normals take the inverse transpose
        normals = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    return dataclasses.replace(obj, V=obj.V @ R.T + t, normals=normals)


def _write_archive(path, obj, parts, chain, lost):
    """Everything Alembic writes lives in this frame: the archive is finished when its objects are released."""
    Abc, AbcGeom, imath = _abc()
    archive = Abc.OArchive(path)
    parent = archive.getTop()
    xforms = []
    for k, p in enumerate(parts[:-1]):
        x = AbcGeom.OXform(parent, p)
        sample = AbcGeom.XformSample()
        if chain is not None:
            m = np.array(chain[k]["matrix"], np.float64).T  # imath: row vectors
            sample.setMatrix(imath.M44d(*[tuple(float(v) for v in row) for row in m]))
            sample.setInheritsXforms(bool(chain[k]["inherits"]))
        x.getSchema().set(sample)
        xforms.append(x)
        parent = x
    if isinstance(obj, Curves):
        shape = _write_curves(AbcGeom, imath, parent, parts[-1], obj, lost)
        # Unreal's groom schema: its version as int16 properties of the topmost node
        top = xforms[0] if xforms else shape
        props = top.getSchema().getUserProperties()
        version = obj.metadata.get("abc_groom_version") or GROOM_VERSION_WRITTEN
        for name, v in zip(GROOM_VERSION, version):
            Abc.OInt16Property(props, name).setValue(int(v))
        del props, top
    else:
        shape = _write_mesh(AbcGeom, imath, parent, parts[-1], obj, lost)
    del shape, xforms, parent, archive


def _fill(cls, values, dtype):
    """An imath array of ``cls`` holding ``values`` (through its buffer; element by element for the types that
    have none, such as UnsignedIntArray)."""
    values = np.ascontiguousarray(values, dtype)
    out = cls(values.shape[0])
    try:
        np.asarray(memoryview(out))[...] = values
    except TypeError:
        for i, v in enumerate(values.tolist()):
            out[i] = v
    return out


def _f32_lost(values, what, lost):
    values = np.asarray(values, np.float64)
    if not np.array_equal(values.astype(np.float32).astype(np.float64), values):
        lost.append(f"float64 precision of {what} (Alembic stores float32)")


_SCOPES = {"point": "kVertexScope", "curve": "kUniformScope", "constant": "kConstantScope"}


def _write_param(AbcGeom, imath, arb, name, values, where, lost, what):
    """One arbitrary parameter: float / int arrays of 1 to 3 components (what Alembic's typed parameters hold);
    anything else is reported as lost."""
    values = np.asarray(values)
    width = 1 if values.ndim == 1 else values.shape[1]
    scope = getattr(AbcGeom.GeometryScope, _SCOPES[where])
    if values.dtype.kind == "f":
        if values.dtype != np.float32:
            _f32_lost(values, f"{what} {name!r}", lost)
        kinds = {1: ("OFloatGeomParam", "OFloatGeomParamSample", imath.FloatArray),
                 2: ("OV2fGeomParam", "OV2fGeomParamSample", imath.V2fArray),
                 3: ("OV3fGeomParam", "OV3fGeomParamSample", imath.V3fArray)}
        dtype = np.float32
    elif values.dtype.kind in "iub":
        if values.dtype.kind != "b" and values.size and (values.min() < -2**31 or values.max() >= 2**31):
            lost.append(f"{what} {name!r} (integers beyond 32 bits)")
            return None
        kinds = {1: ("OInt32GeomParam", "OInt32GeomParamSample", imath.IntArray),
                 2: ("OV2iGeomParam", "OV2iGeomParamSample", imath.V2iArray),
                 3: ("OV3iGeomParam", "OV3iGeomParamSample", imath.V3iArray)}
        dtype = np.int32
    else:
        kinds = {}
        dtype = None
    if values.ndim > 2 or width not in kinds:
        lost.append(f"{what} {name!r} ({values.dtype}, {width} components)")
        return None
    param_cls, sample_cls, array_cls = kinds[width]
    param = getattr(AbcGeom, param_cls)(arb, name, False, scope, 1)
    param.set(getattr(AbcGeom, sample_cls)(_fill(array_cls, values, dtype), scope))
    return param


def _write_curves(AbcGeom, imath, parent, name, curves, lost):
    shape = AbcGeom.OCurves(parent, name)
    schema = shape.getSchema()
    P = _fill(imath.V3fArray, curves.P, np.float32)
    _f32_lost(curves.P, "positions", lost)
    counts = _fill(imath.IntArray, curves.counts, np.int32)
    kind = curves.kind
    wrap = AbcGeom.CurvePeriodicity.kPeriodic if curves.periodic else AbcGeom.CurvePeriodicity.kNonPeriodic
    basis = {"bezier": "kBezierBasis", "bspline": "kBsplineBasis", "nurbs": "kBsplineBasis",
             "catmull_rom": "kCatmullromBasis"}.get(kind, "kNoBasis")
    degrees = curves.degrees
    uniform_cubic = kind != "polyline" and degrees is not None and bool((degrees == 3).all())
    if kind == "polyline":
        ctype = AbcGeom.CurveType.kLinear
    elif uniform_cubic and curves.knots is None:
        ctype = AbcGeom.CurveType.kCubic
    else:
        ctype = AbcGeom.CurveType.kVariableOrder
    pa, ca = dict(curves.point_attributes), dict(curves.curve_attributes)
    interp = dict(curves.metadata.get("abc_interpolation", {}))
    widths = None
    if "width" in pa and pa["width"].ndim == 1:
        widths = AbcGeom.OFloatGeomParamSample(_fill(imath.FloatArray, pa.pop("width"), np.float32),
                                               AbcGeom.GeometryScope.kVertexScope)
    elif "width" in ca and ca["width"].ndim == 1:
        w = ca.pop("width")
        if interp.get("width") == "constant" and (w == w[0]).all():
            widths = AbcGeom.OFloatGeomParamSample(_fill(imath.FloatArray, w[:1], np.float32),
                                                   AbcGeom.GeometryScope.kConstantScope)
        else:
            widths = AbcGeom.OFloatGeomParamSample(_fill(imath.FloatArray, w, np.float32),
                                                   AbcGeom.GeometryScope.kUniformScope)
    sample = AbcGeom.OCurvesSchemaSample(P, counts, ctype, wrap) if widths is None else \
        AbcGeom.OCurvesSchemaSample(P, counts, ctype, wrap, widths)
    sample.setBasis(getattr(AbcGeom.BasisType, basis))
    if ctype == AbcGeom.CurveType.kVariableOrder:
        sample.setOrders(_fill(imath.UnsignedCharArray, degrees + 1, np.uint8))
    if curves.knots is not None:
        sample.setKnots(_fill(imath.FloatArray, curves.knots, np.float32))
        _f32_lost(curves.knots, "knots", lost)
    if curves.weights is not None:
        sample.setPositionWeights(_fill(imath.FloatArray, curves.weights, np.float32))
        _f32_lost(curves.weights, "weights", lost)
    if curves.ranges is not None:
        lost.append("parameter ranges (Alembic curves have none)")
    schema.set(sample)
    arb = schema.getArbGeomParams()
    params = []
    for key, values in pa.items():
        params.append(_write_param(AbcGeom, imath, arb, key, values, "point", lost, "point attribute"))
    for key, values in ca.items():
        name_ = ROOT_UV if key == "root_uv" else key
        if interp.get(key) == "constant" and values.shape[:1] and (values == values[:1]).all():
            params.append(_write_param(AbcGeom, imath, arb, name_, values[:1], "constant", lost, "curve attribute"))
        else:
            params.append(_write_param(AbcGeom, imath, arb, name_, values, "curve", lost, "curve attribute"))
    del params, arb, schema
    return shape


def _corner_param(AbcGeom, imath, sample_cls, values, index, flip, what, lost):
    """A mesh's texture coordinates or normals as an Alembic parameter sample: per corner (facevarying, indexed, in
    the file's clockwise corner order) when ``index`` is given, else per vertex."""
    _f32_lost(values, what, lost)
    array_cls = imath.V2fArray if values.shape[1] == 2 else imath.V3fArray
    vals = _fill(array_cls, values, np.float32)
    if index is None:
        return sample_cls(vals, AbcGeom.GeometryScope.kVertexScope)
    if (index < 0).any():
        lost.append(f"{what} of the corners that have none (Alembic: every corner or none)")
    idx = np.empty_like(index)
    idx[flip] = np.maximum(index, 0)
    return sample_cls(vals, _fill(imath.UnsignedIntArray, idx, np.uint32), AbcGeom.GeometryScope.kFacevaryingScope)


def _write_mesh(AbcGeom, imath, parent, name, mesh, lost):
    shape = AbcGeom.OPolyMesh(parent, name)
    schema = shape.getSchema()
    flip = _reversal(mesh.face_sizes)
    P = _fill(imath.V3fArray, mesh.V, np.float32)
    _f32_lost(mesh.V, "positions", lost)
    fv = np.empty_like(mesh.face_vertices)
    fv[flip] = mesh.face_vertices  # the file's corner flip[c] is dresser's corner c
    sample = AbcGeom.OPolyMeshSchemaSample(P, _fill(imath.IntArray, fv, np.int32),
                                           _fill(imath.IntArray, mesh.face_sizes, np.int32))
    for values, index, what, sample_cls, setter in (
            (mesh.uv, mesh.face_uv, "texture coordinates", AbcGeom.OV2fGeomParamSample, sample.setUVs),
            (mesh.normals, mesh.face_normals, "normals", AbcGeom.ON3fGeomParamSample, sample.setNormals)):
        if values is not None:
            setter(_corner_param(AbcGeom, imath, sample_cls, values, index, flip, what, lost))
    schema.set(sample)
    sets = []
    groups = mesh.face_sets.get("group")
    if groups is not None:
        for k, gname in enumerate(groups.names):
            faces = np.flatnonzero(groups.index == k)
            if faces.size:
                fs = schema.createFaceSet(gname)
                fs.getSchema().set(AbcGeom.OFaceSetSchemaSample(_fill(imath.IntArray, faces, np.int32)))
                sets.append(fs)
    for key in mesh.face_sets:
        if key != "group":
            lost.append(f"face set {key!r} (Alembic face sets hold one name per face)")
    for key in mesh.vertex_attributes:
        lost.append(f"vertex attribute {key!r}")
    for key in mesh.face_attributes:
        lost.append(f"face attribute {key!r}")
    del sets, schema
    return shape
