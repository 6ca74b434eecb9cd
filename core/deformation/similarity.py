"""The similarity stage's last step: point-to-plane ICP with scale, on the points that have a counterpart.

A Gaussian mixture fitted to a surface sampled at a few millimetres is biased: with the variance
at the sampling spacing the mixture sits inside convex parts, so rigid CPD finds the scale
0.3-1 % small, and a scan covering part of the reference tilts the balance further. The exact
point-to-surface distance has neither bias. Each step pairs the reference points that have a
counterpart (``overlap.counterparts``) with their closest scan points and solves the linearised
least squares for a small rotation ``w``, translation ``u`` and relative scale change ``d``:
``r_i + (q_i x n_i) . w + n_i . u + d n_i . q_i = 0`` (``r_i`` the signed distance along the scan
normal ``n_i``, ``q_i`` the point about the pairs' centroid; Chen and Medioni's point-to-plane step
with Umeyama's scale added). The worst pairs beyond 2.5 robust standard deviations do not steer,
so a deformed region does not pull the whole face. The scale stays within ``MAX_SCALE_CHANGE`` of the
start's: on a shallow surface a uniform scaling about the centroid moves the points mostly along
it, so the scale is weakly observed and can drift step by step (a 1,000-point face shrank to 0.73
in 30 steps), while the mixture's bias it corrects is 0.3-1 %.
"""

from __future__ import annotations

import numpy as np

from ..geometry import rigid
from . import overlap

MAX_SCALE_CHANGE = 0.05


def plane_columns(q, n):
    """Point-to-plane rows (K, 7) of a linearised similarity at points ``q`` with normals ``n``:
    ``n . (w x q + u + d q)`` in the unknowns (w, u, d)."""
    return np.column_stack([np.cross(q, n), n, np.einsum("ij,ij->i", n, q)])


def refine_similarity(reference, scan_surface, similarity, *, iterations: int = 30, tolerance: float = 1e-6):
    """``(s, R, t, steps)``: ``similarity = (s, R, t)`` (reference -> scan) refined by point-to-plane
    ICP with scale on the reference points with a counterpart (module doc). Stops when a step
    moves the points by less than ``tolerance`` x the reference's RMS radius (placed)."""
    s, R, t = float(similarity[0]), np.asarray(similarity[1], dtype=np.float64), np.asarray(similarity[2], dtype=np.float64)
    s_lo, s_hi = (1.0 - MAX_SCALE_CHANGE) * s, (1.0 + MAX_SCALE_CHANGE) * s
    Y = np.asarray(reference, dtype=np.float64)
    near = overlap.NEAR_FRACTION * overlap.rms_radius(scan_surface.vertices)
    step = 0
    for step in range(1, iterations + 1):
        P = rigid.apply(Y, R, t, s)
        closest, normals, r, use = overlap.plane_pairs(P, scan_surface, near, 1e-12)
        if use.sum() < overlap.MIN_PAIRS:
            break
        centre = P[use].mean(axis=0)
        q, n = P[use] - centre, normals[use]
        A = plane_columns(q, n)
        x, *_ = np.linalg.lstsq(A, -r[use], rcond=None)
        w, u, d = x[:3], x[3:6], float(np.clip(1.0 + x[6], s_lo / s, s_hi / s) - 1.0)
        dR = rigid.rotation_about_axis(w, np.degrees(np.linalg.norm(w))) if np.linalg.norm(w) > 0 else np.eye(3)
        s, R, t = (1.0 + d) * s, dR @ R, (1.0 + d) * dR @ (t - centre) + centre + u
        moved = np.sqrt(np.mean(np.sum((rigid.apply(Y, R, t, s) - P) ** 2, axis=1)))
        if moved < tolerance * s * overlap.rms_radius(Y):
            break
    return s, R, t, step
