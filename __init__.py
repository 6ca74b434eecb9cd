"""FaceRecon: a Blender extension for 3D face analysis.

This file is the extension entry point. It stays import-light so the package can be
imported outside Blender (tests, scripts load ``core`` through it); everything that
touches ``bpy`` lives in ``facerecon_addon`` and is imported only by ``register()``.
"""


def register():
    from . import facerecon_addon

    facerecon_addon.register()


def unregister():
    from . import facerecon_addon

    facerecon_addon.unregister()
