"""Photo -> point cloud: detection on a real photo, crop geometry, depth modes, transforms, bad input."""

from pathlib import Path

import cv2
import numpy as np
import pytest

from facerecon.core.photo import photo, photo_depth, photo_prior, pixel_shuffle
from facerecon.core.photo.photo_image import load_photo

ASTRONAUT_FACE = (177, 66, 95, 95)  # what OpenCV's cascade finds in skimage's astronaut (x, y, w, h)


@pytest.fixture(scope="module")
def astronaut():
    from skimage import data

    return data.astronaut()


def _iou(a, b):
    ax0, ay0, aw, ah = a
    bx0, by0, bw, bh = b
    ix = max(0.0, min(ax0 + aw, bx0 + bw) - max(ax0, bx0))
    iy = max(0.0, min(ay0 + ah, by0 + bh) - max(ay0, by0))
    return ix * iy / (aw * ah + bw * bh - ix * iy)


def test_astronaut_face_is_found_and_the_cloud_has_the_expected_size(astronaut):
    cloud = photo.photo_to_points(astronaut, mode="brightness")
    assert _iou(cloud.face_box, ASTRONAUT_FACE) > 0.7
    x0, y0, x1, y1 = cloud.crop_box
    assert (x1 - x0) * photo.CROP_HEIGHT == pytest.approx((y1 - y0) * photo.CROP_WIDTH)
    mask = cloud.face_mask
    assert len(cloud.points) == mask.sum() > 30000  # cell size 1: every face pixel
    assert cloud.depth.shape == (400, 320)
    assert np.isnan(cloud.depth[~mask]).all() and np.isfinite(cloud.depth[mask]).all()

    c3 = photo.photo_to_points(astronaut, mode="brightness", cell_size=3)
    prefix = pixel_shuffle.shuffle_order(320, 400)[: 320 * 400 // 9]
    assert len(c3.points) == mask.ravel()[prefix].sum()
    assert len(c3.points) == pytest.approx(mask.sum() / 9, rel=0.03)  # the shuffle spreads evenly


def test_colours_and_orientation_follow_the_photo():
    img = np.zeros((600, 500, 3), np.uint8)
    img[:, :250] = (255, 0, 0)  # left half red
    img[:, 250:] = (0, 0, 255)  # right half blue
    img[:300, :, 1] = 200  # top half with green
    box = (150, 200, 200, 200)  # centred on (250, 300)
    cloud = photo.photo_to_points(img, mode="brightness", face_box=box)
    x, y = cloud.points[:, 0], cloud.points[:, 1]
    col = cloud.colors
    left, right = x < -3, x > 3
    assert (col[left, 0] > 0.99).all() and (col[left, 2] < 0.01).all()
    assert (col[right, 2] > 0.99).all() and (col[right, 0] < 0.01).all()
    k = photo.crop_geometry(box).crop_pixels_per_photo_pixel
    edge = (320 - 300) * k * cloud.mm_per_pixel  # photo row 300 lies 20 rows above the crop centre (row 320)
    up, down = y > edge + 3, y < edge - 3
    assert up.sum() > 1000 and down.sum() > 1000
    assert (col[up, 1] > 0.7).all() and (col[down, 1] < 0.1).all()


def test_brightness_mode_is_depth_proportional_to_brightness_and_normalising_undoes_exposure():
    ramp = np.tile(np.linspace(0.1, 0.9, 400, dtype=np.float32), (400, 1))
    rgb = np.dstack([ramp] * 3)
    box = (100, 100, 200, 200)
    bright = photo.photo_to_points(rgb, mode="brightness", strength=50.0, face_box=box)
    lum = photo_depth.luminance(bright.crop_rgb)
    m = bright.face_mask
    np.testing.assert_allclose(bright.depth[m], 50.0 * lum[m], rtol=1e-5)
    np.testing.assert_allclose(bright.points[:, 2], bright.depth.ravel()[bright.pixel_index], rtol=1e-6)
    dark = photo.photo_to_points(rgb * 0.4, mode="brightness", strength=50.0, face_box=box)
    assert np.nanmax(dark.depth) < 0.45 * np.nanmax(bright.depth)
    a = photo.photo_to_points(rgb, mode="brightness", strength=50.0, normalize=True, face_box=box)
    b = photo.photo_to_points(rgb * 0.4, mode="brightness", strength=50.0, normalize=True, face_box=box)
    np.testing.assert_allclose(a.depth[m], b.depth[m], atol=0.3)
    assert np.nanmin(a.depth) == pytest.approx(0.0, abs=1e-4) and np.nanmax(a.depth) == pytest.approx(50.0)


def test_smoothed_mode_removes_noise_but_keeps_an_edge():
    rng = np.random.default_rng(0)
    img = np.full((400, 400), 0.3, np.float32)
    img[:, 200:] = 0.7
    noisy = np.clip(img + rng.normal(0, 0.03, img.shape), 0, 1).astype(np.float32)
    box = (100, 100, 200, 200)
    raw = photo.photo_to_points(noisy, mode="brightness", face_box=box)
    smooth = photo.photo_to_points(noisy, mode="smoothed", face_box=box)
    left = raw.face_mask.copy()
    left[:, 150:] = False
    assert np.nanstd(smooth.depth[left]) < 0.5 * np.nanstd(raw.depth[left])
    row = smooth.depth[200, 130:190]
    assert row[:20].mean() < 0.4 * 60 and row[-20:].mean() > 0.6 * 60  # the step survives


def test_scale_and_rotation_are_applied_to_the_points(astronaut):
    base = photo.photo_to_points(astronaut, mode="brightness", cell_size=4)
    scaled = photo.photo_to_points(astronaut, mode="brightness", cell_size=4, scale=2.0)
    np.testing.assert_allclose(scaled.points, 2.0 * base.points)
    turned = photo.photo_to_points(astronaut, mode="brightness", cell_size=4, scale=2.0, rotation=(10, -20, 90))
    from facerecon.core.geometry.rigid import euler_xyz

    np.testing.assert_allclose(turned.points, 2.0 * base.points @ euler_xyz(10, -20, 90).T, atol=1e-9)
    np.testing.assert_array_equal(turned.colors, base.colors)


def _hemisphere(radius=80.0, n=61):
    """A canonical-frame dome (mm), apex (the 'nose tip') at (0, 0, 0)."""
    u, v = np.meshgrid(np.linspace(-radius, radius, n), np.linspace(-radius, radius, n))
    z = np.sqrt(np.clip(radius**2 - u**2 - v**2, 0, None)) - radius
    verts = np.c_[u.ravel(), v.ravel(), z.ravel()]
    idx = np.arange(n * n).reshape(n, n)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel()
    return verts, np.r_[np.c_[a, b, d], np.c_[a, d, c]]


def test_a_given_mesh_is_the_prior_with_its_tip_at_the_nose_position(astronaut):
    cloud = photo.photo_to_points(astronaut, mode="prior", prior_mesh=_hemisphere(), fit_shape=False, refine=False,
                                  strength=40.0)
    g = photo.crop_geometry(cloud.face_box, photo.DEFAULT_MARGIN)
    nx, ny = g.box_to_crop(*photo.NOSE_IN_BOX)
    i, j = np.unravel_index(np.nanargmax(cloud.depth), cloud.depth.shape)
    assert abs(j - nx) <= 3 and abs(i - ny) <= 3
    assert np.nanmin(cloud.depth) == pytest.approx(0.0, abs=1e-3) and np.nanmax(cloud.depth) == pytest.approx(40.0)
    # the dome's own profile, up to an offset and the scale to 40 mm
    rr = np.hypot(*(np.mgrid[:400, :320] - np.array([ny, nx])[:, None, None])) * g.mm_per_pixel
    inside = cloud.face_mask & (rr < 65.0)
    dome = np.sqrt(80.0**2 - rr[inside] ** 2)
    assert np.corrcoef(dome, cloud.depth[inside])[0, 1] > 0.9999


def test_prior_model_cache_is_created_reused_and_never_fatal(tmp_path, monkeypatch):
    """A missing cache folder is created and the model reused; a damaged or unreadable file, or a
    folder that cannot be created, means building in memory again, without an error."""
    built = []

    def build(*args):  # a quick stand-in for the procedural model (same grid, placement modes)
        built.append(args)
        return photo_prior.mesh_model(*_hemisphere(), *args)

    monkeypatch.setattr(photo_prior, "_build_procedural_model", build)
    folder = tmp_path / "missing" / "cache"
    photo_prior.procedural_model.cache_clear()
    try:
        first = photo.prior_model(cache_dir=str(folder))
        files = list(folder.glob("photo_prior_*.npy"))
        assert len(built) == 1 and len(files) == 1
        photo_prior.procedural_model.cache_clear()
        again = photo.prior_model(cache_dir=str(folder))
        assert len(built) == 1  # loaded from the file
        np.testing.assert_array_equal(again.modes, first.modes)
        assert again.names == first.names and again.mm_per_pixel == first.mm_per_pixel

        for damaged, junk in ((files[0], b"PK\x03\x04 not an array"), (files[0].with_suffix(".json"), b'{"names": [')):
            damaged.write_bytes(junk)
            photo_prior.procedural_model.cache_clear()
            np.testing.assert_array_equal(photo.prior_model(cache_dir=str(folder)).modes, first.modes)
        assert len(built) == 3  # a damaged file: built again each time, and the files repaired
        photo_prior.procedural_model.cache_clear()
        photo.prior_model(cache_dir=str(folder))
        assert len(built) == 3

        def unreadable(*args, **kwargs):
            raise PermissionError("permission denied")

        monkeypatch.setattr(np.lib.format, "read_array", unreadable)
        photo_prior.procedural_model.cache_clear()
        photo.prior_model(cache_dir=str(folder))
        assert len(built) == 4
        monkeypatch.undo()

        blocker = tmp_path / "a_file"
        blocker.write_text("not a folder")
        monkeypatch.setattr(photo_prior, "_build_procedural_model", build)
        photo_prior.procedural_model.cache_clear()
        np.testing.assert_array_equal(photo.prior_model(cache_dir=str(blocker / "cache")).modes, first.modes)
        assert len(built) == 5 and not list(tmp_path.rglob("*.tmp*"))
    finally:
        photo_prior.procedural_model.cache_clear()


def test_prior_cache_key_reads_the_code_that_builds_the_model():
    """The key hashes the procedural face, the prior, the rasteriser, the depth grid and the face-model
    loader wherever they live in core/ (a file not found would silently turn the cache off)."""
    files = photo_prior._model_source_files()
    assert [f.name for f in files] == ["synthetic.py", "photo_prior.py", "photo_depth.py", "depth_image.py",
                                      "face_models.py"]
    assert all(f.is_file() for f in files)
    assert files[1] == Path(photo_prior.__file__)


def _shaded_face(identity_seed=3, light=(0.35, 0.15, 1.0)):
    """A procedural face rendered by Lambert's law on the crop grid, with dark brows and red lips,
    placed where the crop of a 100-pixel box expects it; returns (rgb, true depth, geometry)."""
    from facerecon.core.face.synthetic import random_identity, synthetic_face

    g = photo.crop_geometry((0.0, 0.0, 100.0, 100.0), photo.DEFAULT_MARGIN)
    face = synthetic_face(random_identity(np.random.default_rng(identity_seed)), n_vertices=8000)
    nose = g.box_to_crop(*photo.NOSE_IN_BOX)
    z = photo_prior.extrapolated(photo_depth.rasterise_prior(face.vertices, face.faces, (400, 320), nose,
                                                             g.mm_per_pixel), g.mm_per_pixel)
    gy, gx = np.gradient(z, g.mm_per_pixel)
    n = np.dstack([-gx, gy, np.ones_like(z)])
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    l_dir = np.asarray(light) / np.linalg.norm(light)
    shade = 0.08 + 0.9 * np.clip(n @ l_dir, 0, None)
    albedo = np.tile(np.array([0.85, 0.62, 0.50]), (400, 320, 1))
    rows, cols = np.mgrid[:400, :320]
    ye = nose[1] - (face.identity.nose_length + 8.0) / g.mm_per_pixel
    for sx in (-1, 1):
        xe = nose[0] + sx * face.identity.eye_spacing / 2 / g.mm_per_pixel
        brow = (np.abs(rows - ye) < 4) & (np.abs(cols - xe) < 28)
        albedo[brow] = (0.2, 0.12, 0.08)
    lips = (np.abs(rows - (nose[1] + 50)) < 6) & (np.abs(cols - nose[0]) < 35)
    albedo[lips] = (0.7, 0.3, 0.3)
    rgb = np.clip(albedo * shade[:, :, None], 0, 1).astype(np.float32)
    return rgb, z, g


def _fit_error(depth, truth, m):
    """Pearson r and RMSE (mm) after the best scale and offset, inside ``m``."""
    a = np.c_[depth[m], np.ones(m.sum())]
    coef, *_ = np.linalg.lstsq(a, truth[m], rcond=None)
    return np.corrcoef(depth[m], truth[m])[0, 1], np.sqrt(np.mean((a @ coef - truth[m]) ** 2))


def test_prior_mode_recovers_a_shaded_face_far_better_than_the_thesis_formula():
    rgb, truth, g = _shaded_face(identity_seed=4)
    m = photo.face_mask(photo.DEFAULT_MARGIN)
    r_thesis, _ = _fit_error(photo.cloud_from_crop(rgb, g, mode="brightness").depth, truth, m)
    r_box, e_box = _fit_error(photo.cloud_from_crop(rgb, g, mode="prior", fit_shape=False, refine=False).depth,
                              truth, m)
    r_fit, e_fit = _fit_error(photo.cloud_from_crop(rgb, g, mode="prior", refine=False).depth, truth, m)
    r_default, e_default = _fit_error(photo.cloud_from_crop(rgb, g, mode="prior").depth, truth, m)
    assert r_thesis < 0.5
    # the shading fit finds this face's own shape: error down from ~1.8 mm to well under 1 mm
    assert r_fit > 0.99 and e_fit < 0.5 * e_box
    # per-pixel refinement (detail beyond the model) keeps that
    assert r_default > 0.99 and e_default < 0.5 * e_box


def test_prior_fit_finds_the_light_and_stays_put_when_brightness_is_not_shading():
    rgb, truth, g = _shaded_face(light=(-0.5, 0.0, 1.0))
    model = photo.prior_model()
    m = photo.face_mask(photo.DEFAULT_MARGIN)
    fit = photo_prior.fit_prior(model, np.ascontiguousarray(rgb[:, :, 0]), m & photo_prior.skin_pixels(rgb))
    direction = fit.light / np.linalg.norm(fit.light)
    assert direction[0] < -0.3 and direction[2] > 0.7  # light from the image's left, toward the face
    # lit from behind (darker where the face looks at the camera): the prior is kept as it is
    inverted = np.ascontiguousarray(1.0 - rgb[:, :, 0])
    fit_bad = photo_prior.fit_prior(model, inverted, m)
    np.testing.assert_allclose(fit_bad.depth, photo_prior.model_mean(model, m.shape), atol=1e-4)


@pytest.mark.parametrize("kwargs, message", [
    (dict(mode="magic"), "mode must be one of"),
    (dict(cell_size=0), "cell size"),
    (dict(cell_size=2.5), "cell size"),
    (dict(scale=0), "scale"),
    (dict(rotation=(1, 2)), "rotation"),
    (dict(strength=-1), "strength"),
    (dict(margin=-0.1), "margin"),
    (dict(face_box=(0, 0, -5, 10)), "face box"),
    (dict(face_box=(5000, 5000, 50, 50)), "outside the photo"),
])
def test_bad_parameters_are_refused(astronaut, kwargs, message):
    with pytest.raises(ValueError, match=message):
        photo.photo_to_points(astronaut, **{"face_box": ASTRONAUT_FACE, **kwargs})


def test_bad_files_give_clear_errors(tmp_path):
    with pytest.raises(ValueError, match="not found"):
        photo.photo_to_points(tmp_path / "missing.png")
    text = tmp_path / "notes.png"
    text.write_text("this is not a picture")
    with pytest.raises(ValueError, match="cannot decode"):
        photo.photo_to_points(text)
    tiny = tmp_path / "tiny.png"
    cv2.imwrite(str(tiny), np.zeros((1, 1, 3), np.uint8))
    with pytest.raises(ValueError, match="1 x 1 pixels"):
        photo.photo_to_points(tiny)
    blank = tmp_path / "blank.png"
    cv2.imwrite(str(blank), np.full((300, 300, 3), 180, np.uint8))
    with pytest.raises(photo.NoFaceFound, match="no face found"):
        photo.photo_to_points(blank)
    with pytest.raises(ValueError, match="image array must be"):
        photo.photo_to_points(np.zeros((50, 50, 2)))


def test_image_formats_are_normalised(tmp_path, astronaut):
    g16 = tmp_path / "g16.png"
    cv2.imwrite(str(g16), (np.linspace(0, 65535, 60 * 80).reshape(60, 80)).astype(np.uint16))
    p = load_photo(g16)
    assert p.pixels.dtype == np.uint16 and p.pixels.shape == (60, 80, 3) and p.max_value == 65535
    rgba = tmp_path / "rgba.png"
    a = np.dstack([astronaut[:, :, ::-1], np.zeros(astronaut.shape[:2], np.uint8)])
    a[:, 256:, 3] = 255  # left half transparent
    cv2.imwrite(str(rgba), a)
    p = load_photo(rgba)
    assert p.pixels[:, :256].max() == 0  # composited on black
    np.testing.assert_array_equal(p.pixels[:, 256:], astronaut[:, 256:])
    from PIL import Image

    rotated = tmp_path / "exif.jpg"
    exif = Image.Exif()
    exif[0x0112] = 6  # orientation: rotate 90 degrees clockwise for display
    Image.fromarray(astronaut[:, :400]).save(rotated, exif=exif.tobytes(), quality=95)
    p = load_photo(rotated)
    assert p.pixels.shape == (400, 512, 3) and p.source_size == (512, 400)  # (width, height) as shown


@pytest.fixture(scope="module")
def huge_jpeg(tmp_path_factory, astronaut):
    """A 10,000 x 10,000 JPEG with the astronaut's face about 1,200 pixels wide inside."""
    path = tmp_path_factory.mktemp("huge") / "huge.jpg"
    big = np.full((10000, 10000, 3), 90, np.uint8)
    big[2000:8000, 2000:8000] = cv2.resize(astronaut[:, :, ::-1], (6000, 6000), interpolation=cv2.INTER_LINEAR)
    cv2.imwrite(str(path), big, [cv2.IMWRITE_JPEG_QUALITY, 80])
    return path


def test_a_10000_pixel_photo_is_decoded_reduced_and_the_box_is_in_source_pixels(huge_jpeg):
    p = load_photo(huge_jpeg)
    assert max(p.pixels.shape) <= 2048 and p.source_size == (10000, 10000)
    cloud = photo.photo_to_points(p, mode="brightness")
    expected = (2000 + 177 * 6000 / 512, 2000 + 66 * 6000 / 512, 95 * 6000 / 512, 95 * 6000 / 512)
    assert _iou(cloud.face_box, expected) > 0.6


def test_grid_mesh_covers_the_face_with_front_facing_triangles(astronaut):
    from facerecon.core.geometry.mesh import face_normals

    cloud = photo.photo_to_points(astronaut, mode="prior", refine=False)
    v, f, colours = photo.grid_mesh(cloud, cell_size=5)
    assert len(v) == cloud.face_mask[::5, ::5].sum() == len(colours)
    assert len(f) > 1.8 * len(v) * 0.9
    assert (face_normals(v, f)[:, 2] > 0).mean() > 0.97  # seen from the front, as the photo was


def test_srgb_conversions_round_trip():
    from facerecon.core.geometry.colormap import linear_to_srgb, srgb_to_linear

    x = np.linspace(0, 1, 101, dtype=np.float32)
    linear = srgb_to_linear(x, np.float32)  # photo colours: float32, as Blender stores them
    assert linear.dtype == np.float32 and linear_to_srgb(linear, np.float32).dtype == np.float32
    np.testing.assert_allclose(linear_to_srgb(linear, np.float32), x, atol=1e-5)
    np.testing.assert_allclose(linear, srgb_to_linear(x.astype(np.float64)), rtol=1e-6)  # one rule, two precisions
    assert srgb_to_linear(np.float32(0.5)) == pytest.approx(0.2140, abs=1e-4)
    np.testing.assert_array_equal(srgb_to_linear([-0.5, 1.5]), [0.0, 1.0])  # clipped to [0, 1]


@pytest.mark.parametrize("mode", photo_depth.MODES)
def test_a_greyscale_photo_works_in_every_mode_like_its_colour_original(astronaut, mode):
    import cv2

    grey = cv2.cvtColor(astronaut, cv2.COLOR_RGB2GRAY)
    colour = photo.photo_to_points(astronaut, mode=mode, cell_size=2)
    got = photo.photo_to_points(grey, mode=mode, cell_size=2)
    assert len(got.points) > 0.8 * len(colour.points)
    both = np.isfinite(got.depth) & np.isfinite(colour.depth)
    assert both.sum() > 0.8 * np.isfinite(colour.depth).sum()
    assert np.corrcoef(got.depth[both], colour.depth[both])[0, 1] > 0.8
