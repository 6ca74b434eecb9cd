"""A smooth 3-D field that puts a reference onto a surface: point-to-plane nonrigid ICP.

The CPD field of the EM is restricted to the reference's normals, because a free field between two
differently sampled point sets slides along them following the sampling density. Fitted to the
scan's exact surface instead of its points, a full 3-D field has no such pull: the closest point on
a triangle mesh does not depend on how densely the mesh is sampled. This is nonrigid ICP (Amberg,
Romdhani and Vetter 2007, "Optimal step nonrigid ICP algorithms for surface registration"), with
the field in a low-dimensional smooth basis instead of Amberg's per-vertex affine stiffness:

``v(y) = Phi(y) c + J(y) p``

- ``Phi``: CPD's Gaussian kernel (width ``beta``, a share of the reference's RMS radius) through its
  leading ``rank`` eigenpairs on an even subsample ``C`` of the reference, ``G_CC ~ Q diag(e) Q^T``,
  extended to any point by Nystrom, ``Phi(y) = G(y, C) Q diag(1/e)``; regulariser
  ``lam c^T diag(1/e) c`` per coordinate, which is ``tr(W^T G W)`` of Myronenko's field ``v = G W``.
- ``J(y) p``: a linearised similarity (small rotation, translation, scale about the points'
  centroid), not regularised, so an error of the similarity stage is not paid for by the field.

Each step finds, for every reference point ``z = y + v(y)``, its closest scan surface point ``x`` and
normal ``n`` (points with no counterpart there, ``overlap.counterparts_from``, and the worst beyond
2.5 robust standard deviations do not steer) and solves the linear least squares

``sum_m a_m [(n_m . (y_m + v_m - x_m))^2 + eps |y_m + v_m - x_m|^2] + lam sum_d c_d^T diag(1/e) c_d``

for the whole field (not an increment); ``a_m`` are the points' surface areas (mixed Voronoi areas
when a mesh is given), so the fit weighs surface, not sampling density, and ``eps`` a small
point-to-point term that damps each step (at the fixed point ``y + v - x`` lies along ``n``, so
it adds no pull along the surface). With a smooth field the motion along the surface is pinned
where the normal turns (nose, chin, eye sockets); on a flat region it costs regularisation and
stays at the smoothest continuation, so the fit does not invent sliding where nothing shows it.

The kernel is narrower than the EM's (``DeformationOptions.fit_beta`` 0.3 against ``beta`` 0.5 of
the RMS radius): a field that cannot follow a bump narrower than its kernel along the normal buys
a smaller norm by sliding along a smooth surface instead (14 mm bumps along the normals of a
synthetic face: 1.3 mm of motion error with 0.5, 0.43 with 0.3, 0.35 for the normal field alone),
while on the partial range scans (bumps 30-45 mm) 0.3 costs 0.2 mm against 0.5 (README).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg

from ..registration import cpd
from . import overlap
from .similarity import plane_columns

_REJECT_FLOOR = 0.005  # pairs within this share of the radius are never rejected (noise-free data)
_EIG_FLOOR = 1e-6  # kernel eigenvalues below this share of the largest are dropped (ill-conditioned)


@dataclass(frozen=True)
class KernelBasis:
    """``Phi(y) = G(y~, C) Q diag(1/e)`` with ``y~ = (y - centre) / radius`` (module doc)."""

    centres: np.ndarray
    vectors: np.ndarray
    eigenvalues: np.ndarray
    beta: float
    centre: np.ndarray
    radius: float

    @classmethod
    def on(cls, points, beta: float, rank: int = 150, centres: int = 1000) -> "KernelBasis":
        """The basis of a point set's kernel on about ``centres`` of its points spread evenly."""
        p, centre, radius = cpd.normalise(np.asarray(points, dtype=np.float64))
        C = p[overlap.voxel_subsample(p, centres)]
        Q, e = cpd.kernel_eigs(C, beta, rank)
        keep = e > _EIG_FLOOR * e.max()
        return cls(C, Q[:, keep], e[keep], float(beta), centre, radius)

    @property
    def size(self) -> int:
        return len(self.eigenvalues)

    def at(self, points) -> np.ndarray:
        """(K, size) basis values at points (input units in, the field in units of ``radius``)."""
        G = cpd.cross_kernel((np.asarray(points, dtype=np.float64) - self.centre) / self.radius,
                             self.centres, self.beta)
        return G @ (self.vectors / self.eigenvalues)


@dataclass(frozen=True)
class SurfaceFit:
    """The fitted field ``displacement`` (M, 3) on the reference points, the ``steps`` taken,
    whether it ``converged`` and the mask of points that steered the last step (``used``)."""

    displacement: np.ndarray
    steps: int
    converged: bool
    used: np.ndarray


def _point_columns(q):
    """(3, K, 7) the linearised similarity's displacement per coordinate: ``w x q + u + d q``."""
    K = len(q)
    J = np.zeros((3, K, 7))
    zero = np.zeros(K)
    cross = [np.column_stack([zero, q[:, 2], -q[:, 1]]),   # (w x q)_x = w_y q_z - w_z q_y
             np.column_stack([-q[:, 2], zero, q[:, 0]]),
             np.column_stack([q[:, 1], -q[:, 0], zero])]
    for d in range(3):
        J[d, :, :3] = cross[d]
        J[d, :, 3 + d] = 1.0
        J[d, :, 6] = q[:, d]
    return J


def fit_surface_field(points, surface, basis: KernelBasis, *, start=None, areas=None, lam: float = 1e-4,
                      eps: float = 1e-3, iterations: int = 30, tolerance: float = 1e-4) -> SurfaceFit:
    """The smooth field ``v`` (module doc) that moves ``points`` (M, 3) onto ``surface`` (a
    ``core.geometry.surface.Surface`` in the same frame), starting from ``start`` (M, 3; zeros).
    ``areas`` (M,): each point's share of the surface (default equal). ``lam``: the kernel
    regularisation for points and field in units of the basis radius; ``eps``: the point-to-point
    share. Stops when a step moves the points by less than ``tolerance`` x the basis radius (RMS)
    or after ``iterations`` steps."""
    Y = np.asarray(points, dtype=np.float64)
    M = len(Y)
    v = np.zeros_like(Y) if start is None else np.array(start, dtype=np.float64)
    if v.shape != Y.shape:
        raise ValueError(f"the start field must be one 3-vector per point, {Y.shape}, got {v.shape}")
    a = np.ones(M) if areas is None else np.asarray(areas, dtype=np.float64)
    a = a / a.mean()
    r0 = basis.radius
    Phi = basis.at(Y)
    k = basis.size
    q = (Y - Y.mean(axis=0)) / r0
    J = _point_columns(q)
    reg = np.zeros(3 * k + 7)
    reg[: 3 * k] = np.tile(1.0 / basis.eigenvalues, 3)
    near = overlap.NEAR_FRACTION * overlap.rms_radius(surface.vertices)
    use = np.zeros(M, bool)
    converged, step = False, 0
    for step in range(1, iterations + 1):
        P = Y + v
        closest, n, r, use = overlap.plane_pairs(P, surface, near, _REJECT_FLOOR * r0)
        if use.sum() < overlap.MIN_PAIRS:
            break
        w = a[use] / use.sum()
        e = (Y[use] - closest[use]) / r0  # y - x, basis units: the field must cancel it
        nu, Pu, Ju = n[use], Phi[use], J[:, use]
        # point-to-plane rows [n_0 Phi, n_1 Phi, n_2 Phi, similarity] and point-to-point rows per coordinate
        A1 = np.hstack([nu[:, 0:1] * Pu, nu[:, 1:2] * Pu, nu[:, 2:3] * Pu, plane_columns(q[use], nu)])
        H = (A1 * w[:, None]).T @ A1
        g = -(A1 * w[:, None]).T @ np.einsum("ij,ij->i", nu, e)
        PtP = (Pu * w[:, None]).T @ Pu
        for d in range(3):
            blk = slice(d * k, (d + 1) * k)
            Jd = Ju[d] * w[:, None]
            H[blk, blk] += eps * PtP
            H[blk, 3 * k:] += eps * Pu.T @ Jd
            H[3 * k:, blk] += eps * Jd.T @ Pu
            H[3 * k:, 3 * k:] += eps * Jd.T @ Ju[d]
            g[blk] -= eps * (Pu * w[:, None]).T @ e[:, d]
            g[3 * k:] -= eps * Jd.T @ e[:, d]
        H[np.diag_indices_from(H)] += lam * reg
        x = scipy.linalg.solve(H, g, assume_a="sym")
        c, p = x[: 3 * k].reshape(3, k).T, x[3 * k:]
        new = r0 * (Phi @ c + np.einsum("dkj,j->kd", J, p))
        moved = float(np.sqrt(np.mean(np.sum((new - v) ** 2, axis=1))))
        v = new
        if moved < tolerance * r0:
            converged = True
            break
    return SurfaceFit(displacement=v, steps=step, converged=converged, used=use)
