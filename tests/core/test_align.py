"""Canonical alignment: frames, sign conventions, raw scans in random poses, bad input."""

import numpy as np
import pytest

from facerecon.core.face.align import align_face
from facerecon.core.face.frame import canonical_frame
from facerecon.core.face.synthetic import FaceExpression, random_identity, synthetic_face
from facerecon.core.geometry import rigid
from facerecon.evaluation import align_eval, scanner
from facerecon.evaluation.face_model import load_face_model

from helpers import grid, lat_long_sphere, renumbered


@pytest.fixture(scope="module")
def face():
    return synthetic_face(n_vertices=6000)


def _normal_error_deg(found, true):
    return float(np.degrees(np.arccos(np.clip(found @ true, -1.0, 1.0))))


def test_canonical_frame_axes_and_tilt():
    tip, base = np.array([10.0, 20, 30]), np.array([10.0, 60, 10])
    r0, t0 = canonical_frame(tip, base, [1.0, 0, 0], [0, 0, 1.0], tilt_deg=0.0)
    assert np.allclose(r0 @ r0.T, np.eye(3)) and np.linalg.det(r0) == pytest.approx(1.0)
    np.testing.assert_allclose(rigid.apply(tip[None], r0, t0)[0], 0.0, atol=1e-12)
    b = rigid.apply(base[None], r0, t0)[0]
    assert b[0] == pytest.approx(0) and b[2] == pytest.approx(0) and b[1] > 0  # +y toward the base
    r20, t20 = canonical_frame(tip, base, [1.0, 0, 0], [0, 0, 1.0])
    b20 = rigid.apply(base[None], r20, t20)[0]
    assert b20[2] < 0 and np.degrees(np.arctan2(-b20[2], b20[1])) == pytest.approx(20.0)  # forehead leans back
    # the sign of the given normal does not matter: the outward vector fixes x and z
    r_neg, _ = canonical_frame(tip, base, [-1.0, 0, 0], [0, 0, 1.0])
    np.testing.assert_allclose(r_neg, r20)
    r_out, _ = canonical_frame(tip, base, [1.0, 0, 0], [0, 0, -1.0], tilt_deg=0.0)
    np.testing.assert_allclose(r_out, r0 * [[-1], [1], [-1]])


@pytest.mark.parametrize(
    "yaw, pitch, roll",
    [(20, -10, 5), (0, 0, 180), (180, 0, 0), (170, 25, -20), (-45, 30, 30), (90, 0, 90)],
    ids=["mild", "upside-down", "facing-away", "away-tilted", "extreme", "sideways"],
)
def test_any_orientation_comes_out_upright(face, yaw, pitch, roll):
    """Faces upside down, turned away or on their side: +x to the subject's left, +y up, +z out."""
    r = rigid.euler_xyz(pitch, yaw, roll)
    t = np.array([300.0, -150.0, 40.0])
    a = align_face(rigid.apply(face.vertices, r, t), face.faces)
    assert np.linalg.norm(a.nose_tip - rigid.apply(face.nose_tip[None], r, t)[0]) < 1.5
    # canonical <- face frame: a turn about +x only (the tilt), no flip of any axis
    m = a.rotation @ r
    assert m[0, 0] > np.cos(np.radians(1.0))
    lean = np.degrees(np.arctan2(m[2, 1], m[1, 1]))  # where the face's +y lands in the y-z plane
    assert -5.0 < lean < 25.0
    np.testing.assert_allclose(a.to_canonical(a.nose_tip[None])[0], 0.0, atol=1e-9)
    np.testing.assert_allclose(a.to_input(a.to_canonical(face.vertices[:5])), face.vertices[:5], atol=1e-9)
    np.testing.assert_allclose(a.matrix4[:3, :3], a.rotation)


def test_mirror_image_of_a_face_still_gets_the_subjects_left_as_plus_x():
    face = synthetic_face(random_identity(np.random.default_rng(4)), FaceExpression(smile=0.6), n_vertices=5000)
    mirrored = face.vertices * [-1.0, 1.0, 1.0]
    a = align_face(mirrored, face.faces[:, ::-1])
    assert _normal_error_deg(a.plane_normal, np.array([1.0, 0, 0])) < 1.0
    assert np.linalg.norm(a.nose_tip - face.nose_tip) < 1.5


def test_tilt_is_a_parameter(face):
    a0 = align_face(face.vertices, face.faces, tilt_deg=0.0)
    a20 = align_face(face.vertices, face.faces)
    turn = a20.rotation @ a0.rotation.T
    np.testing.assert_allclose(turn, rigid.rotation_about_axis((1, 0, 0), -20.0), atol=1e-3)
    assert a20.tilt_deg == 20.0


def test_nose_base_is_on_the_nose_bridge(face):
    a = align_face(face.vertices, face.faces)
    assert np.linalg.norm(a.nose_base - face.nose_base) < 3.0
    c = a.to_canonical(a.profile)
    assert c[0, 1] < -40 and c[-1, 1] > 60  # the profile runs chin -> forehead
    assert np.abs(c[:, 0]).max() < 1e-6  # and lies in the symmetry plane


def test_segmentation_can_be_skipped_for_a_face_only_mesh(face):
    r, t = rigid.euler_xyz(10, -30, 15), np.array([5.0, 6, 7])
    a = align_face(rigid.apply(face.vertices, r, t), face.faces, segment=False)
    assert np.linalg.norm(a.nose_tip - t) < 1.5
    assert _normal_error_deg(a.plane_normal, r[:, 0]) < 1.0


def test_a_renumbered_scan_is_aligned_bit_for_bit(face):
    """A raw scan in a turned pose, its vertices and triangles shuffled: the same frame, landmarks and
    profile, and the face the scan is of (nose tip at the moved origin)."""
    r, t = rigid.euler_xyz(10, -30, 15), np.array([5.0, 6, 7])
    v, f = scanner.range_scan(rigid.apply(face.vertices, r, t), face.faces, spacing=1.5)
    a = align_face(v, f)
    assert np.linalg.norm(a.nose_tip - t) < 1.5
    b = align_face(*renumbered(v, f, np.random.default_rng(4))[:2])
    for key in ("rotation", "translation", "nose_tip", "nose_base", "plane_point", "plane_normal", "profile"):
        np.testing.assert_array_equal(getattr(b, key), getattr(a, key), err_msg=key)
    assert b.symmetry_residual == a.symmetry_residual and b.nose_prominence == a.nose_prominence


def _check_robustness(evaluation):
    s = evaluation.summary()
    assert s["failed"] == 0, evaluation.messages
    assert s["tip_median_mm"] <= 2.0 and s["tip_p95_mm"] <= 4.0, s
    assert s["normal_median_deg"] <= 1.5, s
    assert s["beyond_10mm"] == 0, s


def test_raw_scans_of_procedural_faces_in_random_poses():
    """Re-meshed range scans with noise, holes, spikes, neck, shoulders, hair and ears."""
    cases = align_eval.make_cases(10, np.random.default_rng(2026), ("synthetic",))
    _check_robustness(align_eval.evaluate(cases))


def test_raw_scans_of_procedural_and_model_faces_in_random_poses(ict_model_path, surrey_model_path):
    """The issue's sample: procedural, ICT and Surrey faces (benchmarks/align_robustness.py: 200)."""
    models = {"ict": load_face_model(ict_model_path), "surrey": load_face_model(surrey_model_path)}
    cases = align_eval.make_cases(15, np.random.default_rng(7), ("synthetic", "ict", "surrey"), models)
    _check_robustness(align_eval.evaluate(cases))


def test_a_model_face_turned_43_degrees_and_rolled_23_is_aligned(ict_model_path):
    """A raw ICT scan at yaw 43, pitch 13, roll 23 degrees hides the far cheek and the underside of
    the nose: the central profile bends about alike on both sides of its peak, so the length of the
    nose has to tell the chin side."""
    case = align_eval.make_case(np.random.default_rng(27), "ict", {"ict": load_face_model(ict_model_path)})
    np.testing.assert_allclose(case.pose_deg, (43.0, 13.0, 23.0), atol=1.0)  # the pose described above
    a = align_face(case.vertices, case.faces)
    assert np.linalg.norm(a.nose_tip - case.nose_tip) < 4.0
    assert _normal_error_deg(a.plane_normal, case.normal) < 2.0


# ------------------------------------------------------------------ bad input


def _cube(size=150.0, n=25):
    v, f = grid(n, size / (n - 1))
    v = v - [size / 2, size / 2, 0] + [0, 0, size / 2]
    turns = [(0, 0), (90, 0), (180, 0), (270, 0), (0, 90), (0, -90)]
    parts = [rigid.apply(v, rigid.euler_xyz(ax, ay, 0)) for ax, ay in turns]
    return np.vstack(parts), np.vstack([f + k * len(v) for k in range(len(parts))])


def _bump():
    v, f = grid(80, 2.5)
    v = v - [100, 100, 0]
    v[:, 2] = 30.0 * np.exp(-(v[:, 0] ** 2 + v[:, 1] ** 2) / (2 * 15.0**2))
    return v, f


@pytest.mark.parametrize(
    "make",
    [lat_long_sphere, lambda: grid(60, 3.0), _cube, lambda: (np.eye(3) * 50, np.array([[0, 1, 2]])), _bump,
     lambda: scanner.range_scan(*lat_long_sphere(), spacing=2.0)],
    ids=["sphere", "plane", "cube", "triangle", "gaussian-bump", "scanned-sphere"],
)
def test_shapes_that_are_not_faces_are_refused(make):
    v, f = make()
    with pytest.raises(ValueError, match="could not find a face"):
        align_face(v, f)


def test_a_face_with_half_missing_is_refused_or_right():
    face = synthetic_face(n_vertices=6000)
    for side in (1.0, -1.0):
        keep = (side * face.vertices[face.faces][:, :, 0] > 0.5).all(axis=1)
        try:
            a = align_face(face.vertices, face.faces[keep])
        except ValueError as exc:
            assert "could not find a face" in str(exc)
            continue
        assert np.linalg.norm(a.nose_tip - face.nose_tip) < 4.0
        assert _normal_error_deg(a.plane_normal, np.array([1.0, 0, 0])) < 3.0


def test_bad_arguments():
    face = synthetic_face(n_vertices=2000)
    with pytest.raises(ValueError, match="tilt_deg"):
        align_face(face.vertices, face.faces, tilt_deg=np.nan)
    with pytest.raises(ValueError, match="shape"):
        align_face(face.vertices[:, :2], face.faces)
