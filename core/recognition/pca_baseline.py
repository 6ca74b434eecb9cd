"""The PCA ("eigenface" on depth) baseline of the partial-ICP paper.

Each aligned, cropped face becomes a depth image on a fixed x-y grid (``depth_image``), holes
filled from the nearest covered cell, restricted to the crop ellipse; the vectors are centred and
projected onto the first ``n_components`` principal axes (40 in the paper); a probe's score
against a gallery face is the Euclidean distance between their projections (nearest neighbour
= rank 1).

The paper does not say which faces trained its PCA; that 40 eigenvectors held 96.46 % (not 100 %)
of the energy with 40 gallery faces means more faces than the gallery were used. ``fit_pca``
takes whatever training set the caller chooses (the expression experiment uses every scan,
which needs no labels).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.distance import cdist

from ..geometry.depth_image import DepthGrid, depth_image, fill_holes


@dataclass(frozen=True)
class DepthFeatures:
    """Depth-image vectors of several faces over the same cells.

    ``vectors`` (n, D) hold the filled depth at the ``mask`` cells; ``coverage`` (n,) is the
    fraction of those cells a triangle really covered (the rest was filled).
    """

    vectors: np.ndarray
    coverage: np.ndarray
    grid: DepthGrid
    mask: np.ndarray


def depth_features(meshes, grid: DepthGrid = DepthGrid(), mask: np.ndarray | None = None) -> DepthFeatures:
    """Depth vectors of ``meshes`` (a sequence of ``(vertices, faces)``, already aligned and cropped).

    ``mask`` (H, W) bool selects the cells used (default: the paper's crop ellipse).
    """
    if mask is None:
        mask = grid.ellipse_mask()
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != grid.shape or not mask.any():
        raise ValueError(f"mask must be a non-empty {grid.shape} boolean image, got {mask.shape}")
    vectors, coverage = [], []
    for k, (v, f) in enumerate(meshes):
        img = depth_image(v, f, grid)
        covered = ~np.isnan(img[mask])
        if not covered.any():
            raise ValueError(f"face {k} covers none of the depth-image cells (is it aligned and cropped?)")
        vectors.append(fill_holes(img)[mask])
        coverage.append(covered.mean())
    if not vectors:
        raise ValueError("no faces given")
    return DepthFeatures(np.array(vectors), np.array(coverage), grid, mask)


@dataclass(frozen=True)
class DepthPca:
    """A fitted PCA: ``mean`` (D,), orthonormal ``components`` (k, D), ``energy`` = fraction of the
    training variance the k components hold."""

    mean: np.ndarray
    components: np.ndarray
    energy: float

    def project(self, vectors) -> np.ndarray:
        """Coefficients (n, k) of ``vectors`` (n, D) in the principal subspace."""
        x = np.asarray(vectors, dtype=np.float64)
        if x.ndim != 2 or x.shape[1] != self.mean.shape[0]:
            raise ValueError(f"vectors must have shape (n, {self.mean.shape[0]}), got {x.shape}")
        return (x - self.mean) @ self.components.T


def fit_pca(vectors, n_components: int = 40) -> DepthPca:
    """PCA of training ``vectors`` (n, D) by SVD; keeps ``min(n_components, n - 1)`` components."""
    x = np.asarray(vectors, dtype=np.float64)
    if x.ndim != 2 or x.shape[0] < 2:
        raise ValueError(f"PCA needs at least 2 training vectors as an (n, D) array, got shape {x.shape}")
    if n_components < 1:
        raise ValueError(f"n_components must be >= 1, got {n_components}")
    mean = x.mean(axis=0)
    _, s, vt = np.linalg.svd(x - mean, full_matrices=False)
    k = min(n_components, x.shape[0] - 1)
    var = s**2
    energy = float(var[:k].sum() / var.sum()) if var.sum() > 0 else 1.0
    return DepthPca(mean=mean, components=vt[:k], energy=energy)


def pca_scores(pca: DepthPca, probe_vectors, gallery_vectors) -> np.ndarray:
    """(P, G) Euclidean distances between probe and gallery projections (lower = better)."""
    return cdist(pca.project(probe_vectors), pca.project(gallery_vectors))
