"""A face photo becomes a coloured 3D point cloud (the pixel-density thesis, made measurable).

Pipeline: load (``photo_image``) -> the faces (``find_faces``: frontal cascades and eyes; the
largest by default, or a box given by hand; a profile face is refused) -> crop the box plus a
margin to 320 x 400 pixels (W x H) -> depth per pixel (``photo_depth``: ``brightness``,
``smoothed`` or the default ``prior``) -> Linear Pixel Shuffling (``pixel_shuffle``) orders the
pixels, and cell size c keeps the first W*H/c^2 of them, an evenly spread subset -> the face
pixels of that subset become points in mm, with the photo's colours.

Geometry of the crop: the Haar box of a frontal face spans about mid-forehead to just under the
mouth and ear to ear (when both eyes are found, the box is made from them, ``box_from_eyes``);
it is taken as ``FACE_BOX_MM`` wide (an adult average, used only to give the points a size in
mm). The crop is centred a tenth of the box below the box centre (the chin lies below the box),
1 + 2 * margin box widths wide, with the 320 x 400 aspect. The face region is an ellipse in box
units; points and the depth map cover that ellipse only. Point coordinates: x to the image's
right, y up, z toward the viewer, origin at the crop centre on the depth-0 plane; then
``scale``, then the rotation.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from . import face_detect, photo_depth, photo_prior, pixel_shuffle
from .face_detect import NoFaceFound, largest_face  # noqa: F401  (NoFaceFound re-exported)
from ..errors import NotAFace
from ..geometry.rigid import euler_xyz
from .photo_image import Photo, load_photo

CROP_WIDTH, CROP_HEIGHT = 320, 400
FACE_BOX_MM = 170.0
DEFAULT_MARGIN = 0.15
DEFAULT_STRENGTH = 60.0
# In face-box units (0..1 across the box, from its top-left corner): the nose tip (where the prior's
# tip is placed; measured 0.59 on the ICT mean face, 0.63 fits the procedural test faces' depth
# best and is used), the face ellipse and the crop centre (from the ICT renders and the astronaut).
NOSE_IN_BOX = (0.5, 0.63)
FACE_ELLIPSE = (0.5, 0.6, 0.42, 0.48)  # centre x, centre y, semi-axis x, semi-axis y
CROP_CENTRE_IN_BOX = (0.5, 0.6)
# Where a face box made from the eyes puts them: the eye centres EYE_DISTANCE_MM apart (the mean
# of the ICT and Surrey means: 65.1 and 64.1 mm), their midpoint EYES_ABOVE_NOSE_MM above the
# nose tip (30.4 and 35.7 mm), Haar eye boxes centre a little above the pupil.
EYE_DISTANCE_MM = 64.6
EYES_ABOVE_NOSE_MM = 33.0


@dataclass(frozen=True)
class CropGeometry:
    """Where the 320 x 400 crop sits in the photo and where the face is inside it."""

    face_box: tuple[float, float, float, float]  # (x, y, w, h) in photo pixels
    crop_box: tuple[float, float, float, float]  # (x0, y0, x1, y1) in photo pixels
    mm_per_pixel: float  # size of one crop pixel on the face
    margin: float

    @property
    def crop_pixels_per_photo_pixel(self) -> float:
        return CROP_WIDTH / (self.crop_box[2] - self.crop_box[0])

    def box_to_crop(self, u: float, v: float) -> tuple[float, float]:
        """Crop pixel (column, row) of the point at box-relative (u, v)."""
        x, y, w, h = self.face_box
        k = self.crop_pixels_per_photo_pixel
        return (x + u * w - self.crop_box[0]) * k - 0.5, (y + v * h - self.crop_box[1]) * k - 0.5


def crop_geometry(face_box, margin: float = DEFAULT_MARGIN) -> CropGeometry:
    """The crop of a face box (x, y, w, h): centred on the face, (1 + 2 * margin) box widths wide."""
    box = tuple(float(b) for b in np.asarray(face_box, dtype=np.float64).ravel())
    if len(box) != 4 or not np.isfinite(box).all() or box[2] <= 0 or box[3] <= 0:
        raise ValueError(f"face box must be (x, y, width, height) with positive size, got {face_box}")
    if not 0.0 <= margin <= 3.0:
        raise ValueError(f"margin must be in [0, 3] box widths, got {margin}")
    x, y, w, h = box
    width = w * (1.0 + 2.0 * margin)
    height = width * CROP_HEIGHT / CROP_WIDTH
    cx, cy = x + CROP_CENTRE_IN_BOX[0] * w, y + CROP_CENTRE_IN_BOX[1] * h
    crop = (cx - width / 2, cy - height / 2, cx + width / 2, cy + height / 2)
    return CropGeometry(face_box=box, crop_box=crop, mm_per_pixel=FACE_BOX_MM / w * width / CROP_WIDTH,
                        margin=float(margin))


def crop_image(photo: Photo, geometry: CropGeometry) -> np.ndarray:
    """(400, 320, 3) float32 RGB in [0, 1] of the crop; parts outside the photo are black.

    Area averaging when shrinking, bilinear when enlarging; only the crop is ever made float.
    """
    import cv2

    px = photo.pixels
    s = photo.scale  # the crop box is in source pixels; the stored pixels may be reduced
    x0, y0, x1, y1 = (c * s for c in geometry.crop_box)
    cx0, cy0 = max(int(np.floor(x0)) - 1, 0), max(int(np.floor(y0)) - 1, 0)
    cx1, cy1 = min(int(np.ceil(x1)) + 1, px.shape[1]), min(int(np.ceil(y1)) + 1, px.shape[0])
    if cx1 <= cx0 or cy1 <= cy0:
        raise ValueError("the face box lies outside the photo")
    sub = px[cy0:cy1, cx0:cx1]
    kx, ky = CROP_WIDTH / (x1 - x0), CROP_HEIGHT / (y1 - y0)
    factor = max(1, int(np.floor(1.0 / kx)))
    if factor > 1:  # area-average first when shrinking, so the warp below does not alias
        sub = cv2.resize(sub, (max(1, sub.shape[1] // factor), max(1, sub.shape[0] // factor)),
                         interpolation=cv2.INTER_AREA)
    fx, fy = (cx1 - cx0) / sub.shape[1], (cy1 - cy0) / sub.shape[0]
    # sub pixel p has its centre at photo x = cx0 + (p + 0.5) * fx; crop pixel u at x0 + (u + 0.5) / kx
    m = np.array([[kx * fx, 0.0, (cx0 - x0) * kx + 0.5 * kx * fx - 0.5],
                  [0.0, ky * fy, (cy0 - y0) * ky + 0.5 * ky * fy - 0.5]])
    out = cv2.warpAffine(sub, m, (CROP_WIDTH, CROP_HEIGHT), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
    rgb = out.astype(np.float32)
    rgb *= np.float32(1.0 / photo.max_value)
    return rgb


@lru_cache(maxsize=8)
def face_mask(margin: float = DEFAULT_MARGIN) -> np.ndarray:
    """(400, 320) bool: the face ellipse in crop pixels (the same for every photo at one margin)."""
    g = crop_geometry((0.0, 0.0, 100.0, 100.0), margin)
    cu, cv_, au, av = FACE_ELLIPSE
    cx, cy = g.box_to_crop(cu, cv_)
    k = g.crop_pixels_per_photo_pixel * 100.0
    i, j = np.ogrid[:CROP_HEIGHT, :CROP_WIDTH]
    mask = ((j - cx) / (au * k)) ** 2 + ((i - cy) / (av * k)) ** 2 <= 1.0
    mask.flags.writeable = False
    return mask


def _unit_geometry(margin: float) -> CropGeometry:
    """The crop geometry of a 100-pixel face box: crop-grid quantities depend on the margin only."""
    return crop_geometry((0.0, 0.0, 100.0, 100.0), margin)


def prior_model(margin: float = DEFAULT_MARGIN, prior_mesh=None, cache_dir=None,
                face_models=()) -> photo_prior.PriorModel:
    """The shape model of the ``prior`` mode on the crop grid.

    ``prior_mesh`` = (vertices, faces) in the canonical frame (+y to the forehead, +z toward the
    viewer) and in mm, its nose tip the highest-z vertex; it is placed with that nose tip at the
    face box's nose position and keeps its size. ``face_models``: paths of ICT / Surrey model
    files (``face_models.load_shape_model``), whose means, identity and expression modes make the
    model (``photo_prior.face_model_prior``). Default: the procedural face model. Either is built
    once and kept in the folder ``cache_dir`` when one is given.
    """
    g = _unit_geometry(float(margin))
    nose = g.box_to_crop(*NOSE_IN_BOX)
    shape = (CROP_HEIGHT, CROP_WIDTH)
    if prior_mesh is None and face_models:
        return photo_prior.face_model_prior(tuple(str(p) for p in face_models), shape, nose, g.mm_per_pixel,
                                            cache_dir)
    if prior_mesh is None:
        return photo_prior.procedural_model(shape, nose, g.mm_per_pixel, cache_dir)
    vertices, faces = prior_mesh
    return photo_prior.mesh_model(vertices, faces, shape, nose, g.mm_per_pixel)


@dataclass(frozen=True)
class PhotoCloud:
    """The result: points and colours of the kept face pixels, the depth map and where it came from.

    ``pixel_index`` holds each point's row-major index into the 400 x 320 crop, in shuffled order.
    ``colors`` are the photo's display (sRGB-encoded) values in [0, 1]. ``depth`` is in mm before
    scale and rotation, NaN outside the face. Crop pixel (row i, column j) covers the photo region
    around ``(x0 + (j + 0.5) * sx, y0 + (i + 0.5) * sy)`` with ``sx = (x1 - x0) / 320``,
    ``sy = (y1 - y0) / 400`` and ``crop_box = (x0, y0, x1, y1)`` in source pixels.
    """

    points: np.ndarray  # (N, 3) float64 mm
    colors: np.ndarray  # (N, 3) float32
    pixel_index: np.ndarray  # (N,) int64, read-only (shared by every cloud of that cell size and margin)
    depth: np.ndarray  # (400, 320) float32
    face_mask: np.ndarray  # (400, 320) bool
    crop_rgb: np.ndarray  # (400, 320, 3) float32
    crop_box: tuple[float, float, float, float]
    face_box: tuple[float, float, float, float]
    mm_per_pixel: float
    mode: str


def kept_pixels(cell_size: int, mask: np.ndarray) -> np.ndarray:
    """Crop pixel indices of the first 320*400 // c^2 pixels in shuffled order that lie on the face."""
    if isinstance(cell_size, bool) or int(cell_size) != cell_size or cell_size < 1:
        raise ValueError(f"cell size must be an integer >= 1, got {cell_size!r}")
    order = pixel_shuffle.shuffle_order(CROP_WIDTH, CROP_HEIGHT)
    prefix = order[: max(1, (CROP_WIDTH * CROP_HEIGHT) // (int(cell_size) ** 2))]
    return prefix[mask.ravel()[prefix]]


@lru_cache(maxsize=16)
def _face_pixels(cell_size: int, margin: float) -> np.ndarray:
    """:func:`kept_pixels` of the face ellipse at one margin, read-only: the same for every photo."""
    index = kept_pixels(cell_size, face_mask(margin))
    index.flags.writeable = False
    return index


def depth_map(crop_rgb: np.ndarray, geometry: CropGeometry, mode: str = "prior", strength: float = DEFAULT_STRENGTH,
              normalize: bool = False, prior_mesh=None, fit_shape: bool = True, refine: bool | None = None,
              detail: float = 0.0, cache_dir=None, face_models=()) -> np.ndarray:
    """(400, 320) float32 depth in mm of a crop, NaN outside the face ellipse.

    ``brightness`` / ``smoothed``: ``strength`` mm per unit brightness (``normalize`` stretches the
    face's brightness to 0..1 first). ``prior``: the face relief scaled to ``strength`` mm from
    the lowest to the highest face pixel; ``fit_shape`` fits the model to the shading, ``refine``
    adds per-pixel shading detail (None: only for the procedural or mesh model), ``detail`` > 0
    adds that many units of high-pass brightness;
    ``cache_dir``, ``face_models``: where the model is kept, what it is built from (``prior_model``).
    """
    if mode not in photo_depth.MODES:
        raise ValueError(f"mode must be one of {', '.join(photo_depth.MODES)}, got {mode!r}")
    if not np.isfinite(strength) or strength < 0:
        raise ValueError(f"depth strength must be a finite number >= 0 mm, got {strength}")
    mask = face_mask(geometry.margin)
    if mode == "prior":
        depth = _prior_depth(crop_rgb, mask, geometry, prior_mesh, fit_shape, refine, detail, cache_dir, face_models)
        depth = strength * photo_depth.relief(depth, mask)
    else:
        lum = photo_depth.luminance(crop_rgb)
        if normalize:
            lum = photo_depth.normalise_brightness(lum, mask)
        if mode == "brightness":
            depth = photo_depth.brightness_depth(lum, strength)
        else:
            depth = photo_depth.smoothed_depth(lum, strength, geometry.mm_per_pixel)
    return np.where(mask, depth, np.float32(np.nan)).astype(np.float32, copy=False)


def _prior_depth(crop_rgb, mask, geometry, prior_mesh, fit_shape, refine, detail, cache_dir, face_models):
    model = prior_model(geometry.margin, prior_mesh, cache_dir, face_models)
    shading = np.ascontiguousarray(crop_rgb[:, :, 0])  # red: skin's most even channel
    skin = mask & photo_prior.skin_pixels(crop_rgb)
    if refine is None:  # measured on the development renders: the refinement helps the procedural model only
        refine = not face_models
    if fit_shape:
        depth = photo_prior.fit_prior(model, shading, skin).depth
    else:
        depth = photo_prior.model_mean(model, mask.shape)
    if refine:
        depth = photo_prior.refine_shading(depth, shading, mask, geometry.mm_per_pixel, usable=skin)
    if detail:
        depth = depth + detail * photo_depth.DETAIL_MM * photo_depth.high_pass(
            photo_depth.luminance(crop_rgb), mask, photo_depth.DETAIL_SIGMA_MM / geometry.mm_per_pixel)
    return depth


def transform_points(pixel_index: np.ndarray, depth: np.ndarray, mm_per_pixel: float, scale: float = 1.0,
                     rotation=(0.0, 0.0, 0.0)) -> np.ndarray:
    """(N, 3) mm points of crop pixels: x right, y up, z = depth; times ``scale``, then rotated
    by ``rotation`` = (x, y, z) degrees (Blender's XYZ Euler order) about the crop centre."""
    if not np.isfinite(scale) or scale <= 0:
        raise ValueError(f"scale must be a finite number > 0, got {scale}")
    rot = np.asarray(rotation, dtype=np.float64)
    if rot.shape != (3,) or not np.isfinite(rot).all():
        raise ValueError(f"rotation must be three finite angles in degrees, got {rotation}")
    i, j = np.divmod(pixel_index, CROP_WIDTH)
    pts = np.empty((len(pixel_index), 3))
    pts[:, 0] = (j - (CROP_WIDTH - 1) / 2) * mm_per_pixel
    pts[:, 1] = ((CROP_HEIGHT - 1) / 2 - i) * mm_per_pixel
    pts[:, 2] = depth.ravel()[pixel_index]
    pts *= scale
    if rot.any():
        pts = pts @ euler_xyz(*rot).T
    return pts


@dataclass(frozen=True)
class FoundFace:
    """A face the detectors found: its frontal box, its eyes, and the box the crop uses (source pixels).

    ``eyes``: (2, 2) eye centres (image-left eye first) or None; ``box``: the face box made from
    the eyes when both were found (``box_from_eyes``), else the detector's; ``profile``: no eye
    pair and OpenCV's profile cascade fires on it, so the face is turned too far for a frontal fit.
    """

    detected_box: tuple[float, float, float, float]
    eyes: np.ndarray | None
    box: tuple[float, float, float, float]
    profile: bool


EYE_SIZE_TOLERANCE = 0.1  # eye-made box width vs the detector's: beyond 10 % the detector's width is kept


def box_from_eyes(eyes, detected_width: float | None = None) -> np.ndarray:
    """The face box (x, y, w, h) in which the model face's eyes fall on the two eye centres:
    ``EYE_DISTANCE_MM`` apart in a box ``FACE_BOX_MM`` wide, ``EYES_ABOVE_NOSE_MM`` above the nose.

    Eye spacing varies between people by about 10 %: when it gives a width more than
    ``EYE_SIZE_TOLERANCE`` from the detector's ``detected_width``, that width is used (the eyes
    still place the box).
    """
    (lx, ly), (rx, ry) = np.asarray(eyes, float)
    width = np.hypot(rx - lx, ry - ly) * FACE_BOX_MM / EYE_DISTANCE_MM
    if detected_width is not None and abs(width / detected_width - 1.0) > EYE_SIZE_TOLERANCE:
        width = float(detected_width)
    down = NOSE_IN_BOX[1] - EYES_ABOVE_NOSE_MM / FACE_BOX_MM
    return np.array([(lx + rx) / 2 - NOSE_IN_BOX[0] * width, (ly + ry) / 2 - down * width, width, width])


def find_faces(photo: Photo) -> list[FoundFace]:
    """The faces in a photo, largest first, with their eyes; :class:`NoFaceFound` when there is none.

    A detection (``face_detect.face_groups``) counts as a face when two of the three frontal
    cascades agree on it and the eye cascades find its eyes, or all three agree (a squint or
    shadowed eyes), or two agree and the profile cascade fires (kept, so that choosing it gives
    the reason it is refused). Text, clothing and a bare shoulder fool two cascades at most and
    show no eyes. When nothing passes, the largest detection with eyes, else the largest, stands
    alone (a photo with one face keeps giving a cloud).
    """
    grey = photo.grey8()
    boxes, votes = face_detect.face_groups(grey)
    found = []
    for box, n in zip(boxes, votes):
        eyes = face_detect.eye_pair(grey, box)
        profile = eyes is None and n >= 2 and face_detect.looks_like_profile(grey, box)
        detected = box / photo.scale
        eyes = None if eyes is None else eyes / photo.scale
        chosen = detected if eyes is None else box_from_eyes(eyes, detected[2])
        face = FoundFace(detected_box=tuple(map(float, detected)), eyes=eyes, box=tuple(map(float, chosen)),
                         profile=bool(profile))
        found.append((face, n >= 2 and (eyes is not None or n == 3 or profile)))
    kept = [f for f, ok in found if ok]
    if kept:
        return kept
    with_eyes = [f for f, _ in found if f.eyes is not None]
    return [(with_eyes or [found[0][0]])[0]]


def choose_face(faces: list[FoundFace], index: int = 0) -> FoundFace:
    """Face ``index`` (0: the largest); :class:`NotAFace` for an index out of range or a face
    turned to profile (its depth would be a frontal face's, wrongly)."""
    if isinstance(index, bool) or int(index) != index or not 0 <= index < len(faces):
        raise NotAFace(f"face index {index!r} out of range: {len(faces)} face(s) found (0 = the largest)")
    face = faces[int(index)]
    if face.profile:
        x, y, w, h = (round(c) for c in face.detected_box)
        raise NotAFace(f"face {index} (box x {x}, y {y}, {w} x {h} px) is turned to profile: only one eye is "
                       "visible and the profile detector fires, so a frontal depth fit would be wrong; "
                       "use a photo where both eyes show")
    return face


def photo_to_points(source, *, mode: str = "prior", cell_size: int = 1, scale: float = 1.0,
                    rotation=(0.0, 0.0, 0.0), strength: float = DEFAULT_STRENGTH, normalize: bool = False,
                    margin: float = DEFAULT_MARGIN, face_box=None, prior_mesh=None, fit_shape: bool = True,
                    refine: bool | None = None, detail: float = 0.0, cache_dir=None, face_index: int = 0,
                    face_models=()) -> PhotoCloud:
    """The whole pipeline on a path, an array (RGB / RGBA / grey) or a loaded :class:`Photo`.

    ``face_box`` = (x, y, w, h) in source pixels skips detection; otherwise face ``face_index``
    of ``find_faces`` (0: the largest) is used. Raises ValueError for bad input, :class:`NoFaceFound`
    (a ``core.errors.NotAFace``, a ValueError) when no face is detected and ``NotAFace`` for a
    face turned to profile.
    """
    photo = source if isinstance(source, Photo) else load_photo(source)
    if face_box is None:
        box = np.asarray(choose_face(find_faces(photo), face_index).box)
    else:
        box = np.asarray(face_box, dtype=np.float64)
    geometry = crop_geometry(box, margin)
    return cloud_from_crop(crop_image(photo, geometry), geometry, mode=mode, cell_size=cell_size, scale=scale,
                           rotation=rotation, strength=strength, normalize=normalize, prior_mesh=prior_mesh,
                           fit_shape=fit_shape, refine=refine, detail=detail, cache_dir=cache_dir,
                           face_models=face_models)


def cloud_from_crop(crop_rgb: np.ndarray, geometry: CropGeometry, *, mode: str = "prior", cell_size: int = 1,
                    scale: float = 1.0, rotation=(0.0, 0.0, 0.0), strength: float = DEFAULT_STRENGTH,
                    normalize: bool = False, prior_mesh=None, fit_shape: bool = True, refine: bool | None = None,
                    detail: float = 0.0, cache_dir=None, face_models=()) -> PhotoCloud:
    """Everything after detection and cropping: depth, shuffled subset, points and colours."""
    depth = depth_map(crop_rgb, geometry, mode, strength, normalize, prior_mesh, fit_shape, refine, detail,
                      cache_dir, face_models)
    if isinstance(cell_size, bool) or int(cell_size) != cell_size or cell_size < 1:
        raise ValueError(f"cell size must be an integer >= 1, got {cell_size!r}")
    mask = face_mask(geometry.margin)
    index = _face_pixels(int(cell_size), geometry.margin)
    return PhotoCloud(
        points=transform_points(index, depth, geometry.mm_per_pixel, scale, rotation),
        colors=crop_rgb.reshape(-1, 3)[index],
        pixel_index=index,
        depth=depth,
        face_mask=mask,
        crop_rgb=crop_rgb,
        crop_box=geometry.crop_box,
        face_box=geometry.face_box,
        mm_per_pixel=geometry.mm_per_pixel,
        mode=mode,
    )


def grid_mesh(cloud: PhotoCloud, cell_size: int = 1, scale: float = 1.0, rotation=(0.0, 0.0, 0.0)):
    """A triangulated grid over the face: every ``cell_size``-th crop pixel in both directions
    (the mesh alternative to the shuffled point subset). Returns (vertices (N, 3) mm, faces (M, 3),
    colours (N, 3)); a cell gives two triangles when its four corners are all on the face."""
    if isinstance(cell_size, bool) or int(cell_size) != cell_size or cell_size < 1:
        raise ValueError(f"cell size must be an integer >= 1, got {cell_size!r}")
    step = int(cell_size)
    rows, cols = np.arange(0, CROP_HEIGHT, step), np.arange(0, CROP_WIDTH, step)
    pixel = rows[:, None] * CROP_WIDTH + cols[None, :]
    on_face = cloud.face_mask.ravel()[pixel]
    index = np.full(pixel.shape, -1, dtype=np.int64)
    index[on_face] = np.arange(int(on_face.sum()))
    a, b, c, d = index[:-1, :-1], index[:-1, 1:], index[1:, :-1], index[1:, 1:]
    full = (a >= 0) & (b >= 0) & (c >= 0) & (d >= 0)
    a, b, c, d = a[full], b[full], c[full], d[full]
    # rows grow downward and x to the right: (a, c, d) and (a, d, b) face +z (toward the viewer)
    faces = np.concatenate([np.c_[a, c, d], np.c_[a, d, b]])
    kept = pixel[on_face]
    vertices = transform_points(kept, cloud.depth, cloud.mm_per_pixel, scale, rotation)
    return vertices, faces, cloud.crop_rgb.reshape(-1, 3)[kept]
