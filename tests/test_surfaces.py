"""Garments clean as surfaces (issue 13): the exact crossing tests, the contacts, the constrained solve, rigid parts,
on analytic shapes where the right answer is known."""

import numpy as np
import pytest

from crossings import body_garment_crossings, self_crossings
from dresser.geometry.intersections import CrossingTracker, mesh_crossings, segment_crosses_triangle
from dresser.model import Mesh
from dresser.model.skeleton import Skeleton


def test_segment_crossing_is_strict_and_coplanar_never_counts():
    P = np.array([[[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]] * 4)
    p = np.array([[0.2, 0.2, -1], [0.2, 0.2, 0.0], [-0.5, 0.2, 0], [2, 2, -1]])
    q = np.array([[0.2, 0.2, 1], [0.2, 0.2, 1.0], [1.5, 0.2, 0], [2, 2, 1]])
    hit, t = segment_crosses_triangle(p, q, P)
    # through; touching the plane with an end; lying in the plane; beside the triangle
    assert hit.tolist() == [True, False, False, False]
    assert t[0] == pytest.approx(0.5)


def test_mesh_crossings_two_meshes_both_ways_and_self():
    A = (np.array([[0.0, 0, 0], [2, 0, 0], [0, 2, 0]]), np.array([[0, 1, 2]]))
    # a triangle standing through A's interior: its two slanted edges pass through A
    B = (np.array([[0.5, 0.5, -1], [0.5, 0.5, 1], [0.6, 0.3, 1]]), np.array([[0, 1, 2]]))
    cr = mesh_crossings(*A, *B)
    assert cr.b_tri.size == 0 and cr.a_tri.size == 2  # B's edges through A; A's edges miss B
    # one mesh: the two triangles as one mesh cross each other; sharing an edge never counts
    V = np.vstack([A[0], B[0]])
    F = np.array([[0, 1, 2], [3, 4, 5]])
    assert mesh_crossings(V, F).count == 2
    strip = Mesh.from_triangles(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]]), [[0, 1, 2], [1, 3, 2]])
    assert mesh_crossings(strip.V, strip.F).count == 0


def _grid(n, m, size=1.0):
    x, y = np.meshgrid(np.linspace(0, size, n), np.linspace(0, size, m), indexing="ij")
    V = np.stack([x.ravel(), y.ravel(), np.zeros(n * m)], axis=1)
    idx = np.arange(n * m).reshape(n, m)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    return V, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


def test_crossing_tracker_equals_a_full_check_after_moves():
    rng = np.random.default_rng(3)
    V, F = _grid(12, 12)
    V2, F2 = _grid(9, 9)
    V2 = V2 + [0.05, 0.05, 0.02]
    V = np.vstack([V, V2])
    F = np.vstack([F, F2 + 144])
    body = _grid(15, 15)
    tr_self = CrossingTracker(F, V)
    tr_body = CrossingTracker(F, V, A=body)
    for _ in range(4):
        idx = rng.choice(V.shape[0], 30, replace=False)
        V = V.copy()
        V[idx, 2] += rng.normal(scale=0.08, size=30)
        full_self, full_body = mesh_crossings(V, F), mesh_crossings(*body, V, F)
        got_self, got_body = tr_self.update(V), tr_body.update(V)
        key = lambda c: sorted(map(tuple, np.c_[np.sort(c.pairs()[0], axis=1), c.pairs()[1]].tolist()))
        assert key(got_self) == key(full_self) and got_self.count > 0
        assert (got_body.b_tri.size, got_body.a_tri.size) == (full_body.b_tri.size, full_body.a_tri.size)
        assert got_body.count > 0


def _capsule(n_around=48, n_along=40, radius=1.0, length=4.0, bump=0.0, bump_width=0.25):
    """A closed, outward, finely meshed body: a cylinder of ``radius`` with hemispherical caps, along y; ``bump``
    raises a narrow Gaussian bulge on its +z side at mid height."""
    rows = []
    ys = np.linspace(-length / 2, length / 2, n_along)
    th = np.linspace(0, 2 * np.pi, n_around, endpoint=False)
    for y in ys:
        d = np.sqrt(((th - np.pi / 2) * radius) ** 2 + y ** 2)
        r = radius + bump * np.exp(-(d / bump_width) ** 2)
        rows.append(np.stack([r * np.cos(th), np.full_like(th, y), r * np.sin(th)], axis=1))
    V = np.concatenate(rows + [[[0, -length / 2 - radius, 0]], [[0, length / 2 + radius, 0]]])
    F = []
    for i in range(n_along - 1):
        for j in range(n_around):
            a, b = i * n_around + j, i * n_around + (j + 1) % n_around
            c, d = a + n_around, b + n_around
            F += [[a, c, b], [b, c, d]]
    bottom, top = V.shape[0] - 2, V.shape[0] - 1
    last = (n_along - 1) * n_around
    for j in range(n_around):
        F.append([bottom, j, (j + 1) % n_around])
        F.append([top, last + (j + 1) % n_around, last + j])
    return Mesh.from_triangles(V, np.array(F))


def _sleeve(n_around=8, n_along=5, radius=1.12, length=2.0):
    """A coarse open cylinder around the capsule's middle: each face spans several body edges."""
    th = np.linspace(0, 2 * np.pi, n_around, endpoint=False) + np.pi / n_around
    ys = np.linspace(-length / 2, length / 2, n_along)
    V = np.array([[radius * np.cos(t), y, radius * np.sin(t)] for y in ys for t in th])
    quads = [[i * n_around + j, i * n_around + (j + 1) % n_around, (i + 1) * n_around + (j + 1) % n_around,
              (i + 1) * n_around + j] for i in range(n_along - 1) for j in range(n_around)]
    return Mesh(V, np.array(quads).ravel(), np.full(len(quads), 4))


def _bone():
    return Skeleton(("spine",), np.array([-1]), np.array([[0.0, -1.8, 0]]), np.array([[0.0, 1.8, 0]]))


def test_a_bulge_between_garment_vertices_stays_under_the_cloth():
    """The body bulges between the vertices of a coarse sleeve: Brouet et al.'s vertex constraint alone lets the
    skin through the cloth (step 1 here); the covered body vertices keep it under, as a surface, and the sleeve
    bridges the bulge instead of folding around it."""
    from dresser.garment import bind_garment

    body, skel = _capsule(), _bone()
    sleeve = _sleeve()
    target = _capsule(bump=0.3)
    binding = bind_garment(body, skel, sleeve)
    assert binding.coverage.face.size > 0
    res = binding.apply(target, skel)
    step1_crossings = sum(body_garment_crossings(target.V, target.F, res.step1, sleeve.F))
    final = body_garment_crossings(target.V, target.F, res.garment.V, sleeve.F)
    assert step1_crossings > 0  # the test can fail: the bulge pokes through the step-1 sleeve
    assert final == (0, 0)
    assert self_crossings(res.garment.V, sleeve.F) == 0
    assert res.report["body_garment_crossings"]["final"] == 0
    # the cloth over the bulge clears it by the margin
    top = np.array([0.0, 0.0, 1.3])
    assert np.linalg.norm(res.garment.V - top, axis=1).min() < 0.5


def test_identity_body_leaves_a_clean_garment_in_place():
    from dresser.garment import bind_garment

    body, skel = _capsule(), _bone()
    sleeve = _sleeve(radius=1.25)  # every point of it farther than the margin from the body
    res = bind_garment(body, skel, sleeve).apply(body, skel)
    assert np.abs(res.garment.V - sleeve.V).max() < 1e-6  # step 1 on an identity body: 1e-6 (ray hits)


def test_a_small_part_rides_rigidly_on_its_host():
    """A button (a small closed piece) sunk half into a panel moves with the panel rigidly: its shape is kept
    exactly, and its crossings with the panel are the source's."""
    from dresser.garment.parts import find_rigid_parts

    Vp, Fp = _grid(11, 11, size=2.0)
    # a small tetrahedron-like button across the panel's plane near its centre
    Vb = np.array([[1.03, 0.97, 0.05], [1.13, 0.98, -0.03], [1.02, 1.08, -0.03], [0.96, 0.91, -0.03]])
    Fb = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]]) + Vp.shape[0]
    V = np.vstack([Vp, Vb])
    F = np.vstack([Fp, Fb])
    piece = np.r_[np.zeros(Vp.shape[0], np.int64), np.ones(4, np.int64)]
    parts = find_rigid_parts(V, F, piece, reach=0.2)
    assert parts.count == 1 and parts.vertex_mask.sum() == 4
    # the panel is rotated, translated and bent a little far from the button
    c, s = np.cos(0.4), np.sin(0.4)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    W = V @ R.T + [0.3, -0.2, 0.5]
    W[: Vp.shape[0], 2] += 0.05 * (V[: Vp.shape[0], 0] - 1.0) ** 4
    W[Vp.shape[0]:] = 0.0  # where the solve left the button does not matter
    out = parts.place(V, W, F)
    B0, B1 = V[Vp.shape[0]:], out[Vp.shape[0]:]
    d0 = np.linalg.norm(B0[:, None] - B0[None], axis=2)
    d1 = np.linalg.norm(B1[:, None] - B1[None], axis=2)
    assert np.abs(d0 - d1).max() < 1e-12
    assert np.abs(B1 - (B0 @ R.T + [0.3, -0.2, 0.5])).max() < 0.01
    assert mesh_crossings(out, F).count == mesh_crossings(V, F).count


def test_a_mirrored_triangle_gets_an_unmirrored_target(monkeypatch):
    """Brouet et al.'s local step keeps any in-plane transform, a mirror included: nothing unfolds a triangle that
    was flipped over (the free fourth vertex carries the normal). The local step's target for a mirrored triangle
    keeps its stretches, not its flip: iterations unfold it, where without that they leave it folded."""
    from dresser.garment.shape import ShapeSystem, _State

    V, F = _grid(3, 3)
    system = ShapeSystem(V, F, w_rl=0.0)
    k = V.shape[0]
    folded = V.copy()
    folded[4, :2] = [1.2, 1.2]  # the centre vertex pulled across its neighbours: triangles fold over
    folded[[0, 2, 6, 8]] = V[[0, 2, 6, 8]]
    d = np.tile([[1.0, 0, 0]], (k, 1))
    q = np.tile([[0.0, 0, 1]], (k, 1))

    def flipped_after(steps):
        st = _State(system, folded, d, q)
        for _ in range(steps):
            st.step(0.0)
        X = st.X
        area = np.cross(X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]]) @ np.array([0.0, 0, 1])
        return int((area < 0).sum()), st

    before, st = flipped_after(1)
    assert st.flipped > 0
    assert flipped_after(30)[0] == 0
    monkeypatch.setattr(_State, "_unflip", lambda self, D, T, f: 0.0)
    assert flipped_after(30)[0] > 0  # Brouet et al.'s target alone leaves the fold
