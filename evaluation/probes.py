"""Probe point sets with a known partial overlap, for testing and benchmarking surface matching.

A probe is sampled uniformly by area on a mesh's triangles (so no probe point coincides with a
vertex and vertex order carries no correspondence), then split into three known groups: points on
the reference (a crop of the mesh), points beyond the crop, and outliers lifted off the surface
along its normal. The fractions are exact counts, so a kept fraction equal to the overlap has a
unique right answer.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.geometry.mesh import face_areas, submesh, validate_mesh


def sample_surface(vertices, faces, count: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """``count`` points uniform by area on the triangles: (points (count, 3), triangle ids (count,))."""
    v, f = validate_mesh(vertices, faces)
    area = face_areas(v, f)
    if area.sum() <= 0:
        raise ValueError("mesh has zero area")
    tri = rng.choice(len(f), int(count), p=area / area.sum())
    s, t = rng.random((2, int(count)))
    flip = s + t > 1
    s[flip], t[flip] = 1 - s[flip], 1 - t[flip]
    a, b, c = (v[f[tri, k]] for k in range(3))
    return a + s[:, None] * (b - a) + t[:, None] * (c - a), tri


@dataclass(frozen=True)
class PartialProbe:
    """A probe of ``len(points)`` points: ``inlier`` marks those lying on the reference mesh."""

    points: np.ndarray  # (N, 3) in the mesh's frame (move it yourself)
    inlier: np.ndarray  # (N,) bool: on the reference (before noise)
    outlier: np.ndarray  # (N,) bool: lifted off the surface
    reference_vertices: np.ndarray
    reference_faces: np.ndarray


def partial_probe(
    vertices,
    faces,
    count: int,
    rng: np.random.Generator,
    overlap: float = 0.8,
    outliers: float = 0.05,
    noise: float = 0.0,
    axis: int = 1,
    lift=(8.0, 25.0),
) -> PartialProbe:
    """A probe of about ``count`` points of which ``overlap`` lie on the reference, ``outliers`` are
    lifted off the surface by ``lift`` mm along the normal and the rest lie beyond the reference.

    The reference is the mesh's triangles below a plane across ``axis`` (the top of the face
    for y); the probe points beyond it are at least 3 mm past the plane, so overlap and
    non-overlap are clearly apart. ``noise``: Gaussian sigma (mm) added to every point.
    """
    from ..core.geometry.surface import Surface

    if not 0 < overlap <= 1 or not 0 <= outliers < 1 or overlap + outliers > 1:
        raise ValueError(f"need 0 < overlap <= 1, 0 <= outliers, overlap + outliers <= 1; got {overlap}, {outliers}")
    v, f = validate_mesh(vertices, faces)
    pts, _ = sample_surface(v, f, 2 * count, rng)
    beyond_share = 1.0 - overlap - outliers
    cut = np.quantile(pts[:, axis], min(1.0, overlap + 0.5 * beyond_share))
    keep = v[f].max(axis=1)[:, axis] < cut if beyond_share > 0 else np.ones(len(f), dtype=bool)
    ref_v, ref_f, _ = submesh(v, f, keep)
    reference = Surface(ref_v, ref_f)
    on_ref = np.flatnonzero(reference.closest_points(pts)[1] <= 1e-9 * reference.diagonal)
    beyond = np.flatnonzero(~np.isin(np.arange(len(pts)), on_ref) & (pts[:, axis] > cut + 3.0))
    n_on = min(int(round(overlap * count)), len(on_ref))
    n_beyond = int(round(n_on * beyond_share / overlap))
    n_out = int(round(n_on * outliers / overlap))
    if n_beyond > len(beyond) or n_on < 3:
        raise ValueError("mesh too small for the requested probe")
    on_idx = rng.choice(on_ref, n_on, replace=False)
    beyond_idx = rng.choice(beyond, n_beyond, replace=False)
    lifted_idx = rng.choice(on_ref, n_out, replace=False)
    normals = reference.closest_points_and_normals(pts[lifted_idx])[3]
    lifted = pts[lifted_idx] + normals * rng.uniform(*lift, size=(n_out, 1))
    points = np.concatenate([pts[on_idx], pts[beyond_idx], lifted])
    if noise > 0:
        points = points + rng.normal(scale=noise, size=points.shape)
    groups = np.repeat([0, 1, 2], [n_on, n_beyond, n_out])
    return PartialProbe(points, groups == 0, groups == 2, ref_v, ref_f)
