"""What a file holds, as ``dresser info`` prints it (plain dict, JSON-ready)."""

from __future__ import annotations

import numpy as np

from .geometry import mean_edge_length, mesh_topology
from .kernels.bounds import box
from .model import Curves, Mesh, Skeleton


def _bbox(P):
    lo, hi = box(P)
    return {"min": lo.tolist(), "max": hi.tolist(), "diagonal": float(np.linalg.norm(hi - lo))}


def _attrs(d):
    return {k: {"dtype": str(v.dtype), "shape": list(v.shape[1:])} for k, v in d.items()}


def describe(obj):
    """A JSON-ready summary of a Mesh, Curves or Skeleton."""
    if isinstance(obj, Mesh):
        return _mesh(obj)
    if isinstance(obj, Curves):
        return _curves(obj)
    if isinstance(obj, Skeleton):
        return _skeleton(obj)
    raise TypeError(type(obj).__name__)


def _mesh(m):
    topo = mesh_topology(m)
    sizes, counts = np.unique(m.face_sizes, return_counts=True)
    out = {
        "kind": "mesh",
        "vertices": m.n_vertices,
        "faces": m.n_faces,
        "triangles": int(m.F.shape[0]),
        "face_sizes": {str(int(s)): int(c) for s, c in zip(sizes, counts)},
        "bbox": _bbox(m.V),
        "mean_edge_length": mean_edge_length(m),
        "pieces": topo.pieces,
        "piece_faces": list(topo.piece_faces),
        "boundary_loops": topo.boundary_loops,
        "boundary_loop_sizes": list(topo.boundary_loop_sizes),
        "non_manifold_edges": topo.non_manifold_edges,
        "unreferenced_vertices": topo.unreferenced_vertices,
        "closed": topo.closed,
        "uv": None if m.uv is None else ("per-vertex" if m.face_uv is None else "per-corner"),
        "normals": None if m.normals is None else ("per-vertex" if m.face_normals is None else "per-corner"),
        "face_sets": {k: {n: int((s.index == i).sum()) for i, n in enumerate(s.names)} for k, s in m.face_sets.items()},
        "vertex_attributes": _attrs(m.vertex_attributes),
        "face_attributes": _attrs(m.face_attributes),
    }
    return out


def _curves(c):
    seg = c.P[1:] - c.P[:-1]
    seglen = np.linalg.norm(seg, axis=1)
    keep = np.ones(seglen.size, bool)
    keep[c.offsets[1:-1] - 1] = False
    per = np.add.reduceat(np.where(keep, seglen, 0.0), c.offsets[:-1]) if c.n_points > 1 else np.zeros(c.n_curves)
    per = np.where(c.counts > 1, per, 0.0)
    return {
        "kind": "curves",
        "curve_kind": c.kind,
        "strands": c.n_curves,
        "points": c.n_points,
        "points_per_strand": {"min": int(c.counts.min()), "median": float(np.median(c.counts)),
                              "max": int(c.counts.max())},
        "degrees": sorted(set(int(d) for d in np.unique(c.degrees))),
        "rational": c.weights is not None,
        "knots": c.knots is not None,
        "periodic": c.periodic,
        "bbox": _bbox(c.P),
        "strand_length": {"min": float(per.min()), "median": float(np.median(per)), "max": float(per.max())},
        "point_attributes": _attrs(c.point_attributes),
        "curve_attributes": _attrs(c.curve_attributes),
    }


def _skeleton(s):
    P = np.concatenate([s.heads, s.tails])
    return {
        "kind": "skeleton",
        "bones": s.n_bones,
        "roots": [s.names[i] for i in np.flatnonzero(s.parents < 0)],
        "bbox": _bbox(P),
        "bone_length": {"min": float(np.linalg.norm(s.tails - s.heads, axis=1).min()),
                        "median": float(np.median(np.linalg.norm(s.tails - s.heads, axis=1))),
                        "max": float(np.linalg.norm(s.tails - s.heads, axis=1).max())},
    }


def format_text(path, d):
    """Human-readable lines for ``dresser info``."""
    lines = [f"{path}: {d['kind']}"]

    def bb(b):
        lo = ", ".join(f"{x:.6g}" for x in b["min"])
        hi = ", ".join(f"{x:.6g}" for x in b["max"])
        return f"({lo}) .. ({hi}), diagonal {b['diagonal']:.6g}"

    if d["kind"] == "mesh":
        sizes = ", ".join(f"{c} with {s} corners" for s, c in d["face_sizes"].items())
        lines += [
            f"  vertices          {d['vertices']}",
            f"  faces             {d['faces']} ({sizes}); {d['triangles']} triangles",
            f"  bounding box      {bb(d['bbox'])}",
            f"  mean edge length  {d['mean_edge_length']:.6g}",
            f"  pieces            {d['pieces']}" + (f" (faces: {', '.join(map(str, d['piece_faces'][:8]))}"
                                                   f"{', ...' if len(d['piece_faces']) > 8 else ''})"
                                                   if d['pieces'] > 1 else ""),
            f"  boundary loops    {d['boundary_loops']}" + (f" (sizes: {', '.join(map(str, d['boundary_loop_sizes'][:8]))}"
                                                           f"{', ...' if d['boundary_loops'] > 8 else ''})"
                                                           if d['boundary_loops'] else ""),
            f"  non-manifold edges {d['non_manifold_edges']}",
            f"  closed            {'yes' if d['closed'] else 'no'}",
        ]
        if d["unreferenced_vertices"]:
            lines.append(f"  unreferenced vertices {d['unreferenced_vertices']}")
        lines.append(f"  uv                {d['uv'] or 'none'}")
        lines.append(f"  normals           {d['normals'] or 'none'}")
        for k, sets in d["face_sets"].items():
            shown = ", ".join(f"{n} ({c})" for n, c in list(sets.items())[:12])
            lines.append(f"  {k + 's':<17} {len(sets)}: {shown}{', ...' if len(sets) > 12 else ''}")
        for key in ("vertex_attributes", "face_attributes"):
            if d[key]:
                lines.append(f"  {key.replace('_', ' '):<17} {', '.join(d[key])}")
    elif d["kind"] == "curves":
        pps = d["points_per_strand"]
        sl = d["strand_length"]
        lines += [
            f"  curve kind        {d['curve_kind']} (degree {', '.join(map(str, d['degrees']))}"
            f"{', rational' if d['rational'] else ''}{', periodic' if d['periodic'] else ''})",
            f"  strands           {d['strands']}",
            f"  points            {d['points']}",
            f"  points per strand min {pps['min']}, median {pps['median']:g}, max {pps['max']}",
            f"  strand length     min {sl['min']:.6g}, median {sl['median']:.6g}, max {sl['max']:.6g}",
            f"  bounding box      {bb(d['bbox'])}",
        ]
        for key in ("point_attributes", "curve_attributes"):
            lines.append(f"  {key.replace('_', ' '):<17} {', '.join(d[key]) or 'none'}")
    else:
        lines += [
            f"  bones             {d['bones']}",
            f"  roots             {', '.join(d['roots'])}",
            f"  bounding box      {bb(d['bbox'])}",
        ]
    return "\n".join(lines)
