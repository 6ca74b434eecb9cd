"""The compiled closest point on a triangle (core.geometry.triangle_kernel) against a plain reference."""

import numpy as np

from facerecon.core.geometry import surface
from facerecon.core.geometry.triangle_kernel import evaluate_pairs


def _reference(p, a, b, c):
    """Squared distance to each triangle: the plane's foot where it lies inside, else the nearest of
    the three edges (each a clamped projection)."""
    best = np.full(len(p), np.inf)
    for s, e in ((a, b), (a, c), (b, c)):
        d = e - s
        t = np.clip(np.einsum("ij,ij->i", p - s, d) / np.maximum(np.einsum("ij,ij->i", d, d), 1e-300), 0, 1)
        best = np.minimum(best, np.sum((p - s - t[:, None] * d) ** 2, axis=1))
    n = np.cross(b - a, c - a)
    area2 = np.einsum("ij,ij->i", n, n)
    h = np.einsum("ij,ij->i", p - a, n)
    foot = p - (h / np.where(area2 > 0, area2, 1.0))[:, None] * n
    inside = area2 > 1e-12 * np.einsum("ij,ij->i", b - a, b - a) * np.einsum("ij,ij->i", c - a, c - a)
    for s, e in ((a, b), (b, c), (c, a)):
        inside &= np.einsum("ij,ij->i", np.cross(e - s, foot - s), n) >= 0
    return np.where(inside, h * h / np.where(area2 > 0, area2, 1.0), best)


def test_compiled_evaluation_matches_the_reference_in_every_region():
    rng = np.random.default_rng(3)
    n = 20000
    a, b, c = rng.normal(size=(3, n, 3))
    # degenerate ones: a repeated corner, three collinear corners, a point triangle
    b[:20] = a[:20]
    c[20:40] = a[20:40] + 0.5 * (b[20:40] - a[20:40])
    b[40:50] = c[40:50] = a[40:50]
    points = rng.normal(scale=2.0, size=(n, 3))  # inside, past each edge and corner
    data = surface._triangle_data(a, b, c)
    degenerate = surface._degenerate(data)
    assert degenerate[:50].all() and degenerate.sum() < 100
    rows = rng.permutation(n)  # pairs in any order, a point with any triangle
    tri = rng.integers(0, n, n)
    d2, v, w = evaluate_pairs(np.ascontiguousarray(points.T), rows, np.ascontiguousarray(data.T), degenerate, tri)
    p, ta, tb, tc = points[rows], a[tri], b[tri], c[tri]
    assert np.allclose(d2, _reference(p, ta, tb, tc), rtol=1e-9, atol=1e-12)
    closest = ta + v[:, None] * (tb - ta) + w[:, None] * (tc - ta)
    assert np.allclose(np.sum((p - closest) ** 2, axis=1), d2, rtol=1e-9, atol=1e-12)
    assert (v >= 0).all() and (w >= 0).all() and (v + w <= 1 + 1e-12).all()


def test_compiled_evaluation_finds_the_closest_point():
    a, b, c = np.array([[0.0, 0, 0]]), np.array([[2.0, 0, 0]]), np.array([[0.0, 2, 0]])
    data = surface._triangle_data(a, b, c)
    pt = np.array([[0.5, 3.0, -1.0], [0.5, 0.5, 3.0], [1.0, 0.5, 4.0]]).T.copy()  # past c; above; above
    d2, v, w = evaluate_pairs(pt, np.arange(3), np.ascontiguousarray(data.T), surface._degenerate(data),
                              np.zeros(3, dtype=np.int64))
    assert np.allclose(v, [0.0, 0.25, 0.5]) and np.allclose(w, [1.0, 0.25, 0.25])
    assert np.allclose(d2, [0.25 + 1.0 + 1.0, 9.0, 16.0])
