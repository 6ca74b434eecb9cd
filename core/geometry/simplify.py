"""Mesh simplification to a vertex budget without bpy: vertex clustering.

The paper simplifies every cropped face to about 2,000 vertices (Hoppe's mesh optimisation) so all
faces have one resolution. Inside Blender the Decimate modifier does this; the headless pipeline
uses vertex clustering (Rossignac-Borrel / Lindstrom): a grid of cubic cells, one representative
per occupied cell, triangles re-indexed and the collapsed ones dropped. It is fully vectorised
(an edge-collapse priority queue is a per-edge Python loop) and, because the representative of a
cell is the input vertex nearest the cell's mean, every output vertex is an input vertex: it lies
exactly on the scanned surface and per-vertex data follows through ``kept``. The cell size is found
by bisection so the vertex count lands within a few percent of the target.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .mesh import validate_mesh, remove_unreferenced


@dataclass(frozen=True)
class Simplified:
    """``vertices`` (K, 3), ``faces`` (L, 3), ``kept`` (K,) input index of each vertex, ``cell`` mm."""

    vertices: np.ndarray
    faces: np.ndarray
    kept: np.ndarray
    cell: float


def _cluster(v: np.ndarray, cell: float):
    cells = np.floor((v - v.min(axis=0)) / cell).astype(np.int64)
    size = cells.max(axis=0) + 1
    keys = (cells[:, 0] * size[1] + cells[:, 1]) * size[2] + cells[:, 2]
    _, label, counts = np.unique(keys, return_inverse=True, return_counts=True)
    return label.ravel(), counts


def simplify(vertices, faces, target_vertices: int = 2000, tolerance: float = 0.05) -> Simplified:
    """About ``target_vertices`` vertices (within ``tolerance``, relative) by vertex clustering.

    A mesh already at or below the target is returned unchanged (minus unreferenced vertices).
    """
    if isinstance(target_vertices, bool) or not isinstance(target_vertices, (int, np.integer)) or target_vertices < 4:
        raise ValueError(f"target_vertices must be an integer >= 4, got {target_vertices!r}")
    v0, f0 = validate_mesh(vertices, faces, "mesh")
    v, f, base = remove_unreferenced(v0, f0)
    if len(v) <= target_vertices:
        return Simplified(vertices=v, faces=f, kept=base, cell=0.0)
    # clustering on the vertices in lexicographic order of (x, y, z): the cell means' sums and the
    # nearest-to-mean ties then do not depend on the vertex order, so a renumbered mesh keeps the
    # same vertices (``core.registration.point_order`` is a layer above geometry)
    order = np.lexsort((v[:, 2], v[:, 1], v[:, 0]))
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    v, f, base = v[order], rank[f], base[order]
    extent = float(np.linalg.norm(v.max(axis=0) - v.min(axis=0)))
    lo, hi = 1e-4 * extent, extent  # cell sizes giving too many / too few clusters
    cell = hi
    for _ in range(40):
        cell = np.sqrt(lo * hi)
        count = len(_cluster(v, cell)[1])
        if abs(count - target_vertices) <= tolerance * target_vertices:
            break
        lo, hi = (cell, hi) if count > target_vertices else (lo, cell)
    label, counts = _cluster(v, cell)
    k = len(counts)
    mean = np.zeros((k, 3))
    np.add.at(mean, label, v)
    mean /= counts[:, None]
    dist = np.linalg.norm(v - mean[label], axis=1)
    order = np.lexsort((dist, label))  # per cluster, nearest-to-mean first
    first = order[np.r_[True, label[order][1:] != label[order][:-1]]]
    rep = np.empty(k, dtype=np.int64)
    rep[label[first]] = first
    nf = label[f]
    ok = (nf[:, 0] != nf[:, 1]) & (nf[:, 1] != nf[:, 2]) & (nf[:, 0] != nf[:, 2])
    nf = nf[ok]
    # each triangle from its smallest corner (orientation kept), one per corner triple: the first of
    # the sorted rows, so the triangles, their order and which of two opposite ones stays do not
    # depend on the face order
    nf = np.unique(np.take_along_axis(nf, (np.argmin(nf, axis=1)[:, None] + np.arange(3)) % 3, axis=1), axis=0)
    _, unique_rows = np.unique(np.sort(nf, axis=1), axis=0, return_index=True)
    nf = nf[unique_rows]
    sv, sf, used = remove_unreferenced(v[rep], nf)
    return Simplified(vertices=sv, faces=sf, kept=base[rep[used]], cell=float(cell))
