"""The objects, meshes, modifiers and images the operators create or replace, beside ``bridge.py``
(mesh data <-> arrays). With these two modules an operator only reads its inputs, calls core,
writes the results and reports.

Everything here builds on ``bpy`` datablocks; positions and matrices come in as numpy arrays.
"""

from __future__ import annotations

import bpy
import numpy as np

from . import bridge


def _matrix(m):
    from mathutils import Matrix

    return Matrix(np.asarray(m, dtype=np.float64).tolist())


def edge_mesh(name: str, vertices, edges=(), polygons=()):
    """A new mesh datablock of loose ``edges`` and ``polygons`` (index lists) on ``vertices`` (N, 3):
    the wire and quad helpers (profile, symmetry plane, crop cylinder)."""
    mesh = bpy.data.meshes.new(name)
    mesh.from_pydata(np.asarray(vertices, dtype=np.float64).tolist(), list(edges), list(polygons))
    return mesh


def polyline_mesh(name: str, points, closed: bool = False):
    """A new mesh datablock: ``points`` joined in order by edges (and the last to the first if ``closed``)."""
    n = len(points)
    edges = [(i, i + 1) for i in range(n - 1)] + ([(n - 1, 0)] if closed else [])
    return edge_mesh(name, points, edges)


def place_under(obj, parent, local_matrix) -> None:
    """Parent ``obj`` to ``parent`` (None: no parent) with ``local_matrix`` (4, 4) as its transform in
    the parent's space (no parent-inverse correction)."""
    from mathutils import Matrix

    obj.parent = parent
    obj.matrix_parent_inverse = Matrix.Identity(4)
    obj.matrix_basis = _matrix(local_matrix)


def premultiply(obj, matrix) -> None:
    """Apply the (4, 4) ``matrix`` after ``obj``'s own transform (its parent space moved by ``matrix``)."""
    obj.matrix_basis = _matrix(matrix) @ obj.matrix_basis


def new_child(name: str, data, parent, local_matrix, collection, **properties):
    """A new viewport helper object (``data`` None: an empty) in ``collection``, under ``parent`` at
    ``local_matrix``, with the custom ``properties``; hidden in renders."""
    obj = bpy.data.objects.new(name, data)
    collection.objects.link(obj)
    place_under(obj, parent, local_matrix)
    for key, value in properties.items():
        obj[key] = value
    obj.hide_render = True
    return obj


def replace_data(obj, data, keep_name: bool = False) -> None:
    """Give ``obj`` the datablock ``data`` and delete its old one when nothing else uses it;
    ``keep_name``: ``data`` takes the old datablock's name."""
    old = obj.data
    obj.data = data
    if keep_name and old is not None:
        data.name = old.name
    bridge.remove_unused_data(old)


def take_data(target, source) -> None:
    """Move ``source``'s datablock into ``target`` (which keeps its name, place and selection) and
    delete ``source`` and ``target``'s old datablock."""
    old = target.data
    target.data = source.data
    bpy.data.objects.remove(source)
    bridge.remove_unused_data(old)


def apply_decimate(obj, target_vertices: int) -> None:
    """Apply Blender's Decimate modifier (collapse) so ``obj``'s mesh has about ``target_vertices``
    (nothing when it has no more already)."""
    count = len(obj.data.vertices)
    if count <= target_vertices:
        return
    mod = obj.modifiers.new("FaceRecon Decimate", "DECIMATE")
    mod.decimate_type = "COLLAPSE"
    mod.ratio = target_vertices / count
    depsgraph = bpy.context.evaluated_depsgraph_get()
    mesh = bpy.data.meshes.new_from_object(obj.evaluated_get(depsgraph))
    obj.modifiers.remove(mod)
    replace_data(obj, mesh, keep_name=True)
