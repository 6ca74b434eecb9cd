"""A compiled bounding-volume tree over a surface's triangles: certified closest points in one pass.

The triangles sorted along a Morton curve of their proxies (the centres of their enclosing balls,
``surface``), ``LEAF`` to a leaf, the leaves under an implicit complete binary tree (node ``n``'s
children ``2n`` and ``2n + 1``, the root 1); each triangle and each node keeps its box (of the
triangles' corners). A query point starts from its best distance so far ``U`` (a hint's triangle,
or none: infinite) and visits the nodes whose box comes within ``U`` of it, descending into the
nearer child first; a leaf's triangle whose box is within ``U`` is evaluated (Ericson's region
method, ``triangle_kernel``), and ``U`` shrinks to each better distance found. Exact: a triangle
at distance ``d <= U`` lies in its box and in the box of every node holding it, so neither is
passed over; ties (equal distances) go to the lowest triangle id, the bounds keeping equally near
triangles (slack ``_EPS``). The same answers as the cKDTree's passes of ``surface._Query`` over
the proxies (a k-nearest pass, then a ball pass for the points it leaves open), in one compiled
call instead of tree passes, Python lists of neighbours and numpy steps over the flat candidate
pairs. (Boxes of the triangles rather than the proxies' balls: 20 % fewer nodes visited; one item
per triangle rather than per proxy: a fifth fewer items on a range scan, whose slanted triangles
are split into several proxies.)
"""

from __future__ import annotations

import numpy as np

from ..jit import kernel
from ..parallel import share
from .radix_sort import radix_order
from .triangle_kernel import closest_on_triangle

LEAF = 8  # items per leaf (triangles here, vertices in vertex_tree)
_EPS = 1e-9  # relative slack of every bound (rounding of distances and boxes)
_STACK = 128  # nodes pending per point: at most the tree's depth + 1 (2^127 leaves)
# a query of at least this many points runs on two threads (core.parallel; here and in vertex_tree,
# column_grid): ~1 us a point, handing half to the helper thread costs ~30 us
SPLIT_POINTS = 256


@kernel
def _spread(c):
    """The 11 low bits of ``c`` (uint64) two zero bits apart (bit i to bit 3 i)."""
    c &= np.uint64(0x7FF)
    c = (c | (c << np.uint64(16))) & np.uint64(0x070000FF)
    c = (c | (c << np.uint64(8))) & np.uint64(0x0700F00F)
    c = (c | (c << np.uint64(4))) & np.uint64(0x430C30C3)
    return (c | (c << np.uint64(2))) & np.uint64(0x49249249)


@kernel
def _morton(points):
    """(P,) uint64 Morton codes of the points (P, 3) in their bounding box: 11 bits per coordinate
    (boxes of 1/2048 of the largest extent), interleaved x, y, z from the lowest bit."""
    lo0 = lo1 = lo2 = np.inf
    hi0 = hi1 = hi2 = -np.inf
    for i in range(len(points)):
        lo0, hi0 = min(lo0, points[i, 0]), max(hi0, points[i, 0])
        lo1, hi1 = min(lo1, points[i, 1]), max(hi1, points[i, 1])
        lo2, hi2 = min(lo2, points[i, 2]), max(hi2, points[i, 2])
    extent = max(hi0 - lo0, hi1 - lo1, hi2 - lo2)
    scale = 2048.0 / extent if extent > 0 else 0.0
    out = np.empty(len(points), dtype=np.uint64)
    for i in range(len(points)):
        a = np.uint64(np.int64(min(max((points[i, 0] - lo0) * scale, 0.0), 2047.0)))
        b = np.uint64(np.int64(min(max((points[i, 1] - lo1) * scale, 0.0), 2047.0)))
        c = np.uint64(np.int64(min(max((points[i, 2] - lo2) * scale, 0.0), 2047.0)))
        out[i] = _spread(a) | (_spread(b) << np.uint64(1)) | (_spread(c) << np.uint64(2))
    return out


def morton_order(points):
    """(P,) int64: the points (P, 3) in the order of their Morton codes (``_morton``; equal codes in
    their given order), by a radix sort of the 33-bit codes (``radix_sort``)."""
    return radix_order(_morton(points), 33)


@kernel
def _nodes(boxes, leaves):
    """The (2 L, 6) node rows ``lo (3), hi (3)`` of the implicit tree over ``leaves`` (L, a power of
    two) leaves of ``LEAF`` consecutive items with boxes ``boxes`` (P, 6, the same layout); empty
    nodes get an empty box (lo inf, hi -inf: infinitely far)."""
    p = len(boxes)
    nodes = np.empty((2 * leaves, 6))
    for n in range(2 * leaves):
        nodes[n, 0:3], nodes[n, 3:6] = np.inf, -np.inf
    for k in range(leaves):
        n = leaves + k
        for j in range(k * LEAF, min((k + 1) * LEAF, p)):
            for axis in range(3):
                nodes[n, axis] = min(nodes[n, axis], boxes[j, axis])
                nodes[n, 3 + axis] = max(nodes[n, 3 + axis], boxes[j, 3 + axis])
    for n in range(leaves - 1, 0, -1):
        for axis in range(3):
            nodes[n, axis] = min(nodes[2 * n, axis], nodes[2 * n + 1, axis])
            nodes[n, 3 + axis] = max(nodes[2 * n, 3 + axis], nodes[2 * n + 1, 3 + axis])
    return nodes


@kernel
def _box_distance2(x, y, z, nodes, n):
    """Squared distance from the point to node ``n``'s box (inf for an empty node)."""
    dx = max(nodes[n, 0] - x, 0.0, x - nodes[n, 3])
    dy = max(nodes[n, 1] - y, 0.0, y - nodes[n, 4])
    dz = max(nodes[n, 2] - z, 0.0, z - nodes[n, 5])
    return dx * dx + dy * dy + dz * dz


@kernel
def _descend(x, y, z, nodes, leaves, n, reach, stack, gaps, top):
    """From node ``n`` down to the nearer child while it is within ``reach`` (a squared distance),
    the other child pushed on ``stack`` (its squared box distance on ``gaps``) where within it:
    ``(the leaf reached, or 0 where the nearer child is out of reach; the stack's new top)``."""
    while n < leaves:
        a, b = 2 * n, 2 * n + 1
        ga, gb = _box_distance2(x, y, z, nodes, a), _box_distance2(x, y, z, nodes, b)
        if ga > gb:
            a, b, ga, gb = b, a, gb, ga
        stack[top], gaps[top] = b, gb
        top += gb <= reach
        if ga > reach:
            return 0, top
        n = a
    return n, top


@kernel
def _closest(pt, rows, d2, tri, v, w, nodes, leaves, boxes, order, table, degenerate, slack):
    """Certified closest triangles of the points ``pt[:, rows]`` (see the module docstring); ``d2,
    tri, v, w`` (N,) hold each point's best so far (``d2`` inf where none; a finite one's
    triangle is not evaluated again) and are updated in place. A node or triangle (``boxes``
    (M, 6) in the tree's order, ids ``order`` (M,)) is passed over when the squared distance to
    its box exceeds ``U^2``."""
    stack = np.empty(_STACK, dtype=np.int64)
    gaps = np.empty(_STACK)  # the squared box distance of each pending node
    p = len(boxes)
    for i in rows:
        x, y, z = pt[0, i], pt[1, i], pt[2, i]
        best, best_t, best_v, best_w = d2[i], tri[i], v[i], w[i]
        hint = tri[i] if np.isfinite(best) else -1
        bound = np.sqrt(best) * (1 + _EPS) + slack
        reach = bound * bound
        stack[0], gaps[0], top = 1, 0.0, 1
        while top > 0:
            top -= 1
            n = stack[top]
            if gaps[top] > reach:
                continue
            n, top = _descend(x, y, z, nodes, leaves, n, reach, stack, gaps, top)
            if n == 0:
                continue
            first = (n - leaves) * LEAF
            for j in range(first, min(first + LEAF, p)):
                if _box_distance2(x, y, z, boxes, j) > reach:
                    continue
                t = order[j]
                if t == hint:
                    continue
                e, ev, ew = closest_on_triangle(x, y, z, table, t, degenerate)
                if e < best or (e == best and t < best_t):
                    best, best_t, best_v, best_w = e, t, ev, ew
                    bound = min(bound, np.sqrt(e) * (1 + _EPS) + slack)
                    reach = bound * bound
        d2[i], tri[i], v[i], w[i] = best, best_t, best_v, best_w


def leaf_count(items: int) -> int:
    """Leaves of the tree over ``items`` items: the power of two that holds them ``LEAF`` a leaf."""
    return 1 << int(np.ceil(np.log2(max(-(-items // LEAF), 1))))


class ProxyTree:
    """The tree over the triangles of boxes ``boxes`` (M, 6: lo, hi of their corners), sorted by
    their proxies ``centres`` (M, 3), built once per surface (a Morton sort and a pass over the
    boxes, a few tenths of a ms for 20k triangles)."""

    def __init__(self, centres, boxes, scale):
        """``scale``: a length of the surface (its cover) for the absolute slack of the bounds."""
        # (the order of equal codes does not matter: the answers do not depend on the tree's shape)
        self._order = morton_order(np.ascontiguousarray(centres, dtype=np.float64))
        self._leaves = leaf_count(len(self._order))
        self._boxes = np.take(np.ascontiguousarray(boxes, dtype=np.float64), self._order, axis=0)
        self._nodes = _nodes(self._boxes, self._leaves)
        self._slack = _EPS * float(scale)

    def closest(self, pt, rows, d2, tri, v, w, table, degenerate):
        """Certified closest triangles of the points ``pt[:, rows]`` (``pt`` (3, N), ``rows``
        distinct); ``d2, tri, v, w`` (N,) hold the best so far (``d2`` inf where none) and are
        updated in place. Many rows: two threads share them in parts (``core.parallel.share``; the
        kernel releases the GIL, every point is answered on its own: the same bit for bit)."""
        rows = np.ascontiguousarray(rows, dtype=np.int64)
        args = (d2, tri, v, w, self._nodes, self._leaves, self._boxes, self._order, table, degenerate, self._slack)
        share(lambda start, stop: _closest(pt, rows[start:stop], *args), len(rows), SPLIT_POINTS)
