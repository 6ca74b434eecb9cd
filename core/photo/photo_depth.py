"""Depth from one face photo, on the 320 x 400 crop: the thesis's brightness formula and a prior.

Three modes, all returning depth in mm on the crop grid (row 0 at the top):
- ``brightness`` — the thesis: depth = strength * brightness (0..1), bright pixels come forward.
  On a rendered face its correlation with the true depth is weak: brightness follows albedo and
  the light direction, not depth.
- ``smoothed`` — the same after an edge-preserving (bilateral) blur, which removes pore-scale
  noise but keeps the brows and lips as steps.
- ``prior`` — a face shape placed by the detected face box and fitted to the photo's shading
  (``photo_prior``); the prior carries the large-scale relief that brightness alone cannot give.
  Optionally plus the high-pass part of the brightness as detail (``high_pass``); measured on
  rendered faces it lowers the accuracy, so its default weight is 0.

The thesis names its formula only as "a simple brightness depth formula"; depth proportional to
brightness is the reading used here.
"""

from __future__ import annotations

import numpy as np

MODES = ("brightness", "smoothed", "prior")
DETAIL_SIGMA_MM = 4.0  # scale of the high-pass detail (Gaussian sigma)
DETAIL_MM = 3.0  # depth of one standard deviation of high-pass detail at weight 1


def luminance(rgb: np.ndarray) -> np.ndarray:
    """(H, W) float32 luminance (Rec. 601 weights) of an (H, W, 3) float RGB image in [0, 1]."""
    import cv2

    return cv2.cvtColor(np.ascontiguousarray(rgb, dtype=np.float32), cv2.COLOR_RGB2GRAY)


def normalise_brightness(lum: np.ndarray, mask: np.ndarray, low: float = 2.0, high: float = 98.0) -> np.ndarray:
    """Stretch the ``low``..``high`` percentiles of the brightness inside ``mask`` to 0..1 (clipped).

    Makes the brightness modes independent of exposure: a photo 30 % darker gives the same depth.
    """
    values = lum[mask]
    if values.size == 0:
        return lum
    lo, hi = np.percentile(values, [low, high])
    if hi - lo < 1e-6:
        return np.zeros_like(lum)
    return np.clip((lum - lo) / (hi - lo), 0.0, 1.0)


def brightness_depth(lum: np.ndarray, strength: float) -> np.ndarray:
    """The thesis formula: depth (mm) = strength * brightness."""
    return strength * lum


def smoothed_depth(lum: np.ndarray, strength: float, mm_per_pixel: float) -> np.ndarray:
    """Brightness depth after a bilateral filter (3 mm spatial sigma, 0.1 brightness sigma)."""
    import cv2

    sigma_px = max(1.0, 3.0 / mm_per_pixel)
    smooth = cv2.bilateralFilter(np.ascontiguousarray(lum, dtype=np.float32), d=int(2 * round(sigma_px) + 1),
                                 sigmaColor=0.1, sigmaSpace=sigma_px)
    return strength * smooth


def high_pass(lum: np.ndarray, mask: np.ndarray, sigma_px: float) -> np.ndarray:
    """Brightness minus its Gaussian blur, the blur taken inside ``mask`` only (normalised
    convolution), divided by the spread inside the mask: unit-free detail, 0 on average."""
    import cv2

    m = mask.astype(np.float32)
    num = cv2.GaussianBlur(lum * m, (0, 0), sigma_px)
    den = cv2.GaussianBlur(m, (0, 0), sigma_px)
    detail = np.where(den > 1e-3, lum - num / np.maximum(den, 1e-3), 0.0).astype(np.float32)
    spread = float(detail[mask].std()) if mask.any() else 0.0
    return detail / spread if spread > 1e-6 else detail * 0.0


def rasterise_prior(vertices: np.ndarray, faces: np.ndarray, shape: tuple[int, int], nose_px: tuple[float, float],
                    mm_per_pixel: float) -> np.ndarray:
    """Depth (mm, NaN where the mesh does not reach) of a canonical-frame mesh on the crop grid.

    The mesh's nose tip (its highest-z vertex) lands on crop pixel ``nose_px`` = (column, row);
    x grows to the right of the image and y upward, so a mesh in the canonical frame (+y to the
    forehead, +z toward the camera) appears as a front view.
    """
    from ..geometry.depth_image import DepthGrid, depth_image
    from ..geometry.mesh import validate_mesh

    v, f = validate_mesh(vertices, faces, "prior mesh")
    tip = v[np.argmax(v[:, 2])]
    h, w = shape
    s = mm_per_pixel
    # crop pixel (row i, column j) centre -> x = (j - nose_col) * s, y = (nose_row - i) * s
    grid = DepthGrid(x_min=(0 - nose_px[0]) * s, x_max=(w - 1 - nose_px[0]) * s,
                     y_min=(nose_px[1] - (h - 1)) * s, y_max=nose_px[1] * s, spacing=s)
    img = depth_image(v - [tip[0], tip[1], 0.0], f, grid)[::-1]
    if img.shape != (h, w):  # DepthGrid counts cells with a tolerance; pad or cut to the crop
        out = np.full((h, w), np.nan)
        hh, ww = min(h, img.shape[0]), min(w, img.shape[1])
        out[:hh, :ww] = img[:hh, :ww]
        img = out
    return img


def relief(depth: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """``depth`` rescaled to 0 at its lowest and 1 at its highest point inside ``mask``."""
    inside = depth[mask]
    lo, hi = float(inside.min()), float(inside.max())
    if not np.isfinite([lo, hi]).all() or hi - lo < 1e-9:
        raise ValueError("the depth is flat (or undefined) over the face region")
    return ((depth - lo) / (hi - lo)).astype(np.float32)
