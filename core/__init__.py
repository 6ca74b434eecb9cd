"""The bpy-free numeric core: every algorithm, on numpy arrays, in millimetres.

Nothing in this package imports ``bpy``, ``mathutils`` or ``facerecon_addon``; the same
functions serve the Blender operators, the batch scripts and the tests.
"""
