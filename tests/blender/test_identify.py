"""Identify in real Blender: a re-scanned, smiling probe finds its own face in a gallery collection,
the ranking fills the panel's list, and bad input cancels with the scene unchanged."""

import bpy
import numpy as np
import pytest

from helpers import modules, scene_state

N_GALLERY = 4
TRUE_MATCH = 2


@pytest.fixture
def core(fr):
    return modules("core.geometry.rigid", "core.face.synthetic", "evaluation.scanner")


@pytest.fixture
def gallery_scene(empty_scene, bridge, core):
    """Collection "Gallery" with 4 procedural people; the probe: person 2 smiling, re-meshed by the
    virtual scanner and moved by 2 deg / 2 mm, active and alone in the scene collection."""
    syn, rigid = core["synthetic"], core["rigid"]
    rng = np.random.default_rng(5)
    people = [syn.random_identity(rng) for _ in range(N_GALLERY)]
    collection = bpy.data.collections.new("Gallery")
    empty_scene.collection.children.link(collection)
    for i, person in enumerate(people):
        face = syn.synthetic_face(person, n_vertices=1500)
        bridge.new_mesh_object(f"Face {i}", face.vertices, face.faces, collection=collection)
    smile = syn.synthetic_face(people[TRUE_MATCH], syn.FaceExpression(smile=0.8), n_vertices=2500)
    moved = rigid.apply(smile.vertices, rigid.euler_xyz(1.5, -1.0, 1.0), [1.0, -2.0, 1.5])
    v, f = core["scanner"].range_scan(moved, smile.faces, spacing=4.0, noise=0.1, rng=rng)
    probe = bridge.new_mesh_object("Probe", v, f, collection=empty_scene.collection)
    bpy.context.view_layer.objects.active = probe
    settings = empty_scene.facerecon_identify
    settings.gallery = collection
    settings.p_rate = 0.4
    settings.max_iterations = 30
    return collection, probe


def test_the_probe_finds_its_own_face_and_the_ranking_is_listed(gallery_scene):
    collection, probe = gallery_scene
    assert bpy.ops.facerecon.identify() == {"FINISHED"}
    settings = bpy.context.scene.facerecon_identify
    names = [r.name for r in settings.results]
    scores = [r.score for r in settings.results]
    assert sorted(names) == [f"Face {i}" for i in range(N_GALLERY)]
    assert names[0] == f"Face {TRUE_MATCH}"
    assert [r.rank for r in settings.results] == [1, 2, 3, 4]
    assert scores == sorted(scores) and scores[0] < 0.5 * scores[1]
    assert settings.last_probe == "Probe"
    selected = {o.name for o in bpy.context.selected_objects}
    assert selected == {"Probe", f"Face {TRUE_MATCH}"}
    assert bpy.context.view_layer.objects.active == probe
    # the meshes are left alone
    assert all(o.data.attributes.get("fr_kept") is None for o in collection.objects)


def test_a_probe_inside_the_gallery_is_left_out_and_finds_itself_first_otherwise(gallery_scene):
    collection, probe = gallery_scene
    face0 = bpy.data.objects["Face 0"]
    bpy.context.view_layer.objects.active = face0  # Face 0 is now the probe, inside the gallery
    assert bpy.ops.facerecon.identify() == {"FINISHED"}
    names = [r.name for r in bpy.context.scene.facerecon_identify.results]
    assert "Face 0" not in names and len(names) == N_GALLERY - 1


def test_invoke_without_a_window_runs_the_whole_job(gallery_scene):
    assert bpy.ops.facerecon.identify("INVOKE_DEFAULT") == {"FINISHED"}
    assert bpy.context.scene.facerecon_identify.results[0].name == f"Face {TRUE_MATCH}"


def _fails(match):
    before = scene_state()
    results = len(bpy.context.scene.facerecon_identify.results)
    with pytest.raises(RuntimeError, match=match):
        bpy.ops.facerecon.identify()
    assert scene_state() == before
    assert len(bpy.context.scene.facerecon_identify.results) == results


def test_an_empty_gallery_collection_cancels(gallery_scene):
    empty = bpy.data.collections.new("Nobody")
    bpy.context.scene.collection.children.link(empty)
    bpy.context.scene.facerecon_identify.gallery = empty
    _fails("holds no mesh")


def test_no_gallery_chosen_cancels(gallery_scene):
    bpy.context.scene.facerecon_identify.gallery = None
    _fails("No gallery")


def test_no_probe_cancels(gallery_scene):
    bpy.context.view_layer.objects.active = None
    _fails("No probe")


def test_a_non_mesh_probe_cancels(gallery_scene):
    empty = bpy.data.objects.new("Empty", None)
    bpy.context.scene.collection.objects.link(empty)
    bpy.context.view_layer.objects.active = empty
    _fails("not a mesh")


def test_a_probe_with_two_vertices_cancels(gallery_scene):
    mesh = bpy.data.meshes.new("Two")
    mesh.from_pydata([(0, 0, 0), (1, 0, 0)], [(0, 1)], [])
    two = bpy.data.objects.new("Two", mesh)
    bpy.context.scene.collection.objects.link(two)
    bpy.context.view_layer.objects.active = two
    _fails("at least 3")


def test_settings_panel_and_list_are_registered(fr):
    settings = bpy.context.scene.facerecon_identify
    assert settings.overlap == "FIXED" and 0 < settings.p_rate <= 1
    # recognition steers with the kept pairs at an automatic overlap too, unless "By Overlap" is chosen
    import importlib

    icp_settings = importlib.import_module(f"{fr.__name__}.facerecon_addon.icp_settings")
    assert settings.steer == "KEPT"
    settings.overlap = "AUTO"
    assert icp_settings.options(settings)["steer"] == "kept"
    settings.steer = "OVERLAP"
    assert icp_settings.options(settings)["steer"] == "inliers"
    settings.overlap, settings.steer = "FIXED", "KEPT"
    assert bpy.types.FACERECON_PT_identify.bl_parent_id == "FACERECON_PT_main"
    assert "UNDO" in bpy.types.FACERECON_OT_identify.bl_options
    assert hasattr(bpy.types, "FACERECON_UL_identify_results")
