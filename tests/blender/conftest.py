"""Blender tests run on the extension as a user gets it: built into a zip and installed.

``BLENDER_USER_RESOURCES`` points at a temporary folder *before* ``bpy`` is imported, so
installing, enabling and uninstalling never touch the developer's own Blender configuration.

The zip is built from the working tree with Blender's own ``blender_ext.py build`` for this
machine's platform and the Blender line of this Python (3.11: Blender 4.2 - 5.0, 3.13: 5.1+), with
the line's real bundled wheels (scipy, opencv-python-headless):
``pip download --only-binary=:all:`` fetches them into ``wheels/`` the first time
(the same cache ``make extension`` uses) and later sessions reuse them, so build + install
take about 4 s. Installing unpacks the wheels into the extension's private site-packages as on
a user's machine. In this venv the same pinned scipy/cv2 are importable anyway, so a test checks
the unpacked wheel folders rather than which copy Python imports.

``empty_scene`` uses ``wm.read_homefile(use_empty=True, use_factory_startup=True)``: it gives
a factory empty scene but keeps the preferences, so the extension stays enabled.
``wm.read_factory_settings`` would reset the preferences and disable it.
"""

import atexit
import os
import shutil
import sys
import tempfile

_USER_RESOURCES = tempfile.mkdtemp(prefix="facerecon-blender-user-")
os.environ["BLENDER_USER_RESOURCES"] = _USER_RESOURCES
atexit.register(shutil.rmtree, _USER_RESOURCES, ignore_errors=True)

import bpy  # noqa: E402  (must come after BLENDER_USER_RESOURCES is set)
import pytest  # noqa: E402

from helpers import PACKAGE, build_extension, install_extension  # noqa: E402


@pytest.fixture(scope="session")
def extension_zip(tmp_path_factory):
    """The extension zip for this platform, built from the working tree."""
    return build_extension.build_single_platform(
        build_extension.host_platform(), tmp_path_factory.mktemp("dist")
    )


@pytest.fixture(scope="session")
def installed(extension_zip):
    """Installs the zip once per session."""
    install_extension(extension_zip)


@pytest.fixture
def fr(installed):
    """The installed package ``bl_ext.user_default.facerecon`` (the copy Blender loaded)."""
    return sys.modules[PACKAGE]


@pytest.fixture
def bridge(fr):
    import importlib

    return importlib.import_module(f"{PACKAGE}.facerecon_addon.bridge")


@pytest.fixture
def empty_scene(fr):
    """A fresh, empty factory scene; the extension stays installed and enabled."""
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    assert PACKAGE in bpy.context.preferences.addons
    assert len(bpy.data.objects) == 0
    return bpy.context.scene
