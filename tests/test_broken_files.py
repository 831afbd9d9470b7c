"""Malformed input: each file gives one clear line naming it, exit status 2, no output, no traceback, no hang,
and no allocation sized by an untrusted count."""

import signal
import struct
import tracemalloc

import numpy as np
import pytest

from dresser.cli import main

PLY_HEAD = "ply\nformat {fmt} 1.0\nelement vertex {n}\nproperty float x\nproperty float y\nproperty float z\n" \
           "element face {m}\nproperty list uchar int vertex_indices\nend_header\n"
TFX_HEAD = "version 2.0\nscale 1.0\nrotation 0 0 0\ntranslation 0 0 0\nbothEndsImmovable 0\n" \
           "maxNumVerticesInStrand 2\nnumFollowHairsPerGuideHair 0\nmaxRadiusAroundGuideHair 0.5\nnumStrands {n}\n" \
           "is sorted 1\n"


def _ply_bin(n=3, m=1, body=None, fmt="binary_little_endian"):
    head = PLY_HEAD.format(fmt=fmt, n=n, m=m).encode()
    if body is None:
        body = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], "<f4").tobytes() + b"\x03" + np.array([0, 1, 2], "<i4").tobytes()
    return head + body


def _tfx4(n=1, vps=2, o_pos=160, extra=b"", points=None):
    header = struct.pack("<f7I32I", 4.0, n, vps, o_pos, 0, 0, 0, 0, *([0] * 32))
    if points is None:
        points = np.zeros((n * vps, 4), "<f4").tobytes() if n * vps < 10**6 else b""
    return header + points + extra


def _hair(n=1, k=2, flags=3, seg=(1,), points=None, magic=b"HAIR"):
    header = struct.pack("<4sIIIIff3f88s", magic, n, k, flags, 1, 1.0, 0.0, 1, 1, 1, b"")
    body = np.asarray(seg, "<u2").tobytes() if flags & 1 else b""
    body += points if points is not None else np.arange(3 * k, dtype="<f4").tobytes()
    return header + body


USDA_MESH = """#usda 1.0
def Mesh "m"
{{
    int[] faceVertexCounts = [3]
    int[] faceVertexIndices = [{idx}]
    point3f[] points = [(0, 0, 0), (1, 0, 0), (0, 1, 0)]
}}
"""

CASES = {
    # OBJ
    "obj-empty.obj": b"",
    "obj-only-comments.obj": b"# nothing here\n# at all\n",
    "obj-short-vertex.obj": b"v 1 2\nv 0 0 0\nv 1 1 1\nf 1 2 3\n",
    "obj-nan.obj": b"v 0 0 0\nv nan 0 0\nv 0 1 0\nf 1 2 3\n",
    "obj-inf.obj": b"v 0 0 0\nv 1 0 inf\nv 0 1 0\nf 1 2 3\n",
    "obj-not-a-number.obj": b"v 0 0 0\nv 1 0 zero\nv 0 1 0\nf 1 2 3\n",
    "obj-index-out-of-range.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2 99\n",
    "obj-index-zero.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 0 1 2\n",
    "obj-relative-index-out-of-range.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf -1 -2 -50\n",
    "obj-two-corner-face.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nf 1 2\n",
    "obj-forward-reference.obj": b"v 0 0 0\nv 1 0 0\nf 1 2 3\nv 0 1 0\n",
    "obj-mixed-uv-corners.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nvt 0 0\nf 1/1 2 3\n",
    "obj-unknown-statement.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\nwobble 1 2\nf 1 2 3\n",
    "obj-binary-garbage.obj": bytes(np.random.default_rng(0).integers(0, 256, 4096, dtype=np.uint8)),
    "obj-curv-without-end.obj": b"v 0 0 0\nv 1 0 0\nv 2 1 0\nv 3 1 0\ncstype bspline\ndeg 3\ncurv 0 1 1 2 3 4\nparm u 0 0 0 0 1 1 1 1\n",
    "obj-bspline-knot-count.obj": b"v 0 0 0\nv 1 0 0\nv 2 1 0\nv 3 1 0\ncstype bspline\ndeg 3\ncurv 0 1 1 2 3 4\nparm u 0 0 0 1 1 1\nend\n",
    "obj-vertices-only.obj": b"v 0 0 0\nv 1 0 0\nv 0 1 0\n",
    "obj-all-points-equal.obj": b"v 1 1 1\nv 1 1 1\nv 1 1 1\nf 1 2 3\n",
    "obj-absurd-units.obj": b"v 0 0 0\nv 1e30 0 0\nv 0 1 0\nf 1 2 3\n",
    # PLY
    "ply-wrong-magic.ply": b"plx\nformat ascii 1.0\nend_header\n",
    "ply-no-end-header.ply": PLY_HEAD.format(fmt="ascii", n=3, m=1).encode()[:-11],
    "ply-truncated-body.ply": _ply_bin()[:-7],
    "ply-huge-vertex-count.ply": _ply_bin(n=4_000_000_000),
    "ply-huge-list-length.ply": _ply_bin(body=np.zeros(9, "<f4").tobytes() + b"\xff" + b"\x00" * 8),
    "ply-index-out-of-range.ply": _ply_bin(body=np.zeros(9, "<f4").tobytes() + b"\x03" + np.array([0, 1, 7], "<i4").tobytes()),
    "ply-nan-vertex.ply": _ply_bin(body=np.array([0, 0, 0, np.nan, 0, 0, 0, 1, 0], "<f4").tobytes() + b"\x03" + np.array([0, 1, 2], "<i4").tobytes()),
    "ply-ascii-not-a-number.ply": (PLY_HEAD.format(fmt="ascii", n=3, m=1) + "0 0 0\n1 x 0\n0 1 0\n3 0 1 2\n").encode(),
    "ply-unknown-format.ply": b"ply\nformat binary_middle_endian 1.0\nelement vertex 0\nend_header\n",
    "ply-trailing-bytes.ply": _ply_bin() + b"\x00" * 5,
    # TressFX
    "tfx-huge-strand-count.tfx": (TFX_HEAD.format(n=10**9) + "strand 0 numVerts 2 texcoord 0 0\n0 0 0\n1 1 1\n").encode(),
    "tfx-truncated.tfx": (TFX_HEAD.format(n=3) + "strand 0 numVerts 2 texcoord 0 0\n0 0 0\n1 1 1\nstrand 1 numVerts 2 texcoord 0 0\n0 0 0\n").encode(),
    "tfx-bad-point.tfx": (TFX_HEAD.format(n=1) + "strand 0 numVerts 2 texcoord 0 0\n0 0 0\n1 1\n").encode(),
    "tfx-nan-point.tfx": (TFX_HEAD.format(n=1) + "strand 0 numVerts 2 texcoord 0 0\n0 0 0\n1 nan 1\n").encode(),
    "tfx-wrong-strand-index.tfx": (TFX_HEAD.format(n=1) + "strand 5 numVerts 2 texcoord 0 0\n0 0 0\n1 1 1\n").encode(),
    "tfx-header-only.tfx": TFX_HEAD.format(n=0).encode(),
    "tfx4-short-header.tfx": _tfx4()[:100],
    "tfx4-huge-strand-count.tfx": _tfx4(n=2**31, vps=64),
    "tfx4-offset-outside.tfx": _tfx4(o_pos=10**9),
    "tfx4-garbage-version.tfx": b"\x00\xff\xff\x7f" + _tfx4()[4:],
    # Cem Yuksel .hair
    "hair-wrong-magic.hair": _hair(magic=b"HAIX"),
    "hair-huge-counts.hair": _hair(n=2**32 - 1, k=2**32 - 1, flags=2, points=b""),
    "hair-segment-sum.hair": _hair(seg=(5,)),
    "hair-truncated.hair": _hair()[:-4],
    "hair-no-points-flag.hair": _hair(flags=1),
    "hair-nan.hair": _hair(points=np.array([0, 0, 0, np.nan, 1, 1], "<f4").tobytes()),
    "hair-unknown-flags.hair": _hair(flags=3 | 64),
    # USD
    "usd-garbage.usda": b"#usda 1.0\ndef Mesh \"m\" {{{{ int[] points = \n",
    "usd-index-out-of-range.usda": USDA_MESH.format(idx="0, 1, 5").encode(),
    "usd-no-geometry.usda": b"#usda 1.0\ndef Xform \"empty\"\n{\n}\n",
    "usd-binary-garbage.usdc": b"PXR-USDC" + bytes(range(256)) * 4,
    # skeleton JSON
    "skel-invalid.json": b'{"bones": ["a", "b"], "parents": [-1, 0],',
    "skel-missing-tails.json": b'{"bones": ["a"], "parents": [-1], "heads": [[0, 0, 0]]}',
    "skel-cycle.json": b'{"bones": ["a", "b"], "parents": [1, 0], "heads": [[0,0,0],[0,1,0]], "tails": [[0,1,0],[0,2,0]]}',
    "skel-nan.json": b'{"bones": ["a"], "parents": [-1], "heads": [[0, NaN, 0]], "tails": [[0,1,0]]}',
    "skel-wrong-shape.json": b'{"bones": ["a", "b"], "parents": [-1, 0], "heads": [[0,0,0]], "tails": [[0,1,0],[0,2,0]]}',
    # anything
    "unknown-extension.xyz": b"v 0 0 0\n",
}


@pytest.fixture
def no_hang():
    def timeout(signum, frame):
        raise TimeoutError("reader hung")

    old = signal.signal(signal.SIGALRM, timeout)
    signal.alarm(20)
    yield
    signal.alarm(0)
    signal.signal(signal.SIGALRM, old)


def test_corpus_is_large_enough():
    assert len(CASES) >= 30


@pytest.mark.parametrize("name", sorted(CASES))
def test_broken_file_gives_one_clear_line(tmp_path, capsys, no_hang, name):
    src = tmp_path / "in" / name
    src.parent.mkdir()
    src.write_bytes(CASES[name])
    out_dir = tmp_path / "out"
    out_dir.mkdir()
    out_ext = {".obj": ".ply", ".ply": ".obj", ".tfx": ".hair", ".hair": ".tfx", ".usda": ".obj",
               ".usdc": ".obj", ".json": ".json", ".xyz": ".obj"}[src.suffix]
    out = out_dir / f"result{out_ext}"
    tracemalloc.start()
    try:
        status = main(["convert", str(src), str(out)])
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    err = capsys.readouterr().err
    assert status == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("dresser: error: ") and name in lines[0], lines[0]
    assert "Traceback" not in err
    assert not list(out_dir.iterdir()), "a failed run must leave no output or temporary file"
    assert peak < 64 * 2**20, f"reading a {len(CASES[name])}-byte file allocated {peak / 2**20:.0f} MiB"
    assert main(["info", str(src)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1


@pytest.mark.parametrize("name", ["obj-index-out-of-range.obj", "tfx-bad-point.tfx", "ply-ascii-not-a-number.ply"])
def test_text_errors_name_the_line(tmp_path, capsys, name):
    src = tmp_path / name
    src.write_bytes(CASES[name])
    assert main(["info", str(src)]) == 2
    assert ", line " in capsys.readouterr().err


@pytest.mark.parametrize("name", ["ply-truncated-body.ply", "tfx4-offset-outside.tfx", "hair-nan.hair"])
def test_binary_errors_name_the_byte(tmp_path, capsys, name):
    src = tmp_path / name
    src.write_bytes(CASES[name])
    assert main(["info", str(src)]) == 2
    assert ", byte " in capsys.readouterr().err


def test_missing_file_and_folder(tmp_path, capsys):
    assert main(["info", str(tmp_path / "nope.obj")]) == 2
    assert "no such file" in capsys.readouterr().err
    (tmp_path / "dir.obj").mkdir()
    assert main(["info", str(tmp_path / "dir.obj")]) == 2
    assert "folder" in capsys.readouterr().err


def test_debug_shows_the_traceback(tmp_path):
    src = tmp_path / "bad.obj"
    src.write_bytes(CASES["obj-nan.obj"])
    from dresser import FormatError

    with pytest.raises(FormatError, match="line 2"):
        main(["--debug", "info", str(src)])
