# Modules that import bpy at module level and hold no doctests: the doctest collection skips them (tests/test_blender.py
# runs them inside Blender, in child processes).
collect_ignore = ["src/dresser/blender/operators.py", "tests/blender_scene.py"]
