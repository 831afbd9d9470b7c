"""``dresser batch`` writes nothing outside ``-o DIR`` (issue 30, item 3): what a row writes is relative to DIR and must
resolve inside it (symlinks followed) unless ``--allow-outside``; no row writes a file another row reads or writes;
folders are made only for the files written and taken away again when the job fails; a folder that cannot be
written into fails the job (and the single command) before any work, naming the folder."""

from __future__ import annotations

import csv
import json
import os
import shutil
from pathlib import Path

import pytest

import dresser.io
import dresser.io.common
import dresser.jobs.hair
from dresser.cli import main

COLUMNS = ["kind", "source_head", "hair", "target_head", "output", "report", "report_html", "save_binding", "binding"]
HEADS = ("mh_head_00_base", "mh_head_01_cauc_male", "mh_head_07_child")


@pytest.fixture
def scene(data, tmp_path):
    """tmp/in: the source head, its hair cards and two target heads; the output folder tmp/work/out (two levels down,
    so that every escape below lands inside tmp) holding a target a row reads (heads/t.obj), a folder ``same`` and the
    symlinks ``alias -> same`` and ``away -> tmp/elsewhere`` (out of DIR)."""
    inp = tmp_path / "in"
    inp.mkdir()
    for name in HEADS:
        shutil.copy(data / f"heads/{name}.obj", inp)
    shutil.copy(data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj", inp / "cards.obj")
    out = tmp_path / "work" / "out"
    (out / "heads").mkdir(parents=True)
    shutil.copy(data / "heads/mh_head_05_wide_fat.obj", out / "heads/t.obj")
    (out / "same").mkdir()
    (tmp_path / "elsewhere").mkdir()
    os.symlink(out / "same", out / "alias")
    os.symlink(tmp_path / "elsewhere", out / "away")
    os.symlink(tmp_path / "elsewhere" / "p.html", out / "p.obj.html")  # a page name pointing out of DIR
    return tmp_path


def _row(target="in/mh_head_01_cauc_male.obj", **cells):
    return {"kind": "hair", "source_head": "in/mh_head_00_base.obj", "hair": "in/cards.obj", "target_head": target,
            **cells}


def _write_jobs(path, rows):
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    return path


def _tree(root):
    """Every file, folder and symlink under ``root`` (links not followed): {relative path: (kind, bytes, mtime)};
    folders carry neither (their times change as entries come and go)."""
    out = {}
    for folder, dirs, files in os.walk(root):
        for name in dirs + files:
            p = Path(folder) / name
            st = p.lstat()
            kind = "link" if p.is_symlink() else "dir" if p.is_dir() else "file"
            out[p.relative_to(root).as_posix()] = ((kind, p.read_bytes(), st.st_mtime_ns) if kind == "file" else
                                                    (kind, os.readlink(p) if kind == "link" else None, None))
    return out


def test_what_a_row_writes_stays_in_the_output_folder(scene, monkeypatch, capsys):
    tmp = scene
    out = tmp / "work" / "out"
    root = os.path.realpath(out)
    outside = f"is outside the output folder {root}"
    allow = "pass --allow-outside to allow it"
    # (row, its refusal line without the "row N: " prefix, or None for a row that runs)
    cases = [
        (_row("work/out/heads/t.obj", output="hair/on_t.obj", report="reports/on_t.json",
              report_html="pages/on_t.html", save_binding="bindings/cards.npz"), None),
        (_row(output="heads/t2.obj"), f"writes {root}/heads/t2.obj, which row 13 reads (its target_head)"),
        (_row(output="../x.obj"), f"output ../x.obj {outside} ({allow})"),
        (_row(output=str(tmp / "abs.obj")), f"output {tmp}/abs.obj {outside} ({allow})"),
        (_row(output="deep/../../../x.obj"), f"output deep/../../../x.obj {outside} ({allow})"),
        (_row(output="away/x.obj"), f"output away/x.obj {outside} (it resolves to {tmp}/elsewhere/x.obj; {allow})"),
        (_row(output="r6.obj", report="../r.json"), f"report ../r.json {outside} ({allow})"),
        (_row(output="heads/t.obj"), f"writes {root}/heads/t.obj, which row 1 reads (its target_head)"),
        (_row("in/mh_head_07_child.obj", output="same/b.obj", report="reports/{target}.json"), None),
        (_row(output="alias/b.obj"), f"writes {root}/alias/b.obj, as row 9 does (as {root}/same/b.obj)"),
        (_row(output=".batch/x.obj"), f"output .batch/x.obj is in the batch's state folder {root}/.batch"),
        (_row(output="r12.obj", report="summary.json"), f"report summary.json is the batch's own {root}/summary.json"),
        # refused itself, it still keeps row 2 from writing over its target
        (_row("work/out/heads/t2.obj", output="../y.obj"), f"output ../y.obj {outside} ({allow})"),
        (_row(output="r14.obj", report_html="../page.html"), f"report_html ../page.html {outside} ({allow})"),
        (_row(output="r15.obj", save_binding=str(tmp / "b.npz")), f"save_binding {tmp}/b.npz {outside} ({allow})"),
        (_row(output="p.obj"),
         f"report page p.obj.html {outside} (it resolves to {tmp}/elsewhere/p.html; {allow})"),
        (_row(output="r17.obj", report="r17.obj"), f"report {root}/r17.obj is also its output"),
        (_row(output="in_own.obj", target="work/out/in_own.obj"),
         f"output {root}/in_own.obj is the input {root}/in_own.obj: refusing to overwrite an input"),
        # runs and fails: reading its target (before any folder is made) ...
        (_row("in/no_such_head.obj", output="never/x.obj"), None),
        # ... and writing its report, after its output: the output, and the folders made for both, go again
        (_row(output="made/deep/c.obj", report="made2/c.json"), None),
    ]
    shutil.copy(tmp / "in/mh_head_07_child.obj", out / "heads/t2.obj")
    shutil.copy(tmp / "in/mh_head_07_child.obj", out / "in_own.obj")
    jobs = _write_jobs(tmp / "jobs.csv", [r for r, _ in cases])
    before = _tree(tmp)

    write_json = dresser.io.common.write_json

    def disk_full_in_made2(path, data, inputs=()):
        if "made2" in str(path):
            raise OSError(28, "No space left on device", str(path))
        return write_json(path, data, inputs)

    monkeypatch.setattr(dresser.io.common, "write_json", disk_full_in_made2)
    assert main(["batch", str(jobs), "-o", str(out), "--workers", "1", "--report-html"]) == 1
    err = capsys.readouterr().err

    s = json.loads((out / "summary.json").read_text())
    results = {r["job"] + 1: r for r in s["results"]}
    for n, (_, line) in enumerate(cases, 1):
        if line is not None:
            assert results[n]["status"] == "failed" and results[n]["refused"] and not results[n]["ran"], n
            assert results[n]["error"] == f"row {n}: {line}", n
            assert f"dresser: job {n} refused: row {n}: {line}\n" in err
    assert [n for n, r in results.items() if r["status"] == "ok"] == [1, 9]
    assert "no_such_head.obj" in results[19]["error"] and "No space left on device" in results[20]["error"]
    assert not results[19].get("refused") and not results[20].get("refused")
    assert s["refused"] == 16 and s["counts"] == {"ok": 2, "failed": 18}
    assert json.loads((out / "reports/on_t.json").read_text())["output"] == f"{root}/hair/on_t.obj"

    # nothing changed outside DIR, no input changed, and inside DIR only what the two good rows and the batch write
    after = _tree(tmp)
    assert {k: v for k, v in after.items() if k in before} == before
    made = {k for k in after if k not in before}
    state = {f"work/out/.batch/job-{n - 1:06d}.json" for n in (1, 9)}
    from dresser.report.render import find_chromium

    if find_chromium():  # the pictures of the two pages, for index.html
        state |= {"work/out/.batch/thumbs", *(f"work/out/.batch/thumbs/job-{n - 1:06d}.png" for n in (1, 9))}
    assert made == {"work/out/hair", "work/out/hair/on_t.obj", "work/out/hair/on_t.obj.html", "work/out/reports",
                    "work/out/reports/on_t.json", "work/out/reports/mh_head_07_child.json", "work/out/pages",
                    "work/out/pages/on_t.html", "work/out/bindings", "work/out/bindings/cards.npz",
                    "work/out/same/b.obj", "work/out/same/b.obj.html", "work/out/summary.json", "work/out/index.html",
                    "work/out/.batch", *state}

    # with --allow-outside an absolute path is honoured, and a relative one is still taken from DIR
    out2 = tmp / "work" / "out2"
    jobs2 = _write_jobs(tmp / "jobs2.csv", [_row(output=str(tmp / "abs.obj"), report="../allowed.json",
                                                 binding="work/out/bindings/cards.npz")])
    assert main(["-q", "batch", str(jobs2), "-o", str(out2), "--workers", "1", "--allow-outside"]) == 0
    assert (tmp / "abs.obj").is_file() and (tmp / "work/allowed.json").is_file()
    assert json.loads((out2 / "summary.json").read_text())["results"][0]["binding"] == "file"
    # ... but never onto the batch's own files
    jobs3 = _write_jobs(tmp / "jobs3.csv", [_row(output="x.obj", report=".batch")])
    assert main(["-q", "batch", str(jobs3), "-o", str(out2), "--workers", "1", "--allow-outside"]) == 1
    assert json.loads((out2 / "summary.json").read_text())["results"][0]["error"] == (
        f"row 1: report .batch is in the batch's state folder {os.path.realpath(out2)}/.batch")


@pytest.fixture
def read_only(monkeypatch):
    """Make a folder read-only for this process: ``read_only(folder)``. Root writes through permission bits, so as
    root ``os.access`` is also made to answer for that folder as it does for any other user."""
    made = []

    def make(folder):
        folder.chmod(0o555)
        made.append(os.path.realpath(folder))
        return folder

    if os.geteuid() == 0:
        real = os.access

        def access(path, mode, **kw):
            if mode & os.W_OK and os.path.realpath(path) in made:
                return False
            return real(path, mode, **kw)

        monkeypatch.setattr(os, "access", access)
    yield make
    for folder in made:
        os.chmod(folder, 0o755)


def test_a_folder_that_cannot_be_written_into_fails_before_any_work(scene, read_only, monkeypatch, capsys):
    tmp = scene
    out = tmp / "work" / "out"
    (out / "ro").mkdir()
    ro = read_only(out / "ro")
    root = os.path.realpath(out)

    def no_work(*args, **kwargs):
        raise AssertionError("the work began")

    # the single command: its inputs read and checked, then refused before the binding
    monkeypatch.setattr(dresser.jobs.hair, "bind", no_work)
    argv = ["hair", "--source-head", str(tmp / "in/mh_head_00_base.obj"), "--hair", str(tmp / "in/cards.obj"),
            "--target-head", str(tmp / "in/mh_head_01_cauc_male.obj"), "-o", str(ro / "x.obj")]
    assert main(argv) == 2
    assert capsys.readouterr().err == f"dresser: error: cannot write into {root}/ro (permission denied)\n"

    # a batch: those jobs fail before reading anything; the job file's other row is not touched by it
    monkeypatch.setattr(dresser.io, "read", no_work)
    jobs = _write_jobs(tmp / "jobs.csv", [_row(output="ro/x.obj"), _row(output="ok.obj", report="ro/sub/r.json"),
                                          _row(output="ro/sub/deeper/y.obj")])
    assert main(["-q", "batch", str(jobs), "-o", str(out), "--workers", "1"]) == 1
    s = json.loads((out / "summary.json").read_text())
    assert [r["error"] for r in s["results"]] == [f"cannot write into {root}/ro (permission denied)"] * 3
    assert os.listdir(ro) == []
    capsys.readouterr()

    # an output folder that cannot be written into: refused before any job, naming it
    read_only(out)
    assert main(["-q", "batch", str(jobs), "-o", str(out), "--workers", "1"]) == 2
    assert capsys.readouterr().err == f"dresser: error: cannot write into {root} (permission denied)\n"
