"""Garment transfer, step 1 (proportional scaling, Brouet et al. 2012) on the shared bodies."""

import igl
import numpy as np
import pytest

from crossings import body_garment_crossings, self_crossings
from dresser import io
from dresser.garment import bind_garment_scaling, reference_bones
from dresser.geometry.surface import Surface


@pytest.fixture(scope="module")
def bodies(data):
    src = io.read(data / "bodies/neutral_default/body_skin.obj")
    src_skel = io.read(data / "bodies/neutral_default/skeleton_default.json")
    tgt = io.read(data / "bodies/male_heavy/body_skin.obj")
    tgt_skel = io.read(data / "bodies/male_heavy/skeleton_default.json")
    return src, src_skel, tgt, tgt_skel


def _closed(body):
    return Surface.from_mesh(body, mask=np.ones(body.n_faces, bool))


def test_reference_bones_stay_inside_the_body(bodies):
    src, skel, _, _ = bodies
    body = _closed(src)
    refs = reference_bones(skel, body, depth=0.03)
    seg = refs.segments(skel)
    t = np.linspace(0, 1, 9)
    P = (seg[:, :1] + t[None, :, None] * (seg[:, 1:] - seg[:, :1])).reshape(-1, 3)
    assert body.inside(P).all()
    assert "breast.L" in refs.dropped or (refs.t_max[list(skel.names[i] for i in refs.bone).index("breast.L")] < 1)
    assert 0 < refs.bone.size < len(skel.names)


def test_identity_gives_the_garment_back(data, bodies):
    src, skel, _, _ = bodies
    garment = io.read(data / "garments/neutral_default/male_casualsuit02.obj")
    scaling = bind_garment_scaling(src, skel, garment.V, margin=0.02)
    P = scaling.apply(src, skel)
    out = ~scaling.inside_source
    assert np.abs(P[out] - garment.V[out]).max() < 1e-6
    # vertices the source hid under the skin come out, at the margin
    body = _closed(src)
    assert scaling.inside_source.sum() == 4 and not body.inside(P[scaling.inside_source]).any()


def test_step1_onto_the_heavy_body_keeps_proportion_and_order(data, bodies):
    src, skel, tgt, tgt_skel = bodies
    garment = io.read(data / "garments/neutral_default/male_casualsuit02.obj")
    scaling = bind_garment_scaling(src, skel, garment.V, margin=0.02)
    P = scaling.apply(tgt, tgt_skel)
    result = garment.with_points(P)
    assert np.array_equal(result.face_vertices, garment.face_vertices)

    def normals(V):
        return igl.per_face_normals(np.ascontiguousarray(V), garment.F, np.zeros(0))

    dev = np.degrees(np.arccos(np.clip((normals(P) * normals(garment.V)).sum(axis=1), -1, 1)))
    assert np.median(dev) < 10.0  # surface points, not vertices: ~6 degrees (vertex snapping tore it: ~60)
    heavy = _closed(tgt)
    peer = io.read(data / "garments/male_heavy/male_casualsuit02.obj") if (
        data / "garments/male_heavy/male_casualsuit02.obj").exists() else None
    pen = int(heavy.inside(P).sum())
    print(f"\nstep 1 casualsuit02 -> male_heavy: penetrating vertices {pen}, normal deviation median "
          f"{np.median(dev):.1f} p95 {np.percentile(dev, 95):.1f} deg"
          + (f"; MakeHuman's fit penetrates with {int(heavy.inside(peer.V).sum())}" if peer is not None else ""))
    # the garment grows with the body: its girth at the waist is larger on the heavy body
    waist = np.abs(garment.V[:, 1] - np.median(garment.V[:, 1])) < 0.2
    assert np.ptp(P[waist, 0]) > np.ptp(garment.V[waist, 0])


def test_step1_does_not_depend_on_the_rigs_bone_order(data, bodies):
    """Rigs list their bones parents first (Blender) or by name (the skeleton files): where two bones are equally
    close to a vertex (at the joint they share) step 1 must not pick by position in the list. The same rigs with
    their bones reversed give the same positions, bit for bit."""
    from dresser import Skeleton

    src, skel, tgt, tgt_skel = bodies

    def reversed_rig(s):
        order = np.arange(len(s.names))[::-1]
        where = np.empty_like(order)
        where[order] = np.arange(order.size)
        parents = np.where(s.parents[order] < 0, -1, where[np.maximum(s.parents[order], 0)])
        return Skeleton([s.names[i] for i in order], parents, s.heads[order], s.tails[order])

    garment = io.read(data / "garments/neutral_default/male_casualsuit02.obj")
    P = bind_garment_scaling(src, skel, garment.V, margin=0.02).apply(tgt, tgt_skel)
    Q = bind_garment_scaling(src, reversed_rig(skel), garment.V, margin=0.02).apply(tgt, reversed_rig(tgt_skel))
    assert np.array_equal(P, Q)


@pytest.fixture(scope="module")
def suit_binding(data, bodies):
    from dresser.garment import bind_garment

    src, skel, _, _ = bodies
    garment = io.read(data / "garments/neutral_default/male_casualsuit02.obj")
    return garment, bind_garment(src, skel, garment)


def test_transfer_onto_the_heavy_body_has_no_penetration_and_keeps_the_design(data, bodies, suit_binding):
    src, skel, tgt, tgt_skel = bodies
    garment, binding = suit_binding
    res = binding.apply(tgt, tgt_skel)
    rep = res.report
    assert rep["penetrating_vertices"]["final"] == 0 and rep["crossing_edges"]["final"] == 0
    assert rep["min_clearance"] > 0
    assert rep["normal_deviation_deg"]["median"] < rep["normal_deviation_deg_step1"]["median"]
    assert rep["normal_deviation_deg"]["p95"] < rep["normal_deviation_deg_step1"]["p95"]
    assert np.array_equal(res.garment.face_vertices, garment.face_vertices)
    assert np.array_equal(res.garment.face_sizes, garment.face_sizes)
    # independent check with the exact winding number of the closed target body
    w = igl.winding_number(tgt.V, tgt.F, np.ascontiguousarray(res.garment.V))
    assert int((w > 0.5).sum()) == 0
    peer = io.read(data / "garments/male_heavy/male_casualsuit02.obj")
    w_peer = igl.winding_number(tgt.V, tgt.F, np.ascontiguousarray(peer.V))
    print(f"\ncasualsuit02 -> male_heavy: inside the skin dresser {int((w > 0.5).sum())} (step 1 "
          f"{rep['penetrating_vertices']['step1']}), MakeHuman's fit {int((w_peer > 0.5).sum())}; normal deviation "
          f"median {rep['normal_deviation_deg']['median']:.2f} deg (step 1 {rep['normal_deviation_deg_step1']['median']:.2f})")


def test_identity_body_gives_the_garment_back_within_the_margin_fix(bodies, suit_binding):
    """On its own body the garment comes back with only the source's own faults fixed: MakeHuman lets the skin through
    this suit in 81 edge-triangle pairs and leaves vertices nearer than the margin; the transfer lifts the cloth
    there (the shape term spreads a lift over the panel, as a stiff panel would), so it moves by at most the depth of
    those faults plus the margin, and keeps its shape."""
    src, skel, _, _ = bodies
    garment, binding = suit_binding
    res = binding.apply(src, skel)
    V = res.garment.V
    move = np.linalg.norm(V - garment.V, axis=1)
    m = binding.margin
    assert res.report["penetrating_vertices"]["final"] == 0
    assert sum(body_garment_crossings(src.V, src.F, V, garment.F)) == 0
    assert self_crossings(V, garment.F) <= self_crossings(garment.V, garment.F)
    assert move.max() <= 3.0 * m and np.median(move) <= 0.5 * m
    dev = _deviation(garment, V)
    assert np.median(dev) < 1.0 and np.percentile(dev, 95) < 3.0
    print(f"\nidentity body: move max {move.max() / m:.2f} / median {np.median(move) / m:.2f} margins; normal "
          f"deviation median {np.median(dev):.2f} / p95 {np.percentile(dev, 95):.2f} deg")


def _deviation(garment, V):
    """(m,) degrees between every triangle's normal on ``V`` and on the source garment."""
    def normals(P):
        return igl.per_face_normals(np.ascontiguousarray(P), garment.F, np.zeros(0))

    return np.degrees(np.arccos(np.clip((normals(V) * normals(garment.V)).sum(axis=1), -1.0, 1.0)))


def test_cli_garment_two_bodies_and_a_tight_file(data, tmp_path, capsys):
    from dresser.cli import main

    tight = tmp_path / "tight.txt"
    tight.write_text("0\n1\n2\n")
    b = data / "bodies"
    args = ["garment", "--source-body", str(b / "neutral_default/body_skin.obj"),
            "--source-skeleton", str(b / "neutral_default/skeleton_default.json"),
            "--target-body", str(b / "male_heavy/body_skin.obj"),
            "--target-skeleton", str(b / "male_heavy/skeleton_default.json"),
            "--target-body", str(b / "neutral_default/body_skin.obj"),
            "--target-skeleton", str(b / "neutral_default/skeleton_default.json"),
            "--garment", str(data / "garments/neutral_default/fedora.obj"), "--tight", str(tight),
            "-o", str(tmp_path / "out") + "/", "--report", str(tmp_path / "qa.json")]
    (tmp_path / "out").mkdir()
    assert main(args) == 0
    outs = sorted(p.name for p in (tmp_path / "out").iterdir())
    assert outs == ["fedora_on_male_heavy_body_skin.obj", "fedora_on_neutral_default_body_skin.obj"]
    import json

    rep = json.loads((tmp_path / "qa.json").read_text())["targets"]
    one = next(iter(rep.values()))
    for key in ("vertices", "penetrating_vertices", "min_clearance", "normal_deviation_deg", "tight_fit_residual",
                "edge_length_ratio", "energy", "timings_s"):
        assert key in one
    assert one["tight_vertices"] == 3
    assert main(args[:8] + args[10:]) == 2  # an unpaired --target-body
    assert "in pairs" in capsys.readouterr().err


GARMENTS = ["male_casualsuit02", "female_elegantsuit01", "male_worksuit01", "fedora"]
BODIES = ["female_avg", "male_avg", "male_heavy"]


@pytest.fixture(scope="module")
def all_bindings(data, bodies):
    from dresser.garment import bind_garment

    src, skel, _, _ = bodies
    return {g: bind_garment(src, skel, io.read(data / f"garments/neutral_default/{g}.obj")) for g in GARMENTS}


@pytest.fixture(scope="module")
def source_counts(data, bodies):
    """The source fits' own crossings, counted by the test's own exact test (tests/crossings.py)."""
    src = bodies[0]
    out = {}
    for g in GARMENTS:
        G = io.read(data / f"garments/neutral_default/{g}.obj")
        out[g] = (sum(body_garment_crossings(src.V, src.F, G.V, G.F)), self_crossings(G.V, G.F))
    return out


@pytest.mark.parametrize("body", BODIES)
@pytest.mark.parametrize("garment", GARMENTS)
def test_every_garment_onto_every_body_is_clean_as_a_surface(data, all_bindings, source_counts, garment, body):
    """Issue 13's acceptance, measured by this test's own exact edge-triangle count, not the pipeline's report:
    no body edge through a garment triangle and no garment edge through a body triangle; no more self-intersection
    pairs than the source has; no vertex inside the skin (winding number of the closed body); faces and order
    unchanged; normal deviation median and p95 no worse than MakeHuman's own fit on that body and than step 1."""
    tgt = io.read(data / f"bodies/{body}/body_skin.obj")
    binding = all_bindings[garment]
    G = binding.garment
    res = binding.apply(tgt, io.read(data / f"bodies/{body}/skeleton_default.json"))
    V = res.garment.V
    peer = io.read(data / f"garments/{body}/{garment}.obj")
    body_edges, garment_edges = body_garment_crossings(tgt.V, tgt.F, V, G.F)
    self_x = self_crossings(V, G.F)
    inside = int((igl.winding_number(tgt.V, tgt.F, np.ascontiguousarray(V)) > 0.5).sum())
    dev, dev1, dev_mh = (_deviation(G, P) for P in (V, res.step1, peer.V))
    stats = {k: (float(np.median(d)), float(np.percentile(d, 95))) for k, d in
             (("dresser", dev), ("step1", dev1), ("makehuman", dev_mh))}
    src_body, src_self = source_counts[garment]
    mh_body = sum(body_garment_crossings(tgt.V, tgt.F, peer.V, G.F))
    print(f"\n{garment} -> {body}: body/garment crossings {body_edges} + {garment_edges} (source {src_body}, "
          f"MakeHuman's fit {mh_body}), self-intersections {self_x} (source {src_self}), inside {inside}; normal "
          f"deviation median / p95 dresser {stats['dresser'][0]:.2f} / {stats['dresser'][1]:.1f}, step 1 "
          f"{stats['step1'][0]:.2f} / {stats['step1'][1]:.1f}, MakeHuman {stats['makehuman'][0]:.2f} / "
          f"{stats['makehuman'][1]:.1f} deg")
    assert body_edges == 0 and garment_edges == 0
    assert self_x <= src_self
    assert inside == 0
    assert np.array_equal(res.garment.face_vertices, G.face_vertices)
    assert np.array_equal(res.garment.face_sizes, G.face_sizes)
    for q in (0, 1):
        assert stats["dresser"][q] <= stats["step1"][q] and stats["dresser"][q] <= stats["makehuman"][q]
    rep = res.report  # the report says the same as the test's own count
    assert rep["body_garment_crossings"]["final"] == 0 and rep["penetrating_vertices"]["final"] == 0
    assert rep["self_intersections"]["final"] <= rep["self_intersections"]["source"]


def test_step2_lagged_global_step_converges_to_the_exact_anisotropic_solve(data):
    """The binding factors L + diag(trace(B)/3) once; iterating with (b I - B) x on the right-hand side must reach
    the solution of the exact 3k x 3k system (L (x) I + B) x = rhs, whatever the target's directions."""
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    from dresser.garment.shape import ShapeSystem

    g = io.read(data / "garments/neutral_default/fedora.obj")
    rng = np.random.default_rng(0)
    tight = np.arange(0, g.n_vertices, 5)
    system = ShapeSystem(g.V, g.F, tight=tight, w_rl=0.05, w_fit=10.0)
    k = g.n_vertices
    d_b = rng.normal(size=(k, 3))
    d_b /= np.linalg.norm(d_b, axis=1, keepdims=True)
    d_q = np.cross(d_b, rng.normal(size=(k, 3)))
    d_q /= np.linalg.norm(d_q, axis=1, keepdims=True)
    B = system.blocks(d_b, d_q)
    rows = (3 * np.arange(k))[:, None, None] + np.arange(3)[None, :, None]
    cols = (3 * np.arange(k))[:, None, None] + np.arange(3)[None, None, :]
    Bm = sp.csr_matrix((B.ravel(), (np.broadcast_to(rows, B.shape).ravel(), np.broadcast_to(cols, B.shape).ravel())),
                       shape=(3 * k, 3 * k))
    exact_A = sp.kron(system.L, sp.identity(3)) + Bm + system.reg * sp.identity(3 * k)
    rhs = rng.normal(size=(k, 3)) * system.vert_area[:, None]
    exact = spsolve(exact_A.tocsc(), rhs.reshape(-1)).reshape(k, 3)
    lag = system.b[:, None, None] * np.eye(3)[None] - B
    x = np.zeros((k, 3))
    errors = []
    for _ in range(30):
        x = system.chol.solve(rhs + np.einsum("kij,kj->ki", lag, x))
        errors.append(np.abs(x - exact).max() / np.abs(exact).max())
    assert errors[-1] < 1e-8
    assert errors[5] < 1e-2  # and fast: a few local-global iterations carry it
