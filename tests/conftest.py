from pathlib import Path

import numpy as np
import pytest

DATA = Path(__file__).parent / "data"

MESHES = [
    "heads/mh_head_00_base.obj",
    "heads/ict_head_00_neutral.obj",
    "hair/makehuman_cards/short02_on_mh_head_00_base.obj",
    "hair/tressfx_head_max4/head_max4.obj",
    "bodies/neutral_default/body_skin.obj",
    "garments/neutral_default/male_casualsuit02.obj",
    "garments/neutral_default/fedora.obj",
]
GROOMS = [
    "hair/tressfx_head_max4/hair_free_16_guide.tfx",
    "hair/tressfx_head_max4/hair_front_16_guide.tfx",
    "hair/tressfx_head_max4/hair_pulled_16_guide.tfx",
    "hair/tressfx_head_max4/hair_tail_16_guide.tfx",
]


@pytest.fixture(scope="session")
def data():
    return DATA


#: USD's own validators may say this of a file whose data carries no units: dresser then leaves metersPerUnit out
#: (and says so) instead of claiming centimetres
UNITS_UNKNOWN = "MissingMetersPerUnitMetadata"


def usd_validation_errors(path):
    """[(validator, message)] of every USD validator (pxr.UsdValidation) on the file at ``path``."""
    from pxr import Usd, UsdValidation

    validators = UsdValidation.ValidationRegistry().GetOrLoadAllValidators()
    stage = Usd.Stage.Open(str(path))
    try:
        return [(e.GetName(), e.GetMessage()) for e in UsdValidation.ValidationContext(validators).Validate(stage)]
    finally:
        del stage


@pytest.fixture(autouse=True)
def every_usd_file_dresser_writes_passes_usds_validators(monkeypatch):
    """Every USD file written through ``dresser.io.write`` during a test (the library, and the command line run in
    the test's process) goes through all of USD's validators at the end of the test: none may complain, except that
    the units are missing where the data had none."""
    import importlib.util

    if importlib.util.find_spec("pxr") is None:
        yield
        return
    import dresser.io as dio

    written, real = [], dio.write

    def spy(path, obj, **kw):
        lost = real(path, obj, **kw)
        if str(path).lower().endswith((".usd", ".usda", ".usdc")):
            written.append((Path(path), obj))
        return lost

    monkeypatch.setattr(dio, "write", spy)
    yield
    for path, obj in written:
        if not path.exists():
            continue
        errors = usd_validation_errors(path)
        known = obj.metadata.get("meters_per_unit") is not None
        bad = [e for e in errors if known or e[0] != UNITS_UNKNOWN]
        assert not bad, f"{path}: USD's validators: {bad}"


def _close(x, y, rtol):
    """Arrays (or Nones) equal: exactly, or to ``rtol`` of their magnitude; strings compared as text."""
    if x is None or y is None:
        return x is None and y is None
    x, y = np.asarray(x), np.asarray(y)
    if x.shape != y.shape:
        return False
    if x.dtype.kind in "US" or y.dtype.kind in "US":
        return np.array_equal(x.astype(str), y.astype(str))
    if rtol:
        return np.allclose(x, y, rtol=rtol, atol=rtol * max(1.0, float(np.abs(x).max(initial=0))), equal_nan=True)
    return np.array_equal(x, y, equal_nan=x.dtype.kind == "f")


def mesh_differences(a, b, rtol=0.0):
    """Names of what differs between two meshes (empty when equal); ``rtol`` for float32 formats."""
    out = []

    def close(x, y):
        return _close(x, y, rtol)

    if not close(a.V, b.V):
        out.append("positions")
    if not np.array_equal(a.face_vertices, b.face_vertices) or not np.array_equal(a.face_sizes, b.face_sizes):
        out.append("faces")
    if not close(a.corner_values("uv"), b.corner_values("uv")):
        out.append("uv")
    if not close(a.corner_values("normals"), b.corner_values("normals")):
        out.append("normals")
    for key in set(a.face_sets) | set(b.face_sets):
        fa, fb = a.face_sets.get(key), b.face_sets.get(key)
        if fa is None or fb is None:
            out.append(f"face set {key}")
            continue
        la = np.asarray(fa.names + ("",))[fa.index]
        lb = np.asarray(fb.names + ("",))[fb.index]
        if not np.array_equal(la, lb):
            out.append(f"face set {key}")
    for key in set(a.vertex_attributes) | set(b.vertex_attributes):
        if key not in a.vertex_attributes or key not in b.vertex_attributes or not close(
                a.vertex_attributes[key], b.vertex_attributes[key]):
            out.append(f"vertex attribute {key}")
    for key in set(a.face_attributes) | set(b.face_attributes):
        if key not in a.face_attributes or key not in b.face_attributes or not close(
                a.face_attributes[key], b.face_attributes[key]):
            out.append(f"face attribute {key}")
    return out


def curves_differences(a, b, rtol=0.0, attributes=True):
    """Names of what differs between two curve sets (empty when equal)."""
    out = []

    def close(x, y):
        return _close(x, y, rtol)

    if not close(a.P, b.P):
        out.append("positions")
    if not np.array_equal(a.counts, b.counts):
        out.append("counts")
    if a.kind != b.kind or not np.array_equal(a.degrees, b.degrees):
        out.append("kind/degree")
    for name in ("knots", "weights", "ranges"):
        if not close(getattr(a, name), getattr(b, name)):
            out.append(name)
    if attributes:
        for d in ("point_attributes", "curve_attributes"):
            da, db = getattr(a, d), getattr(b, d)
            for key in set(da) | set(db):
                if key not in da or key not in db or not close(da[key], db[key]):
                    out.append(f"{d[:-11]} attribute {key}")
    return out


@pytest.fixture(scope="session")
def demo_dir(tmp_path_factory):
    """``dresser demo`` run once for the session: (output folder, what it printed)."""
    import contextlib
    import io as _io

    from dresser.cli import main

    out = tmp_path_factory.mktemp("demo") / "demo"
    buf = _io.StringIO()
    with contextlib.redirect_stdout(buf):
        assert main(["demo", "-o", str(out)]) == 0
    return out, buf.getvalue()
