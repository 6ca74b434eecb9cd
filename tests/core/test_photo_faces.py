"""Photo: the face-model prior, choosing among several faces, refusing a profile face."""

import numpy as np
import pytest

import _bootstrap  # noqa: F401  (facerecon on the path, SHARED_DATA)
from facerecon.core.errors import BadMesh, NotAFace
from facerecon.core.face.synthetic import FaceIdentity, random_identity, synthetic_face
from facerecon.core.photo import face_models, photo, photo_prior

PHOTOS = _bootstrap.SHARED_DATA / "real_photos"
NAMES = ["mouthSmile_L", "mouthSmile_R", "mouthFrown_L", "mouthFrown_R", "jawOpen", "browInnerUp_L", "browInnerUp_R"]


def _ict_like_file(path, seeds=(1, 2, 3)):
    """An .npz in the ICT layout: the mean procedural face, identity modes = other identities minus
    it, expression deltas of zero (the names the loader needs)."""
    mean = synthetic_face(FaceIdentity(), n_vertices=3000)
    others = [synthetic_face(random_identity(np.random.default_rng(s)), n_vertices=3000).vertices for s in seeds]
    np.savez(path, mean=mean.vertices.astype(np.float32),
             identity_deltas=np.stack([o - mean.vertices for o in others]).astype(np.float32),
             expression_deltas=np.zeros((len(NAMES),) + mean.vertices.shape, np.float32),
             expression_names=np.array(NAMES), triangles=mean.faces.astype(np.int32))
    return path


def test_face_model_prior_has_the_files_modes_and_is_cached(tmp_path):
    path = _ict_like_file(tmp_path / "model.npz")
    model = photo.prior_model(face_models=(str(path),), cache_dir=str(tmp_path / "cache"))
    assert model.names[:4] == ("mean", "ict_identity0", "ict_identity1", "ict_identity2")
    assert model.names[-4:] == ("shift_x", "shift_y", "stretch_x", "stretch_y")
    assert len(model.names) == 1 + 3 + 4 + 4 and np.isfinite(model.modes).all()
    assert len(list((tmp_path / "cache").glob("*.npy"))) == 1
    photo_prior.face_model_prior.cache_clear()
    again = photo.prior_model(face_models=(str(path),), cache_dir=str(tmp_path / "cache"))
    np.testing.assert_array_equal(again.modes, model.modes)


def test_face_model_prior_fits_a_face_of_its_span(tmp_path):
    """A face made of the file's modes (identity 2 of the file) shaded by Lambert: the fitted
    prior's depth follows it (r > 0.98), the thesis formula does not."""
    from test_photo import _fit_error, _shaded_face

    path = _ict_like_file(tmp_path / "model.npz", seeds=(2, 5, 7))
    rgb, truth, g = _shaded_face(identity_seed=2)
    m = photo.face_mask(photo.DEFAULT_MARGIN)
    cloud = photo.cloud_from_crop(rgb, g, face_models=(str(path),))
    r, _ = _fit_error(cloud.depth, truth, m)
    r_thesis, _ = _fit_error(photo.cloud_from_crop(rgb, g, mode="brightness").depth, truth, m)
    assert r > 0.98 and r_thesis < 0.5


def test_a_file_that_is_not_a_face_model_is_refused(tmp_path):
    np.savez(tmp_path / "other.npz", values=np.zeros(3))
    with pytest.raises(BadMesh, match="not an ICT or Surrey face model"):
        face_models.load_shape_model(tmp_path / "other.npz")
    (tmp_path / "broken.npz").write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(BadMesh, match="not a readable face model"):
        face_models.load_shape_model(tmp_path / "broken.npz")


def test_an_index_beyond_the_faces_found_is_refused():
    face = photo.FoundFace(detected_box=(0, 0, 10, 10), eyes=None, box=(0, 0, 10, 10), profile=False)
    assert photo.choose_face([face], 0) is face
    with pytest.raises(NotAFace, match="face index 1 out of range: 1 face"):
        photo.choose_face([face], 1)


def test_box_from_eyes_puts_the_model_eyes_on_them():
    box = photo.box_from_eyes([(100.0, 200.0), (164.6, 200.0)])
    width = photo.FACE_BOX_MM / photo.EYE_DISTANCE_MM * 64.6
    np.testing.assert_allclose(box[2:], [width, width])
    assert box[0] + 0.5 * box[2] == pytest.approx(132.3)
    # an eye spacing 20 % off the detector's width keeps the detector's width
    assert photo.box_from_eyes([(100.0, 200.0), (164.6, 200.0)], detected_width=1.25 * width)[2] == \
        pytest.approx(1.25 * width)


@pytest.mark.skipif(not (PHOTOS / "test1.jpg").exists(), reason="shared real photos absent")
def test_two_people_give_two_faces_largest_first():
    faces = photo.find_faces(photo.load_photo(str(PHOTOS / "test1.jpg")))
    assert len(faces) == 2
    centres = [f.detected_box[0] + f.detected_box[2] / 2 for f in faces]
    assert min(centres) < 1536 / 2 < max(centres)  # one on each side of the split screen
    assert faces[0].box[2] * faces[0].box[3] >= 0.8 * faces[1].box[2] * faces[1].box[3]
    assert not any(f.profile for f in faces)


@pytest.mark.skipif(not (PHOTOS / "emma_input.jpg").exists(), reason="shared real photos absent")
def test_the_near_profile_face_is_refused_and_the_turned_one_kept():
    """Three views of one person: the three-quarter view gives a cloud, the near profile a refusal,
    and the shoulder two cascades take for a face (no eyes) is not offered as a face."""
    loaded = photo.load_photo(str(PHOTOS / "emma_input.jpg"))
    faces = photo.find_faces(loaded)
    assert len(faces) == 2
    profile = [k for k, f in enumerate(faces) if f.profile]
    # the middle third of the photo holds the near-profile view
    assert [1300 < faces[k].detected_box[0] + faces[k].detected_box[2] / 2 < 2600 for k in profile] == [True]
    with pytest.raises(NotAFace, match="turned to profile"):
        photo.photo_to_points(loaded, face_index=profile[0], mode="brightness")
    kept = photo.photo_to_points(loaded, face_index=0, mode="brightness")
    assert faces[0].eyes is not None and len(kept.points) > 1000
