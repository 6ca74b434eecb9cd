"""Deformation recovery when the scan covers only part of the reference: known similarity, known answer."""

import numpy as np
import pytest

from facerecon.core.deformation import deformation, overlap
from facerecon.core.face import synthetic
from facerecon.core.geometry import rigid
from facerecon.core.geometry.mesh import submesh, vertex_normals
from facerecon.core.registration import cpd
from facerecon.evaluation import scanner

SIMILARITY = (1.06, rigid.euler_xyz(6, -10, 4), np.array([4.0, -6.0, 15.0]))


@pytest.fixture(scope="module")
def face():
    f = synthetic.synthetic_face(n_vertices=1500)
    return f.vertices, f.faces


def partial_scan(V, F, keep, noise=0.0, seed=0):
    """The reference's triangles whose corners ``keep`` marks, moved by SIMILARITY, vertices shuffled,
    then ``noise`` mm along z; returns the scan and, per reference vertex, its index in the scan (-1: cut)."""
    Vs, Fs, kept = submesh(V, F, keep[F].all(axis=1))
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(Vs))
    s, R, t = SIMILARITY
    X = rigid.apply(Vs, R, t, s)[perm]
    X[:, 2] += noise * rng.normal(size=len(X))
    where = np.full(len(V), -1)
    where[kept[perm]] = np.arange(len(X))
    return X, np.argsort(perm)[Fs], where


@pytest.mark.parametrize("method", ["cpd-mm", "cpd"])
def test_scan_missing_30_percent_of_the_reference(face, method):
    """A third of the face (the left cheek and side) is not in the scan: the similarity is still exact."""
    V, F = face
    keep = V[:, 0] < np.quantile(V[:, 0], 0.7)
    X, Fx, where = partial_scan(V, F, keep, noise=0.05)
    s, R, t = SIMILARITY
    res = deformation.recover_deformation(V, F, X, Fx, method=method, bases=30)
    assert res.scale == pytest.approx(s, rel=0.005)
    np.testing.assert_allclose(res.translation, t, atol=0.5)
    assert rigid.rotation_angle_deg(res.rotation, R) < 0.3
    assert res.counterpart_share == pytest.approx(np.mean(where >= 0), abs=0.05)
    # the vertices in the scan end at their true place (CPD-MM's low-pass shapes of the two
    # overlaps differ at their borders, which costs it accuracy there: README, Fig. 7)
    seen = where >= 0
    err = np.linalg.norm(res.reconstructed_scan[seen] - rigid.apply(V[seen], R, t, s), axis=1)
    assert np.sqrt(np.mean(err**2)) < (0.1 if method == "cpd" else 1.5)
    assert res.converged and res.iterations < 80  # both EMs stop on their criterion, far below the cap (2 x 150)


def test_scan_larger_than_the_reference(face):
    """The reverse: the reference is the centre of the face, the scan all of it (extra surface)."""
    V, F = face
    centre = np.linalg.norm(V[:, :2] - V[:, :2].mean(0), axis=1) < np.quantile(
        np.linalg.norm(V[:, :2] - V[:, :2].mean(0), axis=1), 0.7)
    Vr, Fr, _ = submesh(V, F, centre[F].all(axis=1))
    X, Fx, _ = partial_scan(V, F, np.ones(len(V), bool), seed=1)
    s, R, t = SIMILARITY
    res = deformation.recover_deformation(Vr, Fr, X, Fx, method="cpd")
    assert res.scale == pytest.approx(s, rel=0.005)
    np.testing.assert_allclose(res.translation, t, atol=0.5)
    assert res.counterpart_share > 0.95


def test_range_scan_of_a_deformed_face_keeps_the_similarity(face):
    """A front range scan (sides missing) of the face with a bump along its normals."""
    V, F = face
    bump = 2.5 * np.exp(-np.sum((V - V[np.argmax(V[:, 2])] - [25, -20, 0]) ** 2, 1) / (2 * 15.0**2))
    field = bump[:, None] * vertex_normals(V, F)
    Vs, Fs = scanner.range_scan(V + field, F, spacing=2.5)
    s, R, t = SIMILARITY
    res = deformation.recover_deformation(V, F, rigid.apply(Vs, R, t, s), Fs, method="cpd")
    true_s, true_R, true_t, _ = cpd.separate_similarity(V, field, s, R, t, weights=res.has_counterpart)
    assert res.scale == pytest.approx(true_s, rel=0.01)
    assert rigid.rotation_angle_deg(res.rotation, true_R) < 1.0
    truth = rigid.apply(V + field, R, t, s)
    seen = res.has_counterpart
    assert 0.5 < seen.mean() < 1.0
    err = np.linalg.norm(res.reconstructed_scan[seen] - truth[seen], axis=1)
    assert np.sqrt(np.mean(err**2)) < 0.5


def test_mixing_weights_in_the_e_step():
    """Per-centroid mixing weights enter the posterior as the dense formula says."""
    rng = np.random.default_rng(2)
    X, Y = rng.normal(size=(300, 3)), rng.normal(size=(200, 3))
    a = rng.uniform(0.2, 2.0, 200)
    a *= 200 / a.sum()
    post = cpd.e_step(X, Y, 0.4, 0.2, mixing=a, memory_mb=0.1)
    d2 = ((Y[:, None, :] - X[None, :, :]) ** 2).sum(-1)
    c = (2 * np.pi * 0.4) ** 1.5 * 0.2 / 0.8 * 200 / 300
    P = a[:, None] * np.exp(-d2 / 0.8)
    P /= P.sum(0) + c
    np.testing.assert_allclose(post.P1, P.sum(1), rtol=1e-9)
    np.testing.assert_allclose(post.PX, P @ X, rtol=1e-9)


def test_normal_field_moves_points_along_their_normals(face):
    V, F = face
    n = vertex_normals(V, F)
    target = V + 2.0 * np.exp(-np.sum((V[:, :2] - [20, -10]) ** 2, 1) / (2 * 20.0**2))[:, None] * n
    res = cpd.nonrigid_cpd(target, V, beta=0.5, lam=2.0, same_frame=True, normals=n)
    along = np.einsum("ij,ij->i", res.displacement, n)
    np.testing.assert_allclose(res.displacement, along[:, None] * n, atol=1e-9)
    np.testing.assert_allclose(res.displacement_at(V, n), res.displacement, atol=1e-3)  # low-rank: Nystrom
    assert np.sqrt(np.mean(np.sum((res.transformed - target) ** 2, 1))) < 0.2


def test_subsample_ignores_the_vertex_order(face):
    V, _ = face
    perm = np.random.default_rng(4).permutation(len(V))
    a = overlap.voxel_subsample(V, 400)
    b = overlap.voxel_subsample(V[perm], 400)
    assert 360 <= len(a) <= 440
    np.testing.assert_array_equal(np.sort(perm[b]), a)


def test_harmonic_extension_keeps_known_values_and_continues_a_linear_field():
    u, v = np.meshgrid(np.arange(12.0), np.arange(10.0))
    V = np.stack([u.ravel(), v.ravel(), np.zeros(u.size)], 1)
    idx = np.arange(u.size).reshape(u.shape)
    F = np.concatenate([np.stack([idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()], 1),
                        np.stack([idx[:-1, :-1].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()], 1)])
    values = np.stack([V[:, 0], 2 * V[:, 1] - 3, np.zeros(len(V))], 1)
    known = (V[:, 0] < 2) | (V[:, 0] > 9) | (V[:, 1] < 2) | (V[:, 1] > 7)
    out = overlap.harmonic_extension(V, F, np.where(known[:, None], values, 0.0), known)
    np.testing.assert_allclose(out[known], values[known])
    np.testing.assert_allclose(out, values, atol=1e-3)
