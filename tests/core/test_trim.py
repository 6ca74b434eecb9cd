"""The p-rate rule (core.registration.trim): one check, one kept count, one trimmed RMS; partial ICP's
per-step selection (fixed p-rate, and the automatic overlap of ``trim_kernel`` against a plain numpy
reference)."""

import numpy as np
import pytest

from facerecon.core.registration.icp import _selector as selector
from facerecon.core.registration.trim import check_p_rate, kept_count, rms, trimmed_rms
from facerecon.core.registration.trim_kernel import ascending


def test_check_p_rate_accepts_fractions_auto_and_numbers_from_a_command_line():
    assert check_p_rate(0.5) == 0.5 and check_p_rate(1) == 1.0 and check_p_rate(np.float32(0.25)) == 0.25
    assert check_p_rate("0.3") == 0.3 and check_p_rate("auto") == "auto"
    for bad in (0.0, 1.5, -0.1, "half", True, None, [0.5]):
        with pytest.raises(ValueError, match="p_rate"):
            check_p_rate(bad)
    with pytest.raises(ValueError, match="--score must be a number in \\(0, 1\\], got 'auto'"):
        check_p_rate("auto", "--score", auto=False)


def test_kept_count_rounds_and_is_bounded_by_the_minimum_and_n():
    assert kept_count(0.5, 2000) == 1000 and kept_count(0.8, 7) == 6  # round(5.6)
    assert kept_count(0.01, 100) == 3 and kept_count(0.01, 100, at_least=1) == 1
    assert kept_count(1.0, 2) == 2  # never more than there are


def test_trimmed_rms_of_the_smallest_distances_per_row():
    rng = np.random.default_rng(0)
    d = rng.uniform(0.0, 5.0, (4, 50))
    k = 20
    expected = [np.sqrt(np.mean(np.sort(row)[:k] ** 2)) for row in d]
    np.testing.assert_allclose(trimmed_rms(d, k), expected, rtol=1e-12)
    assert trimmed_rms(d[0], k) == pytest.approx(expected[0], rel=1e-12)
    assert trimmed_rms(d[0], 80) == pytest.approx(rms(d[0]), rel=1e-12)  # more than there are: all
    assert rms([]) == 0.0


def test_partial_icp_and_recognition_score_the_same_best_fraction():
    """``partial_icp(score_rate=r).score`` and ``Scoring(p, r).score`` come from one count."""
    from facerecon.core.face.synthetic import synthetic_face
    from facerecon.core.geometry.surface import Surface
    from facerecon.core.recognition.recognition import Scoring
    from facerecon.core.registration.icp import partial_icp

    face = synthetic_face(n_vertices=800)
    probe = face.vertices[::3] + [0.0, 0.0, 0.4]
    result = partial_icp(probe, Surface(face.vertices, face.faces), p_rate=0.6, score_rate=0.3)
    assert Scoring(0.6, 0.3).score(result) == pytest.approx(result.score, rel=1e-12)
    assert result.kept.sum() == kept_count(0.6, len(probe))


def _auto_reference(dist, lo, hi, lam, resolution):
    """The automatic overlap as its rule says, in numpy: sort, running sum of the squares (those up
    to ``resolution`` as zero), ``e(xi) / xi^(1 + lam)`` over the counts in [lo n, hi n], the last
    of equal minima."""
    n = len(dist)
    order = np.argsort(dist, kind="stable")
    counts = np.arange(1, n + 1)
    first = min(max(3, int(np.ceil(lo * n))), n)
    last = max(first, int(np.floor(hi * n)))
    sq = np.square(np.where(dist[order] > resolution, dist[order], 0.0))
    kept = counts[first - 1 : last]
    objective = np.cumsum(sq)[first - 1 : last] / kept / (kept / n) ** (1.0 + lam)
    best = len(objective) - 1 - int(np.argmin(objective[::-1]))
    return order[: first + best]


@pytest.mark.parametrize("n", [3, 7, 200, 5000])
def test_auto_selection_keeps_what_the_rule_says_smallest_first(n):
    """Half-normal noise plus a far tail (the tail trimmed), exact zeros and ties (equal distances
    in their given order), every range: the reference's pairs in its order, bit for bit."""
    rng = np.random.default_rng(n)
    for trial in range(4):
        d = np.abs(rng.normal(0.0, 0.1, n))
        d[: n // 5] += rng.uniform(2.0, 5.0, n // 5)  # not overlapping
        d[rng.integers(0, n, n // 10)] = 0.0
        d[rng.integers(0, n, n // 10)] = 1e-12  # below the resolution
        d[rng.integers(0, n, n // 4)] = d[0]  # ties
        for lo, hi in [(0.4, 1.0), (0.1, 0.95), (1.0, 1.0)]:
            kept = selector("auto", n, (lo, hi), 2.0, 1e-9)(d)
            assert np.array_equal(kept, _auto_reference(d, lo, hi, 2.0, 1e-9))
    assert len(selector("auto", 1000, (0.4, 1.0), 2.0, 1e-9)(np.r_[np.full(800, 0.1), np.full(200, 9.0)])) == 800


def test_ascending_order_is_the_stable_argsort():
    rng = np.random.default_rng(2)
    close = 0.1 + np.spacing(0.1) * rng.integers(0, 1 << 22, 3000)  # differ in the low bits only
    for values in (rng.normal(0, 1, 3000), np.round(rng.uniform(0, 5, 3000), 1), close, -close, np.zeros(5),
                   np.zeros(0),
                   np.array([3.0, -1.0, np.inf, 0.0, -0.5, 2.0, -np.inf, 1.0, -0.0, np.nan, 0.0, 1e-300, -1e-300])):
        assert np.array_equal(ascending(values), np.argsort(values, kind="stable"))


def test_fixed_selection_keeps_the_smallest_count():
    d = np.random.default_rng(3).uniform(0, 1, 101)
    assert np.array_equal(np.sort(selector(0.5, 101, (0.4, 1.0), 2.0, 1e-9)(d)), np.sort(np.argsort(d)[:50]))
    assert np.array_equal(selector(1.0, 101, (0.4, 1.0), 2.0, 1e-9)(d), np.arange(101))
    with pytest.raises(ValueError, match="overlap_range"):
        selector("auto", 101, (0.5, 0.4), 2.0, 1e-9)
