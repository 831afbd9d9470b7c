"""Do two dressers write the same outputs? For restructurings that must change no result.

    python tools/same_outputs.py BEFORE_SRC [AFTER_SRC] [--work DIR]

BEFORE_SRC and AFTER_SRC are ``src`` folders of two checkouts (a ``git worktree`` of the commit before, and this one
by default). The same commands run with each first on the path, every one as a process, each dresser writing into a
folder of its own: the demo, hair cards onto a head of the same topology and onto one of another (registered), TressFX
strands, two garments, a registration, a saved binding made and used, and a batch of hair and garment rows with report
pages. Then every file the two wrote is compared: byte for byte, except the JSON reports (compared as data without the
keys that hold times), saved bindings (their arrays byte for byte, their tree without the bind's timings) and the HTML
pages (their scene exactly, their text with the decimal numbers masked: times are among them; the QA numbers are
compared in the reports), with the run's own folders and the dresser's source folder named alike on both sides.
Prints each file that differs and exits 1 if any does.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DATA = ROOT / "tests/data"
#: report keys that hold times (they differ from run to run)
TIMES = re.compile(r"(^|_)(seconds|s|timings|timings_s|time)$|^bind_|_seconds$")


def commands(out):
    """(name, argv) of every command, writing under ``out``."""
    heads, cards = DATA / "heads", DATA / "hair/makehuman_cards/short02_on_mh_head_00_base.obj"
    tfx = DATA / "hair/tressfx_head_max4"
    body = DATA / "bodies/neutral_default"
    garments = DATA / "garments/neutral_default"
    garment = ["--source-body", body / "body_skin.obj", "--source-skeleton", body / "skeleton_default.json"]
    jobs = out / "jobs.csv"
    rows = [("hair", f"{heads}/mh_head_00_base.obj", str(cards), f"{heads}/{t}.obj", f"hair_{t}.obj")
            for t in ("mh_head_05_wide_fat", "mh_head_07_child")]
    lines = ["kind,source_head,hair,target_head,source_body,source_skeleton,garment,target_body,target_skeleton,"
             "output"]
    lines += [f"{k},{s},{h},{t},,,,,,{o}" for k, s, h, t, o in rows]
    lines += [f"garment,,,,{body}/body_skin.obj,{body}/skeleton_default.json,{garments}/{g}.obj,"
              f"{DATA}/bodies/{b}/body_skin.obj,{DATA}/bodies/{b}/skeleton_default.json,{g}_{b}.obj"
              for g, b in (("fedora", "male_heavy"), ("male_casualsuit02", "female_avg"))]
    (out / "cards").mkdir(parents=True, exist_ok=True)
    jobs.write_text("\n".join(lines) + "\n")
    return [
        ("demo", ["demo", "-o", out / "demo"]),
        ("cards", ["hair", "--source-head", heads / "mh_head_00_base.obj", "--hair", cards, "--target-head",
                   heads / "mh_head_07_child.obj", heads / "mh_head_05_wide_fat.obj", "-o", out / "cards/{target}.obj",
                   "--report", out / "cards/qa.json", "--report-html", out / "cards/page.html"]),
        ("cards onto ICT", ["hair", "--source-head", heads / "mh_head_00_base.obj", "--hair", cards, "--target-head",
                            heads / "ict_head_00_neutral.obj", "-o", out / "ict.obj", "--report", out / "ict.json",
                            "--allow-imperfect"]),
        ("strands", ["hair", "--source-head", tfx / "head_max4.obj", "--hair", tfx / "hair_front_16_guide.tfx",
                     "--target-head", tfx / "head_max4.obj", "-o", out / "strands.tfx", "--report",
                     out / "strands.json", "--save-binding", out / "strands.npz"]),
        ("strands, saved binding", ["hair", "--source-head", tfx / "head_max4.obj", "--hair",
                                    tfx / "hair_front_16_guide.tfx", "--target-head", tfx / "head_max4.obj", "-o",
                                    out / "strands_again.tfx", "--binding", out / "strands.npz"]),
        ("casual suit", ["garment", *garment, "--garment", garments / "male_casualsuit02.obj", "--target-body",
                         DATA / "bodies/female_avg/body_skin.obj", "--target-skeleton",
                         DATA / "bodies/female_avg/skeleton_default.json", "-o", out / "suit.obj", "--report",
                         out / "suit.json", "--report-html", out / "suit.html", "--allow-imperfect"]),
        ("worksuit", ["garment", *garment, "--garment", garments / "male_worksuit01.obj", "--target-body",
                      DATA / "bodies/male_heavy/body_skin.obj", "--target-skeleton",
                      DATA / "bodies/male_heavy/skeleton_default.json", "-o", out / "worksuit.ply",
                      "--allow-imperfect"]),
        ("register", ["register", "--source", heads / "mh_head_00_base.obj", "--target",
                      heads / "ict_head_00_neutral.obj", "-o", out / "registered.obj", "--report",
                      out / "registered.json", "--allow-imperfect"]),
        ("batch", ["batch", jobs, "-o", out / "batch", "--workers", "2", "--report-html"]),
    ]


def run_all(src, out):
    env = dict(os.environ, PYTHONPATH=str(src), PYTHONHASHSEED="0")
    for name, argv in commands(out):
        proc = subprocess.run([sys.executable, "-m", "dresser", "-q", *map(str, argv)], capture_output=True,
                              text=True, env=env, cwd=out)
        status = "ok" if proc.returncode in (0, 1) else f"status {proc.returncode}"
        print(f"  {name}: {status}{'' if status == 'ok' else ': ' + proc.stderr.strip()[-300:]}")


def _strip_times(d):
    if isinstance(d, dict):
        return {k: _strip_times(v) for k, v in d.items() if not TIMES.search(str(k))}
    if isinstance(d, list):
        return [_strip_times(v) for v in d]
    return d


def _text(p, roots):
    text = p.read_text()
    for root, name in roots:
        text = text.replace(str(root), name)
    return text


def same(a, b, roots_a, roots_b):
    """Whether the files ``a`` and ``b`` hold the same results (see the module docstring); ``roots_*`` [(folder,
    placeholder)]: the run's folders and the dresser's source, named alike on both sides."""
    if a.suffix == ".json":
        try:
            da, db = json.loads(_text(a, roots_a)), json.loads(_text(b, roots_b))
        except ValueError:
            return a.read_bytes() == b.read_bytes()
        return _strip_times(da) == _strip_times(db)
    if a.suffix == ".npz":  # a saved binding: its arrays byte for byte, its header without the bind's timings
        import zipfile

        with zipfile.ZipFile(a) as za, zipfile.ZipFile(b) as zb:
            if sorted(za.namelist()) != sorted(zb.namelist()):
                return False
            for name in za.namelist():
                if name == "binding.json":
                    ma = json.loads(za.read(name).decode())["tree"]
                    mb = json.loads(zb.read(name).decode())["tree"]
                    if _strip_times(ma) != _strip_times(mb):
                        return False
                elif za.read(name) != zb.read(name):
                    return False
        return True
    if a.suffix == ".html":  # a report page: its scene (geometry, colourings) exactly, its text without numbers
        def parts(p, roots):
            text = _text(p, roots)
            scene = re.search(r'<script type="application/json" id="dresser-scene">(.*?)</script>', text, re.S)
            data = json.loads(scene.group(1)) if scene else None
            text = re.sub(r"'sha256-[^']*'", "'HASH'", text)  # the policy names the page's own text
            return _strip_times(data), re.sub(r"-?[0-9]+\.[0-9]+(e[-+]?[0-9]+)?", "N", text)
        return parts(a, roots_a) == parts(b, roots_b)
    return a.read_bytes() == b.read_bytes()


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("before", help="src folder of the dresser before")
    ap.add_argument("after", nargs="?", default=str(ROOT / "src"), help="src folder of the dresser after (this one)")
    ap.add_argument("--work", help="where to write (default: a temporary folder)")
    ap.add_argument("--compare-only", action="store_true", help="compare what an earlier run left in --work")
    args = ap.parse_args(argv)
    work = Path(args.work or tempfile.mkdtemp(prefix="dresser-same-"))
    roots = {}
    for label, src in (("before", args.before), ("after", args.after)):
        roots[label] = work / label
        if args.compare_only:
            continue
        shutil.rmtree(roots[label], ignore_errors=True)
        print(f"{label}: {src}")
        run_all(Path(src).resolve(), roots[label])
    files = {label: {p.relative_to(root) for p in root.rglob("*") if p.is_file() and ".batch" not in p.parts}
             for label, root in roots.items()}
    differ = sorted(str(p) for p in files["before"] ^ files["after"])
    for p in differ:
        print(f"only in {'before' if Path(p) in files['before'] else 'after'}: {p}")
    compared = 0
    named = {label: [(roots[label], "ROOT"), (Path(src).resolve(), "SRC")]
             for label, src in (("before", args.before), ("after", args.after))}
    for rel in sorted(files["before"] & files["after"]):
        compared += 1
        if not same(roots["before"] / rel, roots["after"] / rel, named["before"], named["after"]):
            differ.append(str(rel))
            print(f"differs: {rel}")
    print(f"{compared} files compared in {work}: {len(differ)} differ")
    return 1 if differ else 0


if __name__ == "__main__":
    sys.exit(main())
