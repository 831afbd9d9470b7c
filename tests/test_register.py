"""Registration of heads of different topology (non-rigid ICP) and hair retargeting across topologies."""

import json

import numpy as np
import pytest

from dresser import io
from dresser.cli import main
from dresser.geometry.surface import Surface
from dresser.io.landmarks import read_landmarks
from dresser.register import register, similarity_align

MAX4_SKIN = "Head_head,newUVs_normals_Head_head,normals_Head_head"


@pytest.fixture(scope="module")
def heads(data):
    return {"max4": io.read(data / "hair/tressfx_head_max4/head_max4.obj"),
            "mh": io.read(data / "heads/mh_head_00_base.obj"),
            "ict": io.read(data / "heads/ict_head_00_neutral.obj")}


@pytest.fixture(scope="module")
def features(data):
    f = json.loads((data / "heads/features.json").read_text())
    return {"max4": f["hair/tressfx_head_max4/head_max4.obj"], "mh": f["heads/mh_head_00_base.obj"],
            "ict": f["heads/ict_head_00_neutral.obj"]}


@pytest.fixture(scope="module")
def registrations(heads):
    return {("max4", "mh"): register(heads["max4"], heads["mh"], source_group=MAX4_SKIN),
            ("mh", "ict"): register(heads["mh"], heads["ict"])}


def _feature_errors(reg, src, tgt, features, heads):
    diag = Surface.from_mesh(heads[tgt]).diagonal
    return {k: float(np.linalg.norm(reg.mesh.V[features[src][k]] - heads[tgt].V[features[tgt][k]])) / diag
            for k in features[src]}


def test_automatic_alignment_recovers_an_arbitrary_similarity(heads):
    """Any rotation (not only axis swaps), 10x the units and a shift: found again without landmarks."""
    mh = heads["mh"]
    rng = np.random.default_rng(4)
    q = rng.normal(size=4)
    q /= np.linalg.norm(q)
    a, b, c, d = q
    R = np.array([[a * a + b * b - c * c - d * d, 2 * (b * c - a * d), 2 * (b * d + a * c)],
                  [2 * (b * c + a * d), a * a - b * b + c * c - d * d, 2 * (c * d - a * b)],
                  [2 * (b * d - a * c), 2 * (c * d + a * b), a * a - b * b - c * c + d * d]])
    moved = 10.0 * mh.V @ R.T + np.array([3.0, -40.0, 7.0])
    target = Surface.build(moved, mh.F)
    import igl

    s, Rf, t, info = similarity_align(mh.V, igl.per_vertex_normals(mh.V, mh.F), target)
    err = np.linalg.norm(s * mh.V @ Rf.T + t - moved, axis=1)
    assert np.median(err) < 1e-3 * target.diagonal and abs(s - 10.0) < 0.01
    assert info["method"] == "automatic"


def test_mirror_plane_of_a_moved_head_and_of_a_lopsided_one(heads):
    """The plane of MakeHuman's head (x = 0) found again after a rotation and a shift; a head stretched on one side
    only is not called symmetric."""
    from dresser.register.align import MIRROR_TOLERANCE, mirror_plane

    mh = heads["mh"]
    c, s_, = np.cos(0.7), np.sin(0.7)
    R = np.array([[c, 0.0, s_], [0.0, 1.0, 0.0], [-s_, 0.0, c]]) @ np.array([[1.0, 0.0, 0.0], [0.0, c, -s_],
                                                                                [0.0, s_, c]])
    shift = np.array([0.4, -2.0, 1.5])
    n, d, score = mirror_plane(mh.V @ R.T + shift)
    assert abs(abs(n @ (R @ [1.0, 0.0, 0.0])) - 1.0) < 1e-9
    assert abs(d - np.sign(n @ (R @ [1.0, 0.0, 0.0])) * (R @ [1.0, 0.0, 0.0]) @ shift) < 1e-9
    assert score < 1e-9
    V = mh.V.copy()
    right = V[:, 0] < 0
    V[right, 1:] = 1.15 * (V[right, 1:] - V[:, 1:].mean(axis=0)) + V[:, 1:].mean(axis=0)
    assert mirror_plane(V)[2] > MIRROR_TOLERANCE


def test_symmetric_heads_keep_their_mirror_planes_together(registrations, heads, features):
    """Both heads are mirror-symmetric: the alignment puts the source's plane on the target's (no yaw, no roll), so
    left and right features land alike (head_max4 onto MH, free yaw: right outer eye corner 1.55 %, left 0.89 %)."""
    for pair in (("max4", "mh"), ("mh", "ict")):
        sim = registrations[pair].report["similarity"]
        assert sim["mirror"]["used"], sim["mirror"]
        R = np.array(sim["rotation"])
        assert abs(abs((R @ [1.0, 0.0, 0.0])[0]) - 1.0) < 1e-9  # x = 0 on x = 0 for these heads
        err = _feature_errors(registrations[pair], *pair, features, heads)
        for k in ("eye_inner", "eye_outer", "ear_top"):
            assert abs(err[k + "_left"] - err[k + "_right"]) < 1e-3, (pair, k, err)  # measured <= 0.04 % (was 0.66 %)


def test_a_coarse_head_aligns_like_the_full_one(heads, registrations):
    """MakeHuman's head decimated to 308 vertices (a game LOD) onto ICT: the same similarity as the full head (the
    coarse stages work on subdivided points and score both directions, so the fit does not shrink onto part of the
    target), and a registration that lies on it without flips."""
    import igl

    from dresser.model import Mesh

    mh = heads["mh"]
    Vd, Fd = igl.decimate(mh.V, mh.F, 600)[:2]
    coarse = Mesh.from_triangles(Vd, Fd)
    reg = register(coarse, heads["ict"])
    full = registrations[("mh", "ict")].report["similarity"]
    sim = reg.report["similarity"]
    R, Rf = np.array(sim["rotation"]), np.array(full["rotation"])
    angle = np.degrees(np.arccos(np.clip((np.trace(R @ Rf.T) - 1) / 2, -1, 1)))
    print(f"\n308-vertex MH -> ICT: scale {sim['scale']:.4g} (full head {full['scale']:.4g}), rotation {angle:.2f} deg "
          f"from the full head's; distance median {100 * reg.report['distance']['median_relative']:.3f} % p95 "
          f"{100 * reg.report['distance']['p95_relative']:.3f} %, flipped {reg.report['flipped_triangles']}, overlap "
          f"{reg.report['overlap_faces']} of {reg.report['skin_faces']} faces")
    assert abs(sim["scale"] / full["scale"] - 1) < 0.05 and angle < 6.0  # measured 2.7 %, 4.0 deg (the pitch)
    assert reg.report["distance"]["median_relative"] <= 0.005 and reg.report["distance"]["p95_relative"] <= 0.02
    assert reg.report["flipped_fraction"] <= 0.001 and reg.report["overlap_faces"] > 0.5 * reg.report["skin_faces"]


@pytest.mark.parametrize("pair", [("max4", "mh"), ("mh", "ict")])
def test_registered_surface_lies_on_the_target_without_flips(registrations, heads, pair):
    reg = registrations[pair]
    rep = reg.report
    d = rep["distance"]
    print(f"\n{pair[0]} -> {pair[1]}: distance median {100 * d['median_relative']:.3f} % p95 "
          f"{100 * d['p95_relative']:.3f} % over {rep['overlap_faces']} faces; flipped {rep['flipped_triangles']} "
          f"({100 * rep['flipped_fraction']:.3f} %); scale {rep['similarity']['scale']:.4g}; {rep['timings_s']}")
    assert d["median_relative"] <= 0.005 and d["p95_relative"] <= 0.02
    assert rep["flipped_fraction"] <= 0.001
    assert reg.mesh.n_vertices == heads[pair[0]].n_vertices
    assert np.array_equal(reg.mesh.face_vertices, heads[pair[0]].face_vertices)  # the source's topology
    assert rep["overlap_faces"] > 0.5 * rep["skin_faces"]
    assert rep["check"] == {"passed": True, "failed": [], "limits": rep["check"]["limits"]}


def test_a_registration_that_fails_its_check_says_so_and_exits_1(data, tmp_path, capsys, monkeypatch):
    """The command's last line names what failed and the status is 1 (0 with --allow-imperfect); the result is
    written to be looked at."""
    import dresser.register as reg_mod

    real = reg_mod.register

    def off_target(*args, **kwargs):
        reg = real(*args, **kwargs)
        rep = dict(reg.report)
        rep["check"] = {"passed": False, "failed": ["the fit is 3 % of the target's diagonal off its surface at p95 "
                                                    "(limit 1 %)"], "limits": rep["check"]["limits"]}
        return reg_mod.Registration(reg.mesh, rep, reg.valid)

    monkeypatch.setattr(reg_mod, "register", off_target)
    out = tmp_path / "o.obj"
    argv = ["-q", "register", "--source", str(data / "heads/mh_head_07_child.obj"), "--target",
            str(data / "heads/mh_head_00_base.obj"), "-o", str(out)]
    assert main(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"dresser: QA failed for {out}: the fit is 3 % of the target's diagonal off its surface at p95 "
                   "(limit 1 %)"]
    assert out.exists()
    assert main(argv + ["--allow-imperfect"]) == 0


def test_units_are_detected(registrations):
    assert registrations[("mh", "ict")].report["similarity"]["unit_ratio"] == "10x"  # decimetres -> centimetres
    assert abs(registrations[("max4", "mh")].report["similarity"]["scale"] - 0.0316) < 0.006


@pytest.mark.parametrize("pair", [("max4", "mh"), ("mh", "ict")])
def test_nose_tip_lands_on_the_targets_nose_tip(registrations, features, heads, pair):
    err = _feature_errors(registrations[pair], *pair, features, heads)
    print(f"\n{pair}: feature errors (% of the target diagonal) " + ", ".join(f"{k} {100 * v:.2f}" for k, v in err.items()))
    assert err["nose_tip"] <= 0.01


ASKED = ("nose_tip", "chin", "eye_inner_left", "eye_outer_left", "eye_inner_right", "eye_outer_right", "ear_top_left",
         "ear_top_right")  # the list (chin = gnathion); chin_pogonion and the ear_rim markers are printed only
# (see features.json "_about": MakeHuman's pogonion is a tie along a flat chin edge 1.65 % of the diagonal long)


@pytest.mark.parametrize("pair", [("max4", "mh"), ("mh", "ict")])
def test_every_marked_feature_within_one_percent_without_landmarks(registrations, features, heads, pair):
    err = _feature_errors(registrations[pair], *pair, features, heads)
    assert max(err[k] for k in ASKED) <= 0.01, {k: round(100 * err[k], 2) for k in ASKED}


def test_feature_lines_are_matched(registrations):
    """The lid margins and other openings took part: feature pairs were made on both pairs."""
    for pair in (("max4", "mh"), ("mh", "ict")):
        info = registrations[pair].report["nicp"]
        assert info["feature_vertices"] > 100 and info["target_feature_vertices"] > 100 and info["feature_pairs"] > 100


def test_landmarks_pull_the_features_in(heads, features):
    pairs = [[features["mh"][k], features["ict"][k]] for k in features["mh"]]
    reg = register(heads["mh"], heads["ict"], landmarks=pairs)
    err = _feature_errors(reg, "mh", "ict", features, heads)
    assert max(err.values()) <= 0.01
    assert reg.report["similarity"]["method"] == "landmarks"


def test_landmark_files_are_checked(tmp_path):
    from dresser.errors import FormatError

    good = tmp_path / "l.json"
    good.write_text(json.dumps({"pairs": [[1, [0.0, 1.0, 2.0]], [{"triangle": 3, "barycentric": [1, 0, 0]}, 5]]}))
    assert len(read_landmarks(good)) == 2
    bad = tmp_path / "bad.json"
    bad.write_text("[[1, 2, 3]]")
    with pytest.raises(FormatError, match="pairs"):
        read_landmarks(bad)
    bad.write_text("{not json")
    with pytest.raises(FormatError, match="not JSON"):
        read_landmarks(bad)


def test_register_cli_writes_the_source_on_the_target(data, tmp_path, capsys):
    out, rep = tmp_path / "mh_on_ict.obj", tmp_path / "r.json"
    assert main(["register", "--source", str(data / "heads/mh_head_00_base.obj"), "--target",
                 str(data / "heads/ict_head_00_neutral.obj"), "-o", str(out), "--report", str(rep)]) == 0
    r = json.loads(rep.read_text())
    assert r["distance"]["median_relative"] <= 0.005 and io.read(out).n_vertices == 4244
    assert "flipped triangles" in capsys.readouterr().out
    bad = tmp_path / "lm.json"
    bad.write_text("[[99999, 0]]")
    assert main(["register", "--source", str(data / "heads/mh_head_00_base.obj"), "--target",
                 str(data / "heads/ict_head_00_neutral.obj"), "-o", str(tmp_path / "x.obj"), "--landmarks",
                 str(bad)]) == 2
    err = capsys.readouterr().err
    assert "landmark vertex 99999" in err and err.count("\n") == 1 and not (tmp_path / "x.obj").exists()


def test_tressfx_groom_onto_heads_of_other_topologies(data, tmp_path):
    """head_max4's hair_free groom onto the MakeHuman and the ICT heads (registered automatically): nothing new
    inside the target skin, no crossing segment, roots on the scalp, lengths in proportion."""
    out = tmp_path / "{target}.tfx"
    rep = tmp_path / "r_{target}.json"
    assert main(["-q", "hair", "--source-head", str(data / "hair/tressfx_head_max4/head_max4.obj"), "--head-group",
                 MAX4_SKIN, "--target-head", str(data / "heads/mh_head_00_base.obj"),
                 str(data / "heads/ict_head_00_neutral.obj"), "--hair",
                 str(data / "hair/tressfx_head_max4/hair_free_16_guide.tfx"), "-o", str(out), "--report",
                 str(rep)]) == 0
    for name in ("mh_head_00_base", "ict_head_00_neutral"):
        r = json.loads((tmp_path / f"r_{name}.json").read_text())
        head = io.read(data / "heads" / f"{name}.obj")
        groom = io.read(tmp_path / f"{name}.tfx")
        skin = Surface.from_mesh(head)
        print(f"\n{name}: {r['penetrating_points']} roots {r['root_offset']} length ratio "
              f"{r['length_ratio']['median_over_head_scale']:.3f}")
        assert r["penetrating_points"]["new"] == 0 and r["crossing_segments"]["after_repair"] == 0
        assert r["root_offset"]["on_scalp"] > 3000 and r["root_offset"]["max_relative_to_diagonal"] <= 1e-3
        assert 0.9 < r["length_ratio"]["median_over_head_scale"] < 1.1
        assert "registration" in r and r["registration"]["distance"]["median_relative"] < 0.005
        # checked here from the files, against the real target skin: the roots sit on it
        roots = groom.P[groom.offsets[:-1]]
        assert np.median(skin.closest(roots)[0]) < 1e-3 * skin.diagonal


def test_a_target_with_a_non_manifold_edge_registers_without_crashing():
    """A decimated head (Voronoi dual of a vertex subset) has an edge shared by three triangles; libigl's upsample,
    used before to densify coarse surfaces, corrupted memory on it and the process died later, at a garbage
    collection. Run in a child process, so a crash fails this test instead of the whole run."""
    import subprocess
    import sys

    code = """
import gc
import numpy as np
from scipy.spatial import ConvexHull
from dresser.model import Mesh
from dresser.register import register
i = np.arange(400) + 0.5
phi, theta = np.arccos(1 - 2 * i / 400), np.pi * (1 + 5 ** 0.5) * i
P = np.stack([np.cos(theta) * np.sin(phi), np.cos(phi), np.sin(theta) * np.sin(phi)], axis=1) * [1.0, 1.2, 0.9]
F = ConvexHull(P).simplices
c = P[F].mean(axis=1); n = np.cross(P[F[:, 1]] - P[F[:, 0]], P[F[:, 2]] - P[F[:, 0]])
F[(n * c).sum(axis=1) < 0] = F[(n * c).sum(axis=1) < 0][:, ::-1]
a, b = F[0, 0], F[0, 1]
far = int(np.argmax(np.linalg.norm(P - P[a], axis=1)))
F = np.vstack([F, [[a, b, far]]])  # a third triangle on edge (a, b): non-manifold
target = Mesh.from_triangles(P, F)
source = Mesh.from_triangles(P * 1.05, F[:-1])
for _ in range(4):
    register(source, target)
    gc.collect()
print("ok")
"""
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0 and proc.stdout.strip().endswith("ok"), (proc.returncode, proc.stderr[-2000:])


def _coarse_lod(mesh, k):
    """A game LOD of ``mesh`` with a known correspondence: ``k`` of its vertices (farthest points over the edge
    graph), re-triangulated as the dual of their graph-Voronoi regions (a triangle wherever a face's corners lie in
    three regions, oriented as that face). Returns (the LOD, the kept vertex of every LOD vertex)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import dijkstra

    from dresser.model import Mesh

    F = mesh.F
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    w = np.linalg.norm(mesh.V[E[:, 0]] - mesh.V[E[:, 1]], axis=1)
    n = mesh.n_vertices
    G = sp.csr_matrix((np.r_[w, w], (np.r_[E[:, 0], E[:, 1]], np.r_[E[:, 1], E[:, 0]])), shape=(n, n))
    used = np.zeros(n, bool)
    used[np.unique(F)] = True
    S = [int(np.flatnonzero(used)[0])]
    dist = dijkstra(G, indices=S[0])
    for _ in range(k - 1):
        S.append(int(np.argmax(np.where(used, dist, -1.0))))
        dist = np.minimum(dist, dijkstra(G, indices=S[-1]))
    S = np.array(S)
    _, _, nearest = dijkstra(G, indices=S, min_only=True, return_predecessors=True)
    region = np.full(n, -1)
    region[used] = np.searchsorted(np.sort(S), nearest[used])
    region[used] = np.argsort(S)[region[used]]
    R = region[F]
    ok = (R[:, 0] != R[:, 1]) & (R[:, 1] != R[:, 2]) & (R[:, 0] != R[:, 2]) & (R >= 0).all(axis=1)
    _, first = np.unique(np.sort(R[ok], axis=1), axis=0, return_index=True)
    return Mesh.from_triangles(mesh.V[S], R[ok][np.sort(first)]), S


def test_a_280_vertex_lod_aligns_and_checks_itself(data):
    """A 280-vertex LOD of the base head onto the wide head: its vertices are spread evenly where the full head's
    crowd in the face, so point moments started the alignment 25 % small and it ended upside down (34 % of the
    diagonal off its true vertices) with every check passed. Now the surface moments start it too: the true vertices
    within 1.5 % median, 3.5 % p95 (measured 0.98 / 2.27 %), and a wrong pose fails the check on covering the
    target."""
    head = io.read(data / "heads/mh_head_00_base.obj")
    target = io.read(data / "heads/mh_head_05_wide_fat.obj")
    lod, kept = _coarse_lod(head, 280)
    reg = register(lod, target)
    diag = float(np.linalg.norm(np.ptp(target.V[np.unique(target.F)], axis=0)))
    err = np.linalg.norm(reg.mesh.V - target.V[kept], axis=1) / diag
    print(f"\n280-vertex LOD -> wide head: true vertices median {100 * np.median(err):.2f} % p95 "
          f"{100 * np.percentile(err, 95):.2f} %, cover p90 {100 * reg.report['target_cover_p90_relative']:.2f} %")
    assert np.median(err) < 0.015 and np.percentile(err, 95) < 0.035
    assert reg.report["target_cover_p90_relative"] < 0.03
    # the wrong pose (the source turned upside down and shrunk, then fitted): the cover check fails it
    from dresser.register.registration import _coverage
    from dresser.geometry.surface import Surface

    tsurf = Surface.build(target.V, target.F)
    c = target.V.mean(axis=0)
    wrong = (reg.mesh.V - c) * [0.75, -0.75, -0.75] + c
    assert _coverage(tsurf, wrong, lod.F, tsurf.diagonal) > 0.08
