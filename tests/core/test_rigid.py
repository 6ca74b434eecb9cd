import numpy as np
import pytest

from facerecon.core.geometry import rigid


def test_kabsch_recovers_a_similarity_transform_exactly():
    rng = np.random.default_rng(1)
    p = rng.normal(size=(50, 3)) * 30
    r_true = rigid.random_rotation(rng)
    q = rigid.apply(p, r_true, [5.0, -2.0, 40.0], scale=1.3)
    r, t, s = rigid.kabsch(p, q, with_scale=True)
    assert rigid.rotation_angle_deg(r, r_true) < 1e-6
    assert s == pytest.approx(1.3, rel=1e-9)
    np.testing.assert_allclose(t, [5.0, -2.0, 40.0], atol=1e-8)


def test_kabsch_never_returns_a_reflection():
    rng = np.random.default_rng(2)
    p = rng.normal(size=(20, 3))
    q = p * np.array([-1.0, 1.0, 1.0])  # a mirror image: best proper rotation, det = +1
    r, _ = rigid.kabsch(p, q)
    assert np.linalg.det(r) == pytest.approx(1.0)


def test_euler_matches_blender_xyz_order_and_matrix4_round_trips():
    r = rigid.euler_xyz(90, 0, 0)
    np.testing.assert_allclose(r @ [0, 1, 0], [0, 0, 1], atol=1e-12)
    m = rigid.to_matrix4(rigid.euler_xyz(10, 20, 30), [1, 2, 3])
    r2, t2 = rigid.from_matrix4(m)
    ri, ti = rigid.invert(r2, t2)
    rc, tc = rigid.compose(ri, ti, r2, t2)
    np.testing.assert_allclose(rc, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(tc, 0, atol=1e-12)


def test_kabsch_rejects_too_few_pairs():
    with pytest.raises(ValueError, match="at least 3"):
        rigid.kabsch(np.zeros((2, 3)), np.zeros((2, 3)))
