"""The compiled mesh walk (``SurfaceWalker``, ``core.geometry.surface_walk``): known answers on a plane,
a plain per-point reference of the walk's rules, point-order independence, bad starts."""

import numpy as np
import pytest

from facerecon.core import parallel
from facerecon.core.geometry import rigid
from facerecon.core.geometry.surface import Surface
from helpers import grid
from test_surface import height_field, query_points


def _reference_walk(s, p, start_sets, rounds):
    """The walk as its rules say, one point at a time: the best of the start triangles (first strict
    minimum, kept only if finite), then per round the triangle across the edge or every triangle
    around the corner where the closest point lies (barycentric within 1e-9), taken only when
    strictly nearer."""
    eps = 1e-9
    pt = np.ascontiguousarray(p.T)

    def evaluate(i, tris):
        tris = np.asarray(tris, dtype=np.int64)
        return s._evaluate_pairs(pt, np.full(len(tris), i), tris)

    out = []
    for i, tris in enumerate(start_sets):
        d2s, vs, ws = evaluate(i, tris)
        j = int(np.argmin(d2s))
        d2, t, v, w = (d2s[j], tris[j], vs[j], ws[j]) if d2s[j] < np.inf else (np.inf, 0, 0.0, 0.0)
        for _ in range(rounds):
            ab, ca, bc = w <= eps, v <= eps, v + w >= 1.0 - eps
            corners = [k for k, on in enumerate((ab and ca, ab and bc, ca and bc)) if on]
            if corners:
                cand = s.vertex_rings[s.faces[t, corners[0]]]
            elif ab or bc or ca:
                cand = [s.triangle_neighbours[t, 0 if ab else 1 if bc else 2]]
            else:
                break
            d2s, vs, ws = evaluate(i, cand)
            j = int(np.argmin(d2s))
            if not d2s[j] < d2:
                break
            d2, t, v, w = d2s[j], cand[j], vs[j], ws[j]
        out.append((d2, t, v, w))
    return [np.array(x) for x in zip(*out)]


def test_walk_on_a_plane_reaches_the_foot_of_every_point():
    """On a flat grid the distance only falls towards the foot of the perpendicular: a walk long enough
    ends there from any start, at the height above the plane; a walk of one round moves one triangle."""
    v, f = grid(n=12, step=2.0)
    s = Surface(v, f)
    rng = np.random.default_rng(1)
    feet = np.c_[rng.uniform(0.0, 22.0, size=(300, 2)), np.zeros(300)]
    feet[:20, :2] = v[rng.integers(len(v), size=20), :2]  # on vertices: equally near triangles around them
    height = rng.uniform(-3.0, 3.0, 300)
    p = feet + np.c_[np.zeros((300, 2)), height]
    walker = s.walker()
    walker.seed(np.zeros(300, dtype=np.int64))  # every walk from the corner triangle at (0, 0)
    closest, d, tri, bv, bw = walker.closest_points(p, rounds=100)
    np.testing.assert_allclose(closest, feet, atol=1e-9)
    np.testing.assert_allclose(d, np.abs(height), atol=1e-9)
    _, d0, _ = s.closest_points(p)
    np.testing.assert_allclose(d, d0, atol=1e-12)
    # one round: the seed triangle itself or a triangle sharing a vertex with it
    walker.seed(np.zeros(300, dtype=np.int64))
    tri1 = walker.closest_points(p, rounds=1)[2]
    assert set(tri1) <= set(s.vertex_rings[f[0]].ravel())


@pytest.mark.parametrize("start", ["proxy", "vertex", "seed"])
def test_walk_follows_its_rules_point_by_point_while_points_move(start):
    """Bit for bit the plain reference, from each kind of start and then from the last answers,
    including points on vertices (ties between the triangles around them: the first in ring order)."""
    v, f = height_field(n=30, seed=4)
    s = Surface(v, f)
    rng = np.random.default_rng(4)
    p = query_points(v, rng, 300)
    walker = s.walker()
    if start == "proxy":
        first = s._nearest_triangles(p)[:, None]
        kw = {}
    elif start == "vertex":
        near = s.vertex_ids[s.nearest_vertices(p)[1]]
        first, kw = s.vertex_rings[near], {"start": near}
    else:
        seeds = rng.integers(0, len(f), len(p))
        walker.seed(seeds)
        first, kw = seeds[:, None], {}
    rot = rigid.rotation_about_axis((1, 2, 0), 0.5)
    for step in range(4):
        closest, d, tri, bv, bw = walker.closest_points(p, rounds=8, **kw)
        d2r, tr, vr, wr = _reference_walk(s, p, first, 8)
        assert np.array_equal(tri, tr) and np.array_equal(d, np.sqrt(d2r))
        assert np.array_equal(bv, vr) and np.array_equal(bw, wr)
        assert np.array_equal(closest, s._point_at(tri, bv, bw))
        first, kw = tri[:, None], {}
        p = p @ rot.T + np.array([0.4, -0.3, 0.2])


@pytest.mark.parametrize("turn", [0.0, 90.0, 33.0])
def test_first_start_is_the_triangle_of_the_nearest_proxy_lowest_id_on_ties(turn, monkeypatch):
    """The walk's first start without a start vertex: each point's nearest proxy by brute force,
    equally near proxies (a grid's right triangles share their hypotenuse's midpoint) to the lowest
    triangle id, the same on one thread and on two; the column grid settles the points near the
    surface and leaves the others (off it, far away) to the proxy tree, whatever way the surface
    faces (columns along z, along y, askew)."""
    from facerecon.core.geometry.column_grid import ColumnGrid

    v, f = height_field(n=30, seed=5)
    v = rigid.apply(v, rigid.rotation_about_axis((1, 0, 0), turn))
    s = Surface(v, f)
    p = np.vstack([query_points(v, np.random.default_rng(5), 300), s._proxies[::7]])  # exact ties too
    d2 = np.square(s._proxies[None, :, :] - p[:, None, :]).sum(axis=2)
    nearest = d2 == d2.min(axis=1, keepdims=True)
    expected = np.where(nearest, s._owner[None, :], len(f)).min(axis=1)
    assert (nearest.sum(axis=1) > 1).any()  # ties were tested
    assert np.array_equal(s._nearest_triangles(p), expected)

    grid = ColumnGrid(s._proxies, s._owner, 0.75 * s.cover)
    rest, left = grid._rest, []
    grid._rest = lambda points: left.append(len(points)) or rest(points)  # counts the points left to the tree
    assert np.array_equal(grid.nearest_owners(p), expected)
    assert 0 < sum(left) < len(p) / 2
    monkeypatch.setattr(parallel, "THREADS", 1)
    assert np.array_equal(grid.nearest_owners(p), expected)


def test_walk_answers_do_not_depend_on_the_point_order():
    v, f = height_field(n=30, seed=7)
    s = Surface(v, f)
    rng = np.random.default_rng(7)
    p = query_points(v, rng, 400)
    order = rng.permutation(len(p))
    one, two = s.walker(), s.walker()
    for _ in range(3):
        a, b = one.closest_points(p), two.closest_points(p[order])
        assert all(np.array_equal(x[order], y) for x, y in zip(a, b))
        p = p + np.array([0.5, 0.2, -0.3])
    ea, eb = one.exact(), two.exact()
    assert all(np.array_equal(x[order], y) for x, y in zip(ea, eb))


def test_bad_starts_are_rejected():
    v, f = grid(n=4)
    s = Surface(v, f)
    walker = s.walker()
    with pytest.raises(ValueError, match="seed"):
        walker.seed([0, len(f)])
    with pytest.raises(ValueError, match="seed"):
        walker.seed([[0]])
    with pytest.raises(ValueError, match="start"):
        walker.closest_points(v[:3], start=np.array([0, 1, len(v)]))
    with pytest.raises(ValueError, match="start"):
        walker.closest_points(v[:3], start=np.array([0, 1]))
