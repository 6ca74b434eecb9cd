"""Add > Mesh > Synthetic Face in real Blender."""

import importlib

import bpy
import numpy as np
import pytest

from helpers import PACKAGE, scene_state


@pytest.fixture
def synthetic(fr):
    return importlib.import_module(f"{PACKAGE}.core.face.synthetic")


def test_menu_entry_is_in_add_mesh(fr):
    ops = importlib.import_module(f"{PACKAGE}.facerecon_addon.ops_synthetic")
    assert ops._menu_entry in bpy.types.VIEW3D_MT_mesh_add.draw._draw_funcs


def test_face_is_added_at_the_cursor_with_its_parameters_and_landmarks(empty_scene, bridge, synthetic):
    empty_scene.cursor.location = (100.0, -20.0, 5.0)
    result = bpy.ops.facerecon.face_add(n_vertices=1500, smile=0.7, nose_length=55.0, face_width=150.0)
    assert result == {"FINISHED"}
    obj = bpy.context.active_object
    assert obj.type == "MESH" and obj.select_get()
    expected = synthetic.synthetic_face(
        synthetic.FaceIdentity(nose_length=55.0, face_width=150.0),
        synthetic.FaceExpression(smile=0.7),
        n_vertices=1500,
    )
    v, f = bridge.read_mesh(obj)
    np.testing.assert_allclose(v, expected.vertices + [100.0, -20.0, 5.0], atol=1e-4)
    np.testing.assert_array_equal(f, expected.faces)
    np.testing.assert_allclose(obj["fr_nose_base"], expected.nose_base)
    np.testing.assert_allclose(obj["fr_nose_tip"], [0.0, 0.0, 0.0])
    np.testing.assert_allclose(obj["fr_symmetry_normal"], [1.0, 0.0, 0.0])
    assert all(p.use_smooth for p in obj.data.polygons)


def test_expression_changes_the_shape_but_not_the_vertex_order(empty_scene, bridge):
    bpy.ops.facerecon.face_add(n_vertices=1000)
    neutral = bridge.read_mesh(bpy.context.active_object)[0]
    bpy.ops.facerecon.face_add(n_vertices=1000, smile=1.0)
    smiling = bridge.read_mesh(bpy.context.active_object)[0]
    assert neutral.shape == smiling.shape
    moved = np.linalg.norm(smiling - neutral, axis=1)
    assert moved.max() > 3.0 and moved[np.argmin(np.linalg.norm(neutral, axis=1))] < 1e-3


def test_impossible_parameters_cancel_with_an_error_and_add_nothing(empty_scene):
    before = scene_state()
    with pytest.raises(RuntimeError, match="eye_spacing"):
        bpy.ops.facerecon.face_add(face_width=95.0, eye_spacing=80.0)
    assert scene_state() == before


def test_poll_refuses_edit_mode(empty_scene):
    bpy.ops.facerecon.face_add(n_vertices=500)
    bpy.ops.object.mode_set(mode="EDIT")
    try:
        assert not bpy.ops.facerecon.face_add.poll()
    finally:
        bpy.ops.object.mode_set(mode="OBJECT")
