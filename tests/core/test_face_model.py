import numpy as np
import pytest

from facerecon.core.geometry import mesh
from facerecon.evaluation.face_model import load_face_model


@pytest.fixture(scope="module")
def ict(ict_model_path):
    return load_face_model(ict_model_path)


@pytest.fixture(scope="module")
def surrey(surrey_model_path):
    return load_face_model(surrey_model_path)


def _rms(a, b):
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def test_both_models_load_and_are_told_apart(ict, surrey, ict_model_path):
    assert (ict.name, ict.n_identity, ict.n_vertices) == ("ict", 100, 9409)
    assert (surrey.name, surrey.n_identity, surrey.n_vertices) == ("surrey", 63, 3448)
    assert load_face_model(ict_model_path.parent).name == "ict"  # the folder works too
    for model in (ict, surrey):
        v, f = model.face()
        mesh.validate_mesh(v, f)
        np.testing.assert_array_equal(v[model.nose_tip_index], 0.0)
        # the nose tip is the most prominent point of the mean face
        assert v[:, 2].max() == 0.0


def test_missing_and_unknown_files_give_clear_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        load_face_model(tmp_path / "nope.npz")
    np.savez(tmp_path / "other.npz", a=np.zeros(3))
    with pytest.raises(ValueError, match="not a known face model"):
        load_face_model(tmp_path / "other.npz")
    (tmp_path / "junk.npz").write_text("not a zip")
    with pytest.raises(ValueError, match="not a readable"):
        load_face_model(tmp_path / "junk.npz")


def test_ict_expression_classes_are_the_readme_weight_sets(ict, ict_model_path):
    raw = np.load(ict_model_path)
    names = list(raw["expression_names"])
    expected = raw["mean"].astype(float) + 0.8 * (
        raw["expression_deltas"][names.index("mouthSmile_L")]
        + raw["expression_deltas"][names.index("mouthSmile_R")]
        + 0.5 * raw["expression_deltas"][names.index("cheekSquint_L")]
        + 0.5 * raw["expression_deltas"][names.index("cheekSquint_R")]
    )
    v, _ = ict.face(expression={"smile": 0.8}, centred=False)
    np.testing.assert_allclose(v, expected, atol=1e-4)
    # the mouth corners (landmarks 48, 54) rise in a smile and fall when sad
    neutral, _ = ict.face()
    smile, _ = ict.face(expression={"smile": 1.0})
    sad, _ = ict.face(expression={"sad": 1.0})
    corners = ict.landmarks68[[48, 54]]
    assert (smile[corners, 1] - neutral[corners, 1] > 3).all()
    assert (sad[corners, 1] - neutral[corners, 1] < -1).all()
    # surprise opens the mouth: inner lips (landmarks 62, 66) part
    surprise, _ = ict.face(expression={"surprise": 1.0})
    gap = lambda v: v[ict.landmarks68[62], 1] - v[ict.landmarks68[66], 1]  # noqa: E731
    assert gap(surprise) > gap(neutral) + 8


@pytest.mark.parametrize("which", ["ict", "surrey"])
@pytest.mark.parametrize("cls", ["smile", "surprise", "sad"])
def test_expressions_move_the_mouth_more_than_the_forehead(request, which, cls):
    model = request.getfixturevalue(which)
    neutral, _ = model.face()
    moved, _ = model.face(expression={cls: 1.0})
    d = np.linalg.norm(moved - neutral, axis=1)
    mouth = (np.abs(neutral[:, 0]) < 30) & (neutral[:, 1] < -25) & (neutral[:, 1] > -50) & (neutral[:, 2] > -40)
    forehead = (np.abs(neutral[:, 0]) < 40) & (neutral[:, 1] > 70) & (neutral[:, 2] > -60)
    assert d[mouth].mean() > 1.0
    assert d[mouth].mean() > 1.3 * d[forehead].mean()  # Surrey surprise lifts the forehead a lot


def test_raw_weights_and_bad_expressions(ict, surrey):
    w = ict.expression_weights({"jawOpen": 0.5, "smile": 0.5})
    assert w[ict.expression_names.index("jawOpen")] == 0.5
    assert w[ict.expression_names.index("mouthSmile_L")] == 0.5
    v1, _ = ict.face(expression=w)
    v2, _ = ict.face(expression={"jawOpen": 0.5, "smile": 0.5})
    np.testing.assert_array_equal(v1, v2)
    assert surrey.expression_weights({"smile": 1.0})[surrey.expression_names.index("happiness")] == 1.0
    with pytest.raises(ValueError, match="unknown expression 'grin'"):
        ict.face(expression={"grin": 1.0})
    with pytest.raises(ValueError, match=r"\[0, 1\]"):
        ict.face(expression={"smile": 1.5})
    with pytest.raises(ValueError, match="shape"):
        surrey.face(expression=np.zeros(3))
    with pytest.raises(ValueError, match="identity_coeffs"):
        surrey.face(identity_coeffs=np.zeros(64))


@pytest.mark.parametrize("which", ["ict", "surrey"])
def test_random_identities_differ_by_several_mm(request, which):
    model = request.getfixturevalue(which)
    rng = np.random.default_rng(0)
    faces = [model.face(rng=rng, region="face")[0] for _ in range(4)]
    rms = [_rms(faces[i], faces[j]) for i in range(4) for j in range(i)]
    assert 2.5 < np.median(rms) < 15.0
    a = model.face(model.random_identity(np.random.default_rng(3)))[0]
    b = model.face(rng=np.random.default_rng(3))[0]
    np.testing.assert_array_equal(a, b)


def test_ict_face_region_drops_ears_and_neck(ict):
    whole, wf = ict.face()
    face, ff = ict.face(region="face")
    kept = ict.region_vertices("face")
    np.testing.assert_array_equal(face, whole[kept])
    mesh.validate_mesh(face, ff)
    assert mesh.referenced_vertices(ff, len(face)).all()
    assert np.ptp(whole[:, 0]) > 175 and np.ptp(face[:, 0]) < 160  # ears gone
    assert whole[:, 1].min() < -150 and face[:, 1].min() > -95  # neck gone
    assert face[:, 1].max() > 100 and face[:, 2].min() > -80  # forehead kept, nothing far behind
    tip = int(np.searchsorted(kept, ict.nose_tip_index))
    np.testing.assert_array_equal(face[tip], 0.0)
    with pytest.raises(ValueError, match="region"):
        ict.face(region="ears")


def _model_arrays(n=10):
    rng = np.random.default_rng(0)
    mean = rng.normal(0, 40, (n, 3))
    mean[0] = [0.0, 0.0, 100.0]
    return dict(mean=mean, identity_deltas=rng.normal(size=(2, n, 3)), expression_deltas=rng.normal(size=(1, n, 3)),
                expression_names=np.array(["jawOpen"]), triangles=np.array([[0, 1, 2], [2, 3, 4]]))


@pytest.mark.parametrize("change, message", [
    (lambda a: a["triangles"].__setitem__((1, 1), -1), r"triangles index vertices -1\.\.4"),
    (lambda a: a["triangles"].__setitem__((1, 1), 10), r"triangles index vertices 0\.\.10, but the mean has 10"),
    (lambda a: a["mean"].__setitem__((3, 1), np.nan), "mean has 1 NaN"),
    (lambda a: a["identity_deltas"].__setitem__((0, 3, 1), np.inf), "identity basis has 1 NaN or infinite"),
    (lambda a: a.pop("expression_names"), "lacks 'expression_names'"),
    (lambda a: a.pop("triangles"), "not a known face model"),
    (lambda a: a.__setitem__("mean", np.zeros((0, 3))), r"mean shape must be \(N, 3\)"),
    (lambda a: a.__setitem__("triangles", np.zeros((0, 3), int)), "non-empty"),
    (lambda a: a.__setitem__("expression_names", np.array(["a", "b"])), "inconsistent shapes"),
])
def test_a_broken_model_file_is_refused_with_the_reason(tmp_path, change, message):
    arrays = _model_arrays()
    change(arrays)
    np.savez(tmp_path / "m.npz", **arrays)
    with pytest.raises(ValueError, match=message):
        load_face_model(tmp_path / "m.npz")


def test_an_empty_or_one_array_model_file_is_a_value_error(tmp_path):
    (tmp_path / "empty.npz").write_bytes(b"")
    with pytest.raises(ValueError, match="not a readable .npz"):
        load_face_model(tmp_path / "empty.npz")
    np.save(tmp_path / "array.npy", np.zeros(3))
    (tmp_path / "array.npy").rename(tmp_path / "array.npz")
    with pytest.raises(ValueError, match="one array"):
        load_face_model(tmp_path / "array.npz")
