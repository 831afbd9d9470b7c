"""The Blender tier: the add-on and dresser's files inside the real Blender (the ``bpy`` wheel, extra ``[blender]``).

Every Blender session runs in a child process (a fresh Blender each time, its user folder in the test's temporary
folder so nothing of the machine's Blender is touched). Without bpy these tests skip and say so; CI installs it and
sets DRESSER_REQUIRE_BLENDER=1, which turns the skips into failures.
"""

from __future__ import annotations

import importlib.util
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from dresser import io

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent
HAS_BPY = importlib.util.find_spec("bpy") is not None
if not HAS_BPY and os.environ.get("DRESSER_REQUIRE_BLENDER") == "1":
    raise RuntimeError("DRESSER_REQUIRE_BLENDER=1 but bpy is not installed (pip install -e '.[blender]', Python 3.11)")
needs_bpy = pytest.mark.skipif(not HAS_BPY, reason="bpy (Blender as a Python module) is not installed: "
                                                   "pip install -e '.[blender]' on Python 3.11")

#: a common non-identity transform of every object in the operator tests: a rotation about z, scale 2, a shift
T = np.array([[0.0, -2.0, 0.0, 1.0], [2.0, 0.0, 0.0, 2.0], [0.0, 0.0, 2.0, 3.0], [0.0, 0.0, 0.0, 1.0]])


def blender(tmp_path, script, *args, timeout=600):
    """Run ``script`` (Python text, with ``blender_scene`` as ``bs`` and bpy imported) in a fresh Blender; returns
    the JSON object it prints on its last line as ``RESULT {...}``."""
    path = tmp_path / f"blender_{abs(hash(script)) % 10**8}.py"
    path.write_text("import sys, json\nimport numpy as np\nimport bpy\nimport blender_scene as bs\n"
                    "def result(**kw):\n    print('RESULT ' + json.dumps(kw))\n" + textwrap.dedent(script))
    user = tmp_path / "blender_user"
    user.mkdir(exist_ok=True)
    env = {**os.environ, "BLENDER_USER_RESOURCES": str(user),
           "PYTHONPATH": os.pathsep.join([str(TESTS), os.environ.get("PYTHONPATH", "")])}
    proc = subprocess.run([sys.executable, str(path), *map(str, args)], capture_output=True, text=True, cwd=tmp_path,
                          env=env, timeout=timeout)
    lines = [ln for ln in proc.stdout.splitlines() if ln.startswith("RESULT ")]
    assert proc.returncode == 0 and lines, (proc.returncode, proc.stdout[-3000:], proc.stderr[-3000:])
    return json.loads(lines[-1][len("RESULT "):])


def dresser_cli(*args):
    proc = subprocess.run([sys.executable, "-m", "dresser", "-q", *map(str, args)], capture_output=True, text=True,
                          timeout=600)
    return proc


def f32(obj):
    """The values Blender stores (float32), back as float64: both sides of a comparison start from them."""
    if hasattr(obj, "counts"):
        return obj.with_points(np.asarray(obj.P, np.float32).astype(np.float64))
    if hasattr(obj, "heads"):
        from dresser import Skeleton

        return Skeleton(obj.names, obj.parents, np.asarray(obj.heads, np.float32).astype(np.float64),
                        np.asarray(obj.tails, np.float32).astype(np.float64))
    return obj.with_points(np.asarray(obj.V, np.float32).astype(np.float64))


def moved(P, M):
    return np.asarray(P) @ M[:3, :3].T + M[:3, 3]


def test_importing_dresser_and_its_blender_package_does_not_import_bpy():
    code = ("import sys, dresser, dresser.blender, dresser.blender.convert, dresser.blender.run, "
            "dresser.blender.extension, dresser.cli; print('bpy' in sys.modules)")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0 and proc.stdout.strip() == "False", proc.stderr


def test_the_extension_command_refuses_bad_arguments_in_one_line(tmp_path):
    for argv, words in ((["-o", tmp_path / "x.txt"], "a Blender extension is a .zip file"),
                        (["-o", tmp_path / "x.zip", "--platform", "amiga"], "--platform amiga"),
                        (["-o", tmp_path / "x.zip", "--wheels", tmp_path / "nowhere"], "not a folder")):
        proc = dresser_cli("blender-addon", *argv)
        assert proc.returncode == 2 and words in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, argv
    assert not list(tmp_path.iterdir())


@needs_bpy
def test_operators_on_transformed_objects_give_the_command_lines_results_moved(tmp_path, data):
    """Hair cards (same topology), hair Curves onto a head of another topology (found from the selection and the
    hair's surface), and a garment with armatures found from the bodies' Armature modifiers, all under one
    non-identity transform: the result objects hold exactly the command line's numbers in local coordinates, so in
    the world they are those results moved by the transform; reports, names, surface and attributes as promised."""
    heads = data / "heads"
    src, wide = f32(io.read(heads / "mh_head_00_base.obj")), f32(io.read(heads / "mh_head_05_wide_fat.obj"))
    cards = f32(io.read(data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj"))
    max4 = f32(io.read(data / "hair/tressfx_head_max4/head_max4.obj"))
    front = f32(io.read(data / "hair/tressfx_head_max4/hair_front_16_guide.tfx"))
    body, heavy = (f32(io.read(data / f"bodies/{b}/body_skin.obj")) for b in ("neutral_default", "male_heavy"))
    rig, rig_heavy = (f32(io.read(data / f"bodies/{b}/skeleton_default.json")) for b in ("neutral_default",
                                                                                          "male_heavy"))
    fedora = f32(io.read(data / "garments/neutral_default/fedora.obj"))
    files = {}
    for name, obj, ext in [("head", src, "obj"), ("wide", wide, "obj"), ("cards", cards, "obj"), ("max4", max4, "obj"),
                           ("front", front, "tfx"), ("body", body, "obj"), ("heavy", heavy, "obj"),
                           ("rig", rig, "json"), ("rig_heavy", rig_heavy, "json"), ("fedora", fedora, "obj")]:
        files[name] = tmp_path / f"{name}.{ext}"
        io.write(files[name], obj)
    # the same geometry through the command line, untransformed
    runs = {
        "cards": ["hair", "--hair", files["cards"], "--source-head", files["head"], "--target-head", files["wide"]],
        "front": ["hair", "--hair", files["front"], "--source-head", files["max4"], "--target-head", files["head"]],
        "fedora": ["garment", "--garment", files["fedora"], "--source-body", files["body"], "--source-skeleton",
                   files["rig"], "--target-body", files["heavy"], "--target-skeleton", files["rig_heavy"]],
    }
    expect = {}
    for key, argv in runs.items():
        out = tmp_path / f"cli_{key}.{'tfx' if key == 'front' else 'obj'}"
        rep = tmp_path / f"cli_{key}.json"
        proc = dresser_cli(*argv, "-o", out, "--report", rep)
        assert proc.returncode == 0, proc.stderr
        got = io.read(out)
        expect[key] = (got.P if hasattr(got, "counts") else got.V, json.loads(rep.read_text()))
    np.save(tmp_path / "T.npy", T)
    res = blender(tmp_path, """
        import dresser.blender
        from dresser import io
        T = np.load("T.npy")
        bs.empty_scene()
        dresser.blender.register()
        obj = {n: bs.mesh_object(n, io.read(f"{n}.obj"), T) for n in ("head", "wide", "cards", "max4", "body", "heavy",
                                                                      "fedora")}
        obj["front"] = bs.curves_object("front", io.read("front.tfx"), T, surface=obj["max4"])
        obj["rig"] = bs.armature_object("rig", io.read("rig.json"), T)
        obj["rig_heavy"] = bs.armature_object("rig_heavy", io.read("rig_heavy.json"), T)
        for body, arm in (("body", "rig"), ("heavy", "rig_heavy")):
            obj[body].modifiers.new("Armature", "ARMATURE").object = obj[arm]
        material = bpy.data.materials.new("hair_mat")
        obj["cards"].data.materials.append(material)
        obj["cards"].modifiers.new("Solidify", "SOLIDIFY")
        obj["cards"].data.uv_layers.new(name="UVMap")
        out = {}
        # 1. named arguments
        assert bpy.ops.dresser.hair_retarget(hair="cards", source_head="head", targets="wide") == {"FINISHED"}
        # 2. the selection: the active Curves object, its surface as the source head, the other selected mesh
        for o in bpy.data.objects:
            o.select_set(o.name in ("front", "head"))
        bpy.context.view_layer.objects.active = obj["front"]
        assert bpy.ops.dresser.hair_retarget() == {"FINISHED"}
        # 3. a garment: the source from the panel's settings, the armatures from the bodies' modifiers
        bpy.context.scene.dresser.source_body = obj["body"]
        for o in bpy.data.objects:
            o.select_set(o.name in ("fedora", "heavy"))
        bpy.context.view_layer.objects.active = obj["fedora"]
        assert bpy.ops.dresser.garment_transfer() == {"FINISHED"}
        for key, name in (("cards", "cards on wide"), ("front", "front on head"), ("fedora", "fedora on heavy")):
            new = bpy.data.objects[name]
            rep = json.loads(new["dresser_report"])
            np.save(f"local_{key}.npy", bs.local_points(new))
            np.save(f"world_{key}.npy", bs.world_points(new))
            out[key] = {"qa": rep["qa"], "report_keys": sorted(rep),
                        "matrix": [list(r) for r in new.matrix_world],
                        "collections": [c.name for c in new.users_collection],
                        "materials": [m.name for m in new.data.materials if m is not None],
                        "modifiers": [m.type for m in new.modifiers],
                        "attributes": sorted(a.name for a in new.data.attributes),
                        "surface": new.data.surface.name if key == "front" and new.data.surface else None,
                        "uv": (new.data.uv_layers.active.name if key != "front" and new.data.uv_layers.active
                               else None)}
        # running again replaces the result instead of piling up copies
        assert bpy.ops.dresser.hair_retarget(hair="cards", source_head="head", targets="wide") == {"FINISHED"}
        out["names"] = sorted(o.name for o in bpy.data.objects if " on " in o.name)
        result(**out)
    """)
    assert res["names"] == ["cards on wide", "fedora on heavy", "front on head"]
    for key in ("cards", "front", "fedora"):
        P, rep = expect[key]
        local = np.load(tmp_path / f"local_{key}.npy")
        world = np.load(tmp_path / f"world_{key}.npy")
        # the command line's numbers, stored as Blender stores them, in the result object's local coordinates ...
        assert np.array_equal(local, np.asarray(P, np.float32).astype(np.float64)), key
        # ... and in the world, the command line's result moved by the common transform
        scale = float(np.abs(moved(P, T)).max())
        assert np.abs(world - moved(P, T)).max() <= 4e-7 * scale, key
        assert np.allclose(res[key]["matrix"], T, rtol=0, atol=1e-6)  # Blender keeps matrices in float32
        assert res[key]["qa"] == {"passed": True, "failed": []}
        assert res[key]["collections"] == ["Scene Collection"]
    assert {"penetrating_points", "root_offset", "length_ratio"} <= set(res["cards"]["report_keys"])
    assert "registration" in res["front"]["report_keys"] and "target_skin" in res["front"]["report_keys"]
    assert {"penetrating_vertices", "body_garment_crossings"} <= set(res["fedora"]["report_keys"])
    assert res["cards"]["materials"] == ["hair_mat"] and res["cards"]["modifiers"] == ["SOLIDIFY"]
    assert res["cards"]["uv"] == "UVMap"
    assert res["front"]["surface"] == "head" and "dresser_test_id" in res["front"]["attributes"]


def with_hexagons(mesh, every=3):
    """``mesh`` with some pairs of quads that share an edge merged into hexagons (every ``every``-th quad that finds a
    free neighbour), the other faces kept: a garment of quads and n-gons on the same vertices."""
    from dresser.model import Mesh

    quads = {i: mesh.face_vertices[o:o + 4].tolist() for i, (o, k) in
             enumerate(zip(mesh.face_offsets[:-1], mesh.face_sizes)) if k == 4}
    edge_face = {(q[j], q[(j + 1) % 4]): (i, j) for i, q in quads.items() for j in range(4)}
    used, hexagons = set(), {}
    for n, (i, q) in enumerate(quads.items()):
        if n % every or i in used:
            continue
        a, b, c, d = q
        other = edge_face.get((d, c))  # the quad across edge c-d runs it the other way: (d, c, e, f)
        if other is None or other[0] in used or other[0] == i:
            continue
        r = quads[other[0]]
        r = r[(other[1]) % 4:] + r[:(other[1]) % 4]
        hexagons[i] = [a, b, c, r[2], r[3], d]
        used |= {i, other[0]}
    faces = []
    for i, (o, k) in enumerate(zip(mesh.face_offsets[:-1], mesh.face_sizes)):
        if i in hexagons:
            faces.append(hexagons[i])
        elif i not in used:
            faces.append(mesh.face_vertices[o:o + k].tolist())
    return Mesh(mesh.V, np.concatenate(faces), np.array([len(f) for f in faces]))


@needs_bpy
def test_a_garment_of_quads_and_ngons_under_a_rotated_parent_is_the_command_lines_bit_for_bit(tmp_path, data):
    """Issue 31: bodies, a garment of quads and hexagons and their armatures (built from the skeleton files), all
    children of one empty turned by an angle whose matrix is not exact in float32 and shifted; the bodies rigged by
    Armature modifiers at rest. The add-on's result, in the source body's frame, is the command line's on the same
    float32 files bit for bit. Two things used to part them: Blender evaluates a rest Armature modifier in float32
    through the rotated matrices (the body then moves by an ulp, which moves the garment by 1e-3 of the body's
    size), and it lists bones in its own order where the files sort them by name (the garment step breaks ties
    between bones that meet at a joint by their order: 101 of the suit's vertices went to another bone)."""
    bodies = data / "bodies"
    suit = with_hexagons(f32(io.read(data / "garments/neutral_default/male_casualsuit02.obj")))
    assert {4, 6} <= set(suit.face_sizes.tolist())
    files = {"suit": suit, "body": f32(io.read(bodies / "neutral_default/body_skin.obj")),
             "fem": f32(io.read(bodies / "female_avg/body_skin.obj")),
             "rig": f32(io.read(bodies / "neutral_default/skeleton_default.json")),
             "rig_fem": f32(io.read(bodies / "female_avg/skeleton_default.json"))}
    for name, obj in files.items():
        io.write(tmp_path / f"{name}.{'json' if name.startswith('rig') else 'obj'}", obj)
    proc = dresser_cli("garment", "--garment", tmp_path / "suit.obj", "--source-body", tmp_path / "body.obj",
                       "--source-skeleton", tmp_path / "rig.json", "--target-body", tmp_path / "fem.obj",
                       "--target-skeleton", tmp_path / "rig_fem.json", "-o", tmp_path / "cli.obj")
    assert proc.returncode == 0, proc.stderr
    cli = io.read(tmp_path / "cli.obj")
    res = blender(tmp_path, """
        import dresser.blender
        from dresser import io
        from mathutils import Matrix
        bs.empty_scene()
        dresser.blender.register()
        a = 0.7  # cos and sin are not float32 numbers: the matrices and their inverses round
        root = bpy.data.objects.new("root", None)
        bpy.context.scene.collection.objects.link(root)
        root.matrix_world = Matrix([[np.cos(a), -np.sin(a), 0, 1.5], [np.sin(a), np.cos(a), 0, -2.25], [0, 0, 1, 0.75],
                                    [0, 0, 0, 1]])
        obj = {n: bs.mesh_object(n, io.read(n + ".obj")) for n in ("body", "fem", "suit")}
        obj.update({n: bs.armature_object(n, io.read(n + ".json")) for n in ("rig", "rig_fem")})
        for o in obj.values():
            o.parent = root
        for body, arm in (("body", "rig"), ("fem", "rig_fem")):
            obj[body].modifiers.new("Armature", "ARMATURE").object = obj[arm]
        assert bpy.ops.dresser.garment_transfer(garment="suit", source_body="body", targets="fem") == {"FINISHED"}
        new = bpy.data.objects["suit on fem"]
        np.save("local.npy", bs.local_points(new))
        bpy.context.view_layer.update()
        same = all(np.array_equal(np.array(o.matrix_world), np.array(obj["body"].matrix_world))
                   for o in (new, *obj.values()))
        result(same_frame=same, qa=json.loads(new["dresser_report"])["qa"],
               modifiers=[m.show_viewport for m in obj["body"].modifiers])
    """)
    assert res["same_frame"] and res["qa"]["passed"]
    assert res["modifiers"] == [True]  # the rest Armature modifier is back on after the read
    local = np.load(tmp_path / "local.npy")  # the result in the source body's frame (they share the matrix)
    expect = cli.V.astype(np.float32).astype(np.float64)
    size = float(np.linalg.norm(np.ptp(files["body"].V, axis=0)))
    assert np.array_equal(local, expect), f"{np.abs(local - expect).max() / size:.3g} of the body's diagonal"


@needs_bpy
def test_an_outfit_of_selected_garments_is_the_command_lines_bit_for_bit(tmp_path, data):
    """Issue 32: a suit and shoes selected together (a Targets collection in the panel, so the selection is the
    outfit) are transferred as one outfit: an object per garment, each the command line's outfit output bit for
    bit, one report on each with both garments and their pair."""
    bodies = data / "bodies"
    files = {"suit": f32(io.read(data / "garments/neutral_default/male_casualsuit04.obj")),
             "shoes": f32(io.read(data / "garments/neutral_default/shoes02.obj")),
             "body": f32(io.read(bodies / "neutral_default/body_skin.obj")),
             "fem": f32(io.read(bodies / "female_avg/body_skin.obj")),
             "rig": f32(io.read(bodies / "neutral_default/skeleton_default.json")),
             "rig_fem": f32(io.read(bodies / "female_avg/skeleton_default.json"))}
    for name, obj in files.items():
        io.write(tmp_path / f"{name}.{'json' if name.startswith('rig') else 'obj'}", obj)
    proc = dresser_cli("garment", "--garment", tmp_path / "suit.obj", tmp_path / "shoes.obj", "--source-body",
                       tmp_path / "body.obj", "--source-skeleton", tmp_path / "rig.json", "--target-body",
                       tmp_path / "fem.obj", "--target-skeleton", tmp_path / "rig_fem.json", "-o",
                       str(tmp_path / "cli_{garment}.obj"))
    assert proc.returncode == 0, proc.stderr
    res = blender(tmp_path, """
        import dresser.blender
        from dresser import io
        bs.empty_scene()
        dresser.blender.register()
        obj = {n: bs.mesh_object(n, io.read(n + ".obj")) for n in ("body", "fem", "suit", "shoes")}
        obj.update({n: bs.armature_object(n, io.read(n + ".json")) for n in ("rig", "rig_fem")})
        for body, arm in (("body", "rig"), ("fem", "rig_fem")):
            obj[body].modifiers.new("Armature", "ARMATURE").object = obj[arm]
        targets = bpy.data.collections.new("targets")
        bpy.context.scene.collection.children.link(targets)
        targets.objects.link(obj["fem"])
        settings = bpy.context.scene.dresser
        settings.targets, settings.source_body = targets, obj["body"]
        for o in bpy.context.scene.objects:
            o.select_set(o.name in ("suit", "shoes"))
        bpy.context.view_layer.objects.active = obj["suit"]
        assert bpy.ops.dresser.garment_transfer() == {"FINISHED"}
        for n in ("suit", "shoes"):
            np.save(n + ".npy", bs.local_points(bpy.data.objects[n + " on fem"]))
        rep = json.loads(bpy.data.objects["shoes on fem"]["dresser_report"])
        result(qa=rep["qa"], garments=[g["garment"] for g in rep["garments"]], pairs=len(rep["garment_pairs"]))
    """)
    assert res["qa"]["passed"] and res["garments"] == ["suit", "shoes"] and res["pairs"] == 1
    for n in ("suit", "shoes"):
        expect = io.read(tmp_path / f"cli_{n}.obj").V.astype(np.float32).astype(np.float64)
        assert np.array_equal(np.load(tmp_path / f"{n}.npy"), expect), n


@needs_bpy
def test_a_target_head_is_read_as_blender_shows_it(tmp_path, data):
    """A target head whose shape comes from a shape key (the base head's data, the wide head as a key at 1.0) is
    read evaluated: the result is the command line's on the evaluated vertices Blender shows, not on the basis."""
    heads = data / "heads"
    base, wide = f32(io.read(heads / "mh_head_00_base.obj")), f32(io.read(heads / "mh_head_05_wide_fat.obj"))
    io.write(tmp_path / "head.obj", base)
    io.write(tmp_path / "wide.obj", wide)
    io.write(tmp_path / "cards.obj", f32(io.read(data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj")))
    blender(tmp_path, """
        import dresser.blender
        from dresser import io
        bs.empty_scene()
        dresser.blender.register()
        head, cards = bs.mesh_object("head", io.read("head.obj")), bs.mesh_object("cards", io.read("cards.obj"))
        keyed = bs.mesh_object("keyed", io.read("head.obj"))
        keyed.shape_key_add(name="Basis")
        key = keyed.shape_key_add(name="wide")
        key.data.foreach_set("co", np.asarray(io.read("wide.obj").V, np.float32).ravel())
        key.value = 1.0
        assert bpy.ops.dresser.hair_retarget(hair="cards", source_head="head", targets="keyed") == {"FINISHED"}
        ev = keyed.evaluated_get(bpy.context.evaluated_depsgraph_get())
        me = ev.to_mesh()
        co = np.empty(len(me.vertices) * 3, np.float32)
        me.vertices.foreach_get("co", co)
        ev.to_mesh_clear()
        np.save("evaluated.npy", co.reshape(-1, 3).astype(np.float64))
        np.save("result.npy", bs.local_points(bpy.data.objects["cards on keyed"]))
        result()
    """)
    evaluated = np.load(tmp_path / "evaluated.npy")
    assert np.abs(evaluated - wide.V).max() < 1e-5 and np.abs(evaluated - base.V).max() > 0.1
    io.write(tmp_path / "shown.obj", base.with_points(evaluated))
    out = tmp_path / "cli.obj"
    proc = dresser_cli("hair", "--hair", tmp_path / "cards.obj", "--source-head", tmp_path / "head.obj",
                       "--target-head", tmp_path / "shown.obj", "-o", out)
    assert proc.returncode == 0, proc.stderr
    assert np.array_equal(np.load(tmp_path / "result.npy"), io.read(out).V.astype(np.float32).astype(np.float64))


@needs_bpy
def test_bad_input_in_blender_is_one_error_line_and_no_new_object(tmp_path, data):
    """A source head that is not a mesh, a target that does not exist: the operator is cancelled with one line
    naming the object, and the scene holds nothing new."""
    cards = f32(io.read(data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj"))
    io.write(tmp_path / "cards.obj", cards)
    res = blender(tmp_path, """
        import dresser.blender
        from dresser import io
        bs.empty_scene()
        dresser.blender.register()
        cards = bs.mesh_object("cards", io.read("cards.obj"))
        empty = bpy.data.objects.new("not_a_head", None)
        bpy.context.scene.collection.objects.link(empty)
        errors = []
        for kwargs in ({"hair": "cards", "source_head": "not_a_head", "targets": "cards"},
                       {"hair": "cards", "source_head": "cards", "targets": "missing"}):
            try:
                bpy.ops.dresser.hair_retarget(**kwargs)
                errors.append(None)
            except RuntimeError as e:
                errors.append(str(e))
        result(errors=errors, objects=sorted(o.name for o in bpy.data.objects))
    """)
    first, second = res["errors"]
    assert first is not None and "not_a_head" in first and "not a mesh" in first and "\n" not in first.strip()
    assert second is not None and "'missing'" in second
    assert res["objects"] == ["cards", "not_a_head"]


@needs_bpy
def test_a_groom_blender_exports_as_alembic_retargets_and_comes_back(tmp_path, data):
    """Blender writes a head and its groom as Alembic (Y-up); ``dresser hair`` retargets the groom from that file
    onto a widened head; Blender imports dresser's Alembic output and sees the curves and positions of the OBJ output
    of the same run (Blender's import turns Y-up back into its Z-up: (x, y, z) -> (x, -z, y))."""
    from dresser.demo import widened_cranium

    max4 = f32(io.read(data / "hair/tressfx_head_max4/head_max4.obj"))
    io.write(tmp_path / "max4.obj", max4)
    io.write(tmp_path / "front.tfx", f32(io.read(data / "hair/tressfx_head_max4/hair_front_16_guide.tfx")))
    io.write(tmp_path / "wide.obj", f32(widened_cranium(max4)))
    blender(tmp_path, """
        from dresser import io
        bs.empty_scene()
        head = bs.mesh_object("max4", io.read("max4.obj"))
        bs.curves_object("front", io.read("front.tfx"), surface=head)
        for o in bpy.data.objects:
            o.select_set(True)
        assert bpy.ops.wm.alembic_export(filepath="scene.abc", selected=True) == {"FINISHED"}
        bs.empty_scene()
        bs.mesh_object("wide", io.read("wide.obj"))
        bpy.data.objects["wide"].select_set(True)
        assert bpy.ops.wm.alembic_export(filepath="wide.abc", selected=True) == {"FINISHED"}
        result()
    """)
    info = dresser_cli("info", tmp_path / "scene.abc")
    assert info.returncode == 0 and "/front" in info.stdout and "/max4" in info.stdout, info.stderr
    outs = {}
    for ext in ("abc", "obj"):
        out = tmp_path / f"front_on_wide.{ext}"
        proc = dresser_cli("hair", "--hair", tmp_path / "scene.abc", "--source-head", tmp_path / "scene.abc:/max4/max4",
                           "--target-head", tmp_path / "wide.abc", "-o", out)
        assert proc.returncode == 0, proc.stderr
        outs[ext] = io.read(out)
    assert np.array_equal(outs["abc"].counts, outs["obj"].counts)
    res = blender(tmp_path, """
        bs.empty_scene()
        assert bpy.ops.wm.alembic_import(filepath="front_on_wide.abc") == {"FINISHED"}
        curves = [o for o in bpy.data.objects if o.type == "CURVES"]
        assert len(curves) == 1, [o.type for o in bpy.data.objects]
        c = curves[0]
        np.save("imported.npy", bs.world_points(c))
        off = np.empty(len(c.data.curves) + 1, np.int32)
        c.data.curve_offset_data.foreach_get("value", off)
        result(counts=np.diff(off).tolist(), names=[o.name for o in bpy.data.objects])
    """)
    assert res["counts"] == outs["obj"].counts.tolist()
    P = outs["obj"].P
    z_up = np.stack([P[:, 0], -P[:, 2], P[:, 1]], axis=1)  # the file's Y-up in Blender's Z-up
    got = np.load(tmp_path / "imported.npy")
    assert np.abs(got - z_up).max() <= 1e-6 * float(np.abs(P).max())
    # and the source groom moved: the retarget did something
    src = io.read(f"{tmp_path / 'scene.abc'}:/front/front")
    assert np.abs(outs["obj"].P - src.P).max() > 1e-3 * float(np.ptp(src.P, axis=0).max())


@needs_bpy
def test_the_extension_zip_installs_into_blender_and_its_operators_run(tmp_path, data):
    """``dresser blender-addon`` builds the extension (manifest, the add-on, the wheels); Blender installs it, enables
    it, and the operator runs from the extension's own wheels (the test's dresser taken off the path)."""
    out = tmp_path / "dresser.zip"
    proc = dresser_cli("blender-addon", "-o", out)
    assert proc.returncode == 0, proc.stderr
    import zipfile

    with zipfile.ZipFile(out) as z:
        names = z.namelist()
        manifest = z.read("blender_manifest.toml").decode()
    assert "__init__.py" in names and 'id = "dresser"' in manifest and 'type = "add-on"' in manifest
    wheels = [n for n in names if n.startswith("wheels/")]
    assert any("/dresser-" in w for w in wheels) and any("/scipy-" in w for w in wheels)
    assert not any("/numpy-" in w for w in wheels)  # Blender's own numpy
    # offline from a folder of the same wheels: the same bytes (deterministic), and a folder missing one is refused
    folder = tmp_path / "wheels"
    folder.mkdir()
    with zipfile.ZipFile(out) as z:
        for w in wheels:
            if "/dresser-" not in w:
                (folder / w.split("/")[1]).write_bytes(z.read(w))
    again = tmp_path / "again.zip"
    proc = dresser_cli("blender-addon", "-o", again, "--wheels", folder)
    assert proc.returncode == 0, proc.stderr
    assert again.read_bytes() == out.read_bytes()
    next(folder.glob("scipy-*.whl")).unlink()
    proc = dresser_cli("blender-addon", "-o", tmp_path / "none.zip", "--wheels", folder)
    assert proc.returncode == 2 and "no wheel of scipy" in proc.stderr and not (tmp_path / "none.zip").exists()
    cards = f32(io.read(data / "hair/makehuman_cards/short02_on_mh_head_00_base.obj"))
    io.write(tmp_path / "cards.obj", cards)
    io.write(tmp_path / "head.obj", f32(io.read(data / "heads/mh_head_00_base.obj")))
    io.write(tmp_path / "child.obj", f32(io.read(data / "heads/mh_head_07_child.obj")))
    res = blender(tmp_path, f"""
        import importlib, os
        from dresser import io
        bs.empty_scene()
        head, child, cards = (bs.mesh_object(n, io.read(n + ".obj")) for n in ("head", "child", "cards"))
        # the test's own dresser off the path: what runs now comes from the extension
        repo_src = {str(ROOT / "src")!r}
        for name in [m for m in sys.modules if m == "dresser" or m.startswith("dresser.")]:
            del sys.modules[name]
        sys.path[:] = [p for p in sys.path if os.path.realpath(p) != os.path.realpath(repo_src)]
        sys.meta_path[:] = [f for f in sys.meta_path if "editable" not in type(f).__module__.lower()
                            and "editable" not in repr(f).lower()]
        r = bpy.ops.extensions.package_install_files(filepath=sys.argv[1], repo="user_default",
                                                     enable_on_install=True)
        assert r == {{"FINISHED"}}, r
        import dresser
        enabled = [k for k in bpy.context.preferences.addons.keys() if "dresser" in k]
        assert bpy.ops.dresser.hair_retarget(hair="cards", source_head="head", targets="child") == {{"FINISHED"}}
        new = bpy.data.objects["cards on child"]
        result(enabled=enabled, dresser_file=dresser.__file__, qa=json.loads(new["dresser_report"])["qa"],
               user=bpy.utils.user_resource("EXTENSIONS"))
    """, out)
    assert res["enabled"] == ["bl_ext.user_default.dresser"]
    assert res["dresser_file"].startswith(res["user"]), res  # the bundled wheel, not the repository
    assert res["qa"]["passed"]


@needs_bpy
def test_blender_imports_dressers_usd_head_at_its_size_and_a_groom_with_its_attributes(tmp_path, data):
    """Issue 19: the MakeHuman head converted with --units dm arrives in Blender at its real size (17.6 cm wide, not
    1.8 cm), and a groom written as USD brings its root UVs (Blender's surface_uv_coordinate), widths (Blender's
    radius, half of them), ids and groups as Blender attributes; USD's validators say nothing of either file."""
    from conftest import usd_validation_errors

    from dresser.model import Curves

    head = data / "heads/mh_head_00_base.obj"
    proc = dresser_cli("convert", head, tmp_path / "head.usda", "--units", "dm")
    assert proc.returncode == 0, proc.stderr
    tfx = io.read(data / "hair/tressfx_head_max4/hair_front_16_guide.tfx")
    s, k = tfx.n_curves, tfx.P.shape[0]
    rng = np.random.default_rng(4)
    groom = Curves(tfx.P.astype(np.float32).astype(np.float64), tfx.counts,
                   point_attributes={"width": rng.uniform(0.01, 0.05, k).astype(np.float32)},
                   curve_attributes={"root_uv": rng.random((s, 2)).astype(np.float32), "id": np.arange(s) * 7,
                                     "group": np.arange(s) % 3},
                   metadata={"meters_per_unit": 0.01 * 0.316})  # TressFX's head_max4 units
    assert io.write(tmp_path / "groom.usda", groom) == []
    for f in ("head.usda", "groom.usda"):
        assert usd_validation_errors(tmp_path / f) == [], f
    res = blender(tmp_path, """
        out = {}
        for name in ("head", "groom"):
            bs.empty_scene()
            assert bpy.ops.wm.usd_import(filepath=name + ".usda") == {"FINISHED"}
            (obj,) = [o for o in bpy.data.objects if o.type in ("MESH", "CURVES")]
            out[name] = {"type": obj.type, "dimensions": list(obj.dimensions)}
            if obj.type == "CURVES":
                attrs = obj.data.attributes
                out[name]["attributes"] = {a.name: [a.data_type, a.domain] for a in attrs}
                def get(name, field, width, dtype):
                    buf = np.empty(len(attrs[name].data) * width, dtype)
                    attrs[name].data.foreach_get(field, buf)
                    return buf.reshape(-1, width).tolist() if width > 1 else buf.tolist()
                out[name]["uv"] = get("surface_uv_coordinate", "vector", 2, np.float32)
                out[name]["radius"] = get("radius", "value", 1, np.float32)
                out[name]["id"] = get("id", "value", 1, np.int32)
                out[name]["group"] = get("group", "value", 1, np.int32)
        result(**out)
    """)
    mesh = io.read(head)
    width_dm = float(np.ptp(mesh.V[:, 0]))
    assert res["head"]["type"] == "MESH"
    assert abs(res["head"]["dimensions"][0] - 0.1 * width_dm) < 1e-4  # metres: 0.176 m
    assert 0.15 < res["head"]["dimensions"][0] < 0.20
    g = res["groom"]
    assert g["type"] == "CURVES"
    assert g["attributes"]["surface_uv_coordinate"] == ["FLOAT2", "CURVE"]
    assert g["attributes"]["id"] == ["INT", "CURVE"] and g["attributes"]["group"] == ["INT", "CURVE"]
    assert np.array_equal(np.float32(g["uv"]), groom.curve_attributes["root_uv"])
    assert np.allclose(g["radius"], groom.point_attributes["width"] / 2, rtol=1e-6)
    assert g["id"] == (np.arange(s) * 7).tolist() and g["group"] == (np.arange(s) % 3).tolist()
    size = sorted(g["dimensions"])
    expect = sorted(np.ptp(groom.P, axis=0) * 0.01 * 0.316)
    # in metres, whatever axis Blender turned it to (its bounds include the strands' radius)
    assert np.allclose(size, expect, rtol=1e-5, atol=float(groom.point_attributes["width"].max()) * 0.01 * 0.316)


@needs_bpy
def test_dresser_reads_blenders_own_usd_export_of_a_groom_in_the_default_scene(tmp_path, data):
    """Blender's USD export of a groom also holds the default scene (cube, camera, light): dresser lists both, takes
    the curves as the hair, reads Blender's surface_uv_coordinate as the root UVs, its metres and Z-up."""
    io.write(tmp_path / "front.tfx", f32(io.read(data / "hair/tressfx_head_max4/hair_front_16_guide.tfx")))
    blender(tmp_path, """
        from dresser import io
        bpy.ops.wm.read_factory_settings()  # the default scene
        g = io.read("front.tfx")
        o = bs.curves_object("groom", g)
        a = o.data.attributes.new("surface_uv_coordinate", "FLOAT2", "CURVE")
        a.data.foreach_set("vector", np.tile([0.25, 0.75], g.n_curves).astype(np.float32))
        assert bpy.ops.wm.usd_export(filepath="blender.usda") == {"FINISHED"}
        np.save("world.npy", bs.world_points(o))
        result(objects=sorted(ob.name for ob in bpy.data.objects))
    """)
    info = dresser_cli("info", tmp_path / "blender.usda")
    assert info.returncode == 0 and "/Cube" in info.stdout and "/groom" in info.stdout
    hair = io.read(tmp_path / "blender.usda", prefer="curves")
    src = io.read(tmp_path / "front.tfx")
    assert np.array_equal(hair.counts, src.counts)
    assert np.abs(hair.P - np.load(tmp_path / "world.npy")).max() <= 1e-5 * float(np.abs(src.P).max())
    assert np.array_equal(hair.curve_attributes["root_uv"], np.tile([0.25, 0.75], (src.n_curves, 1)).astype(np.float32))
    assert hair.metadata["meters_per_unit"] == 1.0 and hair.metadata["up_axis"] == "Z"


def test_an_unsupported_machine_is_told_to_name_a_platform(tmp_path, monkeypatch):
    from dresser.blender import extension
    from dresser.errors import ValidationError

    monkeypatch.setattr(extension, "current_platform", lambda: "linux-arm64")
    with pytest.raises(ValidationError, match="this machine's platform, linux-arm64, is not .* use --platform"):
        extension.build(tmp_path / "x.zip", wheels_from=tmp_path)
    assert not (tmp_path / "x.zip").exists()
