"""Blender operators, settings and the sidebar panel (View3D > Sidebar > Dresser). Imports bpy: loaded by
:func:`dresser.blender.register` only. No ``from __future__ import annotations`` here: Blender reads the properties
from the class annotations, which must be the property objects themselves."""

import bpy
from bpy.props import EnumProperty, IntProperty, PointerProperty, StringProperty

from ..errors import DresserError
from . import run


def _mesh_poll(self, obj):
    return obj.type == "MESH"


def _armature_poll(self, obj):
    return obj.type == "ARMATURE"


class DresserSettings(bpy.types.PropertyGroup):
    """What the panel picks when the operators get no names."""

    source_head: PointerProperty(name="Source head", type=bpy.types.Object, poll=_mesh_poll,
                                 description="The head the hair was authored on (default: the hair's surface)")
    source_body: PointerProperty(name="Source body", type=bpy.types.Object, poll=_mesh_poll,
                                 description="The body the garment was authored on")
    source_armature: PointerProperty(name="Source armature", type=bpy.types.Object, poll=_armature_poll,
                                     description="The source body's rig (default: its Armature modifier or parent)")
    targets: PointerProperty(name="Targets", type=bpy.types.Collection,
                             description="The target heads or bodies (default: the other selected meshes)")


def _objects(names, what):
    out = []
    for name in [n.strip() for n in names.split(",") if n.strip()]:
        obj = bpy.data.objects.get(name)
        if obj is None:
            raise DresserError(f"no Blender object named {name!r} ({what})")
        out.append(obj)
    return out


def _one(name, what):
    return _objects(name, what)[0] if name.strip() else None


def _targets(context, names, exclude, what):
    if names.strip():
        objs = _objects(names, what)
    else:
        coll = context.scene.dresser.targets
        pool = coll.all_objects if coll is not None else context.selected_objects
        objs = sorted((o for o in pool if o.type == "MESH" and o not in exclude), key=lambda o: o.name)
    if not objs:
        raise DresserError(f"no {what}: name them, pick a Targets collection in the Dresser panel, or select them")
    return objs


def _garments(context, names, body):
    """The garments of a transfer: the named ones (several: an outfit); else, with a Targets collection in the panel
    (the selection is then free), every selected mesh but the source body, the active one first; else the active
    object."""
    if names.strip():
        return _objects(names, "garment")
    active = context.active_object
    if context.scene.dresser.targets is not None:
        chosen = sorted((o for o in context.selected_objects if o.type == "MESH" and o is not body and o is not active),
                        key=lambda o: o.name)
        objs = ([active] if active is not None and active is not body else []) + chosen
        if objs:
            return objs
    if active is None:
        raise DresserError("no garment: make the garment the active object or name it")
    return [active]


class _Job:
    """Shared execution: progress on the window manager, errors as one-line reports, the summary on the status bar."""

    bl_options = {"REGISTER", "UNDO"}

    def _run(self, context, job):
        wm = context.window_manager
        steps = {"n": 0}

        def progress(label):
            steps["n"] += 1
            wm.progress_update(steps["n"])
            if context.workspace:
                context.workspace.status_text_set(f"dresser: {label}")

        wm.progress_begin(0, 100)
        try:
            results = job(progress)
        except DresserError as e:
            self.report({"ERROR"}, f"dresser: {e}")
            return {"CANCELLED"}
        finally:
            wm.progress_end()
            if context.workspace:
                context.workspace.status_text_set(None)
        failed = [f"{new.name}: " + ", ".join(f) for new, _, f in results if f]
        names = ", ".join(new.name for new, _, _ in results)
        if failed:
            self.report({"WARNING"}, "dresser: QA failed for " + "; ".join(failed))
        else:
            self.report({"INFO"}, f"dresser: {len(results)} result(s), QA passed: {names}")
        return {"FINISHED"}


class DRESSER_OT_hair_retarget(_Job, bpy.types.Operator):
    """Retarget hair (Curves or mesh cards) from its head onto other heads"""

    bl_idname = "dresser.hair_retarget"
    bl_label = "Retarget Hair"

    hair: StringProperty(name="Hair", description="Hair object (default: the active object)")
    source_head: StringProperty(name="Source head", description="Default: the panel's, else the hair's surface")
    targets: StringProperty(name="Targets", description="Target head objects, comma-separated")
    iterations: IntProperty(name="Iterations", default=20, min=1, max=1000)
    energy: EnumProperty(name="Energy", items=[("arap", "ARAP", "as-rigid-as-possible"),
                                               ("laplacian", "Laplacian", "volumetric Laplacian"),
                                               ("flipfree", "Flip-free", "MIPS-like, no inverted cage cells")])

    def execute(self, context):
        def job(progress):
            hair = _one(self.hair, "hair") or context.active_object
            if hair is None:
                raise DresserError("no hair: make the hair the active object or name it")
            head = _one(self.source_head, "source head") or context.scene.dresser.source_head
            if head is None and hair.type == "CURVES":
                head = hair.data.surface
            if head is None:
                raise DresserError(f"no source head for {hair.name!r}: name it or pick it in the Dresser panel")
            targets = _targets(context, self.targets, {hair, head}, "target heads")
            return run.hair(bpy.data, context.evaluated_depsgraph_get(), hair, head, targets,
                            iterations=self.iterations, energy=self.energy, progress=progress)

        return self._run(context, job)


class DRESSER_OT_garment_transfer(_Job, bpy.types.Operator):
    """Transfer a garment from its body onto other bodies of the same topology and rig"""

    bl_idname = "dresser.garment_transfer"
    bl_label = "Transfer Garment"

    garment: StringProperty(name="Garment", description="Garment mesh, or several comma-separated: an outfit worn "
                                                        "together (default: the active object; with a Targets "
                                                        "collection in the panel, every selected mesh)")
    source_body: StringProperty(name="Source body", description="Default: the panel's")
    source_armature: StringProperty(name="Source armature",
                                    description="Default: the panel's, else the source body's rig")
    targets: StringProperty(name="Targets", description="Target body objects, comma-separated")
    target_armatures: StringProperty(name="Target armatures",
                                     description="One per target, comma-separated (default: each body's rig)")
    iterations: IntProperty(name="Iterations", default=25, min=1, max=1000)

    def execute(self, context):
        def job(progress):
            settings = context.scene.dresser
            body = _one(self.source_body, "source body") or settings.source_body
            cloths = _garments(context, self.garment, body)
            if body is None:
                raise DresserError(f"no source body for {cloths[0].name!r}: name it or pick it in the Dresser panel")
            arm = (_one(self.source_armature, "source armature") or settings.source_armature
                   or run.target_armature(body))
            targets = _targets(context, self.targets, {*cloths, body}, "target bodies")
            if self.target_armatures.strip():
                arms = _objects(self.target_armatures, "target armatures")
                if len(arms) != len(targets):
                    raise DresserError(f"{len(arms)} target armatures for {len(targets)} target bodies: give one "
                                       "per target, in the same order")
            else:
                arms = [run.target_armature(t) for t in targets]
            return run.garment(bpy.data, context.evaluated_depsgraph_get(), cloths if len(cloths) > 1 else cloths[0],
                               body, arm, targets, arms, iterations=self.iterations, progress=progress)

        return self._run(context, job)


class DRESSER_PT_panel(bpy.types.Panel):
    bl_label = "Dresser"
    bl_idname = "DRESSER_PT_panel"
    bl_space_type = "VIEW_3D"
    bl_region_type = "UI"
    bl_category = "Dresser"

    def draw(self, context):
        settings = context.scene.dresser
        col = self.layout.column()
        col.label(text="Hair: the active object")
        col.prop(settings, "source_head")
        col.separator()
        col.label(text="Garment: the active object")
        col.prop(settings, "source_body")
        col.prop(settings, "source_armature")
        col.separator()
        col.prop(settings, "targets")
        col.operator(DRESSER_OT_hair_retarget.bl_idname)
        col.operator(DRESSER_OT_garment_transfer.bl_idname)


CLASSES = (DresserSettings, DRESSER_OT_hair_retarget, DRESSER_OT_garment_transfer, DRESSER_PT_panel)


def register():
    for cls in CLASSES:
        bpy.utils.register_class(cls)
    bpy.types.Scene.dresser = PointerProperty(type=DresserSettings)


def unregister():
    del bpy.types.Scene.dresser
    for cls in reversed(CLASSES):
        bpy.utils.unregister_class(cls)
