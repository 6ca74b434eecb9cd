import numpy as np
import pytest
from scipy.spatial import cKDTree

from facerecon.core.geometry import mesh
from facerecon.core.face.synthetic import (
    FaceExpression,
    FaceIdentity,
    random_identity,
    synthetic_face,
)

N = 4000


@pytest.fixture(scope="module")
def neutral():
    return synthetic_face(n_vertices=N)


def _central_profile(vertices):
    """Vertices on x = 0 (every other lattice row has one), ordered chin to forehead."""
    prof = vertices[vertices[:, 0] == 0.0]
    return prof[np.argsort(prof[:, 1])]


def _chord_distance(profile):
    a, b = profile[0, 1:], profile[-1, 1:]
    d = (b - a) / np.linalg.norm(b - a)
    rel = profile[:, 1:] - a
    return np.abs(rel[:, 0] * d[1] - rel[:, 1] * d[0])


def _covered(vertices, faces, xy):
    """Whether the vertical line through ``xy`` crosses a triangle (2-D point-in-triangle test)."""
    a, b, c = (vertices[faces[:, k], :2] for k in range(3))

    def cross(p, q, r):
        return (q[:, 0] - p[:, 0]) * (r[1] - p[:, 1]) - (q[:, 1] - p[:, 1]) * (r[0] - p[:, 0])

    s1, s2, s3 = cross(a, b, xy), cross(b, c, xy), cross(c, a, xy)
    return bool(np.any((s1 >= 0) & (s2 >= 0) & (s3 >= 0)))


def test_size_frame_and_resolution(neutral):
    v, f = mesh.validate_mesh(neutral.vertices, neutral.faces)
    assert abs(len(v) - N) < 0.03 * N
    width = np.ptp(v[:, 0])
    height = np.ptp(v[:, 1])
    assert 130 < width < 150 and 180 < height < 200
    # forehead up (+y), chin down, face toward +z
    assert v[:, 1].max() > 100 and v[:, 1].min() < -60
    assert np.array_equal(neutral.symmetry_normal, [1.0, 0.0, 0.0])
    assert mesh.referenced_vertices(f, len(v)).all()


def test_nose_tip_is_the_highest_vertex_at_the_origin(neutral):
    v = neutral.vertices
    top = int(np.argmax(v[:, 2]))
    np.testing.assert_array_equal(v[top], [0.0, 0.0, 0.0])
    np.testing.assert_array_equal(neutral.nose_tip, [0.0, 0.0, 0.0])
    # and it is where the profile is farthest from its end-point chord (the alignment's definition)
    prof = _central_profile(v)
    far = prof[np.argmax(_chord_distance(prof))]
    assert np.linalg.norm(far) < 2.0


def test_nose_base_is_the_first_chord_distance_minimum_above_the_tip(neutral):
    prof = _central_profile(neutral.vertices)
    dist = _chord_distance(prof)
    i = int(np.argmax(dist))
    while dist[i + 1] < dist[i]:
        i += 1
    spacing = mesh.mean_edge_length(neutral.vertices, neutral.faces)
    assert np.linalg.norm(prof[i] - neutral.nose_base) < 1.5 * spacing
    # on the nose bridge between the eyes, well behind the tip
    assert neutral.nose_base[0] == 0.0
    assert 0.8 * neutral.identity.nose_length < neutral.nose_base[1] < 1.2 * neutral.identity.nose_length
    assert -35 < neutral.nose_base[2] < -15


@pytest.mark.parametrize("expression", [FaceExpression(), FaceExpression(smile=0.7, surprise=0.4, sad=0.2)])
def test_faces_are_exactly_mirror_symmetric(expression):
    face = synthetic_face(random_identity(np.random.default_rng(4)), expression, n_vertices=N)
    v, f = face.vertices, face.faces
    mirror = v * [-1.0, 1.0, 1.0]
    dist, partner = cKDTree(v).query(mirror)
    assert dist.max() < 1e-9
    tri = np.sort(f, axis=1)
    mirrored = np.sort(partner[f], axis=1)
    assert {tuple(t) for t in tri} == {tuple(t) for t in mirrored}


def test_orientation_out_of_the_face_and_triangle_quality():
    for e in [FaceExpression(), FaceExpression(smile=1), FaceExpression(surprise=1), FaceExpression(sad=1)]:
        face = synthetic_face(expression=e, n_vertices=N)
        v, f = face.vertices, face.faces
        assert (mesh.face_normals(v, f)[:, 2] > 0).all()
        a, b, c = (v[f[:, k]] for k in range(3))
        angles = []
        for p, q, r in [(a, b, c), (b, c, a), (c, a, b)]:
            u, w = q - p, r - p
            cosang = (u * w).sum(1) / np.linalg.norm(u, axis=1) / np.linalg.norm(w, axis=1)
            angles.append(np.degrees(np.arccos(np.clip(cosang, -1, 1))))
        min_angle = np.min(angles, axis=0)
        assert np.median(min_angle) > 45
        assert np.percentile(min_angle, 1) > 20
        assert min_angle.min() > 8


def _region_motion(face, ref, region):
    return np.linalg.norm(face.vertices - ref.vertices, axis=1)[region].mean()


@pytest.mark.parametrize("name", ["smile", "surprise", "sad"])
def test_expression_moves_the_mouth_more_than_the_forehead(neutral, name):
    face = synthetic_face(expression=FaceExpression(**{name: 1.0}), n_vertices=N)
    assert np.array_equal(face.uv, neutral.uv)  # same vertices, known correspondence
    np.testing.assert_array_equal(face.vertices[np.argmax(face.vertices[:, 2])], [0, 0, 0])
    y = neutral.vertices[:, 1]
    x = neutral.vertices[:, 0]
    mouth = (np.abs(x) < 35) & (y < -20) & (y > -45)
    forehead = y > 90
    assert _region_motion(face, neutral, mouth) > 1.5
    assert _region_motion(face, neutral, mouth) > 2 * _region_motion(face, neutral, forehead)


def test_smile_lifts_the_mouth_corners_and_sad_lowers_them(neutral):
    smile = synthetic_face(expression=FaceExpression(smile=1.0), n_vertices=N)
    sad = synthetic_face(expression=FaceExpression(sad=1.0), n_vertices=N)
    rise_smile = smile.mouth_corners[:, 1] - neutral.mouth_corners[:, 1]
    rise_sad = sad.mouth_corners[:, 1] - neutral.mouth_corners[:, 1]
    assert (rise_smile > 3).all() and (rise_sad < -2).all()
    assert smile.mouth_corners[0, 0] > neutral.mouth_corners[0, 0]  # corners pulled outward


def test_surprise_opens_a_hole_between_the_lips(neutral):
    surprise = synthetic_face(expression=FaceExpression(surprise=1.0), n_vertices=N)
    corner_y = neutral.mouth_corners[0, 1]
    # below the upper lip, above the dropped lower lip, on the midline: no surface
    assert _covered(neutral.vertices, neutral.faces, np.array([0.0, corner_y]))
    assert not _covered(surprise.vertices, surprise.faces, np.array([0.0, corner_y - 4.0]))
    assert len(mesh.boundary_edges(surprise.faces)) > len(mesh.boundary_edges(neutral.faces)) + 10
    # the chin drops, the brows rise
    assert surprise.vertices[:, 1].min() < neutral.vertices[:, 1].min() - 8
    assert surprise.nose_base[1] > neutral.nose_base[1]


def test_random_identities_differ_by_a_few_mm(neutral):
    rng = np.random.default_rng(0)
    faces = [synthetic_face(random_identity(rng), n_vertices=N) for _ in range(6)]
    rms = [
        np.sqrt(np.mean(np.sum((faces[i].vertices - faces[j].vertices) ** 2, axis=1)))
        for i in range(len(faces))
        for j in range(i)
    ]
    assert 2.0 < np.median(rms) < 12.0
    for face in faces:
        assert len(face.vertices) == len(neutral.vertices)
        np.testing.assert_array_equal(face.vertices[np.argmax(face.vertices[:, 2])], [0, 0, 0])
    # deterministic from the generator, and always valid
    assert random_identity(np.random.default_rng(5)) == random_identity(np.random.default_rng(5))
    many = np.random.default_rng(1)
    for _ in range(10000):  # the narrowest faces once raised for too wide-set eyes
        random_identity(many)


def test_bad_parameters_raise():
    with pytest.raises(ValueError, match="face_width"):
        FaceIdentity(face_width=-10)
    with pytest.raises(ValueError, match="nose_length"):
        FaceIdentity(nose_length=float("nan"))
    with pytest.raises(ValueError, match="smile"):
        FaceExpression(smile=1.5)
    with pytest.raises(ValueError, match="sad"):
        FaceExpression(sad=-0.1)
    with pytest.raises(ValueError, match="n_vertices"):
        synthetic_face(n_vertices=10)
    with pytest.raises(ValueError, match="n_vertices"):
        synthetic_face(n_vertices=2.5)
    with pytest.raises(ValueError, match="FaceIdentity"):
        synthetic_face(identity={"face_width": 140})
