"""The overview page of a set of results (``dresser demo``, ``dresser batch``): a grid of cards, one per result.

A card holds the result's name, kind and status (with its one-line error), its headline QA numbers, relative links
to its output, JSON report and 3D report page, and a thumbnail of that page (a still made as ``dresser render``
makes it, embedded as a ``data:`` PNG). :class:`Stills` takes the thumbnails of many pages in one headless
Chromium; :func:`overview_page` writes the page, which runs no script and fetches nothing.
"""

from __future__ import annotations

import base64
import html
import weakref
from dataclasses import dataclass, field

from .markup import csp_meta, file_link, raw_text_element, relative_href

__all__ = ["Card", "overview_page", "headline", "Stills", "THUMBNAIL", "LABELS"]

#: width, height in pixels of a card's picture; no lower than 360: a report page's 3D view is at least 360 px high
#: (viewer.css), so a shorter still would cut off the bottom of its frame
THUMBNAIL = (540, 360)

#: headline number keys and how a card names them, in the order shown (hair, then garment)
LABELS = {
    "points": "points",
    "new_penetrations": "new penetrations",
    "crossing_segments": "crossing segments",
    "roots_on_scalp": "roots on scalp",
    "roots_off_scalp": "roots off scalp",
    "length_ratio_median": "length ratio (median)",
    "length_ratio_over_head_scale": "length ratio / head scale",
    "vertices": "vertices",
    "inside_skin": "inside the skin",
    "body_garment_crossings": "body/garment crossings",
    "self_intersections": "self-intersections",
    "normal_deviation_p95_deg": "normal deviation p95 (\u00b0)",
    "min_clearance": "min clearance",
}

STATUS = {"ok": "ok", "qa-failed": "QA failed", "failed": "failed"}


def headline(kind, report):
    """The headline numbers of a hair or garment QA report (the JSON report's dict), by :data:`LABELS` key: the
    numbers ``dresser batch`` records per job, and for hair also the length ratio over the head's scale."""
    if kind == "hair":
        pen, roots, length = report["penetrating_points"], report["root_offset"], report["length_ratio"]
        return {"points": report["points"], "new_penetrations": pen["new"],
                "crossing_segments": (report.get("crossing_segments") or {}).get("after_repair"),
                "roots_on_scalp": roots["on_scalp"], "roots_off_scalp": roots.get("off_scalp"),
                "length_ratio_median": length["median"],
                "length_ratio_over_head_scale": length.get("median_over_head_scale")}
    return {"vertices": report["vertices"], "inside_skin": report["penetrating_vertices"]["final"],
            "body_garment_crossings": report["body_garment_crossings"]["final"],
            "self_intersections": report["self_intersections"]["final"],
            "normal_deviation_p95_deg": report["normal_deviation_deg"]["p95"],
            "min_clearance": report["min_clearance"]}


@dataclass(frozen=True)
class Card:
    """One result on an overview page. Paths are relative to the page (any other path is shown as text, unlinked);
    every string is shown escaped."""

    name: str
    kind: str = ""  # 'hair' or 'garment' ('' where a refused row never said)
    status: str = "ok"  # 'ok', 'qa-failed' or 'failed'
    error: str = ""  # the one-line error, or what the QA found broken
    numbers: dict = field(default_factory=dict)  # headline numbers by LABELS key (other keys shown by their name)
    detail: str = ""  # one line of context: inputs, job number, time
    output: str = ""
    report: str = ""
    page: str = ""  # its 3D report page
    picture: bytes | None = None  # PNG bytes of a still of its page
    picture_note: str = ""  # why there is no picture, where there should be one


# The grid's columns are at least 18em wide or the whole width, whichever is less, so no screen scrolls sideways;
# text breaks anywhere (file names have no spaces to break at).
STYLE = """\
:root{font:14px/1.4 system-ui,sans-serif;color:#222;background:#f4f3f0}
body{margin:0 auto;padding:1em 1.25em 2em;max-width:1800px;overflow-wrap:anywhere}
h1{font-size:1.45em;margin:.2em 0 .3em}
header p{max-width:62em;margin:.3em 0}
.note{color:#7a5200}
.cards{list-style:none;padding:0;margin:1em 0;display:grid;gap:1em;
grid-template-columns:repeat(auto-fill,minmax(min(100%,18em),1fr))}
.card{min-width:0;background:#fff;border:1px solid #d8d6d0;border-radius:6px;overflow:hidden}
.card.qa-failed{border-color:#d9a400}.card.failed{border-color:#d05050}
.card img{display:block;width:100%;height:auto;background:#f4f3f0;border-bottom:1px solid #e6e4de}
.body{padding:.6em .8em .7em}
h2{font-size:1.05em;margin:0 0 .25em}
.meta,.links,.nopic{margin:.25em 0;font-size:.92em;color:#555}
.kind,.status{display:inline-block;padding:0 .45em;border-radius:3px;margin-right:.3em;font-weight:600}
.kind{background:#eceae5;color:#444}
.status.ok{background:#e1f1e1;color:#1b5e20}.status.qa-failed{background:#fff1c7;color:#6b4b00}
.status.failed{background:#fbe0e0;color:#8e1b1b}
.error{margin:.35em 0;color:#8e1b1b}
dl{display:grid;grid-template-columns:minmax(0,1fr) auto;gap:.05em 1em;margin:.45em 0}
dt{color:#555}dd{margin:0;text-align:right;font-variant-numeric:tabular-nums}
a{color:#1f5fa8}"""


def overview_page(title, text, cards, note=""):
    """HTML text of an overview page: ``title``, ``text`` (a paragraph, or a sequence of them), ``note`` (one line,
    such as why there are no pictures) and one card per :class:`Card` in ``cards``, in a grid that fits any screen.

    The page holds only its own style sheet and its pictures (``data:`` PNGs): no script runs (``script-src 'none'``),
    nothing is fetched, and it reads the same offline and alone."""
    e = html.escape
    paragraphs = [text] if isinstance(text, str) else list(text)
    intro = "".join(f"<p>{e(p)}</p>" for p in paragraphs)
    if note:
        intro += f'<p class="note">{e(note)}</p>'
    body = "\n".join(_card(c) for c in cards)
    return (f'<!doctype html>\n<html lang="en"><head>{csp_meta(styles=[STYLE])}\n<meta charset="utf-8">'
            f"<title>{e(title)}</title>\n{raw_text_element('style', STYLE)}\n</head><body>\n"
            f'<header><h1>{e(title)}</h1>{intro}</header>\n<main><ul class="cards">\n{body}\n</ul></main>\n'
            "</body></html>\n")


def _card(c):
    e = html.escape
    status = c.status if c.status in STATUS else "unknown"
    parts = [f'<li class="card {status}">']
    if c.picture:
        w, h = _png_size(c.picture)
        data = base64.b64encode(c.picture).decode("ascii")
        parts.append(f'<img src="data:image/png;base64,{data}" width="{w}" height="{h}" alt="{e(c.name)}">')
    parts.append(f'<div class="body"><h2>{e(c.name)}</h2>')
    kind = f'<span class="kind">{e(c.kind)}</span>' if c.kind else ""
    shown = STATUS.get(c.status, c.status)
    detail = f" {e(c.detail)}" if c.detail else ""
    parts.append(f'<p class="meta">{kind}<span class="status {status}">{e(shown)}</span>{detail}</p>')
    if c.error:
        parts.append(f'<p class="error">{e(c.error)}</p>')
    if c.numbers:
        known = [k for k in LABELS if k in c.numbers]
        rest = [k for k in c.numbers if k not in LABELS]
        rows = "".join(f"<dt>{e(LABELS.get(k, str(k)))}</dt><dd>{_fmt(c.numbers[k])}</dd>" for k in known + rest)
        parts.append(f"<dl>{rows}</dl>")
    links = [_link(path, label) for path, label in ((c.output, "result"), (c.report, "JSON report"),
                                                    (c.page, "3D report")) if path]
    if links:
        parts.append(f'<p class="links">{" &middot; ".join(links)}</p>')
    if c.picture_note and not c.picture:
        parts.append(f'<p class="nopic">{e(c.picture_note)}</p>')
    parts.append("</div></li>")
    return "".join(parts)


def _link(path, label):
    """``label`` linking to ``path`` where it is a relative file path; otherwise the label and the path, as text."""
    if relative_href(path) is not None:
        return file_link(path, label)
    return f"{html.escape(label)}: {html.escape(str(path))}"


def _fmt(v):
    if v is None:
        return "&ndash;"
    if isinstance(v, float):
        return html.escape(f"{v:.3g}")
    return html.escape(str(v))


def _png_size(png):
    """(width, height) of PNG bytes (from the IHDR chunk), or the thumbnail size where the bytes say otherwise."""
    if png[:8] == b"\x89PNG\r\n\x1a\n" and png[12:16] == b"IHDR":
        return int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")
    return THUMBNAIL


class Stills:
    """Thumbnails of report pages, each made as ``dresser render`` makes a still (the page's still mode, front
    view), all in one headless Chromium, taken by one thread of their own, so they can be taken in the background
    (:meth:`submit`) while the caller goes on. Use as a context manager.

    Chromium is started (at the first still, and again after a page broke it) in the thread that asks for the
    still, never in the background one: starting a child process while another thread opens and closes files can
    fail (EBADF). Nothing here raises: where no Chromium is found or it does not start, there is no
    picture and :attr:`note` says so in one line; where one page fails, there is no picture and a one-line reason."""

    def __init__(self, size=THUMBNAIL, timeout=60.0):
        import threading

        from .render import find_chromium

        self.size, self.timeout = tuple(size), timeout
        self.executable = find_chromium()
        self.note = "" if self.executable else ("No pictures: no Chromium found (install Debian's 'chromium' "
                                                "package or set DRESSER_CHROMIUM).")
        self.last_error = ""
        self._browser = self._closer = self._thread = None
        self._lock = threading.Lock()  # the browser is started, used and closed by one thread at a time

    @property
    def available(self):
        """Whether stills can still be taken (a Chromium was found and has not failed to start)."""
        return not self.note

    def submit(self, page, result=0):
        """A Future of (PNG bytes or None, why there are none) for a still of result number ``result`` on the report
        page at ``page``, taken in the background, in the order asked for."""
        from concurrent.futures import ThreadPoolExecutor

        self._start()
        if self._thread is None:
            self._thread = ThreadPoolExecutor(max_workers=1, thread_name_prefix="dresser-stills")
        return self._thread.submit(self._take, page, result)

    def take(self, page, result=0):
        """PNG bytes of a still of result number ``result`` on the report page at ``page``, or None (then
        :attr:`last_error` says why, or :attr:`note` where there is no browser)."""
        png, self.last_error = self.submit(page, result).result()
        return png

    def _start(self):
        from .render import Browser, BrowserError

        if self._browser is not None or not self.available:
            return  # (without the lock, which a still being taken holds)
        with self._lock:
            if self._browser is not None or not self.available:
                return
            try:
                self._browser = Browser(size=self.size, executable=self.executable, timeout=self.timeout)
            except (BrowserError, OSError) as e:
                self.note = f"No pictures: Chromium did not start ({_one_line(e)})."
                return
            # closed with this object at the latest, even where its owner never calls close()
            self._closer = weakref.finalize(self, self._browser.close)

    def _take(self, page, result):
        from .render import READY, READY_OR_FOREIGN, BrowserError

        with self._lock:
            b = self._browser
            if b is None:
                return None, ("" if not self.available else "no picture: Chromium stopped on an earlier page")
            try:
                # a blank page first: the same page with another fragment would not load again
                b.console.clear()
                b.call("Page.navigate", session=True, url="about:blank")
                b.wait_for("location.href === 'about:blank'")
                b.open(page, f"still=1&view=front&result={int(result)}", ready=READY_OR_FOREIGN)
                if not b.evaluate(READY):
                    raise BrowserError("not a dresser report page (no 3D scene in it)")
                return b.screenshot(), ""
            except (BrowserError, OSError, ValueError) as e:  # (ValueError: an answer that was no JSON)
                self._close_browser()  # the next still asked for starts another
                return None, f"no picture: {_one_line(e)}"

    def _close_browser(self):
        if self._closer is not None:
            self._closer()
        self._browser = self._closer = None

    def close(self):
        """Wait for the stills asked for, then close the browser (a later still starts another)."""
        if self._thread is not None:
            self._thread.shutdown(wait=True)
            self._thread = None
        with self._lock:
            self._close_browser()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _one_line(text):
    return " ".join(str(text).split())
