"""Registration of a source head onto a target head of another topology (then the hair pipeline can run).

Data flow::

    register(source, target)
      skins     the skin faces of each (OBJ groups, or the largest connected piece); extra pieces only follow
      align     similarity (scale, rotation, translation): from landmarks when given, else 48 candidate rotations
                (principal axes and world axes, every proper signed permutation) each refined by trimmed
                similarity ICP on subsampled skin vertices, the best kept; units that differ by 10x or 100x are
                a scale like any other (reported)
      nicp      optimal-step non-rigid ICP (Amberg et al. 2007): one affine transform per source vertex, stiffness
                from stiff to soft, closest points with normal compatibility, distance and boundary rejection,
                optional landmark terms; one sparse Cholesky solve per step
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
import scipy.sparse as sp
from scipy.spatial import cKDTree

from ..deform.sparse_cholesky import Cholesky
from ..errors import ValidationError
from ..geometry.edges import unique_edges
from ..geometry.surface import Surface, skin_face_mask
from ..geometry.topology import boundary_loops
from ..model import Mesh

__all__ = ["register", "Registration", "read_landmarks", "similarity_align"]


@dataclass(frozen=True, eq=False)
class Registration:
    """The source head with registered positions (same topology as the source), and the report."""

    mesh: Mesh
    report: dict
    valid: np.ndarray  # (n,) bool: source vertices with an accepted correspondence at the end


# ---------------------------------------------------------------------------------------------------------------
def _umeyama(A, B, w=None):
    """Similarity (s, R, t) minimizing sum w |s R a + t - b|^2."""
    w = np.ones(A.shape[0]) if w is None else w
    w = w / w.sum()
    ca, cb = w @ A, w @ B
    A0, B0 = A - ca, B - cb
    C = (B0 * w[:, None]).T @ A0
    U, S, Vt = np.linalg.svd(C)
    d = np.sign(np.linalg.det(U @ Vt))
    D = np.diag([1.0, 1.0, d])
    R = U @ D @ Vt
    var = (w * (A0 ** 2).sum(axis=1)).sum()
    s = float((S * np.diag(D)).sum() / max(var, 1e-300))
    return s, R, cb - s * R @ ca


def _rotations():
    """The 24 proper signed permutation matrices."""
    out = []
    for perm in ((0, 1, 2), (0, 2, 1), (1, 0, 2), (1, 2, 0), (2, 0, 1), (2, 1, 0)):
        for signs in np.ndindex(2, 2, 2):
            P = np.zeros((3, 3))
            for i, j in enumerate(perm):
                P[i, j] = 1.0 if signs[i] == 0 else -1.0
            if np.linalg.det(P) > 0:
                out.append(P)
    return out


def _pca(V):
    c = V.mean(axis=0)
    w, E = np.linalg.eigh(np.cov((V - c).T))
    E = E[:, ::-1]
    if np.linalg.det(E) < 0:
        E[:, 2] *= -1
    return c, E, np.sqrt(np.maximum(w[::-1], 0))


class _Points:
    """Nearest target vertex (k-d tree) with its normal: a fast stand-in for closest points in the coarse search."""

    def __init__(self, V, N):
        self.V, self.N, self.tree = V, N, cKDTree(V)

    def query(self, Q):
        d, i = self.tree.query(Q, eps=0.2, workers=-1)
        return d, self.V[i], self.N[i]


class _Closest:
    """Closest points on the target surface with the triangle's normal."""

    def __init__(self, surface):
        self.surface = surface

    def query(self, Q):
        d, tri, C, _ = self.surface.closest(Q)
        return d, C, self.surface.N[tri]


def _icp(P, N, target, s, R, t, iterations, keep=0.6, cos_min=0.0):
    """Trimmed similarity ICP of points ``P`` (normals ``N``) onto ``target`` (:class:`_Points` or
    :class:`_Closest`); returns s, R, t and the score (mean distance of the best ``keep`` share)."""
    for _ in range(iterations + 1):
        Q = s * P @ R.T + t
        d, C, Nt = target.query(Q)
        ok = (N @ R.T * Nt).sum(axis=1) > cos_min
        if ok.sum() < 10:
            return s, R, t, np.inf
        cut = np.quantile(d[ok], keep)
        use = ok & (d <= cut)
        score = float(d[use].mean()) if use.any() else np.inf
        if _ == iterations:
            break
        s, R, t = _umeyama(P[use], C[use])
    return s, R, t, score


def similarity_align(src_V, src_N, target, *, landmarks=None, samples=1500):
    """Scale, rotation and translation taking source skin points onto the target surface.

    ``landmarks`` = (source points (l, 3), target points (l, 3)) gives a direct fit (three or more), refined by ICP.
    Returns (s, R, t, info).
    """
    n = src_V.shape[0]
    step = max(1, n // samples)
    P, N = src_V[::step], src_N[::step]
    used = np.unique(target.F)
    tV = target.V[used]
    tN = igl.per_vertex_normals(target.V, target.F)[used]
    diag = target.diagonal
    fine = _Closest(target)
    if landmarks is not None and len(landmarks[0]) >= 3:
        s, R, t = _umeyama(*landmarks)
        s, R, t, score = _icp(P, N, fine, s, R, t, 20)
        return s, R, t, {"method": "landmarks", "score": score / diag}
    coarse = _Points(tV, tN)
    cs, Es, rs = _pca(src_V)
    ct, Et, rt = _pca(tV)
    s0 = float(np.sqrt((rt ** 2).sum() / max((rs ** 2).sum(), 1e-300)))
    candidates = [Et @ Pm @ Es.T for Pm in _rotations()] + _rotations()
    few = max(1, P.shape[0] // 400)
    scored = []
    for R0 in candidates:
        t0 = ct - s0 * R0 @ cs
        s, R, t, score = _icp(P[::few], N[::few], coarse, s0, R0, t0, 10)
        scored.append((score, len(scored), s, R, t))
    scored.sort(key=lambda x: x[:2])
    best = None
    for score, _, s, R, t in scored[:4]:
        s, R, t, _ = _icp(P, N, coarse, s, R, t, 30)
        s, R, t, score = _icp(P, N, fine, s, R, t, 10)
        if best is None or score < best[0]:
            best = (score, s, R, t)
    score, s, R, t = best
    return s, R, t, {"method": "automatic", "candidates": len(candidates), "score": score / diag}


# ---------------------------------------------------------------------------------------------------------------
def _vertex_normals(V, F):
    return igl.per_vertex_normals(np.ascontiguousarray(V), np.ascontiguousarray(F))


def _boundary_triangles(V, F):
    """(f,) bool: triangles with a vertex on a boundary loop (hole rims, crop edges)."""
    loops = boundary_loops(Mesh.from_triangles(V, F))
    on = np.zeros(V.shape[0], bool)
    for loop in loops:
        on[loop] = True
    return on[F].any(axis=1)


def nicp(V, F, target, *, alphas=(100, 50, 20, 10, 5, 2), inner=2, gamma=1.0, landmarks=None,
         beta=10.0, reject_factor=4.0, cos_min=0.5, progress=None):
    """Optimal-step non-rigid ICP of the mesh ``V, F`` (already similarity-aligned) onto ``target``.

    Returns (registered V, valid correspondences (n,) bool, info).
    """
    n = V.shape[0]
    E = unique_edges(Mesh.from_triangles(V, F))
    m = E.shape[0]
    M = sp.csr_matrix((np.r_[np.ones(m), -np.ones(m)], (np.r_[np.arange(m), np.arange(m)], np.r_[E[:, 0], E[:, 1]])),
                      shape=(m, n))
    G = sp.diags([1.0, 1.0, 1.0, gamma])
    K = sp.kron(M, G, format="csr")
    KtK = (K.T @ K).tocsr()
    Vh = np.hstack([V, np.ones((n, 1))])
    D = sp.csr_matrix((Vh.ravel(), (np.repeat(np.arange(n), 4), np.arange(4 * n))), shape=(n, 4 * n))
    X = np.tile(np.vstack([np.eye(3), np.zeros((1, 3))]), (n, 1))  # identity affine per vertex
    border = _boundary_triangles(target.V, target.F)
    diag = target.diagonal
    Dl = Ul = None
    if landmarks is not None and len(landmarks[0]):
        li, Ul = landmarks
        Dl = D[li]
    steps = 0
    valid = np.zeros(n, bool)
    chol, chol_alpha = None, None
    for alpha in alphas:
        if chol is not None and alpha < chol_alpha / 4:  # a factorization serves stiffness within a factor of 4
            chol = None
        for _ in range(inner):
            P = D @ X
            Nv = _vertex_normals(P, F)
            d, tri, C, _ = target.closest(P)
            ok = ~border[tri] & ((Nv * target.N[tri]).sum(axis=1) > cos_min)
            if ok.any():
                # far pairs are rejected; the bound shrinks with the stiffness, so regions that start far (the
                # back of a head the face alignment left behind) are still pulled in while the fit is stiff
                med = float(np.median(d[ok]))
                ok &= d <= max(reject_factor * med, 0.1 * diag * (alpha / alphas[0]) ** (1 / 3))
            w = ok.astype(np.float64)
            A = alpha ** 2 * KtK + D.T @ sp.diags(w) @ D
            b = D.T @ (w[:, None] * C)
            if Dl is not None:
                A = A + beta ** 2 * (Dl.T @ Dl)
                b = b + beta ** 2 * (Dl.T @ Ul)
            # a weak pull towards the current transforms keeps pieces with no accepted pair (an ear, a bit of
            # neck beyond the target's cut, a separate skin piece) where they are instead of leaving them free
            A = (A + 1e-4 * sp.identity(4 * n)).tocsr()
            b = b + 1e-4 * X
            Xn = None
            if chol is not None:  # the factorization of a nearby system preconditions conjugate gradients
                Xn, converged = _pcg(A, b, X, chol)
                if not converged:
                    Xn = None
            if Xn is None:
                chol, chol_alpha = Cholesky(A.tocsc()), alpha
                Xn = chol.solve(b)
            steps += 1
            change = float(np.abs(Xn - X).max())
            X = Xn
            valid = ok
            if progress:
                progress(f"stiffness {alpha:g}")
            if change < 1e-4:
                break
    P = D @ X
    return P, X, valid, {"steps": steps, "alphas": list(alphas)}


def _pcg(A, b, x0, chol, tol=1e-8, maxiter=60):
    """Conjugate gradients on A x = b (three right-hand sides at once), preconditioned by a factorization of a
    nearby matrix (a stiffness within a factor of 4, other correspondence weights). Returns (x, converged)."""
    x = x0.copy()
    r = b - A @ x
    z = chol.solve(r)
    p = z.copy()
    rz = (r * z).sum(axis=0)
    bn = np.linalg.norm(b, axis=0) + 1e-300
    for _ in range(maxiter):
        Ap = A @ p
        a = rz / np.maximum((p * Ap).sum(axis=0), 1e-300)
        x += a * p
        r -= a * Ap
        if not np.isfinite(x).all():
            return x, False
        if np.all(np.linalg.norm(r, axis=0) <= tol * bn):
            return x, True
        z = chol.solve(r)
        rz_new = (r * z).sum(axis=0)
        p = z + (rz_new / np.maximum(rz, 1e-300)) * p
        rz = rz_new
    return x, bool(np.all(np.linalg.norm(b - A @ x, axis=0) <= 1e-6 * bn))


# ---------------------------------------------------------------------------------------------------------------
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
    (see :func:`read_landmarks`).
    """
    t0 = time.perf_counter()
    timings = {}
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
    Ns = _vertex_normals(Vs, Fs)
    s, R, t, ainfo = similarity_align(Vs[used], Ns[used], tn,
                                      landmarks=None if lm_src is None else (lm_src, lm_tgt))
    timings["align"] = time.perf_counter() - t0
    t1 = time.perf_counter()
    A = s * Vs @ R.T + t  # aligned source, normalized target units
    # the skin alone goes through NICP (extra pieces follow their nearest skin vertex)
    remap = np.full(Vs.shape[0], -1, np.int64)
    remap[used] = np.arange(used.size)
    Fl = remap[Fs]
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
    n_fit = igl.per_face_normals(np.ascontiguousarray(P), Fl, np.zeros(0))
    for _ in range(5):
        n_on = igl.per_face_normals(np.ascontiguousarray(P_on), Fl, np.zeros(0))
        folded = (n_on * n_fit).sum(axis=1) < 0.2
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
    n0 = igl.per_face_normals(np.ascontiguousarray(Vs), np.ascontiguousarray(Fs), np.zeros(0)) @ R.T
    n1 = igl.per_face_normals(np.ascontiguousarray(V), np.ascontiguousarray(Fs), np.zeros(0))
    flipped = int(((n0 * n1).sum(axis=1) < 0).sum())
    ratio = scale
    units = None
    for k, name in ((10.0, "10x"), (100.0, "100x"), (0.1, "0.1x"), (0.01, "0.01x"), (1000.0, "1000x"),
                    (0.001, "0.001x")):
        if abs(np.log10(ratio / k)) < 0.35:
            units = name
    return {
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


# ---------------------------------------------------------------------------------------------------------------
def _point(mesh, F, spec, what):
    """A landmark spec as a point: vertex index, {"triangle": t, "barycentric": [a, b, c]} or [x, y, z]."""
    V = np.asarray(mesh.V, np.float64)
    if isinstance(spec, (int, np.integer)):
        if not 0 <= spec < V.shape[0]:
            raise ValidationError(f"{what} landmark vertex {spec} is not in [0, {V.shape[0] - 1}]")
        return V[spec]
    if isinstance(spec, dict):
        tri, bary = spec.get("triangle"), spec.get("barycentric")
        if not isinstance(tri, int) or not 0 <= tri < mesh.F.shape[0] or bary is None or len(bary) != 3:
            raise ValidationError(f"{what} landmark {spec}: expected a triangle index and 3 barycentric coordinates")
        return np.asarray(bary, np.float64) @ V[mesh.F[tri]]
    p = np.asarray(spec, np.float64)
    if p.shape != (3,) or not np.isfinite(p).all():
        raise ValidationError(f"{what} landmark {spec!r}: expected a vertex index, a triangle + barycentric, or x y z")
    return p


def _vertex_of(mesh, F, spec):
    if isinstance(spec, (int, np.integer)):
        return int(spec)
    p = _point(mesh, F, spec, "source")
    return int(cKDTree(mesh.V).query(p)[1])


def read_landmarks(path):
    """Landmark pairs from JSON: ``[[source, target], ...]`` or ``{"pairs": [...]}``; each side a vertex index,
    ``{"triangle": t, "barycentric": [a, b, c]}`` or ``[x, y, z]``."""
    import json

    from ..errors import FormatError
    from ..io._common import read_bytes

    try:
        data = json.loads(read_bytes(path).decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise FormatError(path, f"not JSON: {e}") from None
    pairs = data.get("pairs") if isinstance(data, dict) else data
    if not isinstance(pairs, list) or not all(isinstance(p, list) and len(p) == 2 for p in pairs):
        raise FormatError(path, "expected a list of [source, target] pairs")
    return pairs
