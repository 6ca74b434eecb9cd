"""A compiled tree over a surface's vertices: each point's nearest vertex in one call.

The vertices sorted along a Morton curve under the implicit complete binary tree of ``proxy_tree``
(the same nodes: boxes of the vertices): a query point visits the nodes whose box is no farther
than its best squared distance so far (from the distance to the nearest vertex of the point
searched before it, in Morton order), descending into the nearer child first, and compares every
vertex of a leaf it reaches.
Exact: the nearest vertex's node is never passed over; equally near vertices go to the lowest row
(of the vertices as given). Squared distances are summed ``dx^2 + dy^2 + dz^2`` in that order and
rooted once, as cKDTree does: its answers bit for bit, built in about half its build time
(partial ICP's first coarse step pairs every probe point with its nearest vertex).
"""

from __future__ import annotations

import numpy as np

from ..jit import kernel
from ..parallel import share
from .proxy_tree import LEAF, SPLIT_POINTS, _STACK, _descend, _nodes, leaf_count, morton_order


@kernel
def _nearest(points, nodes, leaves, data, rows, order, gap, found):
    """The distances ``gap`` (N,) and rows ``found`` (N,) (filled in) of the points (N, 3) over the
    sorted vertices ``data`` (P, 3) whose rows (as given) are ``rows`` (P,), for the points
    ``order`` in that order, each starting from the distance to the last one's nearest vertex (an
    upper bound: the answers do not depend on the order)."""
    stack = np.empty(_STACK, dtype=np.int64)
    gaps = np.empty(_STACK)
    p = len(data)
    at = -1  # the last point's nearest vertex (a row of data)
    for i in order:
        x, y, z = points[i, 0], points[i, 1], points[i, 2]
        best, row = np.inf, -1
        if at >= 0:
            dx, dy, dz = data[at, 0] - x, data[at, 1] - y, data[at, 2] - z
            best, row = dx * dx + dy * dy + dz * dz, rows[at]
        stack[0], gaps[0], top = 1, 0.0, 1
        while top > 0:
            top -= 1
            node = stack[top]
            if gaps[top] > best:
                continue
            node, top = _descend(x, y, z, nodes, leaves, node, best, stack, gaps, top)
            if node == 0:
                continue
            first = (node - leaves) * LEAF
            for j in range(first, min(first + LEAF, p)):
                dx, dy, dz = data[j, 0] - x, data[j, 1] - y, data[j, 2] - z
                e = dx * dx + dy * dy + dz * dz
                if e < best or (e == best and rows[j] < row):
                    best, row, at = e, rows[j], j
        gap[i] = np.sqrt(best)
        found[i] = row


class VertexTree:
    """The tree over ``points`` (P, 3, P >= 1); ``nearest`` answers as cKDTree's ``query`` (k = 1)."""

    def __init__(self, points):
        points = np.ascontiguousarray(points, dtype=np.float64)
        self.n = len(points)
        self._rows = morton_order(points)
        self._data = np.take(points, self._rows, axis=0)
        self._leaves = leaf_count(self.n)
        self._nodes = _nodes(np.concatenate([self._data, self._data], axis=1), self._leaves)

    def nearest(self, points) -> tuple[np.ndarray, np.ndarray]:
        """``(distances (N,), rows (N,))``: each point's (N, 3) nearest row of the tree's points. The
        points are searched in Morton order, each from its predecessor's answer as the first bound
        (a neighbour's nearest vertex is near: 40 % less search on a probe 5 mm off a scan)."""
        points = np.ascontiguousarray(points, dtype=np.float64)
        gap, found = np.empty(len(points)), np.empty(len(points), dtype=np.int64)
        order, args = morton_order(points), (self._nodes, self._leaves, self._data, self._rows)
        # many points: two threads, half of the Morton order each (core.parallel.share)
        share(lambda start, stop: _nearest(points, *args, order[start:stop], gap, found), len(points), SPLIT_POINTS)
        return gap, found
