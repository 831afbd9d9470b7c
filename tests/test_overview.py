"""The overview page of ``dresser demo`` and ``dresser batch`` (issue 31.3): a card per result with its numbers, its
relative links and a picture of its report page; no script, a strict policy, every name escaped, and in a browser it
opens offline, its pictures decode and it fits a laptop screen. The browser tests skip without Chromium, unless
DRESSER_REQUIRE_BROWSER=1, where they fail.
"""

import base64
import html
import json
import re

import numpy as np
from test_pages_hostile import chromium  # noqa: F401 (the fixture: skips without Chromium)
from test_pages_hostile import HOSTILE_PATHS, NOT_LINKS, SAFE_HREF, Tags, policy_of, probe, sha256

from dresser import Mesh, io
from dresser.report.overview import LABELS, STYLE, Card, Stills, headline, overview_page

PNG = base64.b64decode("iVBORw0KGgoAAAANSUhEUgAAAAIAAAABCAIAAAB7QOjdAAAAD0lEQVR4nGP4z8DAwMAAAAf+Af+oL8vqAAAAAElF"
                       "TkSuQmCC")  # 2x1 pixels
HAIR_REPORT = {"points": 1755, "penetrating_points": {"new": 0, "source": 25},
               "crossing_segments": {"after_repair": 3}, "root_offset": {"on_scalp": 80, "off_scalp": 1},
               "length_ratio": {"median": 1.0983, "median_over_head_scale": 1.0106}}
GARMENT_REPORT = {"vertices": 2136, "penetrating_vertices": {"final": 2}, "body_garment_crossings": {"final": 0},
                  "self_intersections": {"final": 4}, "normal_deviation_deg": {"p95": 1.8343},
                  "min_clearance": 0.026874}
ATTRIBUTES = {"href", "class", "lang", "charset", "http-equiv", "content", "src", "alt", "width", "height"}


def cards():
    return [Card("short02 cards: wide.obj", "hair", "ok", numbers=headline("hair", HAIR_REPORT), detail="from base.obj",
                 output="hair/short02 on wide.obj", report="hair/short02 on wide.report.json",
                 page="hair/short02 on wide.obj.html", picture=PNG),
            Card("suit.obj", "garment", "qa-failed", error="2 vertices inside the skin",
                 numbers=headline("garment", GARMENT_REPORT), output="suit.obj", page="suit.obj.html",
                 picture_note="no picture: the page did not get ready within 60 s"),
            Card("broken.tfx", "hair", "failed", error="row 3: no_such_head.obj: No such file"),
            Card("row 4", "", "failed", error="row 4: kind 'hat': expected hair or garment")]


def cards_of(text):
    """Each card's text but its numbers (split at the tags), and its numbers as (label, value) pairs, in order."""
    out = []
    for card in re.findall(r'<li class="card [^"]*">(.*?)</li>', text, re.S):
        numbers = [(html.unescape(k), html.unescape(v)) for k, v in re.findall(r"<dt>(.*?)</dt><dd>(.*?)</dd>", card)]
        out.append((Tags(re.sub(r"<dl>.*?</dl>", "", card)).text, numbers))
    return out


def test_the_page_holds_every_result_with_its_status_and_numbers():
    text = overview_page("dresser batch", ["3 of 4 jobs finished", "second paragraph"], cards())
    shown = cards_of(text)
    assert len(shown) == 4
    (hair, hair_numbers), (suit, suit_numbers), (broken, none), (refused, nothing) = shown
    assert hair[:4] == ["short02 cards: wide.obj", "hair", "ok", " from base.obj"]
    assert hair_numbers == [("points", "1755"), ("new penetrations", "0"), ("crossing segments", "3"),
                            ("roots on scalp", "80"), ("roots off scalp", "1"), ("length ratio (median)", "1.1"),
                            ("length ratio / head scale", "1.01")]
    assert [t for t in hair[4:] if t.strip(" \u00b7")] == ["result", "JSON report", "3D report"]
    assert suit[1:4] == ["garment", "QA failed", "2 vertices inside the skin"]
    assert suit_numbers == [("vertices", "2136"), ("inside the skin", "2"), ("body/garment crossings", "0"),
                            ("self-intersections", "4"), ("normal deviation p95 (\u00b0)", "1.83"),
                            ("min clearance", "0.0269")]
    assert "no picture: the page did not get ready within 60 s" in suit
    assert broken == ["broken.tfx", "hair", "failed", "row 3: no_such_head.obj: No such file"] and none == []
    assert refused == ["row 4", "failed", "row 4: kind 'hat': expected hair or garment"] and nothing == []
    assert "3 of 4 jobs finished" in text and "second paragraph" in text


def test_the_headline_numbers_have_labels_in_one_order():
    assert list(headline("hair", HAIR_REPORT)) == [k for k in LABELS if k in headline("hair", HAIR_REPORT)]
    assert list(headline("garment", GARMENT_REPORT)) == [k for k in LABELS if k in headline("garment", GARMENT_REPORT)]
    # numbers the labels do not know are shown under their own names, after the known ones
    text = overview_page("t", "x", [Card("a", numbers={"zeta": 1.23456, "points": 3, "none": None})])
    assert cards_of(text)[0][1] == [("points", "3"), ("zeta", "1.23"), ("none", "\u2013")]


def test_links_are_relative_there_is_no_script_and_the_policy_is_strict():
    text = overview_page("dresser demo", "x", cards())
    policy = policy_of(text)
    assert policy == {"default-src": "'none'", "script-src": "'none'", "style-src": sha256(STYLE), "img-src": "data:",
                      "base-uri": "'none'", "form-action": "'none'"}
    assert re.findall(r"<style>(.*?)</style>", text, re.S) == [STYLE]
    assert "<script" not in text.lower() and "<!--" not in text
    tags = Tags(text).tags
    assert {k for _, a in tags for k in a} <= ATTRIBUTES  # no style attribute, no event handler
    hrefs = [a["href"] for t, a in tags if t == "a"]
    assert hrefs == ["hair/short02%20on%20wide.obj", "hair/short02%20on%20wide.report.json",
                     "hair/short02%20on%20wide.obj.html", "suit.obj", "suit.obj.html"]
    images = [a for t, a in tags if t == "img"]
    assert len(images) == 1 and images[0]["src"] == "data:image/png;base64," + base64.b64encode(PNG).decode()
    assert (images[0]["width"], images[0]["height"]) == ("2", "1")


def test_every_name_is_escaped_and_only_relative_paths_link():
    names = NOT_LINKS[:-1] + HOSTILE_PATHS
    hostile = [Card(n, n, n, error=n, numbers={n: n}, detail=n, output=n, report=n, page=n) for n in names]
    text = overview_page(HOSTILE_PATHS[1], HOSTILE_PATHS[0], hostile, note=HOSTILE_PATHS[2])
    assert "<script" not in text.lower() and "<!--" not in text and "<img" not in text
    parsed = Tags(text)
    assert {k for _, a in parsed.tags for k in a} <= ATTRIBUTES
    assert {t for t, _ in parsed.tags} <= {"html", "head", "meta", "title", "style", "body", "header", "h1", "p",
                                           "main", "ul", "li", "div", "h2", "span", "dl", "dt", "dd", "a"}
    hrefs = [a["href"] for t, a in parsed.tags if t == "a"]
    assert hrefs and all(SAFE_HREF.fullmatch(h) and not h.startswith("/") for h in hrefs)
    assert len(hrefs) == 3 * len(HOSTILE_PATHS)  # the relative ones link (output, report, page); the others are text
    assert all(n in parsed.text for n in names)  # every name is shown, as it is
    assert {a["class"] for t, a in parsed.tags if t == "li"} == {"card unknown"}  # an unknown status is no class


def small_report_page(path, shift=0.0):
    """A dresser report page over a small mesh (a tetrahedron), written at ``path``."""
    from dresser.report import files_page, write_page

    tet = Mesh.from_triangles(np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]]) + shift,
                              np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2]]))
    mesh = path.with_name(path.stem + ".obj")
    io.write(mesh, tet)
    write_page(path, files_page([mesh]))
    return path


def test_without_chromium_the_page_has_no_pictures_and_says_so_in_one_line(tmp_path, monkeypatch):
    import dresser.report.render as render

    monkeypatch.setattr(render, "find_chromium", lambda: None)
    page = small_report_page(tmp_path / "a.html")
    with Stills() as stills:
        assert stills.take(page) is None and not stills.available
    assert stills.note.startswith("No pictures: no Chromium found") and "\n" not in stills.note
    text = overview_page("t", "x", [Card("a", "hair", page="a.html")], note=stills.note)
    assert "<img" not in text and text.count(html.escape(stills.note)) == 1


def test_the_batch_page_shows_every_row_and_keeps_each_thumbnail(tmp_path, monkeypatch):
    """Thumbnails are taken once per finished job with a page, kept in DIR/.batch/thumbs and reused by a resumed
    run; failed and refused rows show their error, a job without a page its numbers only."""
    import dresser.report.overview as overview
    from dresser import batch

    taken = []

    class Fake:
        note, last_error = "", ""

        def take(self, page, result=0):
            taken.append(page.name)
            return PNG

        def close(self):
            pass

    monkeypatch.setattr(overview, "Stills", Fake)
    out = tmp_path
    (out / "a.obj.html").write_text("page")
    qa = headline("hair", HAIR_REPORT)
    rows = [{"job": 0, "kind": "hair", "status": "ok", "error": "", "output": str(out / "a.obj"), "qa": qa,
             "seconds": 1.5, "page": "a.obj.html", "ran": True},
            {"job": 1, "kind": "hair", "status": "ok", "error": "", "output": str(out / "b.obj"), "qa": qa,
             "seconds": 1.5, "ran": True},
            {"job": 2, "kind": "hair", "status": "failed", "error": "row 3: no such file", "output": str(out / "c.obj"),
             "qa": None, "seconds": 0.2, "ran": True},
            {"job": 3, "kind": "", "status": "failed", "error": "row 4: no output column", "output": "", "qa": None,
             "seconds": 0.0, "ran": False, "refused": True}]
    summary = {"finished": 4, "chosen": 4, "counts": {"ok": 2, "failed": 2}, "ran": 3, "skipped": 0, "seconds": 3.0,
               "results": rows}
    view = batch._Overview(out, [])
    view.write(summary, final=True)
    assert taken == ["a.obj.html"] and (out / ".batch/thumbs/job-000000.png").read_bytes() == PNG
    text = (out / "index.html").read_text()
    shown = cards_of(text)
    assert [t[0] for t, _ in shown] == ["a.obj", "b.obj", "c.obj", "row 4"]
    assert "row 3: no such file" in shown[2][0] and "row 4: no output column" in shown[3][0]
    assert shown[1][1][0] == ("points", "1755") and text.count("<img") == 1
    hrefs = [a["href"] for t, a in Tags(text).tags if t == "a"]
    assert hrefs == ["a.obj", "a.obj.html", "b.obj"]  # a failed job's files were taken away: no link
    # a resumed run (the job skipped, its page unchanged) reuses the kept thumbnail; a job that ran again retakes it
    rows[0] = dict(rows[0], ran=False, skipped="resumed: output and inputs unchanged")
    batch._Overview(out, []).write(summary, final=True)
    assert taken == ["a.obj.html"]
    assert "skipped (resumed: output and inputs unchanged)" in (out / "index.html").read_text()
    rows[0]["ran"] = True
    batch._Overview(out, []).write(summary, final=True)
    assert taken == ["a.obj.html"] * 2


# -- in the browser ----------------------------------------------------------------------------------------------
SIZES = [(1280, 800), (1024, 700)]
IMAGES = "[...document.images].map((i) => [i.complete, i.naturalWidth, i.naturalHeight])"
FITS = "document.documentElement.scrollWidth <= window.innerWidth"


def check_in_browser(path, pictures):
    """Open the overview page at ``path`` at each of SIZES: it loads nothing but itself and its data pictures, each
    of the ``pictures`` decodes, nothing scrolls sideways, no policy is violated, no error is logged."""
    from dresser.report.render import Browser

    with Browser(size=SIZES[0]) as b:
        probe(b)
        b.open(path, ready="document.readyState === 'complete'")
        for w, h in SIZES:
            b.call("Emulation.setDeviceMetricsOverride", session=True, width=w, height=h, deviceScaleFactor=1,
                   mobile=False)
            assert b.evaluate("window.innerWidth") == w
            assert b.evaluate(FITS), (w, b.evaluate("document.documentElement.scrollWidth"))
        images = b.evaluate(IMAGES)
        assert b.evaluate("window.__violations") == [] and b.evaluate("document.scripts.length") == 0
        errors, requests = list(b.console), list(b.requests)
    assert len(images) == pictures and all(done and w > 0 and h > 0 for done, w, h in images)
    assert requests and all(u == path.resolve().as_uri() or u.startswith("data:image/png;base64,") for u in requests)
    assert errors == []


def test_stills_of_report_pages_make_a_page_that_opens_offline_and_fits_a_laptop(chromium, tmp_path):
    pages = [small_report_page(tmp_path / f"r{k}.html", shift=k) for k in range(3)]
    with Stills() as stills:
        pictures = [stills.take(p) for p in pages]
        (tmp_path / "other.html").write_text("<!doctype html><p>not a report</p>")
        assert stills.take(tmp_path / "other.html") is None
        assert stills.last_error == "no picture: not a dresser report page (no 3D scene in it)"
        assert stills.take(pages[0]).startswith(b"\x89PNG")  # the browser started afresh after the failure
    assert all(p and p.startswith(b"\x89PNG") for p in pictures)
    from PIL import Image
    import io as _io

    assert Image.open(_io.BytesIO(pictures[0])).size == (540, 360)
    names = NOT_LINKS[:-1] + HOSTILE_PATHS
    hostile = [Card(n + " " + n, "hair", "ok", numbers={n: n, "points": 12345678901234567890}, detail=n * 3,
                    output=n, report=n, page=n, picture=pictures[k % 3]) for k, n in enumerate(names)]
    hostile.append(Card("x" * 400, "garment", "failed", error="y" * 600))  # one long word, nowhere to break
    path = tmp_path / "index.html"
    path.write_text(overview_page(HOSTILE_PATHS[1] * 5, HOSTILE_PATHS[0] * 40, hostile, note="z" * 300))
    check_in_browser(path, len(names))


def test_the_demo_overview_shows_a_picture_of_every_result_and_fits_a_laptop(chromium, demo_dir):
    out, _ = demo_dir
    summary = json.loads((out / "summary.json").read_text())
    text = (out / "index.html").read_text()
    shown = cards_of(text)
    assert len(shown) == len(summary["results"]) == 4 and text.count("<img") == 4
    for (texts, numbers), rec in zip(shown, summary["results"]):
        assert texts[:3] == [f"{rec['label']}: {rec['target_head']}", rec["kind"], "ok"]
        assert dict(numbers) == {LABELS[k]: f"{v:.3g}" if isinstance(v, float) else str(v)
                                 for k, v in rec["headline"].items()}
    check_in_browser(out / "index.html", 4)
