"""Align Face and Crop Face in real Blender: a posed raw scan comes out in the canonical frame with
its landmarks, the crop is the paper's cylinder, and bad input leaves the scene as it was."""

import bpy
import numpy as np
import pytest

from helpers import modules, scene_state


@pytest.fixture
def core(fr):
    return modules("core.geometry.rigid", "core.face.synthetic", "evaluation.scanner", "core.face.crop")


@pytest.fixture
def scan(empty_scene, bridge, core):
    """A raw head scan (neck, shoulders, hair, ears) in a random pose, as object "Scan"."""
    face = core["synthetic"].synthetic_face(n_vertices=5000)
    rng = np.random.default_rng(11)
    pose = (core["rigid"].euler_xyz(15.0, -30.0, 10.0), np.array([40.0, -20.0, 60.0]))
    raw = core["scanner"].raw_head_scan(face.vertices, face.faces, rng, pose=pose, spacing=2.5, noise=0.2)
    obj = bridge.new_mesh_object("Scan", raw.vertices, raw.faces)
    # an object transform of its own: the alignment works on world space
    bridge.set_world_matrix(obj, core["rigid"].to_matrix4(core["rigid"].euler_xyz(0, 0, 30), [5.0, 0, 0]))
    world_tip = raw.nose_tip @ core["rigid"].euler_xyz(0, 0, 30).T + [5.0, 0, 0]
    world_normal = core["rigid"].euler_xyz(0, 0, 30) @ raw.symmetry_normal
    for o in bpy.context.view_layer.objects:
        o.select_set(False)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    return obj, world_tip, world_normal


def _mesh_positions(obj):
    n = len(obj.data.vertices)
    out = np.empty(n * 3, np.float32)
    obj.data.attributes["position"].data.foreach_get("vector", out)
    return out.reshape(n, 3).astype(np.float64)


def test_align_sets_the_matrix_and_adds_landmarks(scan, bridge):
    obj, world_tip, world_normal = scan
    before = _mesh_positions(obj)
    old_world = bridge.world_matrix(obj)
    assert bpy.ops.facerecon.align_face() == {"FINISHED"}
    np.testing.assert_array_equal(_mesh_positions(obj), before)  # mesh data untouched
    new_world = bridge.world_matrix(obj)
    # the true nose tip now sits at the world origin, the true +x (subject's left) along world +x
    tip_local = np.linalg.inv(old_world) @ np.r_[world_tip, 1.0]
    assert np.linalg.norm((new_world @ tip_local)[:3]) < 3.0
    turn = new_world[:3, :3] @ np.linalg.inv(old_world[:3, :3])
    assert turn[0] @ world_normal > np.cos(np.radians(2.0))  # canonical +x is the true normal
    children = {c.get("fr_role"): c for c in obj.children}
    assert set(children) == {"nose_tip", "nose_base", "symmetry_plane", "central_profile"}
    assert children["nose_tip"].name == "Scan nose tip" and children["nose_tip"].type == "EMPTY"
    assert np.linalg.norm(np.array(children["nose_tip"].matrix_world.translation)) < 1e-3
    base = np.array(children["nose_base"].matrix_world.translation)
    assert base[1] > 20.0  # +y toward the forehead
    coll = bpy.data.collections["FaceRecon"]
    assert all(c.name in coll.objects for c in obj.children)
    plane = children["symmetry_plane"]
    plane_world = np.array([plane.matrix_world @ v.co for v in plane.data.vertices])
    np.testing.assert_allclose(plane_world[:, 0], 0.0, atol=1e-3)  # the plane x = 0 of the canonical frame
    profile = children["central_profile"]
    assert len(profile.data.edges) == len(profile.data.vertices) - 1 > 100
    stored = np.array(list(obj["fr_canonical_matrix"])).reshape(4, 4)
    np.testing.assert_allclose(stored, new_world, atol=1e-5)
    settings = bpy.context.scene.facerecon_align
    assert settings.last_object == "Scan" and 0 < settings.last_residual < 1.5 and not settings.last_high
    # aligning again replaces the helpers instead of piling them up
    assert bpy.ops.facerecon.align_face() == {"FINISHED"}
    assert len(obj.children) == 4


def test_apply_to_mesh_writes_canonical_coordinates(scan, bridge):
    obj, world_tip, _ = scan
    settings = bpy.context.scene.facerecon_align
    settings.apply_to_mesh = True
    settings.add_plane = settings.add_profile = False
    assert bpy.ops.facerecon.align_face() == {"FINISHED"}
    np.testing.assert_allclose(bridge.world_matrix(obj), np.eye(4), atol=1e-9)
    v = _mesh_positions(obj)
    assert np.linalg.norm(v, axis=1).min() < 2.0  # a vertex at the nose tip, now the origin
    tip = {c.get("fr_role"): c for c in obj.children}["nose_tip"]
    assert np.linalg.norm(np.array(tip.matrix_world.translation)) < 1e-3
    assert {c.get("fr_role") for c in obj.children} == {"nose_tip", "nose_base"}


def test_crop_makes_a_face_object_over_the_source(scan, bridge, core):
    obj, _, _ = scan
    assert bpy.ops.facerecon.align_face() == {"FINISHED"}
    source_count = len(obj.data.vertices)
    assert bpy.ops.facerecon.crop_face() == {"FINISHED"}
    face = bpy.data.objects["Scan_face"]
    assert len(obj.data.vertices) == source_count  # the source is kept
    v = _mesh_positions(face)
    assert core["crop"].inside_ellipse(v).all()
    assert 1000 < len(v) < source_count
    np.testing.assert_allclose(bridge.world_matrix(face), np.eye(4), atol=1e-5)  # source aligned: canonical = world
    assert face.name in bpy.data.collections["FaceRecon"].objects


def test_crop_decimates_with_the_modifier_and_can_work_in_place(scan, bridge):
    obj, _, _ = scan
    settings = bpy.context.scene.facerecon_align
    settings.decimate, settings.target_vertices = True, 800
    assert bpy.ops.facerecon.crop_face() == {"FINISHED"}  # not aligned yet: aligns on the fly
    face = bpy.data.objects["Scan_face"]
    assert abs(len(face.data.vertices) - 800) < 0.15 * 800
    assert not face.modifiers  # the Decimate modifier was applied
    settings.decimate, settings.in_place = False, True
    count = len(obj.data.vertices)
    old_world = bridge.world_matrix(obj)
    assert bpy.ops.facerecon.crop_face() == {"FINISHED"}
    assert len(obj.data.vertices) < count
    np.testing.assert_allclose(bridge.world_matrix(obj), old_world)


def test_cylinder_preview_follows_the_settings(scan):
    obj, _, _ = scan
    settings = bpy.context.scene.facerecon_align
    assert bpy.ops.facerecon.align_face() == {"FINISHED"}
    settings.show_cylinder = True
    preview = bpy.data.objects["FaceRecon Crop Cylinder"]
    assert preview.parent == obj
    world = np.array([preview.matrix_world @ v.co for v in preview.data.vertices])
    assert world[:, 0].max() == pytest.approx(60.0, abs=0.1) and world[:, 1].max() == pytest.approx(100.0, abs=0.1)
    settings.a = 45.0
    preview = bpy.data.objects["FaceRecon Crop Cylinder"]
    world = np.array([preview.matrix_world @ v.co for v in preview.data.vertices])
    assert world[:, 0].max() == pytest.approx(45.0, abs=0.1)
    settings.show_cylinder = False
    assert "FaceRecon Crop Cylinder" not in bpy.data.objects


def _fails(operator, match):
    before = scene_state()
    with pytest.raises(RuntimeError, match=match):
        operator()
    assert scene_state() == before


def test_a_sphere_is_not_a_face(empty_scene, bridge):
    th, ph = np.meshgrid(np.linspace(0, np.pi, 30), np.linspace(0, 2 * np.pi, 60, endpoint=False), indexing="ij")
    v = 80 * np.c_[(np.sin(th) * np.cos(ph)).ravel(), (np.sin(th) * np.sin(ph)).ravel(), np.cos(th).ravel()]
    f = [[i * 60 + j, i * 60 + (j + 1) % 60, (i + 1) * 60 + (j + 1) % 60] for i in range(29) for j in range(60)]
    f += [[i * 60 + j, (i + 1) * 60 + (j + 1) % 60, (i + 1) * 60 + j] for i in range(29) for j in range(60)]
    obj = bridge.new_mesh_object("Ball", v, np.array(f))
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    _fails(bpy.ops.facerecon.align_face, "could not find a face")
    _fails(bpy.ops.facerecon.crop_face, "could not find a face")


def test_nothing_or_a_non_mesh_selected_cancels(empty_scene):
    _fails(bpy.ops.facerecon.align_face, "Select one or more face meshes")
    empty = bpy.data.objects.new("Empty", None)
    bpy.context.scene.collection.objects.link(empty)
    empty.select_set(True)
    _fails(bpy.ops.facerecon.crop_face, "not a mesh")


def test_registered_undoable_and_in_the_panel(fr):
    for op in (bpy.types.FACERECON_OT_align_face, bpy.types.FACERECON_OT_crop_face):
        assert "UNDO" in op.bl_options
    assert bpy.types.FACERECON_PT_align.bl_parent_id == "FACERECON_PT_main"
    settings = bpy.context.scene.facerecon_align
    assert (settings.x1, settings.y1, settings.a, settings.b) == (0.0, 20.0, 60.0, 80.0)
    assert settings.tilt == pytest.approx(20.0)


def test_a_scanner_point_cloud_as_loose_vertices_is_aligned(empty_scene, bridge, core):
    """A range scan imported as points only (a vertex-only mesh): triangulated as a range image when
    read, aligned like a mesh; the object keeps having no faces."""
    face = core["synthetic"].synthetic_face(n_vertices=5000)
    points, _ = core["scanner"].range_scan(face.vertices, face.faces, spacing=1.5, noise=0.1,
                                            rng=np.random.default_rng(2))
    data = bpy.data.meshes.new("Points")
    data.from_pydata(points[np.random.default_rng(3).permutation(len(points))].tolist(), [], [])
    obj = bpy.data.objects.new("Points", data)
    empty_scene.collection.objects.link(obj)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    assert bpy.ops.facerecon.align_face() == {"FINISHED"}
    tip = np.array(obj["fr_canonical_matrix"]).reshape(4, 4) @ np.r_[face.nose_tip, 1.0]
    assert np.linalg.norm(tip[:3]) < 2.0 and len(obj.data.polygons) == 0


def test_a_face_in_metres_is_refused_with_the_unit(empty_scene, bridge, core):
    face = core["synthetic"].synthetic_face(n_vertices=1200)
    obj = bridge.new_mesh_object("FaceInMetres", face.vertices / 1000.0, face.faces)
    obj.select_set(True)
    bpy.context.view_layer.objects.active = obj
    _fails(bpy.ops.facerecon.align_face, "looks like metres")
    _fails(bpy.ops.facerecon.crop_face, "looks like metres")
