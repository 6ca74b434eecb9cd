import numpy as np
import pytest

from facerecon.core.photo import pixel_shuffle as ps


def test_sequence_forward_and_backward():
    assert [ps.gibonacci(k) for k in range(19)] == [0, 1, 1, 1, 2, 3, 4, 6, 9, 13, 19, 28, 41, 60, 88, 129, 189,
                                                    277, 406]
    for k in range(-30, 30):  # the recurrence holds across zero in both directions
        assert ps.gibonacci(k) == ps.gibonacci(k - 1) + ps.gibonacci(k - 3)


def test_parameters_for_the_thesis_crop():
    p = ps.shuffle_parameters(320, 400)
    assert (p.n, p.side) == (18, 406)
    assert p.matrix == ((-12, 129), (-5, 189))
    assert round(np.linalg.det(np.array(p.matrix, float))) % p.side in (1, p.side - 1)


def test_pass_table_first_row_matches_andersons_88_table():
    assert ps.pass_table(14)[0, :8].tolist() == [0, 60, 32, 4, 64, 36, 8, 68]


@pytest.mark.parametrize("size", [(320, 400), (88, 88), (1, 1), (7, 3), (100, 37), (406, 406), (407, 12)])
def test_order_is_a_permutation_of_every_pixel(size):
    w, h = size
    order = ps.shuffle_order(w, h)
    assert order.shape == (w * h,)
    assert np.array_equal(np.sort(order), np.arange(w * h))


def test_pixels_are_visited_in_the_pass_the_table_says():
    w, h = 88, 88
    order = ps.shuffle_order(w, h)
    visit = np.empty(w * h, np.int64)
    visit[order] = np.arange(w * h)
    passes = visit // ps.shuffle_parameters(w, h).side  # the square torus: N visits per pass
    assert np.array_equal(passes.reshape(h, w), ps.pass_table(14))


def test_prefix_is_spread_evenly_over_the_image():
    w, h = 320, 400
    order = ps.shuffle_order(w, h)
    prefix = order[: w * h // 64]  # cell size 8: one pixel in 64
    i, j = np.divmod(prefix, w)
    counts = np.histogram2d(i, j, bins=(10, 8), range=((0, h), (0, w)))[0]
    expected = len(prefix) / 80
    assert counts.min() > 0.85 * expected and counts.max() < 1.15 * expected
    # and no clumping: the nearest other kept pixel is never much closer than the cell spacing
    from scipy.spatial import cKDTree

    d, _ = cKDTree(np.c_[i, j]).query(np.c_[i, j], k=2)
    assert d[:, 1].min() >= 4.0


def test_order_is_cached_and_read_only():
    a = ps.shuffle_order(320, 400)
    assert a is ps.shuffle_order(320, 400)
    with pytest.raises(ValueError):
        a[0] = 1


@pytest.mark.parametrize("bad", [(0, 10), (10, -1), (2.5, 3)])
def test_bad_sizes_are_refused(bad):
    with pytest.raises(ValueError, match="image size"):
        ps.shuffle_order(*bad)
