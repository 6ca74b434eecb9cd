"""Elliptical-cylinder crop, raw-scan segmentation, spike repair, simplification."""

import numpy as np
import pytest

from facerecon.core.face.align import align_face
from facerecon.core.face.crop import crop_face, inside_ellipse
from facerecon.core.face.segment import despike, nose_candidates, segment_raw_scan
from facerecon.core.face.synthetic import synthetic_face
from facerecon.core.geometry import rigid
from facerecon.core.geometry.simplify import simplify
from facerecon.core.geometry.surface import Surface
from facerecon.evaluation import scanner

from helpers import renumbered


@pytest.fixture(scope="module")
def face():
    return synthetic_face(n_vertices=6000)


def test_crop_keeps_exactly_the_triangles_inside_the_cylinder(face):
    crop = crop_face(face.vertices, face.faces)
    inside = inside_ellipse(face.vertices)
    expected = inside[face.faces].all(axis=1)
    assert len(crop.faces) == expected.sum()  # one piece: nothing else dropped
    np.testing.assert_array_equal(crop.vertices, face.vertices[crop.kept])
    assert inside[crop.kept].all()
    assert len(np.unique(crop.faces)) == len(crop.vertices)  # no unreferenced vertex
    # paper's region: cheek to cheek (|x| up to 60) and chin to forehead (y from -60 to 100)
    lo, hi = crop.vertices.min(axis=0), crop.vertices.max(axis=0)
    assert lo[0] < -55 and hi[0] > 55 and lo[1] < -55 and hi[1] > 95


def test_crop_with_an_alignment_returns_the_aligned_face(face):
    r, t = rigid.euler_xyz(30, -50, 10), np.array([100.0, 20, -300])
    posed = rigid.apply(face.vertices, r, t)
    a = align_face(posed, face.faces)
    crop = crop_face(posed, face.faces, a)
    np.testing.assert_allclose(crop.vertices, a.to_canonical(posed[crop.kept]))
    small = crop_face(posed, face.faces, a, x1=0, y1=0, a=30, b=30)
    assert np.linalg.norm(small.vertices[:, :2], axis=1).max() <= 30.0 + 1e-9
    assert len(small.vertices) < len(crop.vertices)


def test_crop_keeps_only_the_piece_with_the_nose(face):
    back = face.vertices * [1, 1, -1] + [0, 0, -200.0]  # a second surface behind, same x-y footprint
    v = np.vstack([face.vertices, back])
    f = np.vstack([face.faces, face.faces[:, ::-1] + len(face.vertices)])
    crop = crop_face(v, f)
    assert crop.kept.max() < len(face.vertices)


def test_crop_rejects_bad_parameters_and_empty_crops(face):
    with pytest.raises(ValueError, match="positive"):
        crop_face(face.vertices, face.faces, a=0)
    with pytest.raises(ValueError, match="finite"):
        crop_face(face.vertices, face.faces, y1=np.nan)
    with pytest.raises(ValueError, match="no triangle"):
        crop_face(face.vertices + [500.0, 0, 0], face.faces)


def test_raw_scan_segmentation_keeps_the_face_and_drops_the_shoulders(face):
    rng = np.random.default_rng(3)
    raw = scanner.raw_head_scan(face.vertices, face.faces, rng, pose=(rigid.euler_xyz(10, 30, -20), np.zeros(3)),
                                spacing=2.0, noise=0.2)
    v, spikes = scanner.add_spikes(raw.vertices, raw.faces, 0.005, height=20.0, rng=rng)
    seg = segment_raw_scan(v, raw.faces)
    assert np.linalg.norm(seg.nose_tip - raw.nose_tip) < 10.0
    labels = raw.labels[seg.kept]
    assert (labels == scanner.SHOULDERS).sum() == 0
    assert (labels == scanner.FACE).mean() > 0.8
    assert np.isin(np.flatnonzero(raw.labels == scanner.FACE), seg.kept).mean() > 0.7


def test_nose_candidates_ignore_spikes(face):
    rng = np.random.default_rng(5)
    v, f = scanner.range_scan(face.vertices, face.faces, spacing=2.0)
    spiky, spikes = scanner.add_spikes(v, f, 0.01, height=25.0, rng=rng)
    best = nose_candidates(spiky, f).points[0]
    assert np.linalg.norm(best - face.nose_tip) < 10.0  # 5 mm samples, 9 mm median: the segment's centre
    assert np.linalg.norm(spiky[spikes] - best, axis=1).min() > 1.0  # not a spike


def test_despike_puts_spikes_back_and_leaves_the_rest(face):
    rng = np.random.default_rng(6)
    v, f = scanner.range_scan(face.vertices, face.faces, spacing=2.0, noise=0.2, rng=rng)
    spiky, spikes = scanner.add_spikes(v, f, 0.005, rng=rng)
    fixed = despike(spiky, f)
    err = np.linalg.norm(fixed - v, axis=1)
    assert np.median(err[spikes]) < 1.0 and np.percentile(err[spikes], 90) < 2.0
    assert (err[~spikes] > 1e-9).mean() < 0.01


def test_simplify_reaches_the_vertex_budget_with_input_vertices(face):
    v, f = scanner.range_scan(face.vertices, face.faces, spacing=1.5)
    s = simplify(v, f, 2000)
    assert abs(len(s.vertices) - 2000) <= 0.06 * 2000
    np.testing.assert_array_equal(s.vertices, v[s.kept])
    _, d, _ = Surface(s.vertices, s.faces).closest_points(v)
    assert np.median(d) < 0.3 and d.max() < 4.0
    same = simplify(v[:500], f[(f < 500).all(axis=1)], 2000)
    assert len(same.vertices) <= 500
    with pytest.raises(ValueError, match="target_vertices"):
        simplify(v, f, 2)


def test_simplify_keeps_the_same_vertices_and_triangles_for_any_vertex_and_face_order(face):
    """A renumbered mesh (vertices and triangles shuffled) simplifies to the same mesh, row by row:
    the representative of a cell is chosen among vertices at equal distance from its mean, and
    two collapsed triangles of opposite orientation on one corner triple keep one of them."""
    v, f = scanner.range_scan(face.vertices, face.faces, spacing=1.5)
    a = simplify(v, f, 2000)
    for seed in range(3):
        sv, sf, perm = renumbered(v, f, np.random.default_rng(seed))
        b = simplify(sv, sf, 2000)
        np.testing.assert_array_equal(b.vertices, a.vertices)
        np.testing.assert_array_equal(b.faces, a.faces)
        np.testing.assert_array_equal(perm[b.kept], a.kept)
        assert b.cell == a.cell
