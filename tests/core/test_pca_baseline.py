"""Depth images and the PCA baseline on surfaces with known depth."""

import numpy as np
import pytest

from facerecon.core.geometry.depth_image import DepthGrid, depth_image, fill_holes, sample_depth
from facerecon.core.recognition.metrics import rank_k_rate
from facerecon.core.recognition.pca_baseline import depth_features, fit_pca, pca_scores


def height_field_mesh(fn, x_range=(-70, 70), y_range=(-70, 110), step=3.0, jitter=0.0, rng=None):
    """A triangulated grid z = fn(x, y), optionally with jittered x-y vertex positions."""
    xs = np.arange(x_range[0], x_range[1] + 1e-9, step)
    ys = np.arange(y_range[0], y_range[1] + 1e-9, step)
    x, y = np.meshgrid(xs, ys)
    if jitter:
        x = x + rng.uniform(-jitter, jitter, x.shape)
        y = y + rng.uniform(-jitter, jitter, y.shape)
    v = np.column_stack([x.ravel(), y.ravel(), fn(x, y).ravel()])
    w = len(xs)
    i, j = np.meshgrid(np.arange(len(ys) - 1), np.arange(w - 1), indexing="ij")
    a = (i * w + j).ravel()
    f = np.concatenate([np.column_stack([a, a + 1, a + w + 1]), np.column_stack([a, a + w + 1, a + w])])
    return v, f


def test_a_plane_is_sampled_exactly_on_every_cell():
    plane = lambda x, y: 0.3 * x - 0.2 * y + 5.0  # noqa: E731
    v, f = height_field_mesh(plane, jitter=1.0, rng=np.random.default_rng(0))
    grid = DepthGrid()
    img = depth_image(v, f, grid)
    assert img.shape == (81, 61)
    x, y = grid.centres()
    assert not np.isnan(img).any()
    np.testing.assert_allclose(img, plane(x, y), atol=1e-9)


def test_the_front_most_of_two_layers_wins_and_uncovered_cells_are_nan():
    back = height_field_mesh(lambda x, y: np.full_like(x, -10.0), x_range=(-30, 30), y_range=(-30, 30))
    front = height_field_mesh(lambda x, y: np.full_like(x, 4.0), x_range=(0, 30), y_range=(-30, 30))
    v = np.vstack([back[0], front[0]])
    f = np.vstack([back[1], front[1] + len(back[0])])
    img = depth_image(v, f, DepthGrid())
    x, y = DepthGrid().centres()
    inside = (np.abs(x) <= 30) & (np.abs(y) <= 30)
    assert np.isnan(img[~inside]).all()
    np.testing.assert_allclose(img[inside & (x > 0)], 4.0)
    np.testing.assert_allclose(img[inside & (x < 0)], -10.0)


def test_a_curved_surface_matches_its_height_function_to_interpolation_error():
    dome = lambda x, y: 40.0 - 0.004 * (x**2 + (y - 20) ** 2)  # noqa: E731
    v, f = height_field_mesh(dome, step=2.5)
    img = depth_image(v, f)
    x, y = DepthGrid().centres()
    # linear interpolation of a quadratic with |f''| = 0.008 errs by at most f'' * d^2 / 8 on a
    # triangle whose longest edge is d = 2.5 * sqrt(2): 0.0125 mm
    assert np.nanmax(np.abs(img - dome(x, y))) <= 0.0125 + 1e-9


def test_sampling_depth_images_under_points_interpolates_planes_exactly():
    planes = [lambda x, y: 0.3 * x - 0.2 * y + 5.0, lambda x, y: -0.1 * x + 0.4 * y]  # noqa: E731
    grid = DepthGrid()
    images = np.stack([depth_image(*height_field_mesh(fn), grid) for fn in planes])
    images[1, 40, 30] = np.nan  # a hole near (0, 20)
    rng = np.random.default_rng(4)
    pts = np.column_stack([rng.uniform(-59, 59, 200), rng.uniform(-59, 99, 200), rng.normal(size=200)])
    pts[:2, :2] = [[0.5, 20.5], [500.0, 0.0]]  # beside the hole; off the grid
    z = sample_depth(images, grid, pts)
    assert z.shape == (2, 200)
    np.testing.assert_allclose(z[0, 2:], planes[0](pts[2:, 0], pts[2:, 1]), atol=1e-9)
    assert np.isnan(z[1, 0]) and np.isnan(z[:, 1]).all() and not np.isnan(z[0, 0])
    np.testing.assert_allclose(z[1, 2:], planes[1](pts[2:, 0], pts[2:, 1]), atol=1e-9)


def test_holes_are_filled_from_the_nearest_covered_cell():
    img = np.array([[1.0, np.nan, 3.0], [np.nan, np.nan, np.nan], [7.0, 8.0, 9.0]])
    filled = fill_holes(img)
    assert not np.isnan(filled).any()
    assert filled[0, 1] in (1.0, 3.0) and filled[1, 0] in (1.0, 7.0) and filled[1, 1] == 8.0
    with pytest.raises(ValueError, match="empty"):
        fill_holes(np.full((2, 2), np.nan))


def test_a_face_outside_the_grid_is_a_clear_error():
    v, f = height_field_mesh(lambda x, y: 0 * x, x_range=(500, 520), y_range=(500, 520))
    with pytest.raises(ValueError, match="covers none"):
        depth_features([(v, f)])
    with pytest.raises(ValueError, match="spacing"):
        DepthGrid(spacing=0)


def _bump_face(params, rng, noise=0.1):
    """A toy 'face' height field: a dome with a nose-like bump whose size and place are ``params``."""
    h, cx, cy, s = params
    fn = lambda x, y: (20 - 0.003 * (x**2 + (y - 20) ** 2)  # noqa: E731
                       + h * np.exp(-((x - cx) ** 2 + (y - cy) ** 2) / (2 * s**2)))
    v, f = height_field_mesh(fn, step=3.0, jitter=0.8, rng=rng)
    v[:, 2] += rng.normal(0, noise, len(v))
    return v, f


def test_pca_recovers_a_low_rank_subspace():
    rng = np.random.default_rng(1)
    basis = np.linalg.qr(rng.normal(size=(500, 3)))[0].T  # 3 orthonormal directions
    x = 5.0 + rng.normal(size=(30, 3)) * [10, 5, 2] @ basis
    pca = fit_pca(x, n_components=40)
    assert pca.components.shape == (29, 500)  # capped at n - 1
    two = fit_pca(x, n_components=3)
    assert two.energy == pytest.approx(1.0)
    # the fitted subspace contains the true one
    np.testing.assert_allclose(np.linalg.norm(basis @ two.components.T, axis=1), 1.0, atol=1e-9)


def test_pca_nearest_neighbour_identifies_bump_faces():
    rng = np.random.default_rng(2)
    identities = [(rng.uniform(10, 25), rng.uniform(-15, 15), rng.uniform(-10, 30), rng.uniform(8, 15))
                  for _ in range(8)]
    gallery = depth_features([_bump_face(p, rng) for p in identities])
    probes = depth_features([_bump_face(p, rng) for p in identities for _ in range(2)])
    assert gallery.coverage.min() == 1.0
    pca = fit_pca(np.vstack([gallery.vectors, probes.vectors]), n_components=40)
    scores = pca_scores(pca, probes.vectors, gallery.vectors)
    labels = np.arange(8)
    assert scores.shape == (16, 8)
    assert rank_k_rate(scores, np.repeat(labels, 2), labels) == 1.0
    # shuffled labels must fail: the scores carry the identity, not the order
    assert rank_k_rate(scores, np.repeat(labels, 2), np.roll(labels, 1)) < 0.3
