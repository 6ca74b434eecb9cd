"""Trimmed rigid registration of one point set onto many depth images at once.

A face in the canonical frame is, seen along -z, a depth image ``z = D(x, y)`` (``core.geometry.depth_image``).
Registering probe points onto K such images is then a batch of small problems that numpy solves
together: each Gauss-Newton step samples every image (and its gradient) under its own moved points,
measures each point's distance to the tangent plane there, keeps the best ``p_rate`` fraction per
image (as partial ICP does) and solves K 6x6 normal equations in one call. No nearest-neighbour
search is needed, so a whole gallery is registered in the time exact ICP takes for a few faces;
it is an approximation (the depth image is one height per cell, slopes are linearised), used to
shortlist gallery faces before exact partial ICP.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry.depth_image import DepthGrid
from .trim import DEFAULT_P_RATE, check_p_rate, kept_count


def depth_stack(images: np.ndarray, grid: DepthGrid) -> np.ndarray:
    """(K, H, W, 3) float32: each image's depth and its x and y slopes (NaN at and next to holes)."""
    img = np.asarray(images, dtype=np.float32)
    if img.ndim != 3 or img.shape[1:] != grid.shape:
        raise ValueError(f"images must have shape (K, {grid.shape[0]}, {grid.shape[1]}), got {img.shape}")
    dy, dx = np.gradient(img, grid.spacing, axis=(1, 2))
    return np.stack([img, dx, dy], axis=-1)


@dataclass(frozen=True)
class DepthFit:
    """Per image: ``rms`` (K,) of the kept point-to-tangent-plane distances at the final pose
    (inf when no point lands on the image), ``rotation`` (K, 3, 3), ``translation`` (K, 3) moving
    the points onto each image (``x' = x @ R.T + t``)."""

    rms: np.ndarray
    rotation: np.ndarray
    translation: np.ndarray


def _sample(stack, grid, x):
    """Bilinear (depth, slope x, slope y) of image k under its points x[k] (K, N, 3) -> (K, N, 3)."""
    h, w = grid.shape
    u = (x[..., 0] - grid.x_min) / grid.spacing
    v = (x[..., 1] - grid.y_min) / grid.spacing
    off = (u < 0) | (v < 0) | (u > w - 1) | (v > h - 1)
    j = np.clip(np.floor(u), 0, w - 2).astype(np.intp)
    i = np.clip(np.floor(v), 0, h - 2).astype(np.intp)
    fu = np.clip(u - j, 0.0, 1.0)[..., None]
    fv = np.clip(v - i, 0.0, 1.0)[..., None]
    k = np.arange(len(stack))[:, None]
    out = ((stack[k, i, j] * (1 - fu) + stack[k, i, j + 1] * fu) * (1 - fv)
           + (stack[k, i + 1, j] * (1 - fu) + stack[k, i + 1, j + 1] * fu) * fv)
    out[off] = np.nan
    return out


def _rotations(omega):
    """Rotation matrices (K, 3, 3) of the rotation vectors ``omega`` (K, 3) (Rodrigues)."""
    angle = np.linalg.norm(omega, axis=1)
    safe = np.where(angle > 0, angle, 1.0)
    axis = omega / safe[:, None]
    kx = np.zeros((len(omega), 3, 3))
    kx[:, 0, 1], kx[:, 0, 2], kx[:, 1, 2] = -axis[:, 2], axis[:, 1], -axis[:, 0]
    kx -= kx.transpose(0, 2, 1)
    s, c = np.sin(angle)[:, None, None], (1 - np.cos(angle))[:, None, None]
    return np.eye(3) + s * kx + c * (kx @ kx)


def register_to_depth(points, stack: np.ndarray, grid: DepthGrid, p_rate: float = DEFAULT_P_RATE,
                      iterations: int = 4) -> DepthFit:
    """Register ``points`` (N, 3) onto every image of ``stack`` (from ``depth_stack``), starting
    at the identity; ``iterations`` Gauss-Newton steps on the best ``p_rate`` fraction of pairs.

    Distances are to the tangent plane of the image under each point, ``(z - D) / |(-Dx, -Dy, 1)|``;
    points off an image or over a hole are left out of that image's fit.
    """
    p = np.asarray(points, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 3:
        raise ValueError(f"points must have shape (N >= 3, 3), got {p.shape}")
    p_rate = check_p_rate(p_rate, auto=False)
    if iterations < 0:
        raise ValueError(f"iterations must be >= 0, got {iterations}")
    count = len(stack)
    keep_n = kept_count(p_rate, len(p))
    rotation = np.broadcast_to(np.eye(3), (count, 3, 3)).copy()
    translation = np.zeros((count, 3))
    for step in range(iterations + 1):
        x = np.einsum("kij,nj->kni", rotation, p) + translation[:, None, :]
        s = _sample(stack, grid, x)
        normal = np.stack([-s[..., 1], -s[..., 2], np.ones(s.shape[:2], dtype=s.dtype)], axis=-1)
        length = np.linalg.norm(normal, axis=-1)
        dist = (x[..., 2] - s[..., 0]) / length  # signed, along the unit normal
        valid = np.isfinite(dist)
        mag = np.where(valid, np.abs(dist), np.inf)
        if keep_n < len(p):
            kth = np.partition(mag, keep_n - 1, axis=1)[:, keep_n - 1:keep_n]
            kept = valid & (mag <= kth)
        else:
            kept = valid
        n_kept = kept.sum(axis=1)
        residual = np.where(kept, dist, 0.0)
        rms = np.where(n_kept > 0, np.sqrt(np.sum(residual**2, axis=1) / np.maximum(n_kept, 1)), np.inf)
        if step == iterations:
            break
        unit = np.where(kept[..., None], normal / length[..., None], 0.0)
        centre = np.sum(np.where(kept[..., None], x, 0.0), axis=1) / np.maximum(n_kept, 1)[:, None]
        jac = np.concatenate([np.cross(x - centre[:, None, :], unit), unit], axis=-1)  # (K, N, 6)
        lhs = np.einsum("kni,knj->kij", jac, jac) + 1e-9 * np.eye(6)
        rhs = -np.einsum("kni,kn->ki", jac, residual)
        delta = np.linalg.solve(lhs, rhs[..., None])[..., 0]
        delta[n_kept < 6] = 0.0  # too few pairs for a step: stay
        d_rot = _rotations(delta[:, :3])
        d_trans = centre - np.einsum("kij,kj->ki", d_rot, centre) + delta[:, 3:]
        rotation = d_rot @ rotation
        translation = np.einsum("kij,kj->ki", d_rot, translation) + d_trans
    return DepthFit(rms=rms, rotation=rotation, translation=translation)
