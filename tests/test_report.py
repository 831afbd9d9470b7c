"""HTML QA reports (without a browser): self-contained pages, the scene they carry, colours, histograms, CLI."""

import base64
import hashlib
import json
import re
from html.parser import HTMLParser
from importlib import resources
from pathlib import Path

import numpy as np
import pytest

from dresser import io
from dresser.cli import main
from dresser.report import files_page, write_page
from dresser.report.page import Layer, Page, Result, clearance_coloring, histogram_svg

ROOT = Path(__file__).resolve().parents[1]
PAGES = ("short02_cards.html", "tressfx_front.html", "casualsuit.html")


def scene_of(text):
    m = re.search(r'<script type="application/json" id="dresser-scene">(.*?)</script>', text, re.S)
    assert m, "no scene in the page"
    return json.loads(m.group(1))


def decode(scene, layer):
    lo, hi = np.array(layer["box"][0]), np.array(layer["box"][1])
    q = np.frombuffer(base64.b64decode(layer["pos"]), "<u2").reshape(-1, 3)
    P = lo + q * (hi - lo) / 65535
    idx = None
    if "index" in layer:
        idx = np.frombuffer(base64.b64decode(layer["index"]), "<u2" if layer["index_type"] == "u16" else "<u4")
    return P, idx


class Refs(HTMLParser):
    def __init__(self):
        super().__init__()
        self.refs, self.tags, self.csp = [], [], None

    def handle_starttag(self, tag, attrs):
        a = dict(attrs)
        self.tags.append(tag)
        self.refs += [v for k, v in attrs if k in ("src", "href", "action", "srcset", "poster")]
        if tag == "meta" and a.get("http-equiv", "").lower() == "content-security-policy":
            self.csp = a["content"]


def test_vendored_three_matches_its_manifest_and_build_inputs():
    vendor = resources.files("dresser") / "report" / "vendor"
    manifest = json.loads((vendor / "MANIFEST.json").read_text())
    data = (vendor / manifest["file"]).read_bytes()
    assert hashlib.sha256(data).hexdigest() == manifest["sha256"]
    assert "MIT" in (vendor / "LICENSE.three.txt").read_text() and b"@license" in data
    pkg = json.loads((ROOT / "tools/viewer/package.json").read_text())
    lock = json.loads((ROOT / "tools/viewer/package-lock.json").read_text())
    assert pkg["devDependencies"] == {"esbuild": manifest["esbuild"], "three": manifest["three"]}
    assert lock["packages"]["node_modules/three"]["version"] == manifest["three"]
    assert (ROOT / manifest["entry"]).exists()


@pytest.mark.parametrize("name", PAGES)
def test_demo_pages_are_self_contained_and_carry_the_reported_numbers(demo_dir, name):
    out, _ = demo_dir
    text = (out / name).read_text()
    refs = Refs()
    refs.feed(text)
    assert refs.csp and "default-src 'none'" in refs.csp  # the browser refuses any request
    assert refs.refs == [] and "link" not in refs.tags and "iframe" not in refs.tags
    assert len(text) < 4_000_000
    scene = scene_of(text)
    summary = json.loads((out / "summary.json").read_text())
    recs = [r for r in summary["results"] if r["page"] == name]
    assert len(scene["results"]) == len(recs)
    for res, rec in zip(scene["results"], recs):
        layers = {L["id"]: L for L in res["layers"]}
        report = json.loads((out / rec["report"]).read_text())
        result = io.read(out / rec["output"])
        main_layer = layers.get("res-hair", layers.get("res-garment"))
        P, idx = decode(scene, main_layer)
        full = result.P if hasattr(result, "P") else result.V
        span = np.subtract(main_layer["box"][1], main_layer["box"][0])
        assert P.shape == full.shape  # the demo grooms are small enough to show every point
        assert np.abs(P - full).max() <= span.max() / 65535  # quantized for display: within half a step
        if "res-garment" in layers:
            assert layers["res-inside"]["n"] == report["penetrating_vertices"]["final"]
            assert np.array_equal(idx.reshape(-1, 3), result.F)
        else:
            assert layers["res-inside"]["n"] == report["penetrating_points"]["new"]
            assert layers["res-tucked"]["n"] == report["penetrating_points"]["source"]
        assert set(main_layer["colors"]) == set(scene["colorings"])
        for b64 in main_layer["colors"].values():
            assert len(base64.b64decode(b64)) == 3 * main_layer["n"]
    assert text.count("<svg") == 3 * len(recs) + (len(recs) if name == "casualsuit.html" else 0)


def test_page_is_byte_deterministic_and_quantization_is_bounded(tmp_path):
    rng = np.random.default_rng(3)
    V = rng.normal(size=(500, 3)) * [1, 2, 0.5]
    F = rng.integers(0, 500, size=(300, 3))

    def page():
        p = Page("t")
        p.source.append(Layer("a", "a", "mesh", V, F))
        p.colorings = {"clearance": clearance_coloring(0.1)}
        L = Layer("b", "b", "lines", V + 5, np.stack([np.arange(499), np.arange(1, 500)], 1))
        L.values = {"clearance": V[:, 0]}
        p.results.append(Result("r", [L], [("x", 1.5)], {"k": [1, 2]}, [("h", "x", V[:, 0], 0.0)]))
        return p

    write_page(tmp_path / "a.html", page())
    write_page(tmp_path / "b.html", page())
    assert (tmp_path / "a.html").read_bytes() == (tmp_path / "b.html").read_bytes()
    scene = scene_of((tmp_path / "a.html").read_text())
    layer = scene["source"]["layers"][0]
    P, idx = decode(scene, layer)
    step = np.subtract(layer["box"][1], layer["box"][0]) / 65535
    assert np.all(np.abs(P - V) <= step / 2 + 1e-12)
    assert np.array_equal(idx.reshape(-1, 3), F)


def test_clearance_colours_follow_their_breaks():
    c = clearance_coloring(1.0)
    rgb = c.rgb([-5.0, -1.0, 0.0, 2.0, 9.0])
    assert rgb[0].tolist() == rgb[1].tolist() == [0xb2, 0x18, 0x2b]  # inside: red, clamped
    assert rgb[2].tolist() == [0xfd, 0xdb, 0xc7]
    assert rgb[3].tolist() == rgb[4].tolist() == [0x21, 0x66, 0xac]
    legend = c.legend()
    assert legend["stops"][0][0] == 0 and legend["stops"][-1][0] == 1


def test_histogram_counts_every_value_and_says_what_it_clipped():
    v = np.concatenate([np.linspace(0, 1, 1000), [50.0]])
    svg = histogram_svg("t", "x", v)
    assert "n 1001" in svg and "1 outside the axis" in svg
    heights = [float(h) for h in re.findall(r'<rect [^>]*height="([0-9.]+)"', svg)]
    assert len(heights) == 40 and max(heights) > 0
    assert "no values" in histogram_svg("t", "x", [np.nan])


def test_hair_and_garment_report_html_from_the_cli(data, tmp_path, capsys):
    heads = data / "heads"
    args = ["hair", "--source-head", str(heads / "mh_head_00_base.obj"), "--target-head",
            str(heads / "mh_head_05_wide_fat.obj"), str(heads / "mh_head_07_child.obj"), "--energy", "laplacian",
            "--hair", str(data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj"), "-o",
            str(tmp_path / "{target}.obj"), "--report-html", str(tmp_path / "r_{target}.html")]
    assert main(args) == 0
    for t in ("mh_head_05_wide_fat", "mh_head_07_child"):
        scene = scene_of((tmp_path / f"r_{t}.html").read_text())
        assert [r["label"] for r in scene["results"]] == [t]
    assert main(args[:-1] + [str(tmp_path / "all.html")]) == 0
    scene = scene_of((tmp_path / "all.html").read_text())
    assert [r["label"] for r in scene["results"]] == ["mh_head_05_wide_fat", "mh_head_07_child"]
    assert "report page:" in capsys.readouterr().out


def test_report_html_paths_are_checked_before_any_work(data, tmp_path, capsys):
    heads = data / "heads"
    hair = data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj"
    base = ["hair", "--source-head", str(heads / "mh_head_00_base.obj"), "--target-head",
            str(heads / "mh_head_05_wide_fat.obj"), "--hair", str(hair), "-o", str(tmp_path / "o.obj")]
    assert main(base + ["--report-html", str(hair)]) == 2
    assert "refusing to overwrite an input" in capsys.readouterr().err
    assert main(base + ["--report-html", str(tmp_path / "missing" / "r.html")]) == 2
    assert "does not exist" in capsys.readouterr().err
    assert main(base + ["--report", str(tmp_path / "missing" / "r.json")]) == 2
    assert list(tmp_path.iterdir()) == []  # nothing written


@pytest.mark.parametrize("extra, message", [
    (["--size", "12x9000"], "expected WIDTHxHEIGHT"),
    (["--size", "big"], "expected WIDTHxHEIGHT"),
])
def test_render_rejects_bad_arguments_in_one_line(data, tmp_path, capsys, extra, message):
    assert main(["render", str(data / "heads/mh_head_00_base.obj"), "-o", str(tmp_path / "x.png"), *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and err.count("\n") == 1
    assert not (tmp_path / "x.png").exists()


def test_render_wants_a_png_name_and_an_existing_page(data, tmp_path, capsys):
    assert main(["render", str(data / "heads/mh_head_00_base.obj"), "-o", str(tmp_path / "x.jpg")]) == 2
    assert "name it .png" in capsys.readouterr().err
    assert main(["render", str(tmp_path / "nope.html"), "-o", str(tmp_path / "x.png")]) == 2
    assert "nope.html" in capsys.readouterr().err


def test_files_page_draws_meshes_and_curves(data):
    page = files_page([data / "hair/tressfx_head_max4/hair_front_16_guide.tfx", data / "heads/mh_head_00_base.obj"])
    scene = page._scene()
    kinds = [L["kind"] for L in scene["results"][0]["layers"]]
    assert kinds == ["strands", "mesh"]


def test_big_grooms_show_whole_strands_and_say_so():
    from dresser.geometry.pieces import PieceStructure
    from dresser.model import Curves
    from dresser.report.hair_page import _display_strands

    counts = np.full(1000, 10)
    counts[::7] = 3
    P = np.random.default_rng(0).normal(size=(int(counts.sum()), 3))
    s = PieceStructure.of(Curves(P, counts))
    pts, shown, k = _display_strands(s, P.shape[0], P.shape[0] // 4)
    assert k == 5 and shown.size == 200 and shown.sum() == pts.size
    assert np.array_equal(np.unique(s.piece[pts]), np.arange(0, 1000, 5))  # every 5th strand, all its points
    pts, shown, k = _display_strands(s, P.shape[0], P.shape[0])
    assert k == 1 and pts.size == P.shape[0] and np.array_equal(shown, counts)


def test_files_page_leaves_unused_vertices_out_of_the_picture(tmp_path):
    from dresser import Mesh

    V = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [100.0, 100, 100]])  # the last vertex is in no face
    path = tmp_path / "tri.obj"
    io.write(path, Mesh.from_triangles(V, np.array([[0, 1, 2]])))
    layer = files_page([path])._scene()["results"][0]["layers"][0]
    assert layer["n"] == 3 and layer["box"][1][0] <= 1.0
