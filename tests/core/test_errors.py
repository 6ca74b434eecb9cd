"""Errors a caller can catch: the few classes callers branch on, raised where the input is bad,
all ValueErrors (``except ValueError`` in the operators and scripts still catches them)."""

import numpy as np
import pytest

from facerecon.core.errors import BadImage, BadMesh, FaceReconError, NoFaceFound, NoOverlap, NotAFace


def test_every_class_is_a_facerecon_error_and_a_value_error():
    for cls in (BadImage, BadMesh, NoFaceFound, NoOverlap, NotAFace):
        assert issubclass(cls, FaceReconError) and issubclass(cls, ValueError)
    assert issubclass(NoFaceFound, NotAFace)


def test_bad_mesh():
    from facerecon.core.geometry.mesh import validate_mesh

    with pytest.raises(BadMesh, match="NaN"):
        validate_mesh([[0, 0, 0], [1, 0, 0], [np.nan, 1, 0]], [[0, 1, 2]])
    with pytest.raises(BadMesh, match="no triangles"):
        validate_mesh(np.eye(3), np.zeros((0, 3), int))


def test_not_a_face():
    from facerecon.core.face.align import align_face

    x, y = np.meshgrid(np.linspace(-80, 80, 30), np.linspace(-80, 80, 30))
    v = np.column_stack([x.ravel(), y.ravel(), np.zeros(x.size)])
    i = np.arange(900).reshape(30, 30)
    f = np.r_[np.column_stack([i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel()]),
              np.column_stack([i[:-1, :-1].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()])]
    with pytest.raises(NotAFace, match="could not find a face"):
        align_face(v, f)


def test_no_overlap_between_a_mesh_and_the_crop_cylinder():
    from facerecon.core.face.crop import crop_face
    from facerecon.core.face.synthetic import synthetic_face

    face = synthetic_face(n_vertices=500)
    with pytest.raises(NoOverlap, match="inside the crop ellipse"):
        crop_face(face.vertices + [500.0, 0.0, 0.0], face.faces)


def test_bad_image_and_no_face_found(tmp_path):
    from facerecon.core.photo.face_detect import largest_face
    from facerecon.core.photo.photo_image import load_photo

    with pytest.raises(BadImage, match="not found"):
        load_photo(tmp_path / "missing.png")
    with pytest.raises(BadImage, match="uint8"):
        largest_face(np.zeros((200, 200), np.float32))
    with pytest.raises(NoFaceFound, match="no face found"):
        largest_face(np.full((200, 200), 128, np.uint8))
