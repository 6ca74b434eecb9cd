"""Partial ICP on known transforms: exact self-match, partial overlap with outliers, automatic
overlap, expression regions dropping out, scoring variants, and clear failures."""

import numpy as np
import pytest

from facerecon.core.face.synthetic import FaceExpression, FaceIdentity, synthetic_face
from facerecon.core.geometry import rigid
from facerecon.core.geometry.surface import Surface
from facerecon.core.registration.icp import default_steer, partial_icp
from facerecon.evaluation.probes import partial_probe, sample_surface
from facerecon.evaluation.scanner import range_scan

TRUE_R = rigid.euler_xyz(3.0, -4.0, 2.5)
TRUE_T = np.array([4.0, -3.0, 2.5])


def moved_away(points):
    """``points`` moved so that (TRUE_R, TRUE_T) maps them back."""
    r_inv, t_inv = rigid.invert(TRUE_R, TRUE_T)
    return rigid.apply(points, r_inv, t_inv)


def errors(result):
    return rigid.rotation_angle_deg(result.rotation, TRUE_R), float(np.linalg.norm(result.translation - TRUE_T))


@pytest.fixture(scope="module")
def face():
    return synthetic_face(n_vertices=3000)


@pytest.fixture(scope="module")
def surface(face):
    return Surface(face.vertices, face.faces)


@pytest.fixture(scope="module")
def partial_case(face):
    """3200 random points on the face (no vertex correspondence), 0.05 mm noise: 80 % on the
    reference, 15 % beyond it (the reference lacks the top of the forehead), 5 % outliers."""
    probe = partial_probe(face.vertices, face.faces, 3200, np.random.default_rng(7), noise=0.05)
    return moved_away(probe.points), Surface(probe.reference_vertices, probe.reference_faces), probe.inlier


def test_self_match_recovers_the_transform(face, surface):
    result = partial_icp(moved_away(face.vertices), surface)
    rot, trans = errors(result)
    assert result.converged and result.status == "converged" and result.overlap
    assert rot < 0.01 and trans < 0.01
    assert result.rms < 1e-6 and result.distances.max() < 1e-6
    assert result.kept.all() and result.p_rate_used == 1.0
    assert result.iterations <= 15
    np.testing.assert_allclose(result.transform(moved_away(face.vertices)), face.vertices, atol=1e-6)
    np.testing.assert_allclose(result.matrix, rigid.to_matrix4(TRUE_R, TRUE_T), atol=1e-6)


def test_point_to_point_step_converges_too(face, surface):
    result = partial_icp(moved_away(face.vertices), surface, step="point_to_point", max_iterations=300)
    rot, trans = errors(result)
    assert rot < 0.01 and trans < 0.01


def test_partial_overlap_with_outliers(partial_case):
    probe, ref, inlier = partial_case
    result = partial_icp(probe, ref, p_rate=0.8)
    rot, trans = errors(result)
    assert rot < 0.05 and trans < 0.05, (rot, trans)
    assert result.converged
    assert result.kept.sum() == inlier.sum() == 0.8 * len(probe)
    assert (result.kept == inlier).all()  # the kept pairs are the points on the reference
    # with every pair kept the pose holds too (pairs beyond the border or far off do not steer),
    # while E counts them all
    full = partial_icp(probe, ref, p_rate=1.0)
    assert max(errors(full)) < 0.05, errors(full)
    assert full.kept.all() and full.rms > 10 * result.rms


def test_automatic_overlap(partial_case):
    probe, ref, inlier = partial_case
    result = partial_icp(probe, ref, p_rate="auto")
    rot, trans = errors(result)
    assert rot < 0.1 and trans < 0.1, (rot, trans)
    assert result.converged
    # never keeps an outlier or a point off the reference; with noisy residuals the criterion also
    # trims the noise tail (about 15 % of a half-normal sample), so less than the true 80 %
    assert not result.kept[~inlier].any()
    assert 0.8 * 0.8 <= result.p_rate_used <= 0.8


@pytest.mark.parametrize("p_rate", [0.6, "auto"])
def test_steering_with_the_inliers_gives_the_pose_of_all_of_them(partial_case, p_rate):
    # a rigid probe trimmed below its overlap (p = 0.6 of 80 %; "auto" trims the noise tail):
    # with steer="inliers" every pair within the kept ones' noise band steers, so the pose is the
    # one of all the inliers (p = 1's: the outliers and the pairs beyond the border never steer),
    # while E and the kept pairs stay the p-rate's
    probe, ref, inlier = partial_case
    full = partial_icp(probe, ref, p_rate=1.0)
    result = partial_icp(probe, ref, p_rate=p_rate, steer="inliers")
    assert result.converged and max(errors(result)) < 0.05, errors(result)
    assert rigid.rotation_angle_deg(result.rotation, full.rotation) < 0.002
    assert np.linalg.norm(result.translation - full.translation) < 0.003
    assert not result.kept[~inlier].any() and result.p_rate_used <= 0.8
    assert result.rms == pytest.approx(float(np.sqrt(np.mean(result.distances[result.kept] ** 2))))
    if p_rate == 0.6:
        assert result.kept.sum() == 0.6 * len(probe)
        trimmed = partial_icp(probe, ref, p_rate=p_rate)  # the kept pairs alone: another pose
        assert rigid.rotation_angle_deg(trimmed.rotation, full.rotation) > 0.01


def test_the_default_steering_follows_the_overlap(partial_case):
    # "auto" estimates the overlap of rigid scans and cuts the noise's tail: the inliers steer; a
    # fixed p-rate is the paper's partial ICP: the kept pairs steer (the pose is E's minimum)
    probe, ref, _ = partial_case
    assert default_steer("auto") == "inliers" and default_steer(0.6) == default_steer(1.0) == "kept"
    default = {p: partial_icp(probe, ref, p_rate=p) for p in ("auto", 0.6)}
    for p_rate, result in default.items():
        given = partial_icp(probe, ref, p_rate=p_rate, steer=default_steer(p_rate))
        assert np.array_equal(result.matrix, given.matrix) and result.rms == given.rms
    kept = partial_icp(probe, ref, p_rate="auto", steer="kept")  # another pose, the same kept share
    assert rigid.rotation_angle_deg(kept.rotation, default["auto"].rotation) > 1e-4


def test_expression_regions_are_discarded():
    """Smiling probe onto the neutral face of the same person: the pairs partial ICP discards are
    the ones the smile moved (the paper's Fig. 1b)."""
    identity = FaceIdentity(nose_length=52.0, cheeks=10.0)
    neutral = synthetic_face(identity, n_vertices=2500)
    smile = synthetic_face(identity, FaceExpression(smile=1.0), n_vertices=2500)
    deformation = np.linalg.norm(smile.vertices - neutral.vertices, axis=1)  # same lattice
    result = partial_icp(moved_away(smile.vertices), Surface(neutral.vertices, neutral.faces), p_rate=0.7)
    assert deformation[~result.kept].mean() > 4 * deformation[result.kept].mean()
    rot, trans = errors(result)
    # a smile moves the face a little as a whole: with the border pairs not steering, E finds a
    # lower minimum (0.47 mm) 1.2 deg / 2.2 mm from the neutral pose than the 0.52 mm one at 0.14 deg
    assert rot < 1.5 and trans < 2.5
    assert result.score == pytest.approx(result.rms)
    whole = partial_icp(moved_away(smile.vertices), Surface(neutral.vertices, neutral.faces), p_rate=1.0)
    assert result.rms < 0.5 * whole.rms


def test_coarse_start_reaches_the_same_answer(partial_case):
    probe, ref, _ = partial_case
    coarse = partial_icp(probe, ref, p_rate=0.8, coarse_points=300)
    plain = partial_icp(probe, ref, p_rate=0.8, coarse_points=None)
    assert coarse.coarse_iterations >= 1 and plain.coarse_iterations == 0
    assert rigid.rotation_angle_deg(coarse.rotation, plain.rotation) < 1e-4
    # 2e-4 mm apart on 5 of 8 point orders (the subsample differs), both converged to E's tolerance
    np.testing.assert_allclose(coarse.translation, plain.translation, atol=5e-4)
    assert (coarse.kept == plain.kept).all()
    with pytest.raises(ValueError, match="coarse_points"):
        partial_icp(probe, ref, coarse_points=2)


def test_scoring_variants(partial_case):
    probe, ref, _ = partial_case
    single = partial_icp(probe, ref, p_rate=0.8, score_pairs=1)
    assert single.score == pytest.approx(single.distances.min())
    half = partial_icp(probe, ref, p_rate=0.8, score_rate=0.5)
    best_half = np.sort(half.distances)[: round(0.5 * len(probe))]
    assert half.score == pytest.approx(np.sqrt(np.mean(best_half**2)))
    np.testing.assert_allclose(half.rotation, single.rotation)


def test_initial_transform_forms_agree_and_start_at_the_answer(face, surface):
    probe = moved_away(face.vertices)
    as_pair = partial_icp(probe, surface, initial=(TRUE_R, TRUE_T))
    as_matrix = partial_icp(probe, surface, initial=rigid.to_matrix4(TRUE_R, TRUE_T))
    assert as_pair.iterations <= 2 and as_pair.rms < 1e-6
    np.testing.assert_allclose(as_pair.matrix, as_matrix.matrix)
    frozen = partial_icp(probe, surface, max_iterations=0)
    assert frozen.iterations == 0 and not frozen.converged and frozen.status == "max_iterations"
    np.testing.assert_allclose(frozen.rotation, np.eye(3))
    assert frozen.rms > 1.0


def test_no_overlap_is_reported_not_silent(face, surface):
    far = partial_icp(face.vertices + [0.0, 0.0, 1000.0], surface)
    assert not far.converged and not far.overlap and far.status == "no_overlap"
    assert far.iterations == 0
    # not iterated: distances are the (finite, large) distances to the surface's bounding box
    assert np.isfinite(far.distances).all() and far.distances.min() > surface.diagonal
    assert far.rms > surface.diagonal and np.isnan(far.closest).all() and (far.triangle_ids == -1).all()
    # a probe that ends far from the surface under a strict limit is flagged too
    flagged = partial_icp(moved_away(face.vertices) + [0, 0, 3.0], surface, max_iterations=0, max_rms=1.0)
    assert flagged.status == "no_overlap" and not flagged.converged


@pytest.fixture(scope="module")
def wider_probe():
    """A probe that covers more than the reference: the reference is a range scan of a face seen
    turned 35 deg (no sides of the nose, no far cheek), the probe 3000 points sampled on the whole
    face with 0.1 mm noise. About a tenth of the probe lies beyond the scan's border."""
    face = synthetic_face(n_vertices=4000)
    view = rigid.apply(np.array([0.0, 0.0, -1.0]), rigid.euler_xyz(10.0, 35.0, 0.0))
    ref = Surface(*range_scan(face.vertices, face.faces, view_direction=view, spacing=2.0))
    rng = np.random.default_rng(3)
    points = sample_surface(face.vertices, face.faces, 3000, rng)[0] + rng.normal(scale=0.1, size=(3000, 3))
    return moved_away(points), ref, points


@pytest.mark.parametrize("p_rate", [1.0, 0.8, "auto"])
def test_a_probe_covering_more_than_the_reference_is_not_dragged_by_its_border(wider_probe, p_rate):
    probe, ref, truth = wider_probe
    result = partial_icp(probe, ref, p_rate=p_rate)
    rot, trans = errors(result)
    assert rot < 0.05 and trans < 0.05, (rot, trans)
    assert result.converged
    # the border case: many closest points lie on the scan's border, and E stays the exact distance
    tracker = ref.tracker()
    _, d, _ = tracker.closest_points(truth)
    assert tracker.on_border().mean() > 0.08
    np.testing.assert_allclose(result.distances, ref.closest_points(result.transform(probe))[1], atol=1e-9)
    assert result.rms == pytest.approx(float(np.sqrt(np.mean(result.distances[result.kept] ** 2))))


@pytest.fixture(scope="module")
def chord_case():
    """A coarse reference (a 300-vertex face: its flat triangles are chords of the face, 0.3 mm
    RMS off it) and 2600 points sampled on the smooth face (a 20k-vertex mesh of it), no noise,
    where the reference covers them."""
    coarse, fine = synthetic_face(n_vertices=300), synthetic_face(n_vertices=20000)
    ref = Surface(coarse.vertices, coarse.faces)
    points = sample_surface(fine.vertices, fine.faces, 3000, np.random.default_rng(3))[0]
    points = points[ref.closest_points(points)[1] < 1.0]
    return moved_away(points), ref


@pytest.mark.parametrize("p_rate", [1.0, 0.8, "auto"])
def test_the_chords_of_a_coarse_reference_do_not_shift_the_pose(chord_case, p_rate):
    # the point-to-plane steps measure on the Phong patches through the corners: exact
    # point-to-chord residuals left the pose 0.15-0.25 mm and up to 0.05 deg off here
    probe, ref = chord_case
    result = partial_icp(probe, ref, p_rate=p_rate)
    rot, trans = errors(result)
    assert rot < 0.025 and trans < 0.1, (rot, trans)
    # E and the distances stay the exact ones to the flat triangles
    np.testing.assert_allclose(result.distances, ref.closest_points(result.transform(probe))[1], atol=1e-9)
    assert result.rms == pytest.approx(float(np.sqrt(np.mean(result.distances[result.kept] ** 2))))


@pytest.mark.parametrize("p_rate", [0.3, 0.5])
def test_up_to_half_the_pairs_kept_the_steps_are_the_exact_ones(chord_case, monkeypatch, p_rate):
    # at low p-rates (recognition's 0.5 too) the pose stays E's own minimum (the paper's score):
    # the same as with Phong steps switched off, and not the same as with them on
    import facerecon.core.registration.icp as icp

    probe, ref = chord_case
    low = partial_icp(probe, ref, p_rate=p_rate)
    monkeypatch.setattr(icp, "_PHONG_KEPT", 1.0)
    assert np.array_equal(partial_icp(probe, ref, p_rate=p_rate).rotation, low.rotation)
    monkeypatch.setattr(icp, "_PHONG_KEPT", 0.0)
    assert not np.array_equal(partial_icp(probe, ref, p_rate=p_rate).rotation, low.rotation)


def test_a_probe_overlapping_nothing_is_decided_early(face, surface):
    """A sphere around the face (within reach of its box, so it is iterated): reported as no
    overlap after a few steps rather than after every allowed one."""
    rng = np.random.default_rng(0)
    sphere = rng.normal(size=(3000, 3))
    sphere = 80.0 * sphere / np.linalg.norm(sphere, axis=1, keepdims=True) + face.vertices.mean(axis=0)
    for p_rate in (1.0, 0.5, "auto"):
        result = partial_icp(sphere, surface, p_rate=p_rate)
        assert result.status == "no_overlap" and not result.converged and not result.overlap
        assert result.iterations <= 10
        assert np.isfinite(result.distances).all() and result.rms > 0.05 * surface.diagonal


def test_a_face_far_off_is_still_pulled_in(face, surface):
    """150 mm in front of the reference, the border pairs pull the probe in as classic ICP does."""
    result = partial_icp(face.vertices + [0.0, 0.0, 150.0], surface)
    assert result.converged and result.rms < 1e-6
    np.testing.assert_allclose(result.translation, [0.0, 0.0, -150.0], atol=1e-6)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"p_rate": 0.0}, "p_rate"),
        ({"p_rate": 1.5}, "p_rate"),
        ({"p_rate": -0.2}, "p_rate"),
        ({"p_rate": float("nan")}, "p_rate"),
        ({"p_rate": "half"}, "p_rate"),
        ({"step": "point_to_line"}, "step"),
        ({"max_iterations": -1}, "max_iterations"),
        ({"score_rate": 0.5, "score_pairs": 3}, "not both"),
        ({"score_rate": 2.0}, "score_rate"),
        ({"score_pairs": 0}, "score_pairs"),
        ({"initial": np.eye(3)}, "initial"),
        ({"initial": (2 * np.eye(3), np.zeros(3))}, "rotation"),
        ({"p_rate": "auto", "overlap_range": (0.0, 1.0)}, "overlap_range"),
        ({"border_pairs_steer": "yes"}, "border_pairs_steer"),
        ({"steer": "all"}, "steer must be one of"),
    ],
)
def test_bad_options_raise(surface, face, kwargs, message):
    with pytest.raises(ValueError, match=message):
        partial_icp(face.vertices[:50], surface, **kwargs)


@pytest.mark.parametrize("kwargs", [{"steer": "all"}, {"border_pairs_steer": "yes"}])
def test_bad_options_raise_for_a_probe_out_of_reach_too(surface, face, kwargs):
    # a probe farther than the surface's diagonal returns early as no_overlap: a bad option must
    # still be reported as one, not hidden behind that answer
    far = face.vertices[:50] + 10.0 * surface.diagonal
    assert partial_icp(far, surface).status == "no_overlap"
    with pytest.raises(ValueError, match=next(iter(kwargs))):
        partial_icp(far, surface, **kwargs)


def test_bad_points_raise(surface):
    with pytest.raises(ValueError, match="at least 3"):
        partial_icp(np.zeros((2, 3)), surface)
    with pytest.raises(ValueError, match="NaN"):
        partial_icp([[0.0, 0, 0], [1, 0, 0], [np.nan, 0, 1]], surface)
    with pytest.raises(TypeError, match="Surface"):
        partial_icp(np.zeros((5, 3)), (np.zeros((3, 3)), [[0, 1, 2]]))


@pytest.fixture(scope="module")
def half_covered():
    """p = 1 on a probe the reference covers half of: the range scan of ``wider_probe``'s face cut
    at half its width, 20000 probe points on the whole face with 0.1 mm noise, 5 % of them stray
    points 5-25 mm off. E at the true pose is ~10 mm, about the default ``max_rms``."""
    face = synthetic_face(n_vertices=4000)
    view = rigid.apply(np.array([0.0, 0.0, -1.0]), rigid.euler_xyz(10.0, 35.0, 0.0))
    v, f = range_scan(face.vertices, face.faces, view_direction=view, spacing=2.0)
    x = v[f].mean(axis=1)[:, 0]
    ref = Surface(v, f[x < 0.5 * (v[:, 0].min() + v[:, 0].max())])
    rng = np.random.default_rng(2)
    points = sample_surface(face.vertices, face.faces, 20000, rng)[0] + rng.normal(scale=0.1, size=(20000, 3))
    stray = rng.normal(size=(1000, 3))
    points[:1000] += stray / np.linalg.norm(stray, axis=1)[:, None] * rng.uniform(5, 25, size=(1000, 1))
    return moved_away(points), ref


def test_p1_on_a_probe_the_reference_covers_half_of_converges(half_covered):
    # before: the far-off first steps were turned ~37 deg by the pairs beyond the border and the
    # stray points; and E above max_rms (the uncovered half) stopped the match as "no overlap"
    probe, ref = half_covered
    result = partial_icp(probe, ref, p_rate=1.0)
    rot, trans = errors(result)
    assert rot < 0.05 and trans < 0.05, (rot, trans)
    assert result.status == "converged" and result.overlap
    assert result.rms > 0.05 * ref.diagonal  # E itself stays the exact RMS of every pair
