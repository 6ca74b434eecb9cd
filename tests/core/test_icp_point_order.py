"""Partial ICP gives the same answer for any order of the probe's points (bit for bit) and of the
reference's vertices and faces (to rounding), at p = 1, a low p-rate and the automatic overlap."""

import numpy as np
import pytest

from facerecon.core.face.synthetic import FaceExpression, synthetic_face
from facerecon.core.geometry import rigid
from facerecon.core.geometry.surface import Surface, closest_on_triangles
from facerecon.core.registration.icp import partial_icp
from facerecon.core.registration.point_order import canonical_mesh, canonical_order, to_caller_order
from facerecon.evaluation.probes import sample_surface

from helpers import renumbered

P_RATES = (1.0, 0.05, "auto")
REFERENCE_RTOL = 1e-12  # reordered faces sum vertex normals in another order: rounding only


@pytest.fixture(scope="module")
def case():
    """A smiling face's 2,500 noisy surface samples, moved off, against the neutral face: more than
    twice the coarse subsample, so the subsample is drawn from the points (by index on main)."""
    neutral = synthetic_face(n_vertices=1500)
    smile = synthetic_face(n_vertices=1500, expression=FaceExpression(smile=1.0))
    rng = np.random.default_rng(3)
    points, _ = sample_surface(smile.vertices, smile.faces, 2500, rng)
    points = rigid.apply(points, rigid.euler_xyz(2.0, -3.0, 1.5), np.array([2.0, -1.0, 1.5]))
    points += rng.normal(0.0, 0.05, points.shape)
    return points, neutral.vertices, neutral.faces


@pytest.fixture(scope="module")
def surface(case):
    return Surface(case[1], case[2])


@pytest.mark.parametrize("p_rate, steer", [(p, "kept") for p in P_RATES] + [("auto", "inliers"), (0.7, "inliers")])
def test_shuffled_probe_gives_the_same_match_bit_for_bit(case, surface, p_rate, steer):
    points = case[0]
    perm = np.random.default_rng(1).permutation(len(points))
    a = partial_icp(points, surface, p_rate, steer=steer)
    b = partial_icp(points[perm], surface, p_rate, steer=steer)
    assert a.rms == b.rms and a.score == b.score and a.iterations == b.iterations
    np.testing.assert_array_equal(b.rotation, a.rotation)
    np.testing.assert_array_equal(b.translation, a.translation)
    # per-point outputs in the caller's order: point i of the shuffled probe is point perm[i]
    np.testing.assert_array_equal(b.distances, a.distances[perm])
    np.testing.assert_array_equal(b.kept, a.kept[perm])
    np.testing.assert_array_equal(b.closest, a.closest[perm])
    np.testing.assert_array_equal(b.triangle_ids, a.triangle_ids[perm])
    # and they describe the caller's points: the closest points are at the reported distances
    moved = b.transform(points[perm])
    np.testing.assert_allclose(np.linalg.norm(moved - b.closest, axis=1), b.distances, atol=1e-9)


@pytest.mark.parametrize("p_rate", P_RATES)
def test_reordered_reference_gives_the_same_match(case, surface, p_rate):
    points, vertices, faces = case
    vp = np.random.default_rng(2).permutation(len(vertices))
    fp = np.random.default_rng(4).permutation(len(faces))
    relabel = np.argsort(vp)  # old vertex index -> new
    shuffled = Surface(vertices[vp], relabel[faces][fp])
    perm = np.random.default_rng(5).permutation(len(points))
    a, b = partial_icp(points, surface, p_rate), partial_icp(points[perm], shuffled, p_rate)
    a_rot_t = np.concatenate([a.rotation.ravel(), a.translation])
    b_rot_t = np.concatenate([b.rotation.ravel(), b.translation])
    assert b.iterations == a.iterations
    assert b.rms == pytest.approx(a.rms, rel=REFERENCE_RTOL)
    np.testing.assert_allclose(b_rot_t, a_rot_t, rtol=0, atol=REFERENCE_RTOL * np.abs(a_rot_t).max())
    np.testing.assert_allclose(b.distances, a.distances[perm], rtol=0, atol=REFERENCE_RTOL * surface.diagonal)
    assert (b.kept == a.kept[perm]).all()
    np.testing.assert_allclose(b.closest, a.closest[perm], rtol=0, atol=REFERENCE_RTOL * surface.diagonal)
    # the triangle ids name a triangle holding a closest point (a shared edge or corner: either one)
    corners = [vertices[faces[fp[b.triangle_ids], k]] for k in range(3)]
    _, d2 = closest_on_triangles(b.transform(points[perm]), *corners)
    np.testing.assert_allclose(np.sqrt(d2), a.distances[perm], rtol=0, atol=REFERENCE_RTOL * surface.diagonal)


def _same_for_any_order(points):
    reference = points[canonical_order(points)]
    for seed in range(5):
        shuffled = points[np.random.default_rng(seed).permutation(len(points))]
        np.testing.assert_array_equal(shuffled[canonical_order(shuffled)], reference)
    return reference


def test_canonical_order_depends_only_on_the_coordinates():
    rng = np.random.default_rng(0)
    _same_for_any_order(rng.normal(size=(500, 3)) * 50)  # distinct keys: one quicksort
    grid = np.stack(np.meshgrid(np.arange(12.0), np.arange(12.0), indexing="ij"), axis=-1).reshape(-1, 2)
    _same_for_any_order(np.column_stack([2.75 * grid, rng.normal(size=len(grid))]))  # x, y repeat
    ties = rng.integers(0, 3, size=(200, 3)).astype(float)  # many equal keys, exact duplicates
    ties[:5] = [0.5, -1.0, 2.0]
    keys = [tuple(p) for p in _same_for_any_order(ties)]
    assert keys == sorted(keys)  # lexicographic on (x, y, z) once keys tie


def test_canonical_mesh_is_the_same_mesh_for_any_vertex_and_face_order():
    mesh = synthetic_face(n_vertices=800)
    v, f = mesh.vertices, mesh.faces
    cv, cf = canonical_mesh(v, f)
    for seed in range(3):
        sv, sf = canonical_mesh(*renumbered(v, f, np.random.default_rng(seed))[:2])
        np.testing.assert_array_equal(sv, cv)
        np.testing.assert_array_equal(sf, cf)
    # the same triangles with their orientation, each written from its smallest vertex index
    assert (cf[:, 0] < cf[:, 1:].min(axis=1)).all()
    assert _oriented_triangles(cv, cf) == _oriented_triangles(v, f)


def _oriented_triangles(vertices, faces):
    """Each triangle's corner coordinates from its least corner on: equal for equal oriented triangles."""
    return {min(tuple(map(tuple, np.roll(t, -k, axis=0))) for k in range(3)) for t in vertices[faces].tolist()}


def test_outputs_go_back_to_the_callers_order():
    points = np.random.default_rng(1).normal(size=(50, 3))
    order = canonical_order(points)
    assert sorted(order.tolist()) == list(range(50))
    # a per-point output computed on points[order] (here: each point's x) back in the caller's order
    np.testing.assert_array_equal(to_caller_order(points[order][:, 0], order), points[:, 0])
    np.testing.assert_array_equal(to_caller_order(points[order], order), points)


def test_invalid_probe_is_named_by_partial_icp(surface):
    with pytest.raises(ValueError, match="probe points"):
        partial_icp(np.zeros((2, 3)), surface)
    with pytest.raises(ValueError, match="probe points"):
        partial_icp(np.zeros((5, 2)), surface)
