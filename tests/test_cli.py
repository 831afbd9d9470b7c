"""The command line: info, convert, safe writing."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest

from dresser import OutputError, io
from dresser.cli import main
from dresser.parallel import _multiarray

# counts from the shared data README (and the files' own headers)
EXPECTED = {
    "heads/mh_head_00_base.obj": dict(kind="mesh", vertices=4244, faces=8440),
    "heads/ict_head_00_neutral.obj": dict(kind="mesh", vertices=11248, faces=22288),
    "hair/tressfx_head_max4/head_max4.obj": dict(kind="mesh", vertices=9693, faces=18574),
    "bodies/neutral_default/body_skin.obj": dict(kind="mesh", vertices=13380, faces=13378, closed=True,
                                                boundary_loops=0),
    "garments/neutral_default/male_casualsuit02.obj": dict(kind="mesh", vertices=2136, faces=2060),
    "garments/neutral_default/fedora.obj": dict(kind="mesh", vertices=634, faces=622),
    "hair/makehuman_cards/short02_on_mh_head_00_base.obj": dict(kind="mesh", vertices=1755, faces=3344),
    "hair/tressfx_head_max4/hair_free_16_guide.tfx": dict(kind="curves", strands=3942, points=3942 * 16),
    "hair/tressfx_head_max4/hair_front_16_guide.tfx": dict(kind="curves", strands=93, points=93 * 16),
    "hair/tressfx_head_max4/hair_pulled_16_guide.tfx": dict(kind="curves", strands=517, points=517 * 16),
    "hair/tressfx_head_max4/hair_tail_16_guide.tfx": dict(kind="curves", strands=474, points=474 * 16),
    "bodies/neutral_default/skeleton_default.json": dict(kind="skeleton", bones=163),
}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_info_json_counts(data, capsys, name):
    assert main(["info", "--json", str(data / name)]) == 0
    d = json.loads(capsys.readouterr().out)
    for key, value in EXPECTED[name].items():
        assert d[key] == value, key
    if d["kind"] == "curves":
        assert d["points_per_strand"] == {"min": 16, "median": 16.0, "max": 16}
    if d["kind"] == "mesh":
        assert d["bbox"]["diagonal"] > 0 and d["mean_edge_length"] > 0


def test_info_text_reports_topology(data, capsys):
    assert main(["info", str(data / "hair/tressfx_head_max4/head_max4.obj")]) == 0
    out = capsys.readouterr().out
    assert "vertices          9693" in out and "pieces            20" in out
    assert "boundary loops    55" in out and "non-manifold edges 94" in out and "closed            no" in out
    assert "Head_head (3438)" in out and "uv                per-corner" in out


def test_convert_reports_what_the_format_cannot_hold(data, tmp_path, capsys):
    out = tmp_path / "h.hair"
    assert main(["convert", str(data / "hair/tressfx_head_max4/hair_front_16_guide.tfx"), str(out)]) == 0
    err = capsys.readouterr().err
    assert "cannot hold curve attribute 'root_uv'" in err and "float32" in err
    assert io.read(out).n_curves == 93


def test_convert_strict_writes_nothing_when_something_would_be_lost(data, tmp_path, capsys):
    out = tmp_path / "h.hair"
    assert main(["convert", "--strict", str(data / "hair/tressfx_head_max4/hair_front_16_guide.tfx"), str(out)]) == 2
    assert "cannot hold" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_convert_refuses_a_kind_the_format_cannot_hold(data, tmp_path, capsys):
    assert main(["convert", str(data / "heads/mh_head_00_base.obj"), str(tmp_path / "x.tfx")]) == 2
    assert "hold curves, not mesh" in capsys.readouterr().err
    assert not list(tmp_path.iterdir())


def test_output_equal_to_input_is_refused(data, tmp_path, capsys):
    src = tmp_path / "head.obj"
    src.write_bytes((data / "heads/mh_head_00_base.obj").read_bytes())
    before = src.read_bytes()
    assert main(["convert", str(src), str(src)]) == 2
    assert "refusing to overwrite an input" in capsys.readouterr().err
    link = tmp_path / "link.obj"
    os.symlink(src, link)
    assert main(["convert", str(src), str(link)]) == 2
    assert src.read_bytes() == before


def test_missing_output_folder(data, tmp_path, capsys):
    assert main(["convert", str(data / "heads/mh_head_00_base.obj"), str(tmp_path / "no" / "x.ply")]) == 2
    assert "does not exist" in capsys.readouterr().err


def test_failed_write_leaves_the_old_output_and_no_temporary(data, tmp_path, monkeypatch):
    out = tmp_path / "out.obj"
    out.write_text("old content\n")
    mesh = io.read(data / "heads/mh_head_00_base.obj")
    fmt = io.format_for(out)

    def broken_writer(path, obj, **options):
        with open(path, "w") as fh:
            fh.write("partial")
        raise RuntimeError("disk full")

    monkeypatch.setattr(io, "_FORMATS", {**io._FORMATS, "obj": fmt.__class__(fmt.name, fmt.extensions, fmt.kinds,
                                                                           fmt.reader, broken_writer)})
    with pytest.raises(RuntimeError):
        io.write(out, mesh)
    assert out.read_text() == "old content\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out.obj"]


def test_outputs_get_normal_permissions(data, tmp_path):
    out = tmp_path / "x.ply"
    io.write(out, io.read(data / "garments/neutral_default/fedora.obj"))
    umask = os.umask(0)
    os.umask(umask)
    assert (out.stat().st_mode & 0o777) == (0o666 & ~umask)


def test_inputs_are_never_modified(data, tmp_path):
    src = data / "hair/tressfx_head_max4/hair_pulled_16_guide.tfx"
    before = src.read_bytes(), src.stat().st_mtime_ns
    for ext in (".obj", ".hair", ".usda", ".tfx"):
        assert main(["-q", "convert", str(src), str(tmp_path / f"x{ext}")]) == 0
    assert (src.read_bytes(), src.stat().st_mtime_ns) == before


def test_write_refuses_inputs_through_the_library(data, tmp_path):
    src = tmp_path / "a.obj"
    src.write_bytes((data / "garments/neutral_default/fedora.obj").read_bytes())
    with pytest.raises(OutputError):
        io.write(src, io.read(src), inputs=[src])


def test_python_dash_m_and_console_script(data):
    r = subprocess.run([sys.executable, "-m", "dresser", "info", "--json", str(data / "garments/neutral_default/fedora.obj")],
                       capture_output=True, text=True, check=True)
    assert json.loads(r.stdout)["vertices"] == 634
    r = subprocess.run([sys.executable, "-m", "dresser", "info", str(data / "nope.obj")], capture_output=True, text=True)
    assert r.returncode == 2 and r.stderr.count("\n") == 1 and "Traceback" not in r.stderr


_LEAVE = """
import atexit, ctypes, sys
libc = ctypes.CDLL(None)
atexit.register(lambda: print("handler ran", flush=True))
atexit.register(lambda: libc.printf(b"printed by C\\n"))  # C's stdio, a pipe: buffered until flushed
print("before", end="")  # Python's stdout, not flushed
sys.argv = ["dresser", *sys.argv[1:]]
from dresser.cli import run
run()
print("not reached")
"""


@pytest.mark.parametrize("ok", [True, False])
def test_the_command_leaves_with_mains_status_after_the_exit_handlers(data, ok):
    """dresser.cli.run (the console script, python -m dresser) skips the interpreter's teardown: the status is
    main's, the exit handlers run, and what Python and C buffered reaches the pipe."""
    target = data / ("garments/neutral_default/fedora.obj" if ok else "nope.obj")
    env = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}  # which unbuffers C's stdio too
    r = subprocess.run([sys.executable, "-c", _LEAVE, "info", "--json", str(target)], capture_output=True, text=True,
                       env=env)
    assert r.returncode == (0 if ok else 2), r.stderr
    assert r.stdout.startswith("before") and "not reached" not in r.stdout
    assert "handler ran" in r.stdout and "printed by C" in r.stdout
    if ok:
        assert json.loads(r.stdout[len("before"):r.stdout.rindex("}") + 1])["vertices"] == 634
    else:
        assert r.stderr.count("\n") == 1 and r.stderr.startswith("dresser: error: ")


def test_no_command_prints_help(capsys):
    assert main([]) == 2
    assert "info" in capsys.readouterr().out


def test_info_on_several_files_in_json(data, capsys):
    files = [str(data / "garments/neutral_default/fedora.obj"), str(data / "bodies/neutral_default/skeleton_default.json")]
    assert main(["info", "--json", *files]) == 0
    d = json.loads(capsys.readouterr().out)
    assert [x["kind"] for x in d] == ["mesh", "skeleton"]
    assert np.isclose(d[0]["bbox"]["diagonal"], np.linalg.norm(np.subtract(d[0]["bbox"]["max"], d[0]["bbox"]["min"])))


def test_demo_writes_results_reports_and_page(demo_dir):
    from html.parser import HTMLParser

    out, printed = demo_dir
    assert f"open {out.resolve() / 'index.html'}" in printed
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["results"]) == 4
    for rec in summary["results"]:
        hair = io.read(out / rec["output"])
        report = json.loads((out / rec["report"]).read_text())
        count = report.get("points", report.get("vertices"))
        assert count == (hair.n_vertices if hasattr(hair, "n_vertices") else hair.n_points)
        assert rec["qa"]["new_penetrations"] == 0
    page = (out / "index.html").read_text()

    class Links(HTMLParser):
        def __init__(self):
            super().__init__()
            self.links = []

        def handle_starttag(self, tag, attrs):
            self.links += [v for k, v in attrs if k in ("href", "src")]

    parser = Links()
    parser.feed(page)
    # offline: links to local files only; pictures embedded
    files = [link for link in parser.links if not link.startswith("data:image/png;base64,")]
    assert files and all((out / link).exists() for link in files)
    assert {r["page"] for r in summary["results"]} == {"short02_cards.html", "tressfx_front.html", "casualsuit.html"}
    assert all(p in parser.links for p in ("short02_cards.html", "tressfx_front.html", "casualsuit.html"))


def test_progress_bars_only_on_a_terminal(data, tmp_path):
    """Under a pseudo-terminal the hair command draws a bar on stderr; redirected or with -q it prints none."""
    import os
    import pty

    args = [sys.executable, "-m", "dresser", "hair", "--source-head", str(data / "heads/mh_head_00_base.obj"),
            "--target-head", str(data / "heads/mh_head_05_wide_fat.obj"), "--energy", "laplacian",
            "--hair", str(data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj"), "-o", str(tmp_path / "o.obj")]
    r = subprocess.run(args, capture_output=True, text=True)
    assert r.returncode == 0 and "binding the hair" not in r.stderr
    master, slave = pty.openpty()
    p = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=slave)
    os.close(slave)
    chunks = []
    while True:
        try:
            chunk = os.read(master, 4096)
        except OSError:
            break
        if not chunk:
            break
        chunks.append(chunk)
    p.wait()
    os.close(master)
    assert p.returncode == 0 and b"binding the hair" in b"".join(chunks)


def _fake_reader(monkeypatch, reader):
    """Replace the OBJ reader (the registry entry) for one test."""
    from dresser import io as dio

    fmt = dio.formats()["obj"]
    monkeypatch.setitem(dio._FORMATS, "obj", dio.Format(fmt.name, fmt.extensions, fmt.kinds, reader, fmt.writer))


def test_an_unexpected_exception_is_one_internal_error_line(data, capsys, monkeypatch):
    def buggy(path, kind=None):
        raise KeyError("corner 7")

    _fake_reader(monkeypatch, buggy)
    assert main(["info", str(data / "heads/mh_head_00_base.obj")]) == 3
    err = capsys.readouterr().err.strip().splitlines()
    assert err == ["dresser: internal error: KeyError: 'corner 7' (run with --debug for the details)"]
    with pytest.raises(KeyError):
        main(["info", "--debug", str(data / "heads/mh_head_00_base.obj")])


def test_warnings_reach_the_terminal_only_with_debug(data, capsys, monkeypatch):
    import warnings

    from dresser.io import obj

    def noisy(path, kind=None):
        warnings.warn("invalid value encountered in cast", RuntimeWarning)
        return obj.read(path, kind=kind)

    _fake_reader(monkeypatch, noisy)
    head = str(data / "heads/mh_head_00_base.obj")
    assert main(["info", head]) == 0
    assert capsys.readouterr().err == ""
    with warnings.catch_warnings(record=True) as seen:
        warnings.simplefilter("always")
        assert main(["--debug", "info", head]) == 0
    assert any("invalid value" in str(w.message) for w in seen)


def test_argument_errors_are_one_line(capsys):
    assert main(["hair", "--source-head", "a.obj"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("dresser: error: the following arguments are required: ")
    assert "dresser hair --help" in err[0]
    assert main(["frobnicate"]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
    assert main(["--help"]) == 0
    assert main(["info", "--help"]) == 0


def test_a_closed_pipe_ends_quietly(data):
    """`dresser info FILE | head -1`: the reader goes away before dresser writes; no 'Broken pipe' error, no
    traceback, status 141 (as a shell reports a program that died writing to a closed pipe)."""
    proc = subprocess.Popen([sys.executable, "-m", "dresser", "info", str(data / "heads/mh_head_00_base.obj")],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    proc.stdout.close()  # nobody reads: the first write fails
    err = proc.stderr.read().decode()
    assert proc.wait(timeout=60) == 141, err
    assert err == ""


def test_hair_qa_failure_is_said_and_exits_1(data, tmp_path, capsys):
    """Without the repair, the front groom onto the widened cranium leaves hair inside the skin: the run says so,
    one line per target, and exits 1; the result is still written to be looked at."""
    head = io.read(data / "hair/tressfx_head_max4/head_max4.obj")
    V = head.V.copy()
    c = V.mean(axis=0)
    V[:, 0] = c[0] + (V[:, 0] - c[0]) * 1.15  # a wider cranium: the hair must move out with it
    io.write(tmp_path / "wide.obj", head.with_points(V))
    out = tmp_path / "out.tfx"
    status = main(["-q", "hair", "--source-head", str(data / "hair/tressfx_head_max4/head_max4.obj"),
                   "--head-group", "Head_head", "--hair", str(data / "hair/tressfx_head_max4/hair_front_16_guide.tfx"),
                   "--target-head", str(tmp_path / "wide.obj"), "-o", str(out), "--no-repair",
                   "--energy", "laplacian"])
    err = capsys.readouterr().err.strip().splitlines()
    assert status == 1, err
    assert len(err) == 1 and err[0].startswith(f"dresser: QA failed for {out}: ") and "inside the skin" in err[0]
    assert out.exists()
    status = main(["-q", "hair", "--source-head", str(data / "hair/tressfx_head_max4/head_max4.obj"),
                   "--head-group", "Head_head", "--hair", str(data / "hair/tressfx_head_max4/hair_front_16_guide.tfx"),
                   "--target-head", str(tmp_path / "wide.obj"), "-o", str(out), "--no-repair",
                   "--energy", "laplacian", "--allow-imperfect"])
    assert status == 0
    assert capsys.readouterr().err.strip().splitlines() == [err[0].replace("dresser: QA failed", "dresser: note: QA failed")]


def test_hair_qa_status_lists_every_broken_guarantee(capsys):
    from dresser.cli import _verdict
    from dresser.jobs.verdict import verdict

    def _hair_qa_status(reports, allow_imperfect=False):
        return _verdict(verdict("hair", reports, allow_imperfect))

    clean = {"output": "a.tfx", "penetrating_points": {"new": 0}, "crossing_segments": {"after_repair": 0},
             "hair_points_in_inverted_tets": 0}
    assert _hair_qa_status({"a": clean}) == 0 and capsys.readouterr().err == ""
    bad = dict(clean, output="b.tfx", penetrating_points={"new": 3}, crossing_segments={"after_repair": 2},
               hair_points_in_inverted_tets=1, root_offset={"on_scalp": 10, "off_scalp": 2, "tolerance": 0.05})
    assert _hair_qa_status({"a": clean, "b": bad}) == 1
    assert capsys.readouterr().err.splitlines() == [
        "dresser: QA failed for b.tfx: 3 new hair points inside the skin, 2 hair segments through the skin, "
        "2 of 10 scalp roots off the target scalp (more than 0.05 away)"]
    assert _hair_qa_status({"b": bad}, allow_imperfect=True) == 0
    assert capsys.readouterr().err.startswith("dresser: note: QA failed for b.tfx: ")


_PAGES = """
import os, sys
import numpy
import numpy._core  # on numpy 1 an empty stub: the switch is found past it (dresser.parallel._multiarray)
from dresser.cli import main
from dresser.parallel import _multiarray
multiarray = _multiarray(numpy)
code = main(["info", "--json", sys.argv[1]])
print(multiarray._get_madvise_hugepage(), os.environ.get("NUMPY_MADVISE_HUGEPAGE"))
"""


@pytest.mark.skipif(not hasattr(_multiarray(np), "_get_madvise_hugepage"),
                    reason="this numpy has no huge-page switch to read back")
@pytest.mark.parametrize("given, expected", [(None, "False 0"), ("1", "True 1"), ("0", "False 0")])
def test_the_command_line_gives_numpy_small_pages_unless_the_user_chose(data, given, expected, tmp_path):
    # numpy's huge pages are faulted in from a virtual machine's host afresh (dresser.parallel.small_pages); the
    # command line turns them off for itself and the workers it starts, and a user's own setting stands
    env = {k: v for k, v in os.environ.items() if k != "NUMPY_MADVISE_HUGEPAGE"}
    if given is not None:
        env["NUMPY_MADVISE_HUGEPAGE"] = given
    r = subprocess.run([sys.executable, "-c", _PAGES, str(data / "garments/neutral_default/fedora.obj")],
                       capture_output=True, text=True, check=True, env=env, cwd=tmp_path)
    assert r.stdout.strip().splitlines()[-1] == expected
