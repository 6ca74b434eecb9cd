"""Degenerate input to the public core entry points: a ValueError naming the problem, or an answer.

Property-based (hypothesis): empty arrays, 1-3 points, NaN/inf, identical, collinear and coplanar
points, int and float32 dtypes, wrong shapes, huge coordinates and bad face indices. Whatever comes
in, only ValueError may come out (``numpy.linalg.LinAlgError`` subclasses ValueError but is not a
message for a user, so it counts as a failure), and no call may take longer than the deadline (20 s: a guard against
hangs, not a timing; a call of the deformation fuzz takes up to 8 s on a loaded 2-core machine).
Examples are derandomised so every run tries the same cases.

Also here: the wrong-answer cases a fuzzer found (a stray vertex far off, narrow images for the
pixel shuffle, the dense eigensolver's memory).
"""

from datetime import timedelta

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from facerecon.core.deformation import deformation, harmonics
from facerecon.core.face import profile, segment
from facerecon.core.geometry import mesh, point_ply, rigid, simplify
from facerecon.core.photo import pixel_shuffle
from facerecon.core.recognition import recognition
from facerecon.core.registration import cpd
from facerecon.core.face.align import align_face
from facerecon.core.registration.icp import partial_icp
from facerecon.core.geometry.mesh_file_check import check_mesh_file
from facerecon.core.geometry.surface import Surface, closest_on_triangles
from facerecon.core.face.synthetic import synthetic_face

FUZZ = settings(max_examples=40, deadline=timedelta(seconds=20), derandomize=True, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.data_too_large])
FEW = settings(FUZZ, max_examples=15)

KINDS = ("empty", "one", "two", "three", "nan", "inf", "identical", "collinear", "coplanar", "int", "float32",
         "huge", "tiny", "flat_2d", "ravelled", "extra_axis", "good")


def _cloud(kind: str, n: int, seed: int):
    """A point array of the given degenerate kind (``n`` >= 4 points where the kind allows)."""
    rng = np.random.default_rng(seed)
    p = rng.normal(0.0, 30.0, (n, 3))
    if kind == "empty":
        return np.zeros((0, 3))
    if kind in ("one", "two", "three"):
        return p[: ("one", "two", "three").index(kind) + 1]
    if kind == "nan":
        p[rng.integers(n), rng.integers(3)] = np.nan
    elif kind == "inf":
        p[rng.integers(n), rng.integers(3)] = -np.inf
    elif kind == "identical":
        p[:] = p[0]
    elif kind == "collinear":
        p = np.outer(rng.normal(size=n), [1.0, 2.0, -0.5])
    elif kind == "coplanar":
        p[:, 2] = 0.0
    elif kind == "int":
        p = np.round(p).astype(np.int64)
    elif kind == "float32":
        p = p.astype(np.float32)
    elif kind == "huge":
        p[rng.integers(n)] = [1e300, -1e300, 1e300]
    elif kind == "tiny":
        p *= 1e-300
    elif kind == "flat_2d":
        p = p[:, :2]
    elif kind == "ravelled":
        p = p.ravel()
    elif kind == "extra_axis":
        p = p[:, :, None]
    return p


clouds = st.builds(_cloud, st.sampled_from(KINDS), st.integers(4, 60), st.integers(0, 2**16))

FACE_KINDS = ("good", "negative", "past_end", "float", "fractional", "wrong_shape", "empty", "repeated", "huge_index")


def _faces(kind: str, n_vertices: int, seed: int):
    """Triangles over ``n_vertices`` vertices, broken in the given way."""
    rng = np.random.default_rng(seed)
    m = max(1, 2 * n_vertices)
    f = rng.integers(0, max(n_vertices, 1), (m, 3))
    if kind == "negative":
        f[rng.integers(m), rng.integers(3)] = -1
    elif kind == "past_end":
        f[rng.integers(m), rng.integers(3)] = n_vertices
    elif kind == "float":
        f = f.astype(np.float64)
    elif kind == "fractional":
        f = f + 0.5
    elif kind == "wrong_shape":
        f = f[:, :2]
    elif kind == "empty":
        f = np.zeros((0, 3), dtype=np.int64)
    elif kind == "repeated":
        f[:] = 0
    elif kind == "huge_index":
        f[0, 0] = 2**62
    return f


def _mesh_strategy():
    @st.composite
    def build(draw):
        points = draw(clouds)
        n = len(points) if np.ndim(points) >= 1 else 0
        return points, _faces(draw(st.sampled_from(FACE_KINDS)), n, draw(st.integers(0, 2**16)))

    return build()


meshes = _mesh_strategy()


def only_value_error(call, *args, **kwargs):
    """Run ``call``; a ValueError (with a message) is fine, any other exception fails the test."""
    try:
        return call(*args, **kwargs)
    except np.linalg.LinAlgError as exc:  # a ValueError subclass, but no message for a user
        pytest.fail(f"{call.__name__} raised LinAlgError: {exc}")
    except ValueError as exc:
        assert str(exc), f"{call.__name__} raised an empty ValueError"
        return None


@pytest.fixture(scope="module")
def face():
    sf = synthetic_face(n_vertices=1500)
    return sf.vertices, sf.faces


@pytest.fixture(scope="module")
def face_surface(face):
    return Surface(*face)


# --- arrays -----------------------------------------------------------------------------------

@FUZZ
@given(meshes)
def test_validate_mesh_and_units(m):
    v, f = m
    only_value_error(mesh.validate_mesh, v, f)
    only_value_error(mesh.check_millimetres, v)


@FUZZ
@given(clouds, clouds, st.sampled_from(["none", "ones", "nan", "short", "negative", "zeros"]))
def test_kabsch(a, b, weights):
    n = len(a) if np.ndim(a) >= 1 else 0
    w = {"none": None, "ones": np.ones(n), "nan": np.full(n, np.nan), "short": np.ones(max(n - 1, 0)),
         "negative": -np.ones(n), "zeros": np.zeros(n)}[weights]
    only_value_error(rigid.kabsch, a, a if weights == "ones" else b, w)
    only_value_error(rigid.kabsch, a, b, w, with_scale=True)


@FUZZ
@given(clouds, clouds, clouds, clouds)
def test_closest_on_triangles(p, a, b, c):
    out = only_value_error(closest_on_triangles, p, a, b, c)
    if out is not None:
        assert np.isfinite(out[1]).all()


@FUZZ
@given(meshes)
def test_surface_and_its_queries(m):
    surface = only_value_error(Surface, *m)
    if surface is not None:
        only_value_error(surface.closest_points, m[0])


@FEW
@given(clouds, st.sampled_from([0.5, 1.0, "auto", 0.0, 2.0, float("nan")]))
def test_partial_icp_of_degenerate_probes(face_surface, probe, p_rate):
    only_value_error(partial_icp, probe, face_surface, p_rate, max_iterations=10)


@FEW
@given(meshes)
def test_partial_icp_onto_degenerate_surfaces(m):
    surface = only_value_error(Surface, *m)
    if surface is not None:
        only_value_error(partial_icp, np.asarray(m[0], dtype=np.float64), surface, 0.5, max_iterations=10)


@FEW
@given(clouds, clouds, st.sampled_from([0.5, float("nan"), float("inf"), -1.0]),
       st.sampled_from([10.0, float("nan"), 0.0]))
def test_cpd(x, y, beta, lam):
    only_value_error(cpd.rigid_cpd, x, y, max_iterations=10)
    only_value_error(cpd.nonrigid_cpd, x, y, beta=beta, lam=lam, max_iterations=5)
    only_value_error(cpd.similarity_nonrigid_cpd, x, y, beta=beta, lam=lam, max_iterations=5)


@FEW
@given(meshes, st.sampled_from([1, 2, 3, 2.5, 0, -1, 10**6, float("nan")]))
def test_manifold_harmonics(m, count):
    for weight in harmonics.WEIGHTS:
        only_value_error(harmonics.manifold_harmonics, m[0], m[1], count, weight)


@pytest.fixture(scope="module")
def small_face():
    sf = synthetic_face(n_vertices=200)
    return sf.vertices, sf.faces


@FEW
@given(meshes, st.sampled_from(deformation.METHODS))
def test_recover_deformation_of_degenerate_references(small_face, m, method):
    v, f = small_face
    only_value_error(deformation.recover_deformation, m[0], m[1], v, f, method=method, bases=3, max_iterations=3)
    only_value_error(deformation.recover_deformation, v, f, m[0], m[1], method=method, bases=3, max_iterations=3)


@FUZZ
@given(meshes)
def test_segmentation_pieces_profile_and_simplify(m):
    v, f = m
    only_value_error(segment.clean_pieces, v, f)
    only_value_error(segment.despike, v, f)
    only_value_error(segment.nose_candidates, v, f)
    only_value_error(profile.central_profile, v, f, [0.0, 0.0, 0.0], [1.0, 0.0, 0.0])
    only_value_error(simplify.simplify, v, f, 10)


@FEW
@given(meshes, st.booleans())
def test_align_face_of_degenerate_meshes(m, seg):
    only_value_error(align_face, m[0], m[1], segment=seg)


@FUZZ
@given(st.one_of(clouds, st.just(np.zeros(0)), st.just(np.array([np.nan, 1.0]))),
       st.sampled_from([0.5, 1.0, recognition.SINGLE_PAIR, 0.0, 2.0, "auto", float("nan")]))
def test_trimmed_rms(d, rate):
    out = only_value_error(recognition.rate_rms, np.abs(np.asarray(d, dtype=float)), rate)
    assert out is None or np.isfinite(out)


@FUZZ
@given(st.integers(-2, 700), st.integers(-2, 700))
def test_shuffle_order_sizes(width, height):
    order = only_value_error(pixel_shuffle.shuffle_order, width, height)
    if order is not None:
        assert len(order) == width * height


@FUZZ
@given(st.binary(max_size=400), st.sampled_from([".ply", ".obj", ".stl"]), st.sampled_from(["ply", "stl", "raw"]))
def test_mesh_file_check_of_random_bytes(tmp_path_factory, blob, ext, start):
    prefix = {"ply": b"ply\nformat binary_little_endian 1.0\nelement vertex 3\nproperty float x\n"
                     b"property float y\nproperty float z\nelement face 1\nproperty list uchar int vertex_indices\n"
                     b"end_header\n",
              "stl": b"\0" * 80 + np.uint32(2).tobytes(), "raw": b""}[start]
    path = tmp_path_factory.mktemp("fuzz") / f"m{ext}"
    path.write_bytes(prefix + blob)
    only_value_error(check_mesh_file, path)


@FUZZ
@given(st.binary(max_size=300))
def test_read_point_ply_of_random_bytes(tmp_path_factory, blob):
    path = tmp_path_factory.mktemp("fuzz") / "p.ply"
    path.write_bytes(b"ply\nformat binary_little_endian 1.0\n" + blob)
    only_value_error(point_ply.read_point_ply, path)


# --- cases the fuzzer found ---------------------------------------------------------------------

@pytest.fixture(scope="module")
def stray_face():
    sf = synthetic_face(n_vertices=3000)
    return sf.vertices, sf.faces, {seg: align_face(sf.vertices, sf.faces, segment=seg) for seg in (True, False)}


@pytest.mark.parametrize("far, segment_scan", [(1e5, True), (1e9, False), (1e12, False), (1e12, True)])
def test_one_stray_vertex_far_off_does_not_change_the_alignment(stray_face, far, segment_scan):
    vertices, faces, clean = stray_face
    rng = np.random.default_rng(int(np.log10(far)))
    v = vertices.copy()
    v[rng.integers(len(v))] = far * rng.normal(size=3) / np.sqrt(3)
    got = align_face(v, faces, segment=segment_scan)
    assert np.linalg.norm(got.nose_tip - clean[segment_scan].nose_tip) < 0.5
    assert np.degrees(np.arccos(min(1.0, abs(got.plane_normal @ clean[segment_scan].plane_normal)))) < 0.5


def test_clean_pieces_drops_the_triangles_of_a_stray_vertex():
    sf = synthetic_face(n_vertices=1000)
    v = sf.vertices.copy()
    v[500] = [1e9, 0.0, 0.0]
    keep = segment.clean_pieces(v, sf.faces)
    assert not keep[(sf.faces == 500).any(axis=1)].any()
    assert keep[~(sf.faces == 500).any(axis=1)].mean() > 0.99


def test_a_profile_is_cut_at_a_segment_longer_than_the_gap():
    line = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [1e12, 0, 0], [1e12 + 1, 0, 0]])
    parts = profile._split_at_gaps(line, 40.0)
    assert [len(p) for p in parts] == [3, 2]


def test_shuffle_order_of_a_narrow_image_matches_the_torus_walk():
    for width, height in ((3, 40), (40, 3), (2, 1000), (1000, 7), (17, 4000), (4000, 17)):
        params = pixel_shuffle.shuffle_parameters(width, height)
        np.testing.assert_array_equal(pixel_shuffle._order_along_narrow_side(width, height, params),
                                      pixel_shuffle._order_by_passes(width, height, params))


def test_dense_harmonics_beyond_the_memory_limit_are_refused_with_the_memory(monkeypatch):
    sf = synthetic_face(n_vertices=800)
    monkeypatch.setattr(harmonics, "_DENSE_MAX_BYTES", 1e6)
    with pytest.raises(ValueError, match=r"dense eigensolver \(about .* GB.*fewer than \d+ bases"):
        harmonics.manifold_harmonics(sf.vertices, sf.faces, 400)


def test_units_that_look_like_metres_or_micrometres_are_named():
    v = synthetic_face(n_vertices=500).vertices
    assert 100 < mesh.check_millimetres(v) < 400
    with pytest.raises(ValueError, match="looks like metres.*one millimetre"):
        mesh.check_millimetres(v / 1000.0, "scan.ply")
    with pytest.raises(ValueError, match=r"1/1000 mm.*one millimetre"):
        mesh.check_millimetres(v * 1000.0, "scan.ply")
    stray = v.copy()
    stray[0] = 1e9  # one stray vertex does not make the size
    mesh.check_millimetres(stray)
