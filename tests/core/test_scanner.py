import numpy as np
import pytest
from scipy.spatial import cKDTree

from facerecon.core.face.synthetic import synthetic_face
from facerecon.core.geometry import mesh, rigid
from facerecon.evaluation import scanner


def _plate(size, z, step=2.0, tilt=0.0):
    n = int(round(size / step)) + 1
    x, y = np.meshgrid(np.linspace(-size / 2, size / 2, n), np.linspace(-size / 2, size / 2, n))
    v = np.c_[x.ravel(), y.ravel(), z + tilt * x.ravel()]
    idx = np.arange(n * n).reshape(n, n)
    f = np.concatenate(
        [
            np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:]], -1).reshape(-1, 3),
            np.stack([idx[:-1, :-1], idx[1:, 1:], idx[1:, :-1]], -1).reshape(-1, 3),
        ]
    )
    return v, f


def _sphere(radius, n=60):
    theta, phi = np.meshgrid(np.linspace(0, 2 * np.pi, 2 * n, endpoint=False), np.linspace(0, np.pi, n + 1)[1:-1])
    v = radius * np.c_[
        (np.sin(phi) * np.cos(theta)).ravel(), (np.sin(phi) * np.sin(theta)).ravel(), np.cos(phi).ravel()
    ]
    v = np.vstack([v, [[0, 0, radius], [0, 0, -radius]]])
    rows, cols = n - 1, 2 * n
    idx = np.arange(rows * cols).reshape(rows, cols)
    nxt = np.roll(idx, -1, axis=1)
    f = [np.stack([idx[:-1], idx[1:], nxt[1:]], -1), np.stack([idx[:-1], nxt[1:], nxt[:-1]], -1)]
    f = [a.reshape(-1, 3) for a in f]
    top, bot = len(v) - 2, len(v) - 1
    f.append(np.stack([np.full(cols, top), nxt[0], idx[0]], -1))
    f.append(np.stack([np.full(cols, bot), idx[-1], nxt[-1]], -1))
    return v, np.concatenate(f)


def test_plane_points_lie_on_the_plane_within_the_noise_at_the_requested_spacing():
    v, f = _plate(100.0, 5.0, tilt=0.3)
    rng = np.random.default_rng(0)
    sv, sf = scanner.range_scan(v, f, spacing=1.0, noise=0.2, rng=rng)
    resid = sv[:, 2] - (5.0 + 0.3 * sv[:, 0])
    assert abs(resid.mean()) < 0.02 and 0.18 < resid.std() < 0.22
    # pixel pitch in the image plane = spacing; count ~ area / spacing^2
    d, _ = cKDTree(sv[:, :2]).query(sv[:, :2], k=2)
    np.testing.assert_allclose(d[:, 1], 1.0, atol=1e-9)
    assert abs(len(sv) - 101 * 101) <= 2 * 101
    # re-meshed: triangles face the scanner (+z), no correspondence with the input order
    assert (mesh.face_normals(sv, sf)[:, 2] > 0).all()
    assert len(sv) != len(v)


def test_sphere_scan_lies_on_the_sphere_and_shows_only_the_near_half():
    v, f = _sphere(50.0)
    centre = np.array([10.0, -20.0, 30.0])
    sv, sf = scanner.range_scan(v + centre, f, view_direction=(1.0, 1.0, 0.0), spacing=1.5, max_angle=75)
    r = np.linalg.norm(sv - centre, axis=1)
    # faceting of the source sphere (120 x 60 quads) is below 0.1 mm
    assert np.abs(r - 50.0).max() < 0.1
    toward_scanner = -np.array([1.0, 1.0, 0.0]) / np.sqrt(2)
    cos = ((sv - centre) / r[:, None]) @ toward_scanner
    # triangles steeper than max_angle are dropped; their rim vertices may sit a little beyond it
    assert cos.min() > np.cos(np.radians(80))
    assert cos.min() < np.cos(np.radians(70))  # reaches out to about max_angle
    normals = mesh.face_normals(sv, sf)
    assert (normals @ toward_scanner > 0).all()


def test_a_small_plate_in_front_hides_the_big_one_behind_it():
    big_v, big_f = _plate(200.0, 0.0, step=5.0)
    small_v, small_f = _plate(40.0, 20.0, step=2.0)
    v = np.vstack([big_v, small_v])
    f = np.vstack([big_f, small_f + len(big_v)])
    sv, sf, lab = scanner.range_scan(
        v, f, spacing=2.0, labels=np.r_[np.zeros(len(big_f)), np.ones(len(small_f))].astype(int)
    )
    inside = (np.abs(sv[:, 0]) <= 20) & (np.abs(sv[:, 1]) <= 20)
    np.testing.assert_allclose(sv[inside, 2], 20.0)
    np.testing.assert_allclose(sv[~inside, 2], 0.0)
    assert np.array_equal(lab, inside.astype(int))
    # no triangle bridges the 20 mm step (84 degrees seen at 2 mm spacing)
    zs = sv[sf, 2]
    assert (np.ptp(zs, axis=1) == 0).all()
    # seen from behind (both sides captured), the big plate hides the small one
    bv, bf = scanner.range_scan(v, f, view_direction=(0, 0, 1), spacing=2.0, backfaces=True)
    np.testing.assert_allclose(bv[:, 2], 0.0)
    assert (mesh.face_normals(bv, bf)[:, 2] < 0).all()  # re-meshed to face that scanner
    # one-sided by default: from behind, the plates show nothing
    with pytest.raises(ValueError, match="faces away"):
        scanner.range_scan(v, f, view_direction=(0, 0, 1), spacing=2.0)


def test_back_faces_are_not_seen_through_a_hole():
    # a plate with a square hole in front of a plate facing away: nothing shows through the hole
    front_v, front_f = _plate(60.0, 10.0, step=2.0)
    centre = front_v[front_f].mean(axis=1)
    front_f = front_f[(np.abs(centre[:, :2]) > 10).any(axis=1)]
    back_v, back_f = _plate(60.0, -20.0, step=2.0)
    v = np.vstack([front_v, back_v])
    f = np.vstack([front_f, back_f[:, ::-1] + len(front_v)])
    sv, _ = scanner.range_scan(v, f, spacing=1.0)
    np.testing.assert_allclose(sv[:, 2], 10.0)
    both, _ = scanner.range_scan(v, f, spacing=1.0, backfaces=True)
    assert (both[:, 2] == -20.0).sum() > 300


def test_bad_scanner_arguments_raise():
    v, f = _plate(10.0, 0.0)
    with pytest.raises(ValueError, match="spacing"):
        scanner.range_scan(v, f, spacing=0)
    with pytest.raises(ValueError, match="view_direction"):
        scanner.range_scan(v, f, view_direction=(0, 0, 0))
    with pytest.raises(ValueError, match="noise"):
        scanner.range_scan(v, f, noise=-1)
    with pytest.raises(ValueError, match="sees no surface"):
        scanner.range_scan(v, f, view_direction=(1, 0, 0))


def test_holes_outliers_and_spikes():
    rng = np.random.default_rng(1)
    v, f = _plate(100.0, 0.0, step=1.0)
    hv, hf = scanner.add_holes(v, f, count=3, radius=5.0, rng=rng)
    assert mesh.referenced_vertices(hf, len(hv)).all()
    removed = len(f) - len(hf)
    # three discs of radius 5 on a 1 mm grid (two triangles per mm^2), overlaps and borders aside
    assert 0.4 * 3 * np.pi * 25 * 2 < removed <= 3 * np.pi * 36 * 2
    assert len(mesh.boundary_edges(hf)) > len(mesh.boundary_edges(f))

    p, out = scanner.add_outliers(v, fraction=0.05, scale=20.0, rng=rng)
    assert out.sum() == round(0.05 * len(v)) and np.array_equal(p[~out], v)
    assert np.median(np.abs(p[out, 2])) > 5.0

    sp, spike = scanner.add_spikes(v, f, fraction=0.01, height=10.0, rng=rng)
    assert spike.sum() == round(0.01 * len(v))
    assert (sp[spike, 2] >= 5.0).all() and (sp[~spike] == v[~spike]).all()


def test_random_pose_stays_in_range_and_is_reproducible():
    rng = np.random.default_rng(2)
    for _ in range(50):
        r, t = scanner.random_pose(rng, yaw=45, pitch=30, roll=30, translation=200)
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) > 0 and np.abs(t).max() <= 200
        assert rigid.rotation_angle_deg(r) <= np.sqrt(45**2 + 30**2 + 30**2) + 1e-9
    a = scanner.random_pose(np.random.default_rng(7))
    b = scanner.random_pose(np.random.default_rng(7))
    assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
    r, _ = scanner.random_pose(rng, yaw=10, pitch=0, roll=0)
    assert abs(r[1, 1] - 1) < 1e-12 and rigid.rotation_angle_deg(r) <= 10  # pure yaw: about y


def test_raw_head_scan_has_face_neck_shoulders_and_hair_with_true_landmarks():
    face = synthetic_face(n_vertices=3000)
    rng = np.random.default_rng(3)
    pose = scanner.random_pose(rng, yaw=20, pitch=10, roll=10, translation=100)
    scan = scanner.raw_head_scan(face.vertices, face.faces, rng, pose=pose, spacing=2.0, noise=0.1, holes=3)
    v, f = mesh.validate_mesh(scan.vertices, scan.faces)
    assert len(scan.labels) == len(v)
    counts = np.bincount(scan.labels, minlength=5)
    assert counts[scanner.FACE] > 0.2 * len(v)
    assert counts[scanner.NECK] > 0 and counts[scanner.SHOULDERS] > 0 and counts[scanner.HAIR] > 0
    np.testing.assert_allclose(scan.nose_tip, pose[1])
    np.testing.assert_allclose(scan.symmetry_normal, pose[0][:, 0])
    # the scan of the face region lies on the posed face
    posed = rigid.apply(face.vertices, *pose)
    from facerecon.core.geometry.surface import Surface

    _, dist, _ = Surface(posed, face.faces).closest_points(v[scan.labels == scanner.FACE])
    assert np.median(dist) < 0.3
    # in the canonical frame, shoulders are below the chin and the hair above the nose
    canon = (v - scan.translation) @ scan.rotation
    assert canon[scan.labels == scanner.SHOULDERS, 1].max() < face.vertices[:, 1].min()
    assert np.median(canon[scan.labels == scanner.HAIR, 1]) > 60
    assert np.allclose(scan.to_scan(face.nose_base), rigid.apply(face.nose_base[None], *pose)[0])
