"""Rigid (and similarity) transforms: construction, application, comparison, least-squares fit.

Conventions: a transform is ``(R, t)`` acting on row-vector points as ``x' = x @ R.T + t``;
4x4 matrices act on column vectors (Blender's ``matrix_world`` convention).
"""

from __future__ import annotations

import numpy as np


def rotation_about_axis(axis, degrees: float) -> np.ndarray:
    """Rotation matrix (3, 3) turning ``degrees`` counter-clockwise about ``axis`` (right-hand rule)."""
    a = np.asarray(axis, dtype=np.float64)
    n = np.linalg.norm(a)
    if n == 0:
        raise ValueError("rotation axis must be non-zero")
    x, y, z = a / n
    th = np.deg2rad(degrees)
    c, s, C = np.cos(th), np.sin(th), 1.0 - np.cos(th)
    return np.array(
        [
            [c + x * x * C, x * y * C - z * s, x * z * C + y * s],
            [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
            [z * x * C - y * s, z * y * C + x * s, c + z * z * C],
        ]
    )


def euler_xyz(rx: float, ry: float, rz: float) -> np.ndarray:
    """Rotation (degrees) about x, then y, then z in the fixed frame: ``Rz @ Ry @ Rx``
    (Blender's 'XYZ' Euler order)."""
    return (
        rotation_about_axis((0, 0, 1), rz)
        @ rotation_about_axis((0, 1, 0), ry)
        @ rotation_about_axis((1, 0, 0), rx)
    )


def random_rotation(rng: np.random.Generator, max_degrees: float | None = None) -> np.ndarray:
    """A random rotation: uniform over SO(3), or about a random axis by at most ``max_degrees``."""
    if max_degrees is None:
        q = rng.normal(size=4)
        q /= np.linalg.norm(q)
        w, x, y, z = q
        return np.array(
            [
                [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
            ]
        )
    axis = rng.normal(size=3)
    return rotation_about_axis(axis, rng.uniform(-max_degrees, max_degrees))


def apply(points: np.ndarray, rotation: np.ndarray, translation=None, scale: float = 1.0) -> np.ndarray:
    """``scale * points @ R.T + t`` (no multiplication by a scale of 1; the translation added in
    place, a column at a time for many points: a broadcast (N, 3) + (3,) runs numpy's inner loop
    once per row, twice the matrix product's cost on ICP's per-step path; the same values)."""
    out = np.asarray(points, dtype=np.float64) @ np.asarray(rotation).T
    if scale != 1.0:
        out = scale * out
    if translation is not None:
        t = np.asarray(translation)
        if out.ndim == 2 and len(out) > 64 and t.shape == (3,):
            for k in range(3):
                out[:, k] += t[k]
        else:
            out += t
    return out


def to_matrix4(rotation: np.ndarray, translation, scale: float = 1.0) -> np.ndarray:
    """4x4 homogeneous matrix (column-vector convention) of ``x -> s R x + t``."""
    m = np.eye(4)
    m[:3, :3] = scale * np.asarray(rotation)
    m[:3, 3] = translation
    return m


def from_matrix4(matrix: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(R, t)`` of a 4x4 rigid matrix (no scale)."""
    m = np.asarray(matrix, dtype=np.float64)
    return m[:3, :3].copy(), m[:3, 3].copy()


def compose(r2, t2, r1, t1) -> tuple[np.ndarray, np.ndarray]:
    """The transform 'first (r1, t1), then (r2, t2)'."""
    return r2 @ r1, r2 @ np.asarray(t1) + np.asarray(t2)


def invert(rotation, translation) -> tuple[np.ndarray, np.ndarray]:
    r_inv = np.asarray(rotation).T
    return r_inv, -r_inv @ np.asarray(translation)


def rotation_angle_deg(r_a: np.ndarray, r_b: np.ndarray | None = None) -> float:
    """Angle (degrees) of the rotation ``r_a @ r_b.T`` (of ``r_a`` alone when ``r_b`` is None)."""
    r = np.asarray(r_a) if r_b is None else np.asarray(r_a) @ np.asarray(r_b).T
    c = (np.trace(r) - 1.0) / 2.0
    return float(np.degrees(np.arccos(min(max(c, -1.0), 1.0))))  # (np.clip's scalar path costs more than the rest)


def kabsch(source: np.ndarray, target: np.ndarray, weights=None, with_scale: bool = False):
    """Least-squares ``(R, t[, s])`` minimising ``sum w |s R source + t - target|^2`` (Umeyama).

    ``source`` and ``target`` are corresponding (N, 3) arrays; reflections are excluded.
    Returns ``(R, t)``, or ``(R, t, s)`` when ``with_scale``.
    """
    p = np.asarray(source, dtype=np.float64)
    q = np.asarray(target, dtype=np.float64)
    if p.shape != q.shape or p.ndim != 2 or p.shape[1] != 3:
        raise ValueError(f"kabsch needs two (N, 3) arrays of equal shape, got {p.shape} and {q.shape}")
    if not (np.isfinite(p).all() and np.isfinite(q).all()):
        raise ValueError("kabsch needs finite points (NaN or infinite coordinates given)")
    w = np.ones(len(p)) if weights is None else np.asarray(weights, dtype=np.float64)
    if w.shape != (len(p),):
        raise ValueError(f"kabsch weights must have shape ({len(p)},), got {w.shape}")
    if not np.isfinite(w).all() or (w < 0).any():
        raise ValueError("kabsch weights must be finite and non-negative")
    total = w.sum()
    if len(p) < 3 or total <= 0:
        raise ValueError("kabsch needs at least 3 weighted point pairs")
    w = w / total
    mp, mq = w @ p, w @ q
    pc, qc = p - mp, q - mq
    cov = (qc * w[:, None]).T @ pc
    u, sv, vt = np.linalg.svd(cov)
    d = np.sign(np.linalg.det(u @ vt)) or 1.0
    fix = np.array([1.0, 1.0, d])
    r = (u * fix) @ vt
    if not with_scale:
        return r, mq - r @ mp
    var_p = float(w @ np.einsum("ij,ij->i", pc, pc))
    s = float((sv * fix).sum() / var_p) if var_p > 0 else 1.0
    return r, mq - s * (r @ mp), s
