"""Shared by the Blender tests: the installed package name, test meshes, a scene snapshot, install/uninstall.

Imported by conftest.py after it has pointed BLENDER_USER_RESOURCES at a sandbox (this module imports bpy).
"""

import sys
from pathlib import Path

import bpy
import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "scripts"))
import build_extension  # noqa: E402

EXTENSION_ID = build_extension.read_manifest()["id"]
REPO = "user_default"
PACKAGE = f"bl_ext.{REPO}.{EXTENSION_ID}"


def modules(*paths):
    """Modules by their path below the package, keyed by their last name: ``core.*`` from the installed
    extension (the copy Blender runs), ``evaluation.*`` (not shipped) from the repository's ``facerecon``."""
    import importlib

    return {p.rpartition(".")[2]: importlib.import_module(f"{'facerecon' if p.startswith('evaluation.') else PACKAGE}.{p}")
            for p in paths}


def grid_mesh(n=12, seed=0):
    """A bumpy triangulated grid whose coordinates are exact in float32."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.arange(n, dtype=float), np.arange(n, dtype=float))
    z = rng.normal(0.0, 3.0, x.shape)
    v = np.column_stack([x.ravel() * 2.5 - 10, y.ravel() * 2.5 - 10, z.ravel()])
    v = v.astype(np.float32).astype(np.float64)
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()
    f = np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    return v, f


def select(*objects):
    """Select exactly ``objects``, the last one active (the operators' "reference last" order)."""
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    for o in objects:
        o.select_set(True)
    bpy.context.view_layer.objects.active = objects[-1]


def scene_state():
    """What a failed bridge call must not change: datablocks, links and attribute names."""
    return (
        sorted(o.name for o in bpy.data.objects),
        sorted((m.name, tuple(sorted(a.name for a in m.attributes))) for m in bpy.data.meshes),
        sorted(c.name for c in bpy.data.collections),
        sorted(p.name for p in bpy.data.pointclouds),
        sorted(o.name for o in bpy.context.scene.objects),
    )


def install_extension(zip_path: Path):
    """Install ``zip_path`` into the sandboxed user repository, enabled; the package module."""
    result = bpy.ops.extensions.package_install_files(
        filepath=str(zip_path), repo=REPO, enable_on_install=True
    )
    assert result == {"FINISHED"}, result
    assert PACKAGE in bpy.context.preferences.addons, "extension installed but not enabled"
    return sys.modules[PACKAGE]


def uninstall_extension():
    repo = next(r for r in bpy.context.preferences.extensions.repos if r.module == REPO)
    result = bpy.ops.extensions.package_uninstall(repo_directory=repo.directory, pkg_id=EXTENSION_ID)
    assert result == {"FINISHED"}, result


# ---- stand-ins for the UI objects a modal operator touches (background mode never runs modal())

class StandInWindowManager:
    def __init__(self):
        self.progress = []
        self.ended = False
        self.timers, self.handlers = [], []  # the live timers, the operators given modal handlers

    def progress_begin(self, a, b):
        pass

    def progress_update(self, value):
        self.progress.append(value)

    def progress_end(self):
        self.ended = True

    def event_timer_add(self, step, window=None):
        self.timers.append(object())
        return self.timers[-1]

    def event_timer_remove(self, timer):
        self.timers.remove(timer)

    def modal_handler_add(self, op):
        self.handlers.append(op)


class StandInWorkspace:
    def __init__(self):
        self.status = []

    def status_text_set(self, text):
        self.status.append(text)


class StandInWindow:
    def __init__(self):
        self.cursors = []  # the modal cursors set and not restored

    def cursor_modal_set(self, cursor):
        self.cursors.append(cursor)

    def cursor_modal_restore(self):
        self.cursors.pop()


class StandInContext:
    def __init__(self):
        self.window = StandInWindow()
        self.window_manager = StandInWindowManager()
        self.workspace = StandInWorkspace()


class StandInEvent:
    def __init__(self, kind):
        self.type = kind
