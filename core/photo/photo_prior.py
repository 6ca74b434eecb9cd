"""A face-shape prior for one photo, fitted to the photo's shading.

The prior is a small linear depth model of the 320 x 400 crop (kept on a grid of one cell per
4 x 4 pixels and upsampled), ``depth = sum_k c_k * mode_k``: mode 0 is a mean face (its coefficient scales the depth), then
shape modes with known spread, then four placement modes (shift and stretch along x and y, the
first-order change of the mean face when it moves). The default model is built from
the procedural faces of ``core.face.synthetic``: one mode per identity parameter and the three
expressions. A user's mesh gives a model with the placement modes only.

Fitting (``fit_prior``) is Lambertian shape from shading with the model as its unknowns: the
photo's brightness is ``a + rho * (n . l)``; given the current depth, ``(a, rho * l)`` is a linear
least-squares fit, then one Gauss-Newton step on the coefficients with a Gaussian prior on each
(the model's spread), repeated. Pixels that do not fit (brows, eyes, lips, hair, highlights,
cast shadows) lose weight by a Cauchy rule on the residual, so albedo changes do not bend the
shape. When the fitted light comes from behind the face plane, the brightness is not shading
(flat light, strong make-up, hair) and the prior is kept unfitted. ``refine_shading`` then lets
every pixel move a little from the fitted shape under a smoothness penalty, to add detail the
model cannot express: per-pixel gradient corrections from the shading, integrated into a surface
by a DCT-diagonal Poisson-type solve, a few times over (no sparse factorisation, so no scipy).

The red channel is the brightness used: skin reflects red most evenly, so lips and blood-flow
blotches stand out least there.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from ..errors import NoOverlap

# The model, the shading fit and the refinement share one grid, a cell per 4 x 4 crop pixels
# (100 x 80): measured on the rendered faces, modes kept at 2 x 2 and refinement on 2 x 2 cells
# are no more accurate, and the model takes 0.6 MB instead of 5.
GRID_STEP = 4
EXTRAPOLATION_SLOPE = 1.5  # beyond the mesh, depth keeps falling by 1.5 mm per mm (the face turns away)


@dataclass(frozen=True)
class PriorModel:
    """Depth modes (K, h, w) float32 in mm on the coarse grid (``GRID_STEP``), with the spread of
    each coefficient."""

    modes: np.ndarray
    spread: np.ndarray  # (K,), coefficient standard deviations; mode 0 has coefficient 1 a priori
    names: tuple[str, ...]
    mm_per_pixel: float  # of the crop grid (full resolution)


@dataclass(frozen=True)
class ShadingFit:
    """A fitted depth (mm, crop grid), the light ``rho * l`` and ambient term, and the coefficients."""

    depth: np.ndarray
    light: np.ndarray
    ambient: float
    coefficients: np.ndarray


def extrapolated(depth: np.ndarray, mm_per_pixel: float, slope: float = EXTRAPOLATION_SLOPE) -> np.ndarray:
    """NaN cells get the nearest covered cell's depth minus ``slope`` times the distance (mm)."""
    from scipy import ndimage

    holes = np.isnan(depth)
    if holes.all():
        raise NoOverlap("the prior mesh does not reach the crop (is it in the canonical frame, in mm?)")
    if not holes.any():
        return depth
    dist, (ri, ci) = ndimage.distance_transform_edt(holes, return_indices=True)
    return depth[ri, ci] - slope * mm_per_pixel * dist


def _placement_modes(mean: np.ndarray, nose_px: tuple[float, float]) -> list[np.ndarray]:
    """First-order change of ``mean`` (full-res grid) under a 1-pixel shift and a 1 % stretch about the nose."""
    gy, gx = np.gradient(mean)
    rows, cols = np.mgrid[: mean.shape[0], : mean.shape[1]]
    return [-gx, -gy, -0.01 * (cols - nose_px[0]) * gx, -0.01 * (rows - nose_px[1]) * gy]


def model_from_meshes(mean_mesh, variations, spreads, names, shape, nose_px, mm_per_pixel) -> PriorModel:
    """A model from a mean mesh and variation meshes (same frame; each mode = variation - mean).

    The mean's own coefficient (1 a priori, spread 0.3) scales the depth; placement spreads:
    8 pixels of shift, 8 % of stretch.
    """
    from .photo_depth import rasterise_prior

    def depth_of(mesh):
        return extrapolated(rasterise_prior(mesh[0], mesh[1], shape, nose_px, mm_per_pixel), mm_per_pixel)

    mean = depth_of(mean_mesh)
    coarse_mean = _coarse(mean, GRID_STEP)  # each mode goes to the coarse grid as soon as it exists
    modes = [_coarse(depth_of(m), GRID_STEP) - coarse_mean for m in variations]
    return _assembled(mean, modes, spreads, names, nose_px, mm_per_pixel)


def _assembled(mean, modes, spreads, names, nose_px, mm_per_pixel) -> PriorModel:
    """The model of a full-grid ``mean`` and coarse ``modes``: mean first (coefficient 1 a priori,
    spread 0.3, so it scales the depth), placement modes last (8 pixels of shift, 8 % of stretch)."""
    stack = np.stack([_coarse(mean, GRID_STEP)] + list(modes) + [_coarse(m, GRID_STEP)
                                                                  for m in _placement_modes(mean, nose_px)])
    stack = stack.astype(np.float32, copy=False)
    stack.flags.writeable = False
    spread = [0.3] + list(spreads) + [8.0, 8.0, 8.0, 8.0]
    labels = ("mean",) + tuple(names) + ("shift_x", "shift_y", "stretch_x", "stretch_y")
    return PriorModel(modes=stack, spread=np.asarray(spread, float), names=labels, mm_per_pixel=mm_per_pixel)


# the modules whose code builds the default model, found by module name (not by file name beside this one)
_MODEL_SOURCES = ("..face.synthetic", ".photo_prior", ".photo_depth", "..geometry.depth_image", ".face_models")


@lru_cache(maxsize=4)
def procedural_model(shape: tuple[int, int], nose_px: tuple[float, float], mm_per_pixel: float,
                     cache_dir=None) -> PriorModel:
    """The default model: the average procedural face, one mode per identity parameter (that
    parameter raised by its spread among random identities) and smile, surprise, sad at 0.5.

    Building it takes about 1.5 s, 35 MB of transient memory and scipy; with a ``cache_dir`` (the
    add-on passes the extension's user folder, the scripts a home cache folder),
    the model (0.6 MB) is saved there once, named by a hash of the code that builds it, and
    later runs load it with numpy alone. A cache folder that is missing is created; one that
    cannot be read or written, or a damaged file in it, only means building in memory again.
    """
    path = _cache_path(shape, nose_px, mm_per_pixel, cache_dir)
    model = None if path is None else _load_model(path, shape)
    if model is None:
        model = _build_procedural_model(shape, nose_px, mm_per_pixel)
        if path is not None:
            _save_model(path, model)
    return model


def _cache_path(shape, nose_px, mm_per_pixel, cache_dir, extra=()):
    """The cache files' common path without suffix (``.npy``: the modes, ``.json``: names,
    spreads, scale), named by a hash of the grid, of the code that builds the model and of
    ``extra`` (strings: the face-model files' digests); None without a ``cache_dir``. Plain
    ``.npy`` rather than ``.npz``: loading needs no zipfile import (1 MB and 10 ms in a fresh process)."""
    import hashlib
    from pathlib import Path

    if cache_dir is None:
        return None
    digest = hashlib.sha1(repr((shape, nose_px, mm_per_pixel, GRID_STEP, tuple(extra))).encode())
    try:
        for path in _model_source_files():
            digest.update(path.read_bytes())
    except OSError:  # sources not readable as files (a zipped install): no safe cache key
        return None
    return Path(cache_dir) / f"photo_prior_{digest.hexdigest()[:16]}"


def _model_source_files():
    """The files of ``_MODEL_SOURCES``, located without importing them (loading a cached model needs
    numpy alone); OSError when one is not a plain file."""
    import importlib.util
    from pathlib import Path

    files = []
    for name in _MODEL_SOURCES:
        spec = importlib.util.find_spec(name, __package__)
        if spec is None or not spec.has_location or not spec.origin:
            raise OSError(f"no source file for {name}")
        files.append(Path(spec.origin))
    return files


def _load_model(path, shape) -> PriorModel | None:
    """The cached model, or None when a file is absent, unreadable, damaged or of another grid."""
    import json

    try:
        meta = json.loads(path.with_suffix(".json").read_text(encoding="utf-8"))
        with open(path.with_suffix(".npy"), "rb") as fh:
            modes = np.lib.format.read_array(fh, allow_pickle=False)
        model = PriorModel(modes=modes.astype(np.float32, copy=False), spread=np.asarray(meta["spread"], float),
                           names=tuple(str(n) for n in meta["names"]), mm_per_pixel=float(meta["mm_per_pixel"]))
    except (OSError, ValueError, KeyError, TypeError):
        return None
    grid = (shape[0] // GRID_STEP, shape[1] // GRID_STEP)
    if model.modes.ndim != 3 or model.modes.shape[1:] != grid or model.spread.shape != (len(model.modes),) \
            or len(model.names) != len(model.modes):
        return None
    model.modes.flags.writeable = False
    return model


def _save_model(path, model: PriorModel) -> None:
    """Write each file next to its final name and move it there (readers never see half a file);
    any OSError (read-only or missing parent, disk full) leaves no file behind and is not raised."""
    import json
    import os

    meta = json.dumps({"names": list(model.names), "spread": model.spread.tolist(), "mm_per_pixel": model.mm_per_pixel})
    tmp = {suffix: path.with_name(f"{path.name}.{os.getpid()}.tmp{suffix}") for suffix in (".npy", ".json")}
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp[".npy"], "wb") as fh:
            np.lib.format.write_array(fh, np.ascontiguousarray(model.modes), allow_pickle=False)
        tmp[".json"].write_text(meta, encoding="utf-8")
        for suffix, name in tmp.items():
            os.replace(name, path.with_suffix(suffix))
    except OSError:
        for name in tmp.values():
            try:
                name.unlink(missing_ok=True)
            except OSError:
                pass


def _build_procedural_model(shape, nose_px, mm_per_pixel) -> PriorModel:
    import dataclasses

    from ..face.synthetic import FaceExpression, FaceIdentity, random_identity, synthetic_face

    n_vertices = 3000
    base = FaceIdentity()
    samples = [random_identity(np.random.default_rng(seed)) for seed in range(200)]
    variations, names = [], []
    for f in dataclasses.fields(FaceIdentity):
        sd = float(np.std([getattr(x, f.name) for x in samples]))
        if sd <= 0:
            continue
        try:
            face = synthetic_face(dataclasses.replace(base, **{f.name: getattr(base, f.name) + sd}), n_vertices=n_vertices)
        except ValueError:  # a parameter whose +1 SD leaves the generator's limits
            continue
        variations.append((face.vertices, face.faces))
        names.append(f.name)
    for e in ("smile", "surprise", "sad"):
        face = synthetic_face(expression=FaceExpression(**{e: 0.5}), n_vertices=n_vertices)
        variations.append((face.vertices, face.faces))
        names.append(e)
    mean = synthetic_face(n_vertices=n_vertices)
    return model_from_meshes((mean.vertices, mean.faces), variations, [1.0] * len(variations), names, shape,
                             nose_px, mm_per_pixel)


EXPRESSION_SPREAD = 0.5  # prior spread of an expression shape's weight (1 = full activation)


@lru_cache(maxsize=4)
def face_model_prior(paths: tuple[str, ...], shape: tuple[int, int], nose_px: tuple[float, float],
                     mm_per_pixel: float, cache_dir=None) -> PriorModel:
    """A model from statistical face models (ICT, Surrey ``.npz`` files, see ``face_models``).

    Mode 0 is the average of the models' mean depths; then each model's mean minus that average
    (spread 1), each model's first identity modes (its mean plus one unit of the mode, minus its
    mean: spread 1) and expression shapes (spread ``EXPRESSION_SPREAD``), then the placement
    modes. Built in about 2 s (scipy); cached in ``cache_dir`` like ``procedural_model``, named
    by the files' digests too.
    """
    from . import face_models

    digests = [face_models.file_digest(p) for p in paths]
    path = _cache_path(shape, nose_px, mm_per_pixel, cache_dir, extra=digests)
    model = None if path is None else _load_model(path, shape)
    if model is None:
        model = _build_face_model_prior([face_models.load_shape_model(p) for p in paths], shape, nose_px,
                                        mm_per_pixel)
        if path is not None:
            _save_model(path, model)
    return model


def _build_face_model_prior(models, shape, nose_px, mm_per_pixel) -> PriorModel:
    from .photo_depth import rasterise_prior

    def depth_of(vertices, triangles):
        return extrapolated(rasterise_prior(vertices, triangles, shape, nose_px, mm_per_pixel), mm_per_pixel)

    means, modes, spread, labels = [], [], [], []
    for m in models:
        mean = depth_of(m.mean, m.triangles)
        means.append(mean)
        coarse = _coarse(mean, GRID_STEP)
        for k, delta in enumerate(m.identity):
            modes.append(_coarse(depth_of(m.mean + delta, m.triangles), GRID_STEP) - coarse)
            spread.append(1.0)
            labels.append(f"{m.name}_identity{k}")
        for name, delta in zip(m.expression_names, m.expressions):
            modes.append(_coarse(depth_of(m.mean + delta, m.triangles), GRID_STEP) - coarse)
            spread.append(EXPRESSION_SPREAD)
            labels.append(f"{m.name}_{name}")
    average = np.mean(means, axis=0)
    coarse_average = _coarse(average, GRID_STEP)
    if len(models) > 1:
        for m, mean in zip(models, means):
            modes.append(_coarse(mean, GRID_STEP) - coarse_average)
            spread.append(1.0)
            labels.append(f"{m.name}_mean")
    return _assembled(average, modes, spread, labels, nose_px, mm_per_pixel)


def mesh_model(vertices, faces, shape, nose_px, mm_per_pixel) -> PriorModel:
    """A model of one given mesh (canonical frame, mm): the mesh plus placement and depth scale."""
    return model_from_meshes((vertices, faces), [], [], [], shape, nose_px, mm_per_pixel)


def _coarse(a: np.ndarray, step: int) -> np.ndarray:
    import cv2

    h, w = a.shape[-2:]
    return cv2.resize(np.ascontiguousarray(a, dtype=np.float32), (w // step, h // step), interpolation=cv2.INTER_AREA)


def _mode_slopes(modes: np.ndarray, cells: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference dz/dx and dz/dy (y up) of every mode at interior grid ``cells`` (flat
    indices), (K, cells) float64: computed per photo for the few cells used, not stored."""
    k, _, w = modes.shape
    flat = modes.reshape(k, -1)
    half = 0.5 / spacing
    gx = (flat[:, cells + 1] - flat[:, cells - 1]).astype(np.float64) * half
    gy = (flat[:, cells - w] - flat[:, cells + w]).astype(np.float64) * half
    return gx, gy


def _shading(p, q, light, ambient):
    n = np.sqrt(1.0 + p * p + q * q)
    dot = -p * light[0] - q * light[1] + light[2]
    return ambient + dot / n, n, dot


def _fit_light(p, q, intensity, weight):
    """Weighted least-squares (rho * l, a) of ``intensity ~ a + rho * (n . l)`` (normal equations:
    four unknowns, so the 4 x 4 system is cheaper and as exact as a QR of the pixels)."""
    inv_n = 1.0 / np.sqrt(1.0 + p * p + q * q)
    a = np.stack([-p * inv_n, -q * inv_n, inv_n, np.ones_like(p)])
    aw = a * (weight * weight)
    normal = aw @ a.T
    normal[np.diag_indices(4)] += 1e-12 * np.trace(normal) + 1e-300
    coef = np.linalg.solve(normal, aw @ intensity)
    return coef[:3], float(coef[3])


def skin_pixels(rgb: np.ndarray) -> np.ndarray:
    """(H, W) bool: pixels whose chromaticity is skin-like (reddish, neither grey nor saturated).

    A broad box in normalised r-g chromaticity, and at least 45 % of the median brightness of
    such pixels: it drops grey or coloured backgrounds, hair, brows, eyes and teeth. The
    chromaticity bounds are compared as ``R > 0.36 * (R + G + B)`` etc.: no division, float32.
    A greyscale photo (99 % of its pixels within 1 % of grey) has no chromaticity to go by: there
    the brightness bounds alone decide.
    """
    import cv2

    red, green, blue = cv2.split(np.ascontiguousarray(rgb, dtype=np.float32))
    total = red + green + blue
    total += np.float32(1e-6)
    spread = np.abs(red - green) + np.abs(green - blue)
    if np.mean(spread <= 0.01 * np.float32(total.max())) > 0.99:  # greyscale
        skin = total > 0.15
    else:
        skin = (red > 0.36 * total) & (red < 0.60 * total) & (green > 0.26 * total) & (green < 0.37 * total)
        skin &= total > 0.15
    if skin.any():  # brows, beard stubble and dark make-up have skin-like chroma but far less light
        skin &= total > 0.45 * np.median(total[skin])
    return skin


def _lit_from_the_front(light) -> bool:
    """A usable fit has its light on the camera's side (more than ~6 degrees above the face plane)."""
    return bool(light[2] > 0.1 * np.linalg.norm(light))


def _cauchy_weights(residual, valid=None, width: float = 2.0):
    """Cauchy weights of residuals (scale: their median absolute value); 0 where not ``valid``."""
    sigma = 1.4826 * np.median(np.abs(residual if valid is None else residual[valid])) + 1e-6
    weight = 1.0 / (1.0 + (residual / (width * sigma)) ** 2)
    return (weight if valid is None else np.where(valid, weight, 0.0)), sigma


FIT_ITERATIONS = 6  # Gauss-Newton steps; measured on the rendered faces, 10 or 15 are no better


def fit_prior(model: PriorModel, intensity: np.ndarray, mask: np.ndarray, iterations: int = FIT_ITERATIONS,
              regularisation: float = 3.0) -> ShadingFit:
    """Fit the model's coefficients to a crop's brightness (H, W) in [0, 1] at the ``mask`` pixels."""
    k = len(model.modes)
    intensity_c = _coarse(intensity, GRID_STEP)
    valid = (_coarse(mask.astype(np.float32), GRID_STEP) > 0.99) & (intensity_c > 0.05) & (intensity_c < 0.99)
    valid[[0, -1]] = valid[:, [0, -1]] = False  # slopes need both neighbours
    cells = np.flatnonzero(valid)
    if len(cells) < 4 * k:
        raise ValueError("too few usable face pixels to fit the prior (photo too dark or too bright)")
    ic = intensity_c.ravel()[cells].astype(np.float64)
    wx, wy = _mode_slopes(model.modes, cells, model.mm_per_pixel * GRID_STEP)
    precision = regularisation / model.spread**2
    bound = 3.0 * model.spread
    c0 = np.zeros(k)
    c0[0] = 1.0
    c = c0.copy()
    weight = np.ones(len(ic))
    for _ in range(iterations):
        p, q = c @ wx, c @ wy
        light, ambient = _fit_light(p, q, ic, weight)
        if not _lit_from_the_front(light):
            c = c0  # the brightness does not behave like shading: keep the prior as it is
            break
        pred, n, dot = _shading(p, q, light, ambient)
        residual = ic - pred
        weight, sigma = _cauchy_weights(residual, dot > 0)  # attached shadow: only the ambient, no slope
        n3 = n * n * n
        jac = (-light[0] / n - dot * p / n3) * wx
        jac += (-light[1] / n - dot * q / n3) * wy
        jw = jac * (weight / sigma**2)
        hessian = jw @ jac.T
        hessian[np.diag_indices(k)] += precision
        gradient = jw @ residual - precision * (c - c0)
        c = c0 + np.clip(c + np.linalg.solve(hessian, gradient) - c0, -bound, bound)
    depth = (c.astype(np.float32) @ model.modes.reshape(k, -1)).reshape(model.modes.shape[1:])
    return ShadingFit(depth=_full(depth, mask.shape), light=light, ambient=ambient, coefficients=c)


def _full(a: np.ndarray, shape) -> np.ndarray:
    import cv2

    return cv2.resize(np.ascontiguousarray(a, dtype=np.float32), (shape[1], shape[0]), interpolation=cv2.INTER_LINEAR)


REFINE_ITERATIONS = 10  # more overfits: at 40 the worst rendered face drops from r 0.86 to 0.84
REFINE_COUPLING = 0.003  # weight of the gradient-matching term (also sets how far one iteration moves)
REFINE_SMOOTHNESS = 3e-4  # weight of the squared Laplacian of the change (mm) against the coupling
_BOX_PAD = 4  # grid cells of free border around the face for the integration


def _dct_size(n: int) -> int:
    """The smallest even size >= n whose DCT OpenCV computes fast (half of it a 2^a 3^b 5^c)."""
    import cv2

    return 2 * cv2.getOptimalDFTSize((n + 1) // 2)


@lru_cache(maxsize=8)
def _integration_grid(grid_shape: tuple[int, int], extent: tuple[int, int, int, int], spacing: float,
                      coupling: float, smoothness: float):
    """The integration box around a face (``extent`` = first and last grid row and column) and
    the DCT-domain inverse of ``coupling * (-Lap) / spacing^2 + smoothness * Lap^2`` on it
    (5-point Laplacian, reflecting borders; 0 for the constant, which the relief ignores).

    The box is the face plus ``_BOX_PAD`` cells, grown to a size OpenCV's DCT handles fast.
    """
    slices = []
    for (first, last), n in zip((extent[:2], extent[2:]), grid_shape):
        size = min(_dct_size(last - first + 1 + 2 * _BOX_PAD), n - n % 2)
        lo = min(max((first + last + 1 - size) // 2, 0), n - size)
        slices.append(slice(lo, lo + size))
    bh, bw = slices[0].stop - slices[0].start, slices[1].stop - slices[1].start
    lap = (2 * np.cos(np.pi * np.arange(bh) / bh) - 2)[:, None] + (2 * np.cos(np.pi * np.arange(bw) / bw) - 2)
    symbol = coupling * -lap / spacing**2 + smoothness * lap**2
    symbol[0, 0] = 1.0
    inverse = 1.0 / symbol
    inverse[0, 0] = 0.0
    inverse.flags.writeable = False
    return tuple(slices), inverse


def _central(z: np.ndarray, spacing: float) -> tuple[np.ndarray, np.ndarray]:
    """Central-difference dz/dx and dz/dy (y up) inside the grid, 0 on its border cells."""
    gx, gy = np.zeros_like(z), np.zeros_like(z)
    k = 0.5 / spacing
    np.subtract(z[:, 2:], z[:, :-2], out=gx[:, 1:-1])
    np.subtract(z[:-2], z[2:], out=gy[1:-1])
    gx *= k
    gy *= k
    return gx, gy


def _central_adjoint(gx: np.ndarray, gy: np.ndarray, spacing: float) -> np.ndarray:
    """The transpose of :func:`_central` applied to a gradient field (minus its divergence)."""
    out = np.zeros_like(gx)
    k = 0.5 / spacing
    ax, ay = gx[:, 1:-1] * k, gy[1:-1] * k
    out[:, 2:] += ax
    out[:, :-2] -= ax
    out[:-2] += ay
    out[2:] -= ay
    return out


def refine_shading(depth: np.ndarray, intensity: np.ndarray, mask: np.ndarray, mm_per_pixel: float,
                   usable: np.ndarray | None = None, iterations: int = REFINE_ITERATIONS,
                   coupling: float = REFINE_COUPLING, smoothness: float = REFINE_SMOOTHNESS) -> np.ndarray:
    """Per-pixel shape-from-shading correction of ``depth`` (mm) inside ``mask``, on the coarse grid.

    Each iteration relinearises the Lambertian shading at the current surface, refits the light
    and the Cauchy weights ``w``, corrects every usable pixel's gradient by the least change that
    explains its brightness residual ``r`` along the shading's gradient ``a`` (``t = w^2 r a /
    (coupling + w^2 |a|^2)``), and integrates the corrected gradient field ``g`` in one exact solve
    of ``(coupling * (-Lap) + smoothness * Lap^2) dz = -coupling * div g`` for the change ``dz``
    from ``depth`` (Lap: 5-point Laplacian with reflecting borders, which the DCT diagonalises).
    That is half-quadratic splitting of ``|w (I - shade(z))|^2 + coupling |grad z - g|^2 +
    smoothness |Lap (z - depth)|^2``, its integration step the Poisson solve of Frankot &
    Chellappa in the DCT form of Simchony, Chellappa & Shao (1990). Started from ``depth`` and
    stopped after a fixed number of iterations, before it fits noise. Only ``usable`` pixels
    (default: all of the mask) enter the shading term. numpy and OpenCV only, no factorisation:
    about 0.3 ms per iteration on the face's 72 x 60 cells.
    """
    import cv2

    step = GRID_STEP
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if len(rows) == 0:
        return depth
    grid_shape = (depth.shape[0] // step, depth.shape[1] // step)
    extent = (rows[0] // step, rows[-1] // step, cols[0] // step, cols[-1] // step)
    spacing = mm_per_pixel * step
    box, inverse = _integration_grid(grid_shape, tuple(int(e) for e in extent), float(spacing), float(coupling),
                                     float(smoothness))
    full = tuple(slice(s.start * step, s.stop * step) for s in box)
    z0 = _coarse(depth[full], step).astype(np.float64)
    shade_c = _coarse(intensity[full], step)
    trusted = _coarse((mask if usable is None else usable)[full].astype(np.float32), step) > 0.99
    use = trusted & (shade_c > 0.05) & (shade_c < 0.99)
    if use.sum() < 8:
        return depth
    shade_u = shade_c[use].astype(np.float64)
    p0, q0 = _central(z0, spacing)
    delta = np.zeros_like(z0)
    weight = np.ones(len(shade_u))
    for _ in range(iterations):
        p, q = _central(z0 + delta, spacing)
        pu, qu = p[use], q[use]
        light, ambient = _fit_light(pu, qu, shade_u, weight)
        if not _lit_from_the_front(light):
            break
        pred, n, dot = _shading(pu, qu, light, ambient)
        residual = shade_u - pred
        weight, _ = _cauchy_weights(residual, dot > 0)
        n3 = n * n * n
        d_p = -light[0] / n - dot * pu / n3
        d_q = -light[1] / n - dot * qu / n3
        w2 = weight * weight
        t = w2 * residual / (coupling + w2 * (d_p * d_p + d_q * d_q))
        p -= p0
        q -= q0
        p[use] += t * d_p
        q[use] += t * d_q
        delta = cv2.idct(cv2.dct(coupling * _central_adjoint(p, q, spacing)) * inverse)
    change = np.zeros(grid_shape, np.float32)
    change[box] = delta
    return depth + _full(change, depth.shape)


def model_mean(model: PriorModel, shape) -> np.ndarray:
    """The model's mean face (coefficients at their prior values) on the full crop grid."""
    return _full(model.modes[0], shape)
