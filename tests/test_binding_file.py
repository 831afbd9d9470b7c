"""Saved bindings (issue 17.2): ``--save-binding`` / ``--binding`` for hair and garments; a file of arrays and JSON
that cannot run code, with a version and the digests of its inputs, checked on use."""

from __future__ import annotations

import io as _io
import json
import os
import subprocess
import sys
import zipfile

import numpy as np
import pytest

from dresser import binding_file
from dresser.cli import main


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
    assert all(c.split(":")[0].startswith("dresser.") for c in _classes(meta["tree"]))
    assert "pickle" not in text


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
    # a file that names a class outside dresser is refused before anything is built
    with zipfile.ZipFile(tmp / "b.npz") as z:
        entries = {n: z.read(n) for n in z.namelist()}
    meta = json.loads(entries["binding.json"])
    meta["tree"]["$obj"] = "os:system"
    entries["binding.json"] = json.dumps(meta).encode()
    evil = tmp_path / "evil.npz"
    with zipfile.ZipFile(evil, "w") as z:
        for n, b in entries.items():
            z.writestr(n, b)
    proc = _cli(*argv, "-o", tmp_path / "w.obj", "--binding", evil)
    assert proc.returncode == 2 and "names the class 'os:system'" in proc.stderr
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


def test_arrays_come_back_bit_for_bit_from_their_smaller_forms(tmp_path):
    """Row pointers as a sequence, 64-bit indices that fit in 32 bits, mostly-zero floats (a -0.0 and a NaN among
    them): each comes back with its dtype and every bit, and is stored smaller; what fits no smaller form is stored
    as it is."""
    import scipy.sparse as sp

    rng = np.random.default_rng(0)
    depth = np.zeros(50000)
    depth[rng.choice(50000, 300, replace=False)] = rng.random(300)
    depth[7], depth[8] = -0.0, np.nan
    W = sp.random(20000, 500, density=0.002, format="csr", random_state=1)
    W.indptr = W.indptr.astype(np.int64)
    tree = {"tets": rng.integers(0, 2 ** 31 - 1, 30000), "wide": rng.integers(0, 2 ** 40, 30000),
            "rows": np.arange(0, 4 * 30000 + 1, 4, dtype=np.int64), "same": np.full(10000, 5, np.int32),
            "depth": depth, "dense": rng.random(30000), "small": np.arange(10), "W": W}
    with open(tmp_path / "b.npz", "wb") as fh:
        binding_file._write(fh, tree, "hair", {}, None)
    got = binding_file.load(tmp_path / "b.npz", "hair", {})
    for k, v in tree.items():
        if k == "W":
            assert (got[k] != v).nnz == 0  # (scipy picks the index dtype of a matrix it builds)
            continue
        assert got[k].dtype == v.dtype and got[k].shape == v.shape
        assert got[k].tobytes() == v.tobytes(), k
    with zipfile.ZipFile(tmp_path / "b.npz") as z:
        sizes = {i.filename: i.file_size for i in z.infolist()}
        meta = json.loads(z.read("binding.json"))
    stored = sum(sizes.values())
    raw = sum(v.nbytes for k, v in tree.items() if k != "W") + W.data.nbytes + W.indices.nbytes + W.indptr.nbytes
    assert stored < raw - tree["rows"].nbytes - tree["same"].nbytes - tree["tets"].nbytes // 2 - depth.nbytes // 2
    text = json.dumps(meta["tree"])
    assert '"$arange"' in text and '"$zeros"' in text and '"as": "int64"' in text


def test_a_first_version_binding_still_loads(tmp_path):
    """Files of format version 1 (every array an entry of its own, sparse parts named by entry) load as before."""
    import scipy.sparse as sp

    M = sp.csr_matrix(np.array([[1.0, 0.0], [2.0, 3.0]]))
    arrays = {"a0": M.data, "a1": M.indices, "a2": M.indptr, "a3": np.arange(5000, dtype=np.int64)}
    tree = {"$dict": [["m", {"$sparse": "csr", "shape": [2, 2], "data": "a0", "indices": "a1", "indptr": "a2"}],
                      ["i", {"$a": "a3"}]]}
    meta = {"format": "dresser-binding", "version": 1, "kind": "hair", "inputs": {}, "options": {}, "tree": tree}
    with zipfile.ZipFile(tmp_path / "v1.npz", "w") as z:
        z.writestr("binding.json", json.dumps(meta))
        for k, a in arrays.items():
            buf = _io.BytesIO()
            np.lib.format.write_array(buf, a, allow_pickle=False)
            z.writestr(f"{k}.npy", buf.getvalue())
    got = binding_file.load(tmp_path / "v1.npz", "hair", {})
    assert (got["m"] != M).nnz == 0 and np.array_equal(got["i"], arrays["a3"]) and got["i"].dtype == np.int64


def _mapped(a):
    """Whether the array ``a`` lies over a memory mapping (its chain of bases reaches an mmap)."""
    import mmap

    while a is not None:
        if isinstance(a, mmap.mmap):
            return True
        a = a.obj if isinstance(a, memoryview) else getattr(a, "base", None)
    return False


def test_entries_are_aligned_mapped_copy_on_write_and_crc_checked(tmp_path, monkeypatch):
    """Every entry's data starts on 64 bytes, so a loaded binding's arrays lie over the file's pages: writable, and a
    write never reaches the file. A flipped byte in an array is still found (its CRC-32, checked on a side thread)
    and refused in one line; a file written without the alignment is read entry by entry, to the same arrays."""
    from dresser.errors import FormatError

    rng = np.random.default_rng(5)
    tree = {"dense": rng.random(30000), "rows": rng.random((7000, 3)), "wide": rng.integers(0, 2 ** 40, 5000),
            "flags": rng.random(10001) < 0.5}
    path = tmp_path / "b.npz"
    with open(path, "wb") as fh:
        binding_file._write(fh, tree, "hair", {}, None)
    before = path.read_bytes()
    with zipfile.ZipFile(path) as z:
        mapping = binding_file._Mapping.of(path)
        infos = [i for i in z.infolist() if i.filename.endswith(".npy")]
        assert infos and all(mapping.array(i) is not None and mapping.crc_ok(i) for i in infos)
    got = binding_file.load(path, "hair", {})
    for k, v in tree.items():
        assert got[k].dtype == v.dtype and got[k].tobytes() == v.tobytes(), k
        assert _mapped(got[k]) and got[k].flags.writeable and got[k].flags.aligned, k
    got["dense"][:] = 0.0
    del got
    assert path.read_bytes() == before
    # one flipped bit in the middle of an array's data
    at = before.index(tree["dense"][12345:12346].tobytes())
    flipped = bytearray(before)
    flipped[at] ^= 0x10
    (tmp_path / "flipped.npz").write_bytes(bytes(flipped))
    with pytest.raises(FormatError, match="CRC-32"):
        binding_file.load(tmp_path / "flipped.npz", "hair", {})
    # as files were written before the alignment: read, not mapped, the same bits
    monkeypatch.setattr(binding_file, "_alignment_extra", lambda *a: b"")
    with open(tmp_path / "plain.npz", "wb") as fh:
        binding_file._write(fh, tree, "hair", {}, None)
    got = binding_file.load(tmp_path / "plain.npz", "hair", {})
    assert not any(_mapped(a) for a in got.values())
    assert all(got[k].tobytes() == v.tobytes() for k, v in tree.items())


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
