"""The fuzzing tier: every input a fuzzer found is a regression file with the one line it must give, a bounded
coverage-guided run per format (atheris) and a campaign of damaged files find nothing, and the harness itself tells
a leak from a refusal (it is code too)."""

import contextlib
import io as _io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from dresser.cli import main

ROOT = Path(__file__).resolve().parents[1]
BROKEN = ROOT / "tests/data/broken"
MANIFEST = json.loads((BROKEN / "expected.json").read_text())
sys.path.insert(0, str(ROOT / "tools"))
import fuzz  # noqa: E402


def _run(argv):
    err = _io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(_io.StringIO()):
        status = main(argv)
    return status, [line for line in err.getvalue().splitlines() if line.strip()]


def test_every_regression_file_has_its_expected_answer():
    files = sorted(p.name for p in BROKEN.iterdir() if p.name != "expected.json")
    assert files == sorted(MANIFEST), "a file in tests/data/broken without its entry in expected.json, or the reverse"
    assert all(entry["was"] and entry["found_by"] for entry in MANIFEST.values())


@pytest.mark.parametrize("name", sorted(MANIFEST))
def test_regression_file_gives_its_one_line(tmp_path, name):
    entry = MANIFEST[name]
    src = tmp_path / name
    shutil.copyfile(BROKEN / name, src)
    before = src.read_bytes()
    status, lines = _run(["info", str(src)])
    if entry["info"] is None:
        assert (status, lines) == (0, [])
    else:
        assert status == 2 and lines == [f"dresser: error: {src}{entry['info']}"]
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    out = out_dir / f"converted{entry['convert_to']}"
    status, lines = _run(["convert", str(src), str(out)])
    if entry["convert"] is None:
        assert status == 0 and all(line.startswith("dresser: note: ") for line in lines)
    else:
        assert status == 2
        assert lines == [entry["convert"].replace("{input}", str(src)).replace("{output}", str(out))]
        assert not list(out_dir.iterdir()), "a refused conversion leaves nothing behind"
    assert src.read_bytes() == before


@pytest.mark.parametrize("target", sorted(fuzz.TARGETS))
def test_bounded_coverage_guided_run_finds_nothing(tmp_path, target):
    """libFuzzer through atheris, a few seconds per format from the seed corpus (fixed seed); a crash fails with
    the input kept under the test's folder and the reader's traceback in the message."""
    pytest.importorskip("atheris", reason="atheris (the fuzz extra: pip install -e '.[fuzz]') is not installed")
    if target in ("usda", "usdc"):
        pytest.importorskip("pxr", reason="usd-core (the usd extra) is not installed")
    ext = fuzz.TARGETS[target][0]
    corpus = tmp_path / "corpus"
    corpus.mkdir()
    seeds = sorted(fuzz.SEEDS.glob(f"*{ext}")) + sorted(BROKEN.glob(f"*{ext}"))
    for seed in seeds:
        shutil.copyfile(seed, corpus / seed.name)
    env = {**os.environ, "PYTHONWARNINGS": "ignore::DeprecationWarning"}
    runs = 200_000  # the time limit ends it first: about 7 s per format, a minute in all
    proc = subprocess.run(
        [sys.executable, str(ROOT / "tools/fuzz.py"), "atheris", target, f"-runs={runs}", "-max_total_time=7",
         "-seed=1", "-timeout=20", "-rss_limit_mb=3000", f"-artifact_prefix={tmp_path}/", "-print_final_stats=0",
         str(corpus)], capture_output=True, text=True, timeout=180, env=env, cwd=tmp_path)
    found = sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(("crash-", "oom-", "timeout-", "leak-")))
    tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-25:])
    assert proc.returncode == 0 and not found, f"{target}: {found}\n{tail}"


def test_bounded_coverage_guided_run_of_the_binding_loader_finds_nothing(tmp_path):
    """libFuzzer through atheris on binding.json (digests made to match, so every input meets the loader's own checks),
    a few seconds from the cases' real headers; a crash fails with the input kept under the test's folder."""
    pytest.importorskip("atheris", reason="atheris (the fuzz extra: pip install -e '.[fuzz]') is not installed")
    env = {**os.environ, "PYTHONWARNINGS": "ignore::DeprecationWarning"}
    proc = subprocess.run(
        [sys.executable, str(ROOT / "tools/fuzz.py"), "atheris", "binding", "-runs=200000", "-max_total_time=10",
         "-seed=1", "-timeout=20", "-rss_limit_mb=3000", f"-artifact_prefix={tmp_path}/", "-print_final_stats=0",
         str(tmp_path / "corpus")], capture_output=True, text=True, timeout=240, env=env, cwd=tmp_path)
    found = sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(("crash-", "oom-", "timeout-", "leak-")))
    tail = "\n".join((proc.stdout + proc.stderr).splitlines()[-25:])
    assert proc.returncode == 0 and not found, f"{found}\n{tail}"
    assert len(list((tmp_path / "corpus").iterdir())) > 3  # the fuzzer found new paths through the loader


def test_campaign_of_damaged_files_finds_nothing(tmp_path):
    """A few hundred damaged copies of the seeds (every mutation kind, fixed seed) through the command line in
    worker processes, as a user would meet them."""
    summary = fuzz.campaign(240, seed=11, formats=list(fuzz.TARGETS), findings=tmp_path / "findings", workers=2,
                            quiet=True)
    assert summary["findings"] == [], summary["findings"][:3]
    assert sum(row["files"] for row in summary["formats"].values()) == 240
    assert sum(row["refused"] for row in summary["formats"].values()) > 100  # the damage is real


def test_mutations_are_deterministic_and_damage():
    import numpy as np

    data = (fuzz.SEEDS / "mesh.obj").read_bytes()
    a = [fuzz.mutate(data, np.random.default_rng(3)) for _ in range(1)]
    b = [fuzz.mutate(data, np.random.default_rng(3)) for _ in range(1)]
    assert a == b
    rng = np.random.default_rng(4)
    assert sum(fuzz.mutate(data, rng) != data for _ in range(50)) >= 45


def test_harness_tells_a_leak_from_a_refusal(tmp_path, monkeypatch):
    good = tmp_path / "good.obj"
    shutil.copyfile(fuzz.SEEDS / "mesh.obj", good)
    assert fuzz.check_file(good, tmp_path)["ok"]
    bad = tmp_path / "bad.obj"
    bad.write_bytes(b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 9\n")
    v = fuzz.check_file(bad, tmp_path)
    assert v["ok"] and v.get("refused")

    from dresser.io import obj

    def broken_reader(path, kind=None):
        raise KeyError("a bug")

    monkeypatch.setitem(__import__("dresser.io", fromlist=["_FORMATS"])._FORMATS, "obj",
                        __import__("dresser.io", fromlist=["Format"]).Format("obj", (".obj",), ("mesh", "curves"),
                                                                             broken_reader, obj.write))
    v = fuzz.check_file(good, tmp_path)
    assert not v["ok"] and "status 3" in v["what"], v
    assert fuzz.judge("info", 2, "Traceback (most recent call last):\nKeyError\n", good)
    assert fuzz.judge("info", 2, "dresser: error: other.obj: x\n", good)
    assert fuzz.judge("info", 0, "RuntimeWarning: invalid value\n", good)
    assert fuzz.judge("convert", 0, "dresser: note: x.usda cannot hold y: left out\n", good) == ""


def test_usd_reads_run_under_an_address_space_cap():
    """The second line of defence behind the crate check: while USD reads, an allocation beyond the allowance
    fails at once (MemoryError here, std::bad_alloc inside USD) and the limit is restored afterwards."""
    pytest.importorskip("pxr", reason="usd-core (the usd extra) is not installed")
    resource = pytest.importorskip("resource", reason="no address-space limits on this platform")
    import numpy as np

    from dresser.io import usd

    before = resource.getrlimit(resource.RLIMIT_AS)
    beyond = usd.USD_READ_ALLOWANCE + usd.USD_READ_ALLOWANCE_PER_THREAD * (os.cpu_count() or 1) + 2**30
    with usd._address_space_guard(1000):
        with pytest.raises(MemoryError):
            np.empty(beyond, np.uint8)  # address space only: never touched, so harmless without the cap
    assert resource.getrlimit(resource.RLIMIT_AS) == before
    np.empty(beyond, np.uint8)  # and possible again after it


def test_regression_files_through_the_real_command_line(tmp_path):
    """The same answers from a separate process, where nothing captures warnings or diagnostics for us (pytest
    records Python warnings itself, and USD prints on the process's stderr)."""
    script = ("import sys, contextlib, io; from dresser.cli import main\n"
              "for p in sys.argv[1:]:\n"
              "    out = io.StringIO()\n"
              "    with contextlib.redirect_stdout(out):\n"
              "        s = main(['info', p])\n"
              "    print('#status', s, file=sys.stderr, flush=True)\n")
    names = sorted(MANIFEST)
    paths = []
    for name in names:
        shutil.copyfile(BROKEN / name, tmp_path / name)
        paths.append(str(tmp_path / name))
    proc = subprocess.run([sys.executable, "-c", script, *paths], capture_output=True, text=True, timeout=300)
    blocks, current = [], []
    for line in proc.stderr.splitlines():
        if line.startswith("#status "):
            blocks.append((int(line.split()[1]), current))
            current = []
        else:
            current.append(line)
    assert len(blocks) == len(names), proc.stderr[-2000:]
    for name, path, (status, lines) in zip(names, paths, blocks):
        want = MANIFEST[name]["info"]
        assert (status, lines) == ((0, []) if want is None else (2, [f"dresser: error: {path}{want}"])), name


def test_damaged_geometry_through_the_hair_command_finds_nothing(tmp_path):
    """Valid files with broken geometry (duplicated vertices, zero-area and flipped faces, a non-manifold fin, holes,
    stray vertices, spikes, units 1000x off, another topology, a far piece, zero-length segments, hair inside the
    head) through `dresser hair` in child processes: every run ends with 0, 1 (its QA says what broke) or 2 (one
    line), never an internal error or a crash of a compiled library."""
    summary = fuzz.geometry_campaign(8, seed=5, findings=tmp_path / "findings")
    assert summary["findings"] == [], summary["findings"]
    assert set(summary["status"]) <= {"0", "1", "2"}


def test_alembic_without_its_extra_is_one_line_naming_it(tmp_path, monkeypatch, capsys):
    """Where alembic3d is missing (other platforms: no wheels), an .abc file is refused in one line naming the
    extra, exit status 2."""
    import sys

    from dresser.cli import main

    monkeypatch.setitem(sys.modules, "alembic3d", None)  # import alembic3d now raises ImportError
    path = tmp_path / "groom.abc"
    path.write_bytes(b"Ogawa" + bytes(64))
    assert main(["info", str(path)]) == 2
    err = capsys.readouterr().err.strip()
    assert "dresser[alembic]" in err and "\n" not in err
