"""The compiled kernels (dresser.kernels) against references written here or kept in numpy: the same crossings bit
for bit, the same segment hits, the same LDL solutions, the same local step, and an Anderson acceleration that
accelerates."""

from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp
import scipy.sparse.linalg  # noqa: F401 (sp.linalg)

from crossings import edge_triangle_crossings
from dresser import io
from dresser.geometry.intersections import mesh_crossings
from dresser.geometry.surface import TriangleIndex, segment_triangle_hits

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def body():
    return io.read(DATA / "bodies/neutral_default/body_skin.obj")


@pytest.fixture(scope="module")
def worksuit():
    return io.read(DATA / "garments/neutral_default/male_worksuit01.obj")


def _same(a, b):
    return all(np.array_equal(getattr(a, f), getattr(b, f)) for f in ("a_edges", "b_tri", "a_t", "b_edges", "a_tri", "b_t"))


@pytest.mark.parametrize("noise", [0.0, 0.002])
def test_compiled_and_numpy_crossings_are_the_same_bits(body, worksuit, noise):
    """A multi-layer suit that crosses itself (126 pairs in the source) and the body (205): full checks, both
    ways, and checks of a subset, compiled and in numpy, give the same crossings and parameters exactly."""
    rng = np.random.default_rng(7)
    V = worksuit.V + noise * rng.standard_normal(worksuit.V.shape)
    F = worksuit.F
    subset = rng.choice(F.shape[0], 400, replace=False)
    cases = [((V, F), {}), ((body.V, body.F, V, F), {}), ((V, F), {"subset": subset}),
             ((body.V, body.F, V, F), {"subset": subset})]
    counts = []
    for args, kw in cases:
        a = mesh_crossings(*args, compiled=True, **kw)
        b = mesh_crossings(*args, compiled=False, **kw)
        assert _same(a, b)
        counts.append(a.count)
    assert counts[0] > 100 and counts[1] > 100  # the test can fail: there are crossings to find
    # the parameters run from each edge's smaller vertex
    cr = mesh_crossings(V, F, compiled=True)
    assert (cr.a_edges[:, 0] < cr.a_edges[:, 1]).all()
    P = V[cr.a_edges[:, 0]] + cr.a_t[:, None] * (V[cr.a_edges[:, 1]] - V[cr.a_edges[:, 0]])
    tri = V[F[cr.b_tri]]
    n = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    assert np.abs(np.einsum("qd,qd->q", P - tri[:, 0], n)).max() < 1e-9  # the point lies in the triangle's plane


def test_compiled_crossings_match_the_independent_count(body, worksuit):
    """Body and garment, both ways: the same (edge, triangle) pairs as the tests' own counter."""
    cr = mesh_crossings(body.V, body.F, worksuit.V, worksuit.F, compiled=True)
    e, t = edge_triangle_crossings(body.V, body.F, worksuit.V, worksuit.F)
    assert sorted(zip(map(tuple, np.sort(e, axis=1).tolist()), t.tolist())) == \
        sorted(zip(map(tuple, cr.a_edges.tolist()), cr.b_tri.tolist()))
    e, t = edge_triangle_crossings(worksuit.V, worksuit.F, body.V, body.F)
    assert sorted(zip(map(tuple, np.sort(e, axis=1).tolist()), t.tolist())) == \
        sorted(zip(map(tuple, cr.b_edges.tolist()), cr.a_tri.tolist()))


def test_compiled_crossings_with_a_few_huge_triangles():
    """Triangles far larger than the grid's cells (kept out of the grid) still meet every small one."""
    rng = np.random.default_rng(3)
    small = rng.random((1000, 3, 3)) * 0.05 + rng.random((1000, 1, 3)) * 4.0 - 2.0
    big = np.array([[[-3.0, -3, 0.0], [3, -3, 0.01], [0, 3, -0.01]], [[-3.0, 0, -3], [3, 0.02, -3], [0, -0.01, 3]]])
    P = np.concatenate([small, big])
    V = P.reshape(-1, 3)
    F = np.arange(V.shape[0]).reshape(-1, 3)
    a = mesh_crossings(V, F, compiled=True)
    b = mesh_crossings(V, F, compiled=False)
    assert _same(a, b)
    assert np.isin(a.b_tri, [1000, 1001]).sum() > 10


def test_segment_hits_are_every_hit_of_a_brute_force(body):
    idx = TriangleIndex(body.V[body.F])
    rng = np.random.default_rng(11)
    lo, hi = body.V.min(axis=0), body.V.max(axis=0)
    A = lo + rng.random((300, 3)) * (hi - lo)
    B = A + rng.standard_normal((300, 3)) * 0.2 * np.linalg.norm(hi - lo)
    seg, tri, t, sign = idx.segment_hits(A, B)
    assert seg.size > 50
    # brute force: every segment against every triangle
    ss, tt = np.meshgrid(np.arange(300), np.arange(body.F.shape[0]), indexing="ij")
    ss, tt = ss.ravel(), tt.ravel()
    hit, par = segment_triangle_hits(A[ss], B[ss] - A[ss], idx.P[tt])
    assert seg.tolist() == ss[hit].tolist() and tri.tolist() == tt[hit].tolist()
    assert np.allclose(t, par[hit], rtol=0, atol=1e-12)
    P = idx.P[tri]
    n = np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])
    assert np.array_equal(sign, -np.sign(np.einsum("qd,qd->q", n, B[seg] - A[seg])))


def test_patterned_ldl_solves_like_a_direct_solver_and_refuses_indefinite():
    from dresser.deform.sparse_cholesky import PatternedLDL

    rng = np.random.default_rng(5)
    n = 400
    R = sp.random(n, n, density=0.01, random_state=5)
    pattern = (R + R.T + sp.eye(n)).tocsc()
    ldl = PatternedLDL(pattern)
    rows = ldl.indices
    cols = np.repeat(np.arange(n), np.diff(ldl.indptr))
    for _ in range(2):  # two matrices on the one pattern
        A = pattern.copy()
        A.data = rng.random(A.nnz) - 0.5
        A = ((A + A.T) * 0.5 + sp.diags(np.full(n, 4.0))).tocsr()  # symmetric, diagonally dominant
        data = np.asarray(A[rows, cols]).ravel()  # in the pattern's order
        B = rng.random((n, 3))
        X = ldl.factor(data).solve(B)
        ref = sp.linalg.spsolve(ldl.matrix(data).tocsc(), B)
        assert np.abs(X - ref).max() < 1e-10
        assert np.abs(ldl.factor(data).solve(B[:, 0]) - ref[:, 0]).max() < 1e-10
    from dresser.kernels import available

    if not available():  # qdldl's own factorization does not check definiteness: only the compiled one refuses
        return
    bad = data.copy()
    bad[ldl.positions(np.arange(n), np.arange(n))] = -1.0
    with pytest.raises(np.linalg.LinAlgError):
        ldl.factor(bad)


def test_the_local_step_kernel_is_the_formula():
    """D_t = sum_a x_a g_a^T, T = D - n (n^T D - s n^T), e_t = a_t |n^T D - s n^T|^2, s = sqrt(area now / area at
    the source), written out in numpy."""
    from dresser.kernels.shape import local_step

    rng = np.random.default_rng(2)
    k, m = 30, 40
    X, x4 = rng.random((k, 3)), rng.random((m, 3))
    F = rng.integers(0, k, (m, 3))
    g, n = rng.standard_normal((m, 4, 3)), rng.standard_normal((m, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    area2, a = rng.random(m) + 0.1, rng.random(m)
    D, T, e, flipped = np.empty((m, 3, 3)), np.empty((m, 3, 3)), np.empty(m), np.empty(m, bool)
    local_step(X, x4, F, g, n, area2, a, D, T, e, flipped)
    Xs = np.concatenate([X[F], x4[:, None]], axis=1)  # (m, 4, 3)
    D_ref = np.einsum("tai,taj->tji", Xs, g)  # D[t, j, i]: component i of column j
    c = np.cross(X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]])
    s = np.sqrt(np.linalg.norm(c, axis=1) / area2)
    r = np.einsum("ti,tji->tj", n, D_ref) - s[:, None] * n
    assert np.allclose(D, D_ref, atol=1e-12)
    assert np.allclose(T, D_ref - r[:, :, None] * n[:, None, :], atol=1e-12)
    assert np.allclose(e, a * (r * r).sum(axis=1), atol=1e-12)
    assert np.array_equal(flipped, np.einsum("ti,ti->t", c, n) < 0)


def test_anderson_accelerates_a_slow_linear_fixed_point():
    """x -> M x + b with M's spectral radius 0.95: after 30 steps Anderson (depth 5) is 100x closer than the plain
    iteration, and every iterate is the textbook one (Walker & Ni: gamma the least-squares fit of f by the
    residual differences, x = g - dG gamma)."""
    from dresser.garment.shape import _Anderson

    rng = np.random.default_rng(1)
    n = 60
    Q, _ = np.linalg.qr(rng.standard_normal((n, n)))
    M = Q @ np.diag(np.linspace(0.2, 0.95, n)) @ Q.T
    b = rng.standard_normal(n)
    x_star = np.linalg.solve(np.eye(n) - M, b)
    x = np.zeros(n)
    for _ in range(30):
        x = M @ x + b
    plain = np.linalg.norm(x - x_star)
    acc, x, ref = _Anderson(5), np.zeros(n), np.zeros(n)
    fs, gs = [], []
    for _ in range(30):
        g = M @ x + b
        acc.residual(x, g)
        x = acc.step(g)
        # the textbook iterate from the same history
        g_ref = M @ ref + b
        fs.append(g_ref - ref)
        gs.append(g_ref)
        if len(fs) > 1:
            dF = np.diff(np.array(fs[-6:]), axis=0).T
            dG = np.diff(np.array(gs[-6:]), axis=0).T
            ref = g_ref - dG @ np.linalg.lstsq(dF, fs[-1], rcond=None)[0]
        else:
            ref = g_ref
        assert np.linalg.norm(x - ref) <= 1e-6 * max(np.linalg.norm(ref - x_star), 1e-3)
    assert np.linalg.norm(x - x_star) < 1e-2 * plain


def test_numpy_twins_compute_what_the_kernels_compute():
    """Without numba (or with DRESSER_KERNELS=0) every kernel name is bound to a numpy version: the same results."""
    from dresser.kernels import anderson, segments_closest, shape

    rng = np.random.default_rng(8)
    k, m = 50, 70
    X, x4, step1 = rng.random((k, 3)), rng.random((m, 3)), rng.random((k, 3))
    F = np.array([rng.choice(k, 3, replace=False) for _ in range(m)])
    g, n = rng.standard_normal((m, 4, 3)), rng.standard_normal((m, 3))
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    area2, a = rng.random(m) + 0.1, rng.random(m)
    out = [[np.empty((m, 3, 3)), np.empty((m, 3, 3)), np.empty(m), np.empty(m, bool)] for _ in range(2)]
    shape.local_step(X, x4, F, g, n, area2, a, *out[0])
    shape._np_local_step(X, x4, F, g, n, area2, a, *out[1])
    for u, v in zip(*out):
        assert np.allclose(u, v, atol=1e-12) if u.dtype != bool else np.array_equal(u, v)
    B, lag, fixed = rng.random((k, 3, 3)), rng.random((k, 3, 3)), rng.random((k, 3))
    G, T, ag4, k34, k44 = rng.random((m, 3, 3)), out[0][1], rng.random((m, 3)), rng.random((m, 3)), rng.random(m) + 1
    res = []
    for fn in ((shape.vertex_terms, shape.scatter_shape, shape.fourth_vertices),
               (shape._np_vertex_terms, shape._np_scatter_shape, shape._np_fourth_vertices)):
        rhs, e, x4o = np.empty((k, 3)), np.empty(k), np.empty((m, 3))
        fn[0](X, step1, B, lag, fixed, rhs, e)
        fn[1](F, G, T, rhs)
        fn[2](X, F, T, ag4, k34, k44, x4o)
        res.append((rhs, e, x4o))
    for u, v in zip(*res):
        assert np.allclose(u, v, atol=1e-10)
    N = 40
    f, gg, s = rng.random(N), rng.random(N), rng.random(N)
    assert np.isclose(anderson.residual(s, gg, np.empty(N)), anderson._np_residual(s, gg, np.empty(N)))
    runs = []
    for push, combine in ((anderson.push, anderson.combine), (anderson._np_push, anderson._np_combine)):
        dF, dG = rng.random((3, N)), rng.random((3, N))
        dF[:], dG[:] = np.arange(3 * N).reshape(3, N) / N, np.arange(3 * N).reshape(3, N)[::-1] / N
        pf, pg, col, rhs, o = np.zeros(N), np.ones(N), np.empty(2), np.empty(2), np.empty(N)
        push(f, gg, pf, pg, dF, dG, 1, np.array([0, 1]), col, rhs)
        combine(gg, dG, np.array([0, 1]), np.array([0.3, -0.2]), o)
        runs.append((dF, dG, col, rhs, o, pf, pg))
    for u, v in zip(*runs):
        assert np.allclose(u, v, atol=1e-12)
    P, A2, B2 = rng.random((300, 3)), rng.random((20, 3)), rng.random((20, 3))
    outs = []
    for fn in (segments_closest.closest_on_segments, segments_closest._np_closest_on_segments):
        idx, t, pt = np.empty(300, np.int64), np.empty(300), np.empty((300, 3))
        fn(P, A2, B2, idx, t, pt)
        outs.append((idx, t, pt))
    assert np.array_equal(outs[0][0], outs[1][0])
    assert np.allclose(outs[0][1], outs[1][1], atol=1e-12) and np.allclose(outs[0][2], outs[1][2], atol=1e-12)


def test_a_garment_without_the_kernels_is_the_same_garment(tmp_path):
    """DRESSER_KERNELS=0 (what a machine without numba gets): the casual suit onto the heavy body in a child
    process equals the compiled run to 1e-9 of the body's size."""
    import subprocess
    import sys

    code = f"""
import numpy as np
from dresser import io
from dresser.garment import bind_garment
d = {str(DATA)!r} + "/"
src, skel = io.read(d + "bodies/neutral_default/body_skin.obj"), io.read(d + "bodies/neutral_default/skeleton_default.json")
body, bskel = io.read(d + "bodies/male_heavy/body_skin.obj"), io.read(d + "bodies/male_heavy/skeleton_default.json")
res = bind_garment(src, skel, io.read(d + "garments/neutral_default/male_casualsuit02.obj")).apply(body, bskel)
import dresser.kernels as k
np.save({str(tmp_path / "V")!r} + ("_numba" if k.available() else "_numpy"), res.garment.V)
print(res.report["body_garment_crossings"]["final"], res.report["penetrating_vertices"]["final"])
"""
    import os

    outs = {}
    for flag in ("1", "0"):
        env = dict(os.environ, DRESSER_KERNELS=flag)
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600)
        assert proc.returncode == 0, proc.stderr[-2000:]
        outs[flag] = proc.stdout.split()
    assert outs["1"] == outs["0"] == ["0", "0"]
    a, b = np.load(tmp_path / "V_numba.npy"), np.load(tmp_path / "V_numpy.npy")
    body = io.read(DATA / "bodies/male_heavy/body_skin.obj")
    assert np.abs(a - b).max() < 1e-9 * float(np.ptp(body.V))


def test_the_strand_spread_kernel_keeps_what_the_numpy_passes_keep():
    """Offenders listed twice with equal pushes, pinned points, strands of one point and a radius that reaches
    across many points: the compiled spread moves every point exactly as the numpy passes do."""
    from dresser.geometry.pieces import PieceStructure
    from dresser.geometry.pushout import Spreader
    from dresser.kernels import available, spread
    from dresser.model import Curves

    if not available():
        pytest.skip("numba is not importable here (or DRESSER_KERNELS=0): only the numpy passes exist")
    rng = np.random.default_rng(3)
    counts = rng.integers(1, 12, 300)
    P = rng.random((int(counts.sum()), 3))
    s = PieceStructure.of(Curves(P, counts))
    coords = s.arc_length(P)
    pinned = rng.random(P.shape[0]) < 0.1
    for radius in (0.05, 0.4, 5.0):
        idx = rng.choice(P.shape[0], 400)
        delta = rng.standard_normal((idx.size, 3)) * 1e-2
        # ties: some offenders repeated with the same push, some neighbours with the same strength
        idx = np.concatenate([idx, idx[:50]])
        delta = np.concatenate([delta, delta[:50]])
        sp_ = Spreader(s, coords, radius, pinned=pinned)
        compiled = sp_.apply(P, idx, delta)
        reference = P + sp_._strand_moves(P.shape[0], idx, delta)
        assert np.array_equal(compiled, reference)
        assert not np.shares_memory(compiled, P)
        # arc lengths scaled where compared (the repair's head scale) move as a scaled copy of them does
        scaled = Spreader(s, coords, radius, pinned=pinned, scale=1.37)
        assert np.array_equal(scaled.apply(P, idx, delta), Spreader(s, coords * 1.37, radius, pinned=pinned).apply(
            P, idx, delta))
        assert np.array_equal(scaled.apply(P, idx, delta), P + scaled._strand_moves(P.shape[0], idx, delta))
        # distance bounds follow the moves: lowered by each moved point's displacement plus the margin, elsewhere kept
        bounds = rng.random(P.shape[0])
        bounds[::7] = np.nan
        Q, got = P.copy(), bounds.copy()
        sp_.apply_in_place(Q, idx, delta, np.zeros(P.shape[0], bool), got, 1e-9)
        step = np.linalg.norm(Q - P, axis=1)
        moved_ = step > 0
        assert moved_.any() and np.array_equal(got[~moved_], bounds[~moved_], equal_nan=True)
        assert np.allclose(got[moved_], bounds[moved_] - step[moved_] - 1e-9, rtol=0, atol=1e-15, equal_nan=True)
        saved, spread.spread_strands = spread.spread_strands, None  # the numpy passes lower them the same
        try:
            Q2, got2 = P.copy(), bounds.copy()
            sp_.apply_in_place(Q2, idx, delta, np.zeros(P.shape[0], bool), got2, 1e-9)
        finally:
            spread.spread_strands = saved
        assert np.array_equal(Q2, Q) and np.allclose(got2, got, rtol=0, atol=1e-15, equal_nan=True)


def test_ball_kernels_are_their_numpy_twins():
    """Bounds through centre and vertex balls, marking of unknown cells and segment cover: kernels and numpy twins
    give the same numbers."""
    from dresser.kernels import balls

    rng = np.random.default_rng(5)
    n_cells, n_v, k = 40, 30, 500
    T = rng.integers(0, n_v, (n_cells, 4))
    C, V = rng.random((n_cells, 3)), rng.random((n_v, 3))
    d, dv = rng.random(n_cells) * 0.3, rng.random(n_v) * 0.3
    ins, insv = rng.random(n_cells) < 0.5, rng.random(n_v) < 0.5
    P = rng.random((k, 3))
    cells = rng.integers(0, n_cells, k)
    idx = rng.choice(k, 300, replace=False)
    out = []  # per implementation: (centre and vertex balls), (centre balls only)
    for fn, fv in ((balls.ball_bounds, balls.vertex_bounds), (balls._np_ball_bounds, balls._np_vertex_bounds)):
        lb, st = np.empty(idx.size), np.empty(idx.size, bool)
        fn(P, idx, cells, C, d, ins, lb, st)
        assert (lb <= 0).any() and (lb > 0).any()  # the vertex pass below has points to look at, and others to keep
        centre = (lb.copy(), st.copy())
        fv(P, idx, cells, T, V, dv, insv, lb, st)
        assert np.array_equal(lb[centre[0] > 0], centre[0][centre[0] > 0])  # what the centre decided stays
        out += [(lb, st), centre]
    for a, b in zip(out[:2], out[2:]):
        assert np.allclose(a[0], b[0], atol=1e-15) and np.array_equal(a[1][a[0] > 0], b[1][b[0] > 0])
    dn = d.copy()
    dn[::3] = np.nan
    dvn = dv.copy()
    dvn[::4] = np.nan
    marks = []
    for fn, fv in ((balls.mark_unknown, balls.mark_unknown_vertices),
                   (balls._np_mark_unknown, balls._np_mark_unknown_vertices)):
        m, mv = np.zeros(n_cells, bool), np.zeros(n_v, bool)
        fn(cells, idx, dn, m)
        fv(cells, idx, out[0][0], T, dvn, mv)
        marks.append((m, mv))
    assert all(np.array_equal(a, b) for a, b in zip(*marks))
    seg = rng.integers(0, k, (200, 2))
    lbp = rng.random(k) * 0.6 - 0.1
    stp = rng.random(k) < 0.5
    covers = []
    for fn, fm in ((balls.segment_cover, balls.mark_missing_ends), (balls._np_segment_cover, balls._np_mark_missing_ends)):
        cov, st, length, mk = np.empty(200, bool), np.empty(200, bool), np.empty(200), np.zeros(k, bool)
        fn(P, seg, lbp, stp, cov, st, length)
        lbn = lbp.copy()
        lbn[::5] = np.nan
        fm(seg, lbn, mk)
        covers.append((cov, st, length, mk))
    for a, b in zip(*covers):
        assert np.allclose(a, b, atol=1e-15) if a.dtype != bool else np.array_equal(a, b)


def test_the_arap_local_step_kernel_is_the_numpy_local_step():
    """Rotations (including inverted and degenerate tets), energy and right-hand side of the compiled local step
    against the numpy polar iteration and sparse products."""
    from dresser.deform import ArapSolver
    from dresser.deform.polar import polar_rotations9
    from dresser.kernels import arap as ka

    if ka.local_step is None:
        pytest.skip("numba is not importable here (or DRESSER_KERNELS=0): only the numpy local step exists")
    rng = np.random.default_rng(11)
    from scipy.spatial import Delaunay

    X0 = rng.random((60, 3))
    tri = Delaunay(X0)
    T = tri.simplices.astype(np.int64)
    P = X0[T]
    vol = np.einsum("ij,ij->i", np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), P[:, 3] - P[:, 0])
    T[vol < 0] = T[vol < 0][:, [0, 2, 1, 3]]
    solver = ArapSolver.build(X0, T, np.arange(10))
    X = X0 + 0.2 * rng.standard_normal(X0.shape)  # some tets inverted
    X[T[0, 3]] = X[T[0, 0]]  # one flat tet (rank 2: its closest rotation is still unique)
    F = solver.gradients9(X)
    R_ref = polar_rotations9(F)
    R, e = ka.local_step(solver, X, 1.3)
    assert (np.linalg.det(R.T.reshape(-1, 3, 3)) > 0.999).all()
    assert np.allclose(R, R_ref, atol=1e-9)
    assert np.isclose(e, solver._energy9(F, R_ref, 1.3), rtol=1e-12)
    assert np.allclose(ka.rhs(solver, R, 1.3), solver._rhs(R_ref, 1.3), atol=1e-9)


def test_a_groom_without_the_kernels_is_the_same_groom(tmp_path):
    """DRESSER_KERNELS=0 (a machine without numba): the TressFX guide groom on its deformed head and the MakeHuman
    cards onto the wide head, in child processes, equal the compiled runs to 1e-9 of the head's size, with the same
    QA counts."""
    import os
    import subprocess
    import sys

    code = f"""
import json, sys
import numpy as np
sys.path.insert(0, {str(Path(__file__).parent)!r})
from dresser import io
from dresser.hair import bind_hair
from test_hair import _deformed_max4
import dresser.kernels as k
d = {str(DATA)!r} + "/"
tag = "numba" if k.available() else "numpy"
head = io.read(d + "hair/tressfx_head_max4/head_max4.obj")
groom = io.read(d + "hair/tressfx_head_max4/hair_free_16_guide.tfx")
res = bind_hair(head, groom, head_group="Head_head").apply(_deformed_max4(head, "wide_cranium"))
mh = io.read(d + "heads/mh_head_00_base.obj")
cards = bind_hair(mh, io.read(d + "hair/makehuman_cards/short02_on_mh_head_00_base.obj")).apply(
    io.read(d + "heads/mh_head_05_wide_fat.obj"))
np.save({str(tmp_path)!r} + "/strands_" + tag, res.hair.P)
np.save({str(tmp_path)!r} + "/cards_" + tag, cards.hair.V)
keys = ("penetrating_points", "crossing_segments", "deeper_than_proportional", "repair")
print(json.dumps([{{k_: r.report[k_] for k_ in keys}} for r in (res, cards)], sort_keys=True))
"""
    outs = {}
    for flag in ("1", "0"):
        env = dict(os.environ, DRESSER_KERNELS=flag)
        proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=900)
        assert proc.returncode == 0, proc.stderr[-2000:]
        outs[flag] = proc.stdout.strip().splitlines()[-1]
    assert outs["1"] == outs["0"]
    for name, head in (("strands", "hair/tressfx_head_max4/head_max4.obj"), ("cards", "heads/mh_head_05_wide_fat.obj")):
        a, b = np.load(tmp_path / f"{name}_numba.npy"), np.load(tmp_path / f"{name}_numpy.npy")
        size = float(np.linalg.norm(np.ptp(io.read(DATA / head).V, axis=0)))
        assert np.abs(a - b).max() < 1e-9 * size, name


def test_location_embedding_and_read_back_kernels_match_scipy_and_numpy():
    """The compiled walk locates points as Qhull does (outside the hull: -1, a jump across the cage: found), the
    compiled voxel columns are numpy's, the read-back is scipy's product bit for bit, and strand arc lengths are
    the numpy path's to rounding."""
    import importlib

    from scipy.spatial import Delaunay

    from dresser.geometry.pieces import PieceStructure
    from dresser.kernels import locate, spread
    from dresser.model import Curves

    if locate.walk is None:
        pytest.skip("numba is not importable here (or DRESSER_KERNELS=0): Qhull's walk only")
    bc = importlib.import_module("dresser.cage.build_cage")
    rng = np.random.default_rng(2)
    X = rng.random((3000, 3))
    tri = Delaunay(X)
    Q = np.concatenate([rng.random((30000, 3)), rng.random((500, 3)) * 3 - 1])  # some outside the hull
    Q = Q[rng.permutation(Q.shape[0])]
    got, ref = bc.find_simplex(tri, Q), tri.find_simplex(Q)
    assert np.array_equal(got < 0, ref < 0)
    inside = got >= 0
    b = np.einsum("qij,qj->qi", tri.transform[got[inside], :3], Q[inside] - tri.transform[got[inside], 3])
    assert (b >= -1e-12).all() and (b.sum(axis=1) <= 1 + 1e-12).all()  # a tet that holds the point
    lo, hi = Q.min(axis=0), Q.max(axis=0)
    ny, zmin, zmax = locate.column_extremes(Q, lo, hi, 0.05)
    I = np.floor((Q - lo) / 0.05).astype(np.int64)
    col = I[:, 0] * ny + I[:, 1]
    ref_min = np.full(zmin.size, np.iinfo(np.int64).max)
    ref_max = np.full(zmin.size, -1, np.int64)
    np.minimum.at(ref_min, col, I[:, 2])
    np.maximum.at(ref_max, col, I[:, 2])
    assert np.array_equal(zmin, ref_min) and np.array_equal(zmax, ref_max)
    # the hull's points of two parts are those of the parts stacked (the lattice no longer stacks the groom)
    A, B_ = Q[:20000], Q[20000:] * 1.5
    assert np.array_equal(bc._hull_points([A, B_], 0.05), bc._hull_points([np.vstack([A, B_])], 0.05))
    saved_ce, locate.column_extremes = locate.column_extremes, None
    try:
        assert np.array_equal(bc._hull_points([A, B_], 0.05), bc._hull_points([np.vstack([A, B_])], 0.05))
    finally:
        locate.column_extremes = saved_ce
    # the compiled hull test is the planes' product, point for point
    from scipy.spatial import ConvexHull

    hull = ConvexHull(rng.random((400, 3)))
    tol = 1e-9 * float(np.abs(hull.points).max())
    ref_in = (Q @ hull.equations[:, :3].T + hull.equations[:, 3]).max(axis=1) <= tol
    assert 0 < ref_in.sum() < Q.shape[0]
    assert np.array_equal(locate.inside_planes(Q, hull.equations, tol), ref_in)
    assert np.array_equal(bc._inside_hull(hull, Q), ref_in)
    import scipy.sparse as sp_

    W = sp_.random(40000, 300, density=0.01, format="csr", random_state=3)
    Xc = rng.random((300, 3))
    assert np.array_equal(locate.read_back(W, Xc), W @ Xc)
    counts = rng.integers(1, 40, 2000)
    P = rng.random((int(counts.sum()), 3))
    s = PieceStructure.of(Curves(P, counts))
    arc = s.arc_length(P)  # compiled from 16384 points on
    assert P.shape[0] >= 1 << 14
    saved, spread.strand_arc = spread.strand_arc, None
    try:
        ref_arc = s.arc_length(P)
    finally:
        spread.strand_arc = saved
    assert np.allclose(arc, ref_arc, rtol=0, atol=1e-9)
    assert np.allclose(s.lengths(P, arc=arc), s.lengths(P), rtol=1e-12, atol=1e-12)
    # the QA's strand lengths without per-point arcs: the arc's last point, bit for bit, compiled or not
    assert spread.strand_lengths is not None
    assert np.array_equal(s.strand_lengths(P), s.lengths(P, arc=arc))
    saved, spread.strand_lengths = spread.strand_lengths, None
    try:
        assert np.array_equal(s.strand_lengths(P), s.lengths(P, arc=s.arc_length(P)))
    finally:
        spread.strand_lengths = saved
