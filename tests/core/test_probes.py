"""Probes with known partial overlap: exact group sizes, points where they are said to be."""

import numpy as np
import pytest

from facerecon.core.face.synthetic import synthetic_face
from facerecon.core.geometry.surface import Surface
from facerecon.evaluation.probes import partial_probe, sample_surface


@pytest.fixture(scope="module")
def face():
    return synthetic_face(n_vertices=1500)


def test_sample_surface_lies_on_the_mesh(face):
    pts, tri = sample_surface(face.vertices, face.faces, 500, np.random.default_rng(0))
    assert Surface(face.vertices, face.faces).closest_points(pts)[1].max() < 1e-9
    assert len(np.unique(tri)) > 300


def test_partial_probe_groups(face):
    probe = partial_probe(face.vertices, face.faces, 1000, np.random.default_rng(1))
    assert len(probe.points) == 1000
    assert probe.inlier.sum() == 800 and probe.outlier.sum() == 50
    d = Surface(probe.reference_vertices, probe.reference_faces).closest_points(probe.points)[1]
    assert d[probe.inlier].max() < 1e-9
    assert d[~probe.inlier].min() > 2.0  # beyond points are >= 3 mm past the cut, outliers lifted


def test_partial_probe_rejects_bad_fractions(face):
    with pytest.raises(ValueError, match="overlap"):
        partial_probe(face.vertices, face.faces, 100, np.random.default_rng(0), overlap=0.9, outliers=0.2)
