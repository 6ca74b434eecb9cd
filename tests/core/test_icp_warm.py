"""Partial ICP's warm start from a previous result (how the p-rate sweep chains its runs), the
re-trims on the tangent planes after each step, and the stop on a pose cycling between two kept
sets: known transforms on a synthetic face with partial overlap and outliers."""

import numpy as np
import pytest

from facerecon.core.face.synthetic import synthetic_face
from facerecon.core.geometry import rigid
from facerecon.core.geometry.surface import Surface
from facerecon.core.registration import icp
from facerecon.core.registration.icp import partial_icp
from facerecon.core.registration.trim import kept_count, trimmed_rms
from facerecon.evaluation.probes import partial_probe

TRUE_R = rigid.euler_xyz(3.0, -4.0, 2.5)
TRUE_T = np.array([4.0, -3.0, 2.5])


def errors(result):
    return rigid.rotation_angle_deg(result.rotation, TRUE_R), float(np.linalg.norm(result.translation - TRUE_T))


@pytest.fixture(scope="module")
def case():
    """3,200 noisy samples of a face, moved off by the inverse of (TRUE_R, TRUE_T): 80 % on the
    reference, 15 % beyond its border (no forehead top), 5 % outliers."""
    face = synthetic_face(n_vertices=3000)
    probe = partial_probe(face.vertices, face.faces, 3200, np.random.default_rng(7), noise=0.05)
    r_inv, t_inv = rigid.invert(TRUE_R, TRUE_T)
    reference = Surface(probe.reference_vertices, probe.reference_faces)
    return rigid.apply(probe.points, r_inv, t_inv), reference, probe.inlier


def test_a_warm_start_begins_at_the_previous_exact_closest_points_and_recovers_the_transform(case):
    points, surface, inlier = case
    first = partial_icp(points, surface, 1.0, tolerance=1e-4)
    warm = partial_icp(points, surface, 0.8, initial=first, tolerance=1e-4)
    assert warm.coarse_iterations == 0  # a converged neighbour's pose: no coarse start
    # the first E is the previous run's certified distances trimmed at the new p-rate: the same pairs
    assert warm.history[0] == pytest.approx(trimmed_rms(first.distances, kept_count(0.8, len(points))), rel=1e-12)
    rot, trans = errors(warm)
    assert warm.converged and rot < 0.05 and trans < 0.05, (rot, trans)
    assert (warm.kept == inlier).all()  # the kept pairs are the points on the reference
    cold = partial_icp(points, surface, 0.8, tolerance=1e-4)
    assert warm.rms == pytest.approx(cold.rms, rel=1e-3)


def test_a_warm_start_gives_the_same_answer_for_any_point_order(case):
    points, surface, _ = case
    perm = np.random.default_rng(4).permutation(len(points))
    chain = partial_icp(points, surface, 0.2, initial=partial_icp(points, surface, 0.5))
    shuffled = partial_icp(points[perm], surface, 0.2, initial=partial_icp(points[perm], surface, 0.5))
    assert shuffled.rms == chain.rms and shuffled.iterations == chain.iterations
    np.testing.assert_array_equal(shuffled.rotation, chain.rotation)
    np.testing.assert_array_equal(shuffled.distances, chain.distances[perm])
    np.testing.assert_array_equal(shuffled.triangle_ids, chain.triangle_ids[perm])


def test_a_warm_start_from_another_match_is_a_clear_error(case):
    points, surface, _ = case
    previous = partial_icp(points[:500], surface, 1.0, max_iterations=3)
    with pytest.raises(ValueError, match="IcpResult of 500 points"):
        partial_icp(points, surface, 0.8, initial=previous)
    small = synthetic_face(n_vertices=300)
    with pytest.raises(ValueError, match="another surface"):
        partial_icp(points[:500], Surface(small.vertices, small.faces), 0.8, initial=previous)


def test_the_tangent_plane_re_trims_reach_the_answer_in_fewer_steps(case, monkeypatch):
    points, surface, inlier = case
    start = partial_icp(points, surface, 1.0, tolerance=1e-4)
    refined = partial_icp(points, surface, 0.5, initial=start, tolerance=1e-4)
    monkeypatch.setattr(icp, "_PLANE_ROUNDS", 0)
    plain = partial_icp(points, surface, 0.5, initial=start, tolerance=1e-4)
    assert refined.iterations < plain.iterations, (refined.iterations, plain.iterations)
    for result in (refined, plain):
        assert result.converged and max(errors(result)) < 0.05, errors(result)
        assert not result.kept[~inlier].any()
    assert refined.rms <= plain.rms * (1 + 1e-3)


def test_a_pose_cycling_between_kept_sets_stops():
    """E back to within the tolerance of its value two poses before, the probe turned back: a cycle
    of period 2 (which otherwise runs to max_iterations); the same E with the probe moving on is a
    slide. Three steps that bring the probe back where it was with E back too: period 3."""
    there, back = np.array([1.0, 0, 0, 0.5, 0, 0]), np.array([-1.0, 0, 0, -0.5, 0, 0])
    assert icp._cycle([2.0, 1.99, 2.0], [there, back], 1e-4) == 2
    assert icp._cycle([2.0, 1.99, 2.0], [there, there], 1e-4) == 0
    assert icp._cycle([2.0, 1.99, 1.98], [there, back], 1e-4) == 0
    assert icp._cycle([1.99, 2.0], [back], 1e-4) == 0
    a, b = np.array([1.0, 0, 0, 0, 0, 0]), np.array([0, 1.0, 0, 0, 0, 0])
    c = -(a + b)
    assert icp._cycle([2.0, 1.98, 1.99, 2.0], [a, b, c], 1e-4) == 3
    assert icp._cycle([2.0, 1.98, 1.99, 2.0], [a, b, a], 1e-4) == 0  # moving on
    assert icp._cycle([2.0, 1.98, 1.99, 1.97], [a, b, c], 1e-4) == 0  # E lower: not back


def test_a_three_step_cycle_ends_at_its_pose_of_least_e(ict_model_path):
    """An impostor pair of the recognition benchmark (``benchmarks/identify.py --seed 5``, pair 3)
    whose automatic overlap runs through three kept sets (E 1.1643 -> 1.1631 -> 1.1678 ...): it
    stops after a round at the cycle's pose of least E, not after 50 steps at any of them."""
    from facerecon.evaluation.expression_set import make_scan
    from facerecon.evaluation.face_model import load_face_model

    model = load_face_model(ict_model_path.parent)
    identities = [model.random_identity(np.random.default_rng([5, i])) for i in range(15)]
    rng = np.random.default_rng(9)
    for k in range(4):  # the benchmark's probes 0-3
        subject = int(rng.integers(15))
        v = make_scan(model, identities[subject], ("smile", "surprise", "sad")[k % 3], rng.uniform(0.6, 1.0), rng,
                      "truth")[0]
    pick = np.random.default_rng(5)
    pick.integers(15)
    gallery = int(pick.integers(15))
    face = make_scan(model, identities[gallery], "neutral", 0.0, np.random.default_rng([6, gallery]), "truth")[:2]
    surface = Surface(*face)
    surface.prepare_for_queries()
    result = partial_icp(v, surface, "auto", steer="kept")  # as recognition steers
    assert result.status == "converged" and result.iterations < 30
    assert result.rms < 1.1635
