"""``dresser demo``: retarget the bundled sample grooms and garment; write results, QA reports and an overview page.

The MakeHuman short02 hair cards from the base head onto the wide/fat and the child head; the TressFX front groom
from its head onto a copy of that head with a widened cranium (made here, deterministically, and written next to the
results); the MakeHuman casual suit from the neutral body onto the heavy male body.
"""

from __future__ import annotations

import time
from importlib import resources
from pathlib import Path

import numpy as np

from . import io
from .hair import bind_hair
from .report import hair_page, write_page
from .report.overview import Card, Stills, headline, overview_page
from .io.common import write_json, write_text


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


def check_folder(out_dir):
    """OutputError unless the demo can write its folder ``out_dir``: not a file, and its parent folder exists."""
    from .errors import OutputError
    from .io.common import resolve

    where = resolve(out_dir)
    if where.exists() and not where.is_dir():
        raise OutputError(f"-o {out_dir}: is a file; the demo writes a folder")
    if not where.parent.is_dir():
        raise OutputError(f"-o {out_dir}: its folder {where.parent} does not exist")


def run_demo(out_dir, progress=print):
    """Run the demo into ``out_dir``; returns the list of result records (also written as ``summary.json``)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    records = []
    t0 = time.perf_counter()
    pages = _Pages(out)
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
    cards_page = pages.write("short02_cards.html", hair_page(binding, shown, title="short02 hair cards: MakeHuman "
                                                                                  "base head onto two heads"))
    for r in records:
        r["page"] = cards_page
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
    records[-1]["page"] = pages.write("tressfx_front.html", hair_page(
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
    records[-1]["page"] = pages.write("casualsuit.html", garment_page(
        garment_binding, [("body_male_heavy", heavy, gres)], title="MakeHuman casual suit onto the heavy male body"))
    progress(f"  casual suit -> heavy body: vertices inside the skin {gres.report['penetrating_vertices']['final']}, "
             f"skin/cloth crossings {gres.report['body_garment_crossings']['final']}, "
             f"self-intersections {gres.report['self_intersections']['final']}")
    summary = {"results": records, "seconds": round(time.perf_counter() - t0, 2)}
    write_json(out / "summary.json", summary)
    pictures, note = pages.pictures(records, progress)
    write_text(out / "index.html", _page(records, summary["seconds"], pictures, note))
    return records


class _Pages:
    """The demo's report pages, written into ``out``; a still of each of their results is taken in the background
    (one Chromium for all) as soon as its page is written, for the overview."""

    def __init__(self, out):
        self.out, self.stills, self.shots = out, Stills(), {}

    def write(self, name, page):
        """Write ``page`` as ``name`` (returned) and ask for the stills of its results."""
        write_page(self.out / name, page)
        for i in range(len(page.results)):
            self.shots[name, i] = self.stills.submit(self.out / name, i)
        return name

    def pictures(self, records, progress):
        """Per record, (PNG bytes or None, why there is none), and the overview's note on pictures; the records of
        one page are its results, in order (run_demo makes them so)."""
        t0 = time.perf_counter()
        seen, pictures = {}, []
        for r in records:
            seen[r["page"]] = seen.get(r["page"], -1) + 1
            pictures.append(self.shots[r["page"], seen[r["page"]]].result())
        self.stills.close()
        waited = time.perf_counter() - t0
        progress("  overview: " + (self.stills.note or f"pictures of {len(pictures)} results ({waited:.1f} s after "
                                                       "the results)"))
        return pictures, self.stills.note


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
    rec = _record(out, filename, res.hair, rep, label, {"source_head": source, "target_head": target, "hair": hair},
                  qa)
    return dict(rec, kind="hair", headline=headline("hair", rep))


def _save_garment(out, source, target, garment, res, filename):
    rep = res.report
    qa = {"points": rep["vertices"], "new_penetrations": rep["penetrating_vertices"]["final"],
          "inside_on_purpose": rep["penetrating_vertices"]["source"],
          "crossing_segments": rep["body_garment_crossings"]["final"], "roots_on_scalp": "-", "root_offset_max_rel": "-",
          "length_ratio_over_scale": rep["edge_length_ratio"]["median"], "inverted_tets": "-",
          "hair_points_in_inverted_tets": "-"}
    rec = _record(out, filename, res.garment, rep, "casual suit (garment)",
                  {"source_body": source, "target_body": target, "garment": garment}, qa)
    return dict(rec, kind="garment", headline=headline("garment", rep))


def _page(records, seconds, pictures=(), note=""):
    """The overview page (``report.overview``): a card per result with its numbers, links and picture.
    ``pictures``: per record, (PNG bytes or None, why there is none)."""
    pictures = pictures or [(None, "")] * len(records)
    cards = [Card(name=f"{r['label']}: {r['target_head']}", kind=r["kind"], numbers=r["headline"],
                  detail=f"from {r['source_head']}, {r['qa']['seconds']} s", output=r["output"],
                  report=r["report"], page=r["page"], picture=png, picture_note=why)
             for r, (png, why) in zip(records, pictures)]
    text = ("Hair retargeted with a tetrahedral cage and as-rigid-as-possible deformation, then repaired (roots on the "
            "scalp, no new penetration); a garment transferred by proportional scaling and shape-preserving "
            f"optimization, never inside the skin. Finished in {seconds} s.",
            "Each picture is a still of the result's interactive report (the source on the left, the result on the "
            "right; the report adds QA tables and histograms and works offline); the numbers are the QA report's own.")
    return overview_page("dresser demo", text, cards, note)
