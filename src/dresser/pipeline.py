"""One target at a time, the way every front end runs it (the command line, the Blender add-on).

``hair_onto`` takes a hair binding to one target head: the same topology goes straight in; another topology is first
registered (the source's skin as the binding chose it onto the target's skin, found by itself unless a group is
named), then the hair follows the registered source head and is checked against the target's own skin.
``hair_failures`` / ``garment_failures`` list the guarantees a run's own QA found broken, in words, so every front end
says the same thing and none prints success over them.
"""

from __future__ import annotations

from .progress import bar as _bar


def _quiet_bar(total, desc):
    return _bar(total, desc, False)


def hair_onto(binding, source, target, *, head_group=None, target_group=None, stand_in=None, energy="arap",
              iterations=20, tol=1e-4, repair=True, bar=None, say=None, name="the target"):
    """Retarget ``binding`` (from :func:`dresser.hair.bind_hair` on ``source``) onto the head ``target``.

    ``stand_in``: the source head already registered onto a target of another topology (skips the registration).
    ``bar(total, desc)``: a context manager yielding a step callback (progress); ``say(line)``: notes on the target
    (the skin chosen), without its name. Returns (:class:`~dresser.hair.HairResult`, its report with ``registration`` and
    ``target_skin`` added where they apply).
    """
    from .geometry import same_topology

    bar = bar or _quiet_bar
    other = same_topology(source, target) is not None
    reg_report = skin = target_skin = None
    if other:
        from .geometry.skin import find_skin
        from .geometry.surface import Surface

        if stand_in is None:
            from .register import register

            with bar(6, f"registering the source head onto {name}") as step:
                # the source's skin as the binding chose it (its roots' piece), the target's by itself
                reg = register(source, target, source_group=head_group or binding.skin_mask,
                               target_group=target_group, progress=step)
            stand_in, reg_report = reg.mesh, reg.report
        if target_group is None:
            choice = find_skin(target)
            skin = Surface.from_mesh(target, mask=choice.mask)
            target_skin = {**choice.report(), "summary": choice.summary()}
            if say and target_skin["left_out"]:
                say(target_skin["summary"])
        else:
            skin = Surface.from_mesh(target, group=target_group)
    with bar(iterations, f"retargeting onto {name}") as step:
        result = binding.apply(stand_in if other else target, energy=energy, iterations=iterations, tol=tol,
                               repair=repair, progress=step, target_skin=skin)
    rep = dict(result.report)
    if reg_report is not None:
        rep["registration"] = reg_report
    if target_skin is not None:
        rep["target_skin"] = target_skin
    return result, rep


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
    return (f"{rep['vertices']} vertices; inside the skin {pen['final']} (step 1: {pen['step1']}, source: "
            f"{pen['source']}); body/garment crossings {bg['final']} (source: {bg['source']}); self-intersections "
            f"{sx['final']} (source: {sx['source']}); normal deviation median / p95 {dev['median']:.1f} / "
            f"{dev['p95']:.1f} deg (step 1: {dev1['median']:.1f} / {dev1['p95']:.1f}); min clearance "
            f"{rep['min_clearance']:.3g}")


def hair_failures(rep):
    """The guarantees a hair result's QA found broken, in words (empty: none): hair inside the target's skin that was
    outside the source's, segments through the skin, scalp roots off the target scalp beyond the root tolerance, a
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
    """The guarantees a garment result's QA found broken, in words (empty: none): cloth inside the skin, skin through
    cloth, or cloth through cloth beyond the source's own."""
    what = []
    if rep["penetrating_vertices"]["final"]:
        what.append(f"{rep['penetrating_vertices']['final']} vertices inside the skin")
    if rep["body_garment_crossings"]["final"]:
        what.append(f"{rep['body_garment_crossings']['final']} body/garment edge-triangle crossings")
    sx = rep["self_intersections"]
    if sx["final"] > sx["source"]:
        what.append(f"{sx['final']} self-intersections where the source has {sx['source']}")
    return what


def _ratio(value):
    return "-" if value is None else f"{value:.3f}"
