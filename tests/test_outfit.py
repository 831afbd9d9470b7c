"""Outfits (issue 32): garments worn together transferred as one, stiff pieces kept stiff. Crossings are counted by
the tests' own exact edge-triangle test (tests/crossings.py), not the pipeline's report."""

from __future__ import annotations

import json

import igl
import numpy as np
import pytest

from crossings import body_garment_crossings, self_crossings
from dresser import io
from dresser.geometry.normals import face_normals

BODIES = ["female_avg", "male_avg", "male_heavy"]


@pytest.fixture(scope="module")
def source(data):
    return (io.read(data / "bodies/neutral_default/body_skin.obj"),
            io.read(data / "bodies/neutral_default/skeleton_default.json"))


def _garment(data, body, name):
    return io.read(data / f"garments/{body}/{name}.obj")


def _between(A, FA, B, FB):
    """Edge-triangle crossings between two garments, both ways (the test's own count)."""
    return sum(body_garment_crossings(A, FA, B, FB))


def _p95(G, V):
    a = np.degrees(np.arccos(np.clip((face_normals(G.V, G.F) * face_normals(np.ascontiguousarray(V), G.F)).sum(1),
                                     -1.0, 1.0)))
    return float(np.percentile(a, 95))


@pytest.fixture(scope="module")
def outfit_binding(data, source):
    from dresser.garment import bind_garment

    garments = [_garment(data, "neutral_default", n) for n in ("male_casualsuit04", "shoes02")]
    return garments, bind_garment(*source, garments)


@pytest.mark.parametrize("body", BODIES)
def test_shoes_and_suit_worn_together_cross_no_more_than_the_source_nor_makehumans_fit(data, outfit_binding, body):
    garments, binding = outfit_binding
    suit, shoes = garments
    tgt = io.read(data / f"bodies/{body}/body_skin.obj")
    res = binding.apply(tgt, io.read(data / f"bodies/{body}/skeleton_default.json"))
    out_suit, out_shoes = binding.split(res, garments)
    src_pair = _between(suit.V, suit.F, shoes.V, shoes.F)
    mh = [_garment(data, body, n) for n in ("male_casualsuit04", "shoes02")]
    mh_pair = _between(mh[0].V, suit.F, mh[1].V, shoes.F)
    pair = _between(out_suit.V, suit.F, out_shoes.V, shoes.F)
    print(f"\nsuit04 + shoes02 on {body}: crossings between them {pair} (source {src_pair}, MakeHuman {mh_pair})")
    assert pair <= src_pair and pair <= mh_pair
    for g, out in ((suit, out_suit), (shoes, out_shoes)):  # each garment's own guarantees
        assert sum(body_garment_crossings(tgt.V, tgt.F, out.V, g.F)) == 0
        assert int((igl.winding_number(tgt.V, tgt.F, np.ascontiguousarray(out.V)) > 0.5).sum()) == 0
        assert self_crossings(out.V, g.F) <= self_crossings(g.V, g.F)
        assert np.array_equal(out.face_vertices, g.face_vertices) and out.n_vertices == g.n_vertices
    rep = res.report  # the report's own figures say the same
    assert [p["crossings"]["final"] for p in rep["garment_pairs"]] == [pair]
    assert rep["garment_pairs"][0]["crossings"]["source"] == src_pair
    assert rep["layer_order"][0]["a_over_b"] > 10 * rep["layer_order"][0]["b_over_a"]  # the trousers over the shoes


@pytest.mark.parametrize("body", BODIES)
@pytest.mark.parametrize("name", ["shoes02", "fedora"])
def test_stiff_pieces_keep_their_shape_better_than_makehumans_fit(data, source, name, body):
    from dresser.garment import bind_garment

    G = _garment(data, "neutral_default", name)
    binding = bind_garment(*source, G)
    assert binding.rigid.count == (2 if name.startswith("shoes") else 1)  # each shoe a piece of its own
    tgt = io.read(data / f"bodies/{body}/body_skin.obj")
    res = binding.apply(tgt, io.read(data / f"bodies/{body}/skeleton_default.json"))
    ours, peer = _p95(G, res.garment.V), _p95(G, _garment(data, body, name).V)
    print(f"\n{name} on {body}: p95 normal deviation {ours:.2f} (MakeHuman {peer:.2f}) deg")
    assert ours <= peer
    assert all(p["placed"] for p in res.report["rigid_pieces"])
    assert sum(body_garment_crossings(tgt.V, tgt.F, res.garment.V, G.F)) == 0


def test_a_suit_has_no_stiff_piece_and_rigid_none_keeps_cloth(data, source):
    from dresser.garment import bind_garment

    suit = _garment(data, "neutral_default", "male_casualsuit04")
    assert bind_garment(*source, suit).rigid.count == 0
    assert bind_garment(*source, _garment(data, "neutral_default", "fedora"), rigid="none").rigid.count == 0


def _cli(data, tmp_path, *extra):
    from dresser.cli import main

    return main(["garment", "--source-body", str(data / "bodies/neutral_default/body_skin.obj"),
                 "--source-skeleton", str(data / "bodies/neutral_default/skeleton_default.json"),
                 "--target-body", str(data / "bodies/male_heavy/body_skin.obj"),
                 "--target-skeleton", str(data / "bodies/male_heavy/skeleton_default.json"), *extra])


def test_cli_outfit_writes_a_file_per_garment_and_one_report_with_every_pair(data, tmp_path, capsys):
    suit, shoes = (str(data / f"garments/neutral_default/{n}.obj") for n in ("male_casualsuit04", "shoes02"))
    code = _cli(data, tmp_path, "--garment", suit, shoes, "-o", str(tmp_path / "{garment}_on_heavy.obj"),
                "--report", str(tmp_path / "r.json"), "--report-html", str(tmp_path / "r.html"))
    assert code == 0, capsys.readouterr().err
    page = (tmp_path / "r.html").read_text()  # each garment its own layer, and where they cross marked
    assert all(f'"{layer}"' in page for layer in ("res-garment-1", "res-garment-2", "src-garment-2", "res-between-x"))
    rep = json.loads((tmp_path / "r.json").read_text())
    assert [g["garment"] for g in rep["garments"]] == [suit, shoes]
    assert rep["garment_pairs"][0]["a"] == suit and rep["garment_pairs"][0]["b"] == shoes
    for name, g in (("male_casualsuit04", suit), ("shoes02", shoes)):
        out = io.read(tmp_path / f"{name}_on_heavy.obj")
        src = io.read(g)
        assert out.n_vertices == src.n_vertices and np.array_equal(out.face_vertices, src.face_vertices)
    assert "2 garments; crossings between them" in capsys.readouterr().out


@pytest.mark.parametrize("extra, line", [
    (["-o", "one.obj"], "with 2 garments, give a folder or a pattern with {garment}"),
    (["-o", "{garment}.obj", "--layers", "jeans"], "--layers jeans: names no garment of --garment"),
])
def test_cli_outfit_refuses_what_it_cannot_do_in_one_line(data, tmp_path, capsys, monkeypatch, extra, line):
    monkeypatch.chdir(tmp_path)
    suit, shoes = (str(data / f"garments/neutral_default/{n}.obj") for n in ("male_casualsuit04", "shoes02"))
    assert _cli(data, tmp_path, "--garment", suit, shoes, *extra) == 2
    err = capsys.readouterr().err
    assert line in err and len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_the_user_layer_order_decides_the_pairs_between_garments(data, source):
    from dresser.garment import bind_garment

    garments = [_garment(data, "neutral_default", n) for n in ("male_casualsuit04", "shoes02")]
    auto = bind_garment(*source, garments)
    told = bind_garment(*source, garments, layers=[0, 1])  # inner to outer: the suit under the shoes everywhere
    from dresser.garment.outfit import layer_order

    assert layer_order(auto)[0]["a_over_b"] > layer_order(auto)[0]["b_over_a"]
    row = layer_order(told)[0]
    assert row["a_over_b"] == 0 and row["b_over_a"] == told.layers.vertex.size - _within(told)


def _within(binding):
    """Layer pairs within one garment."""
    L, owner = binding.layers, binding.owner
    return int((owner[L.vertex] == owner[binding.garment.F[L.face, 0]]).sum())


@pytest.fixture(scope="module")
def fine_suit(data, source):
    """male_worksuit01 subdivided once (14519 vertices): a multi-layer suit at a finer resolution than the body."""
    import sys
    from pathlib import Path

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    from garment import subdivide

    from dresser.garment import bind_garment

    G = subdivide(_garment(data, "neutral_default", "male_worksuit01"))
    return G, bind_garment(*source, G)


@pytest.mark.parametrize("body", ["female_avg", "male_heavy"])
def test_a_finer_layered_suit_crosses_itself_no_more_than_its_source(data, fine_suit, body):
    """Issue 32.3: the contacts' penalty follows the garment's resolution, so a fine suit does not kink into the
    layer beside it (at the former fixed weight: 344 and 242 self-intersections where the source has 227)."""
    G, binding = fine_suit
    tgt = io.read(data / f"bodies/{body}/body_skin.obj")
    res = binding.apply(tgt, io.read(data / f"bodies/{body}/skeleton_default.json"))
    ours, src = self_crossings(res.garment.V, G.F), self_crossings(G.V, G.F)
    print(f"\nworksuit01 subdivided on {body}: self-intersections {ours} (source {src})")
    assert ours <= src
    assert sum(body_garment_crossings(tgt.V, tgt.F, res.garment.V, G.F)) == 0


def test_a_batch_row_with_several_garments_writes_what_the_single_run_writes_and_resumes(data, tmp_path, capsys):
    """An outfit in a batch row: the garment cell holds the garments separated by ';', the output a {garment}
    pattern; every file is byte-identical to the single command's, and --resume skips the row."""
    import csv

    from dresser.cli import main

    g = data / "garments/neutral_default"
    b = data / "bodies"
    with open(tmp_path / "jobs.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["kind", "source_body", "source_skeleton", "garment", "target_body",
                                          "target_skeleton", "output"])
        w.writeheader()
        w.writerow({"kind": "garment", "source_body": b / "neutral_default/body_skin.obj",
                    "source_skeleton": b / "neutral_default/skeleton_default.json",
                    "garment": f"{g / 'male_casualsuit04.obj'};{g / 'shoes02.obj'}",
                    "target_body": b / "female_avg/body_skin.obj",
                    "target_skeleton": b / "female_avg/skeleton_default.json", "output": "fem/{garment}.obj"})
    assert main(["batch", str(tmp_path / "jobs.csv"), "-o", str(tmp_path / "out")]) == 0, capsys.readouterr().err
    code = main(["garment", "--source-body", str(b / "neutral_default/body_skin.obj"), "--source-skeleton",
                 str(b / "neutral_default/skeleton_default.json"), "--garment", str(g / "male_casualsuit04.obj"),
                 str(g / "shoes02.obj"), "--target-body", str(b / "female_avg/body_skin.obj"), "--target-skeleton",
                 str(b / "female_avg/skeleton_default.json"), "-o", str(tmp_path / "single_{garment}.obj")])
    assert code == 0
    for name in ("male_casualsuit04", "shoes02"):
        assert (tmp_path / f"out/fem/{name}.obj").read_bytes() == (tmp_path / f"single_{name}.obj").read_bytes()
    assert "1 jobs: 1 ok" in capsys.readouterr().out
    assert main(["batch", str(tmp_path / "jobs.csv"), "-o", str(tmp_path / "out"), "--resume"]) == 0
    assert "0 ran, 1 skipped (resumed)" in capsys.readouterr().out


def test_an_outfit_binding_saved_and_loaded_gives_the_same_bytes_and_is_checked(data, tmp_path, capsys):
    """An outfit's saved binding (the joined garment, the owner of every vertex, the stiff pieces) is loaded back by
    a run with the same garments and gives the same files; a run with other garments or another layer order is
    refused in one line."""
    suit, shoes = (str(data / f"garments/neutral_default/{n}.obj") for n in ("male_casualsuit04", "shoes02"))
    binding = str(tmp_path / "b.npz")
    assert _cli(data, tmp_path, "--garment", suit, shoes, "-o", str(tmp_path / "a_{garment}.obj"), "--save-binding",
                binding) == 0
    assert _cli(data, tmp_path, "--garment", suit, shoes, "-o", str(tmp_path / "b_{garment}.obj"), "--binding",
                binding) == 0
    for name in ("male_casualsuit04", "shoes02"):
        assert (tmp_path / f"a_{name}.obj").read_bytes() == (tmp_path / f"b_{name}.obj").read_bytes()
    capsys.readouterr()
    for extra, line in ((["--garment", suit], "was made with a garment 2, which this run does not give"),
                        (["--garment", suit, shoes, "--layers", "shoes02", "male_casualsuit04"],
                         "was made with layers None")):
        assert _cli(data, tmp_path, *extra, "-o", str(tmp_path / "c_{garment}.obj"), "--binding", binding) == 2
        err = capsys.readouterr().err
        assert line in err and len(err.strip().splitlines()) == 1
