"""The skin found by itself (issue 15): seam-split pieces welded, the piece the hair's roots lie on, never a jacket,
a hair band, eyes or teeth; reported and printed."""

import json

import numpy as np
import pytest
from scipy.spatial import ConvexHull

from dresser import Mesh, io
from dresser.cli import main
from dresser.geometry.skin import find_skin, hair_roots, weld, welded_pieces
from dresser.model import Curves, FaceSet

HEAD = "hair/tressfx_head_max4/head_max4.obj"
HEAD_GROUPS = {"Head_head", "newUVs_normals_Head_head", "normals_Head_head"}


def _ball(n, radius, center):
    i = np.arange(n) + 0.5
    phi, theta = np.arccos(1 - 2 * i / n), np.pi * (1 + 5 ** 0.5) * i
    P = np.stack([np.cos(theta) * np.sin(phi), np.cos(phi), np.sin(theta) * np.sin(phi)], axis=1)
    F = ConvexHull(P).simplices
    return P * radius + center, F


@pytest.fixture(scope="module")
def head_max4(data):
    return io.read(data / HEAD)


def _groups_of(mesh, mask):
    g = mesh.face_sets["group"]
    return {g.names[i] for i in np.unique(g.index[mask])}


@pytest.mark.parametrize("groom", ["hair_free_16_guide", "hair_front_16_guide", "hair_pulled_16_guide"])
def test_head_max4_skin_is_the_welded_head_its_roots_lie_on(data, head_max4, groom):
    hair = io.read(data / f"hair/tressfx_head_max4/{groom}.tfx")
    choice = find_skin(head_max4, hair_roots(hair))
    assert choice.by == "hair roots"
    assert _groups_of(head_max4, choice.mask) == HEAD_GROUPS
    assert int(choice.mask.sum()) == int(np.isin(np.asarray(head_max4.face_sets["group"].names)[
        head_max4.face_sets["group"].index], sorted(HEAD_GROUPS)).sum())  # every face of those groups, no other
    left = {n for p in choice.report()["left_out"] for n in p["groups"]}
    assert {"Head_jacket", "Head_teeth_top", "Head_tongue", "Reye_eyes_Head_outer",
            "pTorus1_hair_band_geo_HAIR_ALL"} <= left
    assert "left out 11" in choice.summary()


def test_a_ponytail_rooted_on_its_band_still_gets_the_head(data, head_max4):
    """hair_tail starts at the hair bands: they are too small to be skin, so the head (most faces) is taken."""
    hair = io.read(data / "hair/tressfx_head_max4/hair_tail_16_guide.tfx")
    choice = find_skin(head_max4, hair_roots(hair))
    assert _groups_of(head_max4, choice.mask) == HEAD_GROUPS


def test_without_hair_the_welded_piece_with_most_faces(head_max4):
    assert _groups_of(head_max4, find_skin(head_max4).mask) == HEAD_GROUPS


def test_seam_split_sphere_welds_into_one_piece():
    V, F = _ball(300, 1.0, np.zeros(3))
    upper = V[F].mean(axis=1)[:, 1] > 0
    # the lower half gets its own copies of every vertex (a UV seam around the equator and a split group)
    lower_ids = np.unique(F[~upper])
    copy = np.arange(V.shape[0])
    copy[lower_ids] = V.shape[0] + np.arange(lower_ids.size)
    V2 = np.vstack([V, V[lower_ids]])
    F2 = np.where(upper[:, None], F, copy[F])
    mesh = Mesh.from_triangles(V2, F2, face_sets={"group": FaceSet(("top", "bottom"), (~upper).astype(np.int64))})
    assert np.unique(weld(V2)).size == V.shape[0]
    assert welded_pieces(mesh).max() == 0  # one piece once welded
    assert find_skin(mesh).mask.all()


def test_roots_choose_the_head_over_a_bigger_jacket():
    """A 'jacket' with more faces and area than the head: the roots decide; eyes are never candidates."""
    Vh, Fh = _ball(200, 1.0, np.zeros(3))
    Vj, Fj = _ball(900, 1.6, np.array([0.0, -2.2, 0.0]))
    Ve, Fe = _ball(40, 0.12, np.array([0.4, 0.2, 0.95]))
    V = np.vstack([Vh, Vj, Ve])
    F = np.vstack([Fh, Fj + len(Vh), Fe + len(Vh) + len(Vj)])
    mesh = Mesh.from_triangles(V, F)
    top = Vh[Vh[:, 1] > 0.5][:30]
    strands = Curves(np.repeat(top, 2, axis=0) + np.tile([[0, 0, 0], [0, 0.3, 0]], (len(top), 1)), np.full(len(top), 2))
    choice = find_skin(mesh, hair_roots(strands))
    assert choice.mask[:len(Fh)].all() and not choice.mask[len(Fh):].any()
    assert not find_skin(mesh).mask[:len(Fh)].any()  # without roots: the piece with most faces (the 'jacket')


def test_cli_without_head_group_retargets_cleanly_and_reports_the_skin(data, tmp_path, capsys):
    """The full TressFX groom with its own 20-piece head onto a MakeHuman head of another topology, without
    --head-group: the skin found by itself, 0 new penetrations, every scalp root on the target scalp."""
    out = tmp_path / "free.tfx"
    status = main(["hair", "--source-head", str(data / HEAD), "--hair",
                   str(data / "hair/tressfx_head_max4/hair_free_16_guide.tfx"), "--target-head",
                   str(data / "heads/mh_head_00_base.obj"), "-o", str(out), "--report", str(tmp_path / "r.json")])
    printed = capsys.readouterr()
    assert status == 0, printed.err
    assert "skin: 1 welded piece by hair roots: 8320 faces (Head_head, newUVs_normals_Head_head, normals_Head_head)" \
        in printed.out
    rep = json.loads((tmp_path / "r.json").read_text())
    rep = rep.get("targets", {"one": rep})
    rep = next(iter(rep.values()))
    assert rep["penetrating_points"]["new"] == 0 and rep["crossing_segments"]["after_repair"] == 0
    assert rep["root_offset"]["off_scalp"] == 0 and rep["root_offset"]["on_scalp"] > 3000
    assert set(rep["source_skin"]["chosen"][0]["groups"]) == HEAD_GROUPS
