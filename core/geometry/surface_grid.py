"""Per-cell candidate triangles of a surface: exact closest points without a tree pass.

A regular grid of cubes of side ``h`` covers the surface's bounding box grown by a margin; a cell
is kept when its centre ``c`` lies within ``band`` of the surface. Each kept cell stores every
triangle ``T`` whose enclosing ball comes within ``d(c) + h sqrt(3)`` of ``c`` (``d(c)`` the
exact distance of the centre to the surface), ordered by that lower bound ``l(c, T) <= d(c, T)``.
The list holds the closest triangle of every point ``x`` of the cell (triangle inequality,
``rho = |x - c| <= h sqrt(3) / 2``): ``d(x) <= d(c) + rho``, and a triangle with ``d(x, T) <=
d(x)`` has ``l(c, T) <= d(c, T) <= d(x, T) + rho <= d(c) + 2 rho``. The same inequality bounds
what a query evaluates: with an upper bound ``U >= d(x)`` (a hint's distance, or ``d(c) +
rho``), only the list's prefix with ``l(c, T) <= U + rho`` can hold the answer, and of it only
the triangles whose enclosing ball comes within ``U`` of ``x``. The answer is the least exact
distance among them (Ericson's region method, as every query of the surface), ties to the
lowest triangle id. Points outside the kept cells are left to the tree.

Cf. the distance transforms of Fitzgibbon, "Robust registration of 2D and 3D point sets" (2003):
the grid trades memory for queries, so a surface builds it once when it will answer many of
them (a gallery face), not for one registration.

Stored per entry: triangle id (uint16 or int32); per kept cell: its linear key (sorted), CSR
offset, ``d(c)`` as float32 rounded up, and the prefix lengths at levels of the lower bound an
eighth of the cell's side apart (a query reads the prefix of the next level up: a little
longer, never shorter).
"""

from __future__ import annotations

import numpy as np

from ..jit import kernel
from .triangle_kernel import closest_on_triangle

_EPS = 1e-9  # relative slack of every bound (rounding of distances and of cell coordinates)
_STEPS_PER_CELL = 8  # prefix table: distance levels per cell side
_BANDS = 8  # the build's dual-tree passes, over bands of the centres' distance bounds


def _rounded(x, dtype, down):
    """``x`` stored as ``dtype``, rounded down (``down``) or up: a lower bound stays one."""
    y = x.astype(dtype)
    off = y.astype(np.float64) > x if down else y.astype(np.float64) < x
    y[off] = np.nextafter(y[off], dtype.type(-np.inf if down else np.inf))
    return y


class CandidateGrid:
    """Candidate triangles per grid cell near a surface (see the module docstring).

    Built by ``Surface.prepare_for_queries``; ``nbytes`` is its memory, ``cell`` the cube side,
    ``band`` the largest centre distance of a kept cell.
    """

    def __init__(self, surface, cell: float, band: float):
        from scipy import ndimage
        from scipy.spatial import cKDTree

        h, band = float(cell), float(band)
        self.cell, self.band = h, band
        self.half_diagonal = 0.5 * np.sqrt(3.0) * h
        lo, hi = surface.bounds
        margin = band + h
        self.origin = lo - margin
        self.dims = np.maximum(np.ceil((hi - lo + 2 * margin) / h).astype(np.int64), 1)
        tree, cover = surface._tree, surface.cover
        # cells whose centre may lie within band of the surface: within band + cover of a proxy
        near = np.zeros(tuple(self.dims), dtype=bool)
        index = np.clip(np.floor((tree.data - self.origin) / h).astype(np.int64), 0, self.dims - 1)
        near[index[:, 0], index[:, 1], index[:, 2]] = True
        reach = int(np.ceil((band + cover) / h + 0.5 * np.sqrt(3.0))) + 1
        near = ndimage.maximum_filter(near, size=2 * reach + 1, mode="constant")
        cells = np.flatnonzero(near.ravel())
        centres = self._centres(cells)
        # the nearest proxy (a surface point) bounds d(c) from above, and from below less cover
        upper, _ = tree.query(centres, distance_upper_bound=(band + cover) * (1 + _EPS))
        keep = np.flatnonzero(np.isfinite(upper))
        cells, centres, upper = cells[keep], centres[keep], upper[keep]
        # the pairs (cell, T) whose enclosing ball comes within upper + 2 x half diagonal of the
        # centre (every T with d(c, T) <= d(c) + 2 x half diagonal), with the ball's lower bound
        # of d(c, T): from dual-tree passes over bands of ``upper``, apart for large triangles
        ball, radius = surface._ball_centres, surface._ball_radius
        reach = (upper + 2.0 * self.half_diagonal) * (1 + _EPS) + _EPS * h
        rows, tri, lower = [], [], []
        large = radius > 2.0 * np.median(radius)
        for group in (np.flatnonzero(~large), np.flatnonzero(large)):
            if not len(group):
                continue
            balls, widest = cKDTree(ball[group]), float(radius[group].max())
            for part in np.array_split(np.argsort(upper, kind="stable"), _BANDS):
                if not len(part):
                    continue
                found = cKDTree(centres[part]).sparse_distance_matrix(
                    balls, float(reach[part].max() + widest) * (1 + _EPS), output_type="ndarray"
                )
                r, t = part[found["i"]], group[found["j"]]
                gap = found["v"] - radius[t]
                near = np.flatnonzero(gap <= reach[r])
                rows.append(r[near])
                tri.append(t[near])
                lower.append(np.maximum(gap[near], 0.0))
        rows, tri, lower = np.concatenate(rows), np.concatenate(tri), np.concatenate(lower)
        # d(c) exactly, from the triangles that can be nearer than ``upper``
        maybe = np.flatnonzero(lower <= upper[rows] * (1 + _EPS) + _EPS * h)
        d2, _, _ = surface._evaluate_pairs(np.ascontiguousarray(centres.T), rows[maybe], tri[maybe])
        dc = np.full(len(cells), np.inf)
        np.minimum.at(dc, rows[maybe], np.sqrt(d2))
        kept = dc <= band
        cells, dc = cells[kept], dc[kept]
        limit = (dc + 2.0 * self.half_diagonal) * (1 + _EPS) + _EPS * h
        ok = np.flatnonzero(kept[rows])
        rows, tri, lower = (np.cumsum(kept) - 1)[rows[ok]], tri[ok], lower[ok]
        ok = np.flatnonzero(lower <= limit[rows])
        rows, tri, lower = rows[ok], tri[ok], lower[ok]
        m = surface.triangle_count
        # by cell, then by level of the lower bound (column k of the table: lower <= k x step)
        self.step = h / _STEPS_PER_CELL
        columns = int(np.ceil(float(limit.max()) / self.step)) + 1 if len(cells) else 1
        level = np.minimum(np.ceil(lower / self.step).astype(np.int64), columns - 1)
        order = np.argsort(rows * columns + level, kind="stable")
        rows, tri, level = rows[order], tri[order], level[order]
        self._keys = cells
        self._offsets = np.zeros(len(cells) + 1, dtype=np.int64)
        np.cumsum(np.bincount(rows, minlength=len(cells)), out=self._offsets[1:])
        self._tri = tri.astype(np.uint16 if m <= 65536 else np.int32)
        # prefix lengths: column k counts the cell's triangles of level <= k
        table = np.bincount(rows * (columns + 1) + level + 1, minlength=len(cells) * (columns + 1))
        table = np.cumsum(table.reshape(len(cells), columns + 1), axis=1)
        longest = int(table[:, -1].max()) if len(cells) else 0
        self._prefix = table[:, 1:].astype(np.uint8 if longest < 256 else np.uint16 if longest < 65536 else np.int64)
        self._centre_distance = _rounded(dc, np.dtype(np.float32), down=False)
        # each triangle's enclosing ball for the second filter: centre and radius in one row (M, 4)
        self._balls = np.ascontiguousarray(np.c_[surface._ball_centres, surface._ball_radius])

    def _centres(self, cells):
        ijk = np.stack(np.unravel_index(cells, tuple(self.dims)), axis=1)
        return self.origin + (ijk + 0.5) * self.cell

    @property
    def nbytes(self) -> int:
        """Memory held for the grid: its tables and the triangles' enclosing balls."""
        tables = (self._keys, self._offsets, self._tri, self._prefix, self._centre_distance)
        return sum(a.nbytes for a in tables + (self._balls,))

    def __len__(self):
        return len(self._keys)

    def locate(self, points):
        """``(rows (K,), cell ranks (K,), rho (K,))``: the points (N, 3) inside a kept cell, their cell
        and distance to its centre."""
        pt = np.ascontiguousarray(np.asarray(points, dtype=np.float64).T)
        rank, rho = _locate(pt, self.origin, self.cell, self.dims, self._keys, self.half_diagonal)
        rows = np.flatnonzero(rank >= 0)
        return rows, rank[rows], rho[rows]

    def closest(self, pt, d2, tri, v, w, table, degenerate):
        """Exact closest triangles of the points ``pt`` (3, N) inside the kept cells, compiled
        (``_closest``): ``d2, tri, v, w`` (N,) hold the best found so far (``d2`` inf where none;
        its triangle is not evaluated again) and are updated in place; ``table``, ``degenerate``:
        the surface's (``triangle_kernel.closest_on_triangle``). Returns the (N,) bool mask of the
        points answered; ties between equally near triangles go to the lowest id."""
        answered = np.zeros(pt.shape[1], dtype=np.bool_)
        _closest(pt, d2, tri, v, w, answered, self.origin, self.cell, self.dims, self._keys, self._offsets,
                 self._tri, self._prefix, self._centre_distance, self.step, self.half_diagonal, self._balls,
                 table, degenerate)
        return answered


@kernel
def _cell(x, y, z, origin, cell, dims, keys, half_diagonal):
    """``(rank, rho)`` of the kept cell holding point ``(x, y, z)`` and the point's distance to its
    centre; rank -1 outside every kept cell."""
    fi = np.floor((x - origin[0]) / cell)
    fj = np.floor((y - origin[1]) / cell)
    fk = np.floor((z - origin[2]) / cell)
    # (compared as floats: a point far off or not finite has no int64 cell)
    if not (0 <= fi < dims[0] and 0 <= fj < dims[1] and 0 <= fk < dims[2]) or len(keys) == 0:
        return -1, 0.0
    i, j, k = np.int64(fi), np.int64(fj), np.int64(fk)
    key = (i * dims[1] + j) * dims[2] + k
    lo, hi = 0, len(keys)
    while lo < hi:  # binary search: the first key >= key
        mid = (lo + hi) // 2
        if keys[mid] < key:
            lo = mid + 1
        else:
            hi = mid
    if lo == len(keys) or keys[lo] != key:
        return -1, 0.0
    dx = x - (origin[0] + (i + 0.5) * cell)
    dy = y - (origin[1] + (j + 0.5) * cell)
    dz = z - (origin[2] + (k + 0.5) * cell)
    rho = np.sqrt(dx * dx + dy * dy + dz * dz)
    if rho > half_diagonal * (1 + _EPS):  # (rounding at a cell's face)
        return -1, 0.0
    return lo, rho


@kernel
def _locate(pt, origin, cell, dims, keys, half_diagonal):
    n = pt.shape[1]
    rank, rho = np.empty(n, dtype=np.int64), np.empty(n)
    for i in range(n):
        rank[i], rho[i] = _cell(pt[0, i], pt[1, i], pt[2, i], origin, cell, dims, keys, half_diagonal)
    return rank, rho


@kernel
def _closest(pt, d2, tri, v, w, answered, origin, cell, dims, keys, offsets, tris, prefix, centre_distance,
             step, half_diagonal, balls, table, degenerate):
    """Per point inside a kept cell: its cell's list in order of the lower bound, level by level
    while the level's bound ``l(c, T) <= U + rho`` can hold the answer, each triangle whose
    enclosing ball comes within ``U`` evaluated, ``U`` the best distance so far (the hint's, or
    ``d(c) + rho``, shrinking as better ones turn up; the bounds keep ties). The least
    ``(d2, triangle id)`` of the hint and the evaluated ones is the answer."""
    slack = _EPS * cell
    last = prefix.shape[1] - 1
    for i in range(pt.shape[1]):
        x, y, z = pt[0, i], pt[1, i], pt[2, i]
        rank, rho = _cell(x, y, z, origin, cell, dims, keys, half_diagonal)
        if rank < 0:
            continue
        best, best_t, best_v, best_w = d2[i], tri[i], v[i], w[i]
        hinted = np.isfinite(best)  # the hint's triangle is evaluated already
        bound = min(np.sqrt(best), np.float64(centre_distance[rank]) + rho)
        start = offsets[rank]
        pos, level = start, 0
        while level <= min(np.int64(np.ceil(((bound + rho) * (1 + _EPS) + slack) / step)), last):
            end = start + np.int64(prefix[rank, level])
            level += 1
            while pos < end:
                t = np.int64(tris[pos])
                pos += 1
                if hinted and t == tri[i]:
                    continue
                gx, gy, gz = x - balls[t, 0], y - balls[t, 1], z - balls[t, 2]
                reach = bound * (1 + _EPS) + slack + balls[t, 3]
                if gx * gx + gy * gy + gz * gz > reach * reach:
                    continue
                e, ev, ew = closest_on_triangle(x, y, z, table, t, degenerate)
                if e < best or (e == best and t < best_t):
                    best, best_t, best_v, best_w = e, t, ev, ew
                    bound = min(bound, np.sqrt(e))
        if np.isfinite(best):  # (always: a point's closest triangle is in its cell's list)
            d2[i], tri[i], v[i], w[i] = best, best_t, best_v, best_w
            answered[i] = True
