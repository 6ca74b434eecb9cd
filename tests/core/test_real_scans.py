"""Real laser scans (GavabDB, ``../shared/data/real_scans``, research use only, read from there):
each point cloud is triangulated as a range image, aligned and cropped, and a scan matches a
re-sampled, partial, jittered copy of itself closely. Skipped when the data is absent."""

import numpy as np
import pytest

from facerecon.core.face.align import align_face
from facerecon.core.face.crop import crop_face
from facerecon.core.geometry import rigid
from facerecon.core.geometry.point_text import read_point_text
from facerecon.core.geometry.range_image import range_image_triangles
from facerecon.core.geometry.surface import Surface
from facerecon.core.registration.icp import partial_icp
from facerecon.evaluation.probes import sample_surface

import _bootstrap

SCANS = _bootstrap.SHARED_DATA / "real_scans" / "gavabdb"
NAMES = sorted(p.name for p in SCANS.glob("*.xyz")) if SCANS.is_dir() else []
pytestmark = pytest.mark.skipif(not NAMES, reason=f"real scans not present: {SCANS}")


@pytest.fixture(scope="module")
def prepared():
    """name -> (points, triangles, alignment, crop), computed once for the module."""
    out = {}
    for name in NAMES:
        points = read_point_text(SCANS / name)
        faces = range_image_triangles(points)
        alignment = align_face(points, faces)
        out[name] = (points, faces, alignment, crop_face(points, faces, alignment))
    return out


@pytest.mark.parametrize("name", NAMES)
def test_a_real_scan_is_a_range_image_and_aligns_with_the_nose_at_the_origin(prepared, name):
    points, faces, alignment, crop = prepared[name]
    assert len(faces) > 1.7 * len(points)  # a grid joins about two triangles per pixel
    assert alignment.symmetry_residual < 1.5 and alignment.symmetry_overlap > 0.8
    assert alignment.nose_prominence > 15.0
    canon = crop.vertices  # the crop is in the canonical frame
    # the nose tip is the front of the face: nothing of the crop stands out in front of it, and the
    # nose ridge runs up from it along the symmetry plane
    assert canon[:, 2].max() < 3.0
    ridge = (np.abs(canon[:, 0]) < 3.0) & (canon[:, 1] > 5.0) & (canon[:, 1] < 25.0)
    assert ridge.sum() > 10 and np.median(canon[ridge, 2]) > -15.0
    # the crop holds the face: both cheeks, the forehead and the chin region
    x, y = canon[:, 0], canon[:, 1]
    assert x.min() < -40 and x.max() > 40 and y.max() > 50 and y.min() < -40


@pytest.mark.parametrize("name", NAMES[:3])
def test_a_real_scan_matches_a_resampled_partial_jittered_copy_of_itself(prepared, name):
    crop = prepared[name][3]
    v = crop.vertices
    rng = np.random.default_rng(5)
    probe, _ = sample_surface(v, crop.faces, 3000, rng)
    probe = probe[probe[:, 0] < 35.0]  # one cheek missing
    probe = probe + rng.normal(0.0, 0.05, probe.shape)
    r = rigid.euler_xyz(2.0, -3.0, 1.5)
    moved = rigid.apply(probe, r, np.array([2.0, -1.5, 3.0]))
    result = partial_icp(moved, Surface(v, crop.faces), p_rate=0.9)
    assert result.rms < 0.3
