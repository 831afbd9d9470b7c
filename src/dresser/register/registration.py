"""Registration of a source head onto a target head of another topology (then the hair pipeline can run).

Data flow::

    register(source, target)
      skins     the skin faces of each (OBJ groups, or found by itself: find_skin); extra pieces only follow
      align     similarity (scale, rotation, translation): from landmarks when given, else 96 candidate starts
                (principal axes and world axes, every proper signed permutation, from the point moments and the
                surface moments) each refined by trimmed similarity ICP on subsampled skin vertices, the best
                kept; when both skins are mirror-symmetric the source's mirror plane is then held on the target's;
                units that differ by 10x or 100x are a scale like any other (reported)
      nicp      optimal-step non-rigid ICP (Amberg et al. 2007): one affine transform per source vertex, stiffness
                from stiff to soft, closest points with normal compatibility, distance and boundary rejection,
                feature lines (hole rims and crease chains: lid margins) matched to each other once the fit is
                soft, optional landmark terms; conjugate gradients preconditioned by a sparse Cholesky
                factorization reused while the stiffness stays within nicp.REUSE of the one it was made for
      project   vertices with an accepted correspondence go onto the target surface
      report    distance to the target (median, p95, max; / target diagonal), flipped triangles, timings

The result has the source's topology (every vertex, extra pieces moved by their nearest skin vertex's transform)
and lies on the target surface where the two overlap.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import igl
import numpy as np
from scipy.spatial import cKDTree

from ..errors import ValidationError
from ..geometry.normals import face_normals
from ..geometry.surface import Surface, skin_face_mask
from ..geometry.validate import check_solid
from ..model import Mesh
from .align import similarity_align
from .nicp import nicp

__all__ = ["register", "Registration", "LandmarkError"]


@dataclass(frozen=True, eq=False)
class Registration:
    """The source head with registered positions (same topology as the source), and the report."""

    mesh: Mesh
    report: dict
    valid: np.ndarray  # (n,) bool: source vertices with an accepted correspondence at the end


def _skin(mesh, group, what):
    try:
        mask = skin_face_mask(mesh, group)
    except ValidationError as e:
        raise ValidationError(f"{what}: {e}") from None
    tri = np.flatnonzero(mask[mesh.triangle_face])
    if tri.size == 0:
        raise ValidationError(f"{what}: the skin has no faces")
    return mesh.F[tri]


def register(source, target, *, source_group=None, target_group=None, landmarks=None, progress=None, **nicp_kwargs):
    """Register ``source`` (a head Mesh) onto ``target``; returns :class:`Registration`.

    ``landmarks``: list of (source spec, target spec) pairs, each a vertex index, (triangle, barycentric) or a point
    (see :func:`dresser.io.landmarks.read_landmarks`).
    """
    t0 = time.perf_counter()
    timings = {}
    check_solid(source.V, "source head")
    check_solid(target.V, "target head")
    Fs = _skin(source, source_group, "source head")
    Ft = _skin(target, target_group, "target head")
    Vs = np.asarray(source.V, np.float64)
    tsurf = Surface.build(target.V, Ft)
    used = np.unique(Fs)
    # normalize: the target's skin centre and diagonal (conditioning and scale-free stiffness)
    tc = tsurf.V[np.unique(tsurf.F)].mean(axis=0)
    tscale = tsurf.diagonal
    tn = tsurf.with_positions((tsurf.V - tc) / tscale)
    lm_src = lm_tgt = None
    if landmarks:
        lm_src = np.array([_point(source, Fs, a, "source") for a, _ in landmarks])
        lm_tgt = (np.array([_point(target, Ft, b, "target") for _, b in landmarks]) - tc) / tscale
    # the skin alone goes through alignment and NICP (extra pieces follow their nearest skin vertex)
    remap = np.full(Vs.shape[0], -1, np.int64)
    remap[used] = np.arange(used.size)
    Fl = remap[Fs]
    s, R, t, ainfo = similarity_align(Vs[used], None, tn, src_F=Fl,  # normals from the faces
                                      landmarks=None if lm_src is None else (lm_src, lm_tgt))
    timings["align"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    A = s * Vs @ R.T + t  # aligned source, normalized target units
    lmk = None
    if landmarks:
        li = [_vertex_of(source, Fs, a) for a, _ in landmarks]
        keep = [i for i, v in enumerate(li) if v is not None and remap[v] >= 0]
        if keep:
            lmk = (remap[np.array([li[i] for i in keep])], lm_tgt[keep])
    P, X, valid, ninfo = nicp(A[used], Fl, tn, landmarks=lmk, progress=progress, **nicp_kwargs)
    timings["nicp"] = time.perf_counter() - t1
    t2 = time.perf_counter()
    # onto the target surface where the correspondence is accepted, unless that folds a triangle over (closest
    # points in a crease can swap neighbours): those vertices stay where the smooth fit put them
    d, tri, C, _ = tn.closest(P)
    P_on = np.where(valid[:, None], C, P)
    n_fit = face_normals(P, Fl)
    # a triangle the projection turns against the (aligned) source that the fit had not turned is folded too (a
    # projection without this test flips more triangles than the fit had)
    n_src = face_normals(A[used], Fl)
    fit_ok = (n_fit * n_src).sum(axis=1) >= 0
    for _ in range(5):
        n_on = face_normals(P_on, Fl)
        folded = ((n_on * n_fit).sum(axis=1) < 0.2) | (fit_ok & ((n_on * n_src).sum(axis=1) < 0))
        if not folded.any():
            break
        back = np.unique(Fl[folded])
        P_on[back] = P[back]
        valid = valid.copy()
        valid[back] = False
    out = A.copy()
    out[used] = P_on
    rest = np.setdiff1d(np.arange(Vs.shape[0]), used)
    if rest.size:
        near = cKDTree(A[used]).query(A[rest])[1]
        Xr = X.reshape(-1, 4, 3)[near]
        out[rest] = np.einsum("ki,kij->kj", np.hstack([A[rest], np.ones((rest.size, 1))]), Xr)
    result_V = out * tscale + tc
    timings["project"] = time.perf_counter() - t2
    report = _report(source, Fs, used, result_V, valid, tsurf, Vs, s * tscale, R, t * tscale + tc, ainfo, ninfo,
                     timings, time.perf_counter() - t0)
    return Registration(source.with_points(result_V), report, _full_mask(valid, used, Vs.shape[0]))


def _full_mask(valid, used, n):
    out = np.zeros(n, bool)
    out[used] = valid
    return out


def _report(source, Fs, used, V, valid, tsurf, Vs, scale, R, t, ainfo, ninfo, timings, total):
    diag = tsurf.diagonal
    # the registered *surface*, not only its vertices (those with a correspondence sit on the target by
    # construction): vertices and face centroids of the faces whose three vertices overlap the target
    full = np.zeros(V.shape[0], bool)
    full[used] = valid
    over = full[Fs].all(axis=1)
    samples = np.vstack([V[np.unique(Fs[over])], V[Fs[over]].mean(axis=1)]) if over.any() else np.zeros((0, 3))
    d = tsurf.closest(samples)[0]
    d_all = tsurf.closest(V[used])[0]
    n0 = face_normals(Vs, Fs) @ R.T
    n1 = face_normals(V, Fs)
    flipped = int(((n0 * n1).sum(axis=1) < 0).sum())
    ratio = scale
    units = None
    for k, name in ((10.0, "10x"), (100.0, "100x"), (0.1, "0.1x"), (0.01, "0.01x"), (1000.0, "1000x"),
                    (0.001, "0.001x")):
        if abs(np.log10(ratio / k)) < 0.35:
            units = name
    cover = _coverage(tsurf, V, Fs, diag)
    p95 = float(np.percentile(d, 95) / diag) if d.size else np.inf
    failed = []
    if not p95 <= CHECK_P95:
        failed.append(f"the fit is {100 * p95:.2g} % of the target's diagonal off its surface at p95 "
                      f"(limit {100 * CHECK_P95:g} %)")
    if flipped / max(Fs.shape[0], 1) > CHECK_FLIPPED:
        failed.append(f"{flipped} triangles flipped ({100 * flipped / max(Fs.shape[0], 1):.2g} %, limit "
                      f"{100 * CHECK_FLIPPED:g} %)")
    if int(over.sum()) < CHECK_OVERLAP * Fs.shape[0]:
        failed.append(f"only {int(over.sum())} of {Fs.shape[0]} faces overlap the target (limit "
                      f"{100 * CHECK_OVERLAP:g} %)")
    if not cover <= CHECK_COVER:
        failed.append(f"the target's skin within the fit's extent is {100 * cover:.2g} % of its diagonal from the fit "
                      f"at p90 (limit {100 * CHECK_COVER:g} %): the fit covers only part of it (a wrong pose?)")
    return {
        "check": {"passed": not failed, "failed": failed,
                  "limits": {"p95_relative": CHECK_P95, "flipped_fraction": CHECK_FLIPPED,
                             "overlap_fraction": CHECK_OVERLAP, "cover_p90_relative": CHECK_COVER}},
        "target_cover_p90_relative": cover,
        "source_vertices": int(source.n_vertices), "skin_vertices": int(used.size), "skin_faces": int(Fs.shape[0]),
        "overlap_vertices": int(valid.sum()), "overlap_faces": int(over.sum()),
        "distance": {"median": float(np.median(d)) if d.size else None, "p95": float(np.percentile(d, 95)) if d.size
                     else None, "max": float(d.max()) if d.size else None,
                     "median_relative": float(np.median(d) / diag) if d.size else None,
                     "p95_relative": float(np.percentile(d, 95) / diag) if d.size else None,
                     "max_relative": float(d.max() / diag) if d.size else None,
                     "all_skin_p95_relative": float(np.percentile(d_all, 95) / diag),
                     "measured_at": "vertices and face centroids of the overlapping faces"},
        "flipped_triangles": flipped, "flipped_fraction": flipped / max(Fs.shape[0], 1),
        "similarity": {"scale": float(scale), "rotation": R.tolist(), "translation": np.asarray(t).tolist(),
                       "unit_ratio": units, **ainfo},
        "nicp": ninfo, "target_bbox_diagonal": diag,
        "timings_s": {**{k: round(v, 4) for k, v in timings.items()}, "total": round(total, 4)},
    }


#: a registration checks itself: its overlapping part within this fraction of the target's diagonal at p95, at most
#: this fraction of triangles flipped, at least this fraction of the source skin's faces over the target, and the
#: target's skin vertices within the fit's extent within this fraction of the diagonal from the fit at p90 (what good
#: and wrong fits reach: docs/design.md, "What is measured")
CHECK_P95 = 0.01
CHECK_FLIPPED = 0.01
CHECK_OVERLAP = 0.2
CHECK_COVER = 0.08


def _coverage(tsurf, V, Fs, diag):
    """p90 over the target's skin vertices inside the fit's bounding box (grown by 2 % of the diagonal: a bust's
    shoulders beside a head-only fit are outside it) of their distance to the fitted surface, over the diagonal."""
    used = np.unique(tsurf.F)
    fit = np.unique(Fs)
    lo, hi = V[fit].min(axis=0) - 0.02 * diag, V[fit].max(axis=0) + 0.02 * diag
    T = tsurf.V[used]
    inside = np.all((T >= lo) & (T <= hi), axis=1)
    if not inside.any():
        return float("inf")
    d2 = igl.point_mesh_squared_distance(np.ascontiguousarray(T[inside]), np.ascontiguousarray(V, np.float64),
                                         np.ascontiguousarray(Fs, np.int64))[0]
    return float(np.percentile(np.sqrt(d2), 90) / diag)


class LandmarkError(ValidationError):
    """A landmark does not name a point of its mesh (the command line names the landmark file)."""


def _point(mesh, F, spec, what):
    """A landmark spec as a point: vertex index, {"triangle": t, "barycentric": [a, b, c]} or [x, y, z]."""
    V = np.asarray(mesh.V, np.float64)
    if isinstance(spec, (int, np.integer)):
        if not 0 <= spec < V.shape[0]:
            raise LandmarkError(f"{what} landmark vertex {spec} is not in [0, {V.shape[0] - 1}]")
        return V[spec]
    if isinstance(spec, dict):
        tri, bary = spec.get("triangle"), spec.get("barycentric")
        if not isinstance(tri, int) or not 0 <= tri < mesh.F.shape[0] or bary is None or len(bary) != 3:
            raise LandmarkError(f"{what} landmark {spec}: expected a triangle index and 3 barycentric coordinates")
        return np.asarray(bary, np.float64) @ V[mesh.F[tri]]
    p = np.asarray(spec, np.float64)
    if p.shape != (3,) or not np.isfinite(p).all():
        raise LandmarkError(f"{what} landmark {spec!r}: expected a vertex index, a triangle + barycentric, or x y z")
    return p


def _vertex_of(mesh, F, spec):
    if isinstance(spec, (int, np.integer)):
        return int(spec)
    p = _point(mesh, F, spec, "source")
    return int(cKDTree(mesh.V).query(p)[1])
