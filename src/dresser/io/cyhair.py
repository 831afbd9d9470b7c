"""Cem Yuksel's ``.hair`` binary format.

128-byte little-endian header: ``"HAIR"``, uint strand count, uint point count, uint bit flags
(1 segments array, 2 points, 4 thickness, 8 transparency, 16 colour), uint default segments,
float default thickness, float default transparency, float[3] default colour, char[88] file information.
Then, in that order and when flagged: ushort segments per strand, float[3] points, float thickness per
point, float transparency per point, float[3] colour per point. A strand has segments + 1 points.
"""

from __future__ import annotations

import struct

import numpy as np

from ..errors import FormatError, UnsupportedError
from ..model import Curves
from ..kernels.bounds import box
from .common import read_bytes

_HEADER = struct.Struct("<4sIIII f f 3f 88s")
_SEGMENTS, _POINTS, _THICKNESS, _TRANSPARENCY, _COLOR = 1, 2, 4, 8, 16


def read(path, kind=None):
    data = read_bytes(path)
    if len(data) < _HEADER.size:
        raise FormatError(path, f".hair header needs {_HEADER.size} bytes, file has {len(data)}", offset=0)
    magic, n_strands, n_points, flags, dseg, dthick, dtrans, r, g, b, info = _HEADER.unpack_from(data, 0)
    if magic != b"HAIR":
        raise FormatError(path, f"not a .hair file (magic {magic!r}, expected b'HAIR')", offset=0)
    if flags & ~0x1F:
        raise FormatError(path, f"unknown bits in the data flags 0x{flags:x}", offset=12)
    if not flags & _POINTS:
        raise FormatError(path, "the file has no points array (flag bit 2 not set)", offset=12)
    if n_strands == 0 or n_points == 0:
        raise FormatError(path, f"empty hair: {n_strands} strands, {n_points} points", offset=4)
    pos = _HEADER.size
    total = len(data)
    # the arrays the flags announce must all fit in the file: check before reading any of them
    need = (2 * n_strands if flags & _SEGMENTS else 0) + 12 * n_points
    need += 4 * n_points * (bool(flags & _THICKNESS) + bool(flags & _TRANSPARENCY)) + (12 * n_points if flags & _COLOR else 0)
    if need > total - pos:
        raise FormatError(path, f"the header's {n_strands} strands and {n_points} points need {need} bytes of "
                          f"arrays but {total - pos} follow: file truncated or counts wrong", offset=4)
    if n_strands > n_points:  # every strand has at least one point
        raise FormatError(path, f"{n_strands} strands cannot share {n_points} points", offset=4)
    if flags & _SEGMENTS:
        seg = np.frombuffer(data, "<u2", n_strands, pos).astype(np.int64)
        pos += 2 * n_strands
    else:
        # every strand has the default's dseg + 1 points: check that arithmetic before any array of n_strands
        if n_strands * (dseg + 1) != n_points:
            raise FormatError(path, f"no segments array: {n_strands} strands of {dseg} default segments make "
                                    f"{n_strands * (dseg + 1)} points, header says {n_points}", offset=4)
        seg = np.full(n_strands, dseg, np.int64)
    counts = seg + 1
    if int(counts.sum()) != n_points:
        raise FormatError(path, f"segments add up to {int(counts.sum())} points, header says {n_points}",
                          offset=_HEADER.size)
    P = np.frombuffer(data, "<f4", 3 * n_points, pos).reshape(-1, 3).astype(np.float64)
    lo, hi = box(P)  # min and max are NaN or infinite when any coordinate is: one fast pass for the usual file
    if not (np.isfinite(lo).all() and np.isfinite(hi).all()):
        bad = ~np.isfinite(P).all(axis=1)
        k = int(np.flatnonzero(bad)[0])
        raise FormatError(path, f"point {k} is not finite", offset=pos + 12 * k)
    pos += 12 * n_points
    pattr = {}
    for bit, name, width in ((_THICKNESS, "width", 1), (_TRANSPARENCY, "transparency", 1), (_COLOR, "color", 3)):
        if flags & bit:
            arr = np.frombuffer(data, "<f4", width * n_points, pos).astype(np.float64)
            if not np.isfinite(arr).all():
                k = int(np.flatnonzero(~np.isfinite(arr))[0])
                raise FormatError(path, f"{name} value {k} is not finite", offset=pos + 4 * k)
            pattr[name] = arr.reshape(n_points, width) if width > 1 else arr
            pos += 4 * width * n_points
    if pos != total:
        raise FormatError(path, f"{total - pos} bytes after the arrays the header announces", offset=pos)
    text = info.split(b"\x00", 1)[0].decode("latin-1")
    meta = {
        "cyhair_defaults": {"segments": int(dseg), "thickness": float(dthick), "transparency": float(dtrans),
                            "color": [float(r), float(g), float(b)]},
        "cyhair_flags": int(flags),
    }
    if text:
        meta["info"] = text
    return Curves(P, counts, kind="polyline", point_attributes=pattr, metadata=meta)


def write(path, curves, **options):
    """Write a .hair file. Returns what .hair cannot hold."""
    if options:
        raise UnsupportedError(f"{path}: .hair writer takes no options, got {', '.join(options)}")
    if curves.kind != "polyline":
        raise UnsupportedError(f"{path}: .hair holds polyline strands, not {curves.kind} curves")
    if curves.counts.max() > 65536:
        raise UnsupportedError(f"{path}: .hair strands hold at most 65536 points, one has {int(curves.counts.max())}")
    n, k = curves.n_curves, curves.n_points
    d = curves.metadata.get("cyhair_defaults", {})
    pa = curves.point_attributes
    seg = curves.counts - 1
    flags = _POINTS
    uniform = bool((seg == seg[0]).all())
    old_flags = curves.metadata.get("cyhair_flags")
    write_segments = not uniform or (old_flags is not None and old_flags & _SEGMENTS) or old_flags is None
    if write_segments:
        flags |= _SEGMENTS
    arrays = []
    kept = set()
    width = pa.get("width")
    if width is None and "width" in curves.curve_attributes and curves.curve_attributes["width"].ndim == 1:
        width = np.repeat(curves.curve_attributes["width"], curves.counts)
    if width is not None and width.ndim == 1:
        flags |= _THICKNESS
        kept.add("width")
    trans = pa.get("transparency")
    if trans is not None and trans.ndim == 1:
        flags |= _TRANSPARENCY
        kept.add("transparency")
    color = pa.get("color")
    if color is not None and color.ndim == 2 and color.shape[1] >= 3:
        flags |= _COLOR
        kept.add("color")
    color_d = list(d.get("color", (1.0, 1.0, 1.0)))
    info = curves.metadata.get("info", "")
    info_b = info.encode("latin-1", errors="replace")[:87]
    header = _HEADER.pack(b"HAIR", n, k, flags, int(d.get("segments", int(seg[0]) if uniform else 0)),
                          float(d.get("thickness", 1.0)), float(d.get("transparency", 0.0)), *color_d[:3],
                          info_b.ljust(88, b"\x00"))
    # the arrays are written as they are (no bytes copies of a groom-sized array)
    if write_segments:
        arrays.append(seg.astype("<u2"))
    P32 = np.ascontiguousarray(curves.P, "<f4")
    arrays.append(P32)
    if flags & _THICKNESS:
        arrays.append(np.ascontiguousarray(width, "<f4"))
    if flags & _TRANSPARENCY:
        arrays.append(np.ascontiguousarray(trans, "<f4"))
    if flags & _COLOR:
        arrays.append(np.ascontiguousarray(color[:, :3], "<f4"))
    with open(path, "wb") as fh:
        fh.write(header)
        for a in arrays:
            fh.write(memoryview(a).cast("B"))
    lost = []
    if not _held_exactly(P32, curves.P):
        lost.append("float64 precision of positions (.hair stores float32)")
    if color is not None and color.ndim == 2 and color.shape[1] > 3:
        lost.append("colour alpha (.hair stores RGB)")
    lost.extend(f"point attribute {a!r}" for a in pa if a not in kept)
    lost.extend(f"curve attribute {a!r}" for a in curves.curve_attributes
                if not (a == "width" and "width" not in pa))
    if len(info.encode("latin-1", errors="replace")) > 87:
        lost.append("file information beyond 87 characters")
    return lost


def _held_exactly(P32, P, rows=1 << 16):
    """Whether float32 held every value of ``P`` (compared as float64, NaN never equal), block by block: no
    float64 copy of the whole groom."""
    return P32.shape == P.shape and all(np.array_equal(P32[i:i + rows], P[i:i + rows])
                                        for i in range(0, P.shape[0], rows))
