"""Match Faces in real Blender: a probe that is a known rigid move of the reference is matched
back, its attributes say which vertices moved, and bad input leaves the scene as it was."""

import bpy
import numpy as np
import pytest

from helpers import modules, scene_state, select


@pytest.fixture
def core(fr):
    return modules("core.geometry.rigid", "core.face.synthetic", "core.geometry.mesh", "core.geometry.surface",
                   "core.registration.icp")


@pytest.fixture
def face(core):
    return core["synthetic"].synthetic_face(n_vertices=1500)


def _bumped(face, core):
    """The face with its chin pushed 4 mm out along the normals (the vertices a match must discard)."""
    normals = core["mesh"].vertex_normals(face.vertices, face.faces)
    chin = face.vertices[:, 1] < np.quantile(face.vertices[:, 1], 0.1)
    return face.vertices + 4.0 * chin[:, None] * normals, chin


@pytest.fixture
def pair(empty_scene, bridge, face, core):
    """Reference at the origin; probe = the chin-bumped face moved by a known rigid transform."""
    rigid = core["rigid"]
    reference = bridge.new_mesh_object("Reference", face.vertices, face.faces)
    bumped, chin = _bumped(face, core)
    probe = bridge.new_mesh_object("Probe", bumped, face.faces)
    move = rigid.to_matrix4(rigid.euler_xyz(4.0, -3.0, 5.0), [3.0, -2.0, 4.0])
    bridge.set_world_matrix(probe, move)
    select(probe, reference)
    return reference, probe, chin, move


def test_known_move_is_undone_and_attributes_mark_the_deformed_chin(pair, bridge, core):
    reference, probe, chin, move = pair
    settings = bpy.context.scene.facerecon_match
    settings.p_rate = 0.85
    assert bpy.ops.facerecon.match_faces() == {"FINISHED"}
    # the probe's local vertices are the reference's (plus the bump): matched back to identity
    np.testing.assert_allclose(bridge.world_matrix(probe), np.eye(4), atol=2e-3)
    assert core["rigid"].rotation_angle_deg(bridge.world_matrix(probe)[:3, :3]) < 0.01
    kept = bridge.read_attribute(probe, "fr_kept")
    distance = bridge.read_attribute(probe, "fr_distance")
    depth = bridge.read_attribute(probe, "fr_depth_difference")
    colors = bridge.read_attribute(probe, "fr_kept_color")
    assert kept.sum() == round(0.85 * len(kept))
    assert not kept[chin].any()  # every bumped vertex discarded
    assert distance[~chin].max() < 0.01
    assert np.median(depth[chin]) == pytest.approx(4.0, abs=0.5)  # in front of the reference
    assert np.abs(depth[~chin]).max() < 0.01
    np.testing.assert_allclose(np.abs(depth), distance, atol=1e-4)
    np.testing.assert_allclose(colors[~kept, :3], np.broadcast_to((0.9, 0.1, 0.1), (int((~kept).sum()), 3)), atol=1e-6)
    np.testing.assert_allclose(colors[kept, :3], np.broadcast_to((0.8, 0.8, 0.8), (int(kept.sum()), 3)), atol=1e-6)
    assert probe.data.color_attributes.active_color_name == "fr_kept_color"
    assert "fr_depth_difference_color" in probe.data.color_attributes
    assert settings.last_e == pytest.approx(0.0, abs=0.01) and settings.last_converged
    assert settings.last_probe == "Probe" and settings.last_reference == "Reference"
    assert reference.data.attributes.get("fr_kept") is None  # the reference is left alone


def test_without_apply_transform_the_probe_stays_put(pair, bridge):
    reference, probe, chin, move = pair
    settings = bpy.context.scene.facerecon_match
    settings.apply_transform = False
    settings.overlap = "AUTO"
    settings.step = "POINT_TO_POINT"
    settings.max_iterations = 200
    assert bpy.ops.facerecon.match_faces() == {"FINISHED"}
    np.testing.assert_allclose(bridge.world_matrix(probe), move, atol=1e-6)
    distance = bridge.read_attribute(probe, "fr_distance")
    kept = bridge.read_attribute(probe, "fr_kept")
    assert not kept[chin].any() and 0.4 <= kept.mean() <= 0.9
    assert np.median(distance[~chin]) < 0.05  # distances are those at the matched pose


@pytest.mark.parametrize("steer", ["OVERLAP", "INLIERS"])
def test_inlier_steering_reaches_the_core_and_matches_a_rigid_scan(pair, bridge, core, steer):
    # a rigid, noisy probe (no bump) at an automatic overlap: with "Inliers" steering, or the default
    # "By Overlap" (partial_icp's default), the operator's pose is partial_icp's with
    # steer="inliers" on the meshes it reads
    assert bpy.context.scene.facerecon_match.bl_rna.properties["steer"].default == "OVERLAP"
    reference, probe, _, move = pair
    noise = np.random.default_rng(4).normal(scale=0.05, size=(len(probe.data.vertices), 3))
    for vertex, co, offset in zip(probe.data.vertices, bridge.read_local_mesh(reference)[0], noise):
        vertex.co = co + offset
    probe.data.update()
    surface = core["surface"].Surface(*bridge.read_mesh(reference))
    expected = core["icp"].partial_icp(bridge.read_positions(probe), surface, "auto", steer="inliers")
    settings = bpy.context.scene.facerecon_match
    settings.overlap, settings.steer = "AUTO", steer
    assert bpy.ops.facerecon.match_faces() == {"FINISHED"}
    np.testing.assert_allclose(bridge.world_matrix(probe), expected.matrix @ move, atol=1e-6)
    assert core["rigid"].rotation_angle_deg(bridge.world_matrix(probe)[:3, :3]) < 0.05
    assert settings.last_kept == pytest.approx(expected.p_rate_used) and settings.last_kept < 0.95


def test_steering_keeps_the_numbers_a_saved_file_holds(fr):
    # a .blend stores an enum by its number: Kept Pairs (0) and Inliers (1) keep theirs, By Overlap is new
    settings = bpy.context.scene.facerecon_match
    items = settings.bl_rna.properties["steer"].enum_items
    assert [item.identifier for item in items] == ["OVERLAP", "KEPT", "INLIERS"]
    assert {item.identifier: item.value for item in items} == {"OVERLAP": 2, "KEPT": 0, "INLIERS": 1}
    settings["steer"] = 1  # what a file saved with Inliers holds
    assert settings.steer == "INLIERS"
    settings.steer = "OVERLAP"


def test_operator_is_undoable(fr):
    # bpy.ops.ed.undo needs a window, which the bpy module has not: check the undo flag instead
    assert "UNDO" in bpy.types.FACERECON_OT_match_faces.bl_options


def _fails(match):
    before = scene_state()
    with pytest.raises(RuntimeError, match=match):
        bpy.ops.facerecon.match_faces()
    assert scene_state() == before


def test_one_object_selected_cancels(pair):
    reference, probe, _, _ = pair
    probe.select_set(False)
    _fails("exactly two meshes")


def test_reference_not_selected_cancels(pair):
    reference, probe, _, _ = pair
    reference.select_set(False)
    _fails(r"Select the probe, then the reference last \(the active object\)")


def test_non_mesh_reference_cancels(pair):
    reference, probe, _, _ = pair
    empty = bpy.data.objects.new("Empty", None)
    bpy.context.scene.collection.objects.link(empty)
    select(probe, empty)
    _fails("Reference 'Empty' is an empty, not a mesh")


def test_non_mesh_probe_cancels(pair):
    reference, probe, _, _ = pair
    empty = bpy.data.objects.new("Empty", None)
    bpy.context.scene.collection.objects.link(empty)
    probe.select_set(False)
    empty.select_set(True)
    _fails("Probe 'Empty' is an empty, not a mesh")


def test_probe_with_two_vertices_cancels(empty_scene, bridge, face):
    reference = bridge.new_mesh_object("Reference", face.vertices, face.faces)
    mesh = bpy.data.meshes.new("Tiny")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0)], [], [])
    tiny = bpy.data.objects.new("Tiny", mesh)
    bpy.context.scene.collection.objects.link(tiny)
    select(tiny, reference)
    _fails("at least 3")


def test_probe_far_away_cancels_and_stays(pair, bridge):
    reference, probe, _, move = pair
    far = move.copy()
    far[:3, 3] += [5000.0, 0.0, 0.0]
    bridge.set_world_matrix(probe, far)
    _fails("does not overlap")
    np.testing.assert_allclose(bridge.world_matrix(probe), far, atol=1e-6)


def test_settings_and_panel_are_registered(fr):
    settings = bpy.context.scene.facerecon_match
    assert settings.p_rate == pytest.approx(0.8) and settings.apply_transform
    assert bpy.types.FACERECON_PT_match.bl_parent_id == "FACERECON_PT_main"
