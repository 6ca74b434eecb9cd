"""Photo to Point Cloud and Capture from Camera in real Blender (the installed extension)."""

import importlib
import os
import tomllib
from pathlib import Path

import bpy
import cv2
import numpy as np
import pytest

from helpers import PACKAGE, scene_state

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def astronaut_png(tmp_path_factory):
    from skimage import data

    path = tmp_path_factory.mktemp("photo") / "astronaut.png"
    cv2.imwrite(str(path), data.astronaut()[:, :, ::-1])
    return path


@pytest.fixture
def core_photo(fr):
    return importlib.import_module(f"{PACKAGE}.core.photo.photo")


def _settings():
    return bpy.context.scene.facerecon_photo


def _colors(obj):
    data = obj.data
    attr = data.attributes["fr_color"]
    buf = np.empty(len(attr.data) * 4, np.float32)
    attr.data.foreach_get("color", buf)
    return buf.reshape(-1, 4)


def _positions(obj):
    data = obj.data
    n = len(data.points) if obj.type == "POINTCLOUD" else len(data.vertices)
    buf = np.empty(n * 3, np.float32)
    data.attributes["position"].data.foreach_get("vector", buf)
    return buf.reshape(-1, 3)


def test_photo_file_becomes_a_coloured_point_cloud_and_rerunning_updates_it(empty_scene, astronaut_png, core_photo):
    s = _settings()
    s.mode, s.cell_size = "brightness", 2
    assert bpy.ops.facerecon.photo_to_points(filepath=str(astronaut_png)) == {"FINISHED"}
    obj = bpy.data.objects[s.last_object]
    assert obj.type == "POINTCLOUD" and obj.name == "Photo astronaut"
    assert obj.users_collection[0].name == "FaceRecon"
    expected = core_photo.photo_to_points(str(astronaut_png), mode="brightness", cell_size=2)
    assert len(obj.data.points) == len(expected.points) == s.last_points
    np.testing.assert_allclose(_positions(obj), expected.points, atol=1e-3)
    srgb = importlib.import_module(f"{PACKAGE}.core.geometry.colormap").srgb_to_linear(expected.colors, np.float32)
    np.testing.assert_allclose(_colors(obj)[:, :3], srgb, atol=1e-6)
    radius = np.empty(len(obj.data.points), np.float32)
    obj.data.attributes["radius"].data.foreach_get("value", radius)
    assert radius.min() == radius.max() == pytest.approx(0.6 * 2 * expected.mm_per_pixel, rel=1e-5)
    nodes = obj.data.materials[0].node_tree.nodes
    assert any(n.bl_idname == "ShaderNodeAttribute" and n.attribute_name == "fr_color" for n in nodes)

    s.cell_size, s.scale = 4, 2.0
    s.rotation = (0.0, 0.0, np.pi / 2)
    assert bpy.ops.facerecon.photo_to_points() == {"FINISHED"}
    assert [o.name for o in bpy.data.objects] == ["Photo astronaut"]  # the same object, updated
    assert len(bpy.data.pointclouds) == 1
    turned = core_photo.photo_to_points(str(astronaut_png), mode="brightness", cell_size=4, scale=2.0,
                                        rotation=(0, 0, 90))
    np.testing.assert_allclose(_positions(obj), turned.points, atol=2e-3)


def test_an_image_in_blender_gives_the_same_cloud_as_its_file(empty_scene, astronaut_png):
    s = _settings()
    s.mode, s.cell_size, s.scale, s.rotation = "brightness", 3, 1.0, (0, 0, 0)
    s.source, s.filepath = "FILE", str(astronaut_png)
    bpy.ops.facerecon.photo_to_points()
    from_file = _positions(bpy.data.objects[s.last_object])
    s.source, s.image = "IMAGE", bpy.data.images.load(str(astronaut_png))
    s.last_object = ""
    bpy.ops.facerecon.photo_to_points()
    from_image = _positions(bpy.data.objects[s.last_object])
    assert from_image.shape == from_file.shape
    np.testing.assert_allclose(from_image[:, :2], from_file[:, :2], atol=1e-4)
    np.testing.assert_allclose(from_image[:, 2], from_file[:, 2], atol=0.25)  # 8-bit rounding apart: 60 mm * 1/255


def test_prior_mode_and_mesh_output(empty_scene, astronaut_png):
    s = _settings()
    s.mode, s.cell_size, s.output = "prior", 4, "MESH"
    s.depth_strength = 50.0
    assert bpy.ops.facerecon.photo_to_points(filepath=str(astronaut_png)) == {"FINISHED"}
    obj = bpy.data.objects[s.last_object]
    assert obj.type == "MESH" and len(obj.data.polygons) > 2000
    z = _positions(obj)[:, 2]
    assert z.min() == pytest.approx(0.0, abs=2.0) and z.max() == pytest.approx(50.0, abs=2.0)  # a 4-pixel grid
    assert len(_colors(obj)) == len(obj.data.vertices)
    s.output = "POINTS"
    bpy.ops.facerecon.photo_to_points()
    assert [o.type for o in bpy.data.objects] == ["POINTCLOUD"] and not bpy.data.meshes


def test_a_photo_without_a_face_cancels_and_changes_nothing(empty_scene, tmp_path):
    blank = tmp_path / "wall.png"
    cv2.imwrite(str(blank), np.full((240, 320, 3), 170, np.uint8))
    before = scene_state()
    with pytest.raises(RuntimeError, match="no face found"):
        bpy.ops.facerecon.photo_to_points(filepath=str(blank))
    with pytest.raises(RuntimeError, match="not found"):
        bpy.ops.facerecon.photo_to_points(filepath=str(tmp_path / "missing.jpg"))
    assert scene_state() == before


def test_capture_from_camera_says_clearly_that_there_is_no_camera(empty_scene):
    if cv2.VideoCapture(0).isOpened():
        pytest.skip("this machine has a camera")
    before = scene_state()
    with pytest.raises(RuntimeError, match="no camera found"):
        bpy.ops.facerecon.capture_photo()
    assert scene_state() == before


def test_manifest_asks_for_the_camera():
    manifest = tomllib.loads((ROOT / "blender_manifest.toml").read_text())
    reason = manifest["permissions"]["camera"]
    assert 0 < len(reason) <= 64 and not reason.endswith(".")


def test_a_selected_mesh_serves_as_the_prior_in_its_own_frame(empty_scene, astronaut_png, core_photo):
    bpy.ops.facerecon.face_add(n_vertices=3000, rotation=(np.pi / 2, 0.0, 0.4), location=(300.0, 20.0, -5.0))
    face = bpy.context.active_object
    s = _settings()
    s.mode, s.prior_object, s.cell_size, s.output, s.depth_strength = "prior", face, 1, "POINTS", 50.0
    assert bpy.ops.facerecon.photo_to_points(filepath=str(astronaut_png)) == {"FINISHED"}
    got = _positions(bpy.data.objects[s.last_object])[:, 2]
    synthetic = importlib.import_module(f"{PACKAGE}.core.face.synthetic")
    local = synthetic.synthetic_face(n_vertices=3000)
    expected = core_photo.photo_to_points(str(astronaut_png), mode="prior", strength=50.0,
                                          prior_mesh=(local.vertices, local.faces))
    np.testing.assert_allclose(got, expected.points[:, 2], atol=0.05)  # the object's placement does not matter


def test_the_prior_model_is_kept_in_the_extension_user_folder(empty_scene, astronaut_png):
    s = _settings()
    s.mode, s.prior_object, s.cell_size, s.output = "prior", None, 4, "POINTS"
    assert bpy.ops.facerecon.photo_to_points(filepath=str(astronaut_png)) == {"FINISHED"}
    folder = Path(bpy.utils.extension_path_user(PACKAGE, path="cache"))
    assert folder.is_relative_to(os.environ["BLENDER_USER_RESOURCES"])  # Blender's user files, not ~/.cache
    assert list(folder.glob("photo_prior_*.npy"))


@pytest.fixture(scope="module")
def two_astronauts_png(tmp_path_factory):
    """Skimage's astronaut twice side by side, the right copy shrunk to 80 %: two faces, the left one larger."""
    from skimage import data

    img = data.astronaut()[:, :, ::-1]
    small = cv2.resize(img, None, fx=0.8, fy=0.8, interpolation=cv2.INTER_AREA)
    canvas = np.full((512, 512 + small.shape[1], 3), 128, np.uint8)
    canvas[:, :512] = img
    canvas[: small.shape[0], 512:] = small
    path = tmp_path_factory.mktemp("photo2") / "two.png"
    cv2.imwrite(str(path), canvas)
    return path


def test_face_index_and_all_faces(empty_scene, two_astronauts_png):
    s = _settings()
    s.mode, s.cell_size = "brightness", 4
    s.face_index = 1
    assert bpy.ops.facerecon.photo_to_points(filepath=str(two_astronauts_png)) == {"FINISHED"}
    assert bpy.data.objects[s.last_object]["fr_face_box"][0] > 512  # the second, smaller face is on the right
    before = scene_state()
    s.face_index = 2
    with pytest.raises(RuntimeError, match="face index 2 out of range: 2 face"):
        bpy.ops.facerecon.photo_to_points(filepath=str(two_astronauts_png))
    assert scene_state() == before
    s.face_index, s.all_faces = 0, True
    assert bpy.ops.facerecon.photo_to_points(filepath=str(two_astronauts_png)) == {"FINISHED"}
    names = sorted(o.name for o in bpy.data.objects if o.name.startswith("Photo two face"))
    assert names == ["Photo two face 0", "Photo two face 1"]
    boxes = [bpy.data.objects[n]["fr_face_box"] for n in names]
    assert boxes[0][0] < 512 < boxes[1][0] and boxes[0][2] > boxes[1][2]


def test_a_missing_face_model_file_cancels(empty_scene, astronaut_png, tmp_path):
    s = _settings()
    s.mode, s.face_model = "prior", str(tmp_path / "nowhere.npz")
    before = scene_state()
    with pytest.raises(RuntimeError, match="face model file not found"):
        bpy.ops.facerecon.photo_to_points(filepath=str(astronaut_png))
    assert scene_state() == before
