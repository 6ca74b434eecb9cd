"""Matrix evaluation: CMC, ROC, VR at FAR, EER overall and per expression subset, on matrices whose
answers are worked out by hand; labels from a CSV or from file names (scripts/all_vs_all.py)."""

import numpy as np
import pytest

from facerecon.core.recognition.matrix_eval import ROC_FARS, evaluate_matrix

# three subjects, a neutral then a smiling scan each
SUBJECTS = ["a", "a", "b", "b", "c", "c"]
EXPRESSIONS = ["neutral", "smile"] * 3
SAME = np.eye(6, dtype=bool)


def _matrix(impostor_low=False):
    """Genuine pairs score 1, impostors 5 (the diagonal 0); optionally b's smile scores 0.5 against a's
    neutral scan, better than its own subject."""
    s = np.where(np.equal.outer(SUBJECTS, SUBJECTS), 1.0, 5.0)
    np.fill_diagonal(s, 0.0)
    if impostor_low:
        s[3, 0] = 0.5
    return s


def test_a_perfect_matrix_scores_perfectly_in_every_subset():
    result = evaluate_matrix(_matrix(), SUBJECTS, SUBJECTS, EXPRESSIONS, EXPRESSIONS, same_scan=SAME)
    full = result["all"]
    # gallery: the first scan of each subject (0, 2, 4); probes: the other three
    assert (full.probes, full.gallery, full.genuine_trials, full.impostor_trials) == (3, 3, 6, 24)
    assert full.cmc == (1.0,) * 20 and full.vr_at_far == {0.001: 1.0, 0.01: 1.0} and full.eer == 0.0
    nve = result["neutral-vs-expression"]
    assert (nve.probes, nve.gallery, nve.genuine_trials, nve.impostor_trials, nve.rank1) == (3, 3, 3, 6, 1.0)


def test_one_impostor_below_the_genuine_scores_costs_rank_1_and_the_low_far_rates():
    result = evaluate_matrix(_matrix(True), SUBJECTS, SUBJECTS, EXPRESSIONS, EXPRESSIONS, same_scan=SAME)
    full = result["all"]
    assert full.cmc[:3] == (2 / 3, 1.0, 1.0) and full.rank1 == pytest.approx(2 / 3)
    # accepting every genuine pair (threshold 1) accepts that impostor: FAR 1/24 > 0.01
    assert full.vr_at_far == {0.001: 0.0, 0.01: 0.0} and full.min_far == pytest.approx(1 / 24)
    assert full.roc_vr[ROC_FARS.index(1.0)] == 1.0
    k = max(i for i, f in enumerate(ROC_FARS) if f < 1 / 24)
    assert full.roc_vr[k] == 0.0 and full.roc_vr[k + 1] == 1.0
    assert 0 < full.eer < 1 / 6
    assert result["neutral-vs-expression"].rank1 == pytest.approx(2 / 3)


def test_a_subset_without_probes_or_genuine_trials_reports_none():
    nvn = evaluate_matrix(_matrix(), SUBJECTS, SUBJECTS, EXPRESSIONS, EXPRESSIONS, same_scan=SAME)["neutral-vs-neutral"]
    # one neutral scan per subject: every neutral scan is a gallery scan, and no genuine pair remains
    assert (nvn.probes, nvn.genuine_trials, nvn.impostor_trials) == (0, 0, 6)
    assert nvn.cmc is None and nvn.vr_at_far is None and nvn.eer is None


def test_without_expression_labels_only_all_and_the_diagonal_counts_when_told():
    s = _matrix()
    s[np.arange(6), np.arange(6)] = 9.0  # a self-match that would be the worst impostor
    assert list(evaluate_matrix(s, SUBJECTS, SUBJECTS, same_scan=SAME)) == ["all"]
    assert evaluate_matrix(s, SUBJECTS, SUBJECTS, same_scan=SAME)["all"].eer == 0.0
    assert evaluate_matrix(s, SUBJECTS, SUBJECTS)["all"].eer > 0.0  # the diagonal is then a genuine trial


def test_an_unfinished_matrix_or_wrong_labels_are_clear_errors():
    s = _matrix()
    s[2, 3] = np.nan
    with pytest.raises(ValueError, match="1 NaN.*finished"):
        evaluate_matrix(s, SUBJECTS, SUBJECTS)
    with pytest.raises(ValueError, match="5 row and 6 column"):
        evaluate_matrix(_matrix(), SUBJECTS[:5], SUBJECTS)


def test_labels_come_from_a_csv_or_from_either_file_name_pattern(tmp_path):
    import all_vs_all  # scripts/ is on sys.path (tests/conftest.py)

    files = [tmp_path / n for n in ("s01_neutral_1.ply", "s01_smile_1.ply", "s02_neutral_1.ply")]
    assert all_vs_all.read_labels(files) == (["s01", "s01", "s02"], ["neutral", "smile", "neutral"])
    frgc = [tmp_path / n for n in ("04203d436.abs", "04203d440.abs", "04217d399.abs")]
    assert all_vs_all.read_labels(frgc) == (["04203", "04203", "04217"], None)
    assert all_vs_all.read_labels([tmp_path / "face.ply"]) == (None, None)
    table = tmp_path / "labels.csv"
    table.write_text("file,subject,expression\nface.ply,anna,Neutral\nother,bob,smile\n")
    assert all_vs_all.read_labels([tmp_path / "face.ply", tmp_path / "other.obj"], table) == (
        ["anna", "bob"], ["neutral", "smile"])
    with pytest.raises(ValueError, match="no row for 1 scan.*third"):
        all_vs_all.read_labels([tmp_path / "face.ply", tmp_path / "third.ply"], table)
