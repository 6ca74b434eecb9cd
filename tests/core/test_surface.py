"""Exactness of the surface index: closest points on triangles against brute force, including
degenerate triangles, mixed triangle sizes and points far from the surface."""

import numpy as np
import pytest
from scipy.spatial import cKDTree

from facerecon.core.geometry import mesh
from facerecon.core.geometry.surface import Surface, closest_on_triangles


def _segment_d2(p, a, b):
    ab = b - a
    length2 = np.einsum("ij,ij->i", ab, ab)
    t = np.divide(np.einsum("ij,ij->i", p - a, ab), length2, out=np.zeros(len(a)), where=length2 > 0)
    q = a + np.clip(t, 0, 1)[:, None] * ab
    return np.einsum("ij,ij->i", p - q, p - q)


def brute_force_d2(vertices, faces, point):
    """Squared distance from ``point`` to every triangle, by a different route than the index:
    projection onto the plane when it falls inside (solved barycentrics), else the nearest edge."""
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    p = np.broadcast_to(point, a.shape)
    d2 = np.minimum(np.minimum(_segment_d2(p, a, b), _segment_d2(p, b, c)), _segment_d2(p, c, a))
    n = np.cross(b - a, c - a)
    nn = np.einsum("ij,ij->i", n, n)
    ok = nn > 1e-20 * np.einsum("ij,ij->i", b - a, b - a) * np.einsum("ij,ij->i", c - a, c - a)
    h = np.einsum("ij,ij->i", p - a, n)
    with np.errstate(divide="ignore", invalid="ignore"):
        proj = p - (h / nn)[:, None] * n
        u = np.einsum("ij,ij->i", np.cross(c - b, proj - b), n) / nn
        v = np.einsum("ij,ij->i", np.cross(a - c, proj - c), n) / nn
        inside = ok & (u >= 0) & (v >= 0) & (1 - u - v >= 0)
        d2 = np.where(inside, np.minimum(d2, h * h / nn), d2)
    return d2


def assert_exact(surface, points, tolerance=1e-9):
    closest, dist, tri = surface.closest_points(points)
    scale = surface.diagonal
    for i, p in enumerate(points):
        ref = np.sqrt(brute_force_d2(surface.vertices, surface.faces, p).min())
        assert abs(dist[i] - ref) <= tolerance * (scale + ref), (i, dist[i], ref)
    # the closest point lies on the reported triangle at the reported distance
    own = np.sqrt([brute_force_d2(surface.vertices, surface.faces[t : t + 1], c).min() for t, c in zip(tri, closest)])
    assert own.max() <= tolerance * scale
    np.testing.assert_allclose(np.linalg.norm(points - closest, axis=1), dist, atol=tolerance * scale)


def height_field(n=24, seed=0):
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.linspace(-50, 50, n), np.linspace(-60, 60, n))
    z = 25 * np.exp(-(x**2 + y**2) / 700) + rng.normal(scale=0.3, size=x.shape)
    v = np.c_[x.ravel(), y.ravel(), z.ravel()]
    i = (np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None, :]).ravel()
    f = np.r_[np.c_[i, i + 1, i + n], np.c_[i + 1, i + n + 1, i + n]]
    return v, f


def query_points(vertices, rng, count=150):
    """Points near the surface, on vertices, moderately off it, and far away."""
    near = vertices[rng.integers(len(vertices), size=count)] + rng.normal(scale=1.0, size=(count, 3))
    on = vertices[rng.integers(len(vertices), size=20)]
    off = vertices[rng.integers(len(vertices), size=30)] + rng.normal(scale=15.0, size=(30, 3))
    far = rng.normal(size=(10, 3))
    far = 2000.0 * far / np.linalg.norm(far, axis=1, keepdims=True)
    return np.concatenate([near, on, off, far])


def test_height_field_matches_brute_force():
    v, f = height_field()
    assert_exact(Surface(v, f), query_points(v, np.random.default_rng(1)))


def test_points_beyond_the_first_pass_limit_match_brute_force():
    """Points a few proxy radii off a grid mesh, where the first tree pass finds few or no proxies
    and neighbouring triangles share their proxy point (exact distance ties)."""
    v, f = height_field(n=30, seed=7)
    s = Surface(v, f)
    rng = np.random.default_rng(7)
    idx = rng.integers(len(v), size=120)
    lift = rng.uniform(1.0, 5.0, size=(120, 1)) * s.cover
    assert_exact(s, v[idx] + lift * rng.normal(size=(120, 3)) / np.sqrt(3))


def test_random_triangle_soup_with_mixed_sizes_matches_brute_force():
    # slivers, huge and tiny triangles: exercises the split proxies of large triangles
    rng = np.random.default_rng(2)
    v = rng.uniform(-40, 40, size=(120, 3))
    f = rng.integers(0, len(v), size=(200, 3))
    f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    small = np.arange(3)[None, :] + 3 * np.arange(40)[:, None] + len(v)
    v = np.concatenate([v, rng.uniform(-40, 40, size=(40, 1, 3)).repeat(3, axis=1).reshape(-1, 3) + rng.normal(scale=0.2, size=(120, 3))])
    f = np.concatenate([f, small])
    s = Surface(v, f)
    assert s._tree.n > len(f)  # large triangles got several proxies
    assert_exact(s, query_points(v, rng))


def test_degenerate_triangles_match_brute_force():
    v, f = height_field(n=10, seed=3)
    rng = np.random.default_rng(3)
    extra_v = np.array([[0, 0, 40.0], [10, 0, 40], [20, 0, 40], [5, 5, 45], [5, 5, 45], [-30, 10, 35]])
    base = len(v)
    extra_f = np.array(
        [
            [base, base + 1, base + 2],  # collinear
            [base + 3, base + 4, base + 3],  # a single point (all corners equal in space)
            [base + 3, base + 3, base + 5],  # repeated index: a segment
            [base + 5, base + 5, base + 5],  # one vertex three times
            [base, base + 2, base + 1],  # collinear, other orientation
        ]
    )
    s = Surface(np.concatenate([v, extra_v]), np.concatenate([f, extra_f]))
    pts = np.concatenate(
        [query_points(v, rng, 60), extra_v + rng.normal(scale=2.0, size=extra_v.shape), extra_v, [[5.0, 0.1, 40.0], [30, 0, 40]]]
    )
    assert_exact(s, pts)
    # a point beside the collinear triangle's middle: nearest to the segment, not to an end
    _, d, tri = s.closest_points([[10.0, 3.0, 40.0]])
    assert d[0] == pytest.approx(3.0)
    assert tri[0] in (len(f), len(f) + 4)


def test_regions_of_a_single_triangle():
    a, b, c = np.array([0.0, 0, 0]), np.array([4.0, 0, 0]), np.array([0.0, 3, 0])
    cases = {  # point: expected closest
        (1, 1, 2): (1, 1, 0),  # interior
        (-1, -1, 0): (0, 0, 0),  # vertex a
        (6, -1, 1): (4, 0, 0),  # vertex b
        (-1, 5, 0): (0, 3, 0),  # vertex c
        (2, -2, 0): (2, 0, 0),  # edge ab
        (-2, 1, 0): (0, 1, 0),  # edge ac
        (4, 3, 0): (2.56, 1.08, 0),  # edge bc: t = 9/25 along b->c
    }
    p = np.array(list(cases), dtype=float)
    closest, d2 = closest_on_triangles(p, *(np.broadcast_to(x, p.shape) for x in (a, b, c)))
    np.testing.assert_allclose(closest, np.array(list(cases.values())), atol=1e-12)
    np.testing.assert_allclose(d2, np.einsum("ij,ij->i", p - closest, p - closest))


def test_tracker_gives_the_same_answers_as_a_fresh_query_while_points_move():
    from facerecon.core.geometry import rigid

    v, f = height_field(n=40, seed=4)
    s = Surface(v, f)
    rng = np.random.default_rng(4)
    p = query_points(v, rng, 300)
    tracker = s.tracker()
    rot = rigid.rotation_about_axis((1, 2, 0), 2.0)
    for step in range(6):
        closest, d, tri = tracker.closest_points(p)
        c0, d0, _ = s.closest_points(p)
        np.testing.assert_allclose(d, d0, atol=1e-9)
        np.testing.assert_allclose(closest, c0, atol=1e-9)
        p = p @ rot.T + np.array([1.5, -1.0, 0.5]) * (step % 3)
    # a different point count starts afresh
    assert tracker.closest_points(p[:10])[1].shape == (10,)


def test_a_hint_changes_no_answer():
    """Hinted queries (the mesh walk's triangles, or any triangles at all) are as exact as plain ones."""
    v, f = height_field(n=30, seed=5)
    s = Surface(v, f)
    rng = np.random.default_rng(5)
    p = query_points(v, rng, 200)
    _, d0, _ = s.closest_points(p)
    walked = s.walker().closest_points(p)[2]
    for hint in (walked, rng.integers(0, len(f), size=len(p))):
        _, d, tri = s.closest_points(p, hint=hint)
        np.testing.assert_allclose(d, d0, atol=1e-9)
    assert_exact(s, p[::7])
    with pytest.raises(ValueError, match="hint"):
        s.closest_points(p, hint=np.zeros(3, dtype=np.int64))


def test_mesh_walk_bounds_the_distance_and_finds_it_near_the_surface():
    """The walk's answers are surface points (never nearer than the exact ones) and, for points near
    the surface moving by less than a triangle per call, the exact closest points."""
    from facerecon.core.geometry import rigid

    v, f = height_field(n=40, seed=6)
    s = Surface(v, f)
    rng = np.random.default_rng(6)
    p = v[rng.integers(len(v), size=400)] + rng.normal(scale=0.5, size=(400, 3))
    walker = s.walker()
    rot = rigid.rotation_about_axis((1, 2, 0), 0.3)
    for _ in range(5):
        closest, d, tri, bv, bw = walker.closest_points(p)
        _, d0, _ = s.closest_points(p)
        assert np.all(d >= d0 - 1e-9)
        np.testing.assert_allclose(np.linalg.norm(p - closest, axis=1), d, atol=1e-9)
        np.testing.assert_allclose(s._point_at(tri, bv, bw), closest, atol=1e-9)
        assert np.mean(d <= d0 + 1e-9) >= 0.95  # 96.5-100 % here: a walk can stop at a local minimum
        # certified from the walk's answers: the exact ones, those of a hinted query bit for bit
        c1, d1, t1 = walker.exact()
        c2, d2, t2 = s.closest_points(p, hint=tri)
        np.testing.assert_allclose(d1, d0, atol=1e-9)
        assert np.array_equal(d1, d2) and np.array_equal(t1, t2) and np.array_equal(c1, c2)
        p = p @ rot.T + np.array([0.3, -0.2, 0.1])


def test_vertex_walk_finds_the_nearest_vertex():
    """From the nearest vertices of a point set, a move of about two thirds of an edge walks to the
    new nearest vertex (a greedy walk may stop one vertex short: rarely)."""
    v, f = height_field(n=30, seed=8)
    s = Surface(v, f)
    rng = np.random.default_rng(8)
    p = v[rng.integers(len(v), size=300)] + rng.normal(scale=1.0, size=(300, 3))
    gap0, rows = s.nearest_vertices(p)
    start = s.vertex_ids[rows]
    moved = p + np.array([1.5, 1.0, 0.2])
    gap, near = s.walk_vertices(moved, start)
    tree = cKDTree(v[s.vertex_ids])
    ref, _ = tree.query(moved)
    assert np.all(gap >= ref - 1e-9) and np.mean(gap <= ref + 1e-9) >= 0.98  # 299 of 300 here
    np.testing.assert_allclose(np.linalg.norm(moved - v[near], axis=1), gap, atol=1e-9)
    np.testing.assert_allclose(gap0, tree.query(p)[0], atol=1e-12)


def test_normals_and_signed_distances():
    v, f = height_field(n=30, seed=5)
    s = Surface(v, f)
    assert np.allclose(np.linalg.norm(s.vertex_normals, axis=1), 1)
    assert (s.face_normals[:, 2] > 0).all()  # height field triangulated counter-clockwise from above
    np.testing.assert_allclose(s.face_normals, mesh.face_normals(v, f), atol=1e-15)
    np.testing.assert_allclose(s.vertex_normals, mesh.vertex_normals(v, f), atol=1e-15)
    idx = np.random.default_rng(5).integers(len(v), size=50)
    above = v[idx] + [0, 0, 2.0]
    below = v[idx] - [0, 0, 2.0]
    assert (s.signed_distances(above) > 0).all()
    assert (s.signed_distances(below) < 0).all()
    _, d, _, normals = s.closest_points_and_normals(above)
    assert np.allclose(np.linalg.norm(normals, axis=1), 1)
    assert (normals[:, 2] > 0.5).all()


def test_bad_input_is_rejected():
    v, f = height_field(n=5)
    with pytest.raises(ValueError, match="index vertices"):
        Surface(v, f + 100)
    with pytest.raises(ValueError, match="NaN"):
        Surface(v, f).closest_points([[np.nan, 0, 0]])
    with pytest.raises(ValueError, match="shape"):
        Surface(v, f).closest_points([1.0, 2.0])


def test_tracker_with_exact_count_is_exact_for_the_nearest_points():
    """Trimmed ICP needs only the nearest ``m`` distances exact: those must be, and every other
    point must be truly farther, with a real surface point at its reported distance."""
    from facerecon.core.geometry import rigid

    v, f = height_field(n=40, seed=6)
    s = Surface(v, f)
    rng = np.random.default_rng(6)
    p = np.concatenate([query_points(v, rng, 400), v[:60] + [0, 0, 30.0]])
    m = int(0.7 * len(p))
    tracker = s.tracker()
    rot = rigid.rotation_about_axis((1, 0, 1), 1.0)
    for step in range(6):
        closest, d, _ = tracker.closest_points(p, exact_count=m)
        _, d0, _ = s.closest_points(p)
        nearest = np.argsort(d0)[:m]
        np.testing.assert_allclose(d[nearest], d0[nearest], atol=1e-9)
        assert set(np.argsort(d)[:m]) == set(nearest)
        assert (d >= d0 - 1e-9).all()
        np.testing.assert_allclose(np.linalg.norm(p - closest, axis=1), d, atol=1e-9)
        assert np.allclose(s.closest_points(closest)[1], 0, atol=1e-9)  # on the surface
        p = p @ rot.T + np.array([0.5, 0.2, 0.1])
    with pytest.raises(ValueError, match="exact_count"):
        tracker.closest_points(p, exact_count=0)


def test_border_flags_of_a_grid():
    """A 5 x 5 vertex grid: 16 border vertices; closest points beyond an edge or a corner lie on the
    border, those above the inside do not."""
    x, y = np.meshgrid(np.arange(5.0), np.arange(5.0))
    v = np.column_stack([x.ravel(), y.ravel(), np.zeros(25)])
    i = np.arange(25).reshape(5, 5)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()
    s = Surface(v, np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])]))
    assert s.boundary_vertices.sum() == 16
    assert not s.boundary_vertices[i[1:-1, 1:-1].ravel()].any()
    points = np.array([[2.3, 1.6, 1.0], [2.0, 2.0, -0.5], [6.0, 2.2, 0.3], [2.5, -3.0, 1.0], [-1.0, -1.0, 0.0],
                       [1.0, 1.0, 0.0], [0.0, 2.5, 2.0]])
    tracker = s.tracker()
    _, dist, _ = tracker.closest_points(points)
    np.testing.assert_array_equal(tracker.on_border(), [False, False, True, True, True, False, True])
    np.testing.assert_allclose(dist, [1.0, 0.5, np.hypot(2.0, 0.3), np.hypot(3.0, 1.0), np.sqrt(2.0), 0.0, 2.0])


def _pool_threads(points):
    from facerecon.core import parallel
    from facerecon.core.geometry import surface

    return parallel.threads(), surface._tree_workers(points)


def _index_arrays(s):
    """Every array a Surface's build makes (its trees' too)."""
    t, vt = s.proxy_tree, s.vertex_tree
    return [s._data, s._table, s.face_normals, s.vertex_normals, s._proxies, s._owner, s._radius, s._rings,
            s._neighbour_vertices, s._stay2, s._neighbours, s._boundary_edge, s._boundary_vertex, s._border_triangle,
            s._vertex_ids, t._order, t._boxes, t._nodes, vt._data, vt._rows, vt._nodes]


def test_two_threads_give_the_same_index_and_answers_bit_for_bit(monkeypatch):
    """In the main process the build runs in two parts on two threads and big queries split their
    points (compiled trees) or run two cKDTree workers: every point is answered on its own, so the
    index, the exact query, the mesh walk and a whole partial ICP come out the same bit for bit as
    on one thread. A pool's worker process keeps to one thread."""
    from facerecon.core import parallel
    from facerecon.core.geometry import proxy_tree, rigid, surface, vertex_tree
    from facerecon.core.parallel import pool_context
    from facerecon.core.registration.icp import partial_icp

    v, f = height_field(n=40, seed=8)
    rng = np.random.default_rng(8)
    p = query_points(v, rng, 600)
    probe = rigid.apply(v[rng.integers(len(v), size=900)] + rng.normal(scale=0.1, size=(900, 3)),
                        rigid.rotation_about_axis((1, 1, 0), 2.0), np.array([1.0, -0.5, 0.5]))
    # these small queries count as big ones
    for module, name in ((surface, "_PARALLEL_POINTS"), (proxy_tree, "SPLIT_POINTS"), (vertex_tree, "SPLIT_POINTS")):
        monkeypatch.setattr(module, name, 64)
    answers = []
    for threads in (1, 2):
        monkeypatch.setattr(parallel, "THREADS", threads)
        assert parallel.threads() == threads and surface._tree_workers(100) == threads
        assert surface._tree_workers(10) == 1
        s = Surface(v, f)
        walker = s.walker()
        walker.closest_points(p)
        r = partial_icp(probe, s, 0.9, coarse_points=100)
        answers.append((_index_arrays(s), s.closest_points(p), walker.exact(), s.nearest_vertices(p),
                        (r.rotation, r.translation, r.distances, r.kept)))
    for one, two in zip(*answers):
        assert all(np.array_equal(x, y) for x, y in zip(one, two))
    assert_exact(Surface(v, f), p[::20])
    with pool_context().Pool(1) as pool:  # a worker process keeps to one thread
        assert pool.apply(_pool_threads, (10**6,)) == (1, 1)


def test_a_failure_on_the_helper_thread_is_raised_by_the_caller(monkeypatch):
    from facerecon.core import parallel

    monkeypatch.setattr(parallel, "THREADS", 2)

    def fail(start, stop):
        if start > 0:
            raise ValueError("a later part")

    with pytest.raises(ValueError, match="a later part"):
        parallel.share(fail, 1000, 2)
    done = np.zeros(1000, dtype=int)

    def mark(start, stop):
        done[start:stop] += 1

    parallel.share(mark, 1000, 2)
    assert (done == 1).all()  # every index once
    with pytest.raises(ZeroDivisionError):
        parallel.beside(lambda: 1 / 0)()
    assert parallel.beside(lambda a, b: a + b, 2, 3)() == 5


def _plain_topology(v, f):
    """The topology tables by their definitions, one loop at a time (see ``Surface.vertex_rings``,
    ``vertex_neighbours``, ``triangle_neighbours``, ``boundary_vertices``)."""
    n, m = len(v), len(f)
    corners = [[] for _ in range(n)]
    for t in range(m):
        for k in range(3):
            corners[f[t, k]].append(t)
    edges = {}  # undirected edge -> its corners (edge k of triangle t), in the order (k, t)
    for k in range(3):
        for t in range(m):
            edges.setdefault(frozenset((f[t, k], f[t, (k + 1) % 3])), []).append((t, k))
    links = [set() for _ in range(n)]
    loop = [False] * n
    shortest = [np.inf] * n
    for edge in edges:
        a, b = (min(edge), max(edge)) if len(edge) == 2 else (min(edge),) * 2
        loop[a] = loop[a] or bool(a == b)
        links[a].add(b), links[b].add(a)
        length = float(np.sqrt(np.sum((v[a] - v[b]) ** 2)))
        shortest[a], shortest[b] = min(shortest[a], length), min(shortest[b], length)
    rows = []
    for x in range(n):
        others = sorted(links[x] - {x})
        rows.append([x] * loop[x] + [y for y in others if y > x] + [y for y in others if y < x] + [x] * loop[x])
    valence, degree = max(1, max(map(len, corners))), max(1, max(map(len, rows)))
    rings = np.array([(c + [c[0] if c else 0] * valence)[:valence] for c in corners])
    neighbours = np.array([(r + [x] * degree)[:degree] for x, r in enumerate(rows)])
    across = np.tile(np.arange(m)[:, None], (1, 3))
    border = np.zeros((m, 3), dtype=bool)
    for users in edges.values():
        if len(users) == 2:
            (t, k), (u, q) = users
            across[t, k], across[u, q] = u, t
        border[tuple(np.array(users).T)] = len(users) == 1
    vertex = np.zeros(n, dtype=bool)
    vertex[f[border]] = True
    vertex[f[np.roll(border, 1, axis=1)]] = True  # edge k ends at corner k + 1
    stay2 = np.square(0.5 * (1.0 - 1e-6) * np.array(shortest))
    return rings, neighbours, across, border, vertex, stay2


def test_topology_tables_match_their_definitions():
    """Vertex rings, vertex neighbours (higher ones first, then lower, each ascending), the triangle
    across each edge, open borders and the walk's stay radius on a mesh with every oddity: a
    repeated corner, a triangle of one vertex, an edge of three triangles, a duplicated
    triangle, an unused vertex, shuffled vertex ids."""
    v, f = height_field(n=7, seed=2)
    rng = np.random.default_rng(2)
    order = rng.permutation(len(v))
    f = np.argsort(order)[f]
    v = np.r_[v[order], [[9.0, 9.0, 9.0]]]  # the last vertex: no triangle uses it
    f = np.r_[f, [[3, 3, 10], [5, 5, 5], [f[0, 0], f[0, 1], 40]], f[7:8]]
    s = Surface(v, f)
    rings, neighbours, across, border, vertex, stay2 = _plain_topology(v, f)
    assert np.array_equal(s.vertex_rings, rings)
    assert np.array_equal(s.vertex_neighbours, neighbours)
    assert np.array_equal(s.triangle_neighbours, across)
    assert np.array_equal(s._boundary_edge, border) and np.array_equal(s.boundary_vertices, vertex)
    assert np.array_equal(s._border_triangle, vertex[f].any(axis=1))
    assert np.array_equal(s._stay2, stay2)
    assert np.array_equal(s.vertex_ids, np.unique(f))
    for table in (s.vertex_rings, s.vertex_neighbours, s.triangle_neighbours):
        assert not table.flags.writeable


def test_a_surface_pickled_to_a_worker_answers_the_same():
    """Pool workers get gallery faces pickled: the copy holds the same index and answers alike."""
    import pickle

    v, f = height_field(n=12, seed=4)
    s = Surface(v, f)
    copy = pickle.loads(pickle.dumps(s))
    for name in ("_table", "_owner", "_radius", "vertex_normals", "_rings", "_neighbour_vertices", "_neighbours"):
        assert np.array_equal(getattr(copy, name), getattr(s, name))
    p = query_points(v, np.random.default_rng(4), 60)
    assert all(np.array_equal(x, y) for x, y in zip(copy.closest_points(p), s.closest_points(p)))
