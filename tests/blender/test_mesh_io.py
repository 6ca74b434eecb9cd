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
        mesh_io.load_mesh(tmp_path / "scan.abc")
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


def _grid_points(n=40, step=1.5):
    """A range-scanner-like cloud: one point per pixel of an n x n grid, a bump for depth, shuffled."""
    x, y = np.meshgrid(np.arange(n) * step, np.arange(n) * step)
    z = 30.0 * np.exp(-((x - 30) ** 2 + (y - 30) ** 2) / 400.0)
    points = np.c_[x.ravel(), y.ravel(), z.ravel()]
    return points[np.random.default_rng(0).permutation(len(points))]


@pytest.mark.parametrize("ext", [".xyz", ".ply"])
def test_a_point_cloud_on_a_scanner_grid_is_read_as_a_range_image(empty_scene, mesh_io, tmp_path, ext):
    points = _grid_points()
    path = tmp_path / f"scan{ext}"
    if ext == ".ply":  # vertex-only PLY, as scanners export
        header = f"ply\nformat ascii 1.0\nelement vertex {len(points)}\nproperty float x\nproperty float y\n" \
                 "property float z\nend_header\n"
        path.write_text(header + "\n".join(f"{x:.4f} {y:.4f} {z:.4f}" for x, y, z in points) + "\n")
    else:
        path.write_text("\n".join(f"{x:.4f}, {y:.4f}, {z:.4f}" for x, y, z in points) + "\n")
    before = scene_state()
    scan = mesh_io.load_scan(path)
    assert scan.kind == "range image"
    np.testing.assert_allclose(scan.vertices, points, atol=1e-3)
    assert len(scan.faces) == pytest.approx(2 * 39 * 39, rel=0.02)  # two triangles per grid cell
    assert scene_state() == before


def test_a_vertex_only_mesh_object_on_a_scanner_grid_is_triangulated_when_read(empty_scene, bridge):
    points = _grid_points()
    data = bpy.data.meshes.new("cloud")
    data.from_pydata(points.tolist(), [], [])
    obj = bpy.data.objects.new("cloud", data)
    empty_scene.collection.objects.link(obj)
    v, f = bridge.read_mesh(obj)
    assert len(f) == pytest.approx(2 * 39 * 39, rel=0.02) and len(data.polygons) == 0  # the object is untouched


@pytest.mark.parametrize("os_name", ["posix", "nt"])
def test_importer_output_is_silenced_on_every_platform(mesh_io, capfd, monkeypatch, os_name):
    """What the C++ importers write to fd 1 is hidden, then fd 1 works again. With ``os.name`` =
    "nt" the Windows branch runs against a stand-in ``ucrtbase`` (recording its fflush calls):
    ``ctypes.CDLL(None)``, a TypeError on Windows, is never called there."""
    import ctypes
    import os
    from types import SimpleNamespace

    real_cdll, flushed = ctypes.CDLL, []

    def cdll(name, *args, **kwargs):
        if os_name == "posix":
            return real_cdll(name, *args, **kwargs)
        if name is None:
            raise TypeError("CDLL(None) is not supported on Windows")
        assert name == "ucrtbase"
        return SimpleNamespace(fflush=lambda stream: flushed.append(stream))

    monkeypatch.setattr(ctypes, "CDLL", cdll)
    monkeypatch.setattr(mesh_io.os, "name", os_name)
    capfd.readouterr()
    with mesh_io._quiet_stdout():
        os.write(1, b"importer timing line\n")
    monkeypatch.undo()
    os.write(1, b"after\n")
    assert capfd.readouterr().out == "after\n"
    assert flushed == ([None, None] if os_name == "nt" else [])


def test_without_a_c_runtime_the_output_is_still_silenced(mesh_io, capfd, monkeypatch):
    import ctypes
    import os

    def missing(name, *args, **kwargs):
        raise OSError(f"{name}: cannot open shared object file")

    monkeypatch.setattr(ctypes, "CDLL", missing)
    capfd.readouterr()
    with mesh_io._quiet_stdout():
        os.write(1, b"importer timing line\n")
    os.write(1, b"after\n")
    assert capfd.readouterr().out == "after\n"


def test_silencing_without_a_usable_stdout_still_runs_the_block(mesh_io, monkeypatch):
    """A process whose fd 1 cannot be duplicated (a GUI without console) runs the import unsilenced."""
    def no_dup(fd):
        raise OSError(9, "Bad file descriptor")

    monkeypatch.setattr(mesh_io.os, "dup", no_dup)
    ran = []
    with mesh_io._quiet_stdout():
        ran.append(True)
    assert ran == [True]


def _patched(path, offset, data):
    blob = bytearray(path.read_bytes())
    blob[offset:offset + len(data)] = data
    path.write_bytes(bytes(blob))


@pytest.mark.parametrize("ext", [".ply", ".obj", ".stl"])
def test_a_nan_coordinate_in_the_file_is_refused_not_read_as_zero(empty_scene, mesh_io, tmp_path, ext):
    v, f = _asymmetric_mesh()
    path = tmp_path / f"face{ext}"
    mesh_io.save_mesh(path, v, f)
    if ext == ".obj":
        path.write_text(path.read_text().replace("\nv ", "\nv nan 0 0 #", 1))
    else:
        start = path.read_bytes().index(b"end_header\n") + 11 if ext == ".ply" else 84 + 12
        _patched(path, start, np.array([np.nan, np.inf], "<f4").tobytes())
    before = scene_state()
    with pytest.raises(ValueError, match=r"face\S* (1|2) vertex coordinate value\(s\) in the file are NaN or infinite"):
        mesh_io.load_mesh(path)
    assert scene_state() == before


def test_binary_ply_faces_out_of_range_are_refused_not_dropped(empty_scene, mesh_io, tmp_path):
    v, f = _asymmetric_mesh()
    path = tmp_path / "face.ply"
    mesh_io.save_mesh(path, v, f)
    start = path.read_bytes().index(b"end_header\n") + 11 + 12 * len(v)
    _patched(path, start + 1 + 4, np.uint32(len(v) + 3).tobytes())  # first face, second corner
    with pytest.raises(ValueError, match=r"1 face\(s\) in the file index vertices outside"):
        mesh_io.load_mesh(path)
