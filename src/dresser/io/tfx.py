"""AMD TressFX hair: the ASCII version-2 ``.tfx`` and the binary TressFX 4 ``.tfx``.

ASCII v2: header lines (``version``, ``scale``, ``rotation``, ``translation``, ``bothEndsImmovable``,
``maxNumVerticesInStrand``, ``numFollowHairsPerGuideHair``, ``maxRadiusAroundGuideHair``, ``numStrands``,
``is sorted``), then per strand ``strand i numVerts n texcoord u v`` and n lines ``x y z`` (root first).
Binary 4: a 160-byte little-endian header (float version; uint numHairStrands, numVerticesPerStrand,
offsetVertexPosition, offsetStrandUV, offsetVertexUV, offsetStrandThickness, offsetVertexColor;
uint reserved[32]), then float4 positions (w = inverse mass, 0 for pinned points), optional float2 strand
UVs, float2 vertex UVs, float strand thickness and float4 vertex colours at their offsets.
Both variants share the extension; the reader tells them apart by content.
"""

from __future__ import annotations

import struct

import numpy as np

from ..errors import FormatError, UnsupportedError
from ..model import Curves
from .common import check_count, decode_text, floats_text, parse_numbers, parse_tokens, read_bytes

_HEADER = struct.Struct("<f7I32I")
_ASCII_KEYS = ("version", "scale", "rotation", "translation", "bothEndsImmovable", "maxNumVerticesInStrand",
               "numFollowHairsPerGuideHair", "maxRadiusAroundGuideHair", "numStrands", "is sorted")


def _is_ascii(data):
    """ASCII TressFX starts with a header word; binary starts with a little-endian float version."""
    return data.lstrip()[:1].isalpha()


def read(path, kind=None):
    data = read_bytes(path)
    if _is_ascii(data):
        return _read_ascii(path, data)
    return _read_binary(path, data)


# ---------------------------------------------------------------------------------------------- ASCII


def _read_ascii(path, data):
    text = decode_text(path, data)
    lines = text.splitlines()
    header = {}
    order = []
    i = 0
    n_lines = len(lines)
    while i < n_lines:
        line = lines[i].strip()
        if not line or line.startswith("#"):
            i += 1
            continue
        if line.startswith("strand"):
            break
        key = next((k for k in _ASCII_KEYS if line == k or line.startswith(k + " ")), None)
        if key is None:
            raise FormatError(path, f"unknown TressFX header line {line[:60]!r}", line=i + 1)
        header[key] = line[len(key):].strip()
        order.append(key)
        i += 1
    if "numStrands" not in header:
        raise FormatError(path, "TressFX header has no numStrands line")
    try:
        n_strands = int(header["numStrands"])
    except ValueError:
        raise FormatError(path, f"numStrands {header['numStrands']!r} is not an integer") from None
    if n_strands <= 0:
        raise FormatError(path, f"numStrands = {n_strands}: a groom needs at least one strand")
    # each strand needs its own line: refuse a count the file cannot hold before allocating for it
    if n_strands > n_lines - i:
        raise FormatError(path, f"numStrands = {n_strands} but only {n_lines - i} lines follow the header")
    counts = np.empty(n_strands, np.int64)
    uvs = np.empty((n_strands, 2))
    uv_text = []
    point_rows = []
    point_line0 = []
    for s in range(n_strands):
        while i < n_lines and not lines[i].strip():
            i += 1
        if i >= n_lines:
            raise FormatError(path, f"file ends after {s} of {n_strands} strands (truncated)", line=n_lines)
        words = lines[i].split()
        if len(words) < 4 or words[0] != "strand" or words[2] != "numVerts":
            raise FormatError(path, f"expected 'strand {s} numVerts n ...', got {lines[i].strip()[:60]!r}", line=i + 1)
        try:
            sid, nv = int(words[1]), int(words[3])
        except ValueError:
            raise FormatError(path, "strand index and numVerts must be integers", line=i + 1) from None
        if sid != s:
            raise FormatError(path, f"strand {sid} where strand {s} was expected", line=i + 1)
        if nv < 2:
            raise FormatError(path, f"strand {s} has numVerts {nv}; a strand needs at least 2", line=i + 1)
        if nv > n_lines - i - 1:
            raise FormatError(path, f"strand {s} declares {nv} points but the file ends after {n_lines - i - 1} "
                              "(truncated)", line=i + 1)
        u = v = 0.0
        utext = None
        if len(words) >= 7 and words[4] == "texcoord":
            utext = (words[5], words[6])
            try:
                u, v = float(words[5]), float(words[6])
            except ValueError:
                raise FormatError(path, "texcoord values are not numbers", line=i + 1) from None
        elif len(words) != 4:
            raise FormatError(path, f"unexpected text after numVerts: {' '.join(words[4:])[:40]!r}", line=i + 1)
        counts[s] = nv
        uvs[s] = (u, v)
        uv_text.append(utext)
        point_line0.append(i + 2)
        point_rows.extend(lines[i + 1:i + 1 + nv])
        i += 1 + nv
    while i < n_lines:
        if lines[i].strip():
            raise FormatError(path, f"text after the last of {n_strands} strands: {lines[i].strip()[:40]!r}", line=i + 1)
        i += 1
    flat = parse_numbers(" ".join(point_rows))
    if flat is None or flat.size != 3 * len(point_rows) or any(len(r.split()) != 3 for r in point_rows):
        off = np.concatenate([[0], np.cumsum(counts)])
        rows = []
        for k, row in enumerate(point_rows):  # the careful way: name the first bad line
            vals = parse_tokens(row.split())
            if len(row.split()) != 3 or vals is None:
                s = int(np.searchsorted(off, k, side="right") - 1)
                what = "needs x y z" if len(row.split()) != 3 else "holds a non-number"
                raise FormatError(path, f"point line {what}, got {row.strip()[:60]!r}",
                                  line=point_line0[s] + k - int(off[s]))
            rows.append(vals)
        flat = np.concatenate(rows) if rows else np.zeros(0)
    P = flat.reshape(-1, 3)
    bad = ~np.isfinite(P).all(axis=1)
    if bad.any():
        k = int(np.flatnonzero(bad)[0])
        off = np.concatenate([[0], np.cumsum(counts)])
        s = int(np.searchsorted(off, k, side="right") - 1)
        raise FormatError(path, f"strand {s} point {k - int(off[s])} is not finite",
                          line=point_line0[s] + k - int(off[s]))
    meta = {"tfx_variant": "ascii", "tfx_header": {k: header[k] for k in order}}
    # TressFX 2 exporters wrote texcoord v without its "0." ("0.000000 000000"): keep the text as written
    if any(t is not None for t in uv_text):
        meta["tfx_texcoord_text"] = [list(t) if t is not None else None for t in uv_text]
    cattr = {"root_uv": uvs} if any(t is not None for t in uv_text) else {}
    return Curves(P, counts, kind="polyline", curve_attributes=cattr, metadata=meta)


def _write_ascii(path, curves):
    header = dict(curves.metadata.get("tfx_header", {}))
    header["numStrands"] = str(curves.n_curves)
    header["maxNumVerticesInStrand"] = str(int(curves.counts.max()))
    defaults = {"version": "2.0", "scale": "1.0", "rotation": "0 0 0", "translation": "0 0 0",
                "bothEndsImmovable": "0", "numFollowHairsPerGuideHair": "0", "maxRadiusAroundGuideHair": "0.5",
                "is sorted": "1"}
    out = []
    for key in _ASCII_KEYS:
        value = header.get(key, defaults.get(key))
        if value is not None:
            out.append(f"{key} {value}")
    ruv = curves.curve_attributes.get("root_uv")
    texts = curves.metadata.get("tfx_texcoord_text")
    off = curves.offsets.tolist()
    rows = floats_text(curves.P)
    for s in range(curves.n_curves):
        line = f"strand {s} numVerts {off[s + 1] - off[s]}"
        if ruv is not None and texts and len(texts) == curves.n_curves and texts[s] is not None \
                and float(texts[s][0]) == ruv[s, 0] and float(texts[s][1]) == ruv[s, 1]:
            line += f" texcoord {texts[s][0]} {texts[s][1]}"
        elif ruv is not None:
            line += f" texcoord {float(ruv[s, 0])!r} {float(ruv[s, 1])!r}"
        out.append(line)
        out.extend(rows[off[s]:off[s + 1]])
    out.append("")
    with open(path, "w", encoding="ascii", newline="\n") as fh:
        fh.write("\n".join(out))


# --------------------------------------------------------------------------------------------- binary


def _read_binary(path, data):
    if len(data) < _HEADER.size:
        raise FormatError(path, f"binary TressFX header needs {_HEADER.size} bytes, file has {len(data)}", offset=0)
    fields = _HEADER.unpack_from(data, 0)
    version, n_strands, vps, o_pos, o_suv, o_vuv, o_thick, o_col = fields[:8]
    if not np.isfinite(version) or not (1.0 <= version < 100.0):
        raise FormatError(path, f"not a TressFX file (version field {version!r})", offset=0)
    if n_strands == 0:
        raise FormatError(path, "numHairStrands = 0: a groom needs at least one strand", offset=4)
    if vps < 2:
        raise FormatError(path, f"numVerticesPerStrand = {vps}; strands need at least 2 points", offset=8)
    total = len(data)

    def block(offset, name, count, width, at):
        if offset == 0:
            return None
        if offset < _HEADER.size or offset > total:
            raise FormatError(path, f"{name} offset {offset} lies outside the file ({total} bytes)", offset=at)
        check_count(path, f"{name} ({count} x {width} floats)", count, 4 * width, total - offset, offset)
        with np.errstate(invalid="ignore"):  # a signalling NaN in the file: refused just below, not a warning
            arr = np.frombuffer(data, "<f4", count * width, offset).reshape(count, width).astype(np.float64)
        bad = ~np.isfinite(arr).all(axis=1)
        if bad.any():
            raise FormatError(path, f"{name} entry {int(np.flatnonzero(bad)[0])} is not finite",
                              offset=offset + 4 * width * int(np.flatnonzero(bad)[0]))
        return arr

    if o_pos == 0:
        raise FormatError(path, "offsetVertexPosition is 0: the file has no positions", offset=12)
    check_count(path, "numHairStrands", n_strands, 16 * vps, total - _HEADER.size, 4)
    n_points = n_strands * vps
    pos = block(o_pos, "vertex positions", n_points, 4, 12)
    suv = block(o_suv, "strand UVs", n_strands, 2, 16)
    vuv = block(o_vuv, "vertex UVs", n_points, 2, 20)
    thick = block(o_thick, "strand thickness", n_strands, 1, 24)
    col = block(o_col, "vertex colours", n_points, 4, 28)
    pattr = {"inv_mass": pos[:, 3]}
    cattr = {}
    if suv is not None:
        cattr["root_uv"] = suv
    if vuv is not None:
        pattr["uv"] = vuv
    if thick is not None:
        cattr["thickness"] = thick[:, 0]
    if col is not None:
        pattr["color"] = col
    meta = {"tfx_variant": "binary", "tfx_version": float(version)}
    return Curves(pos[:, :3], np.full(n_strands, vps, np.int64), kind="polyline", point_attributes=pattr,
                  curve_attributes=cattr, metadata=meta)


def _write_binary(path, curves):
    counts = curves.counts
    if (counts != counts[0]).any():
        raise UnsupportedError(
            f"{path}: binary TressFX needs the same number of points on every strand; this groom has "
            f"{int(counts.min())} to {int(counts.max())} (write ASCII TressFX with ascii=True, or resample)"
        )
    n, vps = curves.n_curves, int(counts[0])
    k = curves.n_points
    pa, ca = curves.point_attributes, curves.curve_attributes
    blocks = []
    inv = pa.get("inv_mass")
    if inv is None:
        inv = np.ones(k)
        if curves.metadata.get("tfx_header", {}).get("bothEndsImmovable", "0") == "1":
            inv[curves.offsets[1:] - 1] = 0.0
        inv[curves.offsets[:-1]] = 0.0  # roots are pinned, as TressFX's exporters write them
    pos = np.hstack([curves.P, np.asarray(inv, np.float64).reshape(k, 1)])
    offs = [0] * 5
    cursor = _HEADER.size

    def add(slot, arr):
        nonlocal cursor
        offs[slot] = cursor
        b = np.ascontiguousarray(arr, "<f4").tobytes()
        blocks.append(b)
        cursor += len(b)
        pad = (-cursor) % 8  # offsets are 8-byte aligned in the format
        if pad:
            blocks.append(b"\x00" * pad)
            cursor += pad

    add(0, pos)
    ruv = ca.get("root_uv")
    if ruv is not None and ruv.shape == (n, 2):
        add(1, ruv)
    puv = pa.get("uv")
    if puv is not None and puv.shape == (k, 2):
        add(2, puv)
    th = ca.get("thickness")
    if th is not None and th.shape == (n,):
        add(3, th)
    col = pa.get("color")
    if col is not None and col.ndim == 2 and col.shape[1] in (3, 4):
        if col.shape[1] == 3:
            col = np.hstack([col, np.ones((k, 1))])
        add(4, col)
    version = float(curves.metadata.get("tfx_version", 4.0))
    if curves.metadata.get("tfx_variant") == "ascii":
        version = 4.0
    header = _HEADER.pack(version, n, vps, *offs, *([0] * 32))
    with open(path, "wb") as fh:
        fh.write(header)
        for b in blocks:
            fh.write(b)


def write(path, curves, *, ascii=None):
    """Write TressFX: ASCII v2 when ``ascii`` (default: as the source file was, else binary TressFX 4)."""
    if curves.kind != "polyline":
        raise UnsupportedError(f"{path}: TressFX holds polyline strands, not {curves.kind} curves")
    if ascii is None:
        ascii = curves.metadata.get("tfx_variant") == "ascii"
    lost = []
    pa, ca = curves.point_attributes, curves.curve_attributes
    if ascii:
        kept_p, kept_c = set(), {"root_uv"}
        _write_ascii(path, curves)
    else:
        kept_p = {"inv_mass", "uv", "color"}
        kept_c = {"root_uv", "thickness"}
        _write_binary(path, curves)
        if not np.array_equal(curves.P.astype(np.float32).astype(np.float64), curves.P):
            lost.append("float64 precision of positions (binary TressFX stores float32)")
    lost.extend(f"point attribute {k!r}" for k in pa if k not in kept_p)
    lost.extend(f"curve attribute {k!r}" for k in ca if k not in kept_c)
    return lost
