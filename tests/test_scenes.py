"""Scene files with several objects (issue 15.5): `dresser info` lists each, inputs take FILE:PATH, the one curves
object is the hair and the one mesh the head by default, and a clear error names the candidates otherwise."""

import contextlib
import io as _io
import json

import numpy as np
import pytest

pytest.importorskip("pxr", reason="usd-core (the usd extra) is not installed")

from dresser import FormatError, UnsupportedError, io  # noqa: E402
from dresser.cli import main  # noqa: E402
from test_bad_input import groom_on, sphere  # noqa: E402


def _scene(path, head, grooms):
    """A USD stage holding ``head`` at /Root/Head and each groom at /Root/Groom<i> (linear BasisCurves)."""
    from pxr import Usd, UsdGeom, Vt

    stage = Usd.Stage.CreateNew(str(path))
    UsdGeom.Xform.Define(stage, "/Root")
    m = UsdGeom.Mesh.Define(stage, "/Root/Head")
    m.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(head.V.astype(np.float32)))
    m.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(head.face_sizes.astype(np.int32)))
    m.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(head.face_vertices.astype(np.int32)))
    for i, g in enumerate(grooms):
        c = UsdGeom.BasisCurves.Define(stage, f"/Root/Groom{i}")
        c.CreateTypeAttr(UsdGeom.Tokens.linear)
        c.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(g.P.astype(np.float32)))
        c.CreateCurveVertexCountsAttr(Vt.IntArray.FromNumpy(g.counts.astype(np.int32)))
    stage.GetRootLayer().Save()
    return path


@pytest.fixture(scope="module")
def scenes(tmp_path_factory):
    d = tmp_path_factory.mktemp("scenes")
    head = sphere(300)
    g = groom_on(head)
    short = g.with_points(g.P)  # a second groom: the same strands
    _scene(d / "one.usda", head, [g])
    _scene(d / "two.usda", head, [g, short])
    io.write(d / "wide.obj", sphere(300, squash=(1.2, 1.0, 1.1)))
    io.write(d / "head.obj", head)
    return d


def _run(argv):
    err, out = _io.StringIO(), _io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        status = main([str(a) for a in argv])
    return status, out.getvalue(), [line for line in err.getvalue().splitlines() if line.strip()]


def test_info_lists_every_object(scenes):
    status, out, err = _run(["info", "--json", scenes / "two.usda"])
    assert status == 0, err
    rows = json.loads(out)
    assert [r["file"] for r in rows] == [f"{scenes / 'two.usda'}:/Root/Head", f"{scenes / 'two.usda'}:/Root/Groom0",
                                         f"{scenes / 'two.usda'}:/Root/Groom1"]
    assert [r["kind"] for r in rows] == ["mesh", "curves", "curves"]
    assert io.objects(scenes / "two.usda")[1] == {"path": "/Root/Groom0", "kind": "curves", "points": 144,
                                                  "curves": 24}
    assert io.objects(scenes / "head.obj") is None


def test_the_one_mesh_is_the_head_and_the_one_curves_the_hair(scenes, tmp_path):
    one = scenes / "one.usda"
    status, out, err = _run(["hair", "--source-head", one, "--hair", one, "--target-head", scenes / "wide.obj",
                             "-o", tmp_path / "out.tfx"])
    assert status == 0, err
    assert io.read(tmp_path / "out.tfx").n_curves == 24
    with pytest.raises(FormatError, match=r"holds meshes \(/Root/Head\) and curves \(/Root/Groom0\): name one as "):
        io.read(one)
    assert io.read(one, prefer="curves").n_curves == 24 and io.read(one, kind="mesh").n_vertices == 300


def test_two_grooms_need_a_name_and_take_file_colon_path(scenes, tmp_path):
    two = scenes / "two.usda"
    status, _, err = _run(["hair", "--source-head", two, "--hair", two, "--target-head", scenes / "wide.obj",
                           "-o", tmp_path / "out.tfx"])
    assert status == 2 and len(err) == 1
    assert err[0] == (f"dresser: error: {two}: holds meshes (/Root/Head) and curves (/Root/Groom0, /Root/Groom1): "
                      f"name one as {two}:/Root/Groom0")
    assert not (tmp_path / "out.tfx").exists()
    status, _, err = _run(["hair", "--source-head", f"{two}:/Root/Head", "--hair", f"{two}:/Root/Groom1",
                           "--target-head", scenes / "wide.obj", "-o", tmp_path / "out.tfx"])
    assert status == 0, err
    status, _, err = _run(["info", f"{two}:/Root/Nope"])
    assert status == 2 and err == [f"dresser: error: {two}: holds no mesh or curves at /Root/Nope; it holds "
                                   "/Root/Head (mesh), /Root/Groom0 (curves), /Root/Groom1 (curves)"]
    with pytest.raises(FormatError, match="holds curves, expected mesh"):
        io.read(f"{two}:/Root/Groom0", kind="mesh")
    with pytest.raises(UnsupportedError, match="hold one object"):
        io.read(f"{scenes / 'head.obj'}:/Root/Head")


def test_an_output_named_like_a_scene_input_is_refused(scenes, tmp_path):
    one = scenes / "one.usda"
    status, _, err = _run(["hair", "--source-head", f"{one}:/Root/Head", "--hair", f"{one}:/Root/Groom0",
                           "--target-head", scenes / "wide.obj", "-o", one])
    assert status == 2 and "refusing to overwrite an input" in err[0]
