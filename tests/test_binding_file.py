"""Saved bindings (issue 17.2): ``--save-binding`` / ``--binding`` for hair and garments; a file of arrays and JSON
that cannot run code, with a version and the digests of its inputs, checked on use."""

from __future__ import annotations

import io as _io
import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

from dresser import binding_file
from dresser.cli import main

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tools"))
import fuzz  # noqa: E402 (the forging helpers of the binding campaign)


def _cli(*argv):
    return subprocess.run([sys.executable, "-m", "dresser", "-q", *map(str, argv)], capture_output=True, text=True,
                          timeout=600)


@pytest.fixture(scope="module")
def hair_binding(data, tmp_path_factory):
    tmp = tmp_path_factory.mktemp("hb")
    argv = ["hair", "--source-head", data / "heads/mh_head_00_base.obj", "--hair",
            data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj", "--target-head",
            data / "heads/mh_head_07_child.obj"]
    assert main([str(a) for a in ["-q", *argv, "-o", tmp / "fresh.obj", "--save-binding", tmp / "b.npz"]]) == 0
    return tmp, argv


def test_a_saved_hair_binding_gives_the_same_bytes_in_another_process(hair_binding):
    tmp, argv = hair_binding
    proc = _cli(*argv, "-o", tmp / "loaded.obj", "--binding", tmp / "b.npz")
    assert proc.returncode == 0, proc.stderr
    assert (tmp / "loaded.obj").read_bytes() == (tmp / "fresh.obj").read_bytes()


def test_the_file_is_numbers_and_json_and_names_what_it_was_made_from(hair_binding, data):
    tmp, _ = hair_binding
    with zipfile.ZipFile(tmp / "b.npz") as z:
        names = z.namelist()
        meta = json.loads(z.read("binding.json"))
        for name in names:
            if name.endswith(".npy"):  # every array loads without pickle
                arr = np.load(_io.BytesIO(z.read(name)), allow_pickle=False)
                assert arr.dtype != object
    assert meta["format"] == "dresser-binding" and meta["version"] == binding_file.VERSION and meta["kind"] == "hair"
    assert set(meta["inputs"]) == {"source_head", "hair"} and all(len(v["sha256"]) == 64
                                                                   for v in meta["inputs"].values())
    assert meta["options"]["levels"] == 5
    text = json.dumps(meta["tree"])
    from dresser import binding_schema

    assert set(_classes(meta["tree"])) <= set(binding_schema.schema("hair")[1])
    assert "pickle" not in text
    # every entry digested, and binding.json digested as a whole
    import hashlib

    with zipfile.ZipFile(tmp / "b.npz") as z:
        assert meta["entries"] == {n: hashlib.sha256(z.read(n)).hexdigest() for n in names if n != "binding.json"}
        assert all(z.getinfo(n).compress_type == zipfile.ZIP_STORED for n in meta["entries"])
    assert meta["sha256"] == binding_file._meta_digest(meta)


def _classes(t):
    if isinstance(t, dict):
        for k, v in t.items():
            if k in ("$obj", "$class"):
                yield v
            yield from _classes(v)
    elif isinstance(t, list):
        for x in t:
            yield from _classes(x)


def test_a_binding_used_with_other_inputs_or_options_or_damaged_is_refused_in_one_line(hair_binding, data, tmp_path):
    tmp, argv = hair_binding
    other = list(argv)
    other[2] = data / "heads/mh_head_01_cauc_male.obj"  # another source head (same topology, other shape)
    proc = _cli(*other, "-o", tmp_path / "x.obj", "--binding", tmp / "b.npz")
    assert proc.returncode == 2 and "was made from another source head" in proc.stderr
    proc = _cli(*argv, "-o", tmp_path / "y.obj", "--binding", tmp / "b.npz", "--levels", "3")
    assert proc.returncode == 2 and "was made with levels 5" in proc.stderr
    damaged = tmp_path / "damaged.npz"
    damaged.write_bytes((tmp / "b.npz").read_bytes()[:5000])
    proc = _cli(*argv, "-o", tmp_path / "z.obj", "--binding", damaged)
    assert proc.returncode == 2 and "not a dresser binding" in proc.stderr
    # a file that names a class outside dresser is refused before anything is built, even with its digests made to
    # match the change
    entries, meta = fuzz.read_binding((tmp / "b.npz").read_bytes())
    meta["tree"]["$obj"] = "os:system"
    evil = tmp_path / "evil.npz"
    evil.write_bytes(fuzz.write_binding(entries, meta))
    proc = _cli(*argv, "-o", tmp_path / "w.obj", "--binding", evil)
    assert proc.returncode == 2, proc.stderr
    assert proc.stderr.strip() == (f"dresser: error: {evil}: not a valid dresser binding: binding: names the class "
                                   f"'os:system', expected 'HairBinding'")
    for p in ("x.obj", "y.obj", "z.obj", "w.obj"):
        assert not (tmp_path / p).exists()
    assert all(len(line) for line in proc.stderr.strip().splitlines()) and len(proc.stderr.strip().splitlines()) == 1


def test_a_saved_garment_binding_gives_the_same_bytes(data, tmp_path):
    argv = ["garment", "--source-body", data / "bodies/neutral_default/body_skin.obj", "--source-skeleton",
            data / "bodies/neutral_default/skeleton_default.json", "--garment",
            data / "garments/neutral_default/male_casualsuit02.obj", "--target-body",
            data / "bodies/female_avg/body_skin.obj", "--target-skeleton",
            data / "bodies/female_avg/skeleton_default.json"]
    assert main([str(a) for a in ["-q", *argv, "-o", tmp_path / "fresh.obj", "--save-binding",
                                  tmp_path / "g.npz"]]) == 0
    proc = _cli(*argv, "-o", tmp_path / "loaded.obj", "--binding", tmp_path / "g.npz")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "loaded.obj").read_bytes() == (tmp_path / "fresh.obj").read_bytes()
    proc = _cli("hair", "--source-head", data / "heads/mh_head_00_base.obj", "--hair",
                data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj", "--target-head",
                data / "heads/mh_head_07_child.obj", "-o", tmp_path / "h.obj", "--binding", tmp_path / "g.npz")
    assert proc.returncode == 2 and "a garment binding, not a hair binding" in proc.stderr


def test_batch_rows_save_and_use_bindings(hair_binding, tmp_path):
    tmp, argv = hair_binding
    row = {"kind": "hair", "source_head": str(argv[2]), "hair": str(argv[4]), "target_head": str(argv[6])}
    jobs = tmp_path / "jobs.jsonl"
    jobs.write_text(json.dumps({**row, "output": "used.obj", "binding": str(tmp / "b.npz")}) + "\n"
                    + json.dumps({**row, "output": "saved.obj", "save_binding": "saved.npz"}) + "\n")
    assert main(["-q", "batch", str(jobs), "-o", str(tmp_path / "out"), "--workers", "1"]) == 0
    fresh = (tmp / "fresh.obj").read_bytes()
    assert (tmp_path / "out/used.obj").read_bytes() == fresh and (tmp_path / "out/saved.obj").read_bytes() == fresh
    assert binding_file.read_meta(tmp_path / "out/saved.npz")["kind"] == "hair"


def test_a_saved_strand_binding_gives_the_same_bytes_and_leaves_out_what_it_rebuilds(data, tmp_path):
    """A groom of strands: its segments, pieces and arc lengths are not in the file (rebuilt from the groom when
    loaded), and the binding loaded in another process gives the fresh run's bytes."""
    head = data / "hair/tressfx_head_max4/head_max4.obj"
    argv = ["hair", "--source-head", head, "--hair", data / "hair/tressfx_head_max4/hair_front_16_guide.tfx",
            "--target-head", data / "hair/tressfx_head_max4/head_max4.obj"]
    assert main([str(a) for a in ["-q", *argv, "-o", tmp_path / "fresh.tfx", "--save-binding",
                                  tmp_path / "b.npz"]]) == 0
    with zipfile.ZipFile(tmp_path / "b.npz") as z:
        tree = json.loads(z.read("binding.json"))["tree"]
    fields = tree["fields"]
    assert {"structure", "source_arc"} <= set(tree["skipped"]) and not {"structure", "source_arc"} & set(fields)
    proc = _cli(*argv, "-o", tmp_path / "loaded.tfx", "--binding", tmp_path / "b.npz")
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "loaded.tfx").read_bytes() == (tmp_path / "fresh.tfx").read_bytes()
    # another groom (its digest is checked beside the loading): refused as such, before the binding is used
    other = list(argv)
    other[4] = data / "hair/tressfx_head_max4/hair_free_16_guide.tfx"
    proc = _cli(*other, "-o", tmp_path / "other.tfx", "--binding", tmp_path / "b.npz")
    assert proc.returncode == 2 and "was made from another hair" in proc.stderr, proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and not (tmp_path / "other.tfx").exists()


def test_arrays_come_back_bit_for_bit_from_their_smaller_forms():
    """Row pointers as a sequence, 64-bit indices that fit in 32 bits, mostly-zero floats (a -0.0 and a NaN among
    them): each comes back with its dtype and every bit, and is stored smaller; what fits no smaller form is stored
    as it is."""
    from dresser import binding_schema

    rng = np.random.default_rng(0)
    depth = np.zeros(50000)
    depth[rng.choice(50000, 300, replace=False)] = rng.random(300)
    depth[7], depth[8] = -0.0, np.nan
    arrays = {"tets": rng.integers(0, 2 ** 31 - 1, 30000), "wide": rng.integers(0, 2 ** 40, 30000),
              "rows": np.arange(0, 4 * 30000 + 1, 4, dtype=np.int64), "same": np.full(10000, 5, np.int32),
              "depth": depth, "dense": rng.random(30000), "small": np.arange(10)}
    enc = binding_file._Encoder("hair", {})
    nodes = {k: enc.node(v) for k, v in arrays.items()}
    ctx = binding_schema.Context("b.npz", enc.arrays, {}, 1 << 30)
    for k, v in arrays.items():
        got = binding_schema.array_node(json.loads(json.dumps(nodes[k])), ctx, k)
        assert got.dtype == v.dtype and got.shape == v.shape
        assert got.tobytes() == v.tobytes(), k
    stored = sum(a.nbytes for a in enc.arrays.values())
    raw = sum(v.nbytes for v in arrays.values())
    assert stored < raw - arrays["rows"].nbytes - arrays["same"].nbytes - arrays["tets"].nbytes // 2 - depth.nbytes // 2
    text = json.dumps(nodes)
    assert '"$arange"' in text and '"$zeros"' in text and '"as": "int64"' in text


def test_bindings_of_earlier_versions_are_refused_with_a_line_that_says_to_bind_again(hair_binding, tmp_path):
    """Versions 1 and 2 (no digests, any dresser class by name) are not read: one line says to bind again."""
    tmp, argv = hair_binding
    entries, meta = fuzz.read_binding((tmp / "b.npz").read_bytes())
    for version in (1, 2):
        old = {k: v for k, v in meta.items() if k not in ("entries", "sha256")}
        old["version"] = version
        path = tmp_path / f"v{version}.npz"
        path.write_bytes(fuzz.write_binding(entries, old, redigest=False))
        proc = _cli(*argv, "-o", tmp_path / "x.obj", "--binding", path)
        assert proc.returncode == 2 and not (tmp_path / "x.obj").exists()
        assert proc.stderr.strip() == (f"dresser: error: {path}: a binding of format version {version}, written by "
                                       f"an earlier dresser; this one reads version 3 only: bind again "
                                       f"(--save-binding)")


def _mapped(a):
    """Whether the array ``a`` lies over a memory mapping (its chain of bases reaches an mmap)."""
    import mmap

    while a is not None:
        if isinstance(a, mmap.mmap):
            return True
        a = a.obj if isinstance(a, memoryview) else getattr(a, "base", None)
    return False


def test_entries_are_aligned_mapped_copy_on_write_and_digest_checked(hair_binding, tmp_path):
    """Every entry's data starts on 64 bytes, so a loaded binding's arrays lie over the file's pages: writable, and a
    write never reaches the file. A flipped byte in an array is found (its digest, checked on a side thread) and
    refused in one line; an entry stored compressed or off the alignment is refused, not read."""
    from dresser import io
    from dresser.errors import FormatError

    tmp, argv = hair_binding
    path = tmp / "b.npz"
    inputs = {"source_head": (argv[2], io.read(argv[2], kind="mesh")), "hair": (argv[4], io.read(argv[4]))}
    before = path.read_bytes()
    got = binding_file.load(path, "hair", inputs)
    for a in (got.cage.X, got.W.data, got.solver.G, got.skin.N):
        assert _mapped(a) and a.flags.writeable and a.flags.aligned
    got.cage.X[:] = 0.0
    del got
    assert path.read_bytes() == before
    # one flipped bit in the middle of an array's data
    entries, meta = fuzz.read_binding(before)
    name = max(entries, key=lambda k: len(entries[k]))
    at = before.index(entries[name][len(entries[name]) // 2:len(entries[name]) // 2 + 16])
    flipped = bytearray(before)
    flipped[at + 3] ^= 0x10
    (tmp_path / "flipped.npz").write_bytes(bytes(flipped))
    with pytest.raises(FormatError, match=f"entry {name} differs from its digest"):
        binding_file.load(tmp_path / "flipped.npz", "hair", inputs)
    for how in ("compress", "misalign"):
        bad = tmp_path / f"{how}.npz"
        bad.write_bytes(fuzz.write_binding(entries, meta, **{how: {name}}))
        with pytest.raises(FormatError, match=f"entry {name} is not stored as dresser stores its arrays"
                                              if how == "compress" else f"entry {name}: its data is not aligned"):
            binding_file.load(bad, "hair", inputs)


def test_a_prefetched_cage_factorization_is_the_one_the_load_takes(hair_binding, data, tmp_path):
    """``dresser hair --binding`` starts the cage's factorization before it reads its inputs (binding_file.prefetch);
    the load of the same file takes it (the same solves), a changed or broken file is left to the load to report."""
    from dresser import io
    from dresser.deform.sparse_cholesky import Cholesky

    tmp, argv = hair_binding
    inputs = {"source_head": (argv[2], io.read(argv[2], kind="mesh")), "hair": (argv[4], io.read(argv[4]))}
    binding_file._PREFETCHED.clear()
    binding_file.prefetch(tmp / "b.npz")
    (started,) = binding_file._PREFETCHED.values()
    loaded = binding_file.load(tmp / "b.npz", "hair", inputs)
    assert loaded.solver.factor is started and not binding_file._PREFETCHED
    B = np.random.default_rng(0).normal(size=(started.n, 3))
    assert np.array_equal(started.solve(B), Cholesky(started._matrix).solve(B))
    # a file written again after its prefetch (its identity: path, size, time, inode) does not take it
    copy = tmp_path / "copy.npz"
    copy.write_bytes((tmp / "b.npz").read_bytes())
    binding_file.prefetch(copy)
    (early,) = binding_file._PREFETCHED.values()
    os.utime(copy, ns=(1, 1))
    assert binding_file.load(copy, "hair", inputs).solver.factor is not early
    binding_file._PREFETCHED.clear()
    for bad in (tmp_path / "missing.npz", argv[2]):  # not there, not a zip: nothing started, nothing raised
        binding_file.prefetch(bad)
    assert not binding_file._PREFETCHED
