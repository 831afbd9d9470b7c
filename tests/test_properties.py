"""Property tests: random valid meshes, grooms and skeletons round-trip exactly through every format that can hold
them (what a writer does not report lost must come back bit for bit), and writing twice gives the same bytes."""

import filecmp

import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis", reason="hypothesis is in the test extra: pip install -e '.[test]'")
from hypothesis import HealthCheck, given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from conftest import curves_differences, mesh_differences  # noqa: E402
from dresser import Curves, Mesh, Skeleton, io  # noqa: E402
from dresser.model import FaceSet  # noqa: E402

try:
    import pxr  # noqa: F401

    HAVE_USD = True
except ImportError:
    HAVE_USD = False

SETTINGS = settings(max_examples=25, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

# float32 values (USD, .hair and binary TressFX store float32), of sizes assets have, negative zero excluded (a
# text format may write it as 0)
coordinate = st.floats(min_value=-1e4, max_value=1e4, allow_nan=False, width=32, allow_subnormal=False).map(
    lambda x: x + 0.0)


@st.composite
def meshes(draw):
    n = draw(st.integers(3, 30))
    V = np.array(draw(st.lists(st.tuples(coordinate, coordinate, coordinate), min_size=n, max_size=n)), float)
    if np.ptp(V, axis=0).max() == 0.0:  # every point in one spot: refused by every reader, on purpose
        V[1, 0] += 1.0
    V = V.astype(np.float32).astype(np.float64)
    m = draw(st.integers(1, 20))
    sizes = np.array(draw(st.lists(st.integers(3, 5), min_size=m, max_size=m)), np.int64)
    fv = np.array(draw(st.lists(st.integers(0, n - 1), min_size=int(sizes.sum()), max_size=int(sizes.sum()))),
                  np.int64)
    kw = {}
    if draw(st.booleans()):  # per-corner UVs
        c = fv.size
        kw["uv"] = np.array(draw(st.lists(st.tuples(coordinate, coordinate), min_size=c, max_size=c)), float)
        kw["face_uv"] = np.arange(c)
    if draw(st.booleans()):  # groups, every face in one
        k = draw(st.integers(1, 3))
        kw["face_sets"] = {"group": FaceSet(tuple(f"part{i}" for i in range(k)),
                                            np.array(draw(st.lists(st.integers(0, k - 1), min_size=m, max_size=m))))}
    return Mesh(V, fv, sizes, **kw)


@st.composite
def grooms(draw, equal=False):
    s = draw(st.integers(1, 8))
    if equal:
        counts = [draw(st.integers(2, 10))] * s
    else:
        counts = draw(st.lists(st.integers(2, 10), min_size=s, max_size=s))
    k = int(sum(counts))
    P = np.array(draw(st.lists(st.tuples(coordinate, coordinate, coordinate), min_size=k, max_size=k)), float)
    if np.ptp(P, axis=0).max() == 0.0:
        P[1, 0] += 1.0
    P = P.astype(np.float32).astype(np.float64)
    return Curves(P, np.array(counts))


@st.composite
def skeletons(draw):
    b = draw(st.integers(1, 12))
    parents = [-1] + [draw(st.integers(-1, i - 1)) for i in range(1, b)]
    pts = st.lists(st.tuples(coordinate, coordinate, coordinate), min_size=b, max_size=b)
    heads, tails = np.array(draw(pts), float), np.array(draw(pts), float)
    if np.ptp(heads, axis=0).max() == 0.0 and b > 1:
        heads[1, 0] += 1.0
    names = [f"bone{i}.{draw(st.sampled_from('LRC'))}" for i in range(b)]
    return Skeleton(names, parents, heads, tails)


MESH_FORMATS = [(".obj", {}), (".ply", {"ascii": True}), (".ply", {"ascii": False}),
                (".ply", {"ascii": False, "big_endian": True})]
if HAVE_USD:
    MESH_FORMATS += [(".usda", {}), (".usdc", {})]
CURVE_FORMATS = [(".obj", {}), (".tfx", {"ascii": True}), (".hair", {})]
if HAVE_USD:
    CURVE_FORMATS += [(".usda", {}), (".usdc", {})]


def _trip(tmp_path, obj, ext, options, n=[0]):
    n[0] += 1  # a new name every example: USD keeps layers by identifier
    a, b = tmp_path / f"a{n[0]}{ext}", tmp_path / f"b{n[0]}{ext}"
    lost = io.write(a, obj, **options)
    back = io.read(a)
    io.write(b, back, **options)
    assert filecmp.cmp(a, b, shallow=False), f"{ext}: writing what was read gave other bytes"
    return lost, back


@pytest.mark.parametrize("ext, options", MESH_FORMATS, ids=lambda x: str(x))
@SETTINGS
@given(mesh=meshes())
def test_random_meshes_round_trip_exactly(tmp_path, ext, options, mesh):
    lost, back = _trip(tmp_path, mesh, ext, options)
    assert lost == []
    assert mesh_differences(mesh, back) == []


@pytest.mark.parametrize("ext, options", CURVE_FORMATS, ids=lambda x: str(x))
@SETTINGS
@given(groom=grooms())
def test_random_grooms_round_trip_exactly(tmp_path, ext, options, groom):
    lost, back = _trip(tmp_path, groom, ext, options)
    assert lost == []
    assert curves_differences(groom, back, attributes=False) == []


@SETTINGS
@given(groom=grooms(equal=True))
def test_random_grooms_round_trip_through_binary_tressfx(tmp_path, groom):
    lost, back = _trip(tmp_path, groom, ".tfx", {"ascii": False})
    assert lost == []
    assert curves_differences(groom, back, attributes=False) == []


@SETTINGS
@given(skel=skeletons())
def test_random_skeletons_round_trip_exactly(tmp_path, skel):
    lost, back = _trip(tmp_path, skel, ".json", {})
    assert lost == []
    assert back.names == skel.names
    assert np.array_equal(back.parents, skel.parents)
    assert np.array_equal(back.heads, skel.heads) and np.array_equal(back.tails, skel.tails)


labels = st.text(st.characters(blacklist_categories=("Cs",)), min_size=0, max_size=10)


@pytest.mark.parametrize("ext, options", MESH_FORMATS, ids=lambda x: str(x))
@SETTINGS
@given(names=st.lists(labels | st.sampled_from(["", "#", "a\x00b", "g x", " x", "a\nv 1 2 3", "\u2028", "x\\"]), min_size=1,
                      max_size=4, unique=True))
def test_any_group_label_comes_back_or_is_reported(tmp_path, ext, options, names):
    """Labels of any text (other scripts, line breaks, spaces, empty): kept exactly, or the loss is reported, and
    never anything else read back (a line break in an OBJ label must not become a statement of its own)."""
    m = len(names)
    mesh = Mesh.from_triangles(np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1.0]]), [[0, 1, 2], [0, 1, 3]] * m,
                               face_sets={"group": FaceSet(tuple(names), np.repeat(np.arange(m), 2))})
    path = tmp_path / f"labels{len(list(tmp_path.iterdir()))}{ext}"
    lost = io.write(path, mesh, **options)
    back = io.read(path)
    assert back.n_vertices == 4 and back.n_faces == 2 * m
    got = back.face_sets.get("group")
    same = got is not None and mesh_differences(mesh, back) == []
    assert same or any("label" in item for item in lost), (names, got, lost)
