"""Tier 1 and 2: edges, holes, pieces, hole filling, topology checks."""

import igl
import numpy as np
import pytest

from dresser import Mesh, TopologyError, io
from dresser.geometry import (boundary_loops, check_same_topology, connected_pieces, fill_holes, mean_edge_length,
                              mesh_topology, same_topology)

CUBE_V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [0, 0, 1], [1, 0, 1], [1, 1, 1], [0, 1, 1]], float)
CUBE_QUADS = [[0, 3, 2, 1], [4, 5, 6, 7], [0, 1, 5, 4], [2, 3, 7, 6], [1, 2, 6, 5], [0, 4, 7, 3]]  # outward


def cube(drop_top=False):
    quads = [q for i, q in enumerate(CUBE_QUADS) if not (drop_top and i == 1)]
    return Mesh(CUBE_V, np.concatenate(quads), [4] * len(quads))


def test_closed_cube():
    t = mesh_topology(cube())
    assert t.closed and t.pieces == 1 and t.boundary_loops == 0 and t.non_manifold_edges == 0
    assert mean_edge_length(cube()) == pytest.approx(1.0)  # quad sides only, no diagonals


def test_open_cube_has_one_loop_in_face_order():
    m = cube(drop_top=True)
    loops = boundary_loops(m)
    assert len(loops) == 1 and sorted(loops[0].tolist()) == [4, 5, 6, 7]
    # the loop follows the faces' edge direction: side 5 -> 4 belongs to the face (0, 1, 5, 4)
    seq = loops[0].tolist()
    i = seq.index(5)
    assert seq[(i + 1) % 4] == 4


def test_fill_holes_closes_the_cube_for_winding_numbers():
    m = cube(drop_top=True)
    V, F, filled = fill_holes(m)
    assert filled == 1 and V.shape == (9, 3) and F.shape == (10 + 4, 3)
    closed = Mesh.from_triangles(V, F)
    assert mesh_topology(closed).closed
    q = np.array([[0.5, 0.5, 0.5], [0.5, 0.5, 1.5], [0.5, 0.5, 0.99]])
    w = igl.winding_number(V, F, q)
    assert np.allclose(w, [1, 0, 1], atol=1e-9)


def test_real_head_pieces_and_holes(data):
    head = io.read(data / "hair/tressfx_head_max4/head_max4.obj")
    n, labels = connected_pieces(head)
    assert n == 20 and (labels >= 0).all()
    skin = head.face_mask("Head_head")
    assert skin.sum() == 3438
    mh = io.read(data / "heads/mh_head_00_base.obj")
    t = mesh_topology(mh)
    assert t.pieces == 1 and t.boundary_loops == 1 and t.boundary_loop_sizes == (46,)  # the neck cut
    V, F, filled = fill_holes(mh)
    w = igl.fast_winding_number(V, F, mh.V.mean(axis=0, keepdims=True))
    assert filled == 1 and abs(w[0] - 1) < 1e-3


def test_same_topology_says_what_differs(data):
    mh = io.read(data / "heads/mh_head_00_base.obj")
    assert same_topology(mh, mh.with_points(mh.V * 2)) is None
    fv = mh.face_vertices.copy()
    fv[[30, 31]] = fv[[31, 30]]
    other = Mesh(mh.V, fv, mh.face_sizes)
    assert same_topology(mh, other).startswith("face 10 uses vertices")
    ict = io.read(data / "heads/ict_head_00_neutral.obj")
    with pytest.raises(TopologyError, match="target and source differ in topology: 4244 vertices against 11248; "
                                            "register"):
        check_same_topology(mh, ict, hint="register the heads first")


def test_skin_from_several_groups(data):
    from dresser.geometry.surface import skin_face_mask

    head = io.read(data / "hair/tressfx_head_max4/head_max4.obj")
    one = skin_face_mask(head, "Head_head")
    three = skin_face_mask(head, "Head_head, newUVs_normals_Head_head,normals_Head_head")
    assert one.sum() == 3438 and three.sum() == 3438 + 4870 + 12
    assert np.array_equal(three, skin_face_mask(head, ["Head_head", "newUVs_normals_Head_head", "normals_Head_head"]))
    with pytest.raises(Exception, match="no group 'nose'"):
        skin_face_mask(head, "Head_head,nose")


@pytest.fixture(scope="module")
def heavy_body(data):
    from dresser.geometry.surface import Surface

    body = io.read(data / "bodies/male_heavy/body_skin.obj")
    return Surface.from_mesh(body, mask=np.ones(body.n_faces, bool))


def test_winding_change_along_segments_matches_fresh_winding_numbers(heavy_body):
    s = heavy_body
    rng = np.random.default_rng(1)
    for scale in (0.05, 0.5):  # near the skin (many crossings, grazing) and across the body
        A = s.Vc[rng.integers(0, s.V.shape[0], 5000)] + rng.normal(size=(5000, 3)) * scale
        B = A + rng.normal(size=(5000, 3)) * scale
        err = s.winding(B) - s.winding(A) - s.winding_change(A, B)
        assert np.mean(np.abs(err) > 0.5) < 1e-3
    assert s.winding_change(A[:0], B[:0]).shape == (0,)


def test_inside_tracker_retests_only_what_may_have_crossed(heavy_body):
    from dresser.geometry.tracking import InsideTracker

    s = heavy_body
    rng = np.random.default_rng(2)
    X = s.V[rng.integers(0, s.V.shape[0], 4000)] + rng.normal(size=(4000, 3)) * 0.05
    tr = InsideTracker(s, X)
    for step in range(6):
        X = X + rng.normal(size=X.shape) * (0.002 if step % 2 else 0.02)
        ins = tr(X)
        assert np.mean(ins != s.inside(X)) < 2e-3
    assert tr.tested < 4000 * 7  # fewer tests than recomputing every time
    assert np.array_equal(tr.refresh(), s.inside(X))  # refresh re-evaluates every point a crossing touched
    lb = tr.lower_bound(X)
    assert np.all(lb <= s.distance(X, filled=True) + 1e-12)


def test_crossing_edges_are_exact_where_samples_are_not(heavy_body):
    from dresser.geometry.tracking import InsideTracker, crossing_edges

    s = heavy_body
    rng = np.random.default_rng(3)
    out = s.V + igl.per_vertex_normals(s.V, s.F) * 0.03  # just outside the skin
    P = out[rng.integers(0, s.V.shape[0], 3000)]
    E = rng.integers(0, 3000, size=(6000, 2))
    tr = InsideTracker(s, P)
    crossing, idx, mid = crossing_edges(tr, P, E)
    t = np.linspace(0.0, 1.0, 201)[1:-1]
    Q = P[E[:, 0], None] + t[None, :, None] * (P[E[:, 1]] - P[E[:, 0]])[:, None]
    sampled = s.inside(Q.reshape(-1, 3)).reshape(E.shape[0], -1).any(axis=1) | tr.ins[E[:, 0]] | tr.ins[E[:, 1]]
    assert np.all(crossing[sampled])  # every edge dense samples find inside is found
    assert crossing.sum() >= sampled.sum() > 100
    assert np.mean(s.inside(mid)) > 0.95  # the returned points lie inside (for the push-out)


def _segments_reaching_inside(skin, Q, seg):
    """The tests' own answer: an end inside the filled skin, or the segment through one of its triangles (exact
    orientation predicates, tests/crossings.py)."""
    from crossings import segment_crossings

    ins = skin.inside(Q)
    edges, _ = segment_crossings(Q, seg, skin.Vc, skin.Fc)
    hit = np.isin(seg[:, 0] * Q.shape[0] + seg[:, 1], edges[:, 0] * Q.shape[0] + edges[:, 1])
    return hit | ins[seg[:, 0]] | ins[seg[:, 1]]


def test_cell_balls_answer_like_fresh_winding_numbers(data):
    """Points and segment samples answered through cell centres agree with a winding number of their own."""
    from dresser.geometry.pushout import segment_samples
    from dresser.geometry.surface import Surface
    from dresser.geometry.tracking import CellBalls

    head = io.read(data / "heads/mh_head_00_base.obj")
    skin = Surface.from_mesh(head)
    rng = np.random.default_rng(3)
    lo, hi = skin.V.min(axis=0), skin.V.max(axis=0)
    centers = rng.uniform(lo, hi, size=(400, 3))
    cells = rng.integers(0, 400, size=6000)
    Q = centers[cells] + rng.normal(scale=0.15, size=(6000, 3))  # near and far from their centres
    balls = CellBalls(skin, centers)
    assert np.array_equal(balls.inside(Q, cells), skin.inside(Q))
    assert 0 < balls.exact < Q.shape[0]  # some answered by the balls, some not
    seg = rng.integers(0, 6000, size=(3000, 2))
    seg = seg[seg[:, 0] != seg[:, 1]]
    seg = seg[np.linalg.norm(Q[seg[:, 0]] - Q[seg[:, 1]], axis=1) < 0.4]
    S, which, _ = segment_samples(Q, seg, 0.02)
    sampled = np.zeros(seg.shape[0], bool)
    sampled[which[skin.inside(S)]] = True
    expected = _segments_reaching_inside(skin, Q, seg)
    assert np.array_equal(balls.segments_inside(Q, seg, cells), expected)
    assert expected.any() and not expected.all()
    assert not (sampled & ~expected).any()  # every segment a sample finds inside, and more


def _tri_cube(shift=(0.0, 0.0, 0.0)):
    m = cube()
    return m.V + np.asarray(shift), m.F


def test_closed_manifold_and_clean_embedding_checks():
    from dresser.geometry.closed import clean_embedding, closed_manifold

    V, F = _tri_cube()
    assert closed_manifold(F, 8) and clean_embedding(V, F)
    assert not closed_manifold(F[1:], 8)  # open
    flipped = F.copy()
    flipped[0] = flipped[0, ::-1]
    assert not closed_manifold(flipped, 8)  # inconsistent orientation
    assert closed_manifold(F[:, ::-1], 8) and not clean_embedding(V, F[:, ::-1])  # inward
    assert not closed_manifold(np.vstack([F, F + 8]), 16)  # two pieces
    # two cubes sharing one corner: every edge has two faces, but the shared vertex has two fans
    remap = np.concatenate([[0], np.arange(8, 15)])  # the second cube's corner 0 is the first cube's corner 6
    remap[0] = 6
    assert not closed_manifold(np.vstack([F, remap[F]]), 15)
    # a corner pushed through the opposite face: closed manifold, but the surface passes through itself
    V4 = V.copy()
    V4[6] = [-0.5, -0.5, -0.5]
    assert closed_manifold(F, 8) and not clean_embedding(V4, F)
    assert not clean_embedding(np.vstack([V[:7], V[6:7]]), F)  # corner 7 on corner 6: zero-area triangles
    V5 = V.copy()
    V5[:, 2] = 0.0
    assert not clean_embedding(V5, F)


def test_exact_sign_matches_winding_numbers(data, heavy_body):
    from dresser.geometry.surface import Surface

    head = Surface.from_mesh(io.read(data / "heads/mh_head_05_wide_fat.obj"))
    assert head.exact_sign  # MakeHuman's filled skin: closed, one piece, no self-intersection
    assert not heavy_body.exact_sign  # this body's skin passes through itself (armpits): winding numbers stay
    rng = np.random.default_rng(5)
    tri = rng.integers(0, head.F.shape[0], 40000)
    b = rng.dirichlet([1, 1, 1], tri.size)
    Q = np.einsum("qk,qkd->qd", b, head.V[head.F[tri]])
    Q = np.vstack([Q + rng.normal(scale=0.02, size=Q.shape), rng.uniform(head.V.min(0) - 1, head.V.max(0) + 1,
                                                                           (20000, 3))])
    sd = head.signed_distance(Q)
    w = head.winding(Q)
    away = np.abs(sd) > 1e-9
    assert np.array_equal((sd < 0)[away], (w >= 0.5)[away])
    assert np.allclose(np.abs(sd), head.distance(Q, filled=True))
    assert np.array_equal(head.inside(Q), sd < 0)
    # the same topology over new positions keeps the combinatorial check, not the geometric one
    moved = head.with_positions(head.V * 1.1)
    assert moved.exact_sign and "manifold" in moved._trees


def test_cell_balls_with_vertex_balls_and_remembered_points(data):
    from dresser.geometry.surface import Surface
    from dresser.geometry.tracking import CellBalls

    skin = Surface.from_mesh(io.read(data / "heads/mh_head_00_base.obj"))
    rng = np.random.default_rng(4)
    lo, hi = skin.V.min(axis=0), skin.V.max(axis=0)
    X = rng.uniform(lo, hi, size=(600, 3))
    T = np.stack([rng.permutation(600)[:4] for _ in range(300)])
    cells = rng.integers(0, 300, size=8000)
    Q = X[T[cells]].mean(axis=1) + rng.normal(scale=0.1, size=(8000, 3))
    balls = CellBalls(skin, X[T].mean(axis=1), X, T)
    balls.remember(Q.shape[0])
    idx = np.arange(Q.shape[0])
    assert np.array_equal(balls.inside(Q, cells, points=idx), skin.inside(Q))
    seg = rng.integers(0, 8000, size=(4000, 2))
    seg = seg[(seg[:, 0] != seg[:, 1]) & (np.linalg.norm(Q[seg[:, 0]] - Q[seg[:, 1]], axis=1) < 0.4)]
    expected = _segments_reaching_inside(skin, Q, seg)
    assert np.array_equal(balls.segments_inside(Q, seg, cells), expected)
    # moved points are forgotten and answered afresh
    Q2 = Q.copy()
    Q2[::3] += rng.normal(scale=0.1, size=Q2[::3].shape)
    balls.forget(idx[::3])
    expected2 = _segments_reaching_inside(skin, Q2, seg)
    assert np.array_equal(balls.segments_inside(Q2, seg, cells), expected2)


def test_a_segment_that_only_touches_the_skin_at_an_end_does_not_reach_inside(data):
    """A root on the scalp (an end exactly on a skin vertex, where several triangles meet) with its segment leaving
    outward does not reach inside; leaving inward it does; a chord that clips the skin between two outside ends
    does."""
    from dresser.geometry.surface import Surface
    from dresser.geometry.tracking import CellBalls

    skin = Surface.from_mesh(io.read(data / "heads/mh_head_00_base.obj"))
    N = igl.per_vertex_normals(skin.Vc, skin.Fc)
    top = int(np.argmax(skin.Vc[:, 1]))  # the crown: a vertex of several triangles
    a, n = skin.Vc[top], N[top]
    # a chord under the crown: both ends just outside, its middle through the skin
    side = np.cross(n, [1.0, 0.0, 0.0])
    side /= np.linalg.norm(side)
    ends = skin.closest(np.stack([a + 0.3 * side, a - 0.3 * side]))[2] + 0.005 * n
    Q = np.vstack([a, a + 0.1 * n, a - 0.1 * n, ends])
    assert not skin.inside(Q[[1, 3, 4]]).any() and skin.inside(Q[[2]]).all()
    cells = np.zeros(Q.shape[0], np.int64)
    balls = CellBalls(skin, skin.Vc[top][None] + 0.2 * n, skin.Vc[:4], np.array([[0, 1, 2, 3]]))
    seg = np.array([[0, 1], [0, 2], [3, 4]])
    assert balls.segments_inside(Q, seg, cells).tolist() == [False, True, True]


def test_strand_structure_answers_as_its_segments():
    """Strands derive their pieces and segments from the curve offsets on first use; the segment questions the
    hair pipeline asks without building them give what the segments give (single-point strands included)."""
    from dresser import Curves
    from dresser.geometry.pieces import PieceStructure, StrandStructure

    rng = np.random.default_rng(7)
    counts = rng.integers(1, 9, 500)
    counts[:3] = 1  # single-point strands at the start, between others and at the end
    counts[250] = counts[-1] = 1
    curves = Curves(rng.random((int(counts.sum()), 3)), counts)
    s = PieceStructure.of(curves)
    assert isinstance(s, StrandStructure) and "segments" not in s.__dict__
    j = rng.permutation(curves.segments().shape[0])[:300]
    pairs = s.segment_pairs(j)  # before the segments exist
    both, either = rng.random(curves.n_points) < 0.8, rng.random(curves.n_points) < 0.3
    where = s.segments_where(both, either)
    assert "segments" not in s.__dict__
    assert np.array_equal(s.segments, curves.segments())
    assert np.array_equal(s.piece, curves.curve_of_point)
    assert np.array_equal(s.roots, curves.offsets[:-1])
    assert np.array_equal(pairs, s.segments[j])
    e = s.segments
    assert where.size and np.array_equal(where, np.flatnonzero(both[e[:, 0]] & both[e[:, 1]] &
                                                               (either[e[:, 0]] | either[e[:, 1]])))
    assert s.segments_where(both[:1], either[:1]).size == 0


def test_box_is_the_exact_min_and_max_by_blocks():
    """bounds.box reduces (n / w, 3 w) blocks first: the same values as a plain min / max for every size around the
    block width (remainders, fewer points than a block), float32, a strided array, and NaN / inf propagated (the
    .hair reader's one-pass finiteness check relies on that)."""
    from dresser.kernels import bounds

    rng = np.random.default_rng(7)
    w = bounds._WIDE
    for n in (1, 2, w - 1, w, w + 1, 3 * w + 5, 20 * w):
        for dtype in (np.float64, np.float32):
            P = (rng.standard_normal((n, 3)) * 100).astype(dtype)
            P[-1] = (1e6, -1e6, 5e5)  # the extremes in the last point: the remainder after the blocks
            P[n // 2, 2] = -1e6
            lo, hi = bounds.box(P)
            assert lo.dtype == dtype and np.array_equal(lo, P.min(axis=0)) and np.array_equal(hi, P.max(axis=0))
    P = rng.standard_normal((10 * w + 3, 6))
    lo, hi = bounds.box(P[:, ::2])  # not C-contiguous
    assert np.array_equal(lo, P[:, ::2].min(axis=0)) and np.array_equal(hi, P[:, ::2].max(axis=0))
    for bad in (np.nan, np.inf, -np.inf):
        Q = rng.standard_normal((10 * w + 3, 3))
        Q[7 * w + 1, 1] = bad
        lo, hi = bounds.box(Q)
        assert not (np.isfinite(lo).all() and np.isfinite(hi).all())
        assert np.isfinite(lo[[0, 2]]).all() and np.isfinite(hi[[0, 2]]).all()


def test_find_sorted_positions_and_hits():
    from dresser.geometry.lookup import find_sorted

    keys = np.array([2, 5, 5, 9, 14])
    pos, found = find_sorted(keys, np.array([5, 0, 14, 15, 9, 3]))
    assert found.tolist() == [True, False, True, False, True, False]
    assert (keys[pos[found]] == np.array([5, 14, 9])).all() and ((0 <= pos) & (pos < keys.size)).all()
    pos, found = find_sorted(np.zeros(0, np.int64), np.array([1, 2]))
    assert pos.tolist() == [0, 0] and not found.any()
