"""Blender data <-> dresser's model, in the frame of one object (the source head or body).

Nothing here imports bpy: the functions take Blender objects and a depsgraph and read them through the RNA API
(``foreach_get`` into numpy buffers), so the module loads (and its doctests run) without Blender.

Frames. Every input is brought into the *frame* of the source (its ``matrix_world``): a point p of an object with
world matrix M is ``frame^-1 M p``. An object whose matrix equals the frame exactly is read as it is stored, so when
the source, its asset and the targets share one transform the library sees the numbers the command line reads from
the same geometry, and the results are written back under that same matrix, bit for bit. Blender stores float32;
dresser computes in float64 from those values.

Evaluation. Heads, bodies and armatures are read *evaluated* (modifiers, shape keys and the pose applied): that is the
shape the artist sees. An Armature modifier whose armature is at rest deforms by the identity, but Blender evaluates
it in float32 through the objects' matrices, which moves vertices by an ulp under a rotated frame; such modifiers are
left out of the evaluation, so a body on a rig at rest is read as stored, as the command line reads the same body.
The asset (hair curves or cards, a garment) is read from its own data, the control points the artist authored, and
the result is a copy of the asset's object and data with those points moved, so its modifiers, materials, UVs and
attributes are the source's and act on the result as they did on the source.

Bone order. Blender lists an armature's bones in its own order (parents before children), whatever order they were
made in; a rig read from Blender gives its bones sorted by name (the order of the MakeHuman and MPFB skeleton files),
so that the same rig gives the same skeleton whichever way it reached Blender. (The garment step itself does not
depend on the order: it takes its reference bones by name.)
"""

from __future__ import annotations

import numpy as np

from ..errors import ValidationError
from ..model import Curves, FaceSet, Mesh, Skeleton


def _matrix(obj):
    return np.array([list(row) for row in obj.matrix_world], np.float64)


class Frame:
    """The world matrix of the object the computation happens in, and conversions to and from it."""

    def __init__(self, obj):
        self.M = _matrix(obj)
        self.inv = np.linalg.inv(self.M)

    def relative(self, obj):
        """The 4x4 matrix taking ``obj``'s local coordinates into this frame (None: exactly the frame's own)."""
        M = _matrix(obj)
        return None if np.array_equal(M, self.M) else self.inv @ M

    def to_frame(self, obj, P):
        R = self.relative(obj)
        P = np.asarray(P, np.float64)
        return P if R is None else P @ R[:3, :3].T + R[:3, 3]

    def to_local(self, obj, P):
        """Points of this frame in ``obj``'s local coordinates."""
        R = self.relative(obj)
        P = np.asarray(P, np.float64)
        if R is None:
            return P
        R = np.linalg.inv(R)
        return P @ R[:3, :3].T + R[:3, 3]


def _get(collection, attr, n, dtype, width=1):
    buf = np.empty(n * width, dtype)
    collection.foreach_get(attr, buf)
    return buf.reshape(-1, width) if width > 1 else buf


def mesh_data(me, name):
    """A dresser :class:`~dresser.model.Mesh` of a Blender mesh datablock (local coordinates): polygons in Blender's
    order, the active UV map per corner, material slots as the ``material`` face set."""
    n, m, c = len(me.vertices), len(me.polygons), len(me.loops)
    if n == 0 or m == 0:
        raise ValidationError(f"Blender object {name!r}: the mesh has no faces")
    V = _get(me.vertices, "co", n, np.float32, 3).astype(np.float64)
    start = _get(me.polygons, "loop_start", m, np.int32).astype(np.int64)
    sizes = _get(me.polygons, "loop_total", m, np.int32).astype(np.int64)
    loops = _get(me.loops, "vertex_index", c, np.int32).astype(np.int64)
    corners = np.concatenate([np.arange(s, s + k) for s, k in zip(start, sizes)]) if m else np.zeros(0, np.int64)
    fv = loops[corners]
    uv = face_uv = None
    layer = me.uv_layers.active
    if layer is not None:
        uv = _get(layer.data, "uv", c, np.float32, 2).astype(np.float64)[corners]
        face_uv = np.arange(fv.size, dtype=np.int64)
    face_sets = {}
    mats = [mat.name if mat is not None else f"slot {i}" for i, mat in enumerate(me.materials)]
    if mats:
        idx = _get(me.polygons, "material_index", m, np.int32).astype(np.int64)
        idx = np.where(idx < len(mats), idx, -1)
        face_sets["material"] = FaceSet(tuple(mats), idx)
    return Mesh(V, fv, sizes, uv=uv, face_uv=face_uv, face_sets=face_sets)


def mesh_of(obj, frame, depsgraph=None):
    """The mesh of a Blender object in ``frame``: evaluated (modifiers applied) when ``depsgraph`` is given, less the
    Armature modifiers of armatures at rest (an identity, which Blender's float32 evaluation would round)."""
    if obj.type != "MESH":
        raise ValidationError(f"Blender object {obj.name!r} is a {obj.type.lower()}, not a mesh")
    if depsgraph is None:
        mesh = mesh_data(obj.data, obj.name)
    else:
        mesh = _evaluated(obj, depsgraph, _rest_armature_modifiers(obj, depsgraph))
    return mesh.with_points(frame.to_frame(obj, mesh.V))


def _shown(depsgraph):
    """The modifier flag the evaluation of ``depsgraph`` follows."""
    return "show_render" if getattr(depsgraph, "mode", "VIEWPORT") == "RENDER" else "show_viewport"


def _rest_armature_modifiers(obj, depsgraph):
    """The enabled Armature modifiers of ``obj`` whose armature is at rest (see :func:`is_posed`)."""
    return [m for m in obj.modifiers if m.type == "ARMATURE" and getattr(m, _shown(depsgraph))
            and m.object is not None and m.object.type == "ARMATURE" and not is_posed(m.object)]


def _evaluated(obj, depsgraph, skip):
    """The evaluated mesh of ``obj`` with the modifiers ``skip`` turned off for the evaluation (and back on after)."""
    flag = _shown(depsgraph)
    for m in skip:
        setattr(m, flag, False)
    try:
        if skip:
            depsgraph.update()
        ev = obj.evaluated_get(depsgraph)
        me = ev.to_mesh()
        try:
            return mesh_data(me, obj.name)
        finally:
            ev.to_mesh_clear()
    finally:
        for m in skip:
            setattr(m, flag, True)
        if skip:
            depsgraph.update()


CURVE_TYPES = {0: "catmull_rom", 1: "polyline", 2: "bezier", 3: "nurbs"}


def curves_of(obj, frame):
    """The hair of a Blender ``Curves`` object (Blender's hair system) in ``frame``: its control points and counts."""
    if obj.type != "CURVES":
        raise ValidationError(f"Blender object {obj.name!r} is a {obj.type.lower()}, not hair curves")
    data = obj.data
    k, s = len(data.points), len(data.curves)
    if s == 0:
        raise ValidationError(f"Blender object {obj.name!r}: the hair has no curves")
    P = _get(data.position_data, "vector", k, np.float32, 3).astype(np.float64)
    off = _get(data.curve_offset_data, "value", s + 1, np.int32).astype(np.int64)
    kinds = {"catmull_rom"}
    if "curve_type" in data.attributes:
        types = _get(data.attributes["curve_type"].data, "value", s, np.int8)
        kinds = {CURVE_TYPES.get(int(t), "polyline") for t in np.unique(types)}
    kind = kinds.pop() if len(kinds) == 1 else "polyline"
    if kind in ("bezier", "nurbs"):
        kind = "polyline"  # control points are what moves; the curve type stays on the copied datablock
    return Curves(frame.to_frame(obj, P), np.diff(off), kind=kind)


def is_posed(obj):
    """Whether the armature object ``obj`` shows a pose other than its rest: in Pose Position with a bone moved from
    its rest (``matrix_basis``) or under a constraint."""
    return obj.data.pose_position == "POSE" and any(
        len(b.constraints) or not np.array_equal(np.array([list(r) for r in b.matrix_basis]), np.eye(4))
        for b in obj.pose.bones)


def skeleton_of(obj, frame, names=None):
    """A Blender armature as a :class:`~dresser.model.Skeleton` in ``frame``, its bones as posed (the pose the
    body is in). ``names``: the bone order to give (another rig's), matched by name; by default the bones sorted by
    name, the order of the MakeHuman and MPFB skeleton files (Blender lists bones in its own order, parents before
    children)."""
    if obj.type != "ARMATURE":
        raise ValidationError(f"Blender object {obj.name!r} is a {obj.type.lower()}, not an armature")
    pose = {b.name: b for b in obj.pose.bones}
    if names is None:
        names = sorted(b.name for b in obj.data.bones)
    missing = [n for n in names if n not in pose]
    if missing:
        raise ValidationError(f"Blender armature {obj.name!r} has no bone {missing[0]!r} (the source rig has it); "
                              "the rigs must have the same bones")
    extra = sorted(set(pose) - set(names))
    if extra:
        raise ValidationError(f"Blender armature {obj.name!r} has a bone {extra[0]!r} the source rig does not have")
    index = {n: i for i, n in enumerate(names)}
    bones = [pose[n] for n in names]
    parents = np.array([index[b.parent.name] if b.parent is not None else -1 for b in bones], np.int64)
    if is_posed(obj):  # where the bones are now (computed, so off the rest by rounding even when unposed)
        H, T = [list(b.head) for b in bones], [list(b.tail) for b in bones]
    else:  # the rest positions as stored
        H, T = [list(b.bone.head_local) for b in bones], [list(b.bone.tail_local) for b in bones]
    heads = frame.to_frame(obj, np.array(H, np.float64))
    tails = frame.to_frame(obj, np.array(T, np.float64))
    return Skeleton(tuple(names), parents, heads, tails)


def write_mesh_points(obj, P):
    """Set the vertex positions of ``obj``'s own mesh (local coordinates); with shape keys, every key moves by the
    same displacement as its basis, so the keys keep their deltas."""
    me = obj.data
    n = len(me.vertices)
    P32 = np.ascontiguousarray(P, np.float32).reshape(-1)
    keys = me.shape_keys
    if keys is not None and len(keys.key_blocks):
        basis = _get(keys.key_blocks[0].data, "co", n, np.float32)
        shift = P32 - basis
        for kb in keys.key_blocks:
            co = _get(kb.data, "co", n, np.float32)
            kb.data.foreach_set("co", co + shift if kb is not keys.key_blocks[0] else P32)
    me.vertices.foreach_set("co", P32)
    me.update()


def write_curve_points(obj, P):
    obj.data.position_data.foreach_set("vector", np.ascontiguousarray(P, np.float32).reshape(-1))
    obj.data.update_tag()
