"""Recover Deformation and Manifold Harmonics in real Blender: a scan that is the reference deformed
by a known field and moved by a known similarity gives that field back as attributes; the low-pass
shape and the eigenfunction are written; bad selections leave the scene as it was."""

import importlib

import bpy
import numpy as np
import pytest

from helpers import PACKAGE, StandInContext, StandInEvent, modules, scene_state, select


@pytest.fixture
def core(fr):
    return modules("core.geometry.rigid", "core.face.synthetic", "core.registration.cpd", "core.geometry.mesh",
                   "core.deformation.harmonics")


@pytest.fixture
def pair(empty_scene, bridge, core):
    """Reference face at the origin; scan = the face with both cheeks puffed 3 mm, scaled, rotated,
    moved (object matrix), vertex order reversed."""
    face = core["synthetic"].synthetic_face(n_vertices=1000)
    V, F = face.vertices, face.faces
    g = lambda cx: np.exp(-np.sum((V[:, :2] - [cx, -15.0]) ** 2, 1) / (2 * 14.0**2))  # noqa: E731
    field = (3 * g(35.0) + 3 * g(-35.0))[:, None] * core["mesh"].vertex_normals(V, F)
    s, R, t = 1.05, core["rigid"].euler_xyz(6, -8, 4), np.array([20.0, -5.0, 3.0])
    order = np.arange(len(V))[::-1]
    inv = np.argsort(order)
    reference = bridge.new_mesh_object("Reference", V, F)
    scan = bridge.new_mesh_object("Scan", (s * (V + field))[order], inv[F])
    bridge.set_world_matrix(scan, R, t)
    select(scan, reference)
    truth = core["cpd"].separate_similarity(V, field, s, R, t)
    return reference, scan, truth


def test_recover_deformation_writes_the_known_field(pair, bridge):
    reference, scan, (s, R, t, field) = pair
    settings = bpy.context.scene.facerecon_deformation
    settings.bases = 30
    assert bpy.ops.facerecon.recover_deformation() == {"FINISHED"}
    v = bridge.read_attribute(reference, "fr_deformation")
    mm = bridge.read_attribute(reference, "fr_deformation_mm")
    assert v.shape == field.shape
    assert np.sqrt(np.mean(np.sum((v - field) ** 2, 1))) < 0.5
    np.testing.assert_allclose(mm, np.linalg.norm(v, axis=1), rtol=1e-5, atol=1e-5)
    assert "fr_deformation_color" in reference.data.color_attributes
    assert settings.last_scale == pytest.approx(s, rel=0.01)
    np.testing.assert_allclose(settings.last_translation, t, atol=0.5)
    assert settings.last_counterparts > 0.9
    recon = bpy.data.objects["Reference reconstructed"]
    assert recon.name in bridge.facerecon_collection(bpy.context).objects
    rv, _ = bridge.read_mesh(recon)
    sv, _ = bridge.read_mesh(scan)
    # the reconstruction lies on the scan (vertex order reversed back)
    assert np.sqrt(np.mean(np.sum((rv - sv[::-1]) ** 2, 1))) < 0.5


def test_field_setting_reaches_the_core(pair, bridge):
    """Field "Along Normals" writes the field core's ``recover_deformation(..., field="normal")`` gives
    on the same meshes and settings, not the default surface fit's."""
    reference, scan, (_, _, _, field) = pair
    settings = bpy.context.scene.facerecon_deformation
    settings.bases, settings.field = 30, "normal"
    assert bpy.ops.facerecon.recover_deformation() == {"FINISHED"}
    v = bridge.read_attribute(reference, "fr_deformation")
    deformation = modules("core.deformation.deformation")["deformation"]
    (rv, rf), (sv, sf) = bridge.read_mesh(reference), bridge.read_mesh(scan)
    options = dict(method=settings.method, bases=30, weight=settings.weight, beta=settings.beta, lam=settings.lam,
                   w="auto" if settings.estimate_outliers else settings.outliers,
                   max_iterations=settings.max_iterations)
    normal = deformation.recover_deformation(rv, rf, sv, sf, field="normal", **options).deformation
    surface = deformation.recover_deformation(rv, rf, sv, sf, field="surface", **options).deformation
    np.testing.assert_allclose(v, normal, atol=1e-4)
    assert np.abs(v - surface).max() > 0.01
    assert np.sqrt(np.mean(np.sum((v - field) ** 2, 1))) < 1.0


def test_bad_selection_leaves_the_scene_unchanged(pair):
    reference, scan, _ = pair
    scan.select_set(False)
    before = scene_state()
    with pytest.raises(RuntimeError, match=r"Select exactly two meshes \(scan, then reference active\); 1 selected"):
        bpy.ops.facerecon.recover_deformation()
    assert scene_state() == before
    scan.select_set(True)
    reference.select_set(False)
    with pytest.raises(RuntimeError, match=r"Select the scan, then the reference last \(the active object\)"):
        bpy.ops.facerecon.recover_deformation()
    assert scene_state() == before
    settings = bpy.context.scene.facerecon_deformation
    select(scan, reference)
    settings.method, settings.bases = "cpd-mm", 100000
    with pytest.raises(RuntimeError, match="100000 bases requested"):
        bpy.ops.facerecon.recover_deformation()
    assert scene_state() == before


def test_manifold_harmonics_eigenfunction_and_low_pass(empty_scene, bridge, core):
    face = core["synthetic"].synthetic_face(n_vertices=800)
    obj = bridge.new_mesh_object("Face", face.vertices, face.faces)
    bpy.context.view_layer.objects.active = obj
    obj.select_set(True)
    settings = bpy.context.scene.facerecon_deformation
    settings.harmonic, settings.filter_bases, settings.weight = 5, len(face.vertices), "symmetric"
    assert bpy.ops.facerecon.manifold_harmonics() == {"FINISHED"}
    h = bridge.read_attribute(obj, "fr_harmonic")
    mh = core["harmonics"].manifold_harmonics(face.vertices, face.faces, 6)
    assert abs(np.dot(h * mh.mass, mh.bases[:, 5])) == pytest.approx(1.0, abs=1e-3)
    low = bpy.data.objects[f"Face low-pass {len(face.vertices)}"]
    lv, _ = bridge.read_mesh(low)
    np.testing.assert_allclose(lv, face.vertices, atol=1e-3)  # all bases: the input back
    settings.filter_bases = 20
    assert bpy.ops.facerecon.manifold_harmonics() == {"FINISHED"}
    smooth, _ = bridge.read_mesh(bpy.data.objects["Face low-pass 20"])
    assert 0.2 < np.sqrt(np.mean(np.sum((smooth - face.vertices) ** 2, 1))) < 20.0
    settings.filter_bases = len(face.vertices) + 1
    before = scene_state()
    with pytest.raises(RuntimeError, match="bases requested"):
        bpy.ops.facerecon.manifold_harmonics()
    assert scene_state() == before


# ---- scripts/recover_deformation.py end to end (a subprocess on the bpy module)

def _write_obj(path, v, f):
    lines = [f"v {x:.6f} {y:.6f} {z:.6f}" for x, y, z in v] + [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in f]
    path.write_text("\n".join(lines) + "\n")


def _run_script(*args):
    import subprocess
    import sys
    from pathlib import Path

    script = Path(__file__).resolve().parents[2] / "scripts" / "recover_deformation.py"
    return subprocess.run([sys.executable, str(script), *map(str, args)], capture_output=True, text=True)


def test_script_writes_field_files_and_json(tmp_path, core):
    import json

    face = core["synthetic"].synthetic_face(n_vertices=700)
    V, F = face.vertices, face.faces
    R, t = core["rigid"].euler_xyz(4, -6, 3), np.array([5.0, 2.0, -4.0])
    _write_obj(tmp_path / "ref.obj", V, F)
    _write_obj(tmp_path / "scan1.obj", core["rigid"].apply(V, R, t)[::-1], (len(V) - 1 - F))
    out = tmp_path / "out"
    run = _run_script("--reference", tmp_path / "ref.obj", "--scan", tmp_path / "scan1.obj", "--out", out,
                      "--json", tmp_path / "r.json", "--bases", 20)
    assert run.returncode == 0, run.stderr
    data = json.loads((tmp_path / "r.json").read_text())
    entry = data["scans"][0]
    assert entry["scale"] == pytest.approx(1.0, abs=0.005)
    assert entry["rotation_deg"] == pytest.approx(core["rigid"].rotation_angle_deg(R), abs=0.1)
    assert entry["deformation_rms_mm"] < 0.3  # a rigid move: no deformation
    np.testing.assert_allclose(entry["similarity"]["translation"], entry["translation"])
    assert entry["similarity"]["scale"] == entry["scale"]
    assert entry["counterpart_share"] > 0.9  # the whole face scanned: nearly every vertex has a partner
    field = np.load(out / "scan1_deformation.npy")
    assert field.shape == (len(V), 3)
    assert (out / "scan1_deformation.ply").stat().st_size > 0
    text = (out / "scan1_deformation.ply").read_bytes()
    assert b"fr_deformation_x" in text and b"fr_deformation_mm" in text


def test_script_bad_input_exits_2(tmp_path):
    run = _run_script("--reference", tmp_path / "missing.obj", "--scan", tmp_path / "x.obj", "--out", tmp_path,
                      "--json", tmp_path / "r.json")
    assert run.returncode == 2
    assert "missing.obj" in run.stderr and len(run.stderr.strip().splitlines()) == 1
    run = _run_script("--reference", "a.obj", "--scan", "b.obj", "--out", tmp_path, "--json", "r.json",
                      "--weight", "heat")
    assert run.returncode == 2


# ---- the modal stepping (the UI path, which background mode never takes), with stand-in objects

def _job_operator(fr, fail_at=None):
    modal_job = importlib.import_module(f"{PACKAGE}.facerecon_addon.modal_job")

    class Op(modal_job.ModalJob):
        job_label = "Test job"

        def __init__(self):
            self.reports, self.finished = [], None

        def report(self, kind, message):
            self.reports.append((kind, message))

        def _prepare(self, context):
            return 4

        def _steps(self, job):
            for i in range(job):
                if i == fail_at:
                    raise ValueError("bad step")
                yield (i + 1) / job

        def _finish(self, context, job, seconds):
            self.finished = job

    return Op()


def test_modal_job_steps_reports_progress_and_finishes(fr):
    op, ctx = _job_operator(fr), StandInContext()
    assert op.invoke(ctx, StandInEvent("NONE")) == {"RUNNING_MODAL"}
    assert op.modal(ctx, StandInEvent("MOUSEMOVE")) == {"PASS_THROUGH"}
    state = {"RUNNING_MODAL"}
    while state == {"RUNNING_MODAL"}:
        state = op.modal(ctx, StandInEvent("TIMER"))
    assert state == {"FINISHED"} and op.finished == 4
    assert ctx.window_manager.progress[-1] == 1000 and ctx.window_manager.ended


def test_modal_job_escape_cancels_before_finishing(fr):
    op, ctx = _job_operator(fr), StandInContext()
    op.invoke(ctx, StandInEvent("NONE"))
    assert op.modal(ctx, StandInEvent("ESC")) == {"CANCELLED"}
    assert op.finished is None and ctx.window_manager.ended
    assert "cancelled" in op.reports[-1][1]
    failing, ctx = _job_operator(fr, fail_at=2), StandInContext()
    failing.invoke(ctx, StandInEvent("NONE"))
    state = {"RUNNING_MODAL"}
    while state == {"RUNNING_MODAL"}:
        state = failing.modal(ctx, StandInEvent("TIMER"))
    assert state == {"CANCELLED"} and failing.reports[-1] == ({"ERROR"}, "bad step")
    assert failing.execute(StandInContext()) == {"CANCELLED"}
    assert _job_operator(fr).execute(StandInContext()) == {"FINISHED"}


def test_script_refuses_nan_parameters_and_scans_of_one_name_before_any_work(tmp_path, core):
    face = core["synthetic"].synthetic_face(n_vertices=400)
    _write_obj(tmp_path / "ref.obj", face.vertices, face.faces)
    (tmp_path / "a").mkdir()
    for scan in ("scan.obj", "a/scan.obj"):
        _write_obj(tmp_path / scan, face.vertices, face.faces)
    common = ("--reference", tmp_path / "ref.obj", "--out", tmp_path / "out", "--json", tmp_path / "r.json")
    for extra, words in ((("--scan", tmp_path / "scan.obj", "--beta", "nan"), "finite number"),
                         (("--scan", tmp_path / "scan.obj", "--lambda", "nan"), "finite number"),
                         (("--scan", tmp_path / "scan.obj", tmp_path / "a" / "scan.obj"), "share the name 'scan'")):
        run = _run_script(*common, *extra)
        assert run.returncode == 2 and words in run.stderr and len(run.stderr.strip().splitlines()) == 1
        assert not (tmp_path / "out").exists() and not (tmp_path / "r.json").exists()
