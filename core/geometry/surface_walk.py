"""The mesh walk of ``surface.SurfaceWalker``, compiled (``core.jit``): every point's walk in one call.

Per point: the nearest of its start triangles (the first of equally near ones), then up to ``rounds``
rounds of: where the closest point on the current triangle lies on an edge (ab: w <= ``_EPS``, ca:
v <= ``_EPS``, bc: v + w >= 1 - ``_EPS``), the triangle across it; where it lies on a corner (two of
them), the other triangles around that vertex; the nearest of those (the first in ring order of
equally near ones) replaces the current triangle only if strictly nearer, else the walk ends.
A walk in numpy needs ~40 calls per step for ~1 triangle evaluation per point; here the arithmetic
is the step's cost. Evaluations are ``triangle_kernel.closest_on_triangle``, so distances are those
of the certified query's evaluations bit for bit.
"""

import numpy as np

from ..jit import kernel
from .triangle_kernel import closest_on_triangle

_EPS = 1e-9  # a barycentric coordinate within this of 0 (or v + w of 1): on that edge


@kernel
def _best(x, y, z, cand, row, skip, table, degenerate):
    """``(d2, triangle, v, w)`` of the nearest of the triangles ``cand[row]`` other than ``skip``
    (its first strict minimum, a NaN distance winning as with ``np.argmin``; ``(inf, -1, 0, 0)`` if
    none). Repeats of the row's first triangle (the padding of ``vertex_rings``) are not evaluated
    again: an equal distance never replaces the first."""
    best, best_t, bv, bw = np.inf, -1, 0.0, 0.0
    first = cand[row, 0]
    for j in range(cand.shape[1]):
        t = cand[row, j]
        if t == skip or (j > 0 and t == first):
            continue
        d2, v, w = closest_on_triangle(x, y, z, table, t, degenerate)
        if best_t < 0 or d2 < best or (d2 != d2 and best == best):
            best, best_t, bv, bw = d2, t, v, w
    return best, best_t, bv, bw


@kernel
def walk(points, cand, index, fresh, rounds, table, degenerate, neighbours, rings, faces):
    """Walk every point (column of ``points`` (3, N)) from the triangles ``cand[index[i]]`` ((K, D)
    int64, ``index`` (N,)): with ``fresh`` the best of them if nearer than infinity (else triangle 0
    at infinity), without it ``cand[index[i], 0]`` as it evaluates. ``neighbours`` (M, 3): the
    triangle across edges ab, bc, ca; ``rings`` (V, R): the triangles around each vertex (padded by
    repeats); ``faces`` (M, 3). Returns ``(d2, tri, v, w, closest (3, N), distance)`` (``closest.T`` is
    laid out as numpy's ``(a + v ab + w ac).T`` of the columns, which downstream sums depend on)."""
    n = points.shape[1]
    d2_out, tri_out = np.empty(n), np.empty(n, dtype=np.int64)
    v_out, w_out = np.empty(n), np.empty(n)
    closest, dist = np.empty((3, n)), np.empty(n)
    for i in range(n):
        x, y, z = points[0, i], points[1, i], points[2, i]
        if fresh:
            cd2, ct, cv, cw = _best(x, y, z, cand, index[i], -1, table, degenerate)
            if cd2 < np.inf:
                d2, t, v, w = cd2, ct, cv, cw
            else:
                d2, t, v, w = np.inf, 0, 0.0, 0.0
        else:
            t = cand[index[i], 0]
            d2, v, w = closest_on_triangle(x, y, z, table, t, degenerate)
        for _ in range(rounds):
            ab, ca, bc = w <= _EPS, v <= _EPS, v + w >= 1.0 - _EPS
            if ab and ca:
                corner = 0
            elif ab and bc:
                corner = 1
            elif ca and bc:
                corner = 2
            else:
                corner = -1
            if corner >= 0:
                # the current triangle is in the ring too: at its own distance it would not be taken
                cd2, ct, cv, cw = _best(x, y, z, rings, faces[t, corner], t, table, degenerate)
            elif ab or bc or ca:
                ct = neighbours[t, 0 if ab else (1 if bc else 2)]
                cd2, cv, cw = closest_on_triangle(x, y, z, table, ct, degenerate)
            else:
                break
            if not cd2 < d2:
                break
            d2, t, v, w = cd2, ct, cv, cw
        d2_out[i], tri_out[i], v_out[i], w_out[i] = d2, t, v, w
        for k in range(3):
            closest[k, i] = table[t, k] + v * table[t, k + 3] + w * table[t, k + 6]
        dist[i] = np.sqrt(d2)
    return d2_out, tri_out, v_out, w_out, closest, dist
