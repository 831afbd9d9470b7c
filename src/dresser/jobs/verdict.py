"""What a job's results say: one line per result, the guarantees its own QA found broken (in words, the same in
every front end, so none prints success over them), and the exit status."""

from __future__ import annotations

from dataclasses import dataclass


def hair_failures(rep):
    """The guarantees a hair result's QA found broken (empty: none): hair inside the target's skin that was outside
    the source's, segments through the skin, scalp roots off the target scalp beyond the root tolerance, a
    registration that failed its own check. Hair points in inverted cage tets are reported, not a failure: the
    default ARAP does not promise none (``energy='flipfree'`` does, and its report says so)."""
    what = []
    if rep["penetrating_points"]["new"]:
        what.append(f"{rep['penetrating_points']['new']} new hair points inside the skin")
    crossing = rep.get("crossing_segments") or {}
    if crossing.get("after_repair"):
        what.append(f"{crossing['after_repair']} hair segments through the skin")
    check = (rep.get("registration") or {}).get("check")
    if check is not None and not check["passed"]:
        what.append("the registration onto the target failed its check: " + "; ".join(check["failed"]))
    roots = rep.get("root_offset") or {}
    if roots.get("off_scalp"):
        what.append(f"{roots['off_scalp']} of {roots['on_scalp']} scalp roots off the target scalp (more than "
                    f"{roots['tolerance']:.3g} away)")
    return what


def garment_failures(rep):
    """The guarantees a garment result's QA found broken (empty: none): cloth inside the skin, skin through cloth,
    or cloth through cloth beyond the source's own."""
    what = []
    if rep["penetrating_vertices"]["final"]:
        what.append(f"{rep['penetrating_vertices']['final']} vertices inside the skin")
    hair = rep.get("under_hair")
    if hair:
        left = hair["crossings_after"]
        if left["segments"] or left["garment_edges"]:
            what.append(f"hair through the garment in {left['segments'] + left['garment_edges']} places "
                        f"({left['segments']} hair segments through it, {left['garment_edges']} garment edges through "
                        "cards)")
        if hair["inside_skin"]["new"]:
            what.append(f"{hair['inside_skin']['new']} hair points pressed into the skin")
    if rep["body_garment_crossings"]["final"]:
        what.append(f"{rep['body_garment_crossings']['final']} body/garment edge-triangle crossings")
    if "garments" not in rep:
        sx = rep["self_intersections"]
        if sx["final"] > sx["source"]:
            what.append(f"{sx['final']} self-intersections where the source has {sx['source']}")
        return what
    def name(x):  # a job names its garments by their files; a Python call's report numbers them from 1
        return f"garment {x + 1}" if isinstance(x, int) else str(x)

    for i, g in enumerate(rep["garments"]):  # an outfit: each garment, then each pair worn together
        sx = g["self_intersections"]
        if sx["final"] > sx["source"]:
            what.append(f"{name(g.get('garment', i))}: {sx['final']} self-intersections where the source has "
                        f"{sx['source']}")
    for pair in rep.get("garment_pairs", []):
        c = pair["crossings"]
        if c["final"] > c["source"]:
            what.append(f"{name(pair['a'])} and {name(pair['b'])}: {c['final']} crossings between them where the "
                        f"source has {c['source']}")
    return what


def register_failures(rep):
    """The checks a registration failed (empty: none)."""
    return [] if rep["check"]["passed"] else ["; ".join(rep["check"]["failed"])]


FAILURES = {"hair": hair_failures, "garment": garment_failures, "register": register_failures}


def hair_summary(rep):
    """One line of a hair result's report."""
    pen, roots = rep["penetrating_points"], rep["root_offset"]
    return (f"{rep['points']} points; new penetrations {pen['new']} (source had {pen['source']} inside on purpose); "
            f"inverted tets {rep['inverted_tets']}; roots on scalp {roots['on_scalp']}, max offset "
            f"{roots['max']:.3g}; length ratio {_ratio(rep['length_ratio']['median'])} "
            f"(head scale {rep['head_scale']:.3f})")


def garment_summary(rep):
    """One line of a garment result's report."""
    pen, bg, sx = rep["penetrating_vertices"], rep["body_garment_crossings"], rep["self_intersections"]
    dev, dev1 = rep["normal_deviation_deg"], rep["normal_deviation_deg_step1"]
    outfit = ""
    if "garment_pairs" in rep:
        c = [p["crossings"] for p in rep["garment_pairs"]]
        outfit = (f"{len(rep['garments'])} garments; crossings between them {sum(x['final'] for x in c)} (source: "
                  f"{sum(x['source'] for x in c)}); ")
    hair = rep.get("under_hair")
    if hair:
        b, a = hair["crossings_before"], hair["crossings_after"]
        outfit += (f"hair under it ({hair['output']}): {hair['points_pressed']} points pressed (up to "
                   f"{hair['largest_press']:.3g}), "
                   f"crossings {b['segments'] + b['garment_edges']} -> {a['segments'] + a['garment_edges']}; ")
    return (f"{outfit}{rep['vertices']} vertices; inside the skin {pen['final']} (step 1: {pen['step1']}, source: "
            f"{pen['source']}); body/garment crossings {bg['final']} (source: {bg['source']}); self-intersections "
            f"{sx['final']} (source: {sx['source']}); normal deviation median / p95 {dev['median']:.1f} / "
            f"{dev['p95']:.1f} deg (step 1: {dev1['median']:.1f} / {dev1['p95']:.1f}); min clearance "
            f"{rep['min_clearance']:.3g}")


def register_summary(rep, seconds):
    """One line of a registration's report."""
    d = rep["distance"]
    return (f"{rep['source_vertices']} vertices; distance to the target median {100 * d['median_relative']:.3f} % / "
            f"p95 {100 * d['p95_relative']:.3f} % of its diagonal over {rep['overlap_faces']} overlapping faces; "
            f"flipped triangles {rep['flipped_triangles']}; scale {rep['similarity']['scale']:.4g}; {seconds:.1f} s")


def _ratio(value):
    return "-" if value is None else f"{value:.3f}"


@dataclass(frozen=True)
class Verdict:
    """A run's last word: ``lines`` (one per result whose QA found a guarantee broken, as notes with
    ``allow_imperfect``) and the exit status: 1 when any guarantee is broken (0 with ``allow_imperfect``)."""

    status: int
    lines: tuple


def verdict(kind, reports, allow_imperfect=False):
    """The :class:`Verdict` of a job's reports ({target: report}, each naming its ``output``)."""
    rule, sep = FAILURES[kind], "; " if kind == "register" else ", "
    broken = [f"QA failed for {rep['output']}: " + sep.join(what) for rep in reports.values() if (what := rule(rep))]
    prefix = "dresser: note: " if allow_imperfect else "dresser: "
    return Verdict(1 if broken and not allow_imperfect else 0, tuple(prefix + line for line in broken))
