"""Point clouds in: text point files, scanner-grid detection and range-image triangles."""

import numpy as np
import pytest

from facerecon.core.face.synthetic import synthetic_face
from facerecon.core.geometry.mesh import boundary_edges
from facerecon.core.geometry.point_text import read_point_text
from facerecon.core.geometry.range_image import grid_projection, range_image_triangles
from facerecon.evaluation import scanner


@pytest.fixture(scope="module")
def face():
    return synthetic_face(n_vertices=6000)


def _shuffle(points, seed=0):
    return points[np.random.default_rng(seed).permutation(len(points))]


def test_an_orthographic_range_scan_in_any_point_order_becomes_its_grid_mesh(face):
    scan_v, scan_f = scanner.range_scan(face.vertices, face.faces, spacing=2.0)  # meshed by the scanner
    points = _shuffle(scan_v)
    grid = grid_projection(points)
    assert grid is not None and grid.kind == "orthographic"
    assert grid.step == pytest.approx(2.0, rel=0.01)
    tri = range_image_triangles(points, grid)
    # about as many triangles as the scanner's own grid mesh, none longer than a grid diagonal in x-y
    assert len(tri) == pytest.approx(len(scan_f), rel=0.1)
    xy = points[tri][:, :, :2]
    assert np.linalg.norm(xy - np.roll(xy, 1, axis=1), axis=2).max() <= 2.0 * np.sqrt(2) + 1e-6


def test_a_perspective_scan_from_the_origin_is_detected_and_holes_stay_open():
    # a scanner at the origin looking along -z: one point per pixel ray, a sphere cap ~1 m away
    u, v = np.meshgrid(np.linspace(-0.1, 0.1, 101), np.linspace(-0.12, 0.12, 121))
    rays = np.c_[u.ravel(), v.ravel(), -np.ones(u.size)]
    rays /= np.linalg.norm(rays, axis=1, keepdims=True)
    depth = 1000.0 - 80.0 * np.sqrt(np.clip(1 - (u.ravel() ** 2 + v.ravel() ** 2) / 0.03, 0, 1))
    points = rays * depth[:, None]
    hole = np.hypot(u.ravel() - 0.03, v.ravel()) < 0.02  # no return inside a 4 cm disc (an eye)
    points = _shuffle(points[~hole])
    grid = grid_projection(points)
    assert grid is not None and grid.kind == "perspective"
    tri = range_image_triangles(points, grid)
    edges = boundary_edges(tri)
    centre = points[edges].mean(axis=1)
    # the hole's rim is a boundary: some boundary edges lie around it, none crosses it
    rim = np.hypot(centre[:, 0] / -centre[:, 2] - 0.03, centre[:, 1] / -centre[:, 2]) < 0.025
    assert rim.sum() > 20
    middle = points[tri].mean(axis=1)
    assert not (np.hypot(middle[:, 0] / -middle[:, 2] - 0.03, middle[:, 1] / -middle[:, 2]) < 0.015).any()


def test_a_depth_step_is_not_bridged(face):
    points = scanner.range_scan(face.vertices, face.faces, spacing=2.0)[0].copy()
    spike = np.argmax(points[:, 2])
    points[spike, 2] += 40.0  # a spike 40 mm in front of the nose tip
    tri = range_image_triangles(points)
    assert spike not in tri


def test_points_sampled_anywhere_on_a_surface_are_no_range_image(face):
    rng = np.random.default_rng(3)
    points = face.vertices[rng.choice(len(face.vertices), 3000, replace=False)] + rng.normal(0, 0.3, (3000, 3))
    assert grid_projection(points) is None
    with pytest.raises(ValueError, match="scanner's grid"):
        range_image_triangles(points)


def test_text_point_files_whitespace_commas_headers_and_extra_columns(tmp_path):
    pts = np.random.default_rng(0).normal(0, 50, (20, 3))
    spaced = tmp_path / "a.xyz"
    spaced.write_text("\n".join(f"{x:.6f}\t {y:.6f}  {z:.6f}" for x, y, z in pts) + "\n")
    comma = tmp_path / "b.pts"
    comma.write_text("20\n" + "\n".join(f"{x:.6f},{y:.6f},{z:.6f},0.1,0.2,0.9" for x, y, z in pts))
    header = tmp_path / "c.asc"
    header.write_text("# scanner export\nx y z intensity\n" + "\n".join(f"{x} {y} {z} 7" for x, y, z in pts))
    for path in (spaced, comma, header):
        np.testing.assert_allclose(read_point_text(path), pts, atol=1e-6)


def test_text_point_files_with_nan_inf_or_no_points_are_refused(tmp_path):
    bad = tmp_path / "bad.xyz"
    bad.write_text("0 0 0\n1 nan 0\ninf 1 -inf\n")
    with pytest.raises(ValueError, match="3 coordinate"):
        read_point_text(bad)
    empty = tmp_path / "empty.txt"
    empty.write_text("no numbers here\n1 2\n")
    with pytest.raises(ValueError, match="no 'x y z' lines"):
        read_point_text(empty)
