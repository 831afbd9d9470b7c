"""Hair under a garment (issue 32, ``--under-hair``): MakeHuman's short02 cards retargeted by dresser from the base
head onto the heads of other bodies, and the fedora transferred onto those bodies over them. Crossings are counted
by the tests' own exact edge-triangle test (tests/crossings.py), both ways: hair edges through the hat's triangles
and the hat's edges through card triangles."""

from __future__ import annotations

import json

import numpy as np
import pytest

from crossings import edge_triangle_crossings
from dresser import Curves, io

BODIES = ["female_avg", "male_heavy"]


def _hair_crossings(hair_V, hair_F, hat_V, hat_F):
    """Hair edges through hat triangles plus hat edges through hair triangles (``hair_F`` (q, 3); a strand segment
    a-b as the degenerate triangle a-b-b, whose edge b-b crosses nothing)."""
    return (edge_triangle_crossings(hair_V, hair_F, hat_V, hat_F)[1].size
            + edge_triangle_crossings(hat_V, hat_F, hair_V, hair_F)[1].size)


@pytest.fixture(scope="module")
def worn(data, tmp_path_factory):
    """{body: (its head, short02 retargeted onto it: a file)}."""
    from dresser.hair import bind_hair

    ids = np.loadtxt(data / "heads/head_vertex_ids_in_hm08_base.txt", dtype=np.int64)
    base = io.read(data / "heads/mh_head_00_base.obj")
    binding = bind_hair(base, io.read(data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj"))
    folder = tmp_path_factory.mktemp("worn")
    out = {}
    for body in BODIES:
        head = base.with_points(io.read(data / f"bodies/{body}/body_skin.obj").V[ids])
        path = folder / f"short02_{body}.obj"
        io.write(path, binding.apply(head).hair)
        out[body] = (head, path)
    return out


def _run(data, body, *extra):
    from dresser.cli import main

    return main(["garment", "--source-body", str(data / "bodies/neutral_default/body_skin.obj"),
                 "--source-skeleton", str(data / "bodies/neutral_default/skeleton_default.json"),
                 "--target-body", str(data / f"bodies/{body}/body_skin.obj"),
                 "--target-skeleton", str(data / f"bodies/{body}/skeleton_default.json"), *extra])


@pytest.mark.parametrize("body", BODIES)
def test_a_hat_over_retargeted_hair_cards_leaves_no_hair_through_it(data, worn, body, tmp_path, capsys):
    hat = str(data / "garments/neutral_default/fedora.obj")
    _, hair_path = worn[body]
    code = _run(data, body, "--garment", hat, "-o", str(tmp_path / "hat.obj"), "--under-hair", str(hair_path),
                "--hair-out", str(tmp_path / "hair.obj"), "--report", str(tmp_path / "r.json"),
                "--report-html", str(tmp_path / "r.html"))
    assert code == 0, capsys.readouterr().err
    hair, pressed, out = io.read(hair_path), io.read(tmp_path / "hair.obj"), io.read(tmp_path / "hat.obj")
    # the hat sat through the hair before: the pressing had work to do
    assert _hair_crossings(hair.V, hair.F, out.V, out.F) > 100
    assert _hair_crossings(pressed.V, pressed.F, out.V, out.F) == 0
    # the same cards, only points moved; what the hat does not cover stays bit for bit (the hair below its opening)
    assert pressed.n_vertices == hair.n_vertices and np.array_equal(pressed.face_vertices, hair.face_vertices)
    moved = np.linalg.norm(pressed.V - hair.V, axis=1) > 0
    assert 0 < moved.sum() < hair.n_vertices
    assert not moved[hair.V[:, 1] < out.V[:, 1].min() - 0.1].any()
    # pressed toward the head, never into it: no hair point newly inside the skin (winding numbers of the body)
    import igl

    body_mesh = io.read(data / f"bodies/{body}/body_skin.obj")
    w0, w1 = (igl.fast_winding_number(body_mesh.V, body_mesh.F, np.ascontiguousarray(P)) for P in (hair.V, pressed.V))
    assert not ((w1 > 0.5) & ~(w0 > 0.5)).any()
    # the hat is the one the run without hair gives, byte for byte: the hair gives way, not the hat
    assert _run(data, body, "--garment", hat, "-o", str(tmp_path / "alone.obj")) == 0
    assert (tmp_path / "alone.obj").read_bytes() == (tmp_path / "hat.obj").read_bytes()
    rep = json.loads((tmp_path / "r.json").read_text())["under_hair"]
    assert rep["crossings_after"] == {"segments": 0, "garment_edges": 0} and rep["inside_skin"]["new"] == 0
    assert '"res-hair"' in (tmp_path / "r.html").read_text()
    assert "hair under it" in capsys.readouterr().out


def test_strands_under_a_hat_are_pressed_from_the_root_on(data, worn):
    """The same hair as strands (every card's edges as two-point curves, the end nearer the scalp first)."""
    from dresser.garment import bind_garment
    from dresser.garment.hair_layer import press_hair
    from dresser.geometry.surface import Surface

    body = "female_avg"
    cards = io.read(worn[body][1])
    E = np.unique(np.sort(np.concatenate([cards.F[:, [0, 1]], cards.F[:, [1, 2]], cards.F[:, [2, 0]]]), axis=1),
                  axis=0)
    target = io.read(data / f"bodies/{body}/body_skin.obj")
    skin = Surface.from_mesh(target)
    d = skin.distance(cards.V)
    E = np.where((d[E[:, 0]] <= d[E[:, 1]])[:, None], E, E[:, ::-1])
    strands = Curves(cards.V[E.ravel()], np.full(E.shape[0], 2))
    hat = bind_garment(io.read(data / "bodies/neutral_default/body_skin.obj"),
                       io.read(data / "bodies/neutral_default/skeleton_default.json"),
                       io.read(data / "garments/neutral_default/fedora.obj")).apply(
        target, io.read(data / f"bodies/{body}/skeleton_default.json")).garment
    segs = np.arange(strands.n_points).reshape(-1, 2)
    F = np.stack([segs[:, 0], segs[:, 1], segs[:, 1]], axis=1)
    assert _hair_crossings(strands.P, F, hat.V, hat.F) > 50
    P, counts = press_hair(strands, hat.V, hat.F, skin, 0.005)
    assert _hair_crossings(P, F, hat.V, hat.F) == 0
    on_scalp = skin.distance(strands.P) < 0.002  # roots on the scalp stay where they are
    assert on_scalp.sum() > 100 and np.array_equal(P[on_scalp], strands.P[on_scalp])
    assert counts["points_pressed"] > 50
    assert counts["inside_skin"]["new"] == 0


@pytest.mark.parametrize("extra, line", [
    (["--under-hair", "H", "H", "--hair-out", "a.obj"], "2 --under-hair for 1 --target-body"),
    (["--under-hair", "H"], "0 --hair-out for 1 --under-hair"),
    (["--hair-out", "a.obj"], "--hair-out is where --under-hair's pressed hair goes"),
    (["--under-hair", "H", "--hair-out", "hat.obj"], "hat.obj: written twice by this run"),
    (["--under-hair", "FAR", "--hair-out", "a.obj"], "far.obj"),
])
def test_under_hair_refuses_what_it_cannot_do_in_one_line(data, worn, tmp_path, capsys, monkeypatch, extra, line):
    monkeypatch.chdir(tmp_path)
    hair = str(worn["female_avg"][1])
    far = worn["female_avg"][1].with_name("far.obj")  # the hair of another scene, far off
    if not far.exists():
        h = io.read(hair)
        io.write(far, h.with_points(h.V + [1000.0, 0.0, 0.0]))
    extra = [hair if x == "H" else str(far) if x == "FAR" else x for x in extra]
    assert _run(data, "female_avg", "--garment", str(data / "garments/neutral_default/fedora.obj"), "-o", "hat.obj",
                *extra) == 2
    err = capsys.readouterr().err
    assert line in err and len(err.strip().splitlines()) == 1, err
    assert list(tmp_path.iterdir()) == []


def test_a_batch_row_wears_an_outfit_over_hair_and_resumes_only_with_the_hair_written(data, worn, tmp_path, capsys):
    from dresser.cli import main

    g = data / "garments/neutral_default"
    row = {"kind": "garment", "source_body": str(data / "bodies/neutral_default/body_skin.obj"),
           "source_skeleton": str(data / "bodies/neutral_default/skeleton_default.json"),
           "garment": f"{g / 'fedora.obj'};{g / 'shoes02.obj'}",
           "target_body": str(data / "bodies/female_avg/body_skin.obj"),
           "target_skeleton": str(data / "bodies/female_avg/skeleton_default.json"),
           "under_hair": str(worn["female_avg"][1]), "hair_out": "hair/short02.obj", "output": "{garment}_fa.obj"}
    jobs = tmp_path / "jobs.jsonl"
    jobs.write_text(json.dumps(row) + "\n")
    out = tmp_path / "out"
    assert main(["batch", str(jobs), "-o", str(out)]) == 0, capsys.readouterr().err
    hat, hair = io.read(out / "fedora_fa.obj"), io.read(out / "hair/short02.obj")
    assert (out / "shoes02_fa.obj").exists()
    assert _hair_crossings(hair.V, hair.F, hat.V, hat.F) == 0
    (out / "hair/short02.obj").unlink()
    assert main(["batch", str(jobs), "-o", str(out), "--resume"]) == 0
    assert "1 ran, 0 skipped" in capsys.readouterr().out
    assert (out / "hair/short02.obj").exists()
