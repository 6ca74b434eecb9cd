"""Coherent point drift: rigid+scale, nonrigid and the combined model on data with known answers."""

import tracemalloc

import numpy as np
import pytest

from facerecon.core.geometry import rigid
from facerecon.core.registration import cpd


def height_field(nx=26, ny=30):
    """A face-sized smooth surface with a nose-like bump, as a point set (mm)."""
    u, v = np.meshgrid(np.linspace(-60, 60, nx), np.linspace(-80, 80, ny))
    z = 40 * np.exp(-(u**2 / 2500 + v**2 / 4000)) + 15 * np.exp(-(u**2 / 100 + v**2 / 400))
    return np.stack([u.ravel(), v.ravel(), z.ravel()], 1)


def bumps(Y):
    """A smooth local field (cheeks out, a dent below the nose) with its similarity part removed."""
    def g(c, r):
        return np.exp(-np.sum((Y[:, :2] - np.asarray(c)) ** 2, 1) / (2 * r * r))

    f = np.zeros_like(Y)
    f[:, 2] = 4 * g([30, -20], 15) + 4 * g([-30, -20], 15) - 3 * g([0, -50], 12)
    return cpd.separate_similarity(Y, f, 1.0, np.eye(3), np.zeros(3))[3]


POSE = (rigid.euler_xyz(10, -15, 8), np.array([5.0, -3.0, 12.0]), 1.1)


@pytest.fixture(scope="module")
def data():
    Y = height_field()
    field = bumps(Y)
    R, t, s = POSE
    X = rigid.apply(Y + field, R, t, s)
    perm = np.random.default_rng(3).permutation(len(X))
    return Y, field, X, perm


def test_rigid_with_scale_recovers_similarity(data):
    Y, _, _, perm = data
    R, t, s = POSE
    X = rigid.apply(Y, R, t, s)[perm]
    X[:40] = np.random.default_rng(0).uniform(-100, 100, (40, 3))  # 5 % outliers
    res = cpd.rigid_cpd(X, Y)
    assert res.scale == pytest.approx(s, rel=1e-3)
    assert rigid.rotation_angle_deg(res.rotation, R) < 0.1
    np.testing.assert_allclose(res.translation, t, atol=0.1)
    kept = np.ones(len(Y), bool)
    kept[perm[:40]] = False  # reference points whose scan partner became an outlier
    assert np.mean(perm[res.correspondence][kept] == np.arange(len(Y))[kept]) > 0.99
    assert res.converged


def test_a_reference_point_far_from_the_scan_gets_its_nearest_scan_point(data):
    """Once sigma2 is small, a reference point far from every scan point has a posterior of 0
    everywhere: its correspondence is its nearest scan point, whatever the scan's point order."""
    Y, _, _, perm = data
    far = np.vstack([Y, [[3.7, 11.3, 150.0], [90.0, -110.0, 0.0]]])  # two points no scan point is near
    answers = []
    for order in (np.arange(len(Y)), perm):
        X = Y[order]
        res = cpd.rigid_cpd(X, far)
        assert (res.correspondence_probability[-2:] == 0.0).all()
        nearest = np.argmin(np.linalg.norm(X[None, :, :] - res.transformed[-2:, None, :], axis=2), axis=1)
        np.testing.assert_array_equal(res.correspondence[-2:], nearest)
        answers.append(X[res.correspondence])
    np.testing.assert_array_equal(answers[0], answers[1])


def test_rigid_without_scale_keeps_unit_scale(data):
    Y, _, _, perm = data
    R, t, _ = POSE
    res = cpd.rigid_cpd(rigid.apply(Y, R, t)[perm], Y, with_scale=False)
    assert res.scale == pytest.approx(1.0, abs=1e-12)
    assert rigid.rotation_angle_deg(res.rotation, R) < 0.05


def test_combined_model_recovers_similarity_and_field(data):
    Y, field, X, perm = data
    R, t, s = POSE
    res = cpd.similarity_nonrigid_cpd(X[perm], Y, beta=0.5, lam=10.0)
    assert abs(res.scale / s - 1) < 0.01
    assert rigid.rotation_angle_deg(res.rotation, R) < 0.5
    rms = np.sqrt(np.mean(np.sum((res.displacement - field) ** 2, 1)))
    assert rms < 0.1 * np.sqrt(np.mean(np.sum(field**2, 1)))
    np.testing.assert_allclose(res.transformed, X, atol=0.05)


def test_nonrigid_follows_a_bend(data):
    Y, _, _, perm = data
    bent = Y.copy()
    bent[:, 2] += 0.004 * Y[:, 1] ** 2  # bend the surface along y
    res = cpd.nonrigid_cpd(bent[perm], Y, beta=1.0, lam=2.0)
    assert np.sqrt(np.mean(np.sum((res.transformed - bent) ** 2, 1))) < 0.2
    np.testing.assert_array_equal(res.rotation, np.eye(3))  # no rotation in this model


def test_low_rank_matches_exact(data):
    Y, field, X, perm = data
    exact = cpd.similarity_nonrigid_cpd(X[perm], Y, rank=0)
    low = cpd.similarity_nonrigid_cpd(X[perm], Y, rank=60)
    assert np.abs(low.transformed - exact.transformed).max() < 0.5
    for res in (exact, low):
        assert np.sqrt(np.mean(np.sum((res.displacement - field) ** 2, 1))) < 0.2
    Q, lam = cpd.kernel_eigs(Y / 60.0, 0.5, 40)
    G = cpd.gaussian_kernel(Y / 60.0, 0.5)
    exact_lam = np.linalg.eigvalsh(G)[::-1][:40]
    np.testing.assert_allclose(lam[:10], exact_lam[:10], rtol=1e-6)
    np.testing.assert_allclose(Q.T @ Q, np.eye(40), atol=1e-8)


def test_units_mm_against_metres(data):
    """A scan in metres against a reference in mm: only the scale changes."""
    Y, field, X, perm = data
    R, t, s = POSE
    res = cpd.similarity_nonrigid_cpd(X[perm] / 1000.0, Y)
    assert res.scale == pytest.approx(s / 1000.0, rel=0.01)
    assert rigid.rotation_angle_deg(res.rotation, R) < 0.5
    assert np.sqrt(np.mean(np.sum((res.displacement - field) ** 2, 1))) < 0.2  # field in mm


def test_e_step_is_chunked_and_exact():
    rng = np.random.default_rng(5)
    X, Y = rng.normal(size=(3000, 3)), rng.normal(size=(2500, 3))
    whole = cpd.e_step(X, Y, 0.3, 0.1, memory_mb=1e4)
    tracemalloc.start()
    parts = cpd.e_step(X, Y, 0.3, 0.1, memory_mb=4.0)
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert peak < 20e6  # the full posterior would be 60 MB, an M x N x D difference 180 MB
    for a, b in [(whole.P1, parts.P1), (whole.Pt1, parts.Pt1), (whole.PX, parts.PX)]:
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-14)
    np.testing.assert_array_equal(whole.best, parts.best)
    # against the dense formula
    d2 = ((Y[:, None, :] - X[None, :, :]) ** 2).sum(-1)
    c = (2 * np.pi * 0.3) ** 1.5 * 0.1 / 0.9 * 2500 / 3000
    P = np.exp(-d2 / 0.6)
    P /= P.sum(0) + c
    np.testing.assert_allclose(parts.P1, P.sum(1), rtol=1e-9)
    np.testing.assert_array_equal(parts.best, P.argmax(1))


def test_bad_input(data):
    Y = data[0]
    with pytest.raises(ValueError, match="outlier weight"):
        cpd.rigid_cpd(Y, Y, w=1.0)
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        cpd.rigid_cpd(Y[:, :2], Y)
    with pytest.raises(ValueError, match="coincide"):
        cpd.rigid_cpd(np.ones((10, 3)), Y)
    with pytest.raises(ValueError, match="beta and lambda"):
        cpd.nonrigid_cpd(Y, Y, beta=0.0)
    with pytest.raises(ValueError, match="NaN"):
        cpd.rigid_cpd(np.full((5, 3), np.nan), Y)
