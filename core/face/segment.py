"""Raw-scan segmentation: find the nose without knowing the pose, keep the face around it.

A raw scan holds hair, ears, neck and shoulders besides the face; symmetry-plane search should not
see them. Paper 001 ("3D Face Preprocessing") finds the nose tip as the most prominent point in
depth and cuts an ellipse around it. Depth alone only works for frontal scans: turned 45° or
pitched 30°, the cheek, chin or forehead is nearer the scanner than the nose tip. So prominence is
measured locally, along the surface's own normal: for a sample point p, the height of p above the
least-squares plane of the surface within ``_NEIGHBOURHOOD_MM`` around it, on the outer side. For a
frontal scan this is the paper's depth relative to the surrounding face; for any pose it still
peaks at the nose tip (the nose stands 15-25 mm out of the face; a chin, brow or cheek 2-10 mm).

Robust to spikes: the score of a sample is the median over its close neighbours, and a sample with
too few close neighbours (a lone outlier or spike) gets none. Pieces of the mesh smaller than
``_MIN_PIECE_SHARE`` of its area (floating outliers) are dropped first. ``despike`` repairs single
vertices that stick out of the surface (a scanner's specular spikes) before the profile is cut:
a spike on the central profile would otherwise look like a nose.

The face region is a sphere around the nose tip rather than the paper's image-plane ellipse: the
face's roll is unknown before alignment, and a sphere needs no orientation. Its default radius
(100 mm) reaches the forehead, chin and cheeks and stops short of the ears, throat and shoulders.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import NotAFace
from ..geometry.mesh import face_areas, submesh, validate_mesh, vertex_components, vertex_normals

_SAMPLE_MM = 5.0  # voxel size of the sample points the score is computed at
_PLANE_SAMPLE_MM = 12.0  # voxel size of the points the local planes are fitted to
_NEIGHBOURHOOD_MM = 60.0  # radius of the local plane fit
_SMOOTH_MM = 9.0  # radius of the median that removes spikes
_MAX_SPREAD = 0.5  # neighbourhood centroid offset (x radius) above which a sample is at a border
_MIN_CLOSE = 5  # samples needed within _SMOOTH_MM for a score (lone outliers get none)
_MAX_NEIGHBOURS = 96
_MIN_PIECE_SHARE = 0.02  # pieces with less area than this share are outliers
_MAX_EDGE_FACTOR = 50.0  # a triangle with an edge this many times the median edge is not measured surface
_SEPARATION_MM = 40.0  # distinct nose-tip candidates are at least this far apart
_SPIKE_MIN_MM = 2.0  # a vertex this far (at least) off its neighbours' mean along the normal ...
_SPIKE_FACTOR = 6.0  # ... and this many times the median such offset is a spike


@dataclass(frozen=True)
class NoseCandidates:
    """Likely nose tips, best first: ``points`` (K, 3) on the surface, their ``scores`` (K,), mm,
    and ``outward`` (K, 3), the unit normal of the surface around each (the way the nose points)."""

    points: np.ndarray
    scores: np.ndarray
    outward: np.ndarray


@dataclass(frozen=True)
class Segment:
    """The face region of a raw scan: ``vertices``/``faces`` of the piece kept, ``kept`` (input
    vertex index of every kept vertex), ``nose_tip`` (3,) the centre used, ``radius`` mm."""

    vertices: np.ndarray
    faces: np.ndarray
    kept: np.ndarray
    nose_tip: np.ndarray
    radius: float


def clean_pieces(vertices, faces) -> np.ndarray:
    """Face mask (M,) keeping the pieces of the mesh holding at least 2% of its area each.

    Triangles with an edge over ``_MAX_EDGE_FACTOR`` times the median edge length are dropped
    first: a stray vertex far off (a scanner's outlier, a corrupted coordinate) makes its
    triangles huge, and their area would outweigh the face itself, their length the profiles.
    """
    v, f = validate_mesh(vertices, faces, "scan")
    longest = np.max([np.linalg.norm(v[f[:, k]] - v[f[:, (k + 1) % 3]], axis=1) for k in range(3)], axis=0)
    sane = longest <= _MAX_EDGE_FACTOR * max(float(np.median(longest)), np.finfo(float).tiny)
    _, labels = vertex_components(f[sane], len(v))
    areas = np.bincount(labels[f[:, 0]], weights=face_areas(v, f) * sane, minlength=labels.max() + 1)
    big = areas >= _MIN_PIECE_SHARE * areas.sum()
    return sane & big[labels[f[:, 0]]]


def despike(vertices, faces, rounds: int = 2) -> np.ndarray:
    """Vertices (N, 3) with spikes moved back onto the surface (to the mean of their neighbours).

    A spike is a vertex whose offset from the mean of its edge neighbours, along its normal, is
    over ``_SPIKE_MIN_MM`` and over ``_SPIKE_FACTOR`` times the median offset (noise and curvature
    give small offsets, a spike the whole of its height).
    """
    from scipy.sparse import coo_matrix

    v, f = validate_mesh(vertices, faces, "scan")
    v = v.copy()
    n = len(v)
    rows = np.concatenate([f[:, 0], f[:, 1], f[:, 2], f[:, 1], f[:, 2], f[:, 0]])
    cols = np.concatenate([f[:, 1], f[:, 2], f[:, 0], f[:, 0], f[:, 1], f[:, 2]])
    adj = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n)).tocsr()
    adj.data[:] = 1.0  # duplicate edges summed to 2: count each neighbour once
    degree = np.asarray(adj.sum(axis=1)).ravel()
    has = degree > 0
    for _ in range(rounds):
        mean = np.zeros_like(v)
        mean[has] = (adj @ v)[has] / degree[has, None]
        normals = vertex_normals(v, f)
        offset = np.abs(np.einsum("ij,ij->i", v - mean, normals))
        limit = max(_SPIKE_MIN_MM, _SPIKE_FACTOR * float(np.median(offset[has])))
        spikes = has & (offset > limit)
        if not spikes.any():
            break
        v[spikes] = mean[spikes]
    return v


def outward_sign(vertices: np.ndarray, faces: np.ndarray) -> float:
    """+1 when the triangles' normals point out of the (open or closed) surface, -1 otherwise.

    The outer side is the convex one: sum over triangles of (centroid - mean) . normal * area is
    three times the enclosed volume for a closed surface, and positive for a face-like cap whose
    normals point out of the face.
    """
    a, b, c = vertices[faces[:, 0]], vertices[faces[:, 1]], vertices[faces[:, 2]]
    cross = np.cross(b - a, c - a)
    centroids = (a + b + c) / 3.0
    weights = np.linalg.norm(cross, axis=1)
    mean = (centroids * weights[:, None]).sum(axis=0) / max(weights.sum(), 1e-300)
    return 1.0 if np.einsum("ij,ij->", centroids - mean, cross) >= 0 else -1.0


def nose_candidates(vertices, faces, max_candidates: int = 3) -> NoseCandidates:
    """Points of the surface most prominent relative to their surroundings, best first.

    See the module docstring. Raises ValueError when the surface is too small to score.
    """
    from scipy.spatial import cKDTree

    v, f = validate_mesh(vertices, faces, "scan")
    f = f[clean_pieces(v, f)]
    normals = vertex_normals(v, f) * outward_sign(v, f)
    used = np.flatnonzero(np.linalg.norm(normals, axis=1) > 0)
    idx = _voxel_sample(v, used, _SAMPLE_MM)
    pts, nrm = v[idx], normals[idx]
    if len(pts) < 20:
        raise NotAFace("could not find a face: the surface is too small (under 20 sample points)")
    coarse = v[_voxel_sample(v, used, _PLANE_SAMPLE_MM)]
    k = min(_MAX_NEIGHBOURS, len(coarse))
    dist, nb = cKDTree(coarse).query(pts, k=k, distance_upper_bound=_NEIGHBOURHOOD_MM)
    valid = np.isfinite(dist)
    w = valid.astype(np.float64)
    count = w.sum(axis=1)
    q = coarse[np.where(valid, nb, 0)]  # (S, k, 3)
    centroid = (q * w[..., None]).sum(axis=1) / np.maximum(count, 1)[:, None]
    dq = (q - centroid[:, None, :]) * w[..., None]
    cov = np.einsum("ski,skj->sij", dq, dq)
    _, vecs = np.linalg.eigh(cov)
    plane_n = vecs[:, :, 0]
    plane_n = np.where((np.einsum("ij,ij->i", plane_n, nrm) < 0)[:, None], -plane_n, plane_n)
    height = np.einsum("ij,ij->i", pts - centroid, plane_n)
    # a sample whose neighbourhood is cut off by the border of the scan has a biased plane
    spread = np.linalg.norm(centroid - pts, axis=1)
    height = np.where((count >= 8) & (spread < _MAX_SPREAD * _NEIGHBOURHOOD_MM), height, -np.inf)
    tree = cKDTree(pts)
    score = _spike_robust(tree, pts, height)
    order = np.argsort(-score)
    chosen: list[int] = []
    for i in order:
        if not np.isfinite(score[i]) or len(chosen) == max_candidates:
            break
        if all(np.linalg.norm(pts[i] - pts[j]) >= _SEPARATION_MM for j in chosen):
            chosen.append(int(i))
    if not chosen:
        raise NotAFace("could not find a face: no point of the surface stands out of its surroundings")
    where = [_robust_position(tree, pts, i) for i in chosen]
    return NoseCandidates(points=pts[where].copy(), scores=score[chosen].copy(), outward=plane_n[chosen].copy())


def _voxel_sample(v: np.ndarray, candidates: np.ndarray, cell: float) -> np.ndarray:
    """One vertex of ``candidates`` per occupied voxel of size ``cell`` (the first one, in order)."""
    cells = np.floor(v[candidates] / cell)
    cells -= cells.min(axis=0)
    size = cells.max(axis=0) + 1
    if np.prod(size) < 2.0**62:  # one int64 key per voxel
        c = cells.astype(np.int64)
        keys = (c[:, 0] * int(size[1]) + c[:, 1]) * int(size[2]) + c[:, 2]
        _, first = np.unique(keys, return_index=True)
    else:  # cells spread too far for one key (a stray vertex): unique rows
        _, first = np.unique(cells, axis=0, return_index=True)
    return candidates[np.sort(first)]


def _spike_robust(tree, pts: np.ndarray, height: np.ndarray) -> np.ndarray:
    """Median of ``height`` over the samples within ``_SMOOTH_MM``; -inf with too few of them."""
    k = min(32, len(pts))
    dist, nb = tree.query(pts, k=k, distance_upper_bound=_SMOOTH_MM)
    valid = np.isfinite(dist)
    vals = np.where(valid, height[np.where(valid, nb, 0)], np.nan)
    vals[~np.isfinite(vals)] = np.nan  # -inf heights do not vote
    counts = np.isfinite(vals).sum(axis=1)
    med = np.full(len(pts), -np.inf)
    ok = (valid.sum(axis=1) >= _MIN_CLOSE) & (counts > 0)
    med[ok] = np.nanmedian(vals[ok], axis=1)
    return med


def _robust_position(tree, pts: np.ndarray, i: int) -> int:
    """The sample nearest the coordinate-wise median of the samples around sample ``i``: a spike
    that happens to be the best-scoring sample is not where the nose is."""
    near = tree.query_ball_point(pts[i], _SMOOTH_MM)
    centre = np.median(pts[near], axis=0)
    return int(tree.query(centre)[1])


def sphere_region(vertices, faces, center, radius: float) -> np.ndarray:
    """Face mask (M,): triangles with all corners within ``radius`` of ``center``, restricted to
    the connected piece nearest ``center``."""
    v, f = np.asarray(vertices), np.asarray(faces)
    inside = np.linalg.norm(v - np.asarray(center), axis=1) <= radius
    mask = inside[f].all(axis=1)
    return mask & piece_nearest(v, f, mask, center)


def piece_nearest(vertices: np.ndarray, faces: np.ndarray, face_mask: np.ndarray, point) -> np.ndarray:
    """Face mask: of the triangles in ``face_mask``, those in the connected piece nearest ``point``."""
    sel = np.flatnonzero(face_mask)
    if len(sel) == 0:
        return face_mask
    count, labels = vertex_components(faces[sel], len(vertices))
    used = np.unique(faces[sel])
    nearest = used[np.argmin(np.linalg.norm(vertices[used] - np.asarray(point), axis=1))]
    out = np.zeros(len(faces), dtype=bool)
    out[sel] = labels[faces[sel, 0]] == labels[nearest]
    return out


def segment_raw_scan(vertices, faces, radius: float = 100.0, nose_tip=None) -> Segment:
    """The face region of a raw scan: the sphere of ``radius`` mm around the nose tip.

    ``nose_tip`` defaults to the best of ``nose_candidates``. Raises ValueError when no face-like
    protrusion exists or too little surface lies around it.
    """
    v, f = validate_mesh(vertices, faces, "scan")
    if not np.isfinite(radius) or radius <= 0:
        raise ValueError(f"segmentation radius must be a positive number of mm, got {radius}")
    tip = nose_candidates(v, f, max_candidates=1).points[0] if nose_tip is None else np.asarray(nose_tip, float)
    mask = sphere_region(v, f, tip, radius)
    if mask.sum() < 50:
        raise NotAFace(f"could not find a face: only {int(mask.sum())} triangles within {radius} mm of the nose tip")
    sv, sf, kept = submesh(v, f, mask)
    return Segment(vertices=sv, faces=sf, kept=kept, nose_tip=tip, radius=float(radius))
