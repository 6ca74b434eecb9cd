"""Laplacians and manifold harmonics against known spectra and exact identities."""

import numpy as np
import pytest

from facerecon.core.deformation import harmonics


def icosphere(level: int, radius: float = 1.0):
    """Subdivided icosahedron projected onto a sphere: a sphere-like mesh with a known spectrum."""
    t = (1 + 5**0.5) / 2
    v = np.array([[-1, t, 0], [1, t, 0], [-1, -t, 0], [1, -t, 0], [0, -1, t], [0, 1, t], [0, -1, -t],
                  [0, 1, -t], [t, 0, -1], [t, 0, 1], [-t, 0, -1], [-t, 0, 1]], float)
    f = np.array([[0, 11, 5], [0, 5, 1], [0, 1, 7], [0, 7, 10], [0, 10, 11], [1, 5, 9], [5, 11, 4],
                  [11, 10, 2], [10, 7, 6], [7, 1, 8], [3, 9, 4], [3, 4, 2], [3, 2, 6], [3, 6, 8],
                  [3, 8, 9], [4, 9, 5], [2, 4, 11], [6, 2, 10], [8, 6, 7], [9, 8, 1]])
    for _ in range(level):
        e = np.sort(np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]]), axis=1)
        uniq, inv = np.unique(e, axis=0, return_inverse=True)
        mid = (len(v) + np.arange(len(uniq)))[inv.ravel()].reshape(3, -1).T
        v = np.vstack([v, (v[uniq[:, 0]] + v[uniq[:, 1]]) / 2])
        a, b, c = f.T
        ab, bc, ca = mid.T
        f = np.concatenate([np.stack(x, 1) for x in ([a, ab, ca], [b, bc, ab], [c, ca, bc], [ab, bc, ca])])
    return radius * v / np.linalg.norm(v, axis=1)[:, None], f


def grid(nx=12, ny=10, h=1.0, bump=0.0):
    """A triangulated open height-field patch (has a boundary)."""
    x, y = np.meshgrid(np.arange(nx) * h, np.arange(ny) * h)
    z = bump * np.exp(-((x - x.mean()) ** 2 + (y - y.mean()) ** 2) / (0.1 * (nx * h) ** 2))
    v = np.stack([x.ravel(), y.ravel(), z.ravel()], 1)
    idx = np.arange(nx * ny).reshape(ny, nx)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel(), idx[1:, :-1].ravel()
    return v, np.concatenate([np.stack([a, b, c], 1), np.stack([a, c, d], 1)])


@pytest.fixture(scope="module")
def sphere():
    return icosphere(3, radius=2.0)  # 642 vertices: the sparse (eigsh) path


def test_sphere_spectrum_matches_spherical_harmonics(sphere):
    v, f = sphere
    mh = harmonics.manifold_harmonics(v, f, 16, "symmetric")
    # degrees l = 0, 1, 2, 3 with multiplicities 1, 3, 5, 7 and eigenvalues l(l+1)/r^2
    expected = np.repeat([l * (l + 1) / 4.0 for l in range(4)], [1, 3, 5, 7])
    np.testing.assert_allclose(mh.eigenvalues, expected, rtol=0.02, atol=1e-8)
    # the degree-1 eigenspace is spanned by the coordinate functions x, y, z
    coeff, *_ = np.linalg.lstsq(v, mh.bases[:, 1:4], rcond=None)
    np.testing.assert_allclose(v @ coeff, mh.bases[:, 1:4], atol=1e-3 * np.abs(mh.bases[:, 1:4]).max())
    # a gap separates the degrees: the l = 3 cluster is far from l = 2 and l = 4
    assert mh.eigenvalues[8] < 0.6 * mh.eigenvalues[9]


def test_bases_are_mass_orthonormal_for_every_weight(sphere):
    v, f = sphere
    for weight in harmonics.WEIGHTS:
        mh = harmonics.manifold_harmonics(v, f, 12, weight)
        gram = mh.bases.T @ (mh.mass[:, None] * mh.bases)
        np.testing.assert_allclose(gram, np.eye(12), atol=1e-8, err_msg=weight)
        assert np.all(np.diff(mh.eigenvalues) >= -1e-9)
        assert mh.eigenvalues[0] == pytest.approx(0.0, abs=1e-8)


def test_symmetric_weight_is_vallet_levy_matrix():
    v, f = grid(6, 5, bump=1.5)
    K, M = harmonics.laplacian(v, f, "symmetric")
    area = M.diagonal()
    np.testing.assert_allclose(area.sum(), harmonics.mixed_areas(v, f).sum())
    from facerecon.core.geometry.mesh import face_areas
    np.testing.assert_allclose(area.sum(), face_areas(v, f).sum(), rtol=1e-12)
    sym = K.toarray() / np.sqrt(np.outer(area, area))
    # off-diagonal entries are -(cot a + cot b) / (2 sqrt(A_i A_j)): check one interior edge by hand
    i, j = 7, 8
    tris = [t for t in f if i in t and j in t]
    cots = []
    for t in tris:
        k = [q for q in t if q not in (i, j)][0]
        u, w = v[i] - v[k], v[j] - v[k]
        cots.append(u @ w / np.linalg.norm(np.cross(u, w)))
    assert len(tris) == 2
    assert sym[i, j] == pytest.approx(-sum(cots) / (2 * np.sqrt(area[i] * area[j])))
    # same eigenvalues as the generalised problem
    mh = harmonics.manifold_harmonics(v, f, 10, "symmetric")
    np.testing.assert_allclose(np.linalg.eigvalsh(sym)[:10], mh.eigenvalues, atol=1e-9)


def test_low_pass_with_all_bases_returns_the_input():
    v, f = grid(9, 8, bump=2.0)
    colours = np.random.default_rng(0).random((len(v), 3))
    for weight in harmonics.WEIGHTS:
        mh = harmonics.manifold_harmonics(v, f, len(v), weight)
        np.testing.assert_allclose(mh.low_pass(v), v, atol=1e-9)
        np.testing.assert_allclose(mh.low_pass(colours), colours, atol=1e-9)
        low, high = mh.split(v, 10)
        np.testing.assert_allclose(low + high, v)


def test_low_pass_keeps_position_and_smooths():
    v, f = grid(20, 18, bump=3.0)
    rng = np.random.default_rng(1)
    noisy = v + rng.normal(scale=0.2, size=v.shape)
    mh = harmonics.manifold_harmonics(noisy, f, 40, "symmetric")
    low = mh.low_pass(noisy)
    np.testing.assert_allclose(low.mean(0), noisy.mean(0), atol=0.05)  # constants are kept
    interior = np.all((v[:, :2] > 2) & (v[:, :2] < [17, 15]), axis=1)
    # the filtered surface is closer to the clean one than the noisy input is
    assert np.abs(low - v)[interior, 2].mean() < 0.5 * np.abs(noisy - v)[interior, 2].mean()
    # the transform is invertible on the span of the bases
    c = mh.transform(noisy)
    np.testing.assert_allclose(mh.inverse(c), low)


def test_sparse_and_dense_solvers_agree(sphere):
    v, f = sphere
    sparse = harmonics.manifold_harmonics(v, f, 9)
    dense = harmonics.manifold_harmonics(v, f, 200)  # >= 20 % of N: dense path
    np.testing.assert_allclose(sparse.eigenvalues, dense.eigenvalues[:9], rtol=1e-7, atol=1e-10)
    np.testing.assert_allclose(sparse.low_pass(v), dense.low_pass(v, 9), atol=1e-8)


def test_bad_input():
    v, f = grid(5, 5)
    with pytest.raises(ValueError, match="25 vertices"):
        harmonics.manifold_harmonics(v, f, 26)
    with pytest.raises(ValueError, match="at least 1"):
        harmonics.manifold_harmonics(v, f, 0)
    with pytest.raises(ValueError, match="unknown Laplacian weight"):
        harmonics.laplacian(v, f, "heat")
    extra = np.vstack([v, [[100.0, 100.0, 0.0]]])
    with pytest.raises(ValueError, match="1 isolated vertice"):
        harmonics.manifold_harmonics(extra, f, 5)
    mh = harmonics.manifold_harmonics(v, f, 5)
    with pytest.raises(ValueError, match="25 vertices"):
        mh.low_pass(np.zeros((24, 3)))


def test_disconnected_mesh_has_one_zero_eigenvalue_per_piece():
    v, f = grid(6, 6)
    v2 = np.vstack([v, v + [20.0, 0, 0]])
    f2 = np.vstack([f, f + len(v)])
    mh = harmonics.manifold_harmonics(v2, f2, 6)
    assert mh.components == 2
    np.testing.assert_allclose(mh.eigenvalues[:2], 0.0, atol=1e-9)
    assert mh.eigenvalues[2] > 1e-3
    # with both constants the low-pass keeps each piece's position
    low = mh.low_pass(v2, 2)
    np.testing.assert_allclose(low[: len(v)].mean(0), v.mean(0), atol=1e-9)
    np.testing.assert_allclose(low[len(v):].mean(0), v.mean(0) + [20, 0, 0], atol=1e-9)
    with pytest.raises(ValueError, match="2 disconnected pieces"):
        mh.low_pass(v2, 1)
