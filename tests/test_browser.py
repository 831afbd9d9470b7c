"""The report pages in a real browser: headless Chromium (Debian's ``chromium``; .ci/run installs it).

Without a Chromium these tests skip, unless DRESSER_REQUIRE_BROWSER=1 (set by .ci/run), where they fail.
"""

import io as _io
import os

import numpy as np
import pytest

from dresser.cli import main
from dresser.report.render import Browser, find_chromium

PAGES = ("short02_cards.html", "tressfx_front.html", "casualsuit.html")
RESULT_LAYER = {"short02_cards.html": "res-hair", "tressfx_front.html": "res-hair", "casualsuit.html": "res-garment"}


@pytest.fixture(scope="module")
def chromium():
    exe = find_chromium()
    if not exe:
        if os.environ.get("DRESSER_REQUIRE_BROWSER") == "1":
            pytest.fail("DRESSER_REQUIRE_BROWSER=1 but no Chromium is installed")
        pytest.skip("no Chromium installed (Debian package 'chromium')")
    return exe


def pixels(png):
    from PIL import Image

    return np.asarray(Image.open(_io.BytesIO(png)).convert("RGB"), np.float64)


def canvas_pixels(browser):
    """The 3D view's pixels only (a blank canvas next to text would still vary)."""
    r = browser.evaluate("(() => { const b = document.querySelector('#viewport canvas').getBoundingClientRect();"
                         " return [b.left, b.top, b.right, b.bottom].map(Math.round); })()")
    img = pixels(browser.screenshot())
    x0, y0, x1, y1 = r
    assert x1 - x0 > 100 and y1 - y0 > 100
    return img[y0:y1, x0:x1]


@pytest.mark.parametrize("name", PAGES)
def test_page_renders_offline_without_errors_and_layers_toggle(chromium, demo_dir, name):
    out, _ = demo_dir
    page = out / name
    with Browser(size=(1280, 800)) as b:
        b.open(page)
        before = canvas_pixels(b)
        layer = RESULT_LAYER[name]
        b.evaluate(f"document.getElementById('layer-{layer}').click()")
        assert b.evaluate(f"document.getElementById('layer-{layer}').checked") is False
        after = canvas_pixels(b)
        b.evaluate("document.getElementById('mode-overlay').click()")
        overlaid = canvas_pixels(b)
        errors, requests = list(b.console), list(b.requests)
    assert errors == []
    assert requests and all(u.startswith(page.resolve().as_uri()) or u.startswith("data:") for u in requests)
    assert before.std() > 10  # not blank: shaded geometry over the background
    changed = np.abs(before - after).max(axis=2) > 24
    assert changed.mean() > 0.005  # hiding the result changed the picture
    assert (np.abs(after - overlaid).max(axis=2) > 24).mean() > 0.005


def test_colouring_changes_the_result_only(chromium, demo_dir):
    out, _ = demo_dir
    with Browser(size=(1000, 700)) as b:
        b.open(out / "short02_cards.html")
        plain = canvas_pixels(b)
        b.evaluate("(() => { const s = document.getElementById('color-by'); s.value = 'deviation';"
                   " s.dispatchEvent(new Event('change')); })()")
        legend_hidden = b.evaluate("document.getElementById('legend').hidden")
        b.evaluate("document.getElementById('legend').style.visibility = 'hidden'")  # it overlays the view
        coloured = canvas_pixels(b)
        assert b.console == []
    diff = np.abs(plain - coloured).max(axis=2) > 24
    w = diff.shape[1]
    assert diff[:, w // 2:].mean() > 0.02  # the result (right half) is recoloured
    assert diff[:, : w // 3].mean() < 0.002  # the source (left) is not
    assert legend_hidden is False


def test_render_command_writes_a_still(chromium, demo_dir, data, tmp_path, capsys):
    out, _ = demo_dir
    png = tmp_path / "side.png"
    assert main(["render", str(out / "casualsuit.html"), "--view", "side", "--size", "640x480", "-o", str(png)]) == 0
    img = pixels(png.read_bytes())
    assert img.shape == (480, 640, 3) and img.std() > 10
    front = tmp_path / "front.png"
    assert main(["render", str(out / "casualsuit.html"), "--size", "640x480", "-o", str(front)]) == 0
    assert np.abs(pixels(front.read_bytes()) - img).max(axis=2).mean() > 5  # another view, another picture
    files = tmp_path / "files.png"
    assert main(["render", str(out / "short02_on_mh_head_07_child.obj"), str(data / "heads/mh_head_07_child.obj"),
                 "--size", "400x300", "-o", str(files)]) == 0
    assert pixels(files.read_bytes()).std() > 10
    assert [p.name for p in tmp_path.iterdir() if p.name.startswith(".")] == []  # no temporary left behind


def test_render_refuses_a_page_that_is_not_a_report(chromium, tmp_path, capsys):
    page = tmp_path / "other.html"
    page.write_text("<!doctype html><title>x</title><p>hello</p>")
    assert main(["render", str(page), "-o", str(tmp_path / "x.png")]) == 2
    err = capsys.readouterr().err
    assert "not a dresser report page" in err and err.count("\n") == 1
    assert not (tmp_path / "x.png").exists()
