"""Alembic (issue 16.1): curves and meshes read and written losslessly for what the format holds, checked through
dresser and through alembic3d directly; several objects, world transforms, Unreal's groom attributes, damaged files."""

import numpy as np
import pytest

from dresser import io
from dresser.errors import FormatError
from dresser.model import Curves, Mesh

abc3d = pytest.importorskip("alembic3d", reason="the [alembic] extra (alembic3d) is not installed")
from alembic3d import Abc, AbcGeom  # noqa: E402


def _objects(path):
    archive = Abc.IArchive(str(path))
    out, stack = {}, [archive.getTop()]
    while stack:
        o = stack.pop()
        out[o.getFullName()] = o
        stack.extend(o.getChild(i) for i in range(o.getNumChildren()))
    return archive, out


def test_a_tressfx_groom_round_trips_with_its_root_uvs_as_unreals_attribute(data, tmp_path):
    groom = io.read(data / "hair/tressfx_head_max4/hair_front_16_guide.tfx")
    path = tmp_path / "groom.abc"
    lost = io.write(path, groom)
    assert lost == ["float64 precision of positions (Alembic stores float32)"]
    back = io.read(path)
    assert back.kind == "polyline" and np.array_equal(back.counts, groom.counts)
    assert np.array_equal(back.P, groom.P.astype(np.float32).astype(np.float64))
    assert np.array_equal(back.curve_attributes["root_uv"], groom.curve_attributes["root_uv"].astype(np.float32))
    # what Unreal reads: a uniform (per-curve) float2 parameter named groom_root_uv
    archive, objs = _objects(path)
    curves = AbcGeom.ICurves(objs["/Groom/GroomShape"], Abc.WrapExistingFlag.kWrapExisting).getSchema()
    header = curves.getArbGeomParams().getPropertyHeader("groom_root_uv")
    assert str(header.getDataType()) == "float32_t[2]" and header.getMetaData().get("geoScope") == "uni"
    # and a second write of what was read is the same file content
    again = tmp_path / "again.abc"
    assert io.write(again, back) == []
    assert np.array_equal(io.read(again).P, back.P)


def test_unreals_groom_attributes_have_the_names_types_and_scopes_of_its_schema(data, tmp_path):
    """Unreal's "Alembic for Grooms" schema: groom_version_major / _minor as int16 properties of the topmost node
    (1 and 5), groom_guide, groom_id, groom_group_id as int32 and groom_root_uv float2 per curve, groom_color float3;
    checked through alembic3d itself, and read back by dresser with the same values (the version into the metadata,
    not as curve attributes), and written again the same way."""
    groom = io.read(data / "hair/tressfx_head_max4/hair_front_16_guide.tfx")
    s = groom.n_curves
    rng = np.random.default_rng(5)
    attrs = {**groom.curve_attributes, "groom_guide": (np.arange(s) % 7 == 0).astype(np.int64),
             "groom_id": np.arange(s) * 3, "groom_group_id": np.arange(s) % 2,
             "groom_color": rng.random((s, 3)).astype(np.float32)}
    path = tmp_path / "unreal.abc"
    io.write(path, Curves(groom.P.astype(np.float32).astype(np.float64), groom.counts, curve_attributes=attrs))

    def inspect(p):
        archive, objs = _objects(p)
        top = objs["/Groom"]
        user = AbcGeom.IXform(top, Abc.WrapExistingFlag.kWrapExisting).getSchema().getUserProperties()
        version = {n: (str(user.getPropertyHeader(n).getDataType()), user.getProperty(n).getValue())
                   for n in ("groom_version_major", "groom_version_minor")}
        arb = AbcGeom.ICurves(objs["/Groom/GroomShape"], Abc.WrapExistingFlag.kWrapExisting).getSchema() \
            .getArbGeomParams()
        params = {}
        for i in range(arb.getNumProperties()):
            h = arb.getPropertyHeader(i)
            params[h.getName()] = (str(h.getDataType()), h.getMetaData().get("geoScope"),
                                   np.array(memoryview(arb.getProperty(h.getName()).getValue())))
        return version, params

    version, got = inspect(path)
    assert version == {"groom_version_major": ("int16_t", 1), "groom_version_minor": ("int16_t", 5)}
    assert got["groom_guide"][:2] == ("int32_t", "uni") and got["groom_id"][:2] == ("int32_t", "uni")
    assert got["groom_group_id"][:2] == ("int32_t", "uni")
    assert got["groom_root_uv"][:2] == ("float32_t[2]", "uni") and got["groom_color"][:2] == ("float32_t[3]", "uni")
    assert np.array_equal(got["groom_guide"][2].reshape(-1), attrs["groom_guide"])
    assert "groom_version_major" not in got
    back = io.read(path)
    assert tuple(back.metadata["abc_groom_version"]) == (1, 5) and "groom_version_major" not in back.curve_attributes
    for name in ("groom_guide", "groom_id", "groom_group_id", "groom_color"):
        assert np.array_equal(back.curve_attributes[name], attrs[name]), name
    # what was read writes the same again
    again = tmp_path / "again.abc"
    assert io.write(again, back) == []
    version2, got2 = inspect(again)
    assert version2 == version and sorted(got2) == sorted(got)


def test_cubic_and_variable_order_curves_widths_and_point_attributes(tmp_path):
    rng = np.random.default_rng(2)
    counts = np.array([4, 7, 5])
    P = rng.random((counts.sum(), 3)).astype(np.float32).astype(np.float64)
    width = rng.random(counts.sum()).astype(np.float32).astype(np.float64)
    ids = np.array([3, 1, 2])
    color = rng.random((3, 3)).astype(np.float32)
    cubic = Curves(P, counts, kind="bspline", point_attributes={"width": width},
                   curve_attributes={"groom_id": ids, "groom_color": color})
    path = tmp_path / "b.abc"
    assert io.write(path, cubic) == []
    back = io.read(path)
    assert back.kind == "bspline" and (back.degrees == 3).all() and back.knots is None
    assert np.array_equal(back.point_attributes["width"], width)
    assert np.array_equal(back.curve_attributes["groom_id"], ids)
    assert np.array_equal(back.curve_attributes["groom_color"], color)
    # orders and knots (a B-spline of degree 2 and 3 curves)
    degrees = np.array([2, 3, 3])
    knots = np.concatenate([np.arange(n + d + 1, dtype=np.float64) for n, d in zip(counts, degrees)])
    varying = Curves(P, counts, kind="bspline", degrees=degrees, knots=knots)
    assert io.write(path, varying) == []
    back = io.read(path)
    assert np.array_equal(back.degrees, degrees) and np.array_equal(back.knots, knots)
    # a constant width stays one value
    const = Curves(P, counts, curve_attributes={"width": np.full(3, 0.25)},
                   metadata={"abc_interpolation": {"width": "constant"}})
    io.write(path, const)
    archive, objs = _objects(path)
    w = AbcGeom.ICurves(objs["/Groom/GroomShape"], Abc.WrapExistingFlag.kWrapExisting).getSchema().getWidthsParam()
    assert str(w.getScope()) == "kConstantScope"
    assert np.array_equal(io.read(path).curve_attributes["width"], np.full(3, 0.25))


def test_a_mesh_keeps_vertex_and_face_order_uvs_normals_and_groups(data, tmp_path):
    head = io.read(data / "hair/tressfx_head_max4/head_max4.obj")
    V = head.V.astype(np.float32).astype(np.float64)
    rng = np.random.default_rng(1)
    c = head.face_vertices.size
    uv = rng.random((50, 2)).astype(np.float32).astype(np.float64)
    mesh = Mesh(V, head.face_vertices, head.face_sizes, uv=uv, face_uv=rng.integers(0, 50, c),
                face_sets={"group": head.face_sets["group"]})
    path = tmp_path / "head.abc"
    assert io.write(path, mesh) == []
    back = io.read(path)
    assert np.array_equal(back.V, mesh.V) and np.array_equal(back.face_vertices, mesh.face_vertices)
    assert np.array_equal(back.face_sizes, mesh.face_sizes)
    assert np.array_equal(back.uv, mesh.uv) and np.array_equal(back.face_uv, mesh.face_uv)
    g0, g1 = mesh.face_sets["group"], back.face_sets["group"]
    used = [n for k, n in enumerate(g0.names) if (g0.index == k).any()]
    assert list(g1.names) == used
    assert [g1.names[i] if i >= 0 else None for i in g1.index] == [g0.names[i] if i >= 0 else None for i in g0.index]
    # the file winds its polygons clockwise (Alembic's convention): its first face is dresser's reversed
    archive, objs = _objects(path)
    s = AbcGeom.IPolyMesh(objs["/Mesh/MeshShape"], Abc.WrapExistingFlag.kWrapExisting).getSchema().getValue()
    n0 = int(mesh.face_sizes[0])
    first = np.array(memoryview(s.getFaceIndices()))[:n0]
    mine = mesh.face_vertices[:n0]
    assert first[0] == mine[0] and first[1:].tolist() == mine[1:][::-1].tolist()


def test_several_objects_under_transforms_are_named_and_read_in_world_space(data, tmp_path):
    """A scene as a DCC writes it: a head and a groom, each under a transform (the groom's moved by 2 along y).
    Both are listed; each is read by path in world space; without a path the one curves object is the hair."""
    import imath

    head = io.read(data / "heads/mh_head_00_base.obj")
    groom = io.read(data / "hair/tressfx_head_max4/hair_front_16_guide.tfx")
    path = str(tmp_path / "scene.abc")

    def write():
        archive = Abc.OArchive(path)
        top = archive.getTop()
        hx = AbcGeom.OXform(top, "Head")
        hx.getSchema().set(AbcGeom.XformSample())
        hm = AbcGeom.OPolyMesh(hx, "HeadShape")
        V = imath.V3fArray(head.n_vertices)
        np.asarray(memoryview(V))[...] = head.V
        idx = imath.IntArray(head.face_vertices.size)
        np.asarray(memoryview(idx))[...] = head.face_vertices
        cnt = imath.IntArray(head.n_faces)
        np.asarray(memoryview(cnt))[...] = head.face_sizes
        hm.getSchema().set(AbcGeom.OPolyMeshSchemaSample(V, idx, cnt))
        gx = AbcGeom.OXform(top, "Groom")
        xs = AbcGeom.XformSample()
        xs.setTranslation(imath.V3d(0.0, 2.0, 0.0))
        gx.getSchema().set(xs)
        gc = AbcGeom.OCurves(gx, "GroomShape")
        P = imath.V3fArray(groom.P.shape[0])
        np.asarray(memoryview(P))[...] = groom.P
        nv = imath.IntArray(groom.counts.size)
        np.asarray(memoryview(nv))[...] = groom.counts
        gc.getSchema().set(AbcGeom.OCurvesSchemaSample(P, nv, AbcGeom.CurveType.kLinear,
                                                       AbcGeom.CurvePeriodicity.kNonPeriodic))

    write()
    listed = io.objects(path)
    assert [(o["path"], o["kind"]) for o in listed] == [("/Head/HeadShape", "mesh"), ("/Groom/GroomShape", "curves")]
    g = io.read(f"{path}:/Groom/GroomShape")
    assert np.allclose(g.P, groom.P.astype(np.float32) + [0, 2, 0], atol=1e-5)
    assert g.metadata["abc_applied_transform"][1][3] == 2.0
    assert io.read(path, prefer="curves").P.shape == groom.P.shape
    with pytest.raises(FormatError, match="name one as"):
        io.read(path)
    with pytest.raises(FormatError, match="holds no mesh or curves at /Nope"):
        io.read(f"{path}:/Nope")
    # written back under the transform it was read from: the same local positions, the same world positions
    out = tmp_path / "g.abc"
    assert io.write(out, g) == []  # back in its own space the positions are float32 values again: nothing lost
    archive, objs = _objects(out)
    xs = AbcGeom.IXform(objs["/Groom"], Abc.WrapExistingFlag.kWrapExisting).getSchema().getValue()
    assert tuple(xs.getTranslation()) == (0.0, 2.0, 0.0)
    local = AbcGeom.ICurves(objs["/Groom/GroomShape"], Abc.WrapExistingFlag.kWrapExisting).getSchema().getValue()
    assert np.allclose(np.array(memoryview(local.getPositions())), groom.P.astype(np.float32), atol=1e-5)
    assert np.allclose(io.read(out).P, g.P, atol=1e-5)
    # a path that no longer matches the transforms read: positions in world space, said so
    import dataclasses

    moved = dataclasses.replace(g, metadata={**dict(g.metadata), "abc_object_path": "/Other/Shape"})
    assert any("transform" in x for x in io.write(tmp_path / "h.abc", moved))


@pytest.mark.parametrize("damage", ["truncate", "garbage", "not_ogawa"])
def test_a_damaged_archive_is_refused_in_one_line(data, tmp_path, damage):
    groom = io.read(data / "hair/tressfx_head_max4/hair_front_16_guide.tfx")
    good = tmp_path / "g.abc"
    io.write(good, groom)
    blob = good.read_bytes()
    bad = tmp_path / "bad.abc"
    if damage == "truncate":
        bad.write_bytes(blob[: len(blob) // 2])
    elif damage == "garbage":
        rng = np.random.default_rng(3)
        b = bytearray(blob)
        for i in rng.integers(16, len(b), 200):
            b[i] = int(rng.integers(0, 256))
        bad.write_bytes(bytes(b))
    else:
        bad.write_bytes(b"HDF5 not really" + blob[15:])
    try:
        obj = io.read(bad)
    except FormatError as e:
        assert str(bad) in str(e) and "\n" not in str(e)
    else:  # damage that left a readable archive: it reads as curves with its counts consistent
        assert isinstance(obj, Curves) and int(obj.counts.sum()) == obj.P.shape[0]


def test_the_command_line_reads_and_writes_alembic(data, tmp_path, capsys):
    from dresser.cli import main

    out = tmp_path / "groom.abc"
    assert main(["convert", str(data / "hair/tressfx_head_max4/hair_front_16_guide.tfx"), str(out)]) == 0
    assert main(["info", str(out)]) == 0
    text = capsys.readouterr().out
    assert "curves" in text and "root_uv" in text


def test_an_indexed_parameter_is_read_expanded(tmp_path):
    """Houdini and Maya often write indexed parameters (values + indices): read as the values gathered."""
    import imath

    path = str(tmp_path / "ix.abc")

    def write():
        archive = Abc.OArchive(path)
        c = AbcGeom.OCurves(archive.getTop(), "C")
        P = imath.V3fArray(4)
        np.asarray(memoryview(P))[...] = np.arange(12).reshape(4, 3)
        nv = imath.IntArray(2)
        np.asarray(memoryview(nv))[...] = [2, 2]
        c.getSchema().set(AbcGeom.OCurvesSchemaSample(P, nv, AbcGeom.CurveType.kLinear,
                                                      AbcGeom.CurvePeriodicity.kNonPeriodic))
        p = AbcGeom.OFloatGeomParam(c.getSchema().getArbGeomParams(), "tag", True,
                                    AbcGeom.GeometryScope.kUniformScope, 1)
        vals = imath.FloatArray(2)
        vals[0], vals[1] = 7.5, 2.5
        idx = imath.UnsignedIntArray(2)
        idx[0], idx[1] = 1, 0
        p.set(AbcGeom.OFloatGeomParamSample(vals, idx, AbcGeom.GeometryScope.kUniformScope))

    write()
    assert io.read(path).curve_attributes["tag"].tolist() == [2.5, 7.5]
