"""The candidate grid of a surface (``Surface.prepare_for_queries``): the same closest points as
brute force over every triangle, ties to the lowest triangle id, the tree for points outside it."""

import numpy as np
import pytest

from facerecon.core.geometry import surface as surface_module
from facerecon.core.geometry.surface import Surface, closest_on_triangles
from facerecon.core.registration.icp import partial_icp


def height_field(n=20, seed=0, noise=0.3):
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.linspace(-50, 50, n), np.linspace(-60, 60, n))
    z = 25 * np.exp(-(x**2 + y**2) / 700) + rng.normal(scale=noise, size=x.shape)
    v = np.c_[x.ravel(), y.ravel(), z.ravel()]
    i = (np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None, :]).ravel()
    f = np.r_[np.c_[i, i + 1, i + n], np.c_[i + 1, i + n + 1, i + n]]
    return v, f


def brute_force(vertices, faces, points):
    """``(distances, triangle)``: every point against every triangle with the region method; the
    lowest triangle id among the equally near."""
    n, m = len(points), len(faces)
    a, b, c = (np.tile(vertices[faces[:, k]], (n, 1)) for k in range(3))
    _, d2 = closest_on_triangles(np.repeat(points, m, axis=0), a, b, c)
    d2 = d2.reshape(n, m)
    best = d2.min(axis=1)
    return np.sqrt(best), np.argmax(d2 == best[:, None], axis=1)


def points_near_and_far(vertices, rng, count=120):
    near = vertices[rng.integers(len(vertices), size=count)] + rng.normal(scale=1.5, size=(count, 3))
    on = vertices[rng.integers(len(vertices), size=20)]
    off = vertices[rng.integers(len(vertices), size=20)] + rng.normal(scale=15.0, size=(20, 3))
    far = rng.normal(size=(10, 3))
    return np.concatenate([near, on, off, 500.0 * far / np.linalg.norm(far, axis=1, keepdims=True)])


def test_grid_answers_are_the_brute_force_closest_points_near_and_far():
    v, f = height_field()
    gridded, plain = Surface(v, f), Surface(v, f)
    grid = gridded.prepare_for_queries()
    p = points_near_and_far(v, np.random.default_rng(1))
    inside = grid.locate(p)[0]
    assert 120 <= len(inside) < len(p)  # the near points from the grid, the far ones from the tree
    dist, tri = brute_force(v, f, p)
    closest, d, t = gridded.closest_points(p)
    np.testing.assert_array_equal(d, dist)
    np.testing.assert_array_equal(d, plain.closest_points(p)[1])
    np.testing.assert_array_equal(t, tri)
    np.testing.assert_allclose(np.linalg.norm(p - closest, axis=1), d, atol=1e-9 * gridded.diagonal)
    # seeded with a wrong triangle as the hint (as SurfaceWalker.exact seeds it): the same answers
    hint = np.random.default_rng(2).integers(len(f), size=len(p))
    _, dh, th = gridded.closest_points(p, hint=hint)
    np.testing.assert_array_equal(dh, dist)
    np.testing.assert_array_equal(th, tri)


def test_ties_go_to_the_lowest_triangle_id_in_any_face_order():
    """A flat grid: points above vertices and edge midpoints are equally near to every triangle
    around them; the answer is the lowest id, whichever order the faces come in, with the grid
    or without."""
    v, f = height_field(n=12, noise=0.0)
    v[:, 2] = 0.0
    rng = np.random.default_rng(3)
    edges = f[rng.integers(len(f), size=30)][:, :2]
    above = np.concatenate([v[rng.integers(len(v), size=30)], 0.5 * (v[edges[:, 0]] + v[edges[:, 1]])])
    above[:, 2] = rng.uniform(0.0, 4.0, size=len(above))
    for order in (np.arange(len(f)), rng.permutation(len(f))):
        faces = f[order]
        s = Surface(v, faces)
        grid = s.prepare_for_queries()
        assert len(grid.locate(above)[0]) == len(above)
        dist, tri = brute_force(v, faces, above)
        _, d, t = s.closest_points(above)
        np.testing.assert_array_equal(d, dist)
        np.testing.assert_array_equal(t, tri)
        np.testing.assert_allclose(d, above[:, 2], atol=1e-12)
        np.testing.assert_array_equal(Surface(v, faces).closest_points(above)[2], tri)  # the tree: the same rule


def test_any_vertex_order_gives_the_same_distances():
    v, f = height_field(seed=4)
    rng = np.random.default_rng(4)
    p = points_near_and_far(v, rng)
    perm = rng.permutation(len(v))
    inverse = np.argsort(perm)
    s, t = Surface(v, f), Surface(v[perm], inverse[f])
    s.prepare_for_queries()
    t.prepare_for_queries()
    np.testing.assert_array_equal(s.closest_points(p)[1], t.closest_points(p)[1])


def test_points_outside_a_narrow_grid_fall_back_to_the_tree():
    v, f = height_field(seed=5)
    s = Surface(v, f)
    grid = s.prepare_for_queries(band=0.2 * s.cover)
    p = points_near_and_far(v, np.random.default_rng(5))
    inside = grid.locate(p)[0]
    assert 0 < len(inside) < 0.8 * len(p)
    dist, tri = brute_force(v, f, p)
    _, d, t = s.closest_points(p)
    np.testing.assert_array_equal(d, dist)
    np.testing.assert_array_equal(t, tri)  # the proxy tree keeps equally near triangles too: the lowest id


def test_partial_icp_is_the_same_with_the_grid():
    v, f = height_field(n=24, seed=6)
    rng = np.random.default_rng(6)
    probe = v[rng.choice(len(v), 300, replace=False)] + rng.normal(scale=0.1, size=(300, 3))
    angle = np.radians(3.0)
    r = np.array([[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]])
    probe = probe @ r.T + [1.0, -1.5, 0.5]
    gridded = Surface(v, f)
    gridded.prepare_for_queries()
    for p_rate in (0.7, "auto"):
        a, b = partial_icp(probe, Surface(v, f), p_rate), partial_icp(probe, gridded, p_rate)
        assert a.rms == b.rms
        np.testing.assert_array_equal(a.distances, b.distances)
        np.testing.assert_array_equal(a.kept, b.kept)
        np.testing.assert_array_equal(a.rotation, b.rotation)


def test_a_surface_builds_its_grid_only_after_many_queries():
    v, f = height_field(n=10)
    s = Surface(v, f)
    p = v[np.random.default_rng(0).integers(len(v), size=2 * len(f))] + 0.5  # 2 points per triangle a call
    for _ in range(surface_module._GRID_AFTER // 2 - 1):
        s.closest_points(p)
    assert s.grid is None  # a registration's few queries do not build it
    s.closest_points(p)
    assert s.grid is not None and s.grid.nbytes > 0


def test_bad_grid_parameters_are_rejected():
    v, f = height_field(n=6)
    s = Surface(v, f)
    for cell, band in ((0.0, None), (np.nan, None), (None, -1.0)):
        with pytest.raises(ValueError, match="cell"):
            s.prepare_for_queries(cell=cell, band=band)
