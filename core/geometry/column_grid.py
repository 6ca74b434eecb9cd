"""The nearest of a surface's proxies for points near it, by columns of a grid: the walk's first start.

The proxies (``surface._proxies``) are bucketed by a square grid over the two longest axes of their
bounding box (a face scan seen from the front: columns along the depth, one or two layers of
surface each). A point looks at the cells around its own, ring by ring, keeping the nearest proxy
found (equally near ones: the lowest triangle id), until the square of the rings scanned holds the
ball of that distance around it (the distance in the grid's plane bounds the distance in space from
below): exact. A point the rings up to ``_REACH`` do not settle (far off the surface, beyond its
border, in an empty column) is answered by a compiled tree over the proxies
(``vertex_tree.VertexTree``, built at the first such point), the same answers. Most points near
the surface are settled by the 3 x 3 cells around them (cells of 0.75 cover on a scan: two
proxies each, ~20 distances) where a tree computes ~35 distances and ~70 box distances per point:
13-14 -> 7-9 ms CPU for the first walk's start of a 20k-point probe on a development scan (~80 %
of the points settled).
"""

from __future__ import annotations

import numpy as np

from ..jit import kernel
from ..parallel import share
from .vertex_tree import SPLIT_POINTS, VertexTree

_REACH = 3  # rings of cells a point looks at before it goes to the tree
_SLACK = 1e-9  # x the cell size: rounding of the cells' edges against the bucketing


@kernel
def _bucket(points, axis_a, axis_b, lo_a, lo_b, cell, count_a, count_b):
    """``(start (C + 1,), data (P, 3), members (P,))``: the points (P, 3) by cell ``ia count_b + ib``
    of the grid (``ia = floor((x_a - lo_a) / cell)``, clamped), in their given order within a cell."""
    p = len(points)
    where = np.empty(p, dtype=np.int64)
    start = np.zeros(count_a * count_b + 1, dtype=np.int64)
    for j in range(p):
        ia = min(max(int(np.floor((points[j, axis_a] - lo_a) / cell)), 0), count_a - 1)
        ib = min(max(int(np.floor((points[j, axis_b] - lo_b) / cell)), 0), count_b - 1)
        where[j] = ia * count_b + ib
        start[where[j] + 1] += 1
    for c in range(count_a * count_b):
        start[c + 1] += start[c]
    fill = start[:-1].copy()
    data, members = np.empty((p, 3)), np.empty(p, dtype=np.int64)
    for j in range(p):
        k = fill[where[j]]
        fill[where[j]] += 1
        data[k, 0], data[k, 1], data[k, 2] = points[j, 0], points[j, 1], points[j, 2]
        members[k] = j
    return start, data, members


@kernel
def _nearest(points, rows, start, data, owner, axis_a, axis_b, lo_a, lo_b, cell, count_a, count_b, found, settled):
    """For each point ``points[i]`` (N, 3) of ``rows``: ``found[i]`` the owner (``owner`` (P,), by
    data row) of its nearest grid point (equally near: the lowest owner) and ``settled[i]`` True, or
    ``settled[i]`` False when the rings up to ``_REACH`` do not prove it."""
    slack = _SLACK * cell
    for i in rows:
        x = (points[i, 0], points[i, 1], points[i, 2])
        xa, xb = points[i, axis_a], points[i, axis_b]
        ca, cb = int(np.floor((xa - lo_a) / cell)), int(np.floor((xb - lo_b) / cell))
        best, row = np.inf, -1
        settled[i] = False
        for ring in range(_REACH + 1):
            for ia in range(max(ca - ring, 0), min(ca + ring, count_a - 1) + 1):
                edge = ia == ca - ring or ia == ca + ring
                step = 1 if edge else 2 * ring
                ib = cb - ring
                while ib <= cb + ring:
                    if 0 <= ib < count_b:
                        c = ia * count_b + ib
                        for j in range(start[c], start[c + 1]):
                            dx, dy, dz = data[j, 0] - x[0], data[j, 1] - x[1], data[j, 2] - x[2]
                            e = dx * dx + dy * dy + dz * dz
                            if e < best or (e == best and owner[j] < row):
                                best, row = e, owner[j]
                    ib += step
            if row < 0:
                continue
            r = np.sqrt(best) * (1.0 + 1e-12) + slack
            if r > (_REACH + 1) * cell:
                break  # the rings up to _REACH cannot hold that ball
            if ((ca - ring <= 0 or xa - r >= lo_a + (ca - ring) * cell)
                    and (ca + ring >= count_a - 1 or xa + r <= lo_a + (ca + ring + 1) * cell)
                    and (cb - ring <= 0 or xb - r >= lo_b + (cb - ring) * cell)
                    and (cb + ring >= count_b - 1 or xb + r <= lo_b + (cb + ring + 1) * cell)):
                found[i], settled[i] = row, True
                break


class ColumnGrid:
    """The grid over ``points`` (P, 3, a surface's proxies) with their ``owner`` triangles (P,), cells
    of side ``cell``; ``nearest_owners`` answers the points the rings do not settle from a
    ``VertexTree`` of the same points (built at its first use)."""

    def __init__(self, points, owner, cell):
        points = np.ascontiguousarray(points, dtype=np.float64)
        lo, hi = (np.array([f(points[:, k]) for k in range(3)]) for f in (np.min, np.max))  # (10x axis=0's speed)
        self._a, self._b = (int(k) for k in np.sort(np.argsort(hi - lo)[1:]))
        self._cell = float(cell)
        self._lo = float(lo[self._a]), float(lo[self._b])
        self._counts = tuple(int((hi[k] - lo[k]) // self._cell) + 1 for k in (self._a, self._b))
        self._start, self._data, members = _bucket(points, self._a, self._b, *self._lo, self._cell, *self._counts)
        self._points, owner = points, np.asarray(owner, dtype=np.int64)
        self._owner = np.ascontiguousarray(owner[members])
        self._all_owner = owner
        self._tree = None  # (tree, owner of its rows): see _rest

    def nearest_owners(self, points) -> np.ndarray:
        """(N,) the owner of each point's (N, 3) nearest grid point (equally near: the lowest owner);
        many points share the two threads (``core.parallel.share``: every point is answered on its
        own, the same for any split)."""
        points = np.ascontiguousarray(points, dtype=np.float64)
        n = len(points)
        found, settled = np.empty(n, dtype=np.int64), np.empty(n, dtype=np.bool_)
        args = (self._start, self._data, self._owner, self._a, self._b, *self._lo, self._cell, *self._counts,
                found, settled)
        rows = np.arange(n)
        share(lambda start, stop: _nearest(points, rows[start:stop], *args), n, SPLIT_POINTS)
        rest = np.flatnonzero(~settled)
        if len(rest):
            found[rest] = self._rest(points[rest])
        return found

    def _rest(self, points) -> np.ndarray:
        """The owners of the points' nearest grid points by the tree over them: its rows sorted by
        owner (stable), so that its lowest row among equally near points is the lowest owner."""
        if self._tree is None:
            by_owner = np.argsort(self._all_owner, kind="stable")
            self._tree = VertexTree(self._points[by_owner]), self._all_owner[by_owner]
        tree, owner = self._tree
        return owner[tree.nearest(points)[1]]
