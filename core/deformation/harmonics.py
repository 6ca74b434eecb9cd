"""Mesh Laplacians and manifold harmonics: the spectral low-pass split X = X_L + X_H.

A Laplacian here is a pair ``(K, M)``: a sparse symmetric positive semi-definite stiffness
matrix ``K`` (``K_ij = -w_ij`` on edges, ``K_ii = sum_j w_ij``, i.e. minus the paper's
``L``) and a diagonal mass matrix ``M``. The manifold-harmonic bases (MHB) are the
eigenvectors of ``K h = lambda M h`` with the smallest eigenvalues, normalised so that
``H^T M H = I``; the manifold-harmonic transform of a per-vertex signal ``X`` is
``H^T M X`` and its inverse ``H c``.

Weights (``weight=``):

- ``"uniform"``:   ``w_ij = 1`` (graph Laplacian), ``M = I``.
- ``"distance"``:  ``w_ij = 1 / |x_i - x_j|``, ``M = I``.
- ``"cotangent"``: ``w_ij = (cot a_ij + cot b_ij) / 2``, ``M = I``.
- ``"symmetric"``: Vallet and Lévy's symmetric weight
  ``w_ij = (cot a_ij + cot b_ij) / (2 sqrt(A_i A_j))`` with ``A`` the mixed Voronoi areas
  (Meyer et al. 2003). The symmetric matrix ``D^-1/2 Q D^-1/2`` (``Q`` cotangent, ``D = diag(A)``)
  has eigenvectors ``h``; "mapping them to the canonical basis" ``H = D^-1/2 h`` gives the
  solutions of ``Q H = lambda D H``, which is what is solved here (same eigenpairs, better
  conditioned). Its eigenvalues approximate the Laplace-Beltrami spectrum: ``l(l+1)/r^2``
  on a sphere of radius ``r``.

Interpretations of the garbled paper text: its diagonal "L_ii = -sum w_ij" is taken from
Vallet and Lévy (``-sum_j (cot a_ij + cot b_ij) / (2 A_i)``, so constants stay in the
null space and a low-pass keeps a shape's position); the factor 1/2 is included so the
eigenvalues are the geometric ones (it does not change the bases); the "distance weight"
is the inverse edge length. The three non-symmetric weights use the plain graph problem
(``M = I``): they are the paper's "filtering without manifold harmonics".

Boundaries need no special case: a boundary edge has one opposite angle. Vertices no
triangle uses make ``M`` singular and are rejected; a mesh in ``c`` pieces has ``c`` zero
eigenvalues (one constant per piece), so a low-pass needs at least ``c`` bases.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
import scipy.sparse as sp
import scipy.sparse.csgraph
import scipy.sparse.linalg

from ..geometry.mesh import referenced_vertices, validate_mesh
from .options import DEFAULTS, WEIGHTS


# Above this share of the vertex count, a dense eigensolver is faster than Lanczos.
_DENSE_FRACTION = 0.2
_DENSE_MAX_VERTICES = 600
# The dense solver holds about four N x N float64 matrices (stiffness, mass, LAPACK's copies);
# above this it is refused rather than let a large scan exhaust the memory.
_DENSE_MAX_BYTES = 2 * 2**30


def _corner_cotangents(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(M, 3) cotangent of the angle at each triangle corner; 0 for degenerate triangles."""
    cot = np.zeros(faces.shape, dtype=np.float64)
    for k in range(3):
        o = vertices[faces[:, k]]
        u = vertices[faces[:, (k + 1) % 3]] - o
        v = vertices[faces[:, (k + 2) % 3]] - o
        cross = np.linalg.norm(np.cross(u, v), axis=1)
        dot = np.einsum("ij,ij->i", u, v)
        ok = cross > 1e-12 * np.maximum(np.einsum("ij,ij->i", u, u), 1e-300)
        cot[ok, k] = dot[ok] / cross[ok]
    return cot


def mixed_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Mixed Voronoi area of every vertex (N,) (Meyer, Desbrun, Schröder, Barr 2003).

    Non-obtuse triangles give each corner its Voronoi share; an obtuse triangle gives half its
    area to the obtuse corner and a quarter to each other corner. The areas sum to the mesh area.
    """
    v, f = vertices, faces
    cot = _corner_cotangents(v, f)
    e2 = np.stack(
        [np.sum((v[f[:, (k + 1) % 3]] - v[f[:, (k + 2) % 3]]) ** 2, axis=1) for k in range(3)], axis=1
    )  # e2[:, k] = squared length of the edge opposite corner k
    area = 0.5 * np.linalg.norm(np.cross(v[f[:, 1]] - v[f[:, 0]], v[f[:, 2]] - v[f[:, 0]]), axis=1)
    # Voronoi share of corner k: (|e_{k+1}|^2 cot_{k+1} + |e_{k+2}|^2 cot_{k+2}) / 8
    voronoi = np.stack(
        [(e2[:, (k + 1) % 3] * cot[:, (k + 1) % 3] + e2[:, (k + 2) % 3] * cot[:, (k + 2) % 3]) / 8.0
         for k in range(3)], axis=1
    )
    obtuse = cot < 0  # cot < 0 <=> angle > 90 degrees
    any_obtuse = obtuse.any(axis=1)
    share = np.where(any_obtuse[:, None], np.where(obtuse, 0.5, 0.25) * area[:, None], voronoi)
    out = np.zeros(len(v))
    np.add.at(out, f.ravel(), share.ravel())
    return out


def _edge_weights(vertices, faces, weight):
    """Symmetric (N, N) sparse matrix of the edge weights ``w_ij`` (zero diagonal)."""
    n = len(vertices)
    i = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    j = np.concatenate([faces[:, 2], faces[:, 0], faces[:, 1]])
    if weight in ("cotangent", "symmetric"):
        # the edge opposite corner k gets 0.5 * cot(angle at k); both triangles of an edge add up
        w = 0.5 * _corner_cotangents(vertices, faces).T.ravel()
        W = sp.coo_matrix((w, (i, j)), shape=(n, n)).tocsr()
        return W + W.T
    # uniform / distance: one entry per unique edge, whatever the number of triangles
    pairs = np.unique(np.sort(np.stack([i, j], axis=1), axis=1), axis=0)
    if weight == "uniform":
        w = np.ones(len(pairs))
    else:
        length = np.linalg.norm(vertices[pairs[:, 0]] - vertices[pairs[:, 1]], axis=1)
        if (length <= 0).any():
            raise ValueError(
                f"mesh has {int((length <= 0).sum())} zero-length edge(s): the distance weight is undefined"
            )
        w = 1.0 / length
    W = sp.coo_matrix((w, (pairs[:, 0], pairs[:, 1])), shape=(n, n)).tocsr()
    return W + W.T


def laplacian(vertices, faces, weight: str = DEFAULTS.weight) -> tuple[sp.csr_matrix, sp.dia_matrix]:
    """``(K, M)``: stiffness (positive semi-definite, rows sum to 0) and diagonal mass.

    ``-K`` is the paper's ``L`` for the weight; the generalised problem ``K h = l M h`` with
    ``weight="symmetric"`` is the one of Vallet and Lévy's symmetric Laplacian (module doc).
    Raises ValueError for an unknown weight, bad mesh arrays or vertices no triangle uses.
    """
    if weight not in WEIGHTS:
        raise ValueError(f"unknown Laplacian weight {weight!r}; choose one of {', '.join(WEIGHTS)}")
    v, f = validate_mesh(vertices, faces)
    used = referenced_vertices(f, len(v))
    if not used.all():
        raise ValueError(
            f"mesh has {int((~used).sum())} isolated vertice(s) that no triangle uses: the Laplacian "
            "is singular there; remove them first (core.geometry.mesh.remove_unreferenced)"
        )
    W = _edge_weights(v, f, weight)
    K = (sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W).tocsr()
    if weight == "symmetric":
        area = mixed_areas(v, f)
        if (area <= 0).any():
            raise ValueError(f"{int((area <= 0).sum())} vertice(s) have zero area (only degenerate triangles)")
        M = sp.diags(area)
    else:
        M = sp.identity(len(v), format="dia")
    return K, M


def connected_components(faces, vertex_count: int) -> tuple[int, np.ndarray]:
    """``(count, label per vertex)`` of the mesh's edge-connected pieces."""
    f = np.asarray(faces)
    i = np.concatenate([f[:, 0], f[:, 1], f[:, 2]])
    j = np.concatenate([f[:, 1], f[:, 2], f[:, 0]])
    g = sp.coo_matrix((np.ones(len(i)), (i, j)), shape=(vertex_count, vertex_count))
    return scipy.sparse.csgraph.connected_components(g, directed=False)


@dataclass(frozen=True)
class ManifoldHarmonics:
    """The first ``S`` manifold-harmonic bases of a mesh.

    ``eigenvalues`` (S,) ascending; ``bases`` (N, S) with ``bases.T @ diag(mass) @ bases = I``;
    ``mass`` (N,) the diagonal of ``M``; ``components`` the number of connected pieces
    (= the number of zero eigenvalues).
    """

    eigenvalues: np.ndarray
    bases: np.ndarray
    mass: np.ndarray
    weight: str
    components: int

    @property
    def count(self) -> int:
        return self.bases.shape[1]

    def transform(self, signal) -> np.ndarray:
        """Spectral coefficients (S, ...) of a per-vertex signal (N,) or (N, C): ``H^T M X``."""
        x = self._signal(signal)
        return self.bases.T @ (self.mass.reshape((-1,) + (1,) * (x.ndim - 1)) * x)

    def inverse(self, coefficients) -> np.ndarray:
        """The per-vertex signal of spectral coefficients (k, ...) using the first k bases."""
        c = np.asarray(coefficients, dtype=np.float64)
        if c.shape[0] > self.count:
            raise ValueError(f"{c.shape[0]} coefficients given, but only {self.count} bases exist")
        return self.bases[:, : c.shape[0]] @ c

    def low_pass(self, signal, count: int | None = None) -> np.ndarray:
        """The signal reconstructed from its first ``count`` (default all) frequencies."""
        k = self.count if count is None else int(count)
        if not 1 <= k <= self.count:
            raise ValueError(f"low-pass needs 1..{self.count} bases, got {k}")
        if k < self.components:
            raise ValueError(
                f"{k} bases cannot represent a mesh in {self.components} disconnected pieces "
                f"(each needs its own constant basis): use at least {self.components} bases"
            )
        return self.inverse(self.transform(signal)[:k])

    def split(self, signal, count: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(X_L, X_H)`` with ``X_L`` the low-pass with ``count`` bases and ``X_H = X - X_L``."""
        x = self._signal(signal)
        low = self.low_pass(x, count)
        return low, x - low

    def _signal(self, signal) -> np.ndarray:
        x = np.asarray(signal, dtype=np.float64)
        if x.shape[0] != self.bases.shape[0]:
            raise ValueError(f"signal has {x.shape[0]} values, the mesh has {self.bases.shape[0]} vertices")
        return x


def manifold_harmonics(vertices, faces, count: int, weight: str = DEFAULTS.weight) -> ManifoldHarmonics:
    """The ``count`` lowest-frequency manifold-harmonic bases of a triangle mesh.

    Sparse shift-invert Lanczos (``eigsh`` with a small negative shift, so ``K - sigma M`` is
    positive definite even though ``K`` is singular) for few bases; a dense generalised
    eigensolver when ``count`` is a large share of the vertex count (eigsh needs
    ``count < N``, and is slower there). Raises ValueError when ``count`` exceeds the vertex
    count or the mesh cannot carry a Laplacian.
    """
    if isinstance(count, bool) or not isinstance(count, (int, np.integer, float, np.floating)) \
            or not float(count).is_integer():
        raise ValueError(f"the number of bases must be a whole number, got {count!r}")
    count = int(count)
    if count < 1:
        raise ValueError(f"the number of bases must be at least 1, got {count}")
    K, M = laplacian(vertices, faces, weight)
    n = K.shape[0]
    if count > n:
        raise ValueError(f"{count} bases requested, but a mesh of {n} vertices has only {n}")
    mass = M.diagonal().copy()
    components, _ = connected_components(np.asarray(faces), n)
    dense = count >= _DENSE_FRACTION * n or n <= _DENSE_MAX_VERTICES
    if dense and 4 * 8 * n * n > _DENSE_MAX_BYTES:
        raise ValueError(
            f"{count} bases of a {n}-vertex mesh need the dense eigensolver (about {4 * 8 * n * n / 1e9:.1f} GB "
            f"of memory): use fewer than {int(np.ceil(_DENSE_FRACTION * n))} bases (the sparse solver) "
            f"or a simplified mesh")
    if dense:
        vals, vecs = scipy.linalg.eigh(K.toarray(), np.diag(mass), subset_by_index=[0, count - 1])
    else:
        # Lanczos can miss copies of a repeated eigenvalue (symmetric meshes): ask for a few
        # extra pairs with a generous Krylov space and keep the lowest ``count``
        scale = float(np.mean(K.diagonal() / mass))
        k = min(n - 2, count + 8)
        vals, vecs = scipy.sparse.linalg.eigsh(
            K, k=k, M=M.tocsc(), sigma=-1e-5 * scale, which="LM", tol=1e-10,
            ncv=min(n - 1, max(2 * k + 1, k + 32)),
        )
    order = np.argsort(vals)[:count]
    vals, vecs = vals[order], vecs[:, order]
    # M-orthonormalise explicitly (eigsh returns M-orthogonal vectors; repeated eigenvalues may
    # come back slightly mixed, and the sign is fixed so results are reproducible)
    norms = np.sqrt(np.einsum("ij,i,ij->j", vecs, mass, vecs))
    vecs = vecs / norms
    signs = np.sign(vecs[np.argmax(np.abs(vecs), axis=0), np.arange(count)])
    vecs = vecs * signs
    return ManifoldHarmonics(
        eigenvalues=np.clip(vals, 0.0, None), bases=vecs, mass=mass, weight=weight, components=int(components)
    )


def low_pass(vertices, faces, signal, count: int, weight: str = DEFAULTS.weight) -> np.ndarray:
    """Per-vertex ``signal`` (coordinates, colours ...) reconstructed from ``count`` bases."""
    return manifold_harmonics(vertices, faces, count, weight).low_pass(signal, count)
