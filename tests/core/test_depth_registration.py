"""Batched registration onto depth images: known rigid moves are undone, outliers trimmed."""

import numpy as np
import pytest

from facerecon.core.face.synthetic import random_identity, synthetic_face
from facerecon.core.geometry import rigid
from facerecon.core.geometry.depth_image import DepthGrid, depth_image
from facerecon.core.registration.depth_registration import depth_stack, register_to_depth

GRID = DepthGrid(-70.0, 70.0, -70.0, 110.0, 1.0)


@pytest.fixture(scope="module")
def faces():
    rng = np.random.default_rng(2)
    return [synthetic_face(random_identity(rng), n_vertices=4000) for _ in range(3)]


@pytest.fixture(scope="module")
def stack(faces):
    return depth_stack(np.stack([depth_image(f.vertices, f.faces, GRID) for f in faces]), GRID)


def _moved_points(face, rng, count=600):
    """Vertices of the face's middle (away from its border), moved by 2 deg / 1.5 mm."""
    v = face.vertices[(np.abs(face.vertices[:, 0]) < 45) & (np.abs(face.vertices[:, 1] - 10) < 60)]
    v = v[rng.permutation(len(v))[:count]]
    r, t = rigid.random_rotation(rng, 2.0), rng.uniform(-1.5, 1.5, 3)
    return v, rigid.apply(v, r, t)


def test_a_known_move_is_undone_on_the_right_image(faces, stack):
    rng = np.random.default_rng(0)
    for k in range(3):
        original, moved = _moved_points(faces[k], rng)
        fit = register_to_depth(moved, stack, GRID, p_rate=1.0, iterations=6)
        # measured: 0.05 mm RMS (the bilinear depth image's own error), points back within 0.03 mm
        assert int(np.argmin(fit.rms)) == k and fit.rms[k] < 0.1 < 0.5 < np.delete(fit.rms, k).min()
        back = rigid.apply(moved, fit.rotation[k], fit.translation[k])
        assert np.abs(back - original).max() < 0.1 < 1.0 < np.abs(moved - original).max()


def test_outliers_are_trimmed(faces, stack):
    rng = np.random.default_rng(1)
    original, moved = _moved_points(faces[0], rng, 500)
    bad = rng.random(len(moved)) < 0.1
    moved[bad, 2] += rng.uniform(8, 20, bad.sum())  # 10 % of the points 8-20 mm off the face
    fit = register_to_depth(moved, stack[:1], GRID, p_rate=0.85, iterations=6)
    back = rigid.apply(moved[~bad], fit.rotation[0], fit.translation[0])
    assert np.abs(back - original[~bad]).max() < 0.1
    untrimmed = register_to_depth(moved, stack[:1], GRID, p_rate=1.0, iterations=6)
    assert untrimmed.rms[0] > 10 * fit.rms[0]


def test_points_off_every_image_and_bad_arguments(stack):
    far = np.random.default_rng(3).uniform(-10, 10, (50, 3)) + [500.0, 0.0, 0.0]
    fit = register_to_depth(far, stack, GRID, iterations=3)
    assert np.isinf(fit.rms).all()
    np.testing.assert_array_equal(fit.rotation, np.broadcast_to(np.eye(3), (3, 3, 3)))
    with pytest.raises(ValueError, match="p_rate"):
        register_to_depth(far, stack, GRID, p_rate=0.0)
    with pytest.raises(ValueError, match="points"):
        register_to_depth(far[:2], stack, GRID)
    with pytest.raises(ValueError, match="images must have shape"):
        depth_stack(np.zeros((2, 5, 5)), GRID)
