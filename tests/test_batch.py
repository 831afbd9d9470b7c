"""``dresser batch`` (issue 17): many jobs from one file, each asset bound once, outputs byte-identical to single
runs, failed jobs isolated, resumable after SIGKILL, sharded."""

from __future__ import annotations

import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dresser import io
from dresser.cli import main
from dresser.demo import widened_cranium

HEADS = ("mh_head_00_base", "mh_head_01_cauc_male", "mh_head_05_wide_fat", "mh_head_07_child")
BODIES = ("male_heavy", "female_avg", "male_avg")
COLUMNS = ["kind", "source_head", "hair", "target_head", "source_body", "source_skeleton", "garment", "target_body",
           "target_skeleton", "output", "iterations"]


@pytest.fixture(scope="module")
def cast(data, tmp_path_factory):
    """A job file over the shared data: 8 hair jobs (two card grooms onto three heads each, a TressFX groom onto two
    widened copies of its head), 6 garment jobs (two garments onto three bodies), and two broken jobs (a missing
    target, a groom given as the target head), with relative paths; and the single command-line run of every good
    job."""
    root = tmp_path_factory.mktemp("cast")
    max4 = io.read(data / "hair/tressfx_head_max4/head_max4.obj")
    for amount in (0.06, 0.12):
        io.write(root / f"max4_wide{int(amount * 100)}.obj", widened_cranium(max4, amount))
    rel = os.path.relpath(data, root)
    rows = []
    for src in ("mh_head_00_base", "mh_head_05_wide_fat"):
        for tgt in HEADS:
            if tgt != src and len([r for r in rows if r["source_head"].endswith(f"{src}.obj")]) < 3:
                rows.append({"kind": "hair", "source_head": f"{rel}/heads/{src}.obj",
                             "hair": f"{rel}/hair/makehuman_cards/short02_on_{src}.obj",
                             "target_head": f"{rel}/heads/{tgt}.obj", "output": f"hair/{src}_on_{tgt}.obj"})
    for w in (6, 12):
        rows.append({"kind": "hair", "source_head": f"{rel}/hair/tressfx_head_max4/head_max4.obj",
                     "hair": f"{rel}/hair/tressfx_head_max4/hair_front_16_guide.tfx",
                     "target_head": f"max4_wide{w}.obj", "output": f"hair/front_on_wide{w}.tfx"})
    for garment in ("fedora", "female_elegantsuit01"):
        for body in BODIES:
            rows.append({"kind": "garment", "source_body": f"{rel}/bodies/neutral_default/body_skin.obj",
                         "source_skeleton": f"{rel}/bodies/neutral_default/skeleton_default.json",
                         "garment": f"{rel}/garments/neutral_default/{garment}.obj",
                         "target_body": f"{rel}/bodies/{body}/body_skin.obj",
                         "target_skeleton": f"{rel}/bodies/{body}/skeleton_default.json",
                         "output": f"garments/{garment}_on_{body}.obj", "iterations": "10"})
    broken = [dict(rows[0], target_head="no_such_head.obj", output="hair/missing.obj"),
              dict(rows[0], target_head=f"{rel}/hair/tressfx_head_max4/hair_front_16_guide.tfx",
                   output="hair/not_a_head.obj")]
    rows[5:5] = broken  # in the middle: the jobs after them go on
    jobs = root / "jobs.csv"
    with open(jobs, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    singles = {}
    for row in rows:
        if row in broken:
            continue
        out = root / "single" / row["output"]
        out.parent.mkdir(parents=True, exist_ok=True)
        def path(p):
            return str(p if os.path.isabs(p) else root / p)
        if row["kind"] == "hair":
            argv = ["hair", "--source-head", path(row["source_head"]), "--hair", path(row["hair"]), "--target-head",
                    path(row["target_head"])]
        else:
            argv = ["garment", "--source-body", path(row["source_body"]), "--source-skeleton",
                    path(row["source_skeleton"]), "--garment", path(row["garment"]), "--target-body",
                    path(row["target_body"]), "--target-skeleton", path(row["target_skeleton"]), "--iterations",
                    row["iterations"]]
        assert main(["-q", *argv, "-o", str(out)]) == 0, row
        singles[row["output"]] = out.read_bytes()
    return {"root": root, "jobs": jobs, "rows": rows, "broken": [b["output"] for b in broken], "singles": singles}


def _summary(out):
    return json.loads((out / "summary.json").read_text())


def test_a_batch_gives_the_single_runs_bytes_and_reports_the_broken_jobs(cast, tmp_path, capsys):
    out = tmp_path / "out"
    status = main(["batch", str(cast["jobs"]), "-o", str(out), "--workers", "2", "--report-html"])
    err = capsys.readouterr().err
    assert status == 1  # two jobs failed
    s = _summary(out)
    assert s["jobs"] == len(cast["rows"]) == 16 and s["counts"] == {"ok": 14, "failed": 2}
    by_output = {Path(r["output"]).relative_to(out).as_posix(): r for r in s["results"]}
    for name, data in cast["singles"].items():
        assert (out / name).read_bytes() == data, name
        assert by_output[name]["status"] == "ok" and by_output[name]["qa"]
        assert (out / (name + ".html")).exists()
    missing, wrong = (by_output[b] for b in cast["broken"])
    assert missing["status"] == "failed" and "no_such_head.obj" in missing["error"]
    assert wrong["status"] == "failed" and "hair_front_16_guide.tfx" in wrong["error"]
    assert not (out / cast["broken"][0]).exists() and not (out / cast["broken"][1]).exists()
    assert f"job {missing['job'] + 1} failed" in err and "\n" not in missing["error"]
    page = (out / "index.html").read_text()
    assert page.count('<li class="card ') == 16 and page.count("href=") == 28  # each good job: output and page
    # a picture of each good job's page, kept for later rewrites
    from dresser.report.render import find_chromium

    thumbs = {p.name: p.stat().st_mtime_ns for p in (out / ".batch" / "thumbs").glob("*.png")}
    assert len(thumbs) == (14 if find_chromium() else 0) and page.count("<img ") == len(thumbs)
    # a second run with --resume skips every finished job and redoes only the failed ones
    status = main(["-q", "batch", str(cast["jobs"]), "-o", str(out), "--workers", "2", "--report-html", "--resume"])
    s = _summary(out)
    assert status == 1 and s["skipped"] == 14 and s["ran"] == 2
    assert {p.name: p.stat().st_mtime_ns for p in (out / ".batch" / "thumbs").glob("*.png")} == thumbs  # reused
    assert (out / "index.html").read_text().count("<img ") == len(thumbs)
    # a changed input makes its jobs run again
    hair = cast["root"] / "max4_wide12.obj"
    before = hair.read_bytes()
    try:
        hair.write_bytes(before + b"\n")
        main(["-q", "batch", str(cast["jobs"]), "-o", str(out), "--workers", "1", "--report-html", "--resume"])
        s = _summary(out)
        ran = [Path(r["output"]).name for r in s["results"] if r.get("ran") and r["status"] == "ok"]
        assert ran == ["front_on_wide12.tfx"]
    finally:
        hair.write_bytes(before)


def test_shards_split_the_jobs_and_together_give_all(cast, tmp_path):
    outs = []
    for k in (1, 2, 3):
        out = tmp_path / "shared_out"
        main(["-q", "batch", str(cast["jobs"]), "-o", str(out), "--workers", "1", "--shard", f"{k}/3"])
        s = _summary(out)
        outs.append({r["job"] for r in s["results"]})
        assert s["shard"] == f"{k}/3" and all(j % 3 == k - 1 for j in outs[-1])
    assert set().union(*outs) == set(range(16)) and sum(len(o) for o in outs) == 16
    for name, data in cast["singles"].items():
        assert (tmp_path / "shared_out" / name).read_bytes() == data, name
    assert main(["-q", "batch", str(cast["jobs"]), "-o", str(tmp_path / "x"), "--shard", "4/3"]) == 2


def test_killed_part_way_and_resumed_gives_the_same_bytes_without_redoing_finished_jobs(cast, tmp_path):
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "dresser", "-q", "batch", str(cast["jobs"]), "-o", str(out), "--workers", "1"]
    proc = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    state = out / ".batch"
    deadline = time.time() + 240
    while time.time() < deadline and len(list(state.glob("job-*.json")) if state.exists() else []) < 3:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    finished = {p.name for p in state.glob("job-*.json")}
    assert 3 <= len(finished) < 14, finished
    # no partial file under any output name: every output there is the single run's, whole
    present = [name for name in cast["singles"] if (out / name).exists()]
    for name in present:
        assert (out / name).read_bytes() == cast["singles"][name], name
    assert main(["-q", "batch", str(cast["jobs"]), "-o", str(out), "--workers", "2", "--resume"]) == 1
    s = _summary(out)
    skipped = {f"job-{r['job']:06d}.json" for r in s["results"] if r.get("skipped")}
    assert finished <= skipped  # what had finished was not redone
    for name, data in cast["singles"].items():
        assert (out / name).read_bytes() == data, name


def test_a_bad_job_file_is_one_line_and_writes_nothing(tmp_path, capsys):
    bad = tmp_path / "jobs.csv"
    bad.write_text("source_head,output\nx.obj,y.obj\n")
    assert main(["batch", str(bad), "-o", str(tmp_path / "out")]) == 2
    assert "'kind' column" in capsys.readouterr().err and not (tmp_path / "out").exists()
    rows = tmp_path / "jobs.jsonl"
    hair = '{"kind": "hair", "source_head": "a.obj", "hair": "h.obj", "target_head": "t.obj", "output": "same.obj"}'
    rows.write_text('{"kind": "hair", "hair": "h.obj", "output": "o.obj"}\n{"kind": "shoes", "output": "p.obj"}\n'
                    + hair + "\n" + hair + "\n")
    assert main(["-q", "batch", str(rows), "-o", str(tmp_path / "out2")]) == 1
    s = _summary(tmp_path / "out2")
    errors = [r["error"] for r in s["results"]]
    assert "row 1:" in errors[0] and "--source-head" in errors[0] and "row 2: kind 'shoes'" in errors[1]
    assert "a.obj" in errors[2] and errors[3] == f"row 4: writes {tmp_path / 'out2' / 'same.obj'}, as row 3 does"


# ---------------------------------------------------------------------------------------------------------------------
# the Ray engine, against a Ray head this test starts on 127.0.0.1 and stops by its own process group

HAS_RAY = __import__("importlib").util.find_spec("ray") is not None
if not HAS_RAY and os.environ.get("DRESSER_REQUIRE_RAY") == "1":
    raise RuntimeError("DRESSER_REQUIRE_RAY=1 but Ray is not installed (pip install -e '.[ray]')")
needs_ray = pytest.mark.skipif(not HAS_RAY, reason="Ray is not installed: pip install -e '.[ray]'")


def _free_port():
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.fixture(scope="module")
def ray_head(tmp_path_factory):
    """A Ray head on 127.0.0.1 with its own token (Ray 2.61 has token authentication on by default); yields (address,
    environment for clients); stopped by killing its process group."""
    if not HAS_RAY:
        pytest.skip("Ray is not installed: pip install -e '.[ray]'")
    home = tmp_path_factory.mktemp("ray")
    ray_bin = Path(sys.executable).parent / "ray"
    base = {k: v for k, v in os.environ.items() if k != "RAY_AUTH_TOKEN_PATH"}
    gen = subprocess.run([str(ray_bin), "get-auth-token", "--generate"], env={**base, "HOME": str(home)},
                         capture_output=True, text=True, timeout=120)  # writes HOME/.ray/auth_token
    assert gen.returncode == 0, gen.stderr[-2000:]
    env = {**base, "RAY_AUTH_TOKEN_PATH": str(home / ".ray" / "auth_token"), "RAY_USAGE_STATS_ENABLED": "0"}
    port = _free_port()
    head = subprocess.Popen([str(ray_bin), "start", "--head", "--block", "--node-ip-address", "127.0.0.1", "--port",
                             str(port), "--num-cpus", "2", "--include-dashboard=false", "--disable-usage-stats",
                             "--temp-dir", str(home / "tmp")], env=env, start_new_session=True,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    address = f"127.0.0.1:{port}"
    try:
        deadline = time.time() + 120
        while True:  # ready when a client can join
            probe = subprocess.run([sys.executable, "-c", f"import ray; ray.init(address='{address}', "
                                    "logging_level='ERROR'); print(ray.cluster_resources().get('CPU'))"],
                                   env=env, capture_output=True, text=True, timeout=120)
            if probe.returncode == 0:
                break
            assert time.time() < deadline and head.poll() is None, probe.stderr[-2000:]
            time.sleep(1)
        yield address, env
    finally:
        os.killpg(head.pid, signal.SIGKILL)
        head.wait()


@needs_ray
def test_the_ray_engine_gives_the_same_bytes_and_resumes_after_sigkill(cast, ray_head, tmp_path):
    address, env = ray_head
    out = tmp_path / "ray_out"
    cmd = [sys.executable, "-m", "dresser", "-q", "batch", str(cast["jobs"]), "-o", str(out), "--engine", "ray",
           "--address", address]
    # killed part-way: every output there is whole
    proc = subprocess.Popen(cmd, env=env, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    state = out / ".batch"
    deadline = time.time() + 300
    while time.time() < deadline and (len(list(state.glob("job-*.json"))) if state.exists() else 0) < 2:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    time.sleep(2)  # tasks already on the cluster may still finish and record themselves
    finished = {p.name for p in state.glob("job-*.json")}
    assert finished and len(finished) < 14
    for name in cast["singles"]:
        if (out / name).exists():
            assert (out / name).read_bytes() == cast["singles"][name], name
    # resumed through Ray: the rest runs, the finished jobs are not redone, the bytes are the single runs'
    done = subprocess.run(cmd + ["--resume"], env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 1, done.stderr[-3000:]  # the two broken jobs
    s = _summary(out)
    assert s["counts"] == {"ok": 14, "failed": 2}
    skipped = {f"job-{r['job']:06d}.json" for r in s["results"] if r.get("skipped")}
    assert finished <= skipped
    for name, data in cast["singles"].items():
        assert (out / name).read_bytes() == data, name


def test_the_ray_engine_says_what_is_missing_in_one_line(cast, tmp_path, capsys):
    assert main(["batch", str(cast["jobs"]), "-o", str(tmp_path / "o"), "--engine", "ray"]) == 2
    assert "--engine ray needs --address" in capsys.readouterr().err
    if HAS_RAY:
        port = _free_port()  # nothing listens there
        status = main(["batch", str(cast["jobs"]), "-o", str(tmp_path / "o2"), "--engine", "ray", "--address",
                       f"127.0.0.1:{port}"])
        err = capsys.readouterr().err
        assert status == 2 and "cannot join the Ray cluster" in err and len(err.strip().splitlines()) == 1


@needs_ray
def test_on_ray_a_group_is_bound_once_and_its_parts_share_it_through_the_object_store(cast, ray_head, tmp_path):
    """One asset onto three heads on a 2-CPU cluster: a bind task, then two apply tasks reading its binding from the
    object store; the bytes are the single runs'."""
    address, env = ray_head
    rows = [r for r in cast["rows"] if r["kind"] == "hair" and "mh_head_05_wide_fat.obj" in r["source_head"]]
    assert len(rows) == 3
    jobs = cast["root"] / "one_group.csv"
    with open(jobs, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=COLUMNS)
        w.writeheader()
        w.writerows(rows)
    out = tmp_path / "o"
    done = subprocess.run([sys.executable, "-m", "dresser", "-q", "batch", str(jobs), "-o", str(out), "--engine", "ray",
                           "--address", address], env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    for row in rows:
        assert (out / row["output"]).read_bytes() == cast["singles"][row["output"]], row["output"]
    s = _summary(out)
    assert s["counts"] == {"ok": 3} and [r["binding"] for r in s["results"]] == ["shared"] * 3
