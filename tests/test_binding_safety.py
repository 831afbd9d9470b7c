"""Saved bindings are files from elsewhere (issue 30): a damaged or forged binding is refused in one line with exit
status 2 before anything of it is used; nothing the file names is imported or built; what it declares is bounded;
and a campaign of a few hundred damaged bindings run in child processes ends in no signal, internal error, hang or
changed result."""

from __future__ import annotations

import contextlib
import io as _io
import json
import os
import sys
from pathlib import Path

import numpy as np
import pytest

from dresser.cli import main

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))
import fuzz  # noqa: E402 (the forging helpers and the campaign)


@pytest.fixture(scope="module")
def cases(tmp_path_factory):
    """Strands and cards on a sphere head, the fedora on the bundled neutral body and an outfit (the fedora and
    shoes), each bound and saved."""
    made = fuzz.binding_cases(tmp_path_factory.mktemp("cases"))
    return {c["name"]: c for c in made}


def _out(tmp_path, name, case):
    """Where a case writes: a file, or for an outfit a folder (made, its path with a trailing separator)."""
    if case["ext"] == "/":
        (tmp_path / name).mkdir(exist_ok=True)
        return str(tmp_path / name) + "/"
    return tmp_path / f"{name}{case['ext']}"


def _written(out):
    """Whether a run wrote its output (a folder: any file in it)."""
    out = Path(out)
    return any(out.iterdir()) if out.is_dir() else out.exists()


def _run(case, binding, out):
    err = _io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(_io.StringIO()):
        status = main(["-q", *case["argv"], "-o", str(out), "--binding", str(binding)])
    return status, [line for line in err.getvalue().splitlines() if line.strip()]


def _refused(case, data, tmp_path, name="damaged.npz"):
    """(the binding's path, the one line a run with it printed): refused with status 2, nothing written."""
    path = tmp_path / name
    path.write_bytes(data)
    out = _out(tmp_path, "out", case)
    status, lines = _run(case, path, out)
    assert status == 2 and len(lines) == 1, (status, lines)
    assert not _written(out)
    return path, lines[0]


def _entry(case, where):
    """(entry name, the size its values index) of the array the loader checks as ``where``."""
    for name, t in fuzz.binding_trace(case).items():
        if t["where"] == where:
            return name, t["index"]
    raise KeyError(where)


def _npy(a):
    buf = _io.BytesIO()
    np.lib.format.write_array(buf, a, allow_pickle=False)
    return buf.getvalue()


def _with_array(case, name, change):
    entries, meta = fuzz.read_binding(Path(case["binding"]).read_bytes())
    a = np.load(_io.BytesIO(entries[name]), allow_pickle=False).copy()
    entries[name] = _npy(change(a))
    return entries, meta


def test_an_untouched_binding_gives_the_fresh_result(cases, tmp_path):
    for case in cases.values():
        out = _out(tmp_path, case["name"], case)
        assert _run(case, case["binding"], out) == (0, [])
        assert fuzz._output_bytes(out) == case["reference"]


@pytest.mark.parametrize("value, why", [
    ("size", "index {size}, expected below {size} (cage_V)"),
    ("size + 2**31 - 1", "index 2147483647, expected below {size} (cage_V)"),
    ("-1", "index -1, expected 0 or more"),
    ("-2**31", "index -2147483648, expected 0 or more")])
def test_indices_out_of_range_are_refused_even_with_matching_digests(cases, tmp_path, value, why):
    """An index one past the end, 2^31 past it, negative: the cage's tets into its vertices (the ARAP kernel's input),
    with the digests made to match (the loader's own checks, not the digests, refuse it)."""
    case = cases["strands"]
    name, size = _entry(case, "binding.cage.T")

    def change(a):
        flat = a.reshape(-1)
        flat[5] = max(min(eval(value, {"size": size}), np.iinfo(a.dtype).max), np.iinfo(a.dtype).min)
        return a

    path, line = _refused(case, fuzz.write_binding(*_with_array(case, name, change)), tmp_path)
    assert line == f"dresser: error: {path}: not a valid dresser binding: binding.cage.T: " + why.format(size=size)


@pytest.mark.parametrize("field, value, why", [
    ("binding.cage.X", np.nan, "holds values that are not finite"),
    ("binding.cage.X", np.inf, "holds values that are not finite"),
    ("binding.solver.G", 1e300, "holds values up to 1e+300, larger than any number of a binding"),
    ("binding.cage.X", 1e6, "holds points far outside the inputs it was made from")])
def test_numbers_that_are_not_finite_or_far_off_are_refused(cases, tmp_path, field, value, why):
    case = cases["strands"]
    name, _ = _entry(case, field)

    def change(a):
        a.reshape(-1)[7] = value
        return a

    path, line = _refused(case, fuzz.write_binding(*_with_array(case, name, change)), tmp_path)
    assert line == f"dresser: error: {path}: not a valid dresser binding: {field}: {why}"


def test_wrong_shapes_and_dtypes_are_refused(cases, tmp_path):
    case = cases["strands"]
    name, _ = _entry(case, "binding.cage.X")
    n = np.load(_io.BytesIO(fuzz.read_binding(Path(case["binding"]).read_bytes())[0][name])).shape[0]
    for change, why in ((lambda a: a[:-1], f"an array of shape ({n - 1}, 3): {n - 1}, expected {n} (cage_V)"),
                        (lambda a: a[..., None], f"an array of shape ({n}, 3, 1), expected 2 dimensions"),
                        (lambda a: a.view(np.int64), "an array of int64, expected float64"),
                        (lambda a: a.astype(np.float32), "an array of float32, expected float64")):
        path, line = _refused(case, fuzz.write_binding(*_with_array(case, name, change)), tmp_path)
        assert line == f"dresser: error: {path}: not a valid dresser binding: binding.cage.X: {why}"


@pytest.mark.parametrize("name", ["os:system", "dresser.batch:Path", "dresser.register:cKDTree",
                                  "dresser.__main__:main", "builtins:eval", "Surface", "dresser.cage.build_cage:Cage"])
def test_classes_the_file_names_are_never_imported_or_built(cases, tmp_path, name):
    """The class of every object is the one the schema expects at its place: a foreign name, a class that a dresser
    module merely imports, another dresser class, ``dresser.__main__`` (which would run the command line on import)
    are all refused by name, and nothing is imported."""
    case = cases["strands"]
    entries, meta = fuzz.read_binding(Path(case["binding"]).read_bytes())
    meta["tree"]["fields"]["cage"]["$obj"] = name
    before = set(sys.modules)
    path, line = _refused(case, fuzz.write_binding(entries, meta), tmp_path)
    assert line == (f"dresser: error: {path}: not a valid dresser binding: binding.cage: names the class {name!r}, "
                    f"expected 'Cage'")
    assert "dresser.__main__" not in set(sys.modules) - before


def test_a_dict_naming_a_class_is_refused(cases, tmp_path):
    """A ``$dict`` with a ``$class`` would have called that class on the file's data."""
    case = cases["strands"]
    entries, meta = fuzz.read_binding(Path(case["binding"]).read_bytes())
    meta["tree"]["fields"]["params"]["$class"] = "dresser.model._frozen:FrozenDict"
    path, line = _refused(case, fuzz.write_binding(entries, meta), tmp_path)
    assert line == f"dresser: error: {path}: not a valid dresser binding: binding.params: expected a dict"


@pytest.mark.parametrize("value, why", [("-1.0", "-1.0, expected a number >= 0"), ("inf", "inf is not finite"),
                                        ("1e300", "1e+300, larger than any number of a binding")])
def test_options_out_of_their_range_are_refused(cases, tmp_path, value, why):
    """A garment's margin of -1 made the untangling hang, inf an IndexError after 14 s."""
    case = cases["fedora"]
    entries, meta = fuzz.read_binding(Path(case["binding"]).read_bytes())
    meta["tree"]["fields"]["margin"] = {"$float": value}
    path, line = _refused(case, fuzz.write_binding(entries, meta), tmp_path)
    assert line == f"dresser: error: {path}: not a valid dresser binding: binding.margin: {why}"


def test_a_changed_binding_is_refused_by_its_digests(cases, tmp_path):
    """Changed after saving (an array, or the header), without the digests made to match: refused, whatever else
    it holds, with a line that says to bind again."""
    case = cases["fedora"]
    entries, meta = fuzz.read_binding(Path(case["binding"]).read_bytes())
    name, _ = _entry(case, "binding.body_distance")

    def change(a):
        a[3] += 1e-3  # a valid value: only the digest tells
        return a

    path, line = _refused(case, fuzz.write_binding(*_with_array(case, name, change), redigest=False), tmp_path)
    assert line == (f"dresser: error: {path}: not a valid dresser binding: entry {name} differs from its digest "
                    f"(changed after it was saved): bind again")
    meta["tree"]["fields"]["margin"] = {"$float": repr(float(meta["tree"]["fields"]["margin"]["$float"]) / 2)}
    path, line = _refused(case, fuzz.write_binding(entries, meta, redigest=False), tmp_path)
    assert line == (f"dresser: error: {path}: not a valid dresser binding: binding.json differs from its digest "
                    f"(changed after it was saved): bind again")


def test_what_a_file_declares_is_bounded_before_anything_is_allocated(cases, tmp_path):
    """A .npy header claiming 10^12 elements, a sequence of 10^12, an unused entry that inflates to 1.6 GB, a
    binding.json padded to 200 MB or nested 100000 deep: each refused in one line, at no cost."""
    import resource

    case = cases["strands"]
    entries, meta = fuzz.read_binding(Path(case["binding"]).read_bytes())
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    name, _ = _entry(case, "binding.cage.X")
    header = _io.BytesIO()
    np.lib.format.write_array_header_1_0(header, {"descr": "<f8", "fortran_order": False, "shape": (10 ** 12,)})
    data = np.load(_io.BytesIO(entries[name])).tobytes()
    path, line = _refused(case, fuzz.write_binding({**entries, name: header.getvalue() + data}, meta), tmp_path)
    assert line == (f"dresser: error: {path}: not a valid dresser binding: entry {name}: {len(data)} bytes of data for "
                    f"an array of shape (1000000000000,) and float64")
    m = json.loads(json.dumps(meta))
    pointers = m["tree"]["fields"]["W"]["indptr"]  # the row pointers as a sequence of 10^12
    used = pointers.pop("$a", None)
    pointers.clear()
    pointers.update({"$arange": [0, 4, 10 ** 12], "dtype": "int64"})
    left = {k: v for k, v in entries.items() if k != f"{used}.npy"}
    path, line = _refused(case, fuzz.write_binding(left, m), tmp_path)
    assert line == (f"dresser: error: {path}: not a valid dresser binding: binding.W (indptr): holds more data than a "
                    f"binding of these inputs can")
    path, line = _refused(case, fuzz._with_bomb(Path(case["binding"]).read_bytes()), tmp_path)
    assert line == (f"dresser: error: {path}: not a valid dresser binding: entry a999.npy is not stored as dresser "
                    f"stores its arrays (uncompressed, inside the file)")
    text = json.dumps(meta, sort_keys=True)
    path, line = _refused(case, fuzz._replace_json(fuzz.write_binding(entries, meta),
                                                   text[:-1] + " " * 200_000_000 + "}"), tmp_path)
    assert line == (f"dresser: error: {path}: not a dresser binding: binding.json of 200{len(text):06d} bytes "
                    f"(at most 16777216)")
    m = json.loads(json.dumps(meta))
    m["tree"]["fields"]["timings"] = "@@deep@@"
    deep = fuzz.write_binding(entries, m, patch=('"@@deep@@"', "[" * 100_000 + "]" * 100_000))
    path, line = _refused(case, deep, tmp_path)
    assert line == f"dresser: error: {path}: not a dresser binding: binding.json is nested too deeply"
    assert resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - peak < 400 * 1024  # KiB: none was inflated or built


def test_a_named_pipe_or_a_device_is_refused_before_it_is_read(cases, tmp_path):
    """A FIFO as --binding or as an input, and /dev/zero, would block or read forever: refused in one line."""
    case = cases["strands"]
    fifo = tmp_path / "binding.npz"
    os.mkfifo(fifo)
    status, lines = _run(case, fifo, tmp_path / "x.tfx")
    assert (status, lines) == (2, [f"dresser: error: {fifo}: is a named pipe, not a regular file"])
    status, lines = _run(case, "/dev/zero", tmp_path / "x.tfx")
    assert (status, lines) == (2, ["dresser: error: /dev/zero: is a device, not a regular file"])
    head = tmp_path / "head.obj"
    os.mkfifo(head)
    argv = list(case["argv"])
    argv[argv.index("--source-head") + 1] = str(head)
    err = _io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(_io.StringIO()):
        status = main(["-q", *argv, "-o", str(tmp_path / "y.tfx")])
    assert (status, err.getvalue().strip()) == (2, f"dresser: error: {head}: is a named pipe, not a regular file")
    err = _io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(_io.StringIO()):
        status = main(["info", str(head)])
    assert (status, err.getvalue().strip()) == (2, f"dresser: error: {head}: is a named pipe, not a regular file")


def test_a_named_pipe_as_a_batch_target_fails_its_row_alone(cases, tmp_path):
    case = cases["strands"]
    a = case["argv"]
    fifo = tmp_path / "target.obj"
    os.mkfifo(fifo)
    targets = [str(fifo), a[a.index("--target-head") + 1]]
    rows = [{"kind": "hair", "source_head": a[a.index("--source-head") + 1], "hair": a[a.index("--hair") + 1],
             "target_head": t, "output": f"r{i}.tfx"} for i, t in enumerate(targets)]
    jobs = tmp_path / "jobs.jsonl"
    jobs.write_text("".join(json.dumps(r) + "\n" for r in rows))
    err = _io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(_io.StringIO()):
        status = main(["-q", "batch", str(jobs), "-o", str(tmp_path / "out"), "--workers", "1"])
    summary = json.loads((tmp_path / "out/summary.json").read_text())
    assert status == 1 and [r["status"] for r in summary["results"]] == ["failed", "ok"]
    assert summary["results"][0]["error"] == f"{fifo}: is a named pipe, not a regular file"


def test_a_campaign_of_damaged_bindings_in_child_processes_finds_nothing(cases, tmp_path):
    """Three hundred damaged copies of the three bindings (indices out of range by one and by 2^31, negative, NaN,
    inf, wrong shapes and dtypes, zip bombs, deep and huge JSON, foreign class names and dresser.__main__, damaged
    sparse structures, options out of range, entries renamed, missing, compressed, duplicated; each forged with
    matching digests or left with stale ones) through ``dresser hair`` / ``dresser garment --binding`` in worker
    processes: no death by a signal, no internal error, no hang (60 s), every refusal one line naming the binding,
    and no run that gives another result than the saved binding's (save for forged values inside their valid
    range, which only the digests can tell)."""
    summary = fuzz.binding_campaign(300, seed=3, findings=tmp_path / "findings", workers=2,
                                    cases=list(cases.values()), quiet=True)
    assert summary["findings"] == [], summary["findings"][:5]
    assert summary["variants"] == 300 and set(summary["flavours"]) >= {"forged", "stale", "raw"}
    assert summary["status"].get("2", 0) >= 250  # the damage is real: nearly every variant refused


@pytest.mark.parametrize("case_name, field, change, why", [
    ("fedora", "binding.rigid.pieces[0]", lambda a: a[1:], "the stiff pieces' vertices and their mask differ"),
    ("outfit", "binding.owner", lambda a: np.where(np.arange(a.size) == np.flatnonzero(a == 1)[0] - 1, 1, a),
     "its garments' vertices and the garments this run gives differ")])
def test_an_outfits_owner_and_stiff_pieces_are_checked_against_each_other(cases, tmp_path, case_name, field, change,
                                                                            why):
    """Issue 32's fields, forged with matching digests: a stiff piece that lost a vertex its mask still has, an
    outfit whose owner array moves one vertex to the next garment (still ascending): refused in one line."""
    case = cases[case_name]
    name, _ = _entry(case, field)
    path, line = _refused(case, fuzz.write_binding(*_with_array(case, name, change)), tmp_path)
    assert line.startswith(f"dresser: error: {path}: not a valid dresser binding: binding") and why in line, line
