"""Tier 1: the cage solver on hand-made geometry."""

import numpy as np
import pytest

from dresser.cage import build_cage, embed, mean_ratio, tet_volumes
from dresser.deform import ArapSolver, polar_rotations
from dresser.geometry.rigid_fit import similarity_fit


def rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


def test_polar_rotations_are_proper_and_exact_on_rotations():
    rng = np.random.default_rng(0)
    R0 = np.stack([rotation(rng.normal(size=3), rng.uniform(0, np.pi)) for _ in range(50)])
    S = np.einsum("mij,mkj->mik", A := rng.normal(size=(50, 3, 3)), A) + 0.1 * np.eye(3)
    R = polar_rotations(R0 @ S)
    assert np.allclose(R, R0, atol=1e-9)
    F = rng.normal(size=(200, 3, 3))  # includes reflections: still proper rotations
    R = polar_rotations(F)
    assert np.allclose(np.linalg.det(R), 1.0) and np.allclose(R @ R.transpose(0, 2, 1), np.eye(3), atol=1e-12)


def test_polar_rotations_over_several_blocks_match_the_svd():
    """More matrices than one block of the iteration, inverted ones among them (those go through the SVD)."""
    rng = np.random.default_rng(1)
    F = np.eye(3) * rng.uniform(0.5, 2.0, size=(20000, 1, 1)) + 0.4 * rng.normal(size=(20000, 3, 3))
    U, _, Vt = np.linalg.svd(F)
    D = np.ones((F.shape[0], 3))
    D[:, 2] = np.sign(np.linalg.det(U @ Vt))
    expected = (U * D[:, None, :]) @ Vt
    assert (np.linalg.det(F) < 0).sum() > 10
    assert np.abs(polar_rotations(F) - expected).max() < 1e-8


def test_single_tet_follows_a_rigid_motion():
    X0 = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1], [0.3, 0.3, 0.3]])
    T = np.array([[0, 1, 2, 4], [0, 1, 4, 3], [0, 4, 2, 3], [4, 1, 2, 3]])
    vol = tet_volumes(X0, T)
    T[vol < 0] = T[vol < 0][:, [0, 2, 1, 3]]
    solver = ArapSolver.build(X0, T, [0, 1, 2, 3])
    Q = rotation([1, 2, 3], 0.7)
    X, info = solver.solve(2.0 * X0[:4] @ Q.T + [1, 2, 3])
    assert np.allclose(X, 2.0 * X0 @ Q.T + [1, 2, 3], atol=1e-12)
    assert info["inverted_tets"] == 0 and info["final_energy"] < 1e-20


def test_similarity_fit_recovers_scale_rotation_translation():
    rng = np.random.default_rng(3)
    A = rng.normal(size=(40, 3))
    Q = rotation([0, 1, 1], -1.1)
    s, Q2, t = similarity_fit(A, 0.37 * A @ Q.T + [5, -1, 2])
    assert np.isclose(s, 0.37) and np.allclose(Q2, Q) and np.allclose(t, [5, -1, 2])


@pytest.fixture(scope="module")
def ball_cage():
    rng = np.random.default_rng(7)
    d = rng.normal(size=(400, 3))
    head = d / np.linalg.norm(d, axis=1, keepdims=True)  # points on a unit sphere play the head
    hair = rng.uniform(-1.4, 1.4, size=(300, 3))
    return head, hair, build_cage(head, hair, 0.2, levels=2)


def test_cage_contains_every_point_and_reports_quality(ball_cage):
    head, hair, cage = ball_cage
    assert np.allclose(cage.X[: cage.n_head][cage.head_vertex], head)
    assert (tet_volumes(cage.X, cage.T) > 0).all()
    assert cage.stats["min_quality"] >= 0.02 and cage.stats["min_quality"] == pytest.approx(
        mean_ratio(cage.X, cage.T).min())
    W, tets, _ = embed(cage, hair)
    assert np.allclose(W @ cage.X, hair, atol=1e-12)
    assert np.allclose(np.asarray(W.sum(axis=1)).ravel(), 1.0)


def test_batched_barycentric_transforms_match_scipy():
    from scipy.spatial import Delaunay

    from dresser.cage.build_cage import barycentric_transforms, find_simplex

    rng = np.random.default_rng(3)
    X = np.vstack([rng.uniform(-1, 1, (300, 3)), [[0, 0, 0], [1e-9, 0, 0], [0, 1e-9, 0], [0, 0, 1e-9]]])
    ref = Delaunay(X).transform
    ours = barycentric_transforms(X, Delaunay(X).simplices)
    assert np.array_equal(np.isnan(ours), np.isnan(ref))
    ok = ~np.isnan(ref).any(axis=(1, 2))
    scale = np.abs(ref[ok]).max(axis=(1, 2))[:, None, None]  # per tet: the tiny ones have huge inverses
    rel = (np.abs(ours[ok] - ref[ok]) / scale).max(axis=(1, 2))
    assert np.median(rel) < 1e-14 and rel.max() < 1e-6  # both lose ~cond * eps on the slivers at the tiny tet
    # the located simplices (over the fixed threaded chunks) hold their points
    tri = Delaunay(X)
    Q = rng.uniform(-0.5, 0.5, (300000, 3))
    s = find_simplex(tri, Q)
    assert (s >= 0).all()
    b = np.einsum("qij,qj->qi", tri.transform[s, :3], Q - tri.transform[s, 3])
    assert (b >= -1e-9).all() and (b.sum(axis=1) <= 1 + 1e-9).all()


def test_cage_arap_reproduces_similarities_and_smooth_deformations_stay_valid(ball_cage):
    head, hair, cage = ball_cage
    solver = ArapSolver.build(cage.X, cage.T, np.arange(cage.n_head))
    W, _, _ = embed(cage, hair)
    Q = rotation([1, -1, 0.5], 2.0)
    target = 1.7 * head @ Q.T + [0.5, 0, -3]
    X, info = solver.solve(_head_targets(cage, target))
    assert np.allclose(W @ X, 1.7 * hair @ Q.T + [0.5, 0, -3], rtol=0, atol=1e-9)
    assert info["scale"] == pytest.approx(1.7)
    bulge = head * (1 + 0.1 * head[:, 1:2] ** 2)
    X, info = solver.solve(_head_targets(cage, bulge), iterations=30)
    assert info["inverted_tets"] == 0
    lap, linfo = solver.solve(_head_targets(cage, bulge), energy="laplacian")
    assert linfo["iterations"] == 0 and info["final_energy"] <= linfo["final_energy"]


def _head_targets(cage, V):
    Xc = np.zeros((cage.n_head, 3))
    np.add.at(Xc, cage.head_vertex, V)
    return Xc / np.bincount(cage.head_vertex, minlength=cage.n_head)[:, None]
