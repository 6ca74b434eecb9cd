"""Mesh files (.ply, .obj, .stl) through Blender's own importers and exporters; point clouds in.

Coordinates are kept exactly as in the file: every call passes ``forward_axis='Y',
up_axis='Z'`` (the identity; the OBJ importer's default would turn Y-up into Z-up) and
``global_scale=1``, so a scan in millimetres stays in millimetres. Binary PLY and STL store
float32 and round-trip exactly; OBJ is text with 6 decimals (1e-6 mm).

The temporary objects, meshes and materials an import or export creates are removed again
and the selection is restored, so these functions leave the scene as they found it.
"""

from __future__ import annotations

import contextlib
import os
from dataclasses import dataclass
from pathlib import Path

import bpy
import numpy as np

from ..core.geometry.point_text import FORMATS as POINT_FORMATS  # text point clouds, read only
from ..core.geometry.mesh_file_check import check_mesh_file
from . import bridge

FORMATS = (".ply", ".obj", ".stl")
INPUT_FORMATS = FORMATS + POINT_FORMATS
ATTRIBUTE_FORMATS = (".ply",)  # formats that keep point attributes; OBJ and STL hold geometry only
_NO_CONVERSION = dict(forward_axis="Y", up_axis="Z", global_scale=1.0)


def _format(path: Path) -> str:
    ext = path.suffix.lower()
    if ext not in FORMATS:
        raise ValueError(f"{path.name}: unsupported mesh format '{ext or '(none)'}'; use {', '.join(FORMATS)}")
    return ext


def _c_flush():
    """The C runtime's ``fflush(NULL)``, or a no-op where it cannot be found.

    POSIX: the process's own libc (``CDLL(None)``). Windows has no such handle (``CDLL(None)``
    raises TypeError there): Blender and Python use the universal CRT, ``ucrtbase``.
    """
    import ctypes

    try:
        fflush = ctypes.CDLL("ucrtbase" if os.name == "nt" else None).fflush
    except (OSError, AttributeError, TypeError):
        return lambda: None
    fflush.argtypes = [ctypes.c_void_p]
    return lambda: fflush(None)


@contextlib.contextmanager
def _quiet_stdout():
    """Silence the timing lines Blender's C++ importers print to the process's stdout (fd 1).

    Where fd 1 cannot be duplicated (a GUI process without a console) nothing is silenced.
    """
    import sys

    flush = _c_flush()
    try:
        sys.stdout.flush()
    except (AttributeError, OSError, ValueError):
        pass
    flush()
    try:
        saved = os.dup(1)
    except OSError:
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
        yield
    finally:
        flush()
        os.dup2(saved, 1)
        os.close(saved)


@contextlib.contextmanager
def _scene_kept():
    """Remove every object/mesh/material created inside the block and restore the selection."""
    view_layer = bpy.context.view_layer
    active = view_layer.objects.active
    visible = [o.name for o in view_layer.objects]
    selected = {o.name for o in view_layer.objects if o.select_get()}
    before = {kind: set(getattr(bpy.data, kind)) for kind in ("objects", "meshes", "materials")}
    try:
        yield
    finally:
        for kind in ("objects", "meshes", "materials"):
            collection = getattr(bpy.data, kind)
            for block in [b for b in collection if b not in before[kind]]:
                collection.remove(block)
        for name in visible:
            bpy.data.objects[name].select_set(name in selected)
        view_layer.objects.active = active


def _run(operator, path: Path, **kwargs) -> None:
    try:
        with _quiet_stdout():
            result = operator(filepath=str(path), **_NO_CONVERSION, **kwargs)
    except RuntimeError as exc:
        raise ValueError(f"{path.name}: Blender could not process the file ({str(exc).strip()})") from None
    if "FINISHED" not in result:
        raise ValueError(f"{path.name}: Blender could not process the file")


def load_mesh(path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (N, 3) float64 and triangles (M, 3) int64 of a face file, file coordinates.

    Meshes (.ply/.obj/.stl): quads and n-gons are triangulated; several objects in one file (OBJ
    groups) are merged. Point clouds (a vertex-only PLY, or a text file of ``POINT_FORMATS``) are
    triangulated as range images when their points lie on a scanner's grid (``core.geometry.range_image``);
    :func:`load_scan` also says which it was. OSError when the file cannot be read, ValueError when it
    holds no triangle mesh and no range image, or numbers the importer would change
    (``core.geometry.mesh_file_check``: non-finite coordinates, PLY faces out of range).
    """
    scan = load_scan(path)
    return scan.vertices, scan.faces


@dataclass(frozen=True)
class Scan:
    """A face file's ``vertices`` and ``faces`` and how the faces came: ``kind`` is "mesh" (the file's
    own) or "range image" (joined here from a point cloud on a scanner grid)."""

    vertices: np.ndarray
    faces: np.ndarray
    kind: str


def load_scan(path) -> Scan:
    """:func:`load_mesh` with the kind of input (see :class:`Scan`)."""
    path = Path(path)
    ext = path.suffix.lower()
    if ext not in POINT_FORMATS:
        _format(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    with open(path, "rb"):
        pass  # raises PermissionError etc. with the reason
    if ext in POINT_FORMATS:
        from ..core.geometry.point_text import read_point_text

        return _range_scan(path, read_point_text(path))
    check_mesh_file(path)  # what the importers would silently change (NaN -> 0, dropped faces)
    importer = {".ply": bpy.ops.wm.ply_import, ".obj": bpy.ops.wm.obj_import, ".stl": bpy.ops.wm.stl_import}[ext]
    with _scene_kept():
        before = set(bpy.data.objects)
        _run(importer, path)
        meshes = [o for o in bpy.data.objects if o not in before and o.type == "MESH"]
        if not meshes:
            raise ValueError(f"{path.name}: the file holds no mesh")
        if not any(len(o.data.polygons) for o in meshes):  # a vertex-only PLY: a scanner's point cloud
            points = np.concatenate([bridge.read_positions(o, evaluated=False) for o in sorted(meshes, key=lambda o: o.name)])
            return _range_scan(path, points)
        parts, offset = [], 0
        for obj in sorted(meshes, key=lambda o: o.name):
            try:
                v, f = bridge.read_mesh(obj, evaluated=False)
            except ValueError as exc:
                raise ValueError(f"{path.name}: {exc}") from None
            parts.append((v, f + offset))
            offset += len(v)
    vertices = np.concatenate([p[0] for p in parts])
    faces = np.concatenate([p[1] for p in parts])
    return Scan(vertices, faces, "mesh")


def _range_scan(path: Path, points: np.ndarray) -> Scan:
    from ..core.geometry.range_image import range_image_triangles

    try:
        return Scan(points, range_image_triangles(points), "range image")
    except ValueError as exc:
        raise ValueError(f"{path.name}: {len(points)} points and no faces, not joined into a range image ({exc})") from None


def save_mesh(path, vertices, faces, point_attributes=None) -> None:
    """Write triangle mesh (V, F) to .ply/.obj/.stl with the coordinates as given.

    ``point_attributes`` maps names to per-vertex arrays ((N,) float/int/bool or (N, 3));
    PLY stores them as vertex properties (a (N, 3) array as ``name_x/_y/_z``); OBJ and STL
    cannot hold them and write the geometry only (see ``ATTRIBUTE_FORMATS``).
    """
    from ..core.geometry.mesh import validate_mesh

    path = Path(path)
    ext = _format(path)
    v, f = validate_mesh(vertices, faces, name=path.name)
    attributes = dict(point_attributes or {})
    for name, values in attributes.items():
        if len(np.asarray(values)) != len(v):
            raise ValueError(f"{path.name}: attribute '{name}' has {len(values)} values for {len(v)} vertices")
    if not path.parent.is_dir():
        raise FileNotFoundError(f"{path.parent}: no such folder")
    scene = bpy.context.scene
    with _scene_kept():
        obj = bridge.new_mesh_object(path.stem, v, f, collection=scene.collection)
        if ext in ATTRIBUTE_FORMATS:
            for name, values in attributes.items():
                bridge.write_attribute(obj, name, values)
        for o in bpy.context.view_layer.objects:
            o.select_set(False)
        obj.select_set(True)
        common = dict(export_selected_objects=True, apply_modifiers=False)
        if ext == ".ply":
            _run(bpy.ops.wm.ply_export, path, **common, export_uv=False, export_normals=False,
                 export_colors="NONE", export_attributes=True, ascii_format=False)
        elif ext == ".obj":
            _run(bpy.ops.wm.obj_export, path, **common, export_uv=False, export_normals=False,
                 export_materials=False)
        else:
            _run(bpy.ops.wm.stl_export, path, **common, ascii_format=False)
