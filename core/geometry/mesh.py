"""Triangle-mesh basics shared by every algorithm: validation, normals, areas, sub-meshes.

A mesh is a pair of arrays: ``vertices`` (N, 3) float64 in millimetres and ``faces``
(M, 3) int32/int64 vertex indices. Functions take and return plain arrays (no mesh class),
so they compose with numpy and with the Blender bridge without conversions.
"""

from __future__ import annotations

import numpy as np

from ..errors import BadMesh


MAX_COORDINATE = 1e50  # beyond, the fourth powers geometry needs (areas squared) overflow float64


def as_points(points, name: str = "points", min_count: int = 1) -> np.ndarray:
    """``points`` as a finite (N, 3) float64 array with coordinates within ``MAX_COORDINATE``,
    or a ValueError naming what is wrong."""
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise BadMesh(f"{name} must have shape (N, 3), got {arr.shape}")
    if arr.shape[0] < min_count:
        raise BadMesh(f"{name} needs at least {min_count} points, got {arr.shape[0]}")
    if not np.isfinite(arr).all():
        bad = int((~np.isfinite(arr)).any(axis=1).sum())
        raise BadMesh(f"{name} has {bad} point(s) with NaN or infinite coordinates")
    if arr.size and np.abs(arr).max() > MAX_COORDINATE:
        bad = int((np.abs(arr) > MAX_COORDINATE).any(axis=1).sum())
        raise BadMesh(f"{name} has {bad} point(s) with coordinates beyond {MAX_COORDINATE:g} in size: "
                      f"no scan spans that far, and products of such numbers overflow")
    return arr


FACE_SIZE_MM = (150.0, 300.0)  # how far a face (forehead to chin, cheek to cheek) spans
_METRES_BELOW = 5.0  # a face (0.15-0.3) or a whole body (2) in metres
_MICROMETRES_ABOVE = 20_000.0


def check_millimetres(vertices, name: str = "mesh") -> float:
    """The mesh's extent (the largest 1st-99th percentile range of a coordinate, so a few stray
    vertices do not count) when it fits a face measured in millimetres; else a BadMesh (a ValueError) saying
    which unit the size looks like (metres or 1/1000 mm): one unit here is one millimetre.

    The scripts and operators call it on every face they are given; the algorithms' own limits
    (sphere radii, ICP's overlap, the crop ellipse) are in millimetres.
    """
    v = as_points(vertices, f"{name} vertices")
    lo, hi = np.percentile(v, [1.0, 99.0], axis=0)
    extent = float(np.max(hi - lo))
    span = f"{FACE_SIZE_MM[0]:g}-{FACE_SIZE_MM[1]:g} mm"
    if extent < _METRES_BELOW:
        raise BadMesh(
            f"{name} is {extent:.3g} units across, where a face spans about {span}: its size looks like "
            f"metres. One unit here is one millimetre; scale the mesh by 1000 first")
    if extent > _MICROMETRES_ABOVE:
        raise BadMesh(
            f"{name} is {extent:.3g} units across, where a face spans about {span}: its size looks like "
            f"1/1000 mm (micrometres). One unit here is one millimetre; scale the mesh by 0.001 first")
    return extent


def validate_mesh(vertices, faces, name: str = "mesh") -> tuple[np.ndarray, np.ndarray]:
    """Checked copies of a triangle mesh: finite (N, 3) float64 vertices, (M, 3) int64 faces.

    Raises ValueError for wrong shapes, non-finite coordinates, no faces or indices out of range.
    """
    v = as_points(vertices, f"{name} vertices", min_count=3)
    f = np.asarray(faces)
    if f.ndim != 2 or f.shape[1] != 3:
        raise BadMesh(f"{name} faces must have shape (M, 3), got {f.shape}")
    if f.shape[0] == 0:
        raise BadMesh(f"{name} has no triangles")
    if not np.issubdtype(f.dtype, np.integer):
        if not np.all(np.mod(f, 1) == 0):
            raise BadMesh(f"{name} faces must hold integer vertex indices")
    f = f.astype(np.int64)
    if f.min() < 0 or f.max() >= len(v):
        raise BadMesh(
            f"{name} faces index vertices 0..{int(f.max())}, but there are only {len(v)} vertices"
        )
    return v, f


def row_norms(x: np.ndarray) -> np.ndarray:
    """Euclidean length of each row of ``x`` (K, 3): ``np.linalg.norm(x, axis=1)`` bit for bit (the
    same sums in the same order), in a sixth of the time (numpy reduces a 3-wide axis slowly)."""
    out = x[:, 0] * x[:, 0]
    out += x[:, 1] * x[:, 1]
    out += x[:, 2] * x[:, 2]
    return np.sqrt(out, out=out)


def _cross_and_norm(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    a, b, c = (vertices[faces[:, k]] for k in range(3))
    cross = np.cross(b - a, c - a)
    return cross, row_norms(cross)


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Area of every triangle (M,)."""
    return 0.5 * _cross_and_norm(vertices, faces)[1]


def face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """Unit normal of every triangle (M, 3), right-hand rule; zero for degenerate triangles."""
    cross, norm = _cross_and_norm(vertices, faces)
    out = np.zeros_like(cross)
    ok = norm > 0
    out[ok] = cross[ok] / norm[ok, None]
    return out


def vertex_normals(vertices: np.ndarray, faces: np.ndarray, face_cross: np.ndarray | None = None) -> np.ndarray:
    """Area-weighted unit vertex normals (N, 3); zero for vertices no triangle uses.
    ``face_cross`` (M, 3): the triangles' ``(b - a) x (c - a)`` when the caller has them already."""
    from .index_kernel import vertex_normal_sums

    cross = _cross_and_norm(vertices, faces)[0] if face_cross is None else face_cross
    # per-vertex sums over the triangles in face order (corner 0's, then 1's, then 2's), whatever
    # the vertex order; compiled: numpy needs a bincount per coordinate and a normalisation pass
    faces = np.ascontiguousarray(faces, dtype=np.int64)
    if faces.size and (faces.min() < 0 or faces.max() >= len(vertices)):  # (the kernel does not check)
        raise BadMesh(f"faces index vertices {int(faces.min())}..{int(faces.max())}, but there are {len(vertices)} vertices")
    return vertex_normal_sums(faces, np.ascontiguousarray(cross, dtype=np.float64), len(vertices))


def referenced_vertices(faces: np.ndarray, vertex_count: int) -> np.ndarray:
    """Boolean mask (N,) of the vertices some triangle uses."""
    used = np.zeros(vertex_count, dtype=bool)
    used[np.asarray(faces).ravel()] = True
    return used


def submesh(
    vertices: np.ndarray, faces: np.ndarray, face_mask: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The triangles selected by ``face_mask`` with unreferenced vertices dropped.

    Returns ``(vertices, faces, kept_vertex_indices)`` where ``kept_vertex_indices`` maps each
    new vertex to its index in the input (so per-vertex data can follow the crop).
    """
    kept_faces = np.asarray(faces)[np.asarray(face_mask, dtype=bool)]
    kept = np.flatnonzero(referenced_vertices(kept_faces, len(vertices)))
    remap = np.full(len(vertices), -1, dtype=np.int64)
    remap[kept] = np.arange(len(kept))
    return np.asarray(vertices)[kept], remap[kept_faces], kept


def remove_unreferenced(
    vertices: np.ndarray, faces: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Drop vertices no triangle uses; returns ``(vertices, faces, kept_vertex_indices)``."""
    return submesh(vertices, faces, np.ones(len(faces), dtype=bool))


def edges(faces: np.ndarray) -> np.ndarray:
    """Unique undirected edges (E, 2), each as (low, high) vertex index."""
    f = np.asarray(faces)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    return np.unique(e, axis=0)


def boundary_edges(faces: np.ndarray) -> np.ndarray:
    """Edges used by exactly one triangle (B, 2): the mesh's open borders."""
    f = np.asarray(faces)
    e = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    e.sort(axis=1)
    uniq, counts = np.unique(e, axis=0, return_counts=True)
    return uniq[counts == 1]


def mean_edge_length(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Mean length of the unique edges: the mesh's resolution in its units."""
    e = edges(faces)
    return float(row_norms(vertices[e[:, 0]] - vertices[e[:, 1]]).mean())


def vertex_components(faces: np.ndarray, vertex_count: int) -> tuple[int, np.ndarray]:
    """Connected pieces of the mesh (vertices joined by triangle edges).

    Returns ``(count, labels)`` with ``labels`` (N,) the piece of every vertex; a vertex no triangle
    uses is a piece of its own. Scans split into pieces at holes' rims, floating outliers and cuts.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    f = np.asarray(faces)
    rows = np.concatenate([f[:, 0], f[:, 1]])
    cols = np.concatenate([f[:, 1], f[:, 2]])
    graph = coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(vertex_count, vertex_count))
    return connected_components(graph, directed=False)
