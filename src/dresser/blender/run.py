"""The two jobs on Blender objects: read them into dresser's model (in the source's frame), run them through the
same steps and checks as every front end (:mod:`dresser.jobs`, the objects' names where files are named), and make
the result objects.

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
    collections of ``target``, with its points set to ``P_frame`` (frame coordinates), under the source's parent when
    the target shares it, else in the world where the source is. An existing object of that name from an earlier run
    is replaced, so running again does not pile up copies."""
    old = data.objects.get(name)
    if old is not None:
        old_data = old.data
        data.objects.remove(old)
        if old_data is not None and old_data.users == 0:
            (data.hair_curves if src.type == "CURVES" else data.meshes).remove(old_data)
    new = src.copy()  # its parent, parent inverse and local transform too: the same world matrix, exactly
    new.data = src.data.copy()
    new.name = new.data.name = name
    if src.parent is not None and src.parent != target.parent:
        # not a parent to follow (the source's rig, say): placed where the source is, the matrix decomposed (rounded)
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
    from ..jobs import HairJob, hair as steps

    progress = progress or (lambda label: None)
    frame = Frame(head_obj)
    source = mesh_of(head_obj, frame, depsgraph)
    groom = _asset(hair_obj, frame, "hair")
    targets = [mesh_of(t, frame, depsgraph) for t in target_objs]
    job = HairJob(source_head=head_obj.name, target_head=[t.name for t in target_objs], hair=hair_obj.name,
                  output=None, iterations=iterations, energy=energy)
    prepared = steps.prepare(job, source, groom, targets)
    progress(f"binding {hair_obj.name}")
    binding = steps.bind(prepared)
    out = []
    for i, obj in enumerate(target_objs):
        progress(f"retargeting onto {obj.name}")
        res, rep = steps.onto(prepared, binding, i)
        P = res.hair.P if hasattr(res.hair, "counts") else res.hair.V
        rep.update(source_head=head_obj.name, target_head=obj.name, hair=hair_obj.name)
        out.append((obj, P, rep, steps.failures(rep)))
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
    """Transfer ``garment_obj`` (an object, or a list of objects worn together: an outfit, transferred as one) from
    ``body_obj`` (rigged by ``armature_obj``) onto every body of ``target_objs`` (rigged by ``target_armatures``, same
    bones by name). Returns [(new object, report, failures)]: per target, one per garment."""
    from ..garment.outfit import split
    from ..jobs import GarmentJob, garment as steps

    progress = progress or (lambda label: None)
    garment_objs = list(garment_obj) if isinstance(garment_obj, (list, tuple)) else [garment_obj]
    frame = Frame(body_obj)
    source = mesh_of(body_obj, frame, depsgraph)
    skel = skeleton_of(armature_obj, frame)
    cloths = [_asset(g, frame, "garment") for g in garment_objs]
    for g, cloth in zip(garment_objs, cloths):
        if not hasattr(cloth, "face_sizes"):
            raise ValidationError(f"Blender object {g.name!r}: a garment must be a mesh")
    bodies = [mesh_of(t, frame, depsgraph) for t in target_objs]
    skels = [skeleton_of(a, frame, names=skel.names) for a in target_armatures]
    names = [g.name for g in garment_objs]
    job = GarmentJob(source_body=body_obj.name, target_body=[t.name for t in target_objs],
                     source_skeleton=armature_obj.name, target_skeleton=[a.name for a in target_armatures],
                     garment=names, output=None, iterations=iterations)
    prepared = steps.prepare(job, source, skel, cloths, bodies, skels)
    progress(f"binding {', '.join(names)}")
    binding = steps.bind(prepared)
    out = []
    for i, obj in enumerate(target_objs):
        progress(f"transferring onto {obj.name}")
        res, rep = steps.onto(prepared, binding, i)
        rep.update(source_body=body_obj.name, target_body=obj.name)
        failures = steps.failures(rep)
        for g, P in zip(garment_objs, split(prepared.owner, res.garment.V)):
            out.append((g, obj, np.asarray(P), dict(rep), failures))
    return [_finish(data, g, obj, P, rep, failures, frame) for g, obj, P, rep, failures in out]
