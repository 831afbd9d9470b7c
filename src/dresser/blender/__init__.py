"""The Blender add-on: ``register()`` / ``unregister()`` add the operators ``dresser.hair_retarget`` and
``dresser.garment_transfer`` and the sidebar panel (View3D > Sidebar > Dresser).

It is a room above the library, like the command line: :mod:`.convert` reads Blender objects into dresser's model (in
the source's frame, evaluated where the artist sees modifiers), :mod:`.run` runs the same steps as the command line
(:mod:`dresser.jobs`) and makes the result objects, :mod:`.operators` is the Blender side (bpy). Nothing outside
this package imports bpy, and importing this package does not either: ``register()`` does.

``dresser blender-addon -o dresser.zip`` builds an installable Blender extension (see :mod:`.extension`).
"""

from __future__ import annotations


def register():
    from . import operators

    operators.register()


def unregister():
    from . import operators

    operators.unregister()
