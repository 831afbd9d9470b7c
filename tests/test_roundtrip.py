"""Tier 2: every format round-trips real data (read -> write -> read) keeping order, faces, groups, attributes."""

import filecmp

import numpy as np
import pytest

from dresser import Curves, Mesh, UnsupportedError, io
from conftest import GROOMS, MESHES, curves_differences, mesh_differences

F32 = 1e-6  # relative tolerance for float32 formats (USD points, .hair, binary TressFX)

MESH_WRITERS = [
    (".obj", {}, 0.0),
    (".ply", {"ascii": True}, 0.0),
    (".ply", {"ascii": False}, 0.0),
    (".ply", {"ascii": False, "big_endian": True}, 0.0),
    (".usda", {}, F32),
    (".usdc", {}, F32),
    (".usd", {}, F32),
]


@pytest.mark.parametrize("name", MESHES)
@pytest.mark.parametrize("ext, options, rtol", MESH_WRITERS, ids=lambda x: str(x))
def test_mesh_round_trip(data, tmp_path, name, ext, options, rtol):
    src = io.read(data / name)
    out = tmp_path / f"a{ext}"
    lost = io.write(out, src, **options)
    back = io.read(out)
    expected_loss = set()
    if ext == ".ply" and src.face_normals is not None:
        expected_loss.add("normals")  # PLY holds one normal per vertex; head_max4 has per-corner normals
    assert set(mesh_differences(src, back, rtol)) == expected_loss
    if expected_loss:
        assert any("normals" in item for item in lost)
    if rtol:
        assert any("float32" in item for item in lost)
        # a second trip through the same float32 format is exact and byte-identical
        out2 = tmp_path / f"b{ext}"
        io.write(out2, back, **options)
        assert mesh_differences(back, io.read(out2)) == []
        assert filecmp.cmp(out, out2, shallow=False)
    else:
        assert lost == [] or expected_loss
        out2 = tmp_path / f"b{ext}"
        io.write(out2, back, **options)
        assert filecmp.cmp(out, out2, shallow=False), "re-writing what was read must give the same bytes"


def test_obj_keeps_groups_materials_smoothing_uv_normals(data, tmp_path):
    m = io.read(data / "hair/tressfx_head_max4/head_max4.obj")
    assert m.n_vertices == 9693 and m.n_faces == 18574
    assert "Head_head" in m.face_sets["group"].names
    assert len(m.face_sets["group"].names) == 14 and len(m.face_sets["material"].names) == 4
    assert m.uv.shape == (10117, 2) and m.normals.shape == (9879, 3)
    assert m.metadata["mtllib"] == ("head_max4.mtl",)
    io.write(tmp_path / "h.obj", m)
    text = (tmp_path / "h.obj").read_text()
    assert "g Head_head" in text and "usemtl blinn3SG" in text and "f 1/1/1 2/2/2 3/3/3" in text


def test_writing_is_deterministic(data, tmp_path):
    m = io.read(data / "hair/tressfx_head_max4/head_max4.obj")
    c = io.read(data / GROOMS[2])
    for ext in (".obj", ".ply", ".usda", ".usdc"):
        io.write(tmp_path / f"1{ext}", m)
        io.write(tmp_path / f"2{ext}", m)
        assert filecmp.cmp(tmp_path / f"1{ext}", tmp_path / f"2{ext}", shallow=False), ext
    for ext in (".tfx", ".hair", ".obj", ".usda", ".usdc"):
        io.write(tmp_path / f"c1{ext}", c)
        io.write(tmp_path / f"c2{ext}", c)
        assert filecmp.cmp(tmp_path / f"c1{ext}", tmp_path / f"c2{ext}", shallow=False), ext


CURVE_WRITERS = [
    (".tfx", {"ascii": True}, 0.0),
    (".tfx", {"ascii": False}, F32),
    (".hair", {}, F32),
    (".obj", {}, 0.0),
    (".usda", {}, F32),
    (".usdc", {}, F32),
]


@pytest.mark.parametrize("name", GROOMS)
@pytest.mark.parametrize("ext, options, rtol", CURVE_WRITERS, ids=lambda x: str(x))
def test_groom_round_trip(data, tmp_path, name, ext, options, rtol):
    src = io.read(data / name)
    assert src.counts.min() == src.counts.max() == 16
    out = tmp_path / f"a{ext}"
    lost = io.write(out, src, **options)
    back = io.read(out)
    holds_uv = ext != ".hair"
    diffs = curves_differences(src, back, rtol, attributes=False)
    assert diffs == []
    if holds_uv:
        assert np.array_equal(back.curve_attributes["root_uv"], src.curve_attributes["root_uv"])
    else:
        assert "curve attribute 'root_uv'" in lost
    if rtol:
        assert any("float32" in item for item in lost)


def test_tressfx_ascii_rewrites_its_numbers(data, tmp_path):
    src = data / GROOMS[1]
    io.write(tmp_path / "a.tfx", io.read(src))
    ours = (tmp_path / "a.tfx").read_text().splitlines()
    theirs = src.read_text().splitlines()
    assert ours == theirs  # header, "texcoord 0.000000 000000" quirk and every coordinate as written


@pytest.mark.parametrize("via", [".tfx", ".obj", ".usda", ".usdc"])
def test_hair_and_tressfx_convert_into_each_other_without_loss(data, tmp_path, via):
    """.hair -> X -> .hair is byte-identical; TressFX -> .hair -> TressFX keeps every value to float32."""
    groom = io.read(data / GROOMS[0])
    io.write(tmp_path / "a.hair", groom)
    h = io.read(tmp_path / "a.hair")
    io.write(tmp_path / f"b{via}", h)
    io.write(tmp_path / "c.hair", io.read(tmp_path / f"b{via}"))
    assert filecmp.cmp(tmp_path / "a.hair", tmp_path / "c.hair", shallow=False)
    io.write(tmp_path / "d.tfx", h, ascii=True)
    t = io.read(tmp_path / "d.tfx")
    assert np.array_equal(t.P, groom.P.astype(np.float32).astype(np.float64))
    assert np.array_equal(t.counts, groom.counts)
    # binary TressFX 4 and .hair are both float32: converting between them is exact
    io.write(tmp_path / "e.tfx", h, ascii=False)
    io.write(tmp_path / "f.hair", io.read(tmp_path / "e.tfx"))
    assert np.array_equal(io.read(tmp_path / "f.hair").P, h.P)


def test_binary_tressfx_keeps_its_arrays(tmp_path):
    rng = np.random.default_rng(0)
    P = rng.normal(size=(2 * 8, 3)).astype(np.float32).astype(np.float64)
    c = Curves(P, [8, 8], point_attributes={"inv_mass": np.tile([0.0, 0, 1, 1, 1, 1, 1, 1], 2),
                                            "uv": rng.random((16, 2)).astype(np.float32).astype(float),
                                            "color": rng.random((16, 4)).astype(np.float32).astype(float)},
               curve_attributes={"root_uv": np.array([[0.25, 0.5], [0.75, 0.125]]), "thickness": [0.5, 0.25]})
    io.write(tmp_path / "g.tfx", c, ascii=False)
    raw = (tmp_path / "g.tfx").read_bytes()
    assert np.frombuffer(raw[:4], "<f4")[0] == 4.0 and np.frombuffer(raw[4:12], "<u4").tolist() == [2, 8]
    back = io.read(tmp_path / "g.tfx")
    assert curves_differences(c, back) == []


def test_unequal_strands_are_refused_by_binary_tressfx(tmp_path):
    c = Curves(np.arange(15.0).reshape(5, 3), [2, 3])
    with pytest.raises(UnsupportedError, match="same number of points"):
        io.write(tmp_path / "x.tfx", c, ascii=False)
    assert not list(tmp_path.iterdir())
    io.write(tmp_path / "x.tfx", c, ascii=True)
    assert io.read(tmp_path / "x.tfx").counts.tolist() == [2, 3]


def test_skeleton_json_round_trip_is_byte_identical(data, tmp_path):
    src = data / "bodies/neutral_default/skeleton_default.json"
    s = io.read(src)
    assert s.n_bones == 163 and s.names[0] == "breast.L" and s.parents[0] == 106
    io.write(tmp_path / "s.json", s)
    assert (tmp_path / "s.json").read_bytes() == src.read_bytes()


def _free_form_sets():
    rng = np.random.default_rng(1)
    P = rng.normal(size=(7 + 5, 3))
    knots = np.r_[[0, 0, 0, 0], [1, 2, 3], [4, 4, 4, 4], [0, 0, 0], [1.0, 2.5], [3, 3, 3]]
    yield "nurbs", Curves(P, [7, 5], kind="nurbs", degrees=[3, 2], knots=knots, weights=rng.uniform(0.5, 2, 12),
                          ranges=[[0.5, 3.5], [0, 3]])
    yield "bspline-knots", Curves(P, [7, 5], kind="bspline", degrees=[3, 2], knots=knots, ranges=[[0.5, 3.5], [0, 3]])
    yield "bezier", Curves(P[:10], [7, 3], kind="bezier", degrees=[3, 1], ranges=[[0.25, 2], [0, 1.5]])
    yield "catmull_rom", Curves(P, [7, 5], kind="catmull_rom")


@pytest.mark.parametrize("label, curves", list(_free_form_sets()), ids=lambda x: x if isinstance(x, str) else "")
def test_free_form_curves_through_obj(tmp_path, label, curves):
    lost = io.write(tmp_path / "c.obj", curves)
    back = io.read(tmp_path / "c.obj")
    assert curves_differences(curves, back) == [], lost
    assert lost == []


def test_nurbs_and_bspline_through_usd(tmp_path):
    for label, curves in _free_form_sets():
        if label in ("bezier",):
            with pytest.raises(Exception, match="cubic"):
                io.write(tmp_path / "c.usda", curves)
            continue
        P32 = curves.P.astype(np.float32).astype(np.float64)
        curves = curves.with_points(P32)
        io.write(tmp_path / "c.usda", curves)
        back = io.read(tmp_path / "c.usda")
        diffs = curves_differences(curves, back)
        if label == "catmull_rom":
            assert back.kind == "catmull_rom"
        assert diffs == [], label


def test_usd_basis_curves_keep_widths_and_primvars(tmp_path):
    rng = np.random.default_rng(2)
    P = rng.normal(size=(10, 3)).astype(np.float32).astype(float)
    c = Curves(P, [4, 6], point_attributes={"width": np.linspace(0.1, 0.01, 10).astype(np.float32).astype(float),
                                            "color": rng.random((10, 3))},
               curve_attributes={"id": np.array([11, 12]), "group": np.array(["fringe", "back"]),
                                 "guide": np.array([True, False]), "root_uv": rng.random((2, 2))})
    for ext in (".usda", ".usdc"):
        # the types DCCs read (float32 with their roles): float64 colours and UVs lose precision, and say so
        assert sorted(io.write(tmp_path / f"w{ext}", c)) == [
            "float64 precision of curve attribute 'root_uv' (USD texCoord2f[] is float32)",
            "float64 precision of point attribute 'color' (USD color3f[] is float32)"]
        back = io.read(tmp_path / f"w{ext}")
        assert curves_differences(c, back, rtol=1e-7) == []
        # float32 data goes through exactly, and writing what was read gives the same
        c32 = Curves(P, [4, 6], point_attributes={**c.point_attributes,
                                                  "color": c.point_attributes["color"].astype(np.float32)},
                     curve_attributes={**c.curve_attributes, "root_uv": c.curve_attributes["root_uv"].astype(np.float32)})
        assert io.write(tmp_path / f"x{ext}", c32) == []
        assert curves_differences(c32, io.read(tmp_path / f"x{ext}")) == []
    text = (tmp_path / "w.usda").read_text()
    assert 'uniform token type = "linear"' in text and "widths" in text and 'interpolation = "uniform"' in text
    assert "texCoord2f[] primvars:surface_uv_coordinate" in text and "color3f[] primvars:color" in text
    assert "int[] primvars:id" in text and "float[] widths" in text
    lost = io.write(tmp_path / "w.obj", c)
    assert "point attribute 'width'" in lost and "curve attribute 'id'" in lost
    assert io.read(tmp_path / "w.obj").curve_attributes["group"].tolist() == ["fringe", "back"]


def test_ply_keeps_extra_properties_types_and_elements(tmp_path):
    text = """ply
format ascii 1.0
comment made by hand
element vertex 4
property float x
property float y
property float z
property uchar red
property uchar green
property uchar blue
property float quality
element face 2
property list uchar int vertex_indices
property int material_index
element edge 1
property int vertex1
property int vertex2
end_header
0 0 0 255 0 0 0.5
1 0 0 0 255 0 0.25
1 1 0 0 0 255 1
0 1 0 10 20 30 0
3 0 1 2 7
3 0 2 3 8
0 2
"""
    src = tmp_path / "hand.ply"
    src.write_text(text)
    m = io.read(src)
    assert m.vertex_attributes["red"].dtype == np.uint8 and m.vertex_attributes["quality"].dtype == np.float32
    assert m.face_attributes["material_index"].tolist() == [7, 8]
    assert m.metadata["comments"] == ("made by hand",)
    for opts in ({"ascii": True}, {"ascii": False}, {"ascii": False, "big_endian": True}):
        io.write(tmp_path / "out.ply", m, **opts)
        back = io.read(tmp_path / "out.ply")
        assert mesh_differences(m, back) == []
        assert back.metadata["ply_elements"][0]["name"] == "edge"
        assert back.vertex_attributes["red"].dtype == np.uint8
    io.write(tmp_path / "a.ply", m, ascii=True)
    assert (tmp_path / "a.ply").read_text() == text


def test_ply_mixed_polygons_and_groups_through_ply(data, tmp_path):
    m = io.read(data / "hair/tressfx_head_max4/head_max4.obj")
    quads = Mesh(m.V[:6], [0, 1, 2, 3, 2, 3, 4, 1, 4, 5], [4, 3, 3], uv=m.uv[:10],
                 face_uv=np.arange(10), face_sets={"group": (("left", "right"), [0, 1, -1])})
    for opts in ({"ascii": True}, {"ascii": False}):
        io.write(tmp_path / "q.ply", quads, **opts)
        back = io.read(tmp_path / "q.ply")
        assert mesh_differences(quads, back) == []
        io.write(tmp_path / "q.obj", back)
        assert mesh_differences(quads, io.read(tmp_path / "q.obj")) == []


def test_ict_quads_kept_or_triangulated(data, tmp_path):
    """The ICT head arrives triangulated; a quad version of a mesh survives every mesh format as quads."""
    m = io.read(data / "bodies/neutral_default/body_skin.obj")
    assert (m.face_sizes == 4).all() and m.F.shape == (2 * m.n_faces, 3)
    for ext in (".obj", ".ply", ".usdc"):
        io.write(tmp_path / f"q{ext}", m)
        assert (io.read(tmp_path / f"q{ext}").face_sizes == 4).all()
    t = io.read(data / "heads/ict_head_00_neutral.obj")
    assert t.is_triangle_mesh and t.n_vertices == 11248 and t.n_faces == 22288


def test_usd_face_sets_and_per_corner_uv(data, tmp_path):
    m = io.read(data / "hair/tressfx_head_max4/head_max4.obj")
    io.write(tmp_path / "h.usda", m)
    text = (tmp_path / "h.usda").read_text()
    assert 'uniform token familyName = "materialBind"' in text and "Head_head" in text
    back = io.read(tmp_path / "h.usda")
    assert back.face_sets["group"].names == m.face_sets["group"].names
    assert back.face_uv is not None and np.array_equal(back.face_uv, m.face_uv)


def test_obj_with_faces_and_curves_takes_the_kind_asked_or_preferred(tmp_path):
    path = tmp_path / "both.obj"
    path.write_text("v 0 0 0\nv 1 0 0\nv 0 1 0\nv 0 0 1\nf 1 2 3\nl 1 4\n")
    assert io.read(path, prefer="curves").n_curves == 1 and io.read(path, prefer="mesh").n_faces == 1
    assert io.read(path, kind="mesh", prefer="curves").n_faces == 1  # kind wins
    from dresser import FormatError

    with pytest.raises(FormatError, match="say which with --kind mesh or --kind curves"):
        io.read(path)
