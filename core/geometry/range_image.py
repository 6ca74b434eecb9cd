"""Triangles for the point clouds range scanners deliver, when the points lie on the scanner's grid.

A range scanner (a laser stripe or structured-light camera such as the Minolta VIVID of GavabDB and
FRGC) measures one point per pixel of its image, so seen from the scanner its points are evenly
spaced on a grid and each has four neighbours at one grid step. Such a cloud is a range image:
neighbouring pixels are joined into triangles, and pixels that are far apart in depth (a silhouette,
a spike) or missing (a hole) are not.

How the grid is found, without trusting the file's point order: the cloud is projected the two ways
a scanner's own coordinates allow, orthographically along z and in perspective from the origin (the
scanner's centre; ``x / |z|``, ``y / |z|``). In a projection that is the scanner's image, the 2D
nearest-neighbour distances are all about one grid step and nearly every point has four neighbours
within ``_FOUR_NEIGHBOURS`` steps; ``grid_projection`` takes a projection where at least
``_MIN_REGULAR`` of the points pass both tests (of two, the one whose steps vary least). On the seven GavabDB scans in perspective the 10th
and 90th percentiles of the nearest-neighbour distance are within 1 % of the median. A cloud sampled
anywhere on a surface (not on an image grid) fails the tests: it stays points.

The triangles are the projection's Delaunay triangulation (scipy) without those whose longest edge
is longer than ``_MAX_GRID_EDGE`` grid steps in the image (holes, the outline's concavities) or
``_MAX_DEPTH_EDGE`` times the median longest edge in 3D (steps in depth: a spike, hair in front of
the forehead, the nose's silhouette against the cheek).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import BadMesh
from .mesh import as_points

_MIN_REGULAR = 0.9  # share of points that must look like grid pixels
_NN_BAND = (0.8, 1.25)  # a pixel's nearest neighbour lies within this many median grid steps
_FOUR_NEIGHBOURS = 1.6  # ... and its fourth nearest within this many (a diagonal is 1.41)
_MAX_GRID_EDGE = 1.6  # image-plane edge, in grid steps, beyond which a triangle bridges a hole (a diagonal is 1.41)
_MAX_DEPTH_EDGE = 6.0  # 3D edge, in median edges, beyond which a triangle bridges a depth step
_MIN_POINTS = 10


@dataclass(frozen=True)
class GridProjection:
    """The scanner image a cloud lies on: ``uv`` (N, 2) image coordinates, ``step`` (median grid
    step in ``uv`` units), ``kind`` ("orthographic" or "perspective") and ``regular`` (share of points
    that look like grid pixels)."""

    uv: np.ndarray
    step: float
    kind: str
    regular: float


def _projections(p: np.ndarray):
    yield "orthographic", p[:, :2]
    z = p[:, 2]
    if np.all(z < 0) or np.all(z > 0):
        yield "perspective", p[:, :2] / np.abs(z)[:, None]


def _regularity(uv: np.ndarray) -> tuple[float, float, float]:
    """(share of points that look like grid pixels, median nearest-neighbour distance, spread of
    the nearest-neighbour distances: 90th minus 10th percentile over the median)."""
    from scipy.spatial import cKDTree

    d, _ = cKDTree(uv).query(uv, k=5)
    nn = d[:, 1]
    step = float(np.median(nn))
    if not step > 0:
        return 0.0, step, np.inf
    lo, hi = _NN_BAND
    ok = (nn >= lo * step) & (nn <= hi * step) & (d[:, 4] <= _FOUR_NEIGHBOURS * step)
    p10, p90 = np.percentile(nn, [10, 90])
    return float(ok.mean()), step, float((p90 - p10) / step)


def grid_projection(points) -> GridProjection | None:
    """The projection in which ``points`` form a scanner's image grid, or None (see the module doc).
    When both projections pass (a shallow object far from the scanner), the one whose grid steps
    vary least is the scanner's."""
    p = as_points(points, "points", min_count=_MIN_POINTS)
    best, best_spread = None, np.inf
    for kind, uv in _projections(p):
        regular, step, spread = _regularity(uv)
        if regular >= _MIN_REGULAR and spread < best_spread:
            best, best_spread = GridProjection(uv=uv, step=step, kind=kind, regular=regular), spread
    return best


def range_image_triangles(points, grid: GridProjection | None = None) -> np.ndarray:
    """Triangles (M, 3) int64 joining neighbouring pixels of a range-scanner cloud.

    BadMesh (a ValueError) when the points do not lie on a scanner grid (a cloud that is not a range image
    needs a mesh, or a method that works on points).
    """
    from scipy.spatial import Delaunay

    p = as_points(points, "points", min_count=_MIN_POINTS)
    grid = grid_projection(p) if grid is None else grid
    if grid is None:
        raise BadMesh(
            f"the {len(p)} points do not lie on a range scanner's grid (seen along z, orthographic or from "
            "the origin), so they cannot be triangulated as a range image"
        )
    tri = Delaunay(grid.uv).simplices.astype(np.int64)
    uv = grid.uv[tri]
    image_edge = np.max(np.linalg.norm(uv - np.roll(uv, 1, axis=1), axis=2), axis=1)
    tri = tri[image_edge <= _MAX_GRID_EDGE * grid.step]
    xyz = p[tri]
    edge = np.max(np.linalg.norm(xyz - np.roll(xyz, 1, axis=1), axis=2), axis=1)
    if len(edge) == 0:
        raise BadMesh("the points on the scanner grid are too sparse to join into triangles")
    return tri[edge <= _MAX_DEPTH_EDGE * np.median(edge)]
