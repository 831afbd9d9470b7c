"""Inside Blender (a child process with bpy): dresser's test data as Blender objects, and back.

Imported by the scripts tests/test_blender.py runs in child processes, never by pytest itself (it imports bpy).
"""

from __future__ import annotations

import bpy
import numpy as np
from mathutils import Matrix


def empty_scene():
    bpy.ops.wm.read_factory_settings(use_empty=True)


def _link(obj, matrix):
    bpy.context.scene.collection.objects.link(obj)
    if matrix is not None:
        obj.matrix_world = Matrix([list(r) for r in np.asarray(matrix, np.float64)])
    return obj


def mesh_object(name, mesh, matrix=None):
    """A Blender mesh object of a dresser Mesh: vertices, polygons (same order), UVs per corner when it has them."""
    me = bpy.data.meshes.new(name)
    sizes = np.asarray(mesh.face_sizes)
    me.vertices.add(mesh.n_vertices)
    me.vertices.foreach_set("co", np.asarray(mesh.V, np.float32).ravel())
    me.loops.add(int(sizes.sum()))
    me.loops.foreach_set("vertex_index", np.asarray(mesh.face_vertices, np.int32))
    me.polygons.add(sizes.size)
    me.polygons.foreach_set("loop_start", (np.cumsum(sizes) - sizes).astype(np.int32))
    me.polygons.foreach_set("loop_total", sizes.astype(np.int32))
    if mesh.uv is not None:
        layer = me.uv_layers.new(name="UVMap")
        idx = mesh.face_uv if mesh.face_uv is not None else mesh.face_vertices
        uv = np.asarray(mesh.uv, np.float32)[np.maximum(idx, 0)]
        layer.data.foreach_set("uv", uv.ravel())
    me.update()  # no validate(): it would drop the duplicate faces some of the test heads have, and both sides
    # of a comparison must hold the same faces
    return _link(bpy.data.objects.new(name, me), matrix)


def curves_object(name, curves, matrix=None, surface=None):
    """A Blender hair Curves object of dresser Curves (control points and counts; poly curves for polylines, as
    Blender's hair defaults to Catmull-Rom) with a per-curve test attribute."""
    data = bpy.data.hair_curves.new(name)
    data.add_curves([int(c) for c in curves.counts])
    if curves.kind == "polyline":
        data.set_types(type="POLY")
    data.position_data.foreach_set("vector", np.asarray(curves.P, np.float32).ravel())
    attr = data.attributes.new("dresser_test_id", "INT", "CURVE")
    attr.data.foreach_set("value", np.arange(curves.n_curves, dtype=np.int32))
    obj = _link(bpy.data.objects.new(name, data), matrix)
    if surface is not None:
        data.surface = surface
    return obj


def armature_object(name, skel, matrix=None):
    """A Blender armature of a dresser Skeleton (bones created in reverse order: Blender lists them its own way)."""
    arm = bpy.data.armatures.new(name)
    obj = _link(bpy.data.objects.new(name, arm), None)
    bpy.context.view_layer.objects.active = obj
    bpy.ops.object.mode_set(mode="EDIT")
    made = {}
    for i in reversed(range(len(skel.names))):
        b = arm.edit_bones.new(skel.names[i])
        b.head, b.tail = skel.heads[i].tolist(), skel.tails[i].tolist()
        made[skel.names[i]] = b
    for i, p in enumerate(skel.parents):
        if p >= 0:
            made[skel.names[i]].parent = made[skel.names[p]]
    bpy.ops.object.mode_set(mode="OBJECT")
    if matrix is not None:
        obj.matrix_world = Matrix([list(r) for r in np.asarray(matrix, np.float64)])
    return obj


def local_points(obj):
    """The stored (float32) local positions of a mesh or Curves object, as float64."""
    if obj.type == "CURVES":
        buf = np.empty(len(obj.data.points) * 3, np.float32)
        obj.data.position_data.foreach_get("vector", buf)
    else:
        buf = np.empty(len(obj.data.vertices) * 3, np.float32)
        obj.data.vertices.foreach_get("co", buf)
    return buf.reshape(-1, 3).astype(np.float64)


def world_points(obj):
    P = local_points(obj)
    M = np.array([list(r) for r in obj.matrix_world], np.float64)
    return P @ M[:3, :3].T + M[:3, 3]
