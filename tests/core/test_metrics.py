"""Identification / verification metrics on hand-made score matrices with known answers."""

import numpy as np
import pytest

from facerecon.core.recognition.metrics import (
    cmc,
    equal_error_rate,
    identification_ranks,
    rank_k_rate,
    roc,
    same_identity_mask,
    verification_rate_at_far,
)

# 4 probes against a gallery of 3 identities (a, b, c); lower = better.
GALLERY = np.array(["a", "b", "c"])
PROBES = np.array(["a", "b", "c", "a"])
SCORES = np.array(
    [
        [0.1, 0.5, 0.9],  # a: rank 1
        [0.2, 0.4, 0.9],  # b: a scores better -> rank 2
        [0.1, 0.2, 0.3],  # c: rank 3
        [0.3, 0.6, 0.7],  # a: rank 1
    ]
)


def test_ranks_cmc_and_rank_k_on_a_known_matrix():
    assert identification_ranks(SCORES, PROBES, GALLERY).tolist() == [1, 2, 3, 1]
    np.testing.assert_allclose(cmc(SCORES, PROBES, GALLERY), [0.5, 0.75, 1.0])
    assert rank_k_rate(SCORES, PROBES, GALLERY, k=1) == 0.5
    assert rank_k_rate(SCORES, PROBES, GALLERY, k=2) == 0.75
    np.testing.assert_allclose(cmc(SCORES, PROBES, GALLERY, max_rank=5), [0.5, 0.75, 1, 1, 1])


def test_similarity_scores_give_the_same_ranks_negated():
    assert identification_ranks(-SCORES, PROBES, GALLERY, lower_is_better=False).tolist() == [1, 2, 3, 1]


def test_several_gallery_entries_per_identity_use_the_best_one():
    gallery = np.array(["a", "b", "a"])
    scores = np.array([[0.5, 0.3, 0.2]])  # second 'a' beats 'b'
    assert identification_ranks(scores, ["a"], gallery).tolist() == [1]
    scores = np.array([[0.5, 0.3, 0.4]])  # both 'a' entries lose to 'b': rank 2, not 3
    assert identification_ranks(scores, ["a"], gallery).tolist() == [2]


def test_ties_count_against_the_probe():
    constant = np.zeros((4, 3))
    assert identification_ranks(constant, PROBES, GALLERY).tolist() == [3, 3, 3, 3]
    assert rank_k_rate(constant, PROBES, GALLERY) == 0.0


def test_unenrolled_probe_and_bad_shapes_are_clear_errors():
    with pytest.raises(ValueError, match="no gallery entry"):
        identification_ranks(SCORES, ["a", "b", "c", "z"], GALLERY)
    with pytest.raises(ValueError, match="shape"):
        identification_ranks(SCORES[:, :2], PROBES, GALLERY)
    with pytest.raises(ValueError, match="NaN"):
        identification_ranks(np.full((4, 3), np.nan), PROBES, GALLERY)
    with pytest.raises(ValueError, match="k must be"):
        rank_k_rate(SCORES, PROBES, GALLERY, k=0)


def test_roc_counts_and_verification_rate_at_far():
    mask = same_identity_mask(PROBES, GALLERY)
    assert mask.sum() == 4
    curve = roc(SCORES, mask)
    assert curve.genuine_count == 4 and curve.impostor_count == 8
    # genuine: 0.1 0.4 0.3 0.3; impostor: 0.5 0.9 0.2 0.9 0.1 0.2 0.6 0.7
    # threshold 0.1 accepts genuine 0.1 and impostor 0.1 -> VR 1/4 at FAR 1/8
    i = np.flatnonzero(curve.thresholds == 0.1)[0]
    assert curve.far[i] == 1 / 8 and curve.verification_rate[i] == 1 / 4
    assert verification_rate_at_far(curve, 0.0) == 0.0
    assert verification_rate_at_far(curve, 1 / 8) == 0.25
    # FAR 3/8 holds from threshold 0.2 to 0.4 (impostors 0.1, 0.2, 0.2): at 0.4 all genuine pass
    assert verification_rate_at_far(curve, 3 / 8) == 1.0
    assert verification_rate_at_far(curve, 0.2) == 0.25
    assert verification_rate_at_far(curve, 1.0) == 1.0
    assert np.all(np.diff(curve.far) >= 0) and np.all(np.diff(curve.verification_rate) >= 0)


def test_separable_scores_have_perfect_verification_and_zero_eer():
    scores = np.array([[0.1, 2.0], [3.0, 0.2]])
    curve = roc(scores, np.eye(2, dtype=bool))
    assert verification_rate_at_far(curve, 0.0) == 1.0
    assert equal_error_rate(curve) == 0.0


def test_eer_of_interleaved_scores():
    # genuine 1, 3; impostor 2, 4: at threshold 2 FAR = 1/2, FRR = 1/2
    scores = np.array([[1.0, 2.0], [4.0, 3.0]])
    curve = roc(scores, np.eye(2, dtype=bool))
    assert equal_error_rate(curve) == pytest.approx(0.5)


def test_roc_needs_both_kinds_of_pair():
    with pytest.raises(ValueError, match="genuine and impostor"):
        roc(np.ones((2, 2)), np.ones((2, 2), dtype=bool))
    with pytest.raises(ValueError, match="far must be"):
        verification_rate_at_far(roc(SCORES, same_identity_mask(PROBES, GALLERY)), 1.5)
