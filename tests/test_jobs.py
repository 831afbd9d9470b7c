"""The jobs layer: one option table under every front end, typed jobs checked as the command line checks them, the
same steps (and bytes) from Python as from the command line, and one verdict."""

from __future__ import annotations

import contextlib
import dataclasses
import io as _io
from pathlib import Path

import pytest

from dresser import jobs
from dresser.cli import main
from dresser.errors import ValidationError
from dresser.jobs import options

DATA = Path(__file__).parent / "data"


@pytest.mark.parametrize("cls", [jobs.HairJob, jobs.GarmentJob, jobs.RegisterJob])
def test_every_option_is_a_field_of_its_job_and_the_reverse(cls):
    assert [f.name for f in dataclasses.fields(cls)] == list(options.names(cls.kind))


def test_the_tables_say_which_options_are_files_and_which_decide_a_binding():
    assert options.names("hair", role="read") == ("source_head", "target_head", "hair", "binding", "correspondence")
    assert set(options.names("garment", role="write")) == {"output", "hair_out", "save_binding", "report", "report_html"}
    assert "under_hair" in options.names("garment", role="read")
    assert options.names("hair", binding=True) == ("source_head", "hair", "units", "binding", "head_group",
                                                   "edge_length", "levels")
    job = jobs.GarmentJob(source_body="b.obj", target_body=["t.obj"], source_skeleton="s.json",
                          target_skeleton=["ts.json"], garment="g.obj", output="o.obj", margin=0.02)
    assert options.binding_options(job) == {"layers": None, "rigid": "auto", "rigid_group": None, "tight_group": None,
                                            "body_group": None, "margin": 0.02, "units": None}


@pytest.mark.parametrize("change, line", [
    ({"levels": 13}, "--levels: needs a finite number >= 0 and <= 12, got 13"),
    ({"edge_length": 0}, "--edge-length: needs a finite number > 0, got 0"),
    ({"tol": float("nan")}, "--tol: needs a finite number >= 0, got nan"),
    ({"energy": "fast"}, "--energy fast: use one of arap, laplacian, flipfree"),
    ({"target_head": "t.obj"}, "--target-head: expected a list, got 't.obj'"),
    ({"no_repair": "yes"}, "--no-repair: expected true or false, got 'yes'"),
    ({"hair": None}, "--hair is required")])
def test_a_job_made_in_python_is_checked_as_the_command_line_checks_its_text(change, line):
    kw = dict(source_head="s.obj", target_head=["t.obj"], hair="h.obj", output="o.obj")
    with pytest.raises(ValidationError) as e:
        jobs.HairJob(**{**kw, **change})
    assert str(e.value) == line


def test_a_python_job_gives_the_command_lines_bytes(tmp_path):
    """The same job through :func:`dresser.jobs.hair.run` and through ``dresser hair``: the same output bytes and
    the same verdict."""
    argv = dict(source_head=str(DATA / "heads/mh_head_00_base.obj"),
                target_head=[str(DATA / "heads/mh_head_07_child.obj")],
                hair=str(DATA / "hair/makehuman_cards/short02_on_mh_head_00_base.obj"))
    run = jobs.hair.run(jobs.HairJob(**argv, output=str(tmp_path / "py.obj")))
    assert [str(p) for p, _, _ in run.outputs] == [str(tmp_path / "py.obj")]
    with contextlib.redirect_stdout(_io.StringIO()):
        assert main(["-q", "hair", "--source-head", argv["source_head"], "--target-head", *argv["target_head"],
                     "--hair", argv["hair"], "-o", str(tmp_path / "cli.obj")]) == 0
    assert (tmp_path / "py.obj").read_bytes() == (tmp_path / "cli.obj").read_bytes()
    v = jobs.verdict.verdict("hair", run.reports)
    assert v == jobs.Verdict(0, ())


def test_the_verdict_words_every_broken_guarantee_once():
    rep = {"output": "o.obj", "penetrating_vertices": {"final": 2}, "body_garment_crossings": {"final": 0},
           "self_intersections": {"final": 5, "source": 3}}
    assert jobs.verdict.verdict("garment", {"t": rep}) == jobs.Verdict(1, (
        "dresser: QA failed for o.obj: 2 vertices inside the skin, 5 self-intersections where the source has 3",))
    assert jobs.verdict.verdict("garment", {"t": rep}, allow_imperfect=True).status == 0
    assert jobs.verdict.verdict("garment", {"t": rep}, allow_imperfect=True).lines[0].startswith(
        "dresser: note: QA failed for o.obj")
