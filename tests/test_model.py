"""Tier 1: the data model on hand-made geometry."""

import dataclasses
import pickle

import numpy as np
import pytest

from dresser import Curves, FaceSet, Mesh, Skeleton, ValidationError

QUAD = np.array([[0.0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0], [2, 0, 0]])


def quad_and_triangle():
    return Mesh(QUAD, [0, 1, 2, 3, 1, 4, 2], [4, 3],
                face_sets={"group": FaceSet(("a", "b c"), [0, 1])})


def test_polygons_are_kept_and_triangulated_in_order():
    m = quad_and_triangle()
    assert [p.tolist() for p in m.polygons()] == [[0, 1, 2, 3], [1, 4, 2]]
    assert m.F.tolist() == [[0, 1, 2], [0, 2, 3], [1, 4, 2]]
    assert m.triangle_face.tolist() == [0, 0, 1]
    assert m.face_offsets.tolist() == [0, 4, 7]
    assert not m.is_triangle_mesh


def test_group_masks_match_whole_labels_and_words():
    m = quad_and_triangle()
    assert m.face_mask("a").tolist() == [True, False]
    assert m.face_mask("c").tolist() == [False, True]
    with pytest.raises(ValidationError, match="no group 'zz'.*groups: a, b c"):
        m.face_mask("zz")


def test_objects_are_immutable_and_pickle():
    m = quad_and_triangle()
    with pytest.raises(ValueError):
        m.V[0, 0] = 5.0
    with pytest.raises(dataclasses.FrozenInstanceError):
        m.V = QUAD
    with pytest.raises(TypeError):
        m.metadata["x"] = 1
    back = pickle.loads(pickle.dumps(m))
    assert np.array_equal(back.V, m.V) and back.face_sets["group"].names == ("a", "b c")


def test_the_callers_array_stays_writable():
    V = QUAD.copy()
    Mesh(V, [0, 1, 2], [3])
    V[0, 0] = 3.0  # the mesh locked its own view, not the caller's array


def test_with_points_keeps_everything_else():
    m = quad_and_triangle()
    m2 = m.with_points(QUAD + 1)
    assert np.array_equal(m2.V, QUAD + 1) and m2.face_sets["group"].names == ("a", "b c")
    with pytest.raises(ValidationError, match="shape"):
        m.with_points(QUAD[:2])


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(V=np.zeros((3, 2)), face_vertices=[0, 1, 2], face_sizes=[3]), r"shape \(n, 3\)"),
        (dict(V=QUAD, face_vertices=[0, 1, 9], face_sizes=[3]), "refers to vertex 9"),
        (dict(V=QUAD, face_vertices=[0, 1, -1], face_sizes=[3]), "refers to vertex -1"),
        (dict(V=QUAD, face_vertices=[0, 1], face_sizes=[2]), "needs at least 3"),
        (dict(V=QUAD, face_vertices=[0, 1, 2], face_sizes=[4]), "add up to 4"),
        (dict(V=np.where(QUAD == 1, np.nan, QUAD), face_vertices=[0, 1, 2], face_sizes=[3]), "non-finite"),
        (dict(V=QUAD, face_vertices=[0, 1, 2], face_sizes=[3], uv=np.zeros((2, 2))), "per-vertex uv has 2 rows"),
        (dict(V=QUAD, face_vertices=[0, 1, 2], face_sizes=[3], uv=np.zeros((2, 2)), face_uv=[0, 1, 2]),
         "refers past"),
        (dict(V=QUAD, face_vertices=[0, 1, 2], face_sizes=[3], vertex_attributes={"c": np.zeros(2)}), "rows"),
    ],
)
def test_mesh_validation(kwargs, message):
    with pytest.raises(ValidationError, match=message):
        Mesh(**kwargs)


def test_curves_offsets_roots_segments():
    P = np.arange(15, dtype=float).reshape(5, 3)
    c = Curves(P, [2, 3], curve_attributes={"id": [7, 8]})
    assert c.offsets.tolist() == [0, 2, 5]
    assert c.roots.tolist() == [P[0].tolist(), P[2].tolist()]
    assert c.segments().tolist() == [[0, 1], [2, 3], [3, 4]]
    assert c.curve_of_point.tolist() == [0, 0, 1, 1, 1]
    assert c.degrees.tolist() == [1, 1]


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(P=np.zeros((4, 3)), counts=[2, 3]), "add up to 5"),
        (dict(P=np.zeros((4, 3)), counts=[4], kind="spiral"), "kind must be one of"),
        (dict(P=np.zeros((4, 3)), counts=[4], kind="nurbs"), "need knots"),
        (dict(P=np.zeros((4, 3)), counts=[4], kind="bspline", knots=np.arange(7.0)), "need 8"),
        (dict(P=np.zeros((4, 3)), counts=[4], kind="bspline", knots=np.arange(8.0)[::-1]), "non-decreasing"),
        (dict(P=np.zeros((3, 3)), counts=[3], kind="bspline"), "at least 4 points"),
        (dict(P=np.zeros((5, 3)), counts=[5], kind="bezier"), "degree \\* segments \\+ 1"),
        (dict(P=np.zeros((4, 3)), counts=[4], kind="nurbs", knots=np.arange(8.0), weights=[1, 1, 0, 1]), "positive"),
        (dict(P=np.zeros((4, 3)), counts=[4], point_attributes={"width": np.ones(3)}), "3 rows for 4 points"),
        (dict(P=np.zeros((4, 3)), counts=[4], curve_attributes={"id": [1, 2]}), "for 1 curves"),
    ],
)
def test_curves_validation(kwargs, message):
    with pytest.raises(ValidationError, match=message):
        Curves(**kwargs)


def test_skeleton_validation():
    heads = np.zeros((3, 3))
    tails = np.ones((3, 3))
    s = Skeleton(("root", "spine", "head"), [-1, 0, 1], heads, tails)
    assert s.index("head") == 2
    with pytest.raises(ValidationError, match="parent cycle"):
        Skeleton(("a", "b", "c"), [-1, 2, 1], heads, tails)
    with pytest.raises(ValidationError, match="more than once"):
        Skeleton(("a", "a", "c"), [-1, 0, 1], heads, tails)
    with pytest.raises(ValidationError, match="parent index 5"):
        Skeleton(("a", "b", "c"), [-1, 5, 1], heads, tails)
    with pytest.raises(ValidationError, match="no bone named"):
        s.index("tail")
