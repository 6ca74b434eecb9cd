"""Where a reference and a scan both exist, and the helpers that let the EM run on part of them.

A range scan sees a face from the front: the sides, under the chin and the inside of holes are
missing, so many reference vertices have no counterpart, and a scan may hold surface the
reference lacks (neck, hair). ``counterparts`` marks, after a first similarity, the vertices of
one mesh whose closest point on the other lies inside it (not on its open border) and near it;
the registrations then fit only those (the "correspondence restricted to where both exist").

``voxel_subsample`` picks the points the EM runs on (order-independent, so any vertex order gives
the same answer) and ``harmonic_extension`` carries a field found on the overlap to the vertices
without a counterpart (the smoothest continuation: the graph Laplacian's Dirichlet problem).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg

from ..geometry.mesh import edges, remove_unreferenced, submesh
from . import harmonics

MIN_PIECE_FRACTION = 0.02  # pieces of an overlap with fewer vertices than this share are dropped
NEAR_FRACTION = 0.1  # a counterpart lies within this share of the other surface's RMS radius
REJECT_SIGMAS = 2.5  # point-to-plane pairs beyond this many robust standard deviations are left out
MIN_PAIRS = 7  # fewer pairs than this cannot fix a similarity with a field's correction


def rms_radius(points) -> float:
    p = np.asarray(points, dtype=np.float64)
    return float(np.sqrt(np.mean(np.sum((p - p.mean(axis=0)) ** 2, axis=1))))


def counterparts(points, surface, near: float) -> np.ndarray:
    """(N,) bool: the point's closest point on ``surface`` (a ``core.geometry.surface.Surface``)
    is within ``near`` and not on the surface's open border (beyond the border the other mesh
    has nothing to match)."""
    closest, dist, tri = surface.closest_points(np.asarray(points, dtype=np.float64))
    return counterparts_from(surface, closest, dist, tri, near)


def counterparts_from(surface, closest, dist, tri, near) -> np.ndarray:
    """``counterparts`` from closest points already found (``surface.closest_points``)."""
    from .deformation import _barycentric

    f = surface.faces[tri]
    v = surface.vertices
    bary = _barycentric(closest, v[f[:, 0]], v[f[:, 1]], v[f[:, 2]])
    return (dist <= near) & ~surface.on_border(tri, bary[:, 1], bary[:, 2])


def plane_pairs(points, surface, near: float, floor: float):
    """``(closest, normals, residuals, use)`` of ``points`` (N, 3) against ``surface``: the closest
    points, the surface normals there, the point-to-plane residuals along them, and the pairs a
    point-to-plane fit should use — those with a counterpart (``counterparts_from``) whose residual
    lies within ``REJECT_SIGMAS`` robust standard deviations (1.4826 MAD) of the median, or within
    ``floor`` (noise-free data). ``use`` has fewer than ``MIN_PAIRS`` entries when too few remain."""
    closest, dist, tri, normals = surface.closest_points_and_normals(points)
    use = counterparts_from(surface, closest, dist, tri, near)
    r = np.einsum("ij,ij->i", points - closest, normals)
    if use.sum() >= MIN_PAIRS:
        mad = 1.4826 * np.median(np.abs(r[use] - np.median(r[use])))
        use &= np.abs(r) <= max(REJECT_SIGMAS * mad, floor)
    return closest, normals, r, use


def largest_pieces(vertices, faces, mask) -> np.ndarray:
    """Vertex indices of the triangles whose three corners are in ``mask``, without pieces smaller
    than ``MIN_PIECE_FRACTION`` of them (a few stray matches across a hole)."""
    f = np.asarray(faces)
    keep = np.asarray(mask, bool)[f].all(axis=1)
    if not keep.any():
        return np.zeros(0, dtype=np.int64)
    _, f2, kept = submesh(vertices, f, keep)
    count, labels = harmonics.connected_components(f2, len(kept))
    if count > 1:
        sizes = np.bincount(labels)
        big = sizes >= max(3, MIN_PIECE_FRACTION * len(kept))
        if not big.any():
            big = sizes == sizes.max()
        kept = kept[big[labels]]
    return kept


def sub_mesh(vertices, faces, kept):
    """The mesh on vertex indices ``kept`` (triangles with all corners kept), and the kept
    indices it really uses (``remove_unreferenced``)."""
    inside = np.zeros(len(vertices), bool)
    inside[kept] = True
    v, f, used = submesh(vertices, faces, inside[np.asarray(faces)].all(axis=1))
    v, f, used2 = remove_unreferenced(v, f)
    return v, f, used[used2]


def voxel_subsample(points, count: int) -> np.ndarray:
    """Sorted indices of about ``count`` points spread evenly: one per cell of a cubic grid (the
    point nearest its cell's centre, ties by coordinates), the cell size searched so that about
    ``count`` cells are occupied. All indices when there are at most ``count`` points. Depends on
    the points' positions only, never on their order."""
    p = np.asarray(points, dtype=np.float64)
    if count <= 0 or len(p) <= count:
        return np.arange(len(p))
    lo = p.min(axis=0)
    size = float(np.sqrt(np.prod(np.sort(np.ptp(p, axis=0))[1:]) / count))  # a surface: area / count
    best = None
    for _ in range(40):
        cell = np.floor((p - lo) / size).astype(np.int64)
        d2 = np.sum((p - lo - (cell + 0.5) * size) ** 2, axis=1)
        order = np.lexsort((p[:, 2], p[:, 1], p[:, 0], d2, cell[:, 2], cell[:, 1], cell[:, 0]))
        c = cell[order]
        first = np.r_[True, np.any(c[1:] != c[:-1], axis=1)]
        best = np.sort(order[first])
        if len(best) > 1.1 * count:
            size *= 1.05
        elif len(best) < 0.9 * count:
            size /= 1.05
        else:
            break
    return best


def harmonic_extension(vertices, faces, values, known) -> np.ndarray:
    """``values`` (N, C) kept on the ``known`` vertices and continued to the others by the graph
    Laplacian's Dirichlet problem ``(L v)_u = 0`` (each unknown vertex the mean of its
    neighbours); a piece that touches no known vertex gets zero (a small mass term)."""
    v = np.array(values, dtype=np.float64)
    known = np.asarray(known, bool)
    unknown = np.flatnonzero(~known)
    if len(unknown) == 0:
        return v
    e = edges(faces)
    n = len(vertices)
    W = sp.coo_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n)).tocsr()
    L = (sp.diags(np.asarray(W.sum(axis=1)).ravel()) - W).tocsr()
    L_uu = L[unknown][:, unknown] + sp.identity(len(unknown)) * 1e-6
    rhs = -(L[unknown][:, np.flatnonzero(known)] @ v[known])
    v[unknown] = scipy.sparse.linalg.spsolve(L_uu.tocsc(), rhs).reshape(len(unknown), -1)
    return v
