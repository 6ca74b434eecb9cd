"""Multiscale deformation recovery: known fields and poses, metrics, recognition plumbing, bad input."""

import numpy as np
import pytest

from facerecon.core.deformation import deformation
from facerecon.core.face import synthetic
from facerecon.core.geometry import rigid
from facerecon.core.geometry.mesh import vertex_normals
from facerecon.core.recognition import metrics
from facerecon.core.registration import cpd

SIMILARITY = (1.08, rigid.euler_xyz(8, -12, 5), np.array([3.0, -2.0, 10.0]))


@pytest.fixture(scope="module")
def face():
    """A synthetic face (about 1000 vertices, mm, canonical frame)."""
    f = synthetic.synthetic_face(n_vertices=1000)
    return f.vertices, f.faces


def cheek_field(V, F):
    """A smooth known field: both cheeks out by 3 mm and the brow by 2 mm, along the normals."""
    def g(c, r):
        return np.exp(-np.sum((V[:, :2] - np.asarray(c)) ** 2, 1) / (2 * r * r))

    amp = 3 * g([35, -15], 14) + 3 * g([-35, -15], 14) + 2 * g([0, 45], 18)
    return amp[:, None] * vertex_normals(V, F)


@pytest.fixture(scope="module")
def deformed_scan(face):
    """The face deformed by the field, moved by the similarity, vertices shuffled.

    Returns the scan and the truth with the field's own best-fit similarity moved into the pose
    (the split that ``recover_deformation`` reports, see ``cpd.separate_similarity``)."""
    V, F = face
    field = cheek_field(V, F)
    s, R, t = SIMILARITY
    perm = np.random.default_rng(7).permutation(len(V))
    inv = np.argsort(perm)
    X = rigid.apply(V + field, R, t, s)[perm]
    true_s, true_R, true_t, true_field = cpd.separate_similarity(V, field, s, R, t)
    return X, inv[F], perm, (true_s, true_R, true_t, true_field)


@pytest.mark.parametrize("method", ["cpd-mm", "cpd"])
def test_recovers_known_similarity_and_field(face, deformed_scan, method):
    V, F = face
    X, Fx, perm, (s, R, t, field) = deformed_scan
    assert np.sqrt(np.mean(np.sum(field**2, 1))) > 0.6  # a field worth recovering
    res = deformation.recover_deformation(V, F, X, Fx, method=method, bases=30)
    assert abs(res.scale / s - 1) < 0.01
    assert rigid.rotation_angle_deg(res.rotation, R) < 0.5
    assert np.sqrt(np.mean(np.sum((res.deformation - field) ** 2, 1))) < 0.5
    np.testing.assert_allclose(res.deformation, res.low_frequency + res.high_frequency)
    np.testing.assert_allclose(res.reconstructed, V + res.deformation)
    # the reconstruction lands on the scan, each reference vertex at its own scan vertex
    np.testing.assert_allclose(res.reconstructed_scan, rigid.apply(res.reconstructed, res.rotation,
                                                                    res.translation, res.scale))
    assert np.mean(perm[res.correspondence] == np.arange(len(V))) > 0.9
    assert res.repetition_rate < 0.02
    err = deformation.distance_error(res.reconstructed_scan, X, Fx, truth=X[np.argsort(perm)])
    assert err.rms < 0.5 * s


def test_icp_baseline_on_a_rigidly_moved_face(face):
    V, F = face
    R, t = rigid.euler_xyz(3, -4, 2), np.array([2.0, 1.0, -3.0])
    res = deformation.recover_deformation(V, F, rigid.apply(V, R, t), F, method="icp")
    assert res.scale == 1.0
    assert rigid.rotation_angle_deg(res.rotation, R) < 0.05
    assert np.abs(res.deformation).max() < 0.05
    assert res.repetition_rate == 0.0
    np.testing.assert_array_equal(res.correspondence, np.arange(len(V)))


def test_scan_in_metres_against_reference_in_mm(face, deformed_scan):
    V, F = face
    X, Fx, _, (s, R, _, field) = deformed_scan
    res = deformation.recover_deformation(V, F, X / 1000.0, Fx, method="cpd-mm", bases=30)
    assert res.scale == pytest.approx(s / 1000.0, rel=0.01)
    assert rigid.rotation_angle_deg(res.rotation, R) < 0.5
    assert np.sqrt(np.mean(np.sum((res.deformation - field) ** 2, 1))) < 0.5  # in the reference's mm
    with pytest.raises(ValueError, match="ICP has no scale"):
        deformation.recover_deformation(V, F, X / 1000.0, Fx, method="icp")
    # the 3-D surface fit too answers the same in metres as in millimetres
    in_m = deformation.recover_deformation(V, F, X / 1000.0, Fx, method="cpd")
    in_mm = deformation.recover_deformation(V, F, X, Fx, method="cpd")
    np.testing.assert_allclose(in_m.deformation, in_mm.deformation, atol=0.01)
    assert in_m.scale == pytest.approx(in_mm.scale / 1000.0, rel=1e-4)


def test_scan_clutter_is_dropped_and_indices_kept(face, deformed_scan):
    """Isolated scan vertices and a small loose piece are ignored; correspondences index the scan given."""
    V, F = face
    X, Fx, perm, _ = deformed_scan
    island = np.array([[300.0, 0, 0], [301, 0, 0], [300, 1, 0]])
    lone = np.array([[0.0, 0.0, 500.0]])
    X2 = np.vstack([lone, X, island])
    F2 = np.vstack([Fx + 1, [[len(X) + 1, len(X) + 2, len(X) + 3]]])
    res = deformation.recover_deformation(V, F, X2, F2, method="cpd-mm", bases=30)
    assert res.correspondence.min() >= 1 and res.correspondence.max() <= len(X)
    assert np.mean(perm[res.correspondence - 1] == np.arange(len(V))) > 0.9


def test_bad_input(face):
    V, F = face
    with pytest.raises(ValueError, match="bases requested"):
        deformation.recover_deformation(V, F, V, F, bases=len(V) + 1)
    with pytest.raises(ValueError, match="isolated"):
        deformation.recover_deformation(np.vstack([V, [[0, 0, 300.0]]]), F, V, F)
    two = np.vstack([V, V + [400.0, 0, 0]])
    two_f = np.vstack([F, F + len(V)])
    with pytest.raises(ValueError, match="2 disconnected pieces"):
        deformation.recover_deformation(two, two_f, V, F, bases=1)
    with pytest.raises(ValueError, match="unknown method"):
        deformation.recover_deformation(V, F, V, F, method="tps")
    with pytest.raises(ValueError, match="unknown field"):
        deformation.recover_deformation(V, F, V, F, field="free")
    with pytest.raises(ValueError, match="unknown Laplacian weight"):
        deformation.recover_deformation(V, F, V, F, weight="heat")
    with pytest.raises(ValueError, match="faces"):
        deformation.recover_deformation(V, F[:, :2], V, F)


def test_repetition_rate_counts_shared_scan_points():
    # scan points 0 and 2 are chosen twice or more, 1 and 3 once, 4 never
    assert deformation.repetition_rate([0, 0, 1, 2, 2, 2, 3], 5) == pytest.approx(0.5)
    assert deformation.repetition_rate([3, 1, 0], 4) == 0.0
    with pytest.raises(ValueError, match="scan has 3"):
        deformation.repetition_rate([0, 3], 3)


def test_distance_error_splits_normal_and_tangential():
    # the scan is the plane z = 0 (normal +z)
    x, y = np.meshgrid(np.arange(5.0), np.arange(5.0))
    V = np.stack([x.ravel(), y.ravel(), np.zeros(25)], 1)
    idx = np.arange(25).reshape(5, 5)
    F = np.concatenate([np.stack([idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()], 1),
                        np.stack([idx[:-1, :-1].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()], 1)])
    truth = np.array([[1.0, 1.0, 0.0], [2.5, 2.0, 0.0]])
    recon = truth + [[0.3, 0.4, 0.2], [0.0, 0.0, -0.5]]
    err = deformation.distance_error(recon, V, F, truth)
    np.testing.assert_allclose(err.normal, [0.2, -0.5])
    np.testing.assert_allclose(err.tangential, [0.5, 0.0])
    surf = deformation.distance_error(recon, V, F)  # without truth only the normal part is seen
    np.testing.assert_allclose(surf.normal, [0.2, -0.5])
    np.testing.assert_allclose(surf.tangential, 0.0, atol=1e-12)


def test_fields_as_recognition_features():
    """Scores between fields feed the shared CMC / ROC metrics: the own identity ranks first."""
    rng = np.random.default_rng(0)
    people = rng.normal(scale=3.0, size=(6, 200, 3))  # one identity field per person
    gallery = people + rng.normal(scale=0.3, size=people.shape)
    probes = people + rng.normal(scale=0.3, size=people.shape)
    scores = deformation.field_scores(probes, gallery)
    assert scores.shape == (6, 6)
    assert scores[2, 4] == pytest.approx(deformation.field_distance(probes[2], gallery[4]))
    labels = np.arange(6)
    assert metrics.cmc(scores, labels, labels)[0] == 1.0
    with pytest.raises(ValueError, match="one reference"):
        deformation.field_scores(probes[:, :100], gallery)


def test_transfer_points_follows_the_mesh(face):
    V, F = face
    field = cheek_field(V, F)
    mids = (V[F[:10, 0]] + V[F[:10, 1]] + V[F[:10, 2]]) / 3
    moved = deformation.transfer_points(mids, V, F, V + field)
    expected = ((V + field)[F[:10, 0]] + (V + field)[F[:10, 1]] + (V + field)[F[:10, 2]]) / 3
    np.testing.assert_allclose(moved, expected, atol=1e-9)


def test_a_face_bent_onto_a_sphere_or_a_plane_is_refused_a_face_onto_a_face_is_not():
    ref = synthetic.synthetic_face(n_vertices=300)
    other = synthetic.synthetic_face(synthetic.random_identity(np.random.default_rng(4)),
                                     synthetic.FaceExpression(smile=0.8), n_vertices=500)
    options = dict(method="cpd", max_iterations=10)
    res = deformation.recover_deformation(ref.vertices, ref.faces, other.vertices, other.faces, **options)
    assert deformation.check_plausible(res, ref.vertices, other.vertices, other.faces) < deformation.MAX_PLACED_GAP
    for v, f in (synthetic.sphere_mesh(n=12, center=(0, 0, -80)), synthetic.plane_mesh(n=16, z=-20)):
        res = deformation.recover_deformation(ref.vertices, ref.faces, v, f, **options)
        with pytest.raises(ValueError, match="does not look like the reference's kind of surface"):
            deformation.check_plausible(res, ref.vertices, v, f)
