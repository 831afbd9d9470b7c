"""Wavefront OBJ: polygon meshes (v, vt, vn, f, g/o/usemtl/s, mtllib), polylines (``l``) and
free-form curves (``cstype [rat] bspline|bezier|cardinal``, ``deg``, ``curv``, ``parm u``, ``end``).

Reading keeps vertex, face and corner order; writing puts back what was read. Numbers are written as the
shortest text that reads back to the same float64, so read -> write -> read is exact and byte-stable.
"""

from __future__ import annotations

import numpy as np

from ..errors import FormatError, UnsupportedError
from ..model import Curves, FaceSet, Mesh
from .common import decode_text, floats_text, parse_numbers, parse_tokens, read_bytes

_CSTYPES = {"bspline": "bspline", "bezier": "bezier", "cardinal": "catmull_rom"}
_CSTYPE_OF_KIND = {"bspline": "bspline", "nurbs": "bspline", "bezier": "bezier", "catmull_rom": "cardinal"}
#: display and rendering statements that carry no geometry; kept verbatim and written back
_PASSTHROUGH = {"ctech", "stech", "bevel", "c_interp", "d_interp", "lod", "shadow_obj", "trace_obj",
                "maplib", "usemap", "mg", "sp", "con"}
_SET_WORDS = {"g": "group", "o": "object", "usemtl": "material", "s": "smoothing"}
_UNSUPPORTED = {"surf": "free-form surfaces (surf)", "curv2": "2D trimming curves (curv2)",
                "trim": "trimming loops (trim)", "hole": "trimming holes (hole)", "scrv": "special curves (scrv)",
                "vp": "parameter-space vertices (vp)", "bmat": "basis-matrix curves (bmat)",
                "p": "point elements (p)"}


class _Parser:
    def __init__(self, path, text):
        self.path = path
        self.text = text
        self.v_lines = []
        self.v_rest = []
        self.vt_lines, self.vt_rest = [], []
        self.vn_lines, self.vn_rest = [], []
        self.faces = []  # (line, rest, set indices)
        self.lines = []  # (line, rest, group)
        self.curves = []  # dicts
        self.sets = {k: ([], {}) for k in ("group", "object", "material", "smoothing")}
        self.current = {"group": -1, "object": -1, "material": -1, "smoothing": -1}
        self.comments = []
        self.mtllib = []
        self.passthrough = []
        self.cstype = None
        self.rational = False
        self.deg = None
        self.step = None
        self.open_curve = None

    def fail(self, line, msg):
        raise FormatError(self.path, msg, line=line)

    def _label(self, kind, name):
        names, lookup = self.sets[kind]
        if name not in lookup:
            lookup[name] = len(names)
            names.append(name)
        return lookup[name]

    def parse(self):
        text = self.text
        if "\\\n" in text or "\\\r\n" in text:
            # OBJ line continuation; keep line numbers right by counting the joined lines as one
            text = text.replace("\\\r\n", " \x01").replace("\\\n", " \x01")
        seen_data = False
        lineno = 0
        for raw in text.splitlines():
            lineno += 1
            line = raw
            if "\x01" in line:
                lineno += line.count("\x01")
                line = line.replace("\x01", "")
            c0 = line[:1]
            if c0 == "v":
                c1 = line[1:2]
                if c1 == " " or c1 == "\t":
                    self.v_lines.append(lineno)
                    self.v_rest.append(line[2:])
                    seen_data = True
                    continue
            if c0 == "#" or not line.strip():
                if c0 == "#" and not seen_data:
                    body = line[1:].rstrip()
                    self.comments.append(body[1:] if body.startswith(" ") else body)
                continue
            parts = line.split(None, 1)
            key = parts[0]
            rest = parts[1] if len(parts) > 1 else ""
            if "#" in rest:
                rest = rest.split("#", 1)[0]
            seen_data = True
            if key == "f":
                self.faces.append((lineno, rest, self.current["group"], self.current["object"],
                                   self.current["material"], self.current["smoothing"]))
            elif key == "vt":
                self.vt_lines.append(lineno)
                self.vt_rest.append(rest)
            elif key == "vn":
                self.vn_lines.append(lineno)
                self.vn_rest.append(rest)
            elif key == "l":
                self.lines.append((lineno, rest, self.current["group"]))
            elif key in _SET_WORDS:
                # a bare statement ends the current label: the faces after it carry none (-1)
                label = " ".join(rest.split())
                kind = _SET_WORDS[key]
                self.current[kind] = self._label(kind, label) if label else -1
            elif key == "mtllib":
                self.mtllib.append(rest.strip())
            elif key == "cstype":
                words = rest.split()
                self.rational = bool(words) and words[0] == "rat"
                if self.rational:
                    words = words[1:]
                if len(words) != 1 or words[0] not in _CSTYPES:
                    what = _UNSUPPORTED["bmat"] if words and words[0] == "bmatrix" else f"curve type {rest.strip()!r}"
                    self.fail(lineno, f"unsupported {what}; dresser reads bspline, bezier and cardinal curves")
                self.cstype = _CSTYPES[words[0]]
            elif key == "deg":
                try:
                    self.deg = int(rest.split()[0])
                except (ValueError, IndexError):
                    self.fail(lineno, f"deg needs an integer degree, got {rest.strip()!r}")
                if self.deg < 1 or self.deg > 32:
                    self.fail(lineno, f"curve degree {self.deg} is out of range 1..32")
            elif key == "step":
                self.step = rest.strip()
            elif key == "curv":
                if self.open_curve is not None:
                    self.fail(lineno, "curv inside an unfinished curve (missing 'end')")
                if self.cstype is None:
                    self.fail(lineno, "curv before any cstype statement")
                if self.deg is None:
                    self.fail(lineno, "curv before any deg statement")
                self.open_curve = {"line": lineno, "rest": rest, "cstype": self.cstype, "rational": self.rational,
                                   "deg": self.deg, "parm": None, "group": self.current["group"]}
            elif key == "parm":
                if self.open_curve is None:
                    self.fail(lineno, "parm outside a curv ... end block")
                words = rest.split()
                if not words or words[0] != "u":
                    self.fail(lineno, "only 'parm u' is meaningful for curves")
                self.open_curve["parm"] = (lineno, words[1:])
            elif key == "end":
                if self.open_curve is None:
                    self.fail(lineno, "end without a curv")
                self.curves.append(self.open_curve)
                self.open_curve = None
            elif key in _UNSUPPORTED:
                self.fail(lineno, f"unsupported OBJ statement: {_UNSUPPORTED[key]}")
            elif key in _PASSTHROUGH:
                self.passthrough.append(line.strip())
            else:
                self.fail(lineno, f"unknown OBJ statement {key!r}")
        if self.open_curve is not None:
            self.fail(self.open_curve["line"], "curv without a closing 'end' (file truncated?)")


def _parse_floats(rests, width):
    """(r, width) floats of text lines that each hold ``width`` numbers (C-speed parsing)."""
    flat = parse_numbers(" ".join(rests))
    if flat is None or flat.size != width * len(rests):  # a bad token: find it the careful way
        raise ValueError("not a number")
    return flat.reshape(-1, width)


def _floats(parser, lines, rests, what, min_width, max_width):
    """Numbers of v/vt/vn lines as an (r, width) array (NaN pads shorter vt lines); errors name the line."""
    if not rests:
        return np.zeros((0, min_width)), min_width
    widths = np.fromiter((len(r.split()) for r in rests), np.int64, len(rests))
    bad = (widths < min_width) | (widths > max_width)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        parser.fail(lines[i], f"{what} needs {min_width} to {max_width} numbers, got {widths[i]}")
    if what == "vertex" and (widths != widths[0]).any():
        i = int(np.flatnonzero(widths != widths[0])[0])
        parser.fail(lines[i], f"vertex lines mix {widths[0]} and {widths[i]} numbers")
    width = int(widths.max())
    try:
        if (widths == width).all():
            arr = _parse_floats(rests, width)
        else:
            arr = np.full((len(rests), width), np.nan)
            for i, r in enumerate(rests):
                vals = r.split()
                arr[i, : len(vals)] = np.array(vals, dtype=np.float64)
    except ValueError:  # line by line: name the first bad one, or read what numpy's parser would not
        arr = np.full((len(rests), width), np.nan)
        for i, (ln, r) in enumerate(zip(lines, rests)):
            vals = parse_tokens(r.split())
            if vals is None:
                parser.fail(ln, f"{what} holds a value that is not a number: {r.strip()[:80]!r}")
            arr[i, :vals.size] = vals
    ok = np.isfinite(arr[:, :min_width]).all(axis=1) & ~np.isinf(arr).any(axis=1)
    if not ok.all():
        i = int(np.flatnonzero(~ok)[0])
        parser.fail(lines[i], f"{what} {i + 1} is not finite: {rests[i].strip()!r}")
    return arr, width


def _index_tokens(parser, lineno, rest, n_v, n_vt, n_vn, what):
    """Parse 'a/b/c' corner tokens of one element; three int lists (0-based, -1 for absent).

    ``n_v``, ``n_vt``, ``n_vn`` count the elements defined before this line: OBJ indices refer back.
    """
    toks = rest.split()
    vi, ti, ni = [], [], []
    for tok in toks:
        parts = tok.split("/")
        if len(parts) > 3:
            parser.fail(lineno, f"{what} corner {tok!r} has more than three indices")
        try:
            idx = [int(p) if p else 0 for p in parts] + [0] * (3 - len(parts))
        except ValueError:
            parser.fail(lineno, f"{what} corner {tok!r} is not an index")
        if idx[0] == 0:
            parser.fail(lineno, f"{what} corner {tok!r} has no vertex index")
        out = []
        for value, count, name in zip(idx, (n_v, n_vt, n_vn), ("vertex", "texture coordinate", "normal")):
            j = value - 1 if value > 0 else (count + value if value < 0 else -1)
            if value != 0 and not (0 <= j < count):
                parser.fail(lineno, f"{what} refers to {name} {value}; {count} are defined before this line")
            out.append(j)
        vi.append(out[0])
        ti.append(out[1])
        ni.append(out[2])
    return vi, ti, ni


def _elements(parser, lines, rests, counts_before, what, min_corners):
    """Corner indices of many f/l elements: flat (v, vt, vn) int64 arrays and per-element sizes.

    A vectorized path handles plain positive vertex indices (the common case, and millions of strand
    points); anything else (slashes, relative indices, errors) goes through :func:`_index_tokens`.
    """
    nv_before, nt_before, nn_before = counts_before
    fast = _elements_fast(rests, counts_before, min_corners)
    if fast is not None:
        return fast
    fv, ft, fn, sizes = [], [], [], []
    for k, (ln, rest) in enumerate(zip(lines, rests)):
        vi, ti, ni = _index_tokens(parser, ln, rest, int(nv_before[k]), int(nt_before[k]), int(nn_before[k]), what)
        if len(vi) < min_corners:
            parser.fail(ln, f"{what} has {len(vi)} corners; at least {min_corners} needed")
        if (min(ti) < 0) != (max(ti) < 0) or (min(ni) < 0) != (max(ni) < 0):
            parser.fail(ln, f"{what} mixes corners with and without texture/normal indices")
        fv.extend(vi)
        ft.extend(ti)
        fn.extend(ni)
        sizes.append(len(vi))
    return (np.asarray(fv, np.int64), np.asarray(ft, np.int64), np.asarray(fn, np.int64),
            np.asarray(sizes, np.int64))


def _elements_fast(rests, counts_before, min_corners):
    """Vectorized corner parsing when every corner of every element has the same form as the first one
    (``v``, ``v/vt``, ``v//vn`` or ``v/vt/vn``) with positive indices; None to take the careful path."""
    if not rests:
        return None
    first = rests[0].split()[0] if rests[0].split() else ""
    slashes, double = first.count("/"), "//" in first
    parts = 1 + slashes - double
    if slashes > 2 or any("-" in r for r in rests):
        return None
    sizes = np.fromiter((len(r.split()) for r in rests), np.int64, len(rests))
    if (sizes < min_corners).any():
        return None
    joined = " ".join(rests)
    if joined.count("/") != slashes * int(sizes.sum()) or (double and joined.count("//") != int(sizes.sum())):
        return None
    flat = parse_numbers(joined.replace("/", " ") if parts > 1 else joined, np.int64)
    if flat is None or flat.size != parts * int(sizes.sum()):
        return None
    flat = flat.reshape(-1, parts)
    cols = {"v": flat[:, 0], "vt": None, "vn": None}
    if slashes == 1:
        cols["vt"] = flat[:, 1]
    elif slashes == 2 and double:
        cols["vn"] = flat[:, 1]
    elif slashes == 2:
        cols["vt"], cols["vn"] = flat[:, 1], flat[:, 2]
    out = []
    for key, before in zip(("v", "vt", "vn"), counts_before):
        col = cols[key]
        if col is None:
            out.append(np.full(flat.shape[0], -1, np.int64))
            continue
        limit = np.repeat(before, sizes)
        if ((col < 1) | (col > limit)).any():
            return None  # the careful path names the line and the index
        out.append(col - 1)
    return out[0], out[1], out[2], sizes


def _counts_before(parser, element_lines):
    """How many v, vt and vn statements precede each element line (OBJ indices refer backwards)."""
    el = np.asarray(element_lines, np.int64)
    return tuple(np.searchsorted(np.asarray(ls, np.int64), el)
                 for ls in (parser.v_lines, parser.vt_lines, parser.vn_lines))


def read(path, kind=None, prefer=None):
    """Read an OBJ file as a :class:`Mesh` (faces) or :class:`Curves` (``l`` or ``curv`` elements); a file with both
    gives ``kind``, else ``prefer``, else it is refused."""
    parser = _Parser(path, decode_text(path, read_bytes(path)))
    parser.parse()
    has_faces = bool(parser.faces)
    has_curves = bool(parser.lines or parser.curves)
    if not has_faces and not has_curves:
        if parser.v_rest:
            raise FormatError(path, f"has {len(parser.v_rest)} vertices but no faces, lines or curves")
        raise FormatError(path, "holds no geometry (no v, f, l or curv statements)")
    if kind is None and has_faces and has_curves and prefer in ("mesh", "curves"):
        kind = prefer
    if kind is None:
        if has_faces and has_curves:
            raise FormatError(path, "holds both faces and curves: say which with --kind mesh or --kind curves "
                                    "(kind= in Python)")
        kind = "mesh" if has_faces else "curves"
    if kind == "mesh" and not has_faces:
        raise FormatError(path, "holds curves, not faces")
    if kind == "curves" and not has_curves:
        raise FormatError(path, "holds faces, not curves")
    V, vwidth = _floats(parser, parser.v_lines, parser.v_rest, "vertex", 3, 7)
    if vwidth == 5 or vwidth == 7:
        parser.fail(parser.v_lines[0], f"vertex lines have {vwidth} numbers; expected x y z [w] or x y z r g b")
    meta = {}
    if parser.comments:
        meta["comments"] = list(parser.comments)
    if parser.mtllib:
        meta["mtllib"] = list(parser.mtllib)
    if parser.passthrough:
        meta["obj_statements"] = list(parser.passthrough)
    if kind == "mesh":
        return _build_mesh(parser, V, vwidth, meta)
    return _build_curves(parser, V, vwidth, meta)


def _build_mesh(parser, V, vwidth, meta):
    uv, uvw = _floats(parser, parser.vt_lines, parser.vt_rest, "texture coordinate", 1, 3)
    nrm, _ = _floats(parser, parser.vn_lines, parser.vn_rest, "normal", 3, 3)
    n_vt, n_vn = uv.shape[0], nrm.shape[0]
    face_lines = [f[0] for f in parser.faces]
    fv, ft, fn, sizes = _elements(parser, face_lines, [f[1] for f in parser.faces],
                                  _counts_before(parser, face_lines), "face", 3)
    set_idx = np.array([f[2:] for f in parser.faces], np.int64).reshape(-1, 4)
    sets = {}
    for j, key in enumerate(("group", "object", "material", "smoothing")):
        names = parser.sets[key][0]
        if names:
            sets[key] = FaceSet(tuple(names), set_idx[:, j])
    vattr = {}
    if vwidth == 4:
        meta["obj_vertex_w"] = True
        vattr["w"] = V[:, 3].copy()
    elif vwidth == 6:
        vattr["color"] = V[:, 3:6].copy()
    if uvw == 3:
        meta["obj_vt_w"] = np.nan_to_num(uv[:, 2]).tolist()
    if uv.shape[0] and uvw >= 1:
        uv2 = np.zeros((uv.shape[0], 2))
        uv2[:, : min(uvw, 2)] = np.nan_to_num(uv[:, : min(uvw, 2)])
        if uvw == 1:
            meta["obj_vt_1d"] = True
    else:
        uv2 = None
    return Mesh(
        V[:, :3].copy(),
        fv,
        sizes,
        uv=uv2 if (ft >= 0).any() or n_vt else None,
        face_uv=ft if uv2 is not None else None,
        normals=nrm if n_vn else None,
        face_normals=fn if n_vn else None,
        face_sets=sets,
        vertex_attributes=vattr,
        metadata=meta,
    )


def _build_curves(parser, V, vwidth, meta):
    if parser.lines and parser.curves:
        raise FormatError(parser.path, "mixes polylines (l) and free-form curves (curv); read them as two files")
    uv, _ = _floats(parser, parser.vt_lines, parser.vt_rest, "texture coordinate", 1, 3)
    groups = parser.sets["group"][0]
    v_line = np.asarray(parser.v_lines)
    pattr, cattr = {}, {}
    if parser.lines:
        line_lines = [x[0] for x in parser.lines]
        before = _counts_before(parser, line_lines)
        point_idx, tex, _, counts = _elements(parser, line_lines, [x[1] for x in parser.lines],
                                              (before[0], before[1], np.zeros_like(before[2])), "line", 2)
        curve_group = [x[2] for x in parser.lines]
        if (tex >= 0).any():
            if (tex < 0).any():
                raise FormatError(parser.path, "some polylines have texture coordinates and others do not")
            puv = uv[tex, :2]
            off = np.concatenate([[0], np.cumsum(counts)])
            same = np.all(tex == np.repeat(tex[off[:-1]], counts))
            if same:
                cattr["root_uv"] = puv[off[:-1]]  # one vt per strand, repeated on its points (how we write it)
            else:
                pattr["uv"] = puv
        kind = "polyline"
        degrees = None
        knots = None
        weights = None
        ranges = None
        if vwidth == 4:
            pattr["w"] = V[point_idx, 3]
    else:
        kinds = {(c["cstype"], c["rational"]) for c in parser.curves}
        if len(kinds) > 1:
            raise FormatError(parser.path, f"mixes curve types {sorted(kinds)}; dresser holds one kind per file")
        cstype, rational = kinds.pop()
        kind = "nurbs" if cstype == "bspline" and rational else cstype
        degrees, knots, ranges, parms = [], [], [], []
        point_idx, counts, curve_group, defaults = [], [], [], []
        for c in parser.curves:
            ln = c["line"]
            toks = c["rest"].split()
            if len(toks) < 4:
                parser.fail(ln, "curv needs u0 u1 and at least two control points")
            try:
                u0, u1 = float(toks[0]), float(toks[1])
            except ValueError:
                parser.fail(ln, f"curv range {toks[0]!r} {toks[1]!r} is not numeric")
            nv = int(np.searchsorted(v_line, ln))
            vi, _, _ = _index_tokens(parser, ln, " ".join(toks[2:]), nv, 0, 0, "curv")
            deg = c["deg"]
            n = len(vi)
            if c["parm"] is None:
                parser.fail(ln, "curv has no 'parm u' knot values")
            pln, pvals = c["parm"]
            try:
                pv = [float(t) for t in pvals]
            except ValueError:
                parser.fail(pln, "parm u holds a value that is not a number")
            if not np.isfinite(pv).all():
                parser.fail(pln, "parm u holds a non-finite value")
            if cstype == "bspline":
                if n <= deg:
                    parser.fail(ln, f"B-spline of degree {deg} needs more than {deg} control points, got {n}")
                if len(pv) != n + deg + 1:
                    parser.fail(pln, f"B-spline with {n} control points of degree {deg} needs {n + deg + 1} knots, "
                                f"got {len(pv)}")
                if np.any(np.diff(pv) < 0):
                    parser.fail(pln, "knot values must be non-decreasing")
                knots.extend(pv)
            elif cstype == "bezier":
                if (n - 1) % deg:
                    parser.fail(ln, f"Bezier curve of degree {deg} needs degree * segments + 1 points, got {n}")
                if len(pv) != (n - 1) // deg + 1:
                    parser.fail(pln, f"Bezier curve with {(n - 1) // deg} segments needs {(n - 1) // deg + 1} "
                                f"parameter values, got {len(pv)}")
                parms.append(pv)
            else:
                if n < 4:
                    parser.fail(ln, f"cardinal curve needs at least 4 control points, got {n}")
                if len(pv) != n - 2:
                    parser.fail(pln, f"cardinal curve with {n} control points needs {n - 2} parameter values, "
                                f"got {len(pv)}")
                parms.append(pv)
            defaults.append(_natural_range(kind, pv, n, deg))
            point_idx.extend(vi)
            counts.append(n)
            degrees.append(deg if cstype != "catmull_rom" else 3)
            ranges.append((u0, u1))
            curve_group.append(c["group"])
        counts = np.asarray(counts, np.int64)
        point_idx = np.asarray(point_idx, np.int64)
        if all(tuple(r) == d for r, d in zip(ranges, defaults)):
            ranges = None  # the file states only the natural ranges: nothing to keep
        knots = np.asarray(knots) if cstype == "bspline" else None
        ranges = np.asarray(ranges) if ranges is not None else None
        weights = V[point_idx, 3] if (rational and vwidth == 4) else None
        if rational and weights is None:
            weights = np.ones(len(point_idx))
        if parms and any(p != list(map(float, range(len(p)))) for p in parms):
            meta["obj_parm_u"] = [list(p) for p in parms]
        if cstype == "catmull_rom" and kind == "catmull_rom":
            degrees = None
    if groups:
        labels = np.asarray(groups + [""])
        g = np.asarray(curve_group, np.int64)
        cattr["group"] = labels[np.where(g >= 0, g, len(groups))]
    if vwidth == 6:
        pattr["color"] = V[point_idx, 3:6]
    P = V[point_idx, :3]
    return Curves(P, counts, kind=kind, degrees=degrees, knots=knots, weights=weights, ranges=ranges,
                  point_attributes=pattr, curve_attributes=cattr, metadata=meta)


# ----------------------------------------------------------------------------------------------------
# writing


def _header(obj, lines):
    for c in obj.metadata.get("comments", ()):
        lines.append(f"# {c}" if c else "#")
    for lib in obj.metadata.get("mtllib", ()):
        lines.append(f"mtllib {lib}")
    for st in obj.metadata.get("obj_statements", ()):
        lines.append(st)


def write(path, obj, **options):
    """Write a Mesh or Curves as OBJ. Returns what OBJ cannot hold."""
    if options:
        raise UnsupportedError(f"{path}: OBJ writer takes no options, got {', '.join(options)}")
    lines = []
    _header(obj, lines)
    if isinstance(obj, Mesh):
        lost = _write_mesh(obj, lines)
    else:
        lost = _write_curves(obj, lines)
    lines.append("")
    with open(path, "w", encoding="utf-8", newline="\n") as fh:
        fh.write("\n".join(lines))
    return lost


def _write_mesh(mesh, lines):
    lost = []
    colors = mesh.vertex_attributes.get("color")
    w = mesh.vertex_attributes.get("w")
    if colors is not None and colors.shape[1:] == (3,):
        kept = {"color"}
        lines.extend("v " + t for t in floats_text(np.hstack([mesh.V, colors])))
    elif w is not None and w.ndim == 1:
        kept = {"w"}
        lines.extend("v " + t for t in floats_text(np.hstack([mesh.V, w[:, None]])))
    else:
        kept = set()
        lines.extend("v " + t for t in floats_text(mesh.V))
    lost.extend(f"vertex attribute {key!r}" for key in mesh.vertex_attributes if key not in kept)
    lost.extend(f"face attribute {key!r}" for key in mesh.face_attributes)
    if mesh.uv is not None:
        uv = mesh.uv
        text = [repr(u) for u in uv[:, 0].tolist()] if mesh.metadata.get("obj_vt_1d") else floats_text(uv)
        vtw = mesh.metadata.get("obj_vt_w")
        if vtw is not None and len(vtw) == uv.shape[0]:
            text = [f"{t} {float(x)!r}" for t, x in zip(text, vtw)]
        lines.extend("vt " + t for t in text)
    if mesh.normals is not None:
        lines.extend("vn " + t for t in floats_text(mesh.normals))
    tok = _corner_tokens(mesh)
    off = mesh.face_offsets.tolist()
    keys = ("object", "group", "material", "smoothing")
    words = {"object": "o", "group": "g", "material": "usemtl", "smoothing": "s"}
    sets = [(k, mesh.face_sets[k]) for k in keys if k in mesh.face_sets]
    # a label is the rest of one line, its words single-spaced: other labels are written that way and reported
    # (a line break in a label would otherwise start a statement of its own)
    labels = {}
    for k, fset in sets:
        labels[k] = [_one_line_label(name) for name in fset.names]
        for name, text in zip(fset.names, labels[k]):
            if not text:
                lost.append(f"{k} label {name!r} (OBJ writes a bare '{words[k]}': faces without a label)")
            elif text != name:
                lost.append(f"{k} label {name!r} as {text!r} (an OBJ label is one line of single-spaced printable words, no '#')")
    cur = {k: -1 for k in keys}
    idx_lists = {k: s.index.tolist() for k, s in sets}
    for i in range(mesh.n_faces):
        for k, fset in sets:
            j = idx_lists[k][i]
            if j != cur[k]:
                lines.append(f"{words[k]} {labels[k][j]}" if j >= 0 and labels[k][j] else words[k])
                cur[k] = j
        lines.append("f " + " ".join(tok[off[i]:off[i + 1]]))
    for k in mesh.face_sets:
        if k not in keys:
            lost.append(f"face set {k!r}")
    return lost


def _one_line_label(name):
    """``name`` as an OBJ label can hold it: single-spaced words on one line, '#' (a comment) and unprintable
    characters (a NUL makes the file binary) as '_', and a '\\' at the end (it continues the line) too."""
    text = " ".join("".join(ch if ch.isprintable() or ch.isspace() else "_" for ch in name).replace("#", "_").split())
    return text[:-1] + "_" if text.endswith("\\") else text


def _natural_range(kind, parm, n, deg):
    """The parameter range a curve has without an explicit one: the valid knot span, or the parm ends."""
    if kind in ("bspline", "nurbs"):
        return (float(parm[deg]), float(parm[n]))
    return (float(parm[0]), float(parm[-1]))


def _corner_tokens(mesh):
    """'v', 'v/vt', 'v//vn' or 'v/vt/vn' text of every face corner (1-based)."""
    v = [str(i) for i in (mesh.face_vertices + 1).tolist()]
    if mesh.uv is None and mesh.normals is None:
        return v

    def indices(values, index):
        if values is None:
            return None
        src = index if index is not None else mesh.face_vertices
        return [str(i + 1) if i >= 0 else "" for i in src.tolist()]

    t = indices(mesh.uv, mesh.face_uv)
    n = indices(mesh.normals, mesh.face_normals)
    if n is None:
        return [f"{a}/{b}" if b else a for a, b in zip(v, t)]
    if t is None:
        return [f"{a}//{c}" if c else a for a, c in zip(v, n)]
    return [f"{a}/{b}/{c}" if c else (f"{a}/{b}" if b else a) for a, b, c in zip(v, t, n)]


def _write_curves(curves, lines):
    lost = []
    P = curves.P
    colors = curves.point_attributes.get("color")
    rational = curves.weights is not None
    if rational:
        lines.extend("v " + t for t in floats_text(np.hstack([P, curves.weights[:, None]])))
    elif colors is not None and colors.ndim == 2 and colors.shape[1] == 3:
        lines.extend("v " + t for t in floats_text(np.hstack([P, colors])))
    else:
        lines.extend("v " + t for t in floats_text(P))
    kept_point = set()
    if not rational and colors is not None and colors.ndim == 2 and colors.shape[1] == 3:
        kept_point.add("color")
    off = curves.offsets.tolist()
    groups = curves.curve_attributes.get("group")
    kept_curve = set()
    if groups is not None and groups.ndim == 1:
        kept_curve.add("group")
        groups = [str(g) for g in groups.tolist()]
    uv_tok = None
    if curves.kind == "polyline":
        puv = curves.point_attributes.get("uv")
        ruv = curves.curve_attributes.get("root_uv")
        if puv is not None and puv.ndim == 2 and puv.shape[1] == 2:
            lines.extend("vt " + t for t in floats_text(puv))
            uv_tok = "point"
            kept_point.add("uv")
        elif ruv is not None and ruv.ndim == 2 and ruv.shape[1] == 2:
            lines.extend("vt " + t for t in floats_text(ruv))
            uv_tok = "curve"
            kept_curve.add("root_uv")
    else:
        cstype = _CSTYPE_OF_KIND[curves.kind]
        lines.append(f"cstype {'rat ' if rational else ''}{cstype}")
    parms = curves.metadata.get("obj_parm_u")
    current_group = ""
    deg_written = None
    kn = curves.knot_offsets.tolist() if curves.knots is not None else None
    for i in range(curves.n_curves):
        a, b = off[i], off[i + 1]
        if groups is not None and groups[i] != current_group:
            lines.append(f"g {groups[i]}" if groups[i] else "g")
            current_group = groups[i]
        if curves.kind == "polyline":
            if uv_tok == "point":
                lines.append("l " + " ".join(f"{j}/{j}" for j in range(a + 1, b + 1)))
            elif uv_tok == "curve":
                lines.append("l " + " ".join(f"{j}/{i + 1}" for j in range(a + 1, b + 1)))
            else:
                lines.append("l " + " ".join(map(str, range(a + 1, b + 1))))
            continue
        n = b - a
        deg = int(curves.degrees[i])
        if curves.kind == "catmull_rom":
            deg = 3
        if deg != deg_written:
            lines.append(f"deg {deg}")
            deg_written = deg
        if curves.kind in ("bspline", "nurbs"):
            if curves.knots is not None:
                kv = curves.knots[kn[i]:kn[i + 1]]
            else:
                kv = np.arange(n + deg + 1, dtype=np.float64)  # uniform B-spline (USD's bspline basis)
        elif curves.kind == "bezier":
            kv = np.asarray(parms[i]) if parms else np.arange((n - 1) // deg + 1, dtype=np.float64)
        else:
            kv = np.asarray(parms[i]) if parms else np.arange(n - 2, dtype=np.float64)
        u0, u1 = curves.ranges[i].tolist() if curves.ranges is not None else _natural_range(curves.kind, kv, n, deg)
        lines.append(f"curv {u0!r} {u1!r} " + " ".join(map(str, range(a + 1, b + 1))))
        lines.append("parm u " + " ".join(map(repr, kv.tolist())))
        lines.append("end")
    if curves.kind in ("bspline",) and curves.knots is None:
        lost.append("implicit uniform knots (written as explicit knots 0, 1, 2, ...)")
    if curves.periodic:
        lost.append("periodic wrap")
    lost.extend(f"point attribute {k!r}" for k in curves.point_attributes if k not in kept_point)
    lost.extend(f"curve attribute {k!r}" for k in curves.curve_attributes if k not in kept_curve)
    return lost
