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
