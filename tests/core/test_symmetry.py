import numpy as np

from facerecon.core.face.symmetry import plane_angle_deg, symmetry_plane_near
from facerecon.core.face.synthetic import synthetic_face
from facerecon.core.geometry import rigid


def test_plane_near_finds_the_symmetry_plane_from_a_start_12_degrees_off():
    """The given plane is not refined (rounds=0) and stays 12 degrees off; one of the planes leaning
    12 degrees beside it lies near the true plane, refines onto it and fits best."""
    face = synthetic_face(n_vertices=3000)
    start = rigid.rotation_about_axis((0, 1, 0), 12.0) @ np.array([1.0, 0.0, 0.0])
    plane = symmetry_plane_near(face.vertices, face.faces, initial=(face.nose_tip, start), rounds=0)
    assert plane_angle_deg(plane.normal, face.symmetry_normal) < 1.0
    assert plane.residual < 1.0
    alone = symmetry_plane_near(face.vertices, face.faces, initial=(face.nose_tip, start), rounds=0, tilts=0)
    assert plane_angle_deg(alone.normal, face.symmetry_normal) > 10.0  # the start alone stays off
    assert plane.score < alone.score
