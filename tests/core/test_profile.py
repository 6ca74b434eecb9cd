import numpy as np
import pytest

from facerecon.core.face import profile
from facerecon.core.face.synthetic import FaceExpression, FaceIdentity, synthetic_face

from helpers import lat_long_sphere


def test_plane_section_of_a_hemisphere_is_one_ordered_arc_on_the_circle():
    v, f = lat_long_sphere(50.0, 40, np.pi / 2)
    pieces = profile.plane_section(v, f, [0.3, 0, 0], [1.0, 0.02, 0])
    assert len(pieces) == 1
    arc = pieces[0]
    r = np.sqrt(50.0**2 - 0.3**2)
    centre = np.array([0.3, 0, 0])
    # on the plane, near the sphere (chords of a 40-ring grid sag less than 0.4 mm), in order
    assert np.abs((arc - centre) @ np.array([1.0, 0.02, 0]) / np.linalg.norm([1.0, 0.02, 0])).max() < 1e-9
    assert np.abs(np.linalg.norm(arc, axis=1) - 50.0).max() < 0.4
    assert np.linalg.norm(np.diff(arc, axis=0), axis=1).max() < 5.0
    assert min(arc[0, 2], arc[-1, 2]) < 1.0  # both ends on the rim
    assert profile.polyline_length(arc) == pytest.approx(np.pi * r, rel=0.01)


def test_plane_section_of_a_closed_surface_is_a_closed_loop():
    v, f = lat_long_sphere(50.0, 40, np.pi / 2)
    lower = v * [1, 1, -1]
    vv = np.vstack([v, lower])
    ff = np.vstack([f, f[:, ::-1] + len(v)])
    # weld the rims so the sphere is closed
    welded, inverse = np.unique(np.round(vv, 9), axis=0, return_inverse=True)
    ff = inverse.ravel()[ff]
    loops = profile.plane_section(welded, ff, [0, 0, 0], [0, 1.0, 0.1])
    assert len(loops) == 1
    np.testing.assert_array_equal(loops[0][0], loops[0][-1])


def test_central_profile_joins_the_pieces_a_hole_breaks_it_into():
    v, f = lat_long_sphere(50.0, 40, np.pi / 2)
    cut = np.linalg.norm(v[f].mean(axis=1) - [0, 30.0, 40.0], axis=1) < 8.0
    g = f[~cut]
    assert len(profile.plane_section(v, g, [0, 0, 0], [1.0, 0, 0])) == 2
    joined = profile.central_profile(v, g, [0, 0, 0], [1.0, 0, 0])
    assert profile.polyline_length(joined) == pytest.approx(np.pi * 50.0, rel=0.02)
    with pytest.raises(ValueError, match="does not cut"):
        profile.central_profile(v, f, [0, 0, 80.0], [0, 0, 1.0])


@pytest.mark.parametrize(
    "identity, expression",
    [(FaceIdentity(), None), (FaceIdentity(nose_length=35.0, nose_projection=16.0), FaceExpression(surprise=1.0)),
     (FaceIdentity(nose_length=62.0, face_height=220.0), FaceExpression(smile=1.0))],
)
def test_nose_landmarks_on_procedural_faces_either_way_round(identity, expression):
    face = synthetic_face(identity, expression, n_vertices=6000)
    prof = profile.central_profile(face.vertices, face.faces, [0, 0, 0], [1.0, 0, 0])
    for p in (prof, prof[::-1]):
        lm = profile.nose_landmarks(p)
        assert np.linalg.norm(lm.tip - face.nose_tip) < 2.0
        assert np.linalg.norm(lm.base - face.nose_base) < 2.0
        assert lm.profile[-1, 1] > lm.profile[0, 1]  # oriented chin -> forehead
        assert lm.outward @ [0, 0, 1.0] > 0.95
        assert lm.bend_chin > lm.bend_forehead + 60.0
        assert lm.prominence > 10.0


def test_nose_landmarks_follow_a_given_forehead_direction():
    face = synthetic_face(n_vertices=4000)
    prof = profile.central_profile(face.vertices, face.faces, [0, 0, 0], [1.0, 0, 0])
    lm = profile.nose_landmarks(prof[::-1], forehead=[0, 1.0, 0])
    assert lm.base[1] > 20.0
    wrong = profile.nose_landmarks(prof, forehead=[0, -1.0, 0])
    assert wrong.base[1] < 0.0  # the caller's word is taken


def test_a_profile_without_a_nose_is_not_a_face():
    arc = profile.central_profile(*lat_long_sphere(50.0, 40, np.pi / 2), [0, 0, 0], [1.0, 0, 0])
    with pytest.raises(ValueError, match="could not find a face"):
        profile.nose_landmarks(arc)
    with pytest.raises(ValueError, match="could not find a face"):
        profile.nose_landmarks(np.c_[np.zeros(50), np.linspace(0, 100, 50), np.zeros(50)])
