"""Garment transfer, step 1 (proportional scaling, Brouet et al. 2012) on the shared bodies."""

import igl
import numpy as np
import pytest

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
