"""Coherent point drift (Myronenko and Song 2010) and the scaled-rigid + nonrigid model of Cai and Da.

The reference ``Y`` (M points) are the centroids of a Gaussian mixture, the scan ``X`` (N points)
its observations, plus a uniform outlier component of weight ``w``. EM alternates the posterior
``P`` (E-step) with a closed-form update of the transform and of the isotropic variance
``sigma2`` (M-step). Three transforms ``T(y)``:

- ``rigid_cpd``:     ``s R y + t`` (``with_scale=False`` keeps ``s = 1``).
- ``nonrigid_cpd``:  ``y + v`` with ``v = G W``, ``G_ij = exp(-|y_i - y_j|^2 / (2 beta^2))``
  (Myronenko's GRBF model; regulariser ``lambda/2 tr(W^T G W)``).
- ``similarity_nonrigid_cpd``: ``s R (y + G W) + t``, the paper's ``X_L = sR(Y_L + GW) + t``,
  with all of ``s, R, t, W`` estimated in the same EM.

M-step of the combined model. The expected negative log-likelihood (the paper's Eq. 4) is
``Q = 1/(2 sigma2) sum_mn P_mn |x_n - s R z_m - t|^2 + lambda/2 s^2 tr(W^T G W) + Np D/2 log sigma2``
with ``z_m = y_m + (GW)_m``. It is minimised by conditional steps (an ECM algorithm: each step
cannot increase ``Q``, so the likelihood still rises monotonically):

1. ``s, R, t`` given ``W``: a weighted Procrustes problem between ``Z`` and ``X``. With
   ``mu_x = X^T P^T 1 / Np``, ``mu_z = Z^T P 1 / Np`` and ``A = sum P_mn (x_n - mu_x)(z_m - mu_z)^T
   = U S V^T``: ``R = U diag(1, 1, det(U V^T)) V^T``;
   ``s = tr(A^T R) / (sum_m P1_m |z_m - mu_z|^2 + lambda sigma2 tr(W^T G W))`` (the second term is
   the derivative of the regulariser, which carries ``s^2``); ``t = mu_x - s R mu_z``.
2. ``W`` given ``s, R, t``: ``|x_n - s R z_m - t|^2 = s^2 |x~_n - z_m|^2`` with
   ``x~_n = R^T (x_n - t) / s``, so ``Q`` is Myronenko's nonrigid objective for the data ``X~``
   with variance ``sigma2 / s^2`` (the ``s^2`` of the regulariser cancels): solve
   ``(d(P1) G + lambda sigma2/s^2 I) W = P X~ - d(P1) Y``.
3. ``sigma2 = sum_mn P_mn |x_n - T(y_m)|^2 / (Np D)`` with the new transform.

Interpretations where the paper is garbled: its regulariser "tr(s^2 R^T W^T G W R)" equals
``s^2 tr(W^T G W)`` (the deformation is penalised in the reference's units, which step 2 shows is
what makes ``lambda`` scale-free); ``v`` is in the reference's units, as in ``X = sR(Y + v) + t``.

Partial overlap (after BCPD, Hirose 2021, whose model estimates both): ``w="auto"`` estimates
the outlier weight in the M-step, ``w = 1 - Np / N`` (clipped to [0.001, 0.9]), for scan points
with no counterpart; ``mixing="estimated"`` gives each reference point its own mixing weight
``alpha_m`` (a MAP estimate with a small Dirichlet pseudo-count, ``MIXING_PRIOR``), so reference
points with no data stop pulling the similarity to put more of the reference onto the scan
(Myronenko's equal ``1/M`` assumes the two sets cover the same surface). ``normals``: the field
moves each reference point along its normal only (``nonrigid_cpd``). Stopping: the relative change
of the objective below ``tolerance``, or (``step_tolerance``) the registered points moving less
than that share of the scan's RMS radius in an iteration: the variance keeps shrinking long after
the points stopped moving, so the objective alone runs to the cap.

Both sets are normalised (zero mean, unit RMS radius) before registration, as in Myronenko's code,
so ``beta``, ``lambda`` and the tolerance are unit-free (``beta`` is a fraction of the reference's
RMS radius) and millimetres against metres only changes ``s``. Results are in the input units.

Memory: the E-step walks the scan in column blocks of ``P`` (``memory_mb`` per block), never an
M x N x D array; ``G`` is stored (M x M) only for the exact solve, and as ``rank`` eigenpairs
(Myronenko's fast low-rank version, found by randomised subspace iteration over kernel blocks
that are never stored whole) otherwise, so 20,000 points fit in about 1 GB.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
import scipy.linalg
from scipy.spatial import cKDTree

from ..errors import NoOverlap
from ..geometry.mesh import as_points

# Above this many reference points the exact M x M kernel is replaced by its low-rank eigen-
# decomposition unless ``rank=0`` forces the exact solve.
AUTO_RANK_ABOVE = 1000
AUTO_RANK = 150
_MIN_SIGMA2 = 1e-10  # normalised units: below this the sets coincide, stop
MIXINGS = ("equal", "estimated")  # centroid mixing weights: Myronenko's 1/M, or estimated (BCPD's alpha)
MIXING_PRIOR = 0.05  # Dirichlet pseudo-count of an estimated mixing weight, share of the mean count
INITIAL_W = 0.1  # start of an estimated outlier weight (w="auto"): the paper's fixed value
_W_RANGE = (1e-3, 0.9)  # an estimated w stays inside: 0 would let one far point pull, 1 lose all


@dataclass(frozen=True)
class _Field:
    """The registered field as a function: ``v(y) = radius * sum_j G(y~, c_j) W_j`` with
    ``y~ = (y - centre) / radius`` (Myronenko's ``G W`` evaluated anywhere; the low-rank solve's
    coefficients are projected, ``Q Q^T W``, the Nystrom extension of its eigenvectors), then the
    similarity re-split of ``separate_similarity`` (``split = (s2, R2, t2)``)."""

    centres: np.ndarray
    coefficients: np.ndarray
    beta: float
    centre: np.ndarray
    radius: float
    split: tuple | None = None
    along_normals: bool = False

    def at(self, points, normals=None, memory_mb: float = 64.0) -> np.ndarray:
        y = np.asarray(points, dtype=np.float64)
        if self.along_normals and (normals is None or np.shape(normals) != y.shape):
            raise ValueError("a field along the normals needs the (K, 3) normals of the points")
        v = np.empty((len(y), self.coefficients.shape[1]))
        for start, stop, K in _kernel_blocks((y - self.centre) / self.radius, self.centres, self.beta, memory_mb):
            v[start:stop] = K @ self.coefficients
        v = self.radius * (v * np.asarray(normals, dtype=np.float64) if self.along_normals else v)
        if self.split is not None:
            s2, r2, t2 = self.split
            v = (y + v - t2) @ r2 / s2 - y
        return v


@dataclass(frozen=True)
class CpdResult:
    """A registration of the reference ``Y`` onto the scan ``X``: ``T(y) = s R (y + v) + t``.

    ``displacement`` (M, 3) is ``v`` in the reference's units (zeros for rigid CPD);
    ``transformed`` (M, 3) is ``T(Y)`` in the scan's units; ``correspondence`` (M,) the scan
    index with the largest posterior for each reference point (``argmax_n P_mn``; the nearest scan
    point where that posterior underflowed to 0) and ``correspondence_probability`` that posterior; ``sigma2`` in scan units squared.
    """

    scale: float
    rotation: np.ndarray
    translation: np.ndarray
    displacement: np.ndarray
    transformed: np.ndarray
    correspondence: np.ndarray
    correspondence_probability: np.ndarray
    sigma2: float
    iterations: int
    converged: bool
    objective: float
    outlier_weight: float = 0.1  # w at the end (the estimate with w="auto")
    posterior_mass: np.ndarray | None = None  # (M,) sum_n P_mn: scan points each reference point explains
    field: _Field | None = None

    def displacement_at(self, points, normals=None) -> np.ndarray:
        """The field ``v`` at other points of the reference (its kernel expansion; (K, 3), reference
        units): e.g. all vertices of a mesh whose subsample was registered; a field along the
        normals needs the points' unit ``normals``. Nonrigid results only."""
        if self.field is None:
            raise ValueError("a rigid registration has no field to evaluate")
        return self.field.at(as_points(points, "points"), normals)


@dataclass(frozen=True)
class _Posterior:
    P1: np.ndarray  # (M,) sum_n P_mn
    Pt1: np.ndarray  # (N,) sum_m P_mn
    PX: np.ndarray  # (M, D) P @ X
    best: np.ndarray  # (M,) argmax_n P_mn
    best_p: np.ndarray  # (M,) max_n P_mn
    nll: float  # -sum_n log(sum_m exp(..) + c) + N D/2 log sigma2

    @property
    def Np(self) -> float:
        return float(self.P1.sum())


def e_step(X, TY, sigma2: float, w: float, memory_mb: float = 128.0, correspondence: bool = True,
           mixing=None) -> _Posterior:
    """Posterior sums of the GMM with centroids ``TY`` and uniform weight ``w`` for data ``X``.

    ``P_mn = a_m exp(-|x_n - ty_m|^2 / 2 sigma2) / (sum_k a_k exp(-|x_n - ty_k|^2 / 2 sigma2) + c)``,
    ``c = (2 pi sigma2)^(D/2) w / (1 - w) M / N``, with ``a_m = M alpha_m`` the centroids' mixing
    weights relative to equal ones (``mixing`` (M,), mean 1; ``None``: all 1, Myronenko's model).
    Processes ``X`` in blocks so that one M x block array of ``memory_mb`` megabytes is the only
    large temporary. ``correspondence``: also find ``argmax_n P_mn`` per reference point (else
    ``best`` is all -1).
    """
    N, D = X.shape
    M = TY.shape[0]
    c = (2.0 * np.pi * sigma2) ** (D / 2.0) * w / (1.0 - w) * M / N
    block = max(1, int(memory_mb * 1e6 / (8.0 * M)))
    inv = 1.0 / sigma2
    half_xx = 0.5 * inv * np.einsum("ij,ij->i", X, X)
    half_yy = (0.5 * inv * np.einsum("ij,ij->i", TY, TY))[:, None]
    if mixing is not None:  # log a_m folded into the exponent: exp(-d/2s + log a)
        half_yy = half_yy - np.log(np.maximum(np.asarray(mixing, dtype=np.float64), 1e-300))[:, None]
    TYs = TY * inv
    P1 = np.zeros(M)
    Pt1 = np.empty(N)
    PX = np.zeros((M, D))
    best = np.full(M, -1, dtype=np.int64)
    best_p = np.full(M, -1.0)
    log_den = 0.0
    rows = np.arange(M)
    for start in range(0, N, block):
        stop = min(N, start + block)
        Xb = X[start:stop]
        K = TYs @ Xb.T  # (M, b): becomes -|x - y|^2 / (2 sigma2) + log a, then the posterior block
        K -= half_yy
        K -= half_xx[None, start:stop]
        if mixing is None:
            np.minimum(K, 0.0, out=K)  # rounding can make a squared distance slightly negative
        np.exp(K, out=K)
        den = K.sum(axis=0)
        den += c
        np.maximum(den, 1e-300, out=den)
        K *= 1.0 / den
        Pt1[start:stop] = 1.0 - c / den
        P1 += K.sum(axis=1)
        PX += K @ Xb
        if correspondence:
            arg = K.argmax(axis=1)
            val = K[rows, arg]
            better = val > best_p
            best[better] = arg[better] + start
            best_p[better] = val[better]
        log_den += float(np.log(den).sum())
    nll = -log_den + N * D / 2.0 * np.log(sigma2)
    return _Posterior(P1, Pt1, PX, best, best_p, nll)


def _kernel_blocks(A, B, beta: float, memory_mb: float):
    """Yield ``(start, stop, G[start:stop])`` row blocks of ``exp(-|a_i - b_j|^2 / 2 beta^2)``."""
    block = max(1, int(memory_mb * 1e6 / (8.0 * len(B))))
    bb = np.einsum("ij,ij->i", B, B)
    for start in range(0, len(A), block):
        stop = min(len(A), start + block)
        Ab = A[start:stop]
        K = Ab @ B.T
        K *= 2.0
        K -= np.einsum("ij,ij->i", Ab, Ab)[:, None]
        K -= bb[None, :]
        np.minimum(K, 0.0, out=K)
        K *= 1.0 / (2.0 * beta * beta)
        np.exp(K, out=K)
        yield start, stop, K


def cross_kernel(A, B, beta: float, memory_mb: float = 64.0) -> np.ndarray:
    """The (len(A), len(B)) Gaussian kernel ``exp(-|a_i - b_j|^2 / 2 beta^2)`` between two point sets."""
    G = np.empty((len(A), len(B)))
    for start, stop, K in _kernel_blocks(np.asarray(A, dtype=np.float64), np.asarray(B, dtype=np.float64),
                                         beta, memory_mb):
        G[start:stop] = K
    return G


def gaussian_kernel(Y, beta: float) -> np.ndarray:
    """The full (M, M) Gaussian kernel ``G`` of a point set (for the exact M-step)."""
    return cross_kernel(Y, Y, beta)


def kernel_eigs(Y, beta: float, rank: int, memory_mb: float = 128.0, rng=None):
    """``(Q (M, k), lam (k,))`` with ``G ~ Q diag(lam) Q^T``: the ``rank`` largest eigenpairs.

    Randomised subspace iteration (Halko, Martinsson, Tropp 2011) with kernel blocks computed on
    the fly, so ``G`` is never stored; the Gaussian kernel's spectrum decays fast, so two power
    iterations give the leading eigenpairs to a few digits.
    """
    M = len(Y)
    rank = min(int(rank), M)
    rng = np.random.default_rng(0) if rng is None else rng

    def apply(V):
        out = np.empty((M, V.shape[1]))
        for start, stop, K in _kernel_blocks(Y, Y, beta, memory_mb):
            out[start:stop] = K @ V
        return out

    basis = rng.standard_normal((M, min(M, rank + 10)))
    for _ in range(3):
        basis, _ = np.linalg.qr(apply(basis))
    small = basis.T @ apply(basis)
    lam, U = np.linalg.eigh(0.5 * (small + small.T))
    order = np.argsort(lam)[::-1][:rank]
    return basis @ U[:, order], np.clip(lam[order], 0.0, None)


class _Deformation:
    """``v = G W`` and the M-step solve for ``W``, exact or through ``G ~ Q diag(lam) Q^T``."""

    def __init__(self, Y, beta, lam, rank, memory_mb, normals=None):
        M = len(Y)
        self.normals = normals  # (M, 3) unit: the field is ``n_m (G w)_m``, a scalar kernel field along them
        if rank is None:
            rank = AUTO_RANK if M > AUTO_RANK_ABOVE else 0
        self.Y, self.lam = Y, lam
        self.low_rank = 0 < rank < M
        if self.low_rank:
            self.Q, self.eig = kernel_eigs(Y, beta, rank, memory_mb)
        else:
            self.G = gaussian_kernel(Y, beta)
        self.W = np.zeros((M, 1)) if normals is not None else np.zeros_like(Y)
        self.GW = np.zeros_like(Y)

    def solve(self, P1, PXt, sigma2_tilde):
        """New ``W`` from ``(d(P1) G + lambda sigma2~ I) W = PX~ - d(P1) Y`` (for a normal field the
        right side's part along each normal: the same M-step for one scalar column)."""
        B = PXt - P1[:, None] * self.Y
        if self.normals is not None:
            B = np.einsum("ij,ij->i", B, self.normals)[:, None]
        a = self.lam * sigma2_tilde
        if self.low_rank:
            # Woodbury: W = (B - d(P1) Q (a diag(1/eig) + Q^T d(P1) Q)^-1 Q^T B) / a
            Q, eig = self.Q, np.maximum(self.eig, 1e-12 * self.eig.max())
            inner = a * np.diag(1.0 / eig) + Q.T @ (P1[:, None] * Q)
            W = (B - P1[:, None] * (Q @ scipy.linalg.solve(inner, Q.T @ B, assume_a="pos"))) / a
            GW = Q @ (eig[:, None] * (Q.T @ W))
        else:
            # symmetric form: with d = sqrt(P1), W = d Z and (d G d + a I) Z = B / d
            d = np.sqrt(P1)
            rhs = np.divide(B, d[:, None], out=np.zeros_like(B), where=d[:, None] > 0)
            A = self.G * d[:, None] * d[None, :]
            A[np.diag_indices_from(A)] += a
            Z = scipy.linalg.cho_solve(scipy.linalg.cho_factor(A, lower=True, check_finite=False), rhs,
                                       check_finite=False)
            W = d[:, None] * Z
            GW = self.G @ W
        self.W = W
        self.GW = GW * self.normals if self.normals is not None else GW

    def interpolation_coefficients(self) -> np.ndarray:
        """Coefficients ``C`` with ``G(y, Y) C`` the field anywhere (``W``, or ``Q Q^T W`` low-rank)."""
        return self.Q @ (self.Q.T @ self.W) if self.low_rank else self.W

    def energy(self) -> float:
        """``tr(W^T G W)``."""
        GW = np.einsum("ij,ij->i", self.GW, self.normals)[:, None] if self.normals is not None else self.GW
        return float(np.sum(self.W * GW))


def normalise(P):
    """``(P - centre) / radius, centre, radius``: the points centred and scaled to unit RMS radius,
    the frame the registrations work in (a benchmark feeding other CPD codes uses it too)."""
    centre = P.mean(axis=0)
    radius = float(np.sqrt(np.mean(np.sum((P - centre) ** 2, axis=1))))
    if radius <= 0:
        raise ValueError("all points coincide: a point set needs some extent to register")
    return (P - centre) / radius, centre, radius


def _check(X, Y, w, max_iterations):
    X = as_points(X, "scan points", min_count=3)
    Y = as_points(Y, "reference points", min_count=3)
    if not (w == "auto" or (isinstance(w, (int, float, np.integer, np.floating)) and 0.0 <= w < 1.0)):
        raise ValueError(f"outlier weight w must be in [0, 1) or 'auto', got {w}")
    if max_iterations < 1:
        raise ValueError(f"max_iterations must be at least 1, got {max_iterations}")
    return X, Y


def _mixing_update(P1, Np, prior):
    """Relative mixing weights ``a_m = M alpha_m`` from the posterior: the MAP estimate under a
    symmetric Dirichlet prior, ``alpha_m = (P1_m + k) / (Np + M k)`` with ``k = prior Np / M``
    (pseudo-counts, so a centroid that lost its data can win it back)."""
    k = prior * Np / len(P1)
    return len(P1) * (P1 + k) / (Np + len(P1) * k)


def _iterate(X, Y, *, rigid, with_scale, nonrigid, w, beta, lam, rank, max_iterations, tolerance,
             memory_mb, initial=None, min_sigma=0.0, mixing="equal", step_tolerance=0.0,
             mixing_prior=MIXING_PRIOR, same_frame=False, normals=None):
    """The EM as a generator: yields ``(iteration, sigma2)`` after each iteration, returns the result.
    ``same_frame``: normalise the scan with the reference's centre and radius (the sets already in
    one frame, as for a field alone after a known similarity). ``normals`` (M, 3): the field moves
    each reference point along its unit normal only (module doc)."""
    X, Y = _check(X, Y, w, max_iterations)
    if mixing not in MIXINGS:
        raise ValueError(f"mixing must be one of {MIXINGS}, got {mixing!r}")
    if nonrigid and not (0 < beta < np.inf and 0 < lam < np.inf):
        raise ValueError(f"beta and lambda must be positive, got beta={beta}, lambda={lam}")
    Yn, cy, ry = normalise(Y)
    Xn, cx, rx = ((X - cy) / ry, cy, ry) if same_frame else normalise(X)
    N, D = Xn.shape
    M = len(Yn)
    s, R, t = 1.0, np.eye(D), np.zeros(D)
    if initial is not None:  # (scale, R, t) in input units -> normalised units
        s0, R, t0 = initial
        R = np.asarray(R, dtype=np.float64)
        s = float(s0) * ry / rx
        t = (float(s0) * R @ cy + np.asarray(t0) - cx) / rx
    if normals is not None:
        normals = as_points(normals, "reference normals")
        if normals.shape != Yn.shape:
            raise ValueError(f"normals must be one per reference point, {Yn.shape}, got {normals.shape}")
        normals = normals / np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-300)
    deform = _Deformation(Yn, beta, lam, rank, memory_mb, normals) if nonrigid else None
    TY = s * Yn @ R.T + t
    sigma2 = float(
        (M * np.sum(Xn * Xn) + N * np.sum(TY * TY) - 2.0 * Xn.sum(0) @ TY.sum(0)) / (D * M * N)
    )
    xx = np.einsum("ij,ij->i", Xn, Xn)
    floor = max(_MIN_SIGMA2, (float(min_sigma) / rx) ** 2)
    estimate_w = w == "auto"
    w_now = INITIAL_W if estimate_w else float(w)
    weights = None  # relative mixing weights a_m (None: equal)
    objective, converged, it = np.inf, False, 0
    for it in range(1, max_iterations + 1):
        post = e_step(Xn, TY, sigma2, w_now, memory_mb, correspondence=False, mixing=weights)
        Np = post.Np
        if Np <= 1e-12:
            raise NoOverlap("CPD lost every correspondence (all scan points became outliers); "
                             "are reference and scan roughly overlapping after normalisation?")
        energy = deform.energy() if nonrigid else 0.0
        new_objective = post.nll + (0.5 * lam * s * s * energy if nonrigid else 0.0)
        if rigid:
            Z = Yn + deform.GW if nonrigid else Yn
            mu_x = post.PX.sum(axis=0) / Np
            mu_z = post.P1 @ Z / Np
            A = post.PX.T @ Z - Np * np.outer(mu_x, mu_z)
            U, S, Vt = np.linalg.svd(A)
            C = np.ones(D)
            C[-1] = np.sign(np.linalg.det(U @ Vt)) or 1.0
            R = (U * C) @ Vt
            if with_scale:
                zz = float(post.P1 @ np.einsum("ij,ij->i", Z, Z) - Np * mu_z @ mu_z)
                s = float((S * C).sum() / (zz + (lam * sigma2 * energy if nonrigid else 0.0)))
            t = mu_x - s * R @ mu_z
        previous = TY
        if nonrigid:
            PXt = (post.PX - post.P1[:, None] * t) @ R / s
            deform.solve(post.P1, PXt, sigma2 / (s * s))
            TY = s * (Yn + deform.GW) @ R.T + t
        else:
            TY = s * Yn @ R.T + t
        resid = (post.Pt1 @ xx - 2.0 * np.sum(post.PX * TY) + post.P1 @ np.einsum("ij,ij->i", TY, TY))
        sigma2 = max(float(resid / (Np * D)), 0.0)
        if estimate_w:  # M-step of the uniform component's weight (clipped away from 0 and 1)
            w_now = float(np.clip(1.0 - Np / N, _W_RANGE[0], _W_RANGE[1]))
        if mixing == "estimated":
            weights = _mixing_update(post.P1, Np, mixing_prior)
        yield it, sigma2
        change = abs(new_objective - objective)
        step = float(np.sqrt(np.mean(np.sum((TY - previous) ** 2, axis=1))))
        if change <= tolerance * abs(new_objective) or sigma2 < _MIN_SIGMA2 or step < step_tolerance:
            converged = True
        objective = new_objective
        sigma2 = max(sigma2, floor)
        if converged:
            break
    final = e_step(Xn, TY, sigma2, w_now, memory_mb, mixing=weights)
    correspondence = _nearest_where_lost(final.best, final.best_p, Xn, TY)
    # back to input units: X = rx Xn + cx, Yn = (Y - cy) / ry
    scale = s * rx / ry
    v = ry * deform.GW if nonrigid else np.zeros_like(Y)
    translation = rx * t + cx - scale * R @ cy
    field = None
    if nonrigid:
        field = _Field(centres=Yn, coefficients=deform.interpolation_coefficients(), beta=float(beta),
                       centre=cy, radius=ry, along_normals=normals is not None)
    if rigid and nonrigid:
        scale, R, translation, v, split = separate_similarity(Y, v, scale, R, translation, return_split=True)
        field = dataclasses.replace(field, split=split)
    return CpdResult(
        scale=float(scale), rotation=R, translation=translation, displacement=v,
        transformed=rx * TY + cx, correspondence=correspondence, correspondence_probability=final.best_p,
        sigma2=float(sigma2 * rx * rx), iterations=it, converged=converged, objective=float(objective),
        outlier_weight=float(w_now), posterior_mass=final.P1, field=field,
    )


def _nearest_where_lost(best, best_p, X, TY) -> np.ndarray:
    """The E-step's ``argmax_n P_mn`` per centroid, and for a centroid whose posterior underflowed
    to 0 everywhere (far from every scan point once sigma2 is small) its nearest scan point: a
    defined answer that does not depend on the scan's point order (its probability stays 0)."""
    lost = best_p <= 0.0
    if not lost.any():
        return best
    out = best.copy()
    out[lost] = cKDTree(X).query(TY[lost])[1]
    return out


def separate_similarity(Y, v, scale, rotation, translation, weights=None, return_split=False):
    """The same motion ``s R (y + v) + t`` re-split so that ``v`` holds no similarity motion.

    ``s R (Y + v) + t`` is unchanged, but the best (least-squares, uniform weights) similarity
    mapping ``Y`` onto ``Y + v`` moves from ``v`` into ``(s, R, t)``. A smooth field can imitate a
    small rotation or scaling at almost no regularisation cost, so without this the split of a
    registration into "rigid" and "deformation" would be arbitrary; with it the deformation is the
    part of the motion that no similarity transform explains. Returns ``(s, R, t, v)``, and the
    similarity ``(s2, R2, t2)`` taken out of ``v`` when ``return_split``. ``weights`` (M,): fit the
    similarity on some points only (e.g. those with a counterpart in a partial scan).
    """
    from ..geometry.rigid import kabsch

    Y = np.asarray(Y, dtype=np.float64)
    moved = Y + v
    r2, t2, s2 = kabsch(Y, moved, weights=weights, with_scale=True)
    v_new = (moved - t2) @ r2 / s2 - Y
    out = (float(scale * s2), rotation @ r2, scale * rotation @ t2 + translation, v_new)
    return out + ((float(s2), r2, t2),) if return_split else out


def _drain(steps):
    """Run an EM generator to the end; its result."""
    while True:
        try:
            next(steps)
        except StopIteration as stop:
            return stop.value


def iter_rigid_cpd(X, Y, *, with_scale: bool = True, w=0.1, max_iterations: int = 150,
                   tolerance: float = 1e-5, min_sigma: float = 0.0, memory_mb: float = 128.0,
                   mixing: str = "equal", step_tolerance: float = 0.0, initial=None):
    """``rigid_cpd`` as a generator of ``(iteration, sigma2)`` that returns the ``CpdResult``."""
    return (yield from _iterate(X, Y, rigid=True, with_scale=with_scale, nonrigid=False, w=w, beta=1.0,
                                lam=1.0, rank=0, max_iterations=max_iterations, tolerance=tolerance,
                                memory_mb=memory_mb, min_sigma=min_sigma, mixing=mixing,
                                step_tolerance=step_tolerance, initial=initial))


def rigid_cpd(X, Y, **options) -> CpdResult:
    """Rigid (``with_scale``: similarity) CPD of reference ``Y`` onto scan ``X``.

    Options: ``with_scale=True``, ``w=0.1`` (outlier weight; ``"auto"``: estimated, module doc),
    ``max_iterations=150``, ``tolerance=1e-5`` (relative change of the objective),
    ``step_tolerance=0`` (also stop when the registered points move less than this RMS in an
    iteration, a share of the scan's RMS radius), ``min_sigma=0`` (scan units: a floor on the
    mixture's standard deviation), ``mixing="equal"`` (``"estimated"``: per-reference-point mixing
    weights), ``initial`` (``(s, R, t)`` to start from), ``memory_mb=128`` (E-step block size).
    """
    return _drain(iter_rigid_cpd(X, Y, **options))


def iter_nonrigid_cpd(X, Y, *, beta: float = 2.0, lam: float = 2.0, w=0.1, rank: int | None = None,
                      max_iterations: int = 150, tolerance: float = 1e-5, min_sigma: float = 0.0,
                      memory_mb: float = 128.0, mixing: str = "equal", step_tolerance: float = 0.0,
                      same_frame: bool = False, normals=None):
    """``nonrigid_cpd`` as a generator of ``(iteration, sigma2)`` that returns the ``CpdResult``."""
    return (yield from _iterate(X, Y, rigid=False, with_scale=False, nonrigid=True, w=w, beta=beta, lam=lam,
                                rank=rank, max_iterations=max_iterations, tolerance=tolerance,
                                memory_mb=memory_mb, min_sigma=min_sigma, mixing=mixing,
                                step_tolerance=step_tolerance, same_frame=same_frame, normals=normals))


def nonrigid_cpd(X, Y, **options) -> CpdResult:
    """Myronenko's nonrigid CPD ``T(y) = y + G W`` (in normalised coordinates, as his code, so the
    reported ``scale`` and ``translation`` are the ratio and offset of the two normalisations).

    Options: ``beta=2``, ``lam=2``, ``w=0.1``, ``rank`` (number of kernel eigenpairs; ``None``:
    exact up to ``AUTO_RANK_ABOVE`` points, ``AUTO_RANK`` above; ``0``: always exact),
    ``same_frame`` (normalise the scan with the reference's centre and radius: the sets already
    in one frame, so the field is the whole motion), ``normals`` (M, 3): the field moves each
    reference point along its normal only, ``v_m = n_m (G w)_m`` (one scalar kernel field: a
    surface fitted to a differently sampled surface has no data on sliding along it, and a free
    field there follows the sampling's density), and the options of ``rigid_cpd``.
    """
    return _drain(iter_nonrigid_cpd(X, Y, **options))


def iter_similarity_nonrigid_cpd(X, Y, *, beta: float = 0.5, lam: float = 10.0, w=0.1,
                                 rank: int | None = None, max_iterations: int = 150,
                                 tolerance: float = 1e-5, min_sigma: float = 0.0, memory_mb: float = 128.0,
                                 initial=None, mixing: str = "equal", step_tolerance: float = 0.0,
                                 normals=None):
    """``similarity_nonrigid_cpd`` as a generator: yields ``(stage, iteration, sigma2)`` with stage
    ``"rigid"`` (the similarity start) then ``"combined"``; returns the ``CpdResult``."""
    common = dict(w=w, max_iterations=max_iterations, tolerance=tolerance, memory_mb=memory_mb,
                  min_sigma=min_sigma, mixing=mixing, step_tolerance=step_tolerance)
    if initial is None:
        start = iter_rigid_cpd(X, Y, with_scale=True, **common)
        while True:
            try:
                it, sigma2 = next(start)
            except StopIteration as stop:
                r0 = stop.value
                break
            yield "rigid", it, sigma2
        initial = (r0.scale, r0.rotation, r0.translation)
    steps = _iterate(X, Y, rigid=True, with_scale=True, nonrigid=True, beta=beta, lam=lam, rank=rank,
                     initial=initial, normals=normals, **common)
    while True:
        try:
            it, sigma2 = next(steps)
        except StopIteration as stop:
            return stop.value
        yield "combined", it, sigma2


def similarity_nonrigid_cpd(X, Y, **options) -> CpdResult:
    """The combined model ``T(y) = s R (y + G W) + t`` with ``s, R, t, W`` in one EM (module doc).

    Options: those of ``rigid_cpd`` plus ``beta=0.5`` (kernel width, a fraction of the reference's
    RMS radius), ``lam=10`` (regularisation), ``rank`` (see ``nonrigid_cpd``) and ``initial``:
    ``(s, R, t)`` to start from; by default a similarity CPD finds it first. Started at the
    identity, the early, wide-variance iterations let the smooth field take up part of a large
    rotation, which the later ones cannot give back (the likelihood hardly depends on the split);
    the result is re-split by ``separate_similarity``. A ``min_sigma`` near the sampling spacing
    keeps the field from snapping reference points onto single scan points of a differently
    sampled scan, at the price of a smoothing bias (0 by default).
    """
    return _drain(iter_similarity_nonrigid_cpd(X, Y, **options))
