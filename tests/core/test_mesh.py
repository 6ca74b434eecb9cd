import numpy as np
import pytest

from facerecon.core.geometry import mesh

from helpers import grid


def test_validate_mesh_names_the_problem():
    v, f = grid()
    with pytest.raises(ValueError, match="NaN"):
        mesh.validate_mesh(np.where(np.arange(len(v))[:, None] == 2, np.nan, v), f)
    with pytest.raises(ValueError, match="only 16 vertices"):
        mesh.validate_mesh(v, f + 10)
    with pytest.raises(ValueError, match="no triangles"):
        mesh.validate_mesh(v, np.zeros((0, 3), int))


def test_normals_and_areas_of_a_flat_grid():
    v, f = grid()
    np.testing.assert_allclose(mesh.face_normals(v, f), np.tile([0, 0, 1.0], (len(f), 1)))
    np.testing.assert_allclose(mesh.vertex_normals(v, f), np.tile([0, 0, 1.0], (len(v), 1)))
    assert mesh.face_areas(v, f).sum() == pytest.approx(9.0)
    assert mesh.mean_edge_length(v, f) == pytest.approx((24 + 9 * np.sqrt(2)) / 33)


def test_vertex_normals_of_an_octahedron_in_any_vertex_order():
    # every vertex of a regular octahedron has its outward axis as normal; a loose vertex has none
    v = np.array([[1.0, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0], [0, 0, 1], [0, 0, -1], [5, 5, 5]])
    f = np.array([[0, 2, 4], [2, 1, 4], [1, 3, 4], [3, 0, 4], [2, 0, 5], [1, 2, 5], [3, 1, 5], [0, 3, 5]])
    expected = np.vstack([v[:6], [[0, 0, 0]]])
    np.testing.assert_allclose(mesh.vertex_normals(v, f), expected, atol=1e-12)
    order = np.random.default_rng(0).permutation(len(v))
    inverse = np.argsort(order)
    np.testing.assert_allclose(mesh.vertex_normals(v[order], inverse[f]), expected[order], atol=1e-12)
    cross = np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]])
    np.testing.assert_array_equal(mesh.vertex_normals(v, f, face_cross=cross), mesh.vertex_normals(v, f))
    with pytest.raises(ValueError, match="index vertices"):
        mesh.vertex_normals(v[:5], f, face_cross=cross)


def test_submesh_drops_unreferenced_vertices_and_maps_back():
    v, f = grid()
    keep = np.zeros(len(f), bool)
    keep[:2] = True  # the first cell
    v2, f2, kept = mesh.submesh(v, f, keep)
    assert sorted(kept.tolist()) == [0, 1, 4, 5]
    np.testing.assert_array_equal(v2[f2], v[f[keep]])
    assert len(mesh.boundary_edges(f2)) == 4


def test_vertex_components_separates_pieces_and_loose_vertices():
    v, f = grid(3)
    v2 = np.vstack([v, v + 10.0, [[50.0, 0, 0]]])
    f2 = np.vstack([f, f + len(v)])
    count, labels = mesh.vertex_components(f2, len(v2))
    assert count == 3
    assert len(set(labels[: len(v)])) == 1 and len(set(labels[len(v) : 2 * len(v)])) == 1
    assert labels[0] != labels[len(v)] != labels[-1] != labels[0]


def test_row_norms_are_numpys_bit_for_bit():
    """``row_norms`` replaces ``np.linalg.norm(x, axis=1)`` on hot paths: the same values, bit for bit."""
    rng = np.random.default_rng(3)
    x = rng.normal(size=(1000, 3)) * np.exp(rng.uniform(-30, 30, size=(1000, 1)))
    x[:5] = [[0, 0, 0], [1e-300, 0, 0], [3, 4, 0], [1e150, 1e150, 0], [-2, 0, 0]]
    assert np.array_equal(mesh.row_norms(x), np.linalg.norm(x, axis=1))
