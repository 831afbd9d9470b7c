"""The two jobs on Blender objects: read them into dresser's model (in the source's frame), run the library as the
command line does (:mod:`dresser.pipeline`), and make the result objects.

No module-level bpy import: the objects come in, ``bpy.data`` is passed in as ``data`` where new datablocks are made,
so this module loads without Blender. Nothing is created before every target has been computed: an error on the
third target leaves the scene as it was.
"""

from __future__ import annotations

import json

import numpy as np

from ..errors import ValidationError
from .convert import Frame, curves_of, mesh_of, skeleton_of, write_curve_points, write_mesh_points


def _report_json(rep):
    return json.dumps(rep, indent=1, sort_keys=True, default=lambda o: o.tolist() if hasattr(o, "tolist") else str(o))


def _result_object(data, src, target, name, P_frame, frame):
    """A copy of ``src`` (object and its data: modifiers, materials, attributes, UVs kept) named ``name``, in the
    collections of ``target``, with its points set to ``P_frame`` (frame coordinates). An existing object of that
    name from an earlier run is replaced, so running again does not pile up copies."""
    old = data.objects.get(name)
    if old is not None:
        old_data = old.data
        data.objects.remove(old)
        if old_data is not None and old_data.users == 0:
            (data.hair_curves if src.type == "CURVES" else data.meshes).remove(old_data)
    new = src.copy()
    new.data = src.data.copy()
    new.name = new.data.name = name
    new.parent = None
    new.matrix_world = src.matrix_world.copy()
    for coll in target.users_collection:
        coll.objects.link(new)
    P = frame.to_local(src, P_frame)
    if src.type == "CURVES":
        write_curve_points(new, P)
        if src.data.surface is not None:  # the hair grows on the target now
            new.data.surface = target
    else:
        write_mesh_points(new, P)
    return new


def _asset(obj, frame, what):
    if obj.type == "CURVES":
        return curves_of(obj, frame)
    if obj.type == "MESH":
        return mesh_of(obj, frame)  # its own data: the points the artist authored
    raise ValidationError(f"Blender object {obj.name!r} is a {obj.type.lower()}: the {what} must be hair curves or a "
                          "mesh")


def hair(data, depsgraph, hair_obj, head_obj, target_objs, *, iterations=20, energy="arap", progress=None):
    """Retarget ``hair_obj`` (Curves or mesh cards) from ``head_obj`` onto every object of ``target_objs``.

    Returns [(new object, report dict, failures list)], one per target, in order."""
    from ..geometry.validate import check_near, check_not_collapsed, check_solid
    from ..hair import bind_hair
    from ..model import hair_points
    from ..pipeline import hair_failures, hair_onto

    progress = progress or (lambda label: None)
    frame = Frame(head_obj)
    source = mesh_of(head_obj, frame, depsgraph)
    groom = _asset(hair_obj, frame, "hair")
    targets = [mesh_of(t, frame, depsgraph) for t in target_objs]
    check_solid(source.V, f"source head {head_obj.name!r}")
    for obj, t in zip(target_objs, targets):
        check_solid(t.V, f"target head {obj.name!r}")
        check_not_collapsed(t, f"target head {obj.name!r}")
    check_near(hair_points(groom), source.V, f"hair {hair_obj.name!r}", f"the source head {head_obj.name!r}")
    progress(f"binding {hair_obj.name}")
    binding = bind_hair(source, groom)
    out = []
    for obj, t in zip(target_objs, targets):
        progress(f"retargeting onto {obj.name}")
        res, rep = hair_onto(binding, source, t, name=obj.name, iterations=iterations, energy=energy)
        P = res.hair.P if hasattr(res.hair, "counts") else res.hair.V
        rep.update(source_head=head_obj.name, target_head=obj.name, hair=hair_obj.name)
        out.append((obj, P, rep, hair_failures(rep)))
    return [_finish(data, hair_obj, obj, P, rep, failures, frame) for obj, P, rep, failures in out]


def _finish(data, src, target, P, rep, failures, frame):
    name = f"{src.name} on {target.name}"
    rep["output"] = name
    rep["qa"] = {"passed": not failures, "failed": failures}
    new = _result_object(data, src, target, name, P, frame)
    new["dresser_report"] = _report_json(rep)
    return new, rep, failures


def target_armature(body):
    """The armature a body is rigged to: its first Armature modifier's object, else its parent if an armature."""
    for mod in body.modifiers:
        if mod.type == "ARMATURE" and mod.object is not None:
            return mod.object
    if body.parent is not None and body.parent.type == "ARMATURE":
        return body.parent
    raise ValidationError(f"Blender object {body.name!r}: no armature found (no Armature modifier with an object, "
                          "no armature parent); name one in target_armatures")


def garment(data, depsgraph, garment_obj, body_obj, armature_obj, target_objs, target_armatures, *, iterations=25,
            progress=None):
    """Transfer ``garment_obj`` from ``body_obj`` (rigged by ``armature_obj``) onto every body of ``target_objs``
    (rigged by ``target_armatures``, same bones by name). Returns [(new object, report, failures)]."""
    from ..garment import bind_garment
    from ..geometry import check_same_topology
    from ..geometry.validate import check_near, check_not_collapsed, check_solid
    from ..pipeline import garment_failures

    progress = progress or (lambda label: None)
    frame = Frame(body_obj)
    source = mesh_of(body_obj, frame, depsgraph)
    skel = skeleton_of(armature_obj, frame)
    cloth = _asset(garment_obj, frame, "garment")
    if not hasattr(cloth, "face_sizes"):
        raise ValidationError(f"Blender object {garment_obj.name!r}: a garment must be a mesh")
    bodies = [mesh_of(t, frame, depsgraph) for t in target_objs]
    skels = [skeleton_of(a, frame, names=skel.names) for a in target_armatures]
    check_solid(source.V, f"source body {body_obj.name!r}")
    for obj, b in zip(target_objs, bodies):
        check_same_topology(source, b, f"source body {body_obj.name!r}", f"target body {obj.name!r}")
        check_solid(b.V, f"target body {obj.name!r}")
        check_not_collapsed(b, f"target body {obj.name!r}")
    check_near(cloth.V, source.V, f"garment {garment_obj.name!r}", f"the source body {body_obj.name!r}")
    progress(f"binding {garment_obj.name}")
    binding = bind_garment(source, skel, cloth)
    out = []
    for obj, b, s in zip(target_objs, bodies, skels):
        progress(f"transferring onto {obj.name}")
        res = binding.apply(b, s, iterations=iterations)
        rep = dict(res.report, source_body=body_obj.name, target_body=obj.name, garment=garment_obj.name)
        out.append((obj, np.asarray(res.garment.V), rep, garment_failures(rep)))
    return [_finish(data, garment_obj, obj, P, rep, failures, frame) for obj, P, rep, failures in out]
