"""The mesh <-> numpy bridge in real Blender, on the installed extension."""

import os
import sys

import bpy
import numpy as np
import pytest

from helpers import PACKAGE, build_extension, grid_mesh, install_extension, scene_state, uninstall_extension


def test_new_mesh_positions_and_triangles_round_trip_exactly(empty_scene, bridge):
    v, f = grid_mesh()
    obj = bridge.new_mesh_object("grid", v, f)
    assert obj.users_collection[0].name == "FaceRecon"
    assert obj.users_collection[0].name in {c.name for c in empty_scene.collection.children}
    rv, rf = bridge.read_mesh(obj)
    assert rv.dtype == np.float64 and rf.dtype == np.int64
    np.testing.assert_array_equal(rv, v)
    # Same triangles with the same orientation (corners may start elsewhere).
    def canon(t):
        return {tuple(r) for r in np.take_along_axis(t, (np.argmin(t, 1)[:, None] + np.arange(3)) % 3, 1)}

    assert canon(rf) == canon(f)


def test_every_attribute_type_round_trips_and_replaces_by_name(empty_scene, bridge):
    v, f = grid_mesh()
    obj = bridge.new_mesh_object("grid", v, f)
    n = len(v)
    rng = np.random.default_rng(1)
    values = {
        "fr_float": rng.normal(size=n).astype(np.float32),
        "fr_vector": rng.normal(size=(n, 3)).astype(np.float32),
        "fr_mask": rng.random(n) > 0.5,
        "fr_label": rng.integers(-5, 100, n),
    }
    types = {"fr_float": "FLOAT", "fr_vector": "FLOAT_VECTOR", "fr_mask": "BOOLEAN", "fr_label": "INT"}
    for name, val in values.items():
        bridge.write_attribute(obj, name, val)
    for name, val in values.items():
        attr = obj.data.attributes[name]
        assert (attr.data_type, attr.domain) == (types[name], "POINT")
        np.testing.assert_array_equal(bridge.read_attribute(obj, name), val)

    # Writing again, same or different type, replaces: never "name.001".
    bridge.write_attribute(obj, "fr_float", -values["fr_float"])
    bridge.write_attribute(obj, "fr_mask", values["fr_float"])
    np.testing.assert_array_equal(bridge.read_attribute(obj, "fr_float"), -values["fr_float"])
    assert obj.data.attributes["fr_mask"].data_type == "FLOAT"
    assert not [a.name for a in obj.data.attributes if "." in a.name and not a.name.startswith(".")]

    rgba = rng.random((n, 4)).astype(np.float32)
    bridge.write_color_attribute(obj, "fr_color", rgba)
    bridge.write_color_attribute(obj, "fr_color", rgba[:, :3])
    colors = obj.data.color_attributes
    assert colors["fr_color"].data_type == "FLOAT_COLOR" and colors["fr_color"].domain == "POINT"
    assert colors.active_color_name == "fr_color"
    assert colors.render_color_index == list(colors.keys()).index("fr_color")
    expected = np.column_stack([rgba[:, :3], np.ones(n, np.float32)])
    np.testing.assert_array_equal(bridge.read_attribute(obj, "fr_color"), expected)
    assert [c.name for c in colors] == ["fr_color"]


def test_quads_and_ngons_come_back_as_triangles_covering_the_same_area(empty_scene, bridge):
    verts = [(0, 0, 0), (2, 0, 0), (2, 1, 0), (0, 1, 0), (3, 0.5, 0), (4, 0, 0), (5, 1, 0), (4, 2, 0)]
    polys = [(0, 1, 2, 3), (1, 5, 6, 7, 4, 2)]  # a quad and a hexagon sharing an edge
    mesh = bpy.data.meshes.new("ngon")
    mesh.from_pydata(verts, [], polys)
    obj = bpy.data.objects.new("ngon", mesh)
    empty_scene.collection.objects.link(obj)
    v, f = bridge.read_mesh(obj)
    assert f.shape == (2 + 4, 3)
    assert set(f[:2].ravel()) | set(f[2:].ravel()) == set(range(len(verts)))
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1).sum()
    shoelace = 0.0
    for p in polys:
        xy = np.array([verts[i][:2] for i in p], float)
        shoelace += 0.5 * abs(np.dot(xy[:, 0], np.roll(xy[:, 1], -1)) - np.dot(xy[:, 1], np.roll(xy[:, 0], -1)))
    assert area == pytest.approx(shoelace)


def test_world_transform_is_applied_on_read(empty_scene, bridge, fr):
    from importlib import import_module

    rigid = import_module(f"{PACKAGE}.core.geometry.rigid")
    v, f = grid_mesh()
    obj = bridge.new_mesh_object("grid", v, f)
    r = rigid.euler_xyz(20.0, -35.0, 70.0)
    t = np.array([5.0, -12.0, 30.0])
    bridge.set_world_matrix(obj, r, t)
    np.testing.assert_allclose(bridge.world_matrix(obj), rigid.to_matrix4(r, t), atol=1e-6)
    rv, _ = bridge.read_mesh(obj)
    np.testing.assert_allclose(rv, v @ r.T + t, atol=1e-4)
    local, _ = bridge.read_mesh(obj, evaluated=False)
    np.testing.assert_allclose(local, rv, atol=1e-9)


def test_evaluated_read_sees_modifiers_and_a_length_mismatch_is_refused(empty_scene, bridge):
    v, f = grid_mesh(6)
    obj = bridge.new_mesh_object("grid", v, f)
    obj.modifiers.new("subdivide", "SUBSURF")
    ev, _ = bridge.read_mesh(obj, evaluated=True)
    assert len(ev) > len(v)
    before = scene_state()
    with pytest.raises(ValueError, match="modifiers"):
        bridge.write_attribute(obj, "fr_distance", np.zeros(len(ev)))
    assert scene_state() == before


def test_point_cloud_holds_positions_colours_and_radius(empty_scene, bridge):
    rng = np.random.default_rng(2)
    pts = rng.normal(0, 50, (500, 3)).astype(np.float32).astype(np.float64)
    rgba = rng.random((500, 4)).astype(np.float32)
    keep = bpy.data.objects.new("other", None)
    empty_scene.collection.objects.link(keep)
    keep.select_set(True)
    bpy.context.view_layer.objects.active = keep
    meshes_before = len(bpy.data.meshes)

    pc = bridge.new_point_cloud_object("cloud", pts, colors=rgba, radius=0.8)
    assert pc.type == "POINTCLOUD" and pc.name == "cloud"
    assert pc.users_collection[0].name == "FaceRecon"
    data = pc.data
    assert len(data.points) == 500
    got = np.empty(1500, np.float32)
    data.attributes["position"].data.foreach_get("vector", got)
    np.testing.assert_array_equal(got.reshape(-1, 3), pts)
    col = np.empty(2000, np.float32)
    data.attributes["fr_color"].data.foreach_get("color", col)
    np.testing.assert_array_equal(col.reshape(-1, 4), rgba)
    rad = np.empty(500, np.float32)
    data.attributes["radius"].data.foreach_get("value", rad)
    np.testing.assert_allclose(rad, 0.8)
    # No orphan helper mesh, and the user's selection is as it was.
    assert len(bpy.data.meshes) == meshes_before
    assert bpy.context.view_layer.objects.active == keep and keep.select_get() and not pc.select_get()


@pytest.mark.parametrize("case", ["empty mesh", "loose vertices", "curve"])
def test_bad_input_raises_a_clear_error_and_leaves_the_scene_unchanged(empty_scene, bridge, case):
    if case == "curve":
        data = bpy.data.curves.new("curve", "CURVE")
        data.splines.new("POLY").points.add(3)
    else:
        data = bpy.data.meshes.new(case)
        if case == "loose vertices":
            data.from_pydata([(0, 0, 0), (1, 0, 0), (0, 1, 0)], [], [])
    obj = bpy.data.objects.new(case, data)
    empty_scene.collection.objects.link(obj)
    before = scene_state()
    message = {"empty mesh": "empty", "loose vertices": "no faces", "curve": "not a mesh"}[case]
    with pytest.raises(ValueError, match=message):
        bridge.read_mesh(obj)
    with pytest.raises(ValueError):
        bridge.write_attribute(obj, "fr_x", np.zeros(1))
    assert scene_state() == before
    # Creating objects from bad arrays fails before anything is added.
    with pytest.raises(ValueError):
        bridge.new_mesh_object("bad", np.zeros((3, 3)), np.array([[0, 1, 5]]))
    with pytest.raises(ValueError):
        bridge.new_point_cloud_object("bad", np.full((4, 3), np.nan))
    with pytest.raises(ValueError):
        bridge.new_point_cloud_object("bad", np.zeros((4, 3)), colors=np.zeros((3, 4)))
    assert scene_state() == before


def test_remove_object_drops_its_data_only_when_unused(empty_scene, bridge):
    v, f = grid_mesh(4)
    a = bridge.new_mesh_object("A", v, f)
    b = bridge.new_mesh_object("B", v, f)
    own, b.data = b.data, a.data  # B shares A's mesh
    bpy.data.meshes.remove(own)
    mesh_name = a.data.name
    bridge.remove_object(a)
    assert "A" not in bpy.data.objects and mesh_name in bpy.data.meshes  # B still uses it
    bridge.remove_object(b)
    assert len(bpy.data.objects) == 0 and mesh_name not in bpy.data.meshes
    cloud = bridge.new_point_cloud_object("Cloud", v)
    data_name = cloud.data.name
    bridge.remove_object(cloud)
    assert data_name not in bpy.data.pointclouds
    empty = bpy.data.objects.new("Empty", None)
    bridge.remove_object(empty)  # no data
    assert len(bpy.data.objects) == 0
    bridge.remove_unused_data(None)


def test_facerecon_collection_is_created_once(empty_scene, bridge):
    a = bridge.facerecon_collection(bpy.context)
    b = bridge.facerecon_collection(empty_scene)
    assert a == b and [c.name for c in empty_scene.collection.children] == ["FaceRecon"]


def test_every_class_is_registered_and_wheels_are_unpacked(fr):
    addon = fr.facerecon_addon
    assert addon._modules, "no feature module registered"
    operators = []
    for module in addon._modules:
        for cls in module.classes:
            assert cls.is_registered, cls.__name__
            if issubclass(cls, bpy.types.Operator):
                operators.append(cls.bl_idname)
    for idname in operators:
        group, name = idname.split(".")
        assert group == "facerecon" and hasattr(getattr(bpy.ops, group), name), idname
    # Every feature panel hangs under the main FaceRecon panel in the sidebar tab.
    main_id = fr.facerecon_addon.panel.PANEL_ID
    panels = [c for m in addon._modules for c in m.classes if issubclass(c, bpy.types.Panel)]
    assert any(p.bl_idname == main_id for p in panels)
    for p in panels:
        assert (p.bl_space_type, p.bl_region_type) == ("VIEW_3D", "UI"), p.__name__
        assert p.bl_idname == main_id or getattr(p, "bl_parent_id", "") == main_id, p.__name__
    site = os.path.join(bpy.utils.user_resource("EXTENSIONS"), ".local", "lib",
                        "python{}.{}".format(*sys.version_info[:2]), "site-packages")
    for package in ("scipy", "cv2"):
        assert os.path.isdir(os.path.join(site, package)), f"bundled wheel {package} not installed"
    # exactly this Blender line's pinned wheels, not the other line's
    pins = build_extension.pinned_versions(build_extension.line_for_python().requirements)
    installed = sorted(d[: -len(".dist-info")] for d in os.listdir(site) if d.endswith(".dist-info"))
    assert installed == sorted(f"{build_extension._normalize(n)}-{v}" for n, v in pins.items())


def test_disable_and_uninstall_unregister_everything(fr, extension_zip):
    import addon_utils

    classes = [cls for m in fr.facerecon_addon._modules for cls in m.classes]
    assert classes and all(c.is_registered for c in classes)
    addon_utils.disable(PACKAGE, default_set=True)
    assert not any(c.is_registered for c in classes)
    assert not hasattr(bpy.types, "FACERECON_PT_main")
    addon_utils.enable(PACKAGE, default_set=True)
    assert hasattr(bpy.types, "FACERECON_PT_main")

    path = os.path.dirname(fr.__file__)
    uninstall_extension()
    assert PACKAGE not in bpy.context.preferences.addons
    assert not os.path.exists(path)
    assert not hasattr(bpy.types, "FACERECON_PT_main")
    # Leave the session as other tests expect it.
    install_extension(extension_zip)
    assert hasattr(bpy.types, "FACERECON_PT_main")


_REFUSE = r"""
import os, sys, tempfile
os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="facerecon-refuse-")
import bpy
bpy.ops.extensions.package_install_files(filepath=sys.argv[1], repo="user_default", enable_on_install=True)
repo = bpy.utils.user_resource("EXTENSIONS", path="user_default")
print("INSTALLED" if os.path.isdir(os.path.join(repo, "facerecon")) else "ABSENT",
      "bl_ext.user_default.facerecon" in bpy.context.preferences.addons)
"""


def test_the_other_lines_zip_is_refused_with_the_version_range(tmp_path):
    """The zip of the other Blender line does not install here, and Blender says why."""
    import subprocess

    mine = build_extension.line_for_python()
    other = next(line for line in build_extension.LINES if line != mine)
    zip_path = build_extension.build_single_platform(build_extension.host_platform(), tmp_path, other)
    out = subprocess.run([sys.executable, "-c", _REFUSE, str(zip_path)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    assert out.stdout.strip().splitlines()[-1] == "ABSENT False"
    bound = (f"maximum version ({other.blender_max})" if other.blender_max
             else f"minimum supported version ({other.blender_min})")
    assert bound in out.stdout + out.stderr
