"""One self-contained HTML page: an interactive 3D view (vendored three.js), QA tables and histograms.

The page holds everything it shows (no network; a Content-Security-Policy forbids any request and runs only the
page's own two scripts, see :mod:`.markup`). Geometry is quantized to 16 bits over the scene's bounding box for
display only: the results on disk are never touched.
Histograms are inline SVG drawn here from the full-precision values, so they read without JavaScript.
"""

from __future__ import annotations

import base64
import html
import json
import re
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

from ..kernels.bounds import box as point_box
from .markup import csp_meta, raw_text_element, script_json

# a layer colour goes into the page's style sheet and the scene: a hex colour and nothing else
HEX_COLOR = re.compile(r"#[0-9a-fA-F]{6}|#[0-9a-fA-F]{3}")


def _asset(name):
    return (resources.files("dresser") / "report" / name).read_text(encoding="utf-8")


def _b64(a):
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


# --------------------------------------------------------------------------------------------------------------
@dataclass
class Coloring:
    """A per-vertex measure shown as colour: piecewise-linear ``breaks`` [(value, '#rrggbb'), ...] (ascending)."""

    label: str
    breaks: list
    min_label: str
    max_label: str

    def rgb(self, values):
        v = np.asarray(values, np.float64)
        xs = np.array([b[0] for b in self.breaks], np.float64)
        cols = np.array([[int(c[i:i + 2], 16) for i in (1, 3, 5)] for _, c in self.breaks], np.float64)
        out = np.empty((v.size, 3), np.uint8)
        for k in range(3):
            out[:, k] = np.rint(np.interp(v, xs, cols[:, k])).astype(np.uint8)
        return out

    def legend(self):
        xs = np.array([b[0] for b in self.breaks], np.float64)
        t = (xs - xs[0]) / (xs[-1] - xs[0]) if xs[-1] > xs[0] else np.zeros_like(xs)
        return {"label": self.label, "stops": [[round(float(a), 4), c] for a, (_, c) in zip(t, self.breaks)],
                "min_label": self.min_label, "max_label": self.max_label}


def clearance_coloring(reference, unit=""):
    """Signed clearance (negative = inside the skin): red inside, pale near the skin, blue beyond ``2 x reference``."""
    r = float(reference) if reference > 0 else 1.0
    return Coloring(f"clearance to the target skin{unit}", [(-r, "#b2182b"), (-1e-9 * r, "#ef8a62"), (0.0, "#fddbc7"),
                                                            (0.5 * r, "#d1e5f0"), (2 * r, "#2166ac")],
                    f"{-r:.3g} (inside)", f">= {2 * r:.3g}")


def degrees_coloring(label):
    return Coloring(label, [(0.0, "#dbe6f0"), (10.0, "#fddbc7"), (30.0, "#ef8a62"), (60.0, "#b2182b")],
                    "0 deg", ">= 60 deg")


def ratio_coloring(label):
    return Coloring(label, [(0.8, "#2166ac"), (0.95, "#d1e5f0"), (1.0, "#f7f7f7"), (1.05, "#fddbc7"),
                            (1.2, "#b2182b")], "<= 0.8", ">= 1.2")


# --------------------------------------------------------------------------------------------------------------
@dataclass
class Layer:
    id: str
    label: str
    kind: str  # mesh | lines | points | strands
    P: np.ndarray
    index: np.ndarray | None = None  # (f, 3) triangles or (e, 2) segments
    color: str = "#888888"
    visible: bool = True
    opacity: float = 1.0
    skin: bool = False  # x-ray applies
    size: float = 5.0
    values: dict = field(default_factory=dict)  # coloring name -> (k,) per-point values
    counts: np.ndarray | None = None  # strands: points per strand (consecutive points; no index needed)


@dataclass
class Result:
    label: str
    layers: list
    headline: list  # [(label, value)]
    report: dict
    histograms: list  # [(title, x label, values, reference value or None)]


class Page:
    """Collects the source panel and one panel per result, then writes the page (``html()``)."""

    def __init__(self, title, subtitle="", up=(0, 1, 0), front=(0, 0, 1)):
        self.title, self.subtitle = title, subtitle
        self.up, self.front = list(up), list(front)
        self.source_label = "source"
        self.source = []
        self.results = []
        self.colorings = {}
        self.default_coloring = "plain"

    # ------------------------------------------------------------------------------------------------------
    def _scene(self):
        def box(layers):
            pts = [np.asarray(L.P, np.float64).reshape(-1, 3) for L in layers if len(L.P)]
            if not pts:
                return None
            allp = np.concatenate(pts)
            return point_box(allp)

        def enc(L):
            P = np.asarray(L.P, np.float64).reshape(-1, 3)
            # each layer is quantized over its own box: a small head next to a big one keeps its precision
            lo, hi = point_box(P) if P.size else (np.zeros(3), np.ones(3))
            span = np.where(hi > lo, hi - lo, 1.0)
            q = np.rint((P - lo) / span * 65535).clip(0, 65535).astype("<u2")
            d = {"id": L.id, "label": L.label, "kind": L.kind, "pos": _b64(q), "n": int(P.shape[0]),
                 "box": [lo.tolist(), (lo + span).tolist()], "color": L.color, "visible": bool(L.visible)}
            if L.opacity < 1:
                d["opacity"] = L.opacity
            if L.skin:
                d["skin"] = True
            if L.kind == "points":
                d["size"] = L.size
            if L.counts is not None:
                c = np.asarray(L.counts)
                d["counts"] = _b64(c.astype("<u2" if c.size == 0 or c.max() <= 65535 else "<u4"))
                d["counts_type"] = "u16" if c.size == 0 or c.max() <= 65535 else "u32"
            if L.index is not None and len(L.index):
                idx = np.asarray(L.index).ravel()
                small = P.shape[0] <= 65535
                d["index"] = _b64(idx.astype("<u2" if small else "<u4"))
                d["index_type"] = "u16" if small else "u32"
            cols = {name: _b64(self.colorings[name].rgb(v)) for name, v in L.values.items() if name in self.colorings}
            if cols:
                d["colors"] = cols
            return d

        boxes = [b for b in [box(self.source)] + [box(r.layers) for r in self.results] if b is not None]
        lo = np.min([b[0] for b in boxes], axis=0) if boxes else np.zeros(3)
        hi = np.max([b[1] for b in boxes], axis=0) if boxes else np.ones(3)
        diags = [float(np.linalg.norm(b[1] - b[0])) for b in boxes]
        # panels in other units (a head in centimetres next to one in decimetres) are shown at one size
        normalize = len(diags) > 1 and min(diags) > 0 and max(diags) / min(diags) > 3.0
        return {"title": self.title, "up": self.up, "front": self.front,
                "bbox": [lo.tolist(), hi.tolist()], "normalize_panels": normalize,
                "source": {"label": self.source_label, "layers": [enc(L) for L in self.source]},
                "results": [{"label": r.label, "layers": [enc(L) for L in r.layers]} for r in self.results],
                "colorings": {k: c.legend() for k, c in self.colorings.items()},
                "default_coloring": self.default_coloring}

    def html(self):
        scene = script_json(self._scene())
        e = html.escape
        results = "".join(f'<option value="{i}">{e(r.label)}</option>' for i, r in enumerate(self.results))
        seen, boxes, swatches = set(), [], []
        for L in self.source + [L for r in self.results for L in r.layers]:
            if L.id in seen:
                continue
            seen.add(L.id)
            # the swatch colour is a rule in the page's style sheet, not a style attribute: the policy then allows
            # the one style sheet by its hash instead of every inline style
            k = len(swatches)
            swatches.append(f".swatch-{k}{{background:{_color(L)}}}")
            boxes.append(f'<label><input type="checkbox" id="layer-{e(L.id)}" data-layer="{e(L.id)}"'
                         f'{" checked" if L.visible else ""}> <span class="swatch swatch-{k}"></span>'
                         f'{e(L.label)}</label>')
        colors = '<option value="plain">plain</option>' + "".join(
            f'<option value="{e(k)}">{e(c.label)}</option>' for k, c in self.colorings.items())
        sections = "".join(_section(i, r) for i, r in enumerate(self.results))
        chooser = (f'<label>result <select id="result">{results}</select></label>' if len(self.results) > 1 else "")
        style = _asset("viewer.css") + "\n".join(swatches) + "\n"
        scripts = [_asset("vendor/three.min.js"), _asset("viewer.js")]
        script_elements = "".join(raw_text_element("script", t) + "\n" for t in scripts)
        return f"""<!doctype html>
<html lang="en"><head>{csp_meta(scripts, [style])}
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>{e(self.title)}</title>
{raw_text_element("style", style)}
</head><body>
<header><h1>{e(self.title)}</h1><p>{e(self.subtitle)}</p></header>
<main>
<aside id="controls">
{chooser}
<fieldset><legend>layout</legend>
<label><input type="radio" name="mode" id="mode-side" checked> side by side</label>
<label><input type="radio" name="mode" id="mode-overlay"> overlaid</label></fieldset>
<fieldset><legend>view</legend><button id="view-front">front</button><button id="view-side">side</button>
<button id="view-back">back</button></fieldset>
<fieldset><legend>layers</legend>{"".join(boxes)}
<label><input type="checkbox" id="xray"> x-ray skin</label></fieldset>
<fieldset><legend>colour</legend><select id="color-by">{colors}</select></fieldset>
<p class="hint">drag: orbit &middot; wheel: zoom &middot; right drag: pan</p>
</aside>
<div id="viewport"><div id="legend" hidden></div></div>
</main>
{sections}
<script type="application/json" id="dresser-scene">{scene}</script>
{script_elements}</body></html>
"""


def write_page(path, page, inputs=()):
    """Write ``page`` as one HTML file, atomically; refuses to overwrite an input."""
    from ..io.common import refuse_overwriting_inputs, write_text

    refuse_overwriting_inputs(path, inputs)
    write_text(path, page.html())


def _color(layer):
    if not isinstance(layer.color, str) or not HEX_COLOR.fullmatch(layer.color):
        raise ValueError(f"layer {layer.id!r}: colour {layer.color!r} is not a hex colour '#rrggbb'")
    return layer.color


def _fmt(v):
    if isinstance(v, bool) or v is None:
        return str(v)
    if isinstance(v, float):
        return f"{v:.4g}"
    return str(v)


def _section(i, r):
    e = html.escape
    rows = "".join(f"<tr><th>{e(k)}</th><td>{e(_fmt(v))}</td></tr>" for k, v in r.headline)
    hists = "".join(histogram_svg(*h) for h in r.histograms)
    full = json.dumps(r.report, indent=1, sort_keys=True, default=str)
    return (f'<section class="qa" data-result="{i}"{" hidden" if i else ""}><h2>{e(r.label)}</h2>'
            f'<div class="qa-grid"><table>{rows}</table><div class="hists">{hists}</div></div>'
            f"<details><summary>full QA report (JSON)</summary><pre>{e(full)}</pre></details></section>")


# --------------------------------------------------------------------------------------------------------------
def histogram_svg(title, xlabel, values, reference=None, bins=40, width=360, height=170):
    """An inline SVG histogram of ``values``; far outliers (beyond the 1-99 percentile range by a quarter of it) are
    left off the axis and counted in the caption."""
    e = html.escape
    v = np.asarray(values, np.float64)
    v = v[np.isfinite(v)]
    if v.size == 0:
        return f'<figure class="hist"><figcaption>{e(title)}: no values</figcaption></figure>'
    q1, q99 = np.percentile(v, [1, 99])
    spread = q99 - q1
    inner = v[(v >= q1 - 0.25 * spread) & (v <= q99 + 0.25 * spread)]  # far outliers go off the axis
    lo, hi = inner.min(), inner.max()
    if reference is not None:
        lo, hi = min(lo, reference), max(hi, reference)
    if hi <= lo:
        lo, hi = lo - 0.5 * (abs(lo) or 1), hi + 0.5 * (abs(hi) or 1)
    counts, edges = np.histogram(v, bins=bins, range=(lo, hi))
    clipped = int((v < lo).sum() + (v > hi).sum())
    ml, mr, mt, mb = 34, 8, 8, 30
    w, h = width - ml - mr, height - mt - mb
    top = counts.max() or 1
    bw = w / bins
    bars = "".join(
        f'<rect x="{ml + k * bw:.1f}" y="{mt + h - c / top * h:.1f}" width="{max(bw - 1, 0.5):.1f}" '
        f'height="{c / top * h:.1f}"/>' for k, c in enumerate(counts) if c)

    def x(val):
        return ml + (val - lo) / (hi - lo) * w

    med = float(np.median(v))
    marks = f'<line class="median" x1="{x(med):.1f}" x2="{x(med):.1f}" y1="{mt}" y2="{mt + h}"/>'
    if reference is not None:
        marks += f'<line class="ref" x1="{x(reference):.1f}" x2="{x(reference):.1f}" y1="{mt}" y2="{mt + h}"/>'
    ticks = "".join(f'<text x="{x(t):.1f}" y="{mt + h + 13}" text-anchor="middle">{t:.3g}</text>'
                    for t in (lo, (lo + hi) / 2, hi))
    p5, p95 = np.percentile(v, [5, 95])
    stats = (f"n {v.size}, median {med:.4g}, p05 {p5:.4g}, p95 {p95:.4g}, min {v.min():.4g}, max {v.max():.4g}"
             + (f", {clipped} outside the axis" if clipped else ""))
    return (f'<figure class="hist"><svg viewBox="0 0 {width} {height}" width="{width}" height="{height}" '
            f'role="img" aria-label="{e(title)}"><g class="bars">{bars}</g>{marks}'
            f'<line class="axis" x1="{ml}" x2="{ml + w}" y1="{mt + h}" y2="{mt + h}"/>{ticks}'
            f'<text x="{ml - 4}" y="{mt + 9}" text-anchor="end">{top}</text>'
            f'<text x="{ml + w / 2:.1f}" y="{height - 3}" text-anchor="middle">{e(xlabel)}</text></svg>'
            f"<figcaption><b>{e(title)}</b><br>{e(stats)}</figcaption></figure>")
