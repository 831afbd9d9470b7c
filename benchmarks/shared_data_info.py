"""`dresser info` over every file of the shared data set, checked against the counts its README states.

    python benchmarks/shared_data_info.py [../shared/data]

Not a test (tests never read ../shared): a check to run where the shared data is present.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

from dresser import io
from dresser.info import describe

# what ../shared/data/README.md states
EXPECTED = [
    ("heads/makehuman/mh_head_*.obj", dict(kind="mesh", vertices=4244, faces=8440)),
    ("heads/ict/ict_head_*.obj", dict(kind="mesh", vertices=11248, faces=22288)),
    ("bodies/*/body_skin.obj", dict(kind="mesh", vertices=13380, faces=13378, closed=True)),
    ("bodies/*/skeleton_default.json", dict(kind="skeleton", bones=163)),
    ("hair/tressfx_head_max4/hair_free_16_guide.tfx", dict(kind="curves", strands=3942, points=3942 * 16)),
    ("hair/tressfx_head_max4/hair_front_16_guide.tfx", dict(kind="curves", strands=93, points=93 * 16)),
    ("hair/tressfx_head_max4/hair_pulled_16_guide.tfx", dict(kind="curves", strands=517, points=517 * 16)),
    ("hair/tressfx_head_max4/hair_tail_16_guide.tfx", dict(kind="curves", strands=474, points=474 * 16)),
    ("hair/tressfx_head_max4/head_max4.obj", dict(kind="mesh")),
    ("hair/makehuman_cards/*.obj", dict(kind="mesh")),
    ("garments/*/*.obj", dict(kind="mesh")),
]


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    root = Path(argv[0]) if argv else Path(__file__).resolve().parents[2] / "shared" / "data"
    seen, bad = set(), 0
    print(f"{'file':<58}{'kind':<9}{'vertices/strands':>17}{'faces/points':>14}{'holes':>7}{'pieces':>7}  check")
    for pattern, want in EXPECTED:
        for path in sorted(root.glob(pattern)):
            seen.add(path)
            t = time.perf_counter()
            d = describe(io.read(path))
            dt = time.perf_counter() - t
            ok = all(d.get(k) == v for k, v in want.items())
            bad += not ok
            a = d.get("vertices", d.get("strands", d.get("bones")))
            b = d.get("faces", d.get("points", ""))
            print(f"{str(path.relative_to(root)):<58}{d['kind']:<9}{a:>17}{b:>14}{d.get('boundary_loops', ''):>7}"
                  f"{d.get('pieces', ''):>7}  {'ok' if ok else 'MISMATCH ' + str(want)} ({dt:.2f} s)")
    others = [p for p in root.rglob("*") if p.suffix in (".obj", ".tfx", ".json", ".ply", ".hair") and p not in seen
              and p.name != "body.json"]
    for path in others:
        print(f"{str(path.relative_to(root)):<58}not covered by the README's counts")
    print(f"{len(seen)} files, {bad} mismatches")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
