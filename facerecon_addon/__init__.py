"""Everything that touches bpy: the mesh <-> numpy bridge, operators, properties, panels.

Each feature module exposes a ``classes`` tuple (registered in order) and may define
``register_properties()`` / ``unregister_properties()`` for the scene properties it owns.
The order of ``_MODULE_NAMES`` is the registration order: the main panel comes before the
feature sub-panels that hang under it.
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


def unregister():
    import bpy

    for module in reversed(_modules):
        hook = getattr(module, "unregister_properties", None)
        if hook is not None:
            hook()
        for cls in reversed(getattr(module, "classes", ())):
            bpy.utils.unregister_class(cls)
    _modules.clear()
