"""Hair retargeting between heads of the same topology: analytic checks and properties on real data."""

import json

import numpy as np
import pytest

from dresser import Curves, TopologyError, io
from dresser.cli import main
from dresser.geometry.surface import Surface
from dresser.hair import bind_hair

TARGETS = ["mh_head_01_cauc_male", "mh_head_05_wide_fat", "mh_head_07_child"]


def rotation(axis, angle):
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    K = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K


@pytest.fixture(scope="module")
def mh(data):
    head = io.read(data / "heads/mh_head_00_base.obj")
    cards = io.read(data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj")
    return head, cards, bind_hair(head, cards)


def test_identity_target_gives_the_cards_back(mh):
    head, cards, binding = mh
    res = binding.apply(head)
    assert np.abs(res.hair.V - cards.V).max() <= 1e-9 * np.abs(cards.V).max()
    assert res.report["penetrating_points"]["new"] == 0 and res.report["iterations"] <= 1
    assert np.array_equal(res.hair.face_vertices, cards.face_vertices)


@pytest.mark.parametrize("scale", [1.0, 0.6])
def test_rigid_motion_and_uniform_scaling_move_the_hair_the_same_way(mh, scale):
    head, cards, binding = mh
    Q = rotation([0.3, 1, -0.2], 0.8)
    t = np.array([1.5, -3.0, 0.7])
    res = binding.apply(head.with_points(scale * head.V @ Q.T + t))
    expected = scale * cards.V @ Q.T + t
    assert np.abs(res.hair.V - expected).max() <= 1e-6 * np.abs(expected).max()
    assert res.report["head_scale"] == pytest.approx(scale)


@pytest.mark.parametrize("target", TARGETS)
def test_cards_onto_makehuman_heads(data, mh, target):
    head, cards, binding = mh
    tgt = io.read(data / f"heads/{target}.obj")
    res = binding.apply(tgt)
    rep = res.report
    out = res.hair
    assert np.array_equal(out.face_vertices, cards.face_vertices) and out.n_vertices == cards.n_vertices
    assert np.array_equal(out.uv, cards.uv) if cards.uv is not None else out.uv is None
    assert rep["penetrating_points"]["new"] == 0
    assert rep["crossing_segments"]["after_repair"] == 0
    assert rep["deeper_than_proportional"] == 0
    assert abs(rep["length_ratio"]["median"] / rep["head_scale"] - 1) < 0.05
    assert rep["constraint_residual"]["max"] < 1e-9
    # independent check of "no new penetration" with an exact winding number on the filled target skin
    skin_t = Surface.from_mesh(tgt, mask=binding.skin_mask)
    import igl

    w_src = igl.winding_number(binding.skin.Vc, binding.skin.Fc, cards.V)
    w_tgt = igl.winding_number(skin_t.Vc, skin_t.Fc, np.ascontiguousarray(out.V))
    assert int(((w_tgt > 0.5) & (w_src < 0.5)).sum()) == 0
    peer = io.read(data / f"hair/makehuman_cards/short02_on_{target}.obj")
    w_peer = igl.winding_number(skin_t.Vc, skin_t.Fc, np.ascontiguousarray(peer.V))
    print(f"\n{target}: new penetrations dresser {rep['penetrating_points']['new']} vs MakeHuman's fit "
          f"{int(((w_peer > 0.5) & (w_src < 0.5)).sum())}; inside total dresser {int((w_tgt > 0.5).sum())} vs "
          f"MakeHuman {int((w_peer > 0.5).sum())}; inverted tets {rep['inverted_tets']} "
          f"(hair points in them {rep['hair_points_in_inverted_tets']})")


@pytest.mark.parametrize("target", TARGETS)
def test_flipfree_leaves_no_inverted_tet(data, mh, target):
    """Hard constraints at every head vertex fold ~250 / ~175 tets on these heads (some inversions are forced by the
    target head itself); flipfree untangles them, releasing head constraints only around the folds."""
    head, cards, binding = mh
    tgt = io.read(data / f"heads/{target}.obj")
    arap = binding.apply(tgt).report
    rep = binding.apply(tgt, energy="flipfree").report
    print(f"\n{target}: inverted tets arap {arap['inverted_tets']} -> flipfree {rep['inverted_tets']}; released "
          f"{rep['untangle']['released_constraints']} head constraints, residual max {rep['constraint_residual']['max']:.4f}"
          f" ({rep['constraint_residual']['max'] / binding.params['edge_length']:.2f} cage edges), median "
          f"{rep['constraint_residual']['median']:.2g}; {rep['timings_s']['untangle']:.1f} s")
    assert arap["inverted_tets"] > 0 and rep["inverted_tets"] == 0
    assert rep["constraint_residual"]["median"] == 0.0  # exact wherever the head does not force a fold
    assert 0 < rep["untangle"]["released_constraints"] < 0.5 * head.n_vertices
    # the guarantees are about the real target skin and still hold
    assert rep["penetrating_points"]["new"] == 0 and rep["crossing_segments"]["after_repair"] == 0
    assert rep["deeper_than_proportional"] == 0
    assert abs(rep["length_ratio"]["median"] / rep["head_scale"] - 1) < 0.05


def test_cage_follows_the_child_head_down(data, mh):
    head, cards, binding = mh
    child = io.read(data / "heads/mh_head_07_child.obj")
    res = binding.apply(child)
    drop = head.V[:, 1].mean() - child.V[:, 1].mean()
    assert drop > 2.5  # the child's head sits about 3 dm lower
    assert abs((cards.V[:, 1].mean() - res.hair.V[:, 1].mean()) - drop) < 0.3


def _deformed_max4(head, kind):
    V = head.V
    c = V.mean(axis=0)
    y = (V[:, 1] - V[:, 1].min()) / np.ptp(V[:, 1])

    def smooth(t):
        return t * t * (3 - 2 * t)

    W = V.copy()
    if kind == "wide_cranium":
        g = smooth(np.clip((y - 0.5) / 0.5, 0, 1))
        W[:, 0] = c[0] + (V[:, 0] - c[0]) * (1 + 0.12 * g)
        W[:, 2] = c[2] + (V[:, 2] - c[2]) * (1 + 0.06 * g)
    else:
        g = smooth(np.clip((0.6 - y) / 0.4, 0, 1))
        W[:, 0] = c[0] + (V[:, 0] - c[0]) * (1 - 0.10 * g)
    return head.with_points(W)


@pytest.fixture(scope="module")
def tressfx(data):
    head = io.read(data / "hair/tressfx_head_max4/head_max4.obj")
    groom = io.read(data / "hair/tressfx_head_max4/hair_free_16_guide.tfx")
    return head, groom, bind_hair(head, groom, head_group="Head_head")


@pytest.mark.parametrize("kind", ["wide_cranium", "narrow_jaw"])
def test_tressfx_groom_onto_deformed_heads(tressfx, kind):
    head, groom, binding = tressfx
    res = binding.apply(_deformed_max4(head, kind))
    rep = res.report
    assert rep["penetrating_points"]["new"] == 0 and rep["crossing_segments"]["after_repair"] == 0
    assert rep["deeper_than_proportional"] == 0
    assert rep["root_offset"]["on_scalp"] > 0.75 * groom.n_curves
    assert rep["root_offset"]["max_relative_to_diagonal"] <= 1e-3
    assert abs(rep["length_ratio"]["median_over_head_scale"] - 1) < 0.05
    assert rep["hair_points_in_inverted_tets"] == 0
    out = res.hair
    assert np.array_equal(out.counts, groom.counts)
    assert np.array_equal(out.curve_attributes["root_uv"], groom.curve_attributes["root_uv"])
    assert out.metadata["tfx_header"] == groom.metadata["tfx_header"]
    # flip-free: no inverted tet at all, the same guarantees
    ff = binding.apply(_deformed_max4(head, kind), energy="flipfree").report
    assert ff["inverted_tets"] == 0 and ff["penetrating_points"]["new"] == 0
    assert ff["crossing_segments"]["after_repair"] == 0 and ff["root_offset"]["max_relative_to_diagonal"] <= 1e-3
    assert abs(ff["length_ratio"]["median_over_head_scale"] - 1) < 0.05


def test_nurbs_knots_weights_and_attributes_ride_along(mh):
    head, _, _ = mh
    rng = np.random.default_rng(5)
    top = head.V[head.V[:, 1] > np.percentile(head.V[:, 1], 90)]
    roots = top[rng.choice(top.shape[0], 20, replace=False)]
    out_dir = (roots - head.V.mean(axis=0)) / np.linalg.norm(roots - head.V.mean(axis=0), axis=1, keepdims=True)
    P = (roots[:, None, :] + np.linspace(0, 0.8, 6)[None, :, None] * out_dir[:, None, :]).reshape(-1, 3)
    knots = np.tile([0, 0, 0, 0, 1, 2, 3, 3, 3, 3.0], 20)
    groom = Curves(P, np.full(20, 6), kind="nurbs", degrees=3, knots=knots, weights=rng.uniform(0.5, 2, 120),
                   point_attributes={"width": np.linspace(0.02, 0.001, 120)},
                   curve_attributes={"id": np.arange(20), "group": np.array(["crown"] * 20)})
    binding = bind_hair(head, groom)
    tgt = head.with_points(head.V * [1.1, 1.0, 1.05])
    res = binding.apply(tgt)
    out = res.hair
    for name in ("knots", "weights", "degrees", "counts"):
        assert np.array_equal(getattr(out, name), getattr(groom, name))
    assert out.kind == "nurbs" and out.curve_attributes["group"].tolist() == ["crown"] * 20
    assert np.array_equal(out.point_attributes["width"], groom.point_attributes["width"])
    assert res.report["root_offset"]["on_scalp"] == 20 and res.report["root_offset"]["max_relative_to_diagonal"] < 1e-3


def test_cli_hair_with_two_targets_and_reports(data, tmp_path, capsys):
    args = ["hair", "--source-head", str(data / "heads/mh_head_00_base.obj"),
            "--target-head", str(data / "heads/mh_head_05_wide_fat.obj"), str(data / "heads/mh_head_01_cauc_male.obj"),
            "--hair", str(data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj"),
            "-o", str(tmp_path / "{target}.ply"), "--report", str(tmp_path / "qa.json"), "--energy", "laplacian"]
    assert main(args) == 0
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["mh_head_01_cauc_male.ply", "mh_head_05_wide_fat.ply", "qa.json"]
    report = json.loads((tmp_path / "qa.json").read_text())["targets"]
    rep = next(iter(report.values()))
    for key in ("points", "strands", "cage", "constraint_residual", "iterations", "final_energy", "inverted_tets",
                "penetrating_points", "root_offset", "length_ratio", "timings_s"):
        assert key in rep
    assert set(rep["penetrating_points"]) == {"source", "before_repair", "after_repair", "new"}
    assert io.read(tmp_path / "mh_head_05_wide_fat.ply").n_vertices == 1755


def test_cli_hair_checks_correspondences_and_the_library_refuses_another_topology(data, tmp_path, capsys):
    """Heads of another topology are registered by the CLI (tests/test_register.py); a correspondence that is not
    the source head's topology is refused in one line before any work, and HairBinding.apply itself wants the
    source topology."""
    args = ["hair", "--source-head", str(data / "heads/mh_head_00_base.obj"),
            "--target-head", str(data / "heads/ict_head_00_neutral.obj"),
            "--hair", str(data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj"), "-o", str(tmp_path / "o.obj"),
            "--correspondence", str(data / "heads/ict_head_00_neutral.obj")]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "ict_head_00_neutral.obj" in err and "4244 vertices against 11248" in err and err.count("\n") == 1
    assert "dresser register" in err
    assert not list(tmp_path.iterdir())
    with pytest.raises(TopologyError):
        bind_hair(io.read(data / "heads/mh_head_00_base.obj"),
                  io.read(data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj")).apply(
            io.read(data / "heads/ict_head_00_neutral.obj"))


def test_same_inputs_give_the_same_bytes(data, tmp_path):
    base = ["-q", "hair", "--source-head", str(data / "heads/mh_head_00_base.obj"),
            "--target-head", str(data / "heads/mh_head_05_wide_fat.obj"),
            "--hair", str(data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj")]
    assert main(base + ["-o", str(tmp_path / "a.obj")]) == 0
    assert main(base + ["-o", str(tmp_path / "b.obj")]) == 0
    assert (tmp_path / "a.obj").read_bytes() == (tmp_path / "b.obj").read_bytes()
