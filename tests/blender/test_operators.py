"""Every FaceRecon operator, as registered in Blender: undoable, and refusing to run outside
Object Mode with the reason (``poll_message_set``)."""

import bpy
import pytest

POLL_MESSAGES = {
    "align_face": "Switch to Object Mode to align faces",
    "crop_face": "Switch to Object Mode to crop faces",
    "match_faces": "Switch to Object Mode to match faces",
    "identify": "Switch to Object Mode to identify a face",
    "recover_deformation": "Switch to Object Mode",
    "manifold_harmonics": "Switch to Object Mode",
    "photo_to_points": "Switch to Object Mode to make a point cloud",
    "capture_photo": "Switch to Object Mode to capture a photo",
    "face_add": "Switch to Object Mode to add a face",
}


def test_every_operator_is_undoable(fr):
    operators = [getattr(bpy.types, n) for n in dir(bpy.types) if n.startswith("FACERECON_OT_")]
    assert {op.bl_idname for op in operators} == {f"facerecon.{name}" for name in POLL_MESSAGES}
    for op in operators:
        assert {"REGISTER", "UNDO"} <= set(op.bl_options), op.__name__


@pytest.fixture
def edit_mode(empty_scene, bridge):
    import numpy as np

    obj = bridge.new_mesh_object("Tri", np.eye(3), np.array([[0, 1, 2]]))
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    bpy.ops.object.mode_set(mode="EDIT")
    yield
    bpy.ops.object.mode_set(mode="OBJECT")


@pytest.mark.parametrize("name, message", POLL_MESSAGES.items())
def test_operators_refuse_edit_mode_with_the_reason(edit_mode, name, message):
    op = getattr(bpy.ops.facerecon, name)
    assert not op.poll()
    with pytest.raises(RuntimeError, match=message):
        op()
