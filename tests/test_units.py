"""Units and up axes (issue 19.1): what files declare, --units for those that declare nothing, one frame per run, and
outputs that carry what is known (USD metersPerUnit / upAxis) or say that nothing is."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from dresser import io
from dresser.cli import main
from dresser.units import harmonize, infer_units, transformed, unit_name

pytest.importorskip("pxr", reason="the [usd] extra (usd-core) is not installed")
from conftest import UNITS_UNKNOWN, usd_validation_errors  # noqa: E402
from pxr import Usd, UsdGeom  # noqa: E402


def _stage_units(path):
    stage = Usd.Stage.Open(str(path))
    mpu = UsdGeom.GetStageMetersPerUnit(stage) if stage.HasAuthoredMetadata(UsdGeom.Tokens.metersPerUnit) else None
    up = str(UsdGeom.GetStageUpAxis(stage)) if stage.HasAuthoredMetadata(UsdGeom.Tokens.upAxis) else None
    return mpu, up


def _in(mesh_or_curves, mpu, up=None, scale=1.0, turn=None):
    """A copy declared in ``mpu`` metres per unit (and up axis), its positions scaled / turned to match."""
    moved = transformed(mesh_or_curves, scale, *(turn or (None, None)))
    meta = {**moved.metadata, "meters_per_unit": mpu}
    if up:
        meta["up_axis"] = up
    return dataclasses.replace(moved, metadata=meta)


def test_a_head_converted_with_units_says_them_and_one_without_says_nothing(data, tmp_path, capsys):
    head = data / "heads/mh_head_00_base.obj"
    assert main(["convert", str(head), str(tmp_path / "dm.usda"), "--units", "dm"]) == 0
    assert _stage_units(tmp_path / "dm.usda") == (0.1, "Y")
    back = io.read(tmp_path / "dm.usda")
    assert back.metadata["meters_per_unit"] == 0.1
    capsys.readouterr()
    assert main(["convert", str(head), str(tmp_path / "none.usda")]) == 0
    err = capsys.readouterr().err
    assert err.count("units unknown: written without metersPerUnit, which USD clients read as centimetres; give "
                     "--units to say which") == 1
    assert [e[0] for e in usd_validation_errors(tmp_path / "none.usda")] == [UNITS_UNKNOWN]  # what the note means
    assert _stage_units(tmp_path / "none.usda") == (None, "Y")
    assert "meters_per_unit" not in io.read(tmp_path / "none.usda").metadata
    # a file that declares its units keeps them whatever --units says (it names the undeclared ones only)
    assert main(["convert", str(tmp_path / "dm.usda"), str(tmp_path / "again.usda"), "--units", "mm"]) == 0
    assert _stage_units(tmp_path / "again.usda")[0] == 0.1
    assert main(["convert", str(head), str(tmp_path / "x.usda"), "--units", "furlong"]) == 2


def test_inputs_in_other_units_and_axes_are_brought_to_the_assets_frame(data):
    head = io.read(data / "heads/mh_head_00_base.obj")
    cards = io.read(data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj")
    head_m = _in(head, 1.0, "Z", scale=0.1, turn=("Y", "Z"))  # the same head in metres, Z-up
    objs, rep = harmonize([("cards.obj", cards), ("head.usda", head_m)], given=0.1)
    assert rep["units"] == "dm" and rep["meters_per_unit"] == 0.1 and rep["up_axis"] == "Y"
    # the cards (no units: --units dm; no up axis: Y-up as OBJ is) are the working frame; the head is scaled by 10
    # and turned back to Y-up
    assert np.allclose(objs[1].V, head.V, rtol=0, atol=1e-12) and objs[0] is not cards
    assert np.array_equal(objs[0].V, cards.V)
    assert "head.usda is Z-up: turned to Y-up" in rep["notes"]
    assert rep["inputs"][1]["scale"] == pytest.approx(10.0) and rep["inputs"][0]["scale"] == 1.0
    assert any("head.usda is in m: scaled by 10 to dm" in n for n in rep["notes"])
    assert all(o.metadata["meters_per_unit"] == 0.1 for o in objs)
    # widths scale with positions; a file in metres first makes metres the working unit
    from dresser.model import Curves

    c = Curves(np.array([[0.0, 1.0, 2.0], [0.0, 1.0, 3.0]]), [2], point_attributes={"width": np.array([0.5, 0.25])},
               metadata={"meters_per_unit": 0.01, "up_axis": "Y"})
    (same,), r = harmonize([("c", c)])
    assert np.array_equal(same.P, c.P) and r["units"] == "cm" and r["notes"] == []
    metres = dataclasses.replace(c, metadata={"meters_per_unit": 1.0, "up_axis": "Z"})
    (m, moved), r = harmonize([("m", metres), ("c", c)])
    assert r["units"] == "m" and r["up_axis"] == "Z" and np.array_equal(m.P, c.P)  # the asset's frame
    assert np.allclose(moved.point_attributes["width"], [0.005, 0.0025])
    assert np.allclose(moved.P, [[0.0, -0.02, 0.01], [0.0, -0.03, 0.01]])  # Y-up (x, y, z) is Z-up (x, -z, y)
    assert "c is in cm: scaled by 0.01 to m" in r["notes"] and "c is Y-up: turned to Z-up" in r["notes"]
    # nothing declared, nothing given: nothing is assumed
    (plain,), r = harmonize([("p", Curves(c.P, [2]))])
    assert r["units"] is None and "meters_per_unit" not in plain.metadata and r["notes"] == []


def test_a_hair_run_over_mixed_units_gives_the_single_unit_result_and_keeps_the_units(data, tmp_path, capsys):
    """Hair cards as OBJ in decimetres (--units dm, Y-up as OBJ is), the source and target heads as USD in metres
    and Z-up: the run works in the asset's frame (dm, Y-up), the heads scaled and turned into it; the result equals
    the all-decimetre run, and its USD output says dm and Y."""
    heads = data / "heads"
    src, tgt = io.read(heads / "mh_head_00_base.obj"), io.read(heads / "mh_head_05_wide_fat.obj")
    cards = data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj"
    for name, mesh in (("src", src), ("tgt", tgt)):
        io.write(tmp_path / f"{name}.usda", _in(mesh, 1.0, "Z", scale=0.1, turn=("Y", "Z")))
    assert main(["hair", "--hair", str(cards), "--source-head", str(tmp_path / "src.usda"), "--target-head",
                 str(tmp_path / "tgt.usda"), "-o", str(tmp_path / "mixed.usda"), "--units", "dm",
                 "--report", str(tmp_path / "mixed.json")]) == 0
    err = capsys.readouterr().err
    assert "src.usda is in m: scaled by 10 to dm" in err and "tgt.usda is Z-up: turned to Y-up" in err
    assert main(["hair", "--hair", str(cards), "--source-head", str(heads / "mh_head_00_base.obj"), "--target-head",
                 str(heads / "mh_head_05_wide_fat.obj"), "-o", str(tmp_path / "plain.obj")]) == 0
    mixed, plain = io.read(tmp_path / "mixed.usda"), io.read(tmp_path / "plain.obj")
    scale = float(np.abs(plain.V).max())
    assert np.abs(mixed.V - plain.V).max() <= 2e-5 * scale  # float32 heads in metres, scaled back
    assert _stage_units(tmp_path / "mixed.usda") == (0.1, "Y")
    rep = json.loads((tmp_path / "mixed.json").read_text())
    assert rep["units"]["units"] == "dm" and rep["units"]["up_axis"] == "Y"
    assert [r["turned"] for r in rep["units"]["inputs"]] == [False, True, True]
    assert [r["scale"] for r in rep["units"]["inputs"]] == [1.0, pytest.approx(10.0), pytest.approx(10.0)]


def test_a_usd_inputs_units_survive_into_the_output(data, tmp_path):
    heads = data / "heads"
    cards = io.read(data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj")
    io.write(tmp_path / "cards.usda", _in(cards, 0.1))
    assert main(["hair", "--hair", str(tmp_path / "cards.usda"), "--source-head", str(heads / "mh_head_00_base.obj"),
                 "--target-head", str(heads / "mh_head_07_child.obj"), "-o", str(tmp_path / "out.usda")]) == 0
    assert _stage_units(tmp_path / "out.usda")[0] == 0.1


#: what the size of every test head and body says of its units (tests/data/README.md gives the truth): the MakeHuman
#: heads and bodies are in decimetres; the ICT head is in centimetres but 33.8 cm tall with its neck and shoulders,
#: head_max4 a bust with a jacket 170 units tall (TressFX's units, 3.16 mm): no unit makes those a head, so the
#: inference abstains
SIZES_SAY = {"heads/mh_head_00_base.obj": "dm", "heads/mh_head_01_cauc_male.obj": "dm",
             "heads/mh_head_05_wide_fat.obj": "dm", "heads/mh_head_07_child.obj": "dm",
             "heads/ict_head_00_neutral.obj": None, "hair/tressfx_head_max4/head_max4.obj": None,
             **{f"bodies/{b}/body_skin.obj": "dm" for b in ("neutral_default", "female_avg", "male_avg", "male_heavy")}}


@pytest.mark.parametrize("path", sorted(SIZES_SAY))
def test_the_size_of_each_test_head_and_body_names_its_unit_or_abstains(data, path):
    what = "body" if path.startswith("bodies/") else "head"
    assert unit_name(infer_units(io.read(data / path).V, what)) == SIZES_SAY[path]


def test_units_are_inferred_only_when_nothing_says_them_and_every_head_agrees(data):
    heads = data / "heads"
    cards = io.read(data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj")
    mh, child, ict = (io.read(heads / f) for f in ("mh_head_00_base.obj", "mh_head_07_child.obj",
                                                    "ict_head_00_neutral.obj"))
    both = {1: "head", 2: "head"}
    objs, rep = harmonize([("cards", cards), ("mh", mh), ("child", child)], infer_from=both)
    assert rep["units"] == "dm" and rep["meters_per_unit"] == 0.1 and rep["notes"] == []
    assert [r["reads_as"] for r in rep["inferred"]["by"]] == ["dm", "dm"] and rep["inferred"]["units"] == "dm"
    assert all(o.metadata["meters_per_unit"] == 0.1 and "from the size of mh" in o.metadata["units_inferred"]
               for o in objs)
    assert all(r["taken_as"] == "dm" and r["scale"] == 1.0 for r in rep["inputs"])
    assert all(np.array_equal(o.V, i.V) for o, i in zip(objs, (cards, mh, child)))  # nothing is scaled
    # the MakeHuman head onto the ICT head (centimetres, no head's size in any unit): the output lies on the ICT
    # head, so decimetres would be a claim ten times too large; nothing is inferred
    objs, rep = harmonize([("cards", cards), ("mh", mh), ("ict", ict)], infer_from=both)
    assert rep["units"] is None and rep["inferred"]["units"] is None and rep["inferred"]["how"] is None
    assert [r["reads_as"] for r in rep["inferred"]["by"]] == ["dm", None]
    assert not any("meters_per_unit" in o.metadata or "units_inferred" in o.metadata for o in objs)
    # a size no unit reads as a head abstains; a declared or given unit is never overridden by a guess
    (_, big), rep = harmonize([("cards", cards), ("big", mh.with_points(mh.V * 14))], infer_from={1: "head"})
    assert rep["units"] is None and "meters_per_unit" not in big.metadata
    _, rep = harmonize([("cards", cards), ("mh", mh)], given=0.01, infer_from={1: "head"})
    assert rep["units"] == "cm" and "inferred" not in rep
    _, rep = harmonize([("cards", _in(cards, 1.0)), ("mh", mh)], infer_from={1: "head"})
    assert rep["units"] == "m" and "inferred" not in rep
    _, rep = harmonize([("cards", cards), ("mh", mh)])  # no head or body named: nothing inferred (convert)
    assert rep["units"] is None


def test_a_makehuman_head_run_without_units_infers_decimetres_and_writes_them(data, tmp_path, capsys):
    """The hair job without --units to USD: the MakeHuman heads' size says decimetres, so the USD says
    metersPerUnit 0.1 and USD's validators say nothing; the writer's note and the report say it was inferred; the
    geometry is the --units dm run's."""
    heads = data / "heads"
    argv = ["hair", "--source-head", str(heads / "mh_head_00_base.obj"), "--target-head",
            str(heads / "mh_head_07_child.obj"), "--hair",
            str(data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj")]
    assert main([*argv, "-o", str(tmp_path / "out.usda"), "--report", str(tmp_path / "r.json")]) == 0
    err = capsys.readouterr().err
    assert (f"dresser: note: {tmp_path / 'out.usda'}: metersPerUnit 0.1, the units inferred from the size of "
            f"{heads / 'mh_head_00_base.obj'}, 2.49 across: a human head (0.2-0.3 m) only in dm (so is the other "
            "head); give --units to say otherwise") in err.splitlines()
    assert "units unknown" not in err
    assert _stage_units(tmp_path / "out.usda") == (0.1, "Y")
    assert usd_validation_errors(tmp_path / "out.usda") == []
    units = json.loads((tmp_path / "r.json").read_text())["units"]
    assert units["units"] == "dm" and units["meters_per_unit"] == 0.1 and units["inferred"]["units"] == "dm"
    assert [r["taken_as"] for r in units["inputs"]] == ["dm"] * 3
    assert main(["-q", *argv, "-o", str(tmp_path / "dm.obj"), "--units", "dm"]) == 0
    assert np.array_equal(io.read(tmp_path / "out.usda").V, io.read(tmp_path / "dm.obj").V.astype(np.float32))


def test_the_garment_and_register_jobs_measure_their_bodies_and_heads(data, tmp_path, capsys):
    """The garment job reads its unit from the source and target bodies (decimetres); register from both heads, and
    the MakeHuman head onto the ICT head abstains: its USD output says the units are unknown."""
    from dresser import jobs

    bodies = data / "bodies"
    job = jobs.GarmentJob(source_body=str(bodies / "neutral_default/body_skin.obj"),
                          target_body=[str(bodies / "female_avg/body_skin.obj")],
                          source_skeleton=str(bodies / "neutral_default/skeleton_default.json"),
                          target_skeleton=[str(bodies / "female_avg/skeleton_default.json")],
                          garment=str(data / "garments/neutral_default/fedora.obj"), output=None)
    prepared = jobs.garment.prepare(job, *jobs.garment.read(job))
    assert prepared.units["units"] == "dm" and [r["what"] for r in prepared.units["inferred"]["by"]] == ["body"] * 2
    assert prepared.garment.metadata["meters_per_unit"] == 0.1
    out = tmp_path / "mh_on_ict.usda"
    assert main(["register", "--source", str(data / "heads/mh_head_00_base.obj"), "--target",
                 str(data / "heads/ict_head_00_neutral.obj"), "-o", str(out)]) == 0
    assert (f"{out}: units unknown: written without metersPerUnit, which USD clients read as centimetres; give "
            "--units to say which") in capsys.readouterr().err
    assert _stage_units(out)[0] is None
    assert [e[0] for e in usd_validation_errors(out)] == [UNITS_UNKNOWN]
