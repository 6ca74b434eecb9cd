"""Mesh files through Blender's importers/exporters keep file coordinates, on the installed extension."""

import importlib

import bpy
import numpy as np
import pytest

from helpers import PACKAGE, grid_mesh, scene_state


@pytest.fixture
def mesh_io(fr):
    return importlib.import_module(f"{PACKAGE}.facerecon_addon.mesh_io")


def _asymmetric_mesh():
    """A mesh whose x, y and z ranges differ, so any axis swap or flip would show."""
    v, f = grid_mesh(10, seed=3)
    v = v * np.array([1.0, 2.0, 0.5]) + np.array([100.0, -40.0, 7.25])
    return v.astype(np.float32).astype(np.float64), f


@pytest.mark.parametrize("ext, atol", [(".ply", 0.0), (".stl", 0.0), (".obj", 1e-6)])
def test_save_then_load_keeps_coordinates(empty_scene, mesh_io, tmp_path, ext, atol):
    v, f = _asymmetric_mesh()
    keep = bpy.data.objects.new("keep", None)
    empty_scene.collection.objects.link(keep)
    keep.select_set(True)
    before = scene_state()
    path = tmp_path / f"face{ext}"
    mesh_io.save_mesh(path, v, f)
    rv, rf = mesh_io.load_mesh(path)
    assert scene_state() == before and keep.select_get()
    assert len(rf) == len(f)
    if ext == ".stl":  # STL has no shared vertices: compare triangle corners
        np.testing.assert_array_equal(np.sort(rv[rf].reshape(-1, 3), axis=0), np.sort(v[f].reshape(-1, 3), axis=0))
    else:
        np.testing.assert_allclose(rv, v, rtol=0, atol=atol)
        np.testing.assert_array_equal(np.sort(rf, axis=1), np.sort(f, axis=1))


def test_hand_written_obj_keeps_its_axes_and_triangulates_quads(empty_scene, mesh_io, tmp_path):
    path = tmp_path / "quad.obj"
    path.write_text("v 1 2 3\nv 11 2 3\nv 11 22 3\nv 1 22 3\nv 6 12 40\nf 1 2 3 4\nf 1 2 5\n")
    v, f = mesh_io.load_mesh(path)
    np.testing.assert_array_equal(v, [[1, 2, 3], [11, 2, 3], [11, 22, 3], [1, 22, 3], [6, 12, 40]])
    assert len(f) == 3 and set(f.ravel()) == set(range(5))


def test_ply_keeps_point_attributes(empty_scene, mesh_io, tmp_path):
    v, f = _asymmetric_mesh()
    dist = np.linspace(0.0, 5.0, len(v)).astype(np.float32)
    path = tmp_path / "scored.ply"
    mesh_io.save_mesh(path, v, f, point_attributes={"fr_distance": dist})
    assert b"property float fr_distance" in path.read_bytes()[:1000]
    bpy.ops.wm.ply_import(filepath=str(path))
    obj = bpy.context.selected_objects[0]
    got = np.empty(len(v), np.float32)
    obj.data.attributes["fr_distance"].data.foreach_get("value", got)
    np.testing.assert_array_equal(got, dist)


def test_bad_files_raise_clear_errors(empty_scene, mesh_io, tmp_path):
    before = scene_state()
    with pytest.raises(OSError):
        mesh_io.load_mesh(tmp_path / "missing.ply")
    with pytest.raises(ValueError, match="unsupported"):
        mesh_io.load_mesh(tmp_path / "scan.xyz")
    points = tmp_path / "points.ply"
    points.write_text("ply\nformat ascii 1.0\nelement vertex 3\nproperty float x\nproperty float y\n"
                      "property float z\nend_header\n0 0 0\n1 0 0\n0 1 0\n")
    with pytest.raises(ValueError, match="no faces"):
        mesh_io.load_mesh(points)
    garbage = tmp_path / "garbage.stl"
    garbage.write_bytes(b"\x00\x01garbage")
    with pytest.raises(ValueError):
        mesh_io.load_mesh(garbage)
    with pytest.raises(ValueError):
        mesh_io.save_mesh(tmp_path / "bad.ply", np.zeros((3, 3)), [[0, 1, 3]])
    with pytest.raises(OSError):
        mesh_io.save_mesh(tmp_path / "no" / "dir.ply", *_asymmetric_mesh())
    assert scene_state() == before
