"""Gallery / probe scoring by partial ICP on procedural faces whose identities are known."""

import numpy as np
import pytest

from facerecon.core.geometry import rigid
from facerecon.core.recognition import recognition
from facerecon.core.recognition.metrics import rank_k_rate
from facerecon.core.registration.icp import partial_icp
from facerecon.core.recognition.recognition import (
    PAPER_P_RATES,
    SINGLE_PAIR,
    Gallery,
    Matcher,
    Pruning,
    Scoring,
    paper_sweep,
)
from facerecon.core.face.synthetic import FaceExpression, random_identity, synthetic_face
from facerecon.evaluation.scanner import range_scan

N_IDENTITIES = 5


@pytest.fixture(scope="module")
def faces():
    """Gallery: 5 neutral faces. Probes: each identity re-scanned (no shared vertices), moved by
    up to 2 deg / 2 mm, neutral and smiling."""
    rng = np.random.default_rng(3)
    ids = [random_identity(rng) for _ in range(N_IDENTITIES)]
    gallery = [(s.vertices, s.faces) for s in (synthetic_face(i, n_vertices=2000) for i in ids)]

    def probe(ident, expression):
        s = synthetic_face(ident, expression, n_vertices=2500)
        moved = rigid.apply(s.vertices, rigid.random_rotation(rng, 2.0), rng.uniform(-2, 2, 3))
        return range_scan(moved, s.faces, spacing=4.0, noise=0.1, rng=rng)[0]

    neutral = [probe(i, None) for i in ids]
    smile = [probe(i, FaceExpression(smile=0.9)) for i in ids]
    return gallery, neutral, smile


@pytest.fixture(scope="module")
def gallery(faces):
    return Gallery(faces[0], names=[f"face{i}" for i in range(N_IDENTITIES)], labels=np.arange(N_IDENTITIES))


def test_rescanned_faces_are_identified_and_genuine_scores_are_small(gallery, faces):
    _, neutral, smile = faces
    labels = np.arange(N_IDENTITIES)
    with Matcher(gallery, icp_options={"max_iterations": 30}) as m:
        scores = m.scores(neutral + smile, [Scoring(1.0), Scoring(0.4)])
    assert scores.shape == (2, 2 * N_IDENTITIES, N_IDENTITIES)
    probe_labels = np.concatenate([labels, labels])
    neutral, smiling = slice(0, N_IDENTITIES), slice(N_IDENTITIES, None)
    for k in range(2):
        assert rank_k_rate(scores[k, neutral], labels, labels) == 1.0
    # the smile moves the lower face: all pairs (p = 1) may be fooled, the best 40 % are not
    assert rank_k_rate(scores[1, smiling], labels, labels) == 1.0
    genuine = scores[1][np.arange(2 * N_IDENTITIES), probe_labels]
    impostor = np.where(probe_labels[:, None] == labels[None, :], np.inf, scores[1]).min(axis=1)
    # a re-scanned neutral face fits its own gallery face far better than any other face
    assert 3 * genuine[neutral].max() < impostor.min()


def test_a_process_pool_gives_the_same_scores(gallery, faces):
    probes = faces[2][:2]
    scorings = [Scoring(0.8), Scoring(1.0, SINGLE_PAIR)]
    options = {"max_iterations": 10}
    with Matcher(gallery, workers=1, icp_options=options) as m:
        serial = m.scores(probes, scorings)
    with Matcher(gallery, workers=2, icp_options=options) as m:
        pooled = m.scores(probes, scorings)
        again = m.scores(probes[::-1], scorings)  # the pool is reused
    np.testing.assert_array_equal(serial, pooled)
    np.testing.assert_array_equal(serial[:, ::-1], again)


@pytest.fixture
def icp_calls(monkeypatch):
    """Every partial_icp call the recognition module makes: (p_rate, result, initial)."""
    calls = []

    def recording_icp(points, surface, p_rate=1.0, **kw):
        calls.append((p_rate, partial_icp(points, surface, p_rate, **kw), kw["initial"]))
        return calls[-1][1]

    monkeypatch.setattr(recognition, "partial_icp", recording_icp)
    return calls


def test_the_paper_sweep_runs_one_icp_per_p_rate_and_reads_score_rates_from_it(gallery, faces, icp_calls):
    results = icp_calls
    sweep = paper_sweep() + (Scoring(1.0, 0.5),)
    assert [s.label for s in sweep][-3:] == ["p=1", "single pair", "p=1, E from best 0.5"]
    probe = faces[2][0]
    options = {"max_iterations": 5}
    with Matcher(Gallery(faces[0][:1]), icp_options=options) as m:
        scores = m.scores([probe], sweep)[:, 0, 0]
    assert [p for p, _, _ in results] == list(PAPER_P_RATES)[::-1]  # 12 runs for 14 columns
    assert all(initial is None for _, _, initial in results)  # each from the canonical alignment
    full = results[0][1]
    assert scores[11] == full.rms
    assert scores[12] == full.distances.min()
    # the score rate read from the p = 1 run is what partial_icp's own score_rate gives
    own = partial_icp(probe, m.gallery.surfaces[0], 1.0, score_rate=0.5, **options)
    assert scores[13] == pytest.approx(own.score, rel=1e-12)
    assert scores[0] < scores[11]  # the best 5 % fit far closer than all pairs


def test_pruned_ranking_has_the_exhaustive_rank_1_and_scores(gallery, faces):
    pruning = Pruning(shortlist=(3, 0.0), candidates=(2, 0.0), points=150, iterations=4)
    assert pruning.counts(5) == (3, 2) and Pruning().counts(1000) == (150, 4)
    with Matcher(gallery) as m:
        for probe in faces[2][:3]:
            full = m.rank(probe, Scoring(0.4))
            pruned = m.rank(probe, Scoring(0.4), pruning)
            assert pruned.best == full.best
            assert np.bincount(pruned.stage, minlength=3).tolist() == [2, 1, 2]
            assert pruned.refined[pruned.order[:2]].all() and (pruned.stage[pruned.order] == [2, 2, 1, 0, 0]).all()
            # fully matched entries carry exactly the exhaustive scores
            np.testing.assert_array_equal(pruned.scores[pruned.refined], full.scores[pruned.refined])
            assert full.refined.all() and np.all(np.diff(full.scores[full.order]) >= 0)


def test_pruned_ranking_is_the_same_for_any_order_of_the_probe_points(gallery, faces):
    """The pruning stages draw their subset of the probe points by index; drawn from the points in
    canonical order, a shuffled probe keeps every stage's scores, the stages and the order."""
    pruning = Pruning(shortlist=(3, 0.0), candidates=(2, 0.0), points=150, iterations=4)
    with Matcher(gallery) as m:
        for probe in faces[2][:2]:
            a = m.rank(probe, Scoring(0.4), pruning)
            for seed in range(2):
                b = m.rank(probe[np.random.default_rng(seed).permutation(len(probe))], Scoring(0.4), pruning)
                np.testing.assert_array_equal(b.scores, a.scores)
                np.testing.assert_array_equal(b.stage, a.stage)
                np.testing.assert_array_equal(b.order, a.order)


def test_recognition_steers_with_the_kept_pairs_unless_told(gallery, faces):
    # faces differ in expression: at "auto" too the pose is E's minimum (partial_icp's own default
    # there steers with the inliers, for rigid scans)
    probe, surface = faces[2][1], gallery.surfaces[1]
    scores = recognition.match_scores(probe, [surface], [Scoring("auto")])
    assert scores[0, 0] == partial_icp(probe, surface, "auto", steer="kept").rms
    told = recognition.match_scores(probe, [surface], [Scoring("auto")], icp_options={"steer": "inliers"})
    assert told[0, 0] == partial_icp(probe, surface, "auto").rms != scores[0, 0]


def test_the_depth_prefilter_measures_heights_above_each_face(gallery, faces):
    for i, (v, _) in enumerate(faces[0]):
        scores = gallery.prefilter_scores(v + [0.0, 0.0, 0.5], 0.5)  # the face itself, 0.5 mm in front
        assert scores.shape == (N_IDENTITIES,) and int(np.argmin(scores)) == i
        assert scores[i] == pytest.approx(0.5, abs=0.05)
    far = faces[1][0] + [0.0, 0.0, 500.0]  # hovering far in front of every face: very far, not wrong
    assert np.all(gallery.prefilter_scores(far, 0.5) > 400)
    off = faces[1][0] + [1000.0, 0.0, 0.0]  # beside every face: no depth under it at all
    assert np.isinf(gallery.prefilter_scores(off, 0.5)).all()


def test_bad_input_is_a_clear_error(gallery):
    with pytest.raises(ValueError, match="gallery is empty"):
        Gallery([])
    with pytest.raises(ValueError, match="at least 3"):
        Matcher(gallery).rank(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="NaN"):
        Matcher(gallery).rank(np.full((10, 3), np.nan))
    for bad in (0.0, 1.5, -0.2, "x"):
        with pytest.raises(ValueError, match="p_rate"):
            Scoring(bad)
    with pytest.raises(ValueError, match="score_rate"):
        Scoring(1.0, 2.0)
    with pytest.raises(ValueError, match="workers"):
        Matcher(gallery, workers=0)
    assert Scoring("auto").label == "p=auto" and Scoring("0.5").p_rate == 0.5


def test_warm_start_chains_each_p_rate_from_the_previous_result(gallery, faces, icp_calls):
    """Each p-rate of a warm sweep starts from the previous run's result (its pose and closest points,
    partial_icp's warm start: no coarse steps); the first and "auto" start cold."""
    results = icp_calls
    sweep = [Scoring(p) for p in (0.3, 1.0, 0.6)] + [Scoring("auto")]
    with Matcher(Gallery(faces[0][:1]), icp_options={"max_iterations": 8}, warm_start=True) as m:
        m.scores([faces[2][0]], sweep)
    assert [p for p, _, _ in results] == [1.0, 0.6, 0.3, "auto"]
    assert results[0][2] is None and results[3][2] is None  # the first and "auto" start cold
    for (_, previous, _), (_, current, initial) in zip(results[:2], results[1:3]):
        assert initial is previous
        assert current.coarse_iterations == 0


def test_align_and_crop_preparation_simplifies_to_the_papers_resolution():
    """prepare_face('align+crop') gives every face about 2,000 vertices (the paper's resolution), in the
    canonical frame (the nose tip at the origin); 0 keeps the crop's own resolution."""
    from facerecon.core.recognition.recognition import PREPARE_VERTICES, prepare_face
    from facerecon.evaluation.scanner import raw_head_scan

    face = synthetic_face(n_vertices=6000)
    rng = np.random.default_rng(4)
    raw = raw_head_scan(face.vertices, face.faces, rng, pose=(rigid.euler_xyz(10, -20, 5), np.array([40.0, 0, 9])),
                        spacing=1.5, noise=0.1)
    v, f = prepare_face(raw.vertices, raw.faces, "align+crop")
    assert abs(len(v) - PREPARE_VERTICES) < 0.1 * PREPARE_VERTICES
    assert np.linalg.norm(v, axis=1).min() < 2.5  # a vertex near the nose tip, at the origin
    full, _ = prepare_face(raw.vertices, raw.faces, "align+crop", 0)
    assert len(full) > 2 * PREPARE_VERTICES
    with pytest.raises(ValueError, match="target_vertices"):
        prepare_face(raw.vertices, raw.faces, "align+crop", 2.5)


def test_each_match_carries_its_status_kept_share_and_overlap_and_a_plane_is_not_a_face(gallery, faces):
    from facerecon.core.face.synthetic import plane_mesh
    from facerecon.core.registration.icp import STATUSES

    _, neutral, _ = faces
    with Matcher(gallery, icp_options={"max_iterations": 30}) as m:
        face = m.rank(neutral[0], Scoring(0.5))
        plane = m.rank(plane_mesh(z=-20)[0], Scoring(0.5))
    assert face.status_name(face.best) == "converged" and face.best == 0
    np.testing.assert_allclose(face.kept, 0.5, atol=0.01)
    assert face.overlap[0] > 0.6 and not face.not_a_face
    assert all(plane.status_name(j) in STATUSES for j in range(N_IDENTITIES))
    assert plane.overlap.max() < recognition.MIN_FACE_OVERLAP and plane.not_a_face
