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


def _bust(data, body_name, head):
    """A head-and-shoulders bust cut from a MakeHuman body: its quads above the head's chin minus 0.6 head heights."""
    body = io.read(data / f"bodies/{body_name}/body_skin.obj")
    ylo = head.V[:, 1].min() - 0.6 * np.ptp(head.V[:, 1])
    keep = (body.V[body.face_vertices, 1] > ylo).reshape(-1, 4).all(axis=1)
    used, local = np.unique(body.face_vertices.reshape(-1, 4)[keep], return_inverse=True)
    return Mesh(body.V[used], local.ravel(), np.full(int(keep.sum()), 4))


@pytest.mark.parametrize("direction", ["bust onto head", "head onto bust"])
def test_busts_and_heads_mixed(data, tmp_path, capsys, direction):
    """Hair cards authored on the base head: from a bust (of the neutral body) onto the wide head, and from the base
    head onto a bust of the heavy male body; the registration takes the part they share, the QA holds."""
    head = io.read(data / "heads/mh_head_00_base.obj")
    bust = tmp_path / "bust.obj"
    io.write(bust, _bust(data, "neutral_default" if direction == "bust onto head" else "male_heavy", head))
    src, tgt = ((bust, data / "heads/mh_head_05_wide_fat.obj") if direction == "bust onto head"
                else (data / "heads/mh_head_00_base.obj", bust))
    rep_path = tmp_path / "r.json"
    status = main(["-q", "hair", "--source-head", str(src), "--hair",
                   str(data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj"), "--target-head", str(tgt),
                   "-o", str(tmp_path / "out.obj"), "--report", str(rep_path)])
    assert status == 0, capsys.readouterr().err
    rep = json.loads(rep_path.read_text())
    rep = next(iter(rep.get("targets", {"one": rep}).values()))
    assert rep["penetrating_points"]["new"] == 0 and rep["crossing_segments"]["after_repair"] == 0
    assert rep["registration"]["check"]["passed"]


def test_long_hair_onto_a_bust_stays_outside_its_shoulders(data, tmp_path, capsys):
    """The full TressFX groom (tips on the neck) from its head onto a bust: nothing inside the bust, neck and
    shoulders included."""
    head = io.read(data / "heads/mh_head_00_base.obj")
    bust = tmp_path / "bust.obj"
    io.write(bust, _bust(data, "female_avg", head))
    out, rep_path = tmp_path / "free.tfx", tmp_path / "r.json"
    status = main(["-q", "hair", "--source-head", str(data / HEAD), "--hair",
                   str(data / "hair/tressfx_head_max4/hair_free_16_guide.tfx"), "--target-head", str(bust),
                   "-o", str(out), "--report", str(rep_path)])
    assert status == 0, capsys.readouterr().err
    rep = json.loads(rep_path.read_text())
    rep = next(iter(rep.get("targets", {"one": rep}).values()))
    assert rep["penetrating_points"]["new"] == 0 and rep["crossing_segments"]["after_repair"] == 0
    from dresser.geometry.surface import Surface

    skin = Surface.from_mesh(io.read(bust))
    P = io.read(out).P
    low = P[:, 1] < head.V[:, 1].min()  # below the chin: the neck and the shoulders the source head does not have
    assert low.sum() > 100 and not skin.inside(P[low]).any()


def _with_pieces(body, extra):
    """``body`` with more pieces appended (vertices after its own, faces after its own, one group each)."""
    V, fv, sizes = [body.V], [body.face_vertices], [body.face_sizes]
    old = body.face_sets.get("group")
    names = list(old.names) if old is not None else []
    index = [old.index if old is not None else np.full(body.n_faces, -1)]
    n = body.n_vertices
    for name, (P, F) in extra:
        V.append(P)
        fv.append(F.ravel() + n)
        sizes.append(np.full(F.shape[0], 3))
        index.append(np.full(F.shape[0], len(names)))
        names.append(name)
        n += P.shape[0]
    return Mesh(np.vstack(V), np.concatenate(fv), np.concatenate(sizes),
                face_sets={"group": FaceSet(tuple(names), np.concatenate(index))})


def test_a_body_delivered_with_eyes_and_another_body_gives_the_same_garment(data, tmp_path, capsys):
    """Bodies in garment (issue 15.1): the body file also holds two eyes inside the head and a whole second body
    beside it (as big as the first). The skin found by itself is the body the garment lies on; the result is the
    one-piece run's, and the command line says what was left out."""
    from dresser.garment import bind_garment

    src = io.read(data / "bodies/neutral_default/body_skin.obj")
    src_skel = io.read(data / "bodies/neutral_default/skeleton_default.json")
    tgt = io.read(data / "bodies/male_heavy/body_skin.obj")
    tgt_skel = io.read(data / "bodies/male_heavy/skeleton_default.json")
    suit = io.read(data / "garments/neutral_default/male_casualsuit02.obj")

    def pieces(body):
        top = body.V[np.argmax(body.V[:, 1])]
        eye = 0.12 * float(np.ptp(body.V[:, 0]))
        return [("eye_l", _ball(80, eye, top + [0.25, -1.0, 0.6])), ("eye_r", _ball(80, eye, top + [-0.25, -1.0, 0.6])),
                ("other_body", (body.V + [30.0, 0.0, 0.0], body.F))]

    src_x, tgt_x = _with_pieces(src, pieces(src)), _with_pieces(tgt, pieces(tgt))
    plain = bind_garment(src, src_skel, suit).apply(tgt, tgt_skel)
    binding = bind_garment(src_x, src_skel, suit)
    assert binding.body_skin["by"] == "garment vertices"
    chosen = binding.body_skin["chosen"]
    assert len(chosen) == 1 and chosen[0]["faces"] == src.n_faces
    assert len(binding.body_skin["left_out"]) == 3
    res = binding.apply(tgt_x, tgt_skel)
    assert np.abs(res.garment.V - plain.garment.V).max() < 1e-9 * float(np.ptp(tgt.V))
    assert res.report["body_garment_crossings"]["final"] == 0
    assert res.report["body_skin"]["left_out"]
    # the command line
    a, b = tmp_path / "src.obj", tmp_path / "tgt.obj"
    io.write(a, src_x)
    io.write(b, tgt_x)
    code = main(["garment", "--source-body", str(a), "--source-skeleton", str(data / "bodies/neutral_default/skeleton_default.json"),
                 "--target-body", str(b), "--target-skeleton", str(data / "bodies/male_heavy/skeleton_default.json"),
                 "--garment", str(data / "garments/neutral_default/male_casualsuit02.obj"), "-o", str(tmp_path / "out.obj"),
                 "--report", str(tmp_path / "r.json")])
    out = capsys.readouterr().out
    assert code == 0
    assert "left out" in out and "other_body" in out
    rep = json.loads((tmp_path / "r.json").read_text())
    assert rep["body_skin"]["chosen"][0]["faces"] == src.n_faces
    # a named group overrides: the second body chosen by name is refused as too far from the garment
    code = main(["garment", "--source-body", str(a), "--source-skeleton", str(data / "bodies/neutral_default/skeleton_default.json"),
                 "--target-body", str(b), "--target-skeleton", str(data / "bodies/male_heavy/skeleton_default.json"),
                 "--garment", str(data / "garments/neutral_default/male_casualsuit02.obj"), "-o", str(tmp_path / "out2.obj"),
                 "--body-group", "nosuchgroup"])
    assert code == 2 and "nosuchgroup" in capsys.readouterr().err
