"""The closest point of a point on a triangle, compiled (``core.jit``): one pair at a time.

The same arithmetic as ``surface._closest`` (Ericson's region method, "Real-Time Collision
Detection", 5.1.5, on the per-triangle constants of ``surface._triangle_data``) in the same order,
so the answers are the same bit for bit; degenerate (zero-area) triangles as the union of their
edges, as ``surface._closest_on_edges`` (to rounding: its dot products may sum in another order). ``closest_on_triangle`` is the building block of the
compiled walks and searches; ``evaluate_pairs`` is ``surface._evaluate`` without its chunks and
scratch arrays; ``keep_nearest`` evaluates pairs and keeps each point's nearest (a query's
per-point minimum).
"""

import numpy as np

from ..jit import kernel


@kernel
def _on_edges(px, py, pz, bx, by, bz, cx, cy, cz):
    """Barycentric ``(v, w)`` of the closest point on the edges ab, ac, bc (in that order, the first
    strictly nearest wins) of a triangle with ``ap = (px, py, pz)``, ``ab``, ``ac``."""
    best, v, w = np.inf, 0.0, 0.0
    for k in range(3):
        if k == 0:  # a -> b
            sx, sy, sz, ex, ey, ez, sv, sw, ev, ew = 0.0, 0.0, 0.0, bx, by, bz, 0.0, 0.0, 1.0, 0.0
        elif k == 1:  # a -> c
            sx, sy, sz, ex, ey, ez, sv, sw, ev, ew = 0.0, 0.0, 0.0, cx, cy, cz, 0.0, 0.0, 0.0, 1.0
        else:  # b -> c
            sx, sy, sz, ex, ey, ez, sv, sw, ev, ew = bx, by, bz, cx - bx, cy - by, cz - bz, 1.0, 0.0, -1.0, 1.0
        length2 = ex * ex + ey * ey + ez * ez
        rx, ry, rz = px - sx, py - sy, pz - sz
        t = (rx * ex + ry * ey + rz * ez) / length2 if length2 > 0 else 0.0
        t = min(max(t, 0.0), 1.0)
        dx, dy, dz = rx - t * ex, ry - t * ey, rz - t * ez
        d2 = dx * dx + dy * dy + dz * dz
        if d2 < best:
            best, v, w = d2, sv + t * ev, sw + t * ew
    return v, w


@kernel
def closest_on_triangle(x, y, z, table, t, degenerate):
    """``(squared distance, v, w)`` of point ``(x, y, z)`` on triangle ``t`` (a row of ``table``
    (M, 12), the transpose of ``surface._triangle_data``: a triangle's constants in one or two
    cache lines, three times faster than its columns; ``degenerate`` (M,) bool), closest point
    ``a + v ab + w ac``."""
    px, py, pz = x - table[t, 0], y - table[t, 1], z - table[t, 2]  # ap
    bx, by, bz, cx, cy, cz = table[t, 3], table[t, 4], table[t, 5], table[t, 6], table[t, 7], table[t, 8]
    aa, cc, bc = table[t, 9], table[t, 10], table[t, 11]
    d1 = bx * px + by * py + bz * pz  # ab.ap
    d2 = cx * px + cy * py + cz * pz  # ac.ap
    d3, d4 = d1 - aa, d2 - bc  # ab.bp, ac.bp
    d5, d6 = d1 - bc, d2 - cc  # ab.cp, ac.cp
    va, vb, vc = d3 * d6 - d5 * d4, d5 * d2 - d1 * d6, d1 * d4 - d3 * d2
    total = va + vb + vc
    v, w = vb / total, vc / total  # interior
    # the regions in reverse priority, each overriding the ones before where it holds
    e1, e2 = d4 - d3, d5 - d6
    if va <= 0 and e1 >= 0 and e2 >= 0:  # edge bc
        s = e1 / (e2 + e1)
        v, w = 1.0 - s, s
    if vb <= 0 and d2 >= 0 and d6 <= 0:  # edge ac
        v, w = 0.0, d2 / cc
    if d6 >= 0 and d5 <= d6:  # vertex c
        v, w = 0.0, 1.0
    if vc <= 0 and d1 >= 0 and d3 <= 0:  # edge ab
        v, w = d1 / aa, 0.0
    if d3 >= 0 and d4 <= d3:  # vertex b
        v, w = 1.0, 0.0
    if d1 <= 0 and d2 <= 0:  # vertex a
        v, w = 0.0, 0.0
    if degenerate[t]:
        v, w = _on_edges(px, py, pz, bx, by, bz, cx, cy, cz)
    gx = px - (v * bx + w * cx)
    gy = py - (v * by + w * cy)
    gz = pz - (v * bz + w * cz)
    return gx * gx + gy * gy + gz * gz, v, w


@kernel
def evaluate_pairs(points, rows, table, degenerate, tri):
    """``(d2, v, w)`` (K,) of the pairs ``(points[:, rows[i]], triangle tri[i])``, points (3, N),
    ``table`` (M, 12) (see ``closest_on_triangle``)."""
    n = len(tri)
    d2, v, w = np.empty(n), np.empty(n), np.empty(n)
    for i in range(n):
        r = rows[i]
        d2[i], v[i], w[i] = closest_on_triangle(points[0, r], points[1, r], points[2, r], table, tri[i], degenerate)
    return d2, v, w


@kernel
def keep_nearest(points, rows, tri, table, degenerate, d2, best, v, w):
    """Evaluate the pairs ``(points[:, rows[i]], triangle tri[i])`` and keep each point's least
    ``(squared distance, triangle id)`` of its best so far ``d2, best, v, w`` (N,), updated in place
    (rows may repeat; equally near triangles: the lowest id, whatever the pairs' order). Returns the
    pairs' squared distances (K,)."""
    out = np.empty(len(tri))
    for i in range(len(tri)):
        r, t = rows[i], tri[i]
        e, ev, ew = closest_on_triangle(points[0, r], points[1, r], points[2, r], table, t, degenerate)
        out[i] = e
        if e < d2[r] or (e == d2[r] and t < best[r]):
            d2[r], best[r], v[r], w[r] = e, t, ev, ew
    return out
