"""Bad input to the algorithms, not only to the readers: every case gives its exit status and one line (an error
naming the file or option and what is wrong, or the documented QA failure), and no output file is left behind.

The inputs are small and made here (a sphere head with a groom, a body piece with a two-bone skeleton), so each
case runs in well under a second; real data is used where the case is about real data (other vertex counts)."""

import contextlib
import io as _io
import json
import os
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from dresser import Curves, Mesh, Skeleton, io
from dresser.cli import main

DATA = Path(__file__).parent / "data"


def sphere(n=200, radius=1.0, center=(0.0, 0.0, 0.0), squash=(1.0, 1.0, 1.0)):
    """A closed, outward-oriented triangle mesh on a Fibonacci point set (convex hull)."""
    i = np.arange(n) + 0.5
    phi = np.arccos(1 - 2 * i / n)
    theta = np.pi * (1 + 5 ** 0.5) * i
    P = np.stack([np.cos(theta) * np.sin(phi), np.cos(phi), np.sin(theta) * np.sin(phi)], axis=1)
    F = ConvexHull(P).simplices.astype(np.int64)
    c = P[F].mean(axis=1)
    n_ = np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]])
    flip = (n_ * c).sum(axis=1) < 0
    F[flip] = F[flip][:, ::-1]
    V = P * radius * np.asarray(squash) + np.asarray(center)
    return Mesh.from_triangles(V, F)


def groom_on(head, strands=24, points=6, length=0.6):
    """Strands rooted at the head's upper vertices, growing along the normal direction from the centre."""
    V = head.V
    c = V.mean(axis=0)
    top = np.flatnonzero(V[:, 1] > c[1] + 0.3 * np.ptp(V[:, 1]) / 2)[:strands]
    d = V[top] - c
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    t = np.linspace(0.0, length, points)
    P = (V[top][:, None, :] + 0.02 * d[:, None, :] + t[None, :, None] * d[:, None, :]).reshape(-1, 3)
    return Curves(P, np.full(top.size, points))


def body_and_skeleton(scale=1.0):
    """A capsule-like body (a stretched sphere) with a two-bone spine along y."""
    body = sphere(400, radius=1.0, squash=(0.4 * scale, 1.0, 0.3 * scale))
    skel = Skeleton(["hips", "spine"], [-1, 0], np.array([[0, -0.8, 0], [0, 0.0, 0]], float),
                    np.array([[0, 0.0, 0], [0, 0.8, 0]], float))
    return body, skel


def garment_on(body, offset=0.05):
    """A tube around the body's middle: the body's own middle faces pushed out (a 'shirt')."""
    V, F = body.V, body.F
    mid = np.abs(V[F].mean(axis=1)[:, 1]) < 0.4
    used, local = np.unique(F[mid], return_inverse=True)
    n = V[used] - np.array([0.0, 1.0, 0.0]) * V[used][:, 1:2]
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    return Mesh.from_triangles(V[used] + offset * n, local.reshape(-1, 3))


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("bad_input")
    head = sphere(300)
    wide = sphere(300, squash=(1.3, 1.0, 1.1))
    groom = groom_on(head)
    io.write(d / "head.obj", head)
    io.write(d / "wide.obj", wide)
    io.write(d / "hair.tfx", groom, ascii=True)
    io.write(d / "hair.hair", groom)
    # strands 100x away from the head (units mismatch: the hair in centimetres, the head in metres)
    io.write(d / "far_hair.tfx", groom.with_points(groom.P * 100.0), ascii=True)
    io.write(d / "one_point.obj", Curves(groom.P[:5], np.ones(5, np.int64)))
    flat = head.with_points(head.V * np.array([1.0, 1.0, 0.0]))
    io.write(d / "flat_head.obj", flat)
    # zero-area faces: a few triangles collapsed onto one of their corners
    V = head.V.copy()
    F = head.F
    V[F[:5, 1]] = V[F[:5, 0]]
    io.write(d / "degenerate_faces_head.obj", head.with_points(V))
    # duplicated vertices: every vertex twice, faces use the copies (no shared vertex between faces)
    dup_V = head.V[head.F.ravel()]
    io.write(d / "duplicated_vertices_head.obj", Mesh.from_triangles(dup_V, np.arange(dup_V.shape[0]).reshape(-1, 3)))
    # a target whose vertices collapse half onto one point (a degenerate target: NaN in naive normals)
    V = wide.V.copy()
    V[: V.shape[0] // 2] = V[0]
    io.write(d / "collapsed_target.obj", wide.with_points(V))
    io.write(d / "small_head.obj", sphere(120))
    body, skel = body_and_skeleton()
    fat, fat_skel = body_and_skeleton(1.4)
    io.write(d / "body.obj", body)
    io.write(d / "fat.obj", fat)
    io.write(d / "skel.json", skel)
    io.write(d / "fat_skel.json", fat_skel)
    io.write(d / "flat_body.obj", fat.with_points(fat.V * np.array([1.0, 1.0, 0.0])))
    V = fat.V.copy()
    V[::2] = V[0]
    io.write(d / "collapsed_body.obj", fat.with_points(V))
    shirt = garment_on(body)
    io.write(d / "shirt.obj", shirt)
    io.write(d / "far_shirt.obj", shirt.with_points(shirt.V + np.array([50.0, 0, 0])))
    io.write(d / "renamed_skel.json", Skeleton(["pelvis", "spine"], [-1, 0], skel.heads, skel.tails))
    io.write(d / "three_bone_skel.json", Skeleton(["hips", "spine", "neck"], [-1, 0, 1],
                                                  np.vstack([skel.heads, [[0, 0.8, 0]]]),
                                                  np.vstack([skel.tails, [[0, 1.0, 0]]])))
    io.write(d / "other_body.obj", sphere(380, squash=(0.5, 1.0, 0.3)))
    (d / "tight_out_of_range.txt").write_text("0\n1\n999999\n")
    (d / "tight_not_numbers.txt").write_text("0\nseven\n")
    (d / "landmarks_bad.json").write_text('[[0, 0], [1')
    (d / "landmarks_out_of_range.json").write_text(json.dumps([[0, 0], [100000, 1], [2, 2]]))
    (d / "a_file").write_text("not a folder\n")
    return d


def run(argv):
    err, out = _io.StringIO(), _io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(out):
        status = main([str(a) for a in argv])
    lines = [line for line in err.getvalue().splitlines() if line.strip()]
    return status, lines, out.getvalue()


def H(d, *extra, head="head.obj", hair="hair.tfx", target="wide.obj", out="out/res.tfx"):
    return ["hair", "--source-head", d / head, "--hair", d / hair, "--target-head", d / target, "-o", d / out, *extra]


def G(d, *extra, body="body.obj", skel="skel.json", garment="shirt.obj", target="fat.obj", tskel="fat_skel.json",
      out="out/res.obj"):
    return ["garment", "--source-body", d / body, "--source-skeleton", d / skel, "--garment", d / garment,
            "--target-body", d / target, "--target-skeleton", d / tskel, "-o", d / out, *extra]


# (id, argv builder, exit status, text the one line must contain)
CASES = [
    # -- hair: heads and grooms that are valid files but bad input to the method
    ("flat source head", lambda d: H(d, head="flat_head.obj"), 2, "flat_head.obj"),
    ("flat target head", lambda d: H(d, target="flat_head.obj"), 2, "flat_head.obj"),
    ("zero-area faces in the head", lambda d: H(d, head="degenerate_faces_head.obj"), 0, ""),
    ("duplicated vertices in the head", lambda d: H(d, head="duplicated_vertices_head.obj",
                                                    target="duplicated_vertices_head.obj"), 0, ""),
    ("hair 100x away from the head", lambda d: H(d, hair="far_hair.tfx"), 2, "far_hair.tfx"),
    ("one-point strands", lambda d: H(d, hair="one_point.obj", out="out/res.obj"), 2, "one_point.obj"),
    ("degenerate target (half its vertices in one point)", lambda d: H(d, target="collapsed_target.obj"), 2,
     "collapsed_target.obj"),
    ("curves given as the head", lambda d: H(d, head="hair.tfx"), 2, "hair.tfx"),
    ("a skeleton given as the head", lambda d: H(d, head="skel.json"), 2, "skel.json"),
    ("a head given as the hair's target format", lambda d: H(d, out="out/res.json"), 2, "res.json"),
    ("output folder missing", lambda d: H(d, out="missing/res.tfx"), 2, "missing"),
    ("output under a file, not a folder", lambda d: H(d, out="a_file/res.tfx"), 2, "a_file is a file"),
    ("output named like the hair", lambda d: H(d, out="hair.tfx"), 2, "hair.tfx"),
    ("output named like the target head", lambda d: H(d, out="wide.obj"), 2, "wide.obj"),
    ("report named like an input", lambda d: H(d, "--report", d / "head.obj"), 2, "head.obj"),
    ("report in a missing folder", lambda d: H(d, "--report", d / "missing/r.json"), 2, "missing"),
    ("html report named like an input", lambda d: H(d, "--report-html", d / "hair.tfx"), 2, "hair.tfx"),
    ("negative edge length", lambda d: H(d, "--edge-length", "-1"), 2, "--edge-length: needs a finite number > 0"),
    ("edge length that is not a number", lambda d: H(d, "--edge-length", "two"), 2, "--edge-length: 'two' is not"),
    ("zero edge length", lambda d: H(d, "--edge-length", "0"), 2, "--edge-length"),
    ("nan edge length", lambda d: H(d, "--edge-length", "nan"), 2, "--edge-length"),
    ("edge length larger than the head", lambda d: H(d, "--edge-length", "1e6"), 2, "--edge-length"),
    ("zero iterations", lambda d: H(d, "--iterations", "0"), 2, "--iterations"),
    ("negative levels", lambda d: H(d, "--levels", "-1"), 2, "--levels"),
    ("negative tolerance", lambda d: H(d, "--tol", "-1"), 2, "--tol"),
    ("head group that does not exist", lambda d: H(d, "--head-group", "Scalp"), 2, "head.obj: no group 'Scalp'"),
    ("target group that does not exist", lambda d: H(d, "--target-group", "Scalp", target="small_head.obj"), 2,
     "small_head.obj: no group 'Scalp'"),
    ("correspondences for the wrong number of targets", lambda d: H(d, "--correspondence", d / "head.obj",
                                                                    d / "wide.obj"), 2, "correspondence"),
    ("two targets into one output file", lambda d: ["hair", "--source-head", d / "head.obj", "--hair", d / "hair.tfx",
                                                    "--target-head", d / "wide.obj", d / "small_head.obj",
                                                    "-o", d / "out/res.tfx"], 2, "res.tfx"),
    ("the same target twice", lambda d: ["hair", "--source-head", d / "head.obj", "--hair", d / "hair.tfx",
                                         "--target-head", d / "wide.obj", d / "wide.obj",
                                         "-o", d / "out/{target}.tfx"], 2, "same output"),
    ("a missing target head", lambda d: H(d, target="nope.obj"), 2, "nope.obj"),
    ("hair written to a format that cannot hold curves", lambda d: H(d, out="out/res.ply"), 2, "res.ply"),
    # -- garment
    ("target body with another vertex count", lambda d: G(d, target="other_body.obj"), 2, "other_body.obj"),
    ("target skeleton whose bone names differ", lambda d: G(d, tskel="renamed_skel.json"), 2, "renamed_skel.json"),
    ("target skeleton with another bone count", lambda d: G(d, tskel="three_bone_skel.json"), 2,
     "three_bone_skel.json"),
    ("garment nowhere near the body", lambda d: G(d, garment="far_shirt.obj"), 2, "far_shirt.obj"),
    ("curves given as the garment", lambda d: G(d, garment="hair.tfx"), 2, "hair.tfx"),
    ("a mesh given as the skeleton", lambda d: G(d, skel="body.obj"), 2, "body.obj"),
    ("a skeleton given as the body", lambda d: G(d, body="skel.json"), 2, "skel.json"),
    ("flat target body", lambda d: G(d, target="flat_body.obj"), 2, "flat_body.obj: all 400 vertices lie in one plane"),
    ("collapsed target body", lambda d: G(d, target="collapsed_body.obj"), 2, "collapsed_body.obj"),
    ("garment written as curves", lambda d: G(d, out="out/res.tfx"), 2, "res.tfx"),
    ("garment output named like the source body", lambda d: G(d, out="body.obj"), 2, "body.obj"),
    ("garment output in a missing folder", lambda d: G(d, out="missing/res.obj"), 2, "missing"),
    ("negative margin", lambda d: G(d, "--margin", "-0.1"), 2, "--margin"),
    ("nan margin", lambda d: G(d, "--margin", "nan"), 2, "--margin"),
    ("margin larger than the body", lambda d: G(d, "--margin", "1e6"), 2, "--margin"),
    ("zero iterations of step 2", lambda d: G(d, "--iterations", "0"), 2, "--iterations"),
    ("tight vertices out of range", lambda d: G(d, "--tight", d / "tight_out_of_range.txt"), 2,
     "tight_out_of_range.txt"),
    ("tight file that is not numbers", lambda d: G(d, "--tight", d / "tight_not_numbers.txt"), 2,
     "tight_not_numbers.txt"),
    ("tight file missing", lambda d: G(d, "--tight", d / "nope.txt"), 2, "nope.txt"),
    ("tight group that does not exist", lambda d: G(d, "--tight-group", "Collar"), 2, "shirt.obj: no group 'Collar'"),
    ("more target bodies than skeletons", lambda d: G(d, "--target-body", d / "fat.obj"), 2, "--target-skeleton"),
    # -- register
    ("register curves", lambda d: ["register", "--source", d / "hair.tfx", "--target", d / "wide.obj",
                                   "-o", d / "out/reg.obj"], 2, "hair.tfx"),
    ("register with a source group that does not exist", lambda d: ["register", "--source", d / "head.obj",
                                                                     "--target", d / "small_head.obj", "--source-group",
                                                                     "Face", "-o", d / "out/reg.obj"], 2,
     "head.obj: no group 'Face'"),
    ("register onto a flat head", lambda d: ["register", "--source", d / "head.obj", "--target", d / "flat_head.obj",
                                             "-o", d / "out/reg.obj"], 2, "flat_head.obj"),
    ("landmarks that are not JSON", lambda d: ["register", "--source", d / "head.obj", "--target", d / "small_head.obj",
                                               "--landmarks", d / "landmarks_bad.json", "-o", d / "out/reg.obj"], 2,
     "landmarks_bad.json"),
    ("landmarks out of range", lambda d: ["register", "--source", d / "head.obj", "--target", d / "small_head.obj",
                                          "--landmarks", d / "landmarks_out_of_range.json", "-o", d / "out/reg.obj"],
     2, "landmarks_out_of_range.json"),
    ("registration output named like its source", lambda d: ["register", "--source", d / "head.obj", "--target",
                                                             d / "small_head.obj", "-o", d / "head.obj"], 2,
     "head.obj"),
    # -- convert, info, render, demo
    ("convert to an unknown extension", lambda d: ["convert", d / "head.obj", d / "out/head.xyz"], 2, ".xyz"),
    ("convert a mesh to a curve format", lambda d: ["convert", d / "head.obj", d / "out/head.tfx"], 2, "head.tfx"),
    ("convert with an option the format lacks", lambda d: ["convert", "--binary", d / "head.obj", d / "out/h.obj"], 2,
     "h.obj"),
    ("convert onto the input", lambda d: ["convert", d / "head.obj", d / "head.obj"], 2, "head.obj"),
    ("info on a folder", lambda d: ["info", d], 2, "folder"),
    ("render to a file that is not a PNG", lambda d: ["render", d / "head.obj", "-o", d / "out/pic.jpg"], 2, "png"),
    ("render with a bad size", lambda d: ["render", d / "head.obj", "--size", "0x0", "-o", d / "out/pic.png"], 2,
     "--size"),
    ("demo into a file", lambda d: ["demo", "-o", d / "a_file"], 2, "a_file"),
]


def test_there_are_at_least_forty_cases():
    assert len(CASES) >= 40


@pytest.mark.parametrize("label, argv, status, text", CASES, ids=[c[0] for c in CASES])
def test_bad_input_gives_one_line_and_no_output(files, tmp_path, label, argv, status, text):
    out = files / "out"
    out.mkdir(exist_ok=True)
    for p in out.iterdir():
        p.unlink()
    before = {p.name: p.stat().st_mtime_ns for p in files.iterdir() if p.is_file()}
    got, lines, stdout = run(argv(files))
    assert got == status, f"{label}: status {got}, printed {lines}"
    if status == 2:
        assert len(lines) == 1 and lines[0].startswith("dresser: error: "), lines
        assert text in lines[0], lines[0]
        assert not list(out.iterdir()), f"{label}: a refused run left {sorted(os.listdir(out))}"
    else:
        assert all(not line.startswith("dresser: error") for line in lines), lines
    after = {p.name: p.stat().st_mtime_ns for p in files.iterdir() if p.is_file()}
    assert after == before, "inputs must never be modified (nor new files written beside them)"


def test_a_groom_of_one_point_strands_is_retargeted_and_has_no_length_ratio(files, tmp_path):
    """Every strand a single point (formats that allow it: .hair, USD): the points follow the head, none goes
    inside it, and the report gives no length ratio (there is no length) instead of failing on an empty median."""
    head = io.read(files / "head.obj")
    groom = groom_on(head)
    roots = groom.P[groom.offsets[:-1]]
    io.write(tmp_path / "dots.hair", Curves(roots, np.ones(roots.shape[0], np.int64)))
    report = tmp_path / "qa.json"
    status, lines, _ = run(["-q", "hair", "--source-head", files / "head.obj", "--hair", tmp_path / "dots.hair",
                            "--target-head", files / "wide.obj", "-o", tmp_path / "out.hair", "--report", report])
    assert (status, lines) == (0, [])
    rep = json.loads(report.read_text())
    assert rep["length_ratio"] == {"p05": None, "median": None, "p95": None, "median_over_head_scale": None,
                                   "pieces": 0}
    assert rep["penetrating_points"]["new"] == 0 and rep["points"] == roots.shape[0]
    moved = io.read(tmp_path / "out.hair").P
    assert moved.shape == roots.shape and np.abs(moved[:, 0]).max() > 1.2 * np.abs(roots[:, 0]).max()  # widened
