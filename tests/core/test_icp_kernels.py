"""Partial ICP's compiled per-step work (core.registration.plane_kernel, core.geometry.vertex_walk)
against plain references written here."""

import numpy as np
from scipy.spatial import cKDTree

from facerecon.core.geometry.surface import Surface
from facerecon.core.geometry import rigid
from facerecon.core.registration.plane_kernel import (normal_equations, phong_pairs, plane_distances, plane_motion,
                                                      steering, surface_pairs, tangent_planes, vertex_pairs)
from helpers import lat_long_sphere


def test_normal_equations_match_the_jacobian_products():
    rng = np.random.default_rng(4)
    n = 500
    q = rng.normal(scale=30.0, size=(n, 3)) + [5.0, -3.0, 40.0]
    c = q + rng.normal(scale=0.5, size=(n, 3))
    c[:7] = q[:7]  # on the surface: the fallback normal
    d = np.linalg.norm(q - c, axis=1)
    fallback = rng.normal(size=(n, 3))
    fallback /= np.linalg.norm(fallback, axis=1)[:, None]
    pairs = rng.permutation(n)[:400]
    pairs[:5] = np.arange(5)
    a, b, centre, scale = normal_equations(q, c, d, fallback, pairs)

    qp, cp, dp = q[pairs], c[pairs], d[pairs]
    normal = np.where((dp > 1e-12 * max(1.0, np.abs(cp).max()))[:, None], (qp - cp) / np.maximum(dp, 1e-300)[:, None],
                      fallback[pairs])
    mid = qp.mean(axis=0)
    arm = qp - mid
    rms = np.sqrt(np.mean(np.sum(arm * arm, axis=1)))
    jac = np.c_[np.cross(arm / rms, normal), normal]
    residual = np.sum((qp - cp) * normal, axis=1)
    np.testing.assert_allclose(centre, mid, rtol=1e-13)
    assert abs(scale - rms) <= 1e-13 * rms
    np.testing.assert_allclose(a, jac.T @ jac, rtol=1e-11, atol=1e-11 * np.abs(a).max())
    np.testing.assert_allclose(b, jac.T @ residual, rtol=1e-11, atol=1e-11 * np.abs(b).max())
    assert np.array_equal(a, a.T)


def _least_norm_step(a, b, centre, scale):
    """The plain solution: pseudo-inverse of ``A`` (eigenvalues below 1e-10 x the largest dropped)."""
    x = -np.linalg.pinv(a, rcond=1e-10, hermitian=True) @ b
    omega = x[:3] / scale
    angle = np.linalg.norm(omega)
    rot = rigid.rotation_about_axis(omega, np.degrees(angle)) if angle > 0 else np.eye(3)
    return rot, centre - rot @ centre + x[3:]


def test_plane_motion_is_the_least_norm_step_and_recovers_a_small_motion():
    """Pairs of points and their tangent planes after a known small motion: one step recovers it to
    first order; points on one plane leave the in-plane motion and the turn about its normal free,
    and the step then does not move along them."""
    rng = np.random.default_rng(5)
    x = rng.normal(scale=20.0, size=(300, 3))
    normals = rng.normal(size=(300, 3))
    normals /= np.linalg.norm(normals, axis=1)[:, None]
    true_r, true_t = rigid.rotation_about_axis([0.3, -1.0, 0.5], 0.01), np.array([0.002, -0.001, 0.003])
    q = rigid.apply(x, *rigid.invert(true_r, true_t))  # the probe, moved away
    c = x - 0.01 * np.cross(normals, [1.0, 0.0, 0.0])  # a foot on each point's plane
    d = np.abs(np.einsum("ij,ij->i", q - c, normals))
    on_plane = q - np.einsum("ij,ij->i", q - c, normals)[:, None] * normals  # the plane's closest point
    every = np.arange(300)
    a, b, centre, scale = normal_equations(q, on_plane, d, normals, every)
    values, vectors = np.linalg.eigh(a)
    rot, trans = plane_motion(values, vectors, b, centre, scale)
    ref_rot, ref_trans = _least_norm_step(a, b, centre, scale)
    np.testing.assert_allclose(rot, ref_rot, atol=1e-14)
    np.testing.assert_allclose(trans, ref_trans, atol=1e-12)
    assert rigid.rotation_angle_deg(rot, true_r) < 1e-5 and np.linalg.norm(trans - true_t) < 1e-5

    flat = x * [1.0, 1.0, 0.0]  # on the plane z = 0, probe 0.5 above it
    up = np.tile([0.0, 0.0, 1.0], (300, 1))
    a, b, centre, scale = normal_equations(flat + [0.0, 0.0, 0.5], flat, np.full(300, 0.5), up, every)
    values, vectors = np.linalg.eigh(a)
    rot, trans = plane_motion(values, vectors, b, centre, scale)
    np.testing.assert_allclose(rot, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(trans, [0.0, 0.0, -0.5], atol=1e-12)


def test_surface_pairs_mark_border_pairs_whose_residual_runs_along_the_surface():
    v, f = lat_long_sphere(radius=80.0, n=30, polar=np.pi / 2)
    s = Surface(v, f)
    rng = np.random.default_rng(3)
    q = rng.normal(size=(800, 3)) * [60.0, 60.0, 30.0] + [0.0, 0.0, 40.0]
    closest, dist, tri = s.closest_points(q)
    border = rng.random(800) < 0.5
    normals, beyond = surface_pairs(q, closest, dist, tri, s.face_normals, border, 0.3)
    expect = border & (np.abs(np.einsum("ij,ij->i", q - closest, s.face_normals[tri])) < 0.3 * dist)
    assert np.array_equal(normals, s.face_normals[tri]) and np.array_equal(beyond, expect)
    assert 0 < beyond.sum() < border.sum()


def test_tangent_planes_and_the_distances_of_moved_points_to_them():
    v, f = lat_long_sphere(radius=80.0, n=30, polar=np.pi / 2)
    s = Surface(v, f)
    rng = np.random.default_rng(8)
    q = v[rng.integers(len(v), size=500)] + rng.normal(scale=2.0, size=(500, 3))
    q[:20] = v[rng.integers(len(v), size=20)]  # on the surface: the face normal
    closest, dist, tri = s.closest_points(q)
    across, offset = tangent_planes(q, closest, dist, s.face_normals[tri])
    residual = (q - closest) / np.maximum(dist, 1e-300)[:, None]
    on = dist <= 1e-12 * max(1.0, np.abs(closest).max())
    assert on[:20].all() and not on[20:].any()
    np.testing.assert_array_equal(across, np.where(on[:, None], s.face_normals[tri], residual))
    np.testing.assert_array_equal(offset, (closest[:, 0] * across[:, 0] + closest[:, 1] * across[:, 1])
                                  + closest[:, 2] * across[:, 2])
    moved = q + rng.normal(scale=0.3, size=(500, 3))
    d, foot = plane_distances(moved, across, offset)
    signed = np.einsum("ij,ij->i", moved, across) - offset
    np.testing.assert_array_equal(d, np.abs(signed))
    np.testing.assert_array_equal(foot, moved - signed[:, None] * across)
    np.testing.assert_allclose(np.einsum("ij,ij->i", foot - closest, across), 0.0, atol=1e-10)  # on the plane


def test_phong_pairs_follow_the_curved_surface_through_the_corners():
    # a coarse sphere: its flat triangles are chords, up to ~0.4 mm inside the true sphere
    v, f = lat_long_sphere(radius=80.0, n=30, polar=np.pi / 2)
    s = Surface(v, f)
    rng = np.random.default_rng(4)
    direction = v[rng.integers(len(v), size=600)] + rng.normal(scale=4.0, size=(600, 3))
    q = 80.0 * direction / np.linalg.norm(direction, axis=1)[:, None]  # on the true sphere
    q[:50] *= 1.0 + rng.uniform(-0.01, 0.01, size=(50, 1))  # off it by up to 0.8 mm
    closest, dist, tri, bv, bw = s.walker().closest_points(q)
    closest, dist, tri = s.closest_points(q, hint=tri)
    bv, bw = _barycentric(s, tri, closest)
    exact = np.zeros(600, dtype=bool)
    exact[-30:] = True
    fallback = s.face_normals[tri]
    foot, residual, direction = phong_pairs(q, closest, dist, tri, bv, bw, s.faces, s.vertices, s.vertex_normals,
                                            fallback, exact, 0.75)
    # the plain formula: the closest point moved by 0.75 x the weighted offsets to the corners' tangent planes
    weights = np.stack([1.0 - bv - bw, bv, bw], axis=1)
    corners, normals = s.vertices[s.faces[tri]], s.vertex_normals[s.faces[tri]]
    heights = np.einsum("ikj,ikj->ik", closest[:, None] - corners, normals) * weights
    patch = closest - 0.75 * np.einsum("ik,ikj->ij", heights, normals)
    n = np.einsum("ik,ikj->ij", weights, normals)
    n /= np.linalg.norm(n, axis=1)[:, None]
    r = np.einsum("ij,ij->i", q - patch, n)
    np.testing.assert_allclose(residual[:-30], np.abs(r)[:-30], atol=1e-12)
    np.testing.assert_allclose(direction[:-30], n[:-30], atol=1e-12)
    np.testing.assert_allclose(foot[:-30], (q - r[:, None] * n)[:-30], atol=1e-12)
    # flagged pairs keep the exact pair
    assert np.array_equal(foot[-30:], closest[-30:]) and np.array_equal(residual[-30:], dist[-30:])
    assert np.array_equal(direction[-30:], fallback[-30:])
    # on the true sphere the patch is about twice as near as the chords; off it, the offset
    true_gap = np.abs(np.linalg.norm(q, axis=1) - 80.0)
    inside = ~s.on_border(tri, bv, bw)  # (beyond the cap's rim the residual is not the gap)
    on = inside & (np.arange(600) >= 50) & ~exact
    off = inside & (np.arange(600) < 50)
    assert on.sum() > 400 and off.sum() > 30
    assert np.median(residual[on]) < 0.6 * np.median(dist[on])
    np.testing.assert_allclose(residual[off], true_gap[off], atol=0.1)
    assert np.abs(residual[off] - true_gap[off]).mean() < np.abs(dist[off] - true_gap[off]).mean()


def _barycentric(s, tri, x):
    a, b, c = (s.vertices[s.faces[tri, k]] for k in range(3))
    e1, e2, d = b - a, c - a, x - a
    d11, d12, d22 = (e1 * e1).sum(1), (e1 * e2).sum(1), (e2 * e2).sum(1)
    d1, d2 = (d * e1).sum(1), (d * e2).sum(1)
    den = d11 * d22 - d12 * d12
    return (d22 * d1 - d12 * d2) / den, (d11 * d2 - d12 * d1) / den


def _reference_steering(kept, dist, border, near, floor, sigmas, x84, pool):
    if len(kept) < 3:
        return kept
    inner = kept[~border[kept]]
    if len(inner) < 3:
        return kept
    middle = np.median(dist[inner])
    if middle > near:  # far off: the X84 rule, on the kept pairs
        close = inner[dist[inner] <= middle + x84 * np.median(np.abs(dist[inner] - middle))]
    else:
        off = pool[~border[pool]]
        close = off[dist[off] <= max(sigmas * middle, floor)]
    return close if len(close) >= 3 else inner


def test_steering_pairs_drop_border_and_far_pairs_in_order():
    rng = np.random.default_rng(11)
    for n in (2, 3, 4, 50, 501, 1000):
        dist = np.abs(rng.standard_cauchy(n)) * 0.05
        border = rng.random(n) < 0.2
        kept = rng.permutation(n)[: max(2, int(0.7 * n))]
        for near in (0.01, 10.0):  # far off: border pairs and X84 outliers dropped; near: border and far pairs
            got = steering(kept, dist, border, near, 0.02, 2.5 * 1.4826, 5.2, kept)
            ref = _reference_steering(kept, dist, border, near, 0.02, 2.5 * 1.4826, 5.2, kept)
            assert np.array_equal(got, ref)
            if n >= 50:
                assert not border[got].any() and len(got) < (~border[kept]).sum()  # far pairs were dropped
            everyone = np.arange(n)  # steer="inliers": near ones from every pair, the sigma still the kept ones'
            wide = steering(kept, dist, border, near, 0.02, 2.5 * 1.4826, 5.2, everyone)
            assert np.array_equal(wide, _reference_steering(kept, dist, border, near, 0.02, 2.5 * 1.4826, 5.2,
                                                            everyone))
            if n >= 50 and near > 1.0:  # unkept pairs within the band steer too
                assert len(wide) > len(got) and not np.isin(wide, kept).all()
    border[:] = True  # fewer than 3 off the border: all of them
    assert np.array_equal(steering(kept, dist, border, 10.0, 0.02, 3.7, 5.2, kept), kept)


def test_vertex_pairs_are_tangent_planes_except_beyond_borders_and_far():
    v, f = lat_long_sphere(radius=80.0, n=30, polar=np.pi / 2)  # open at the rim
    s = Surface(v, f)
    rng = np.random.default_rng(2)
    q = v[rng.integers(len(v), size=600)] + rng.normal(scale=2.0, size=(600, 3))
    q[:50] *= 1.5  # far off
    gap, rows = s.nearest_vertices(q)
    near = s.vertex_ids[rows]
    far = 3.0 * s.cover
    dist, target, direction, beyond = vertex_pairs(q, near, gap, s.vertex_normals, s.vertices,
                                                   s.boundary_vertices, 0.3, far)
    n, at = s.vertex_normals[near], s.vertices[near]
    diff = q - at
    along = np.einsum("ij,ij->i", diff, n)
    expect_beyond = s.boundary_vertices[near] & (np.abs(along) < 0.3 * gap)
    direct = expect_beyond | (gap > far)
    assert np.array_equal(beyond, expect_beyond) and expect_beyond.any() and (~expect_beyond & direct).any()
    # bit for bit the numpy expressions: plane distance and foot, or the vertex and the direction to it
    assert np.array_equal(dist, np.where(direct, gap, np.abs(along)))
    assert np.array_equal(target, np.where(direct[:, None], at, q - along[:, None] * n))
    assert np.array_equal(direction, np.where(direct[:, None], diff / np.maximum(gap, 1e-300)[:, None], n))


def _reference_walk(s, points, start, rounds):
    """Greedy walk, one point at a time: to the first strictly nearest neighbour while nearer."""
    v, nbrs = s.vertices, s.vertex_neighbours
    out_d, out_v = np.empty(len(points)), start.copy()
    for i, p in enumerate(points):
        at = start[i]
        d2 = float(np.sum((p - v[at]) ** 2))
        moved = 0
        while moved < rounds and d2 >= s._stay2[at]:
            e = np.sum((v[nbrs[at]] - p) ** 2, axis=1)
            j = int(np.argmin(e))
            if not e[j] < d2:
                break
            at, d2, moved = nbrs[at][j], float(e[j]), moved + 1
        out_d[i], out_v[i] = d2, at
    return np.sqrt(out_d), out_v


def test_vertex_walk_is_the_greedy_walk():
    """Points that moved less than an edge walk as the plain greedy walk does (no tree lookups:
    all end within 2 cover, none walks ``rounds`` times)."""
    v, f = lat_long_sphere(radius=80.0, n=40)
    s = Surface(v, f)
    rng = np.random.default_rng(6)
    p = v[rng.integers(len(v), size=400)] + rng.normal(scale=1.0, size=(400, 3))
    start = s.vertex_ids[s.nearest_vertices(p)[1]]
    moved = p + rng.normal(scale=1.5, size=(400, 3))
    gap, near = s.walk_vertices(moved, start, rounds=20)
    ref_gap, ref_near = _reference_walk(s, moved, start, 20)
    assert (near != start).sum() > 100
    np.testing.assert_allclose(gap, ref_gap, rtol=1e-14)
    assert np.array_equal(near, ref_near)


def test_nearest_vertices_are_the_kdtrees():
    """The compiled vertex tree gives cKDTree's distances bit for bit and its vertices, near the
    surface, off it and far away, for one point and for many (the sphere's poles repeat a vertex:
    there the lowest row, where cKDTree may give another copy)."""
    v, f = lat_long_sphere(radius=80.0, n=20, polar=np.pi / 2)
    s = Surface(v, f)
    tree = cKDTree(v[s.vertex_ids])
    rng = np.random.default_rng(9)
    for count in (1, 12, 500):
        for scale in (1.0, 30.0, 300.0):
            p = v[rng.integers(len(v), size=count)] + rng.normal(scale=scale, size=(count, 3))
            gap, rows = s.nearest_vertices(p)
            ref_gap, ref_rows = tree.query(p)
            assert np.array_equal(gap, ref_gap) and np.array_equal(tree.data[rows], tree.data[ref_rows])
            assert np.mean(rows == ref_rows) > 0.9
            shuffle = rng.permutation(count)  # searched in Morton order from each other's answers
            assert np.array_equal(s.nearest_vertices(p[shuffle])[1], rows[shuffle])


def test_equally_near_vertices_go_to_the_lowest_row():
    """A point above the centre of a grid square is equally near its four corners: the lowest row,
    whatever the vertex order."""
    xs, ys = np.meshgrid(np.arange(8.0), np.arange(8.0))
    v = np.column_stack([xs.ravel(), ys.ravel(), np.zeros(64)])
    quads = [(8 * j + i, 8 * j + i + 1, 8 * j + i + 9, 8 * j + i + 8) for j in range(7) for i in range(7)]
    f = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    centres = np.array([[i + 0.5, j + 0.5, 2.0] for j in range(7) for i in range(7)])
    corners = np.array(quads)
    for order in (np.arange(64), np.random.default_rng(3).permutation(64)):
        rank = np.argsort(order)  # new index of each old vertex
        s = Surface(v[order], rank[f])
        _, rows = s.nearest_vertices(centres)
        assert np.array_equal(s.vertex_ids[rows], rank[corners].min(axis=1))


def test_morton_order_sorts_the_codes():
    """The trees' radix sort: a permutation whose Morton keys ascend, equal keys in their given
    order (as a stable argsort); the keys interleave the points' 11-bit box coordinates."""
    from facerecon.core.geometry.proxy_tree import _morton, morton_order

    rng = np.random.default_rng(4)
    points = np.concatenate([rng.normal(size=(3000, 3)), np.zeros((5, 3)), rng.integers(0, 3, (40, 3)) * 1.0])
    keys = _morton(points)
    assert np.array_equal(morton_order(points), np.argsort(keys, kind="stable"))
    assert len(morton_order(points[:0])) == 0
    box = np.array([[0.0, 0.0, 0.0], [2048.0, 1.0, 2.0], [1.0, 2047.0, 5.0], [5.0, 3.0, 1024.0]])
    cells = np.minimum(box, 2047).astype(np.uint64)  # extent 2048: one cell per unit
    plain = [sum(((int(c) >> i) & 1) << (3 * i + axis) for axis, c in enumerate(row) for i in range(11)) for row in cells]
    assert _morton(box).tolist() == plain
