import numpy as np

from facerecon.core.face.symmetry import plane_angle_deg, symmetry_plane_fit, symmetry_plane_near
from facerecon.core.face.synthetic import synthetic_face
from facerecon.core.geometry import rigid


def test_plane_near_finds_the_symmetry_plane_from_a_start_12_degrees_off():
    """The given plane is not refined (rounds=0) and stays 12 degrees off; one of the planes leaning
    12 degrees beside it lies near the true plane, refines onto it and fits best."""
    face = synthetic_face(n_vertices=3000)
    start = rigid.rotation_about_axis((0, 1, 0), 12.0) @ np.array([1.0, 0.0, 0.0])
    plane = symmetry_plane_near(face.vertices, face.faces, initial=(face.nose_tip, start), rounds=0)
    assert plane_angle_deg(plane.normal, face.symmetry_normal) < 1.0
    assert plane.residual < 1.0
    alone = symmetry_plane_near(face.vertices, face.faces, initial=(face.nose_tip, start), rounds=0, tilts=0)
    assert plane_angle_deg(alone.normal, face.symmetry_normal) > 10.0  # the start alone stays off
    assert plane.score < alone.score


def _turned_away(n_vertices=3000):
    """A symmetric face with most of one cheek missing (as a scan of a face turned far away sees it)."""
    face = synthetic_face(n_vertices=n_vertices)
    keep = (face.vertices[face.faces] @ face.symmetry_normal > -35.0 + face.nose_tip @ face.symmetry_normal).all(axis=1)
    return face, face.faces[keep]


def test_plane_fit_recovers_the_plane_of_a_half_hidden_face_from_any_start_and_under_jitter():
    """The fitted plane is the true one, the same from starts 3 degrees apart, and a 0.01 mm jitter of
    the vertices moves it by hundredths of a degree (mirror registration of a point sample moved it
    by up to 0.5 degrees on turned scans)."""
    face, faces = _turned_away()
    normal = face.symmetry_normal
    starts = [rigid.rotation_about_axis(axis, 3.0) @ normal for axis in ((0, 1, 0), (0, 0, 1))]
    planes = [symmetry_plane_fit(face.vertices, faces, initial=(face.nose_tip + 2.0 * normal, n)) for n in starts]
    for plane in planes:
        assert plane_angle_deg(plane.normal, normal) < 0.1
        assert abs((plane.point - face.nose_tip) @ plane.normal) < 0.1  # the plane runs through the nose tip
        assert plane.residual < 0.5 and plane.overlap > 0.6
    assert plane_angle_deg(planes[0].normal, planes[1].normal) < 0.02
    jitter = np.random.default_rng(3).normal(0.0, 0.01, face.vertices.shape)
    jittered = symmetry_plane_fit(face.vertices + jitter, faces, initial=(face.nose_tip, starts[0]))
    assert plane_angle_deg(jittered.normal, planes[0].normal) < 0.02
