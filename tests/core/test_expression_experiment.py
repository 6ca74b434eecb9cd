"""The paper's expression protocol, small: 5 ICT subjects, partial ICP against p = 1 and PCA."""

import numpy as np
import pytest

from facerecon.evaluation.expression_experiment import run_experiment
from facerecon.evaluation.expression_set import (
    PAPER_TAKES,
    ScanSettings,
    generate_expression_set,
    parse_scan_name,
    protocol,
)
from facerecon.core.recognition.recognition import Scoring
from facerecon.evaluation.face_model import load_face_model


def test_protocol_puts_the_first_neutral_scan_of_each_subject_in_the_gallery():
    subjects = ["b", "b", "b", "a", "a", "a"]
    expressions = ["smile", "neutral", "neutral", "neutral", "sad", "frown"]
    takes = [1, 2, 1, 3, 1, 1]
    split = protocol(subjects, expressions, takes)
    assert split.gallery.tolist() == [2, 3]
    assert {k: v.tolist() for k, v in split.probe_sets.items()} == {
        "smile": [0], "sad": [4], "neutral": [1], "frown": [5], "whole": [0, 1, 4, 5]}
    with pytest.raises(ValueError, match="no neutral scan"):
        protocol(["a", "b"], ["neutral", "smile"], [1, 1])
    with pytest.raises(ValueError, match="no scans"):
        protocol([], [], [])


def test_scan_names_give_subject_expression_and_take():
    assert parse_scan_name("s07_smile_2") == ("s07", "smile", 2)
    assert parse_scan_name("anna-b_Neutral_10") == ("anna-b", "neutral", 10)
    for bad in ("s07_smile", "s07_smile_x", "a_b_c_1", "s07-smile-2"):
        with pytest.raises(ValueError, match="SUBJECT_EXPRESSION_TAKE"):
            parse_scan_name(bad)


@pytest.fixture(scope="module")
def small_set(ict_model_path):
    """5 look-alike subjects (identity coefficients halved) x (2 neutral, smile, surprise, sad),
    re-meshed by the virtual scanner, placed by the true frame with a 1 deg / 1 mm error."""
    model = load_face_model(ict_model_path)
    takes = {"neutral": 2, "smile": 1, "surprise": 1, "sad": 1}
    return generate_expression_set(model, 5, takes, seed=11, prepare="truth",
                                   settings=ScanSettings(identity_scale=0.5), workers=2)


def test_generated_scans_share_no_vertices_and_have_the_papers_size(small_set):
    assert len(small_set) == 25 and [s.name for s in small_set[:2]] == ["s00_neutral_1", "s00_neutral_2"]
    counts = [len(s.vertices) for s in small_set]
    assert 1700 < np.median(counts) < 2600  # the paper's ~2,000 vertices
    a, b = small_set[0], small_set[1]  # two neutral scans of one subject: no common vertex
    assert not (a.vertices[:, None, :] == b.vertices[None, :, :]).all(axis=2).any()
    assert all(0.6 <= s.strength <= 1.0 for s in small_set if s.expression != "neutral")
    assert PAPER_TAKES == {"neutral": 3, "smile": 2, "surprise": 2, "sad": 2}


def test_partial_icp_beats_all_pairs_and_pca_under_expressions(small_set):
    s = small_set
    result = run_experiment([(x.vertices, x.faces) for x in s], [x.subject for x in s],
                            [x.expression for x in s], [x.take for x in s],
                            scorings=[Scoring(1.0), Scoring(0.3)], workers=2,
                            icp_options={"tolerance": 1e-4}, warm_start=False)
    assert result.labels == ("p=1", "p=0.3")
    assert result.set_names == ("smile", "surprise", "sad", "neutral", "whole")
    sizes = result.set_sizes[:3]
    expressive = lambda rates: float(np.dot(rates[:3], sizes) / sizes.sum())  # noqa: E731
    all_pairs, partial, pca = expressive(result.rank1[0]), expressive(result.rank1[1]), expressive(result.pca_rank1)
    # measured: partial 15/15, all pairs 11/15, PCA 8/15
    assert partial >= 0.9
    assert partial >= all_pairs + 0.2
    assert partial >= pca + 0.2
    assert result.rank1[1, result.set_names.index("neutral")] == 1.0
