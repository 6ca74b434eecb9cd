"""Everything that touches bpy: the mesh <-> numpy bridge, operators, properties, panels.

``bridge.py`` turns mesh and image data into arrays and back; ``scene.py`` creates and replaces the
objects, meshes and modifiers; the ``ops_*`` modules read inputs, call core, write results through
those two and report.

Imports are lazy on purpose: the feature modules are imported by ``register()``, and at module level
they import only ``bpy`` and the plain-Python / numpy-only core modules their properties read their
defaults from (``core.face.synthetic``, ``core.face.crop``, ``core.face.frame``,
``core.deformation.options``, ``core.registration.trim``). Everything that pulls in scipy or OpenCV
(alignment, ICP, CPD, recognition, the photo pipeline) is imported inside ``execute()`` / ``modal()``,
so enabling the extension and starting Blender stay fast and a missing wheel shows up as an error
of the one operator that needs it, not as an extension that fails to load.

Each feature module exposes a ``classes`` tuple (registered in order) and may define
``register_properties()`` / ``unregister_properties()`` for the scene properties it owns.
The order of ``_MODULE_NAMES`` is the registration order: the main panel comes before the
feature sub-panels that hang under it.

``register()`` ends by starting the kernels' warm-up child (``warm_up.py``: fills their on-disk
cache so the first Match / Identify does not compile them); ``unregister()`` ends it first.
"""

import importlib

_MODULE_NAMES = (
    "panel",
    "ops_synthetic",
    "ops_match",
    "ops_photo",
    "ops_identify",
    "ops_deformation",
    "ops_align",
)

_modules = []


def register():
    import bpy

    _modules.clear()
    for name in _MODULE_NAMES:
        module = importlib.import_module(f".{name}", __package__)
        _modules.append(module)
        for cls in getattr(module, "classes", ()):
            bpy.utils.register_class(cls)
        hook = getattr(module, "register_properties", None)
        if hook is not None:
            hook()
    from . import warm_up

    warm_up.start()


def unregister():
    import bpy

    from . import warm_up

    warm_up.stop()

    for module in reversed(_modules):
        hook = getattr(module, "unregister_properties", None)
        if hook is not None:
            hook()
        for cls in reversed(getattr(module, "classes", ())):
            bpy.utils.unregister_class(cls)
    _modules.clear()
