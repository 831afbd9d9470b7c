"""Pages built from hostile names (issue 30.4): file names, group names and batch cells never run as code.

Only relative file paths become links (percent-encoded); JSON in a page cannot end or open an element; every page
carries a Content-Security-Policy that runs only the page's own scripts, named by their hashes. The browser tests
open such pages in headless Chromium (they skip without it, unless DRESSER_REQUIRE_BROWSER=1, where they fail).
"""

import base64
import hashlib
import json
import os
import re
from html.parser import HTMLParser
from urllib.parse import unquote

import numpy as np
import pytest

from dresser import Mesh, io
from dresser.report import files_page, write_page
from dresser.report.markup import content_security_policy, file_link, relative_href, script_json
from dresser.report.page import Layer, Page, Result

PWN = "window.__pwned=1"
NOT_LINKS = [
    "javascript:alert(1)//x.obj",
    "javascript:alert(document.domain)//x.obj",
    "JaVaScRiPt:alert(1)//x.obj",
    "  javascript:alert(1)//x.obj",
    "\t\n java\tscr\nipt:alert(1)//x.obj",
    "data:text/html,<script>window.__pwned=1</script>",
    "file:///etc/passwd",
    "http://evil.example/x.html",
    "//evil/x",
    " //evil/x",
    "/abs/x",
    "C:\\x",
    "C:x.html",
    "dir\\x.html",
    "",
]
# hostile, yet relative paths: they link, percent-encoded, to the file of that name
HOSTILE_PATHS = [
    "<!--<script>.obj",
    "</script><script>window.__pwned=1</script>",
    "\"'><img src=x onerror=window.__pwned=1>",
    "a#b?c=d&e.html",
    "dir/javascript:alert(1).html",
    "x\u2028y\u2029z.obj",
    "%2e%2e/x.html",
]
# legal file names on Linux (no '/'), for inputs copied under tmp_path
HOSTILE_FILES = ["<!--<script>.obj", "\"'><img src=x onerror=window.__pwned=1>.obj",
                 "<svg onload=window.__pwned=1>.obj", "javascript:alert(1)#x.obj"]
SAFE_HREF = re.compile(r"[A-Za-z0-9_.~/%-]*")


class Tags(HTMLParser):
    """Every start tag with its attributes, and the text, of an HTML fragment or page."""

    def __init__(self, text):
        super().__init__()
        self.tags, self.text = [], []
        self.feed(text)
        self.close()

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, dict(attrs)))

    def handle_data(self, data):
        self.text.append(data)


# -- links -------------------------------------------------------------------------------------------------------
@pytest.mark.parametrize("target", NOT_LINKS)
def test_anything_but_a_relative_path_is_shown_as_text(target):
    assert relative_href(target) is None
    out = file_link(target)
    parsed = Tags(out)
    assert parsed.tags == [] and "".join(parsed.text) == target


@pytest.mark.parametrize("target", HOSTILE_PATHS + ["hair/a b.obj.html", "../out/x.html", "r\u00e9sum\u00e9.html"])
def test_relative_paths_link_percent_encoded_and_show_escaped(target):
    href = relative_href(target)
    assert href is not None and SAFE_HREF.fullmatch(href)  # no ':', '#', '?', quote or '<' left in it
    assert unquote(href) == target  # the browser asks for the file of that very name
    parsed = Tags(file_link(target, text=target + " <b>"))
    assert parsed.tags == [("a", {"href": href})] and "".join(parsed.text) == target + " <b>"


# -- embedded JSON -----------------------------------------------------------------------------------------------
def test_embedded_json_cannot_end_or_open_anything_and_reads_back():
    value = {"names": NOT_LINKS + HOSTILE_PATHS, "n": [1, 2.5, None, True], "nested": {"<!--": "</script>"}}
    text = script_json(value)
    assert not set(text) & set("<>&\u2028\u2029")
    assert json.loads(text) == value


# -- the pages ---------------------------------------------------------------------------------------------------
def hostile_page(tmp_path):
    """A report page over small meshes copied under hostile file names, with hostile title, labels and report."""
    tri = Mesh.from_triangles(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]),
                              np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]]))
    paths = []
    for k, name in enumerate(HOSTILE_FILES):
        io.write(tmp_path / name, tri.with_points(tri.V + [1.5 * k, 0, 0]))
        paths.append(tmp_path / name)
    page = files_page(paths)
    page.subtitle = HOSTILE_PATHS[1]
    label = HOSTILE_PATHS[2]
    layer = Layer("</script>\"'", label, "mesh", tri.V + 5, tri.F)
    page.results.append(Result(HOSTILE_PATHS[0], [layer], [(HOSTILE_PATHS[1], HOSTILE_PATHS[2])],
                               {HOSTILE_PATHS[1]: NOT_LINKS}, [(HOSTILE_PATHS[1], label, np.arange(5.0), None)]))
    return page


def policy_of(text):
    m = re.match(r'<!doctype html>\s*<html[^>]*><head><meta http-equiv="Content-Security-Policy" content="([^"]*)">',
                 text)
    assert m, "the policy is not the first thing in <head>"
    return dict((d.split(" ", 1) + [""])[:2] for d in m.group(1).split("; "))


def sha256(text):
    return "'sha256-" + base64.b64encode(hashlib.sha256(text.encode()).digest()).decode() + "'"


def test_a_report_page_runs_only_its_own_scripts_and_its_scene_holds_the_names(tmp_path):
    text = hostile_page(tmp_path).html()
    assert text.lower().count("<script") == 3 and "<!--" not in text  # the data block, three.js, the viewer
    scene = json.loads(re.search(r'<script type="application/json" id="dresser-scene">(.*?)</script>', text,
                                 re.S).group(1))
    assert [L["label"] for L in scene["results"][0]["layers"]] == HOSTILE_FILES
    assert scene["results"][1]["label"] == HOSTILE_PATHS[0]
    policy = policy_of(text)
    scripts = re.findall(r"<script>(.*?)</script>", text, re.S)
    styles = re.findall(r"<style>(.*?)</style>", text, re.S)
    assert len(scripts) == 2 and len(styles) == 1
    assert policy["script-src"] == " ".join(sha256(s) for s in scripts)
    assert policy["style-src"] == sha256(styles[0])  # no style attribute needs 'unsafe-inline'
    assert policy["default-src"] == policy["base-uri"] == policy["form-action"] == "'none'"
    assert policy["img-src"] == "data:" and "unsafe" not in text.split("</head>")[0]
    assert not any(k == "style" or k.startswith("on") for _, attrs in Tags(text).tags for k in attrs)


def test_a_layer_colour_must_be_a_hex_colour():
    page = Page("t")
    page.source.append(Layer("a", "a", "points", np.zeros((1, 3)), color="red}body{display:none"))
    with pytest.raises(ValueError, match="not a hex colour"):
        page.html()


def batch_summary(out_dir):
    """A batch summary whose outputs, pages, errors and QA are hostile, as ``batch.run`` would record them."""
    from dresser.batch import page_path

    rows = []
    for k, name in enumerate(NOT_LINKS[:-1] + HOSTILE_PATHS + ["hair/ok.obj"]):
        page = os.path.relpath(page_path(out_dir / name), out_dir) if name and "\\" not in name else name + ".html"
        rows.append({"job": k, "kind": "hair", "status": "ok", "error": name, "output": name, "qa": {name: name},
                     "seconds": 0.1, "page": page})
    rows.append({"job": len(rows), "kind": "hair", "status": "ok", "error": "", "output": "direct.obj", "qa": {},
                 "seconds": 0.1, "page": NOT_LINKS[0]})
    return {"finished": len(rows), "chosen": len(rows), "counts": {"ok": len(rows)}, "ran": len(rows), "skipped": 0,
            "seconds": 1.0, "results": rows}


def demo_records():
    qa = {k: "<b>" for k in ("points", "new_penetrations", "inside_on_purpose", "crossing_segments", "roots_on_scalp",
                             "root_offset_max_rel", "length_ratio_over_scale", "inverted_tets",
                             "hair_points_in_inverted_tets", "seconds")}
    names = NOT_LINKS[:-1] + HOSTILE_PATHS
    return [{"label": n, "source_head": n, "target_head": n, "output": n, "report": n + ".report.json",
             "page": names[-1 - k], "qa": qa, "kind": n, "headline": {n: n, "points": "<b>"}}
            for k, n in enumerate(names)]


def overview_pages(tmp_path):
    from dresser import batch, demo

    return {"batch": batch._page(batch_summary(tmp_path)), "demo": demo._page(demo_records(), 1.0)}


@pytest.mark.parametrize("which", ["batch", "demo"])
def test_overview_pages_link_only_relative_paths_and_run_no_script(tmp_path, which):
    text = overview_pages(tmp_path)[which]
    policy = policy_of(text)
    assert policy["script-src"] == "'none'" and "<script" not in text.lower() and "<!--" not in text
    assert policy["style-src"] == sha256(re.search(r"<style>(.*?)</style>", text, re.S).group(1))
    tags = Tags(text).tags
    hrefs = [a["href"] for t, a in tags if t == "a"]
    assert hrefs and all(SAFE_HREF.fullmatch(h) and not h.startswith("/") for h in hrefs)  # no ':', no scheme
    assert all(k in ("href", "class", "lang", "charset", "http-equiv", "content") for _, a in tags for k in a)


def test_the_policy_of_a_page_without_scripts_runs_none():
    assert "script-src 'none'" in content_security_policy(styles=["p{}"])
    assert "style-src 'unsafe-inline'" in content_security_policy(style_attributes=True)


# -- in the browser ----------------------------------------------------------------------------------------------
# runs before any of the page's own scripts: records policy violations and turns dialogs into a mark
PROBE = """window.__violations = [];
document.addEventListener('securitypolicyviolation', (e) => window.__violations.push(e.effectiveDirective));
for (const f of ['alert', 'confirm', 'prompt', 'print']) window[f] = () => { window.__pwned = 'dialog'; };"""
LINKS = "[...document.querySelectorAll('a')].map((a) => [a.getAttribute('href'), a.href])"
HANDLERS = ("[...document.querySelectorAll('*')].flatMap((el) => [...el.attributes].map((a) => a.name))"
            ".filter((n) => n.startsWith('on'))")
COMPLETE = "document.readyState === 'complete'"


@pytest.fixture(scope="module")
def chromium():
    from dresser.report.render import find_chromium

    exe = find_chromium()
    if not exe:
        if os.environ.get("DRESSER_REQUIRE_BROWSER") == "1":
            pytest.fail("DRESSER_REQUIRE_BROWSER=1 but no Chromium is installed")
        pytest.skip("no Chromium installed (Debian package 'chromium')")
    return exe


def probe(browser):
    browser.call("Page.addScriptToEvaluateOnNewDocument", session=True, source=PROBE)


def nothing_ran(b):
    assert b.evaluate("typeof window.__pwned") == "undefined"
    assert "Page.javascriptDialogOpening" not in b._events
    assert b.evaluate(HANDLERS) == [] and b.evaluate("document.images.length") == 0


def test_hostile_names_in_a_report_page_stay_text_in_the_browser(chromium, tmp_path):
    from dresser.report.render import Browser

    page = hostile_page(tmp_path)
    write_page(tmp_path / "report.html", page)
    with Browser(size=(900, 600)) as b:
        probe(b)
        b.open(tmp_path / "report.html")  # waits for the viewer's first frame
        nothing_ran(b)
        assert b.evaluate("window.__violations") == []
        assert b.evaluate("document.scripts.length") == 3
        assert b.evaluate("document.title") == page.title
        assert b.evaluate("document.querySelector('header p').textContent") == HOSTILE_PATHS[1]
        labels = b.evaluate("[...document.querySelectorAll('#controls label')].map((l) => l.textContent.trim())")
        assert set(HOSTILE_FILES) | {HOSTILE_PATHS[2]} <= set(labels)
        assert {"file-0", "file-3", "</script>\"'"} <= set(b.evaluate("window.dresserViewer.layers()"))
        b.evaluate("window.dresserViewer.setLayer(\"</script>\\\"'\", false)")  # a quote in an id is no selector
        b.evaluate("document.getElementById('result').value = '1';"
                   "document.getElementById('result').dispatchEvent(new Event('change'))")
        assert b.evaluate("document.querySelector('section[data-result=\"1\"] h2').textContent") == HOSTILE_PATHS[0]
        nothing_ran(b)
        errors = list(b.console)
    assert errors == []


def test_markup_smuggled_into_a_report_page_is_refused_by_its_policy(chromium, tmp_path):
    """Were an escaping step ever lost, the hash policy would still run only the page's own two scripts."""
    from dresser.report.render import READY, Browser

    page = Page("smuggled")
    page.source.append(Layer("a", "a", "mesh", np.eye(3), np.array([[0, 1, 2]])))
    smuggled = (f"<script>{PWN}</script><img src=x onerror=\"{PWN}\"><div id=\"bait\" onclick=\"{PWN}\">x</div>"
                f"<a id=\"js\" href=\"javascript:{PWN}\">x</a>")
    (tmp_path / "p.html").write_text(page.html().replace("<header>", smuggled + "<header>"))
    with Browser(size=(800, 600)) as b:
        probe(b)
        b.open(tmp_path / "p.html", ready=f"({READY}) && window.__violations.length >= 3")
        before = b.evaluate("window.__violations.length")
        b.evaluate("document.getElementById('bait').click(); document.getElementById('js').click()")
        b.wait_for(f"window.__violations.length > {before}")  # the javascript: link, refused
        assert b.evaluate("typeof window.__pwned") == "undefined"
        assert b.evaluate("document.documentElement.dataset.ready") == "1"  # the page's own viewer ran
        violated = b.evaluate("window.__violations")
    assert {"script-src-elem", "script-src-attr", "img-src"} <= set(violated[:before])
    assert violated[-1] == "script-src-elem"


@pytest.mark.parametrize("which", ["batch", "demo"])
def test_overview_pages_in_the_browser_link_only_relative_files(chromium, tmp_path, which):
    from dresser.report.render import Browser

    text = overview_pages(tmp_path)[which]
    (tmp_path / "index.html").write_text(text)
    folder = tmp_path.resolve().as_uri() + "/"
    with Browser(size=(1000, 700)) as b:
        probe(b)
        b.open(tmp_path / "index.html", ready=COMPLETE)
        nothing_ran(b)
        assert b.evaluate("window.__violations") == []
        links = b.evaluate(LINKS)
        names = b.evaluate("[...document.querySelectorAll('.card h2')].map((h) => h.textContent)")
        errors = list(b.console)
    assert errors == []
    assert links and all(":" not in href and url.startswith("file:///") for href, url in links)
    # every link stays in the page's folder, except an output the job file put outside it (a relative ../ path)
    assert all(url.startswith(folder) or href.startswith("../") for href, url in links)
    shown = "\n".join(names)
    assert all(n in shown for n in NOT_LINKS[:-1] + HOSTILE_PATHS)  # the names are shown, as they are


def test_a_real_run_with_hostile_file_and_group_names_makes_a_page_that_runs_only_its_own_scripts(chromium,
                                                                                                tmp_path):
    """``dresser hair --report-html`` on a head whose file and skin group have hostile names, and a groom whose file
    name does: the page shows them as text (the report's own JSON among it) and runs nothing but the viewer."""
    import sys
    from pathlib import Path

    from dresser import Curves
    from dresser.cli import main
    from dresser.report.render import Browser

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
    import fuzz

    group = "</script><script>window.__pwned=1</script><!--"
    V, F = fuzz._sphere(300)
    text = "".join(f"v {x:.9g} {y:.9g} {z:.9g}\n" for x, y, z in V) + f"g {group}\n" + "".join(
        f"f {a + 1} {b + 1} {c + 1}\n" for a, b, c in F)
    head, target = tmp_path / HOSTILE_FILES[0], tmp_path / HOSTILE_FILES[1]
    head.write_text(text)
    io.write(target, io.read(head).with_points(V * np.array([1.2, 1.0, 1.1])))
    top = np.flatnonzero(V[:, 1] > 0.4)[:20]
    d = V[top] / np.linalg.norm(V[top], axis=1, keepdims=True)
    P = (V[top][:, None] + (0.02 + np.linspace(0, 0.5, 5))[None, :, None] * d[:, None]).reshape(-1, 3)
    hair = tmp_path / ("<svg onload=window.__pwned=1>" + ".tfx")
    io.write(hair, Curves(P, np.full(top.size, 5)), ascii=True)
    page = tmp_path / "report.html"
    assert main(["-q", "hair", "--source-head", str(head), "--hair", str(hair), "--target-head", str(target),
                 "--head-group", group, "-o", str(tmp_path / "out.tfx"), "--report-html", str(page)]) == 0
    with Browser(size=(900, 600)) as b:
        probe(b)
        b.open(page)
        nothing_ran(b)
        assert b.evaluate("window.__violations") == [] and b.evaluate("document.scripts.length") == 3
        shown = b.evaluate("document.body.textContent")  # the full QA report (JSON) is folded away: not innerText
        assert group in shown and hair.name in shown
        nothing_ran(b)
