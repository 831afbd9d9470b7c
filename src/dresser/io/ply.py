"""Stanford PLY meshes: ascii, binary_little_endian and binary_big_endian.

Every vertex and face property is kept with its type: x y z, normals (nx ny nz), per-vertex texture
coordinates (s t / u v / texture_u texture_v), colours and any other property become mesh fields or
attributes; face-varying texture coordinates use the common ``texcoord`` face list. Elements other than
vertex and face are kept as they are and written back. OBJ-style groups, objects, materials and smoothing
groups are stored as ``<set>_id`` face properties plus ``comment dresser <set> <id> <name>`` lines, which
other tools read as an ordinary integer property.
"""

from __future__ import annotations

import json
import re

import numpy as np

from ..errors import FormatError, UnsupportedError
from ..model import FaceSet, Mesh
from .common import check_count, read_bytes

_TYPES = {
    "char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4", "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4", "double": "f8", "float64": "f8",
}
_NAME_OF = {"i1": "char", "u1": "uchar", "i2": "short", "u2": "ushort", "i4": "int", "u4": "uint",
            "f4": "float", "f8": "double", "i8": "int", "u8": "uint"}
_UV_NAMES = (("s", "t"), ("u", "v"), ("texture_u", "texture_v"), ("texture_s", "texture_t"))
_SET_RE = re.compile(r"^dresser (group|object|material|smoothing) (\d+) (.*)$")
# a label the header cannot hold as it is (not ASCII, or with a line break) is written as a JSON string
_SET_JSON_RE = re.compile(r"^dresser-json (group|object|material|smoothing) (\d+) (\".*\")$")
_PLY_WORD = re.compile(r"[!-~]+")
_FACE_SETS = ("group", "object", "material", "smoothing")


class _Prop:
    __slots__ = ("name", "type", "count_type")

    def __init__(self, name, type_, count_type=None):
        self.name, self.type, self.count_type = name, type_, count_type


class _Element:
    def __init__(self, name, count, line):
        self.name, self.count, self.line, self.props = name, count, line, []


def _parse_header(path, data):
    if not data.startswith(b"ply"):
        raise FormatError(path, "not a PLY file (missing 'ply' magic)", offset=0)
    end = data.find(b"end_header")
    if end < 0:
        raise FormatError(path, "PLY header has no end_header (truncated?)")
    eol = data.find(b"\n", end)
    if eol < 0:
        raise FormatError(path, "PLY header has no line end after end_header (truncated?)")
    try:
        header = data[:eol].decode("ascii")
    except UnicodeDecodeError:
        raise FormatError(path, "PLY header is not ASCII text") from None
    body_start = eol + 1
    fmt, elements, comments = None, [], []
    for lineno, line in enumerate(header.replace("\r", "").split("\n"), start=1):
        words = line.split()
        if not words or (lineno == 1 and words == ["ply"]):
            continue
        key = words[0]
        if key == "format":
            if len(words) != 3 or words[1] not in ("ascii", "binary_little_endian", "binary_big_endian"):
                raise FormatError(path, f"unknown PLY format {' '.join(words[1:])!r}", line=lineno)
            fmt = words[1]
        elif key in ("comment", "obj_info"):
            comments.append((key, line.split(None, 1)[1] if len(words) > 1 else ""))
        elif key == "element":
            if len(words) != 3:
                raise FormatError(path, "element needs a name and a count", line=lineno)
            try:
                count = int(words[2])
            except ValueError:
                raise FormatError(path, f"element count {words[2]!r} is not an integer", line=lineno) from None
            if count < 0:
                raise FormatError(path, f"element {words[1]} has negative count {count}", line=lineno)
            elements.append(_Element(words[1], count, lineno))
        elif key == "property":
            if not elements:
                raise FormatError(path, "property before any element", line=lineno)
            if len(words) >= 3 and words[-1] in {p.name for p in elements[-1].props}:
                raise FormatError(path, f"element {elements[-1].name} has property {words[-1]!r} twice", line=lineno)
            if len(words) == 5 and words[1] == "list":
                if words[2] not in _TYPES or words[3] not in _TYPES:
                    raise FormatError(path, f"unknown PLY type in {line.strip()!r}", line=lineno)
                if _TYPES[words[2]][0] == "f":
                    raise FormatError(path, "list count type must be an integer type", line=lineno)
                elements[-1].props.append(_Prop(words[4], _TYPES[words[3]], _TYPES[words[2]]))
            elif len(words) == 3:
                if words[1] not in _TYPES:
                    raise FormatError(path, f"unknown PLY type {words[1]!r}", line=lineno)
                elements[-1].props.append(_Prop(words[2], _TYPES[words[1]]))
            else:
                raise FormatError(path, f"malformed property line {line.strip()!r}", line=lineno)
        elif key == "end_header":
            break
        else:
            raise FormatError(path, f"unknown PLY header keyword {key!r}", line=lineno)
    if fmt is None:
        raise FormatError(path, "PLY header has no format line")
    return fmt, elements, comments, body_start


def _read_binary(path, data, pos, elements, endian):
    out = []
    for el in elements:
        remaining = len(data) - pos
        if all(p.count_type is None for p in el.props):
            dt = np.dtype([(p.name, endian + p.type) for p in el.props])
            check_count(path, f"element {el.name} count", el.count, max(dt.itemsize, 1), remaining, pos)
            arr = np.frombuffer(data, dtype=dt, count=el.count, offset=pos)
            pos += dt.itemsize * el.count
            out.append({p.name: arr[p.name].astype(p.type) for p in el.props})
            continue
        # lists: each row holds at least its count fields, so the file must have that many bytes
        min_row = sum(np.dtype(p.count_type or p.type).itemsize for p in el.props)
        check_count(path, f"element {el.name} count", el.count, max(min_row, 1), remaining, pos)
        values, pos = _read_binary_lists(path, data, pos, el, endian)
        out.append(values)
    return out, pos


def _read_binary_lists(path, data, pos, el, endian):
    """Rows with list properties. Fast path when every list of the element has the first row's length."""
    first = []
    p0 = pos
    for p in el.props:
        if p.count_type is None:
            p0 += np.dtype(p.type).itemsize
            first.append(None)
        else:
            ct = np.dtype(endian + p.count_type)
            if p0 + ct.itemsize > len(data):
                raise FormatError(path, f"element {el.name} truncated", offset=p0)
            n = int(np.frombuffer(data, ct, 1, p0)[0])
            first.append(n)
            p0 += ct.itemsize + n * np.dtype(p.type).itemsize
    fields = []
    for p, n in zip(el.props, first):
        if p.count_type is None:
            fields.append((p.name, endian + p.type))
        else:
            fields.append((p.name + "\x00n", endian + p.count_type))
            fields.append((p.name, endian + p.type, (n,)))
    dt = np.dtype(fields)
    if el.count and pos + dt.itemsize * el.count <= len(data):
        arr = np.frombuffer(data, dtype=dt, count=el.count, offset=pos)
        if all(n is None or (arr[p.name + "\x00n"] == n).all() for p, n in zip(el.props, first)):
            values = {}
            for p, n in zip(el.props, first):
                if n is None:
                    values[p.name] = arr[p.name].astype(p.type)
                else:
                    values[p.name] = (np.full(el.count, n, np.int64), arr[p.name].reshape(-1).astype(p.type))
            return values, pos + dt.itemsize * el.count
    counts = {p.name: np.empty(el.count, np.int64) for p in el.props if p.count_type}
    chunks = {p.name: [] for p in el.props}
    mv = memoryview(data)
    for i in range(el.count):
        for p in el.props:
            if p.count_type is None:
                size = np.dtype(p.type).itemsize
                if pos + size > len(data):
                    raise FormatError(path, f"element {el.name} row {i} truncated", offset=pos)
                chunks[p.name].append(bytes(mv[pos:pos + size]))
                pos += size
            else:
                ct = np.dtype(endian + p.count_type)
                if pos + ct.itemsize > len(data):
                    raise FormatError(path, f"element {el.name} row {i} truncated", offset=pos)
                n = int(np.frombuffer(data, ct, 1, pos)[0])
                if n < 0:
                    raise FormatError(path, f"element {el.name} row {i} has a negative list length", offset=pos)
                pos += ct.itemsize
                size = n * np.dtype(p.type).itemsize
                if pos + size > len(data):
                    raise FormatError(path, f"element {el.name} row {i}: list of {n} runs past the end of the file",
                                      offset=pos)
                counts[p.name][i] = n
                chunks[p.name].append(bytes(mv[pos:pos + size]))
                pos += size
    values = {}
    for p in el.props:
        flat = np.frombuffer(b"".join(chunks[p.name]), endian + p.type).astype(p.type)
        values[p.name] = flat if p.count_type is None else (counts[p.name], flat)
    return values, pos


def _read_ascii(path, data, pos, elements):
    text = data[pos:].decode("ascii", errors="replace")
    lines = text.split("\n")
    line0 = data[:pos].count(b"\n") + 1
    out = []
    li = 0
    for el in elements:
        if el.count > len(lines) - li:
            raise FormatError(path, f"element {el.name} declares {el.count} rows, file has {len(lines) - li} lines left",
                              line=line0 + li)
        rows = lines[li:li + el.count]
        if all(p.count_type is None for p in el.props):
            width = len(el.props)
            flat = " ".join(rows).split()
            if len(flat) != width * el.count:
                for k, r in enumerate(rows):
                    if len(r.split()) != width:
                        raise FormatError(path, f"{el.name} row has {len(r.split())} values, expected {width}",
                                          line=line0 + li + k)
            try:
                arr = np.array(flat, dtype=np.float64).reshape(el.count, width)
            except ValueError:
                arr = None
                for k, r in enumerate(rows):
                    try:
                        [float(t) for t in r.split()]
                    except ValueError:
                        raise FormatError(path, f"{el.name} row holds a non-number: {r.strip()!r}",
                                          line=line0 + li + k) from None
            out.append({p.name: _cast(path, arr[:, j], p.type, el, line0 + li) for j, p in enumerate(el.props)})
        else:
            values = {p.name: [] for p in el.props}
            counts = {p.name: [] for p in el.props if p.count_type}
            for k, r in enumerate(rows):
                toks = r.split()
                t = 0
                try:
                    for p in el.props:
                        if p.count_type is None:
                            values[p.name].append(float(toks[t]))
                            t += 1
                        else:
                            n = int(toks[t])
                            if n < 0 or t + 1 + n > len(toks):
                                raise IndexError
                            counts[p.name].append(n)
                            values[p.name].extend(float(x) for x in toks[t + 1:t + 1 + n])
                            t += 1 + n
                except (ValueError, IndexError):
                    raise FormatError(path, f"malformed {el.name} row {r.strip()[:60]!r}", line=line0 + li + k) from None
                if t != len(toks):
                    raise FormatError(path, f"{el.name} row has {len(toks) - t} extra values", line=line0 + li + k)
            res = {}
            for p in el.props:
                flat = _cast(path, np.asarray(values[p.name], np.float64), p.type, el, line0 + li)
                res[p.name] = flat if p.count_type is None else (np.asarray(counts[p.name], np.int64), flat)
            out.append(res)
        li += el.count
    rest = " ".join(lines[li:]).split()
    if rest:
        raise FormatError(path, f"{len(rest)} values after the last element", line=line0 + li)
    return out


def _cast(path, arr, type_, el, line):
    if type_[0] in "iu":
        if arr.size and not np.all(arr == np.round(arr)):
            raise FormatError(path, f"element {el.name}: integer property holds a fraction", line=line)
        info = np.iinfo(type_)
        if arr.size and (arr.min() < info.min or arr.max() > info.max):
            raise FormatError(path, f"element {el.name}: value out of range for {_NAME_OF[type_]}", line=line)
    return arr.astype(type_)


def read(path, kind=None):
    """Read a PLY mesh."""
    data = read_bytes(path)
    fmt, elements, comments, pos = _parse_header(path, data)
    if fmt == "ascii":
        values = _read_ascii(path, data, pos, elements)
    else:
        values, end = _read_binary(path, data, pos, elements, "<" if fmt == "binary_little_endian" else ">")
        if end != len(data):
            raise FormatError(path, f"{len(data) - end} bytes after the last element", offset=end)
    byname = {el.name: (el, v) for el, v in zip(elements, values)}
    if "vertex" not in byname:
        raise FormatError(path, "PLY file has no vertex element")
    vel, vv = byname["vertex"]
    for c in "xyz":
        if c not in vv or isinstance(vv[c], tuple):
            raise FormatError(path, f"vertex element has no scalar property {c!r}", line=vel.line)
    V = np.stack([vv["x"], vv["y"], vv["z"]], axis=1).astype(np.float64)
    bad = ~np.isfinite(V).all(axis=1)
    if bad.any():
        raise FormatError(path, f"vertex {int(np.flatnonzero(bad)[0])} is not finite")
    types = {f"vertex.{p.name}": p.type for p in vel.props}
    used = {"x", "y", "z"}
    normals = None
    if all(c in vv for c in ("nx", "ny", "nz")):
        normals = np.stack([vv["nx"], vv["ny"], vv["nz"]], axis=1).astype(np.float64)
        used |= {"nx", "ny", "nz"}
    uv = None
    for a, b in _UV_NAMES:
        if a in vv and b in vv and not isinstance(vv[a], tuple):
            uv = np.stack([vv[a], vv[b]], axis=1).astype(np.float64)
            used |= {a, b}
            types["uv_names"] = f"{a} {b}"
            break
    vattr = {}
    for p in vel.props:
        if p.name in used:
            continue
        if p.count_type is not None:
            raise FormatError(path, f"vertex list property {p.name!r} is not supported", line=vel.line)
        vattr[p.name] = vv[p.name]
    n = V.shape[0]
    face_vertices = np.zeros(0, np.int64)
    face_sizes = np.zeros(0, np.int64)
    face_uv = None
    fattr, sets = {}, {}
    set_names = {}
    kept_comments = []
    for key, text in comments:
        m = _SET_RE.match(text) if key == "comment" else None
        mj = _SET_JSON_RE.match(text) if key == "comment" and m is None else None
        if m:
            set_names.setdefault(m.group(1), {})[int(m.group(2))] = m.group(3)
        elif mj:
            try:
                label = json.loads(mj.group(3))
            except ValueError:
                raise FormatError(path, f"comment {text[:60]!r}: the label is not a JSON string") from None
            set_names.setdefault(mj.group(1), {})[int(mj.group(2))] = str(label)
        elif key == "comment":
            kept_comments.append(text)
        else:
            kept_comments.append(None)
    if "face" in byname:
        fel, fvals = byname["face"]
        types.update({f"face.{p.name}": (p.count_type + ":" if p.count_type else "") + p.type for p in fel.props})
        idx_name = next((nm for nm in ("vertex_indices", "vertex_index") if nm in fvals), None)
        if idx_name is None or not isinstance(fvals[idx_name], tuple):
            raise FormatError(path, "face element has no vertex_indices list", line=fel.line)
        types["face_index_name"] = idx_name
        face_sizes, face_vertices = fvals[idx_name]
        face_vertices = face_vertices.astype(np.int64)
        if face_sizes.size and face_sizes.min() < 3:
            bad = int(np.flatnonzero(face_sizes < 3)[0])
            raise FormatError(path, f"face {bad} has {face_sizes[bad]} corners; a face needs at least 3")
        if face_vertices.size and (face_vertices.min() < 0 or face_vertices.max() >= n):
            bad = int(np.flatnonzero((face_vertices < 0) | (face_vertices >= n))[0])
            raise FormatError(path, f"face corner {bad} refers to vertex {face_vertices[bad]}, file has {n} vertices")
        for p in fel.props:
            if p.name == idx_name:
                continue
            val = fvals[p.name]
            if p.name == "texcoord" and isinstance(val, tuple):
                tc_sizes, tc = val
                if not np.array_equal(tc_sizes, 2 * face_sizes):
                    raise FormatError(path, "face texcoord lists must hold two values per corner")
                face_uv_values = tc.astype(np.float64).reshape(-1, 2)
                if uv is not None:
                    raise FormatError(path, "both per-vertex and per-corner texture coordinates")
                uv, face_uv = face_uv_values, np.arange(face_uv_values.shape[0], dtype=np.int64)
            elif isinstance(val, tuple):
                raise FormatError(path, f"face list property {p.name!r} is not supported", line=fel.line)
            elif p.name.endswith("_id") and p.name[:-3] in set_names:
                kind_ = p.name[:-3]
                ids = val.astype(np.int64)
                table = set_names[kind_]
                names = tuple(table[k] for k in sorted(table))
                order = {k: i for i, k in enumerate(sorted(table))}
                if ids.size and not np.isin(ids, list(table) + [-1]).all():
                    raise FormatError(path, f"face {p.name} refers to a {kind_} id with no name comment")
                lut = np.full(max(table) + 2, -1, np.int64)
                for k, i in order.items():
                    lut[k] = i
                sets[kind_] = FaceSet(names, np.where(ids >= 0, lut[np.maximum(ids, 0)], -1))
            else:
                fattr[p.name] = val
    others = [
        {"name": el.name, "props": [(p.name, p.type, p.count_type) for p in el.props],
         "values": [byname[el.name][1][p.name] for p in el.props], "count": el.count}
        for el in elements if el.name not in ("vertex", "face")
    ]
    meta = {"ply_format": fmt, "ply_types": types, "ply_order": [el.name for el in elements]}
    if kept_comments and any(c is not None for c in kept_comments):
        meta["comments"] = [c for c in kept_comments if c is not None]
    obj_info = [text for key, text in comments if key == "obj_info"]
    if obj_info:
        meta["ply_obj_info"] = obj_info
    if others:
        meta["ply_elements"] = others
    return Mesh(V, face_vertices, face_sizes, uv=uv, face_uv=face_uv, normals=normals, face_sets=sets,
                vertex_attributes=vattr, face_attributes=fattr, metadata=meta)


# ----------------------------------------------------------------------------------------------------
# writing


def _per_vertex(values, index, face_vertices, n):
    """Per-vertex values from per-corner ones when every corner of a vertex agrees, else None."""
    if index is None:
        return values
    if (index < 0).any():
        return None
    out = np.full((n, values.shape[1]), np.nan)
    out[face_vertices] = values[index]
    if np.isnan(out).any():
        return None
    return out if np.array_equal(out[face_vertices], values[index]) else None


def write(path, mesh, *, ascii=None, big_endian=False):
    """Write a PLY mesh (binary little endian unless ``ascii`` or the source file said otherwise).

    Returns what PLY could not hold.
    """
    meta = mesh.metadata
    types = dict(meta.get("ply_types", {}))
    if ascii is None:
        fmt = meta.get("ply_format", "binary_little_endian")
        if big_endian:
            fmt = "binary_big_endian"
    else:
        fmt = "ascii" if ascii else ("binary_big_endian" if big_endian else "binary_little_endian")
    lost = []
    n = mesh.n_vertices
    vprops = []  # (name, type, values)

    def vt(name, default):
        return types.get(f"vertex.{name}", default)

    for j, c in enumerate("xyz"):
        vprops.append((c, vt(c, "f8"), mesh.V[:, j]))
    if mesh.normals is not None:
        nrm = _per_vertex(mesh.normals, mesh.face_normals, mesh.face_vertices, n)
        if nrm is None:
            lost.append("per-corner normals (PLY holds one normal per vertex)")
        else:
            for j, c in enumerate(("nx", "ny", "nz")):
                vprops.append((c, vt(c, "f8"), nrm[:, j]))
    face_tc = None
    if mesh.uv is not None:
        uvv = _per_vertex(mesh.uv, mesh.face_uv, mesh.face_vertices, n)
        if uvv is not None:
            a, b = types.get("uv_names", "s t").split()
            vprops.append((a, vt(a, "f8"), uvv[:, 0]))
            vprops.append((b, vt(b, "f8"), uvv[:, 1]))
        elif mesh.face_uv is not None and (mesh.face_uv >= 0).all():
            face_tc = mesh.uv[mesh.face_uv].reshape(-1)
        else:
            lost.append("texture coordinates on only some face corners")
    for name, arr in mesh.vertex_attributes.items():
        if arr.ndim == 1 and arr.dtype.kind in "iuf":
            vprops.append((name, vt(name, _np_to_ply(arr.dtype)), arr))
        elif arr.ndim == 2 and arr.dtype.kind in "iuf":
            for j in range(arr.shape[1]):
                vprops.append((f"{name}_{j}", _np_to_ply(arr.dtype), arr[:, j]))
            lost.append(f"vertex attribute {name!r} written as {arr.shape[1]} scalar properties {name}_0..")
        else:
            lost.append(f"vertex attribute {name!r}")
    comments = list(meta.get("comments", ()))
    idx_name = types.get("face_index_name", "vertex_indices")
    fprops = []  # (name, type, values) ; list when type has a count prefix
    idx_type = types.get(f"face.{idx_name}", "u1:i4")
    count_type, item_type = idx_type.split(":")
    if mesh.face_sizes.size and mesh.face_sizes.max() > np.iinfo(count_type).max:
        count_type = "i4"
    if n and n - 1 > np.iinfo(item_type).max:
        item_type = "i4"
    fprops.append((idx_name, (count_type, item_type), (mesh.face_sizes, mesh.face_vertices)))
    if face_tc is not None:
        tct = types.get("face.texcoord", "u1:f8").split(":")
        fprops.append(("texcoord", (tct[0], tct[1]), (2 * mesh.face_sizes, face_tc)))
    for kind_ in _FACE_SETS:
        fset = mesh.face_sets.get(kind_)
        if fset is None:
            continue
        for i, name in enumerate(fset.names):
            if name.isascii() and name.isprintable():
                comments.append(f"dresser {kind_} {i} {name}")
            else:
                comments.append(f"dresser-json {kind_} {i} {json.dumps(name)}")
        fprops.append((f"{kind_}_id", types.get(f"face.{kind_}_id", "i4"), fset.index))
    for name, arr in mesh.face_attributes.items():
        if arr.ndim == 1 and arr.dtype.kind in "iuf":
            fprops.append((name, types.get(f"face.{name}", _np_to_ply(arr.dtype)), arr))
        else:
            lost.append(f"face attribute {name!r}")
    for k in mesh.face_sets:
        if k not in _FACE_SETS:
            lost.append(f"face set {k!r}")
    elements = {"vertex": (n, vprops), "face": (mesh.n_faces, fprops)}
    for el in meta.get("ply_elements", ()):
        props = [(nm, (ct, t) if ct else t, val) for (nm, t, ct), val in zip(el["props"], el["values"])]
        elements[el["name"]] = (el["count"], props)
    order = [e for e in meta.get("ply_order", ()) if e in elements]
    order += [e for e in elements if e not in order]
    head = ["ply", f"format {fmt} 1.0"]
    head += [f"comment {c}" for c in comments]
    head += [f"obj_info {c}" for c in meta.get("ply_obj_info", ())]
    for name in list(order):  # PLY names are ASCII words: what has another name cannot be written
        count, props = elements[name]
        if not _PLY_WORD.fullmatch(name):
            lost.append(f"element {name!r} (PLY names are ASCII words)")
            order.remove(name)
            continue
        lost += [f"{name} property {p[0]!r} (PLY names are ASCII words)" for p in props if not _PLY_WORD.fullmatch(p[0])]
        elements[name] = (count, [p for p in props if _PLY_WORD.fullmatch(p[0])])
    for name in order:
        count, props = elements[name]
        if name == "face" and count == 0 and "face" not in meta.get("ply_order", ("face",)):
            continue
        head.append(f"element {name} {count}")
        for pname, t, _ in props:
            if isinstance(t, tuple):
                head.append(f"property list {_NAME_OF[t[0]]} {_NAME_OF[t[1]]} {pname}")
            else:
                head.append(f"property {_NAME_OF[t]} {pname}")
    head.append("end_header")
    with open(path, "wb") as fh:
        fh.write(("\n".join(head) + "\n").encode("ascii"))
        for name in order:
            count, props = elements[name]
            if name == "face" and count == 0 and "face" not in meta.get("ply_order", ("face",)):
                continue
            if fmt == "ascii":
                fh.write(_ascii_rows(count, props).encode("ascii"))
            else:
                fh.write(_binary_rows(count, props, "<" if fmt == "binary_little_endian" else ">"))
    return lost


def _np_to_ply(dtype):
    code = np.dtype(dtype).str[1:]
    return {"i8": "i4", "u8": "u4", "f2": "f4", "b1": "u1"}.get(code, code)


def _check_fits(values, type_, name):
    if np.dtype(type_).kind in "iu" and values.size:
        info = np.iinfo(type_)
        if values.min() < info.min or values.max() > info.max:
            raise UnsupportedError(f"PLY property {name}: values do not fit {_NAME_OF[type_]}")


def _ascii_rows(count, props):
    cols = []
    for name, t, values in props:
        if isinstance(t, tuple):
            sizes, flat = values
            _check_fits(np.asarray(flat), t[1], name)
            tok = _ascii_tokens(np.asarray(flat), t[1])
            off = np.concatenate([[0], np.cumsum(sizes)]).tolist()
            cols.append([f"{int(sz)} " + " ".join(tok[off[i]:off[i + 1]]) for i, sz in enumerate(np.asarray(sizes).tolist())])
        else:
            _check_fits(np.asarray(values), t, name)
            cols.append(_ascii_tokens(np.asarray(values), t))
    if count == 0:
        return ""
    return "\n".join(" ".join(row) for row in zip(*cols)) + "\n"


def _ascii_tokens(arr, type_):
    if type_ == "f8":
        return [repr(x) for x in arr.astype(np.float64).tolist()]
    if np.dtype(type_).kind == "f":
        return [_f32_text(x) for x in arr.astype(np.float32)]
    return [str(x) for x in arr.astype(np.int64).tolist()]


def _f32_text(x):
    """Shortest decimal that reads back as the same float32."""
    return np.format_float_positional(np.float32(x), unique=True, trim="-") if np.isfinite(x) else repr(x)


def _binary_rows(count, props, endian):
    if all(not isinstance(t, tuple) for _, t, _ in props):
        dt = np.dtype([(name, endian + t) for name, t, _ in props])
        rec = np.empty(count, dt)
        for name, t, values in props:
            _check_fits(np.asarray(values), t, name)
            rec[name] = values
        return rec.tobytes()
    # list properties: one structured record per distinct list length, written in order
    sizes_all = [np.asarray(v[0]) for _, t, v in props if isinstance(t, tuple)]
    key = np.stack(sizes_all, axis=1) if sizes_all else np.zeros((count, 0), np.int64)
    uniform = count == 0 or (key == key[0]).all()
    if uniform:
        fields = []
        for name, t, values in props:
            if isinstance(t, tuple):
                n = int(values[0][0]) if count else 0
                fields += [(name + "\x00n", endian + t[0]), (name, endian + t[1], (n,))]
            else:
                fields.append((name, endian + t))
        rec = np.empty(count, np.dtype(fields))
        for name, t, values in props:
            if isinstance(t, tuple):
                sizes, flat = values
                _check_fits(np.asarray(flat), t[1], name)
                rec[name + "\x00n"] = sizes
                rec[name] = np.asarray(flat).reshape(count, -1)
            else:
                _check_fits(np.asarray(values), t, name)
                rec[name] = values
        return rec.tobytes()
    parts = []
    offsets = {}
    for name, t, values in props:
        if isinstance(t, tuple):
            _check_fits(np.asarray(values[1]), t[1], name)
            offsets[name] = np.concatenate([[0], np.cumsum(values[0])])
    for i in range(count):
        for name, t, values in props:
            if isinstance(t, tuple):
                sizes, flat = values
                o = offsets[name]
                parts.append(np.asarray(sizes[i], endian + t[0]).tobytes())
                parts.append(np.asarray(flat[o[i]:o[i + 1]], endian + t[1]).tobytes())
            else:
                parts.append(np.asarray(values[i], endian + t).tobytes())
    return b"".join(parts)
