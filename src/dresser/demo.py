"""``dresser demo``: retarget the bundled sample grooms and garment; write results, QA reports and an overview page.

The MakeHuman short02 hair cards from the base head onto the wide/fat and the child head; the TressFX front groom
from its head onto a copy of that head with a widened cranium (made here, deterministically, and written next to the
results); the MakeHuman casual suit from the neutral body onto the heavy male body.
"""

from __future__ import annotations

import html
import time
from importlib import resources
from pathlib import Path

import numpy as np

from . import io
from .hair import bind_hair
from .report import hair_page, write_page
from .report.markup import csp_meta, file_link, raw_text_element
from .io._common import write_json, write_text


def sample_path(name):
    """Path of a bundled sample file."""
    return Path(resources.files("dresser") / "data" / "sample" / name)


def widened_cranium(head, amount=0.12):
    """A smooth deformation of a head: the upper half widens by up to ``amount`` (x) and half that (z)."""
    V = head.V
    c = V.mean(axis=0)
    y = (V[:, 1] - V[:, 1].min()) / np.ptp(V[:, 1])
    t = np.clip((y - 0.5) / 0.5, 0, 1)
    g = t * t * (3 - 2 * t)
    W = V.copy()
    W[:, 0] = c[0] + (V[:, 0] - c[0]) * (1 + amount * g)
    W[:, 2] = c[2] + (V[:, 2] - c[2]) * (1 + 0.5 * amount * g)
    return head.with_points(W)


def run_demo(out_dir, progress=print):
    """Run the demo into ``out_dir``; returns the list of result records (also written as ``summary.json``)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    records = []
    t0 = time.perf_counter()
    cards_src = sample_path("short02_on_mh_head_00_base.obj")
    head_src = sample_path("mh_head_00_base.obj")
    head = io.read(head_src)
    binding = bind_hair(head, io.read(cards_src))
    shown = []
    for name in ("mh_head_05_wide_fat", "mh_head_07_child"):
        target_path = sample_path(f"{name}.obj")
        target = io.read(target_path)
        res = binding.apply(target)
        shown.append((name, target, res))
        records.append(_save(out, "short02 cards", head_src, target_path, cards_src, res, f"short02_on_{name}.obj"))
        progress(f"  short02 cards -> {name}: new penetrations {res.report['penetrating_points']['new']}")
    pages = [_page_file(out, "short02_cards.html", hair_page(binding, shown, title="short02 hair cards: MakeHuman "
                                                                                  "base head onto two heads"))]
    for r in records:
        r["page"] = pages[0]
    max4_path = sample_path("head_max4.obj")
    groom_path = sample_path("hair_front_16_guide.tfx")
    max4 = io.read(max4_path)
    wide = widened_cranium(max4)
    wide_path = out / "head_max4_wide_cranium.obj"
    io.write(wide_path, wide)
    tfx_binding = bind_hair(max4, io.read(groom_path), head_group="Head_head")
    res = tfx_binding.apply(wide)
    records.append(_save(out, "TressFX front groom", max4_path, wide_path, groom_path, res,
                         "hair_front_on_head_max4_wide_cranium.tfx"))
    records[-1]["page"] = _page_file(out, "tressfx_front.html", hair_page(
        tfx_binding, [("head_max4_wide_cranium", wide, res)], title="TressFX front groom onto a widened head"))
    progress(f"  TressFX front groom -> widened head: new penetrations {res.report['penetrating_points']['new']}")
    from .garment import bind_garment
    from .report import garment_page

    body_path, suit_path = sample_path("body_neutral_default.obj"), sample_path("male_casualsuit02.obj")
    heavy_path = sample_path("body_male_heavy.obj")
    garment_binding = bind_garment(io.read(body_path), io.read(sample_path("skeleton_neutral_default.json")),
                                   io.read(suit_path))
    heavy = io.read(heavy_path)
    gres = garment_binding.apply(heavy, io.read(sample_path("skeleton_male_heavy.json")))
    records.append(_save_garment(out, body_path, heavy_path, suit_path, gres, "male_casualsuit02_on_male_heavy.obj"))
    records[-1]["page"] = _page_file(out, "casualsuit.html", garment_page(
        garment_binding, [("body_male_heavy", heavy, gres)], title="MakeHuman casual suit onto the heavy male body"))
    progress(f"  casual suit -> heavy body: vertices inside the skin {gres.report['penetrating_vertices']['final']}, "
             f"skin/cloth crossings {gres.report['body_garment_crossings']['final']}, "
             f"self-intersections {gres.report['self_intersections']['final']}")
    summary = {"results": records, "seconds": round(time.perf_counter() - t0, 2)}
    write_json(out / "summary.json", summary)
    write_text(out / "index.html", _page(records, summary["seconds"]))
    return records


def _page_file(out, name, page):
    write_page(out / name, page)
    return name


def _record(out, filename, obj, report, label, inputs, qa):
    """Write one result and its report; return the summary row for the page.

    ``inputs`` names the source, the target and the moved asset, in that order (report keys -> paths).
    """
    path = out / filename
    lost = io.write(path, obj)
    report_path = path.with_suffix(".report.json")
    write_json(report_path, dict(report, output=str(path), **{k: str(v) for k, v in inputs.items()}))
    qa["seconds"] = round(sum(report["timings_s"].values()), 2)
    source, target, item = inputs.values()
    return {"label": label, "source_head": Path(source).name, "target_head": Path(target).name,
            "hair": Path(item).name, "output": path.name, "report": report_path.name, "lost": lost, "qa": qa}


def _save(out, label, source, target, hair, res, filename):
    rep = res.report
    qa = {"points": rep["points"], "new_penetrations": rep["penetrating_points"]["new"],
          "inside_on_purpose": rep["penetrating_points"]["source"],
          "crossing_segments": rep["crossing_segments"]["after_repair"],
          "roots_on_scalp": rep["root_offset"]["on_scalp"],
          "root_offset_max_rel": rep["root_offset"]["max_relative_to_diagonal"],
          "length_ratio_over_scale": rep["length_ratio"]["median_over_head_scale"],
          "inverted_tets": rep["inverted_tets"], "hair_points_in_inverted_tets": rep["hair_points_in_inverted_tets"]}
    return _record(out, filename, res.hair, rep, label,
                   {"source_head": source, "target_head": target, "hair": hair}, qa)


def _save_garment(out, source, target, garment, res, filename):
    rep = res.report
    qa = {"points": rep["vertices"], "new_penetrations": rep["penetrating_vertices"]["final"],
          "inside_on_purpose": rep["penetrating_vertices"]["source"],
          "crossing_segments": rep["body_garment_crossings"]["final"], "roots_on_scalp": "-", "root_offset_max_rel": "-",
          "length_ratio_over_scale": rep["edge_length_ratio"]["median"], "inverted_tets": "-",
          "hair_points_in_inverted_tets": "-"}
    return _record(out, filename, res.garment, rep, "casual suit (garment)",
                   {"source_body": source, "target_body": target, "garment": garment}, qa)


def _page(records, seconds):
    """The overview page: every name is escaped text; results, reports and pages are links only where their names
    are relative file paths (``report.markup.file_link``)."""
    e = html.escape
    rows = []
    keys = ["points", "new_penetrations", "inside_on_purpose", "crossing_segments", "roots_on_scalp",
            "root_offset_max_rel", "length_ratio_over_scale", "inverted_tets", "hair_points_in_inverted_tets", "seconds"]
    head = "".join(f"<th>{e(k.replace('_', ' '))}</th>" for k in keys)
    pages = list(dict.fromkeys(r["page"] for r in records))
    links = "".join(f"<li>{file_link(p)}</li>" for p in pages)
    for r in records:
        cells = "".join(f"<td>{_fmt(r['qa'][k])}</td>" for k in keys)
        rows.append(f"<tr><td>{e(r['label'])}</td><td>{e(r['source_head'])} &rarr; {e(r['target_head'])}</td>"
                    f"<td>{file_link(r['output'])}</td>{cells}<td>{file_link(r['report'], 'json')} &middot; "
                    f"{file_link(r['page'], '3D')}</td></tr>")
    style = ("body{font:14px system-ui,sans-serif;margin:2em}table{border-collapse:collapse}\n"
             "td,th{border:1px solid #ccc;padding:4px 8px;text-align:right}td:nth-child(-n+3){text-align:left}")
    return f"""<!doctype html>
<html lang="en"><head>{csp_meta(styles=[style])}
<meta charset="utf-8"><title>dresser demo</title>
{raw_text_element("style", style)}
</head><body>
<h1>dresser demo</h1>
<p>Hair retargeted with a tetrahedral cage and as-rigid-as-possible deformation, then repaired (roots on the scalp,
no new penetration); a garment transferred by proportional scaling and shape-preserving optimization, never inside the
skin. Finished in {e(str(seconds))} s. For the garment, "new penetrations" counts vertices inside the target skin,
"inside on purpose" those inside the source skin, and the length ratio is the median edge-length ratio. The numbers
below are the QA reports' own.</p>
<p>Interactive reports (3D view of source, target and result, QA tables, histograms; they work offline):</p>
<ul>{links}</ul>
<table><tr><th>groom</th><th>heads</th><th>result</th>{head}<th>report</th></tr>
{''.join(rows)}
</table></body></html>
"""


def _fmt(v):
    if isinstance(v, float):
        return f"{v:.3g}"
    return html.escape(str(v))
