"""Depth images of aligned faces: the surface seen along -z, sampled on a fixed x-y grid.

The triangles are rasterised (not just the vertices binned), so a cell gets the interpolated depth
of every triangle covering its centre and keeps the largest z (the surface nearest a viewer on
+z). Cells no triangle covers are holes; ``fill_holes`` gives them the depth of the nearest
covered cell so every face yields a vector over the same cells.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from .mesh import validate_mesh


@dataclass(frozen=True)
class DepthGrid:
    """A regular grid of cell centres on the x-y plane, in mm.

    Row ``i`` has ``y = y_min + i * spacing`` (rows ascend in y: flip vertically to display with
    the forehead up); column ``j`` has ``x = x_min + j * spacing``. The defaults cover the paper's
    crop ellipse (centre (0, 20), semi-axes 60 x 80 mm) at 2 mm.
    """

    x_min: float = -60.0
    x_max: float = 60.0
    y_min: float = -60.0
    y_max: float = 100.0
    spacing: float = 2.0

    def __post_init__(self):
        if not self.spacing > 0:
            raise ValueError(f"grid spacing must be > 0, got {self.spacing}")
        if not (self.x_max > self.x_min and self.y_max > self.y_min):
            raise ValueError("grid needs x_max > x_min and y_max > y_min")

    @property
    def shape(self) -> tuple[int, int]:
        return (
            int(np.floor((self.y_max - self.y_min) / self.spacing + 1e-9)) + 1,
            int(np.floor((self.x_max - self.x_min) / self.spacing + 1e-9)) + 1,
        )

    def centres(self) -> tuple[np.ndarray, np.ndarray]:
        """Cell-centre coordinate arrays ``(x (H, W), y (H, W))``."""
        h, w = self.shape
        return np.meshgrid(self.x_min + self.spacing * np.arange(w), self.y_min + self.spacing * np.arange(h))

    def ellipse_mask(self, centre=(0.0, 20.0), semi_axes=(60.0, 80.0)) -> np.ndarray:
        """(H, W) bool: cells inside the ellipse ((x-cx)/a)^2 + ((y-cy)/b)^2 <= 1."""
        x, y = self.centres()
        a, b = semi_axes
        return ((x - centre[0]) / a) ** 2 + ((y - centre[1]) / b) ** 2 <= 1.0


def depth_image(vertices, faces, grid: DepthGrid = DepthGrid()) -> np.ndarray:
    """(H, W) float64 image of the largest surface z at each cell centre; NaN where nothing projects.

    Vectorised scan conversion: every triangle is expanded to the grid cells of its x-y bounding
    box, barycentric coordinates decide which of those centres it covers, and ``np.maximum.at``
    keeps the front-most depth. Triangles seen edge-on (zero projected area) cover nothing.
    """
    v, f = validate_mesh(vertices, faces, "face")
    h, w = grid.shape
    gx = (v[:, 0] - grid.x_min) / grid.spacing  # vertex positions in cell units
    gy = (v[:, 1] - grid.y_min) / grid.spacing
    tx, ty, tz = gx[f], gy[f], v[f, 2]  # (M, 3) each
    j0 = np.clip(np.ceil(tx.min(axis=1)), 0, w).astype(np.int64)
    j1 = np.clip(np.floor(tx.max(axis=1)), -1, w - 1).astype(np.int64)
    i0 = np.clip(np.ceil(ty.min(axis=1)), 0, h).astype(np.int64)
    i1 = np.clip(np.floor(ty.max(axis=1)), -1, h - 1).astype(np.int64)
    bw = np.maximum(j1 - j0 + 1, 0)
    bh = np.maximum(i1 - i0 + 1, 0)
    det = (tx[:, 1] - tx[:, 0]) * (ty[:, 2] - ty[:, 0]) - (tx[:, 2] - tx[:, 0]) * (ty[:, 1] - ty[:, 0])
    counts = np.where(np.abs(det) > 1e-12, bw * bh, 0)
    image = np.full(h * w, -np.inf)
    total = int(counts.sum())
    if total:
        tri = np.repeat(np.arange(len(f)), counts)
        offset = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
        jj = j0[tri] + offset % bw[tri]
        ii = i0[tri] + offset // bw[tri]
        # barycentric coordinates of the cell centre (jj, ii) in triangle `tri`
        dx, dy = jj - tx[tri, 0], ii - ty[tri, 0]
        d = det[tri]
        b1 = (dx * (ty[tri, 2] - ty[tri, 0]) - dy * (tx[tri, 2] - tx[tri, 0])) / d
        b2 = (dy * (tx[tri, 1] - tx[tri, 0]) - dx * (ty[tri, 1] - ty[tri, 0])) / d
        b0 = 1.0 - b1 - b2
        eps = -1e-9
        inside = (b0 >= eps) & (b1 >= eps) & (b2 >= eps)
        z = b0 * tz[tri, 0] + b1 * tz[tri, 1] + b2 * tz[tri, 2]
        np.maximum.at(image, (ii * w + jj)[inside], z[inside])
    image[np.isneginf(image)] = np.nan
    return image.reshape(h, w)


def fill_holes(image: np.ndarray) -> np.ndarray:
    """Copy of ``image`` with every NaN cell set to the value of the nearest non-NaN cell."""
    img = np.asarray(image, dtype=np.float64)
    holes = np.isnan(img)
    if holes.all():
        raise ValueError("depth image is empty: no triangle projects onto the grid (is the face aligned?)")
    if not holes.any():
        return img.copy()
    _, (ri, ci) = ndimage.distance_transform_edt(holes, return_indices=True)
    return img[ri, ci]


def sample_depth(images: np.ndarray, grid: DepthGrid, points) -> np.ndarray:
    """Depth of each image (K, H, W) under each point's (x, y): (K, N), bilinear between the four
    surrounding cell centres; NaN where the point lies off the grid or next to a hole.

    ``points[:, 2] - sample_depth(...)`` is then each point's height above every surface along z:
    a point-to-surface distance that needs no search, accurate where the surface is not steep.
    """
    img = np.asarray(images)
    if img.ndim != 3 or img.shape[1:] != grid.shape:
        raise ValueError(f"images must have shape (K, {grid.shape[0]}, {grid.shape[1]}), got {img.shape}")
    p = np.asarray(points, dtype=np.float64)
    h, w = grid.shape
    u = (p[:, 0] - grid.x_min) / grid.spacing
    v = (p[:, 1] - grid.y_min) / grid.spacing
    off = (u < 0) | (v < 0) | (u > w - 1) | (v > h - 1)
    j = np.clip(np.floor(u), 0, w - 2).astype(np.int64)
    i = np.clip(np.floor(v), 0, h - 2).astype(np.int64)
    fu, fv = np.clip(u - j, 0.0, 1.0), np.clip(v - i, 0.0, 1.0)
    out = (img[:, i, j] * ((1 - fu) * (1 - fv)) + img[:, i, j + 1] * (fu * (1 - fv))
           + img[:, i + 1, j] * ((1 - fu) * fv) + img[:, i + 1, j + 1] * (fu * fv))
    out[:, off] = np.nan
    return out
