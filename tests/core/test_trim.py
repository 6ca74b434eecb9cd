"""The p-rate rule (core.registration.trim): one check, one kept count, one trimmed RMS."""

import numpy as np
import pytest

from facerecon.core.registration.trim import check_p_rate, kept_count, rms, trimmed_rms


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
