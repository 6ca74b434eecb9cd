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

    def __init__(self, surface, cell: float, band: float, evaluate):
        """``evaluate(points (3, K), rows (E,), triangles (E,))``: squared distances, v, w of the
        pairs (``surface._evaluate``-like)."""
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
            balls, widest = cKDTree(ball[:, group].T), float(radius[group].max())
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
        d2, _, _ = evaluate(np.ascontiguousarray(centres.T), rows[maybe], tri[maybe])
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
        # each triangle's enclosing ball for the second filter (centre (3, M), radius (M,))
        self._ball, self._ball_radius = surface._ball_centres, surface._ball_radius

    def _centres(self, cells):
        ijk = np.stack(np.unravel_index(cells, tuple(self.dims)), axis=1)
        return self.origin + (ijk + 0.5) * self.cell

    @property
    def nbytes(self) -> int:
        """Memory held for the grid: its tables and the triangles' enclosing balls."""
        tables = (self._keys, self._offsets, self._tri, self._prefix, self._centre_distance)
        return sum(a.nbytes for a in tables + (self._ball, self._ball_radius))

    def __len__(self):
        return len(self._keys)

    def locate(self, points):
        """``(rows (K,), cell ranks (K,), rho (K,))``: the points inside a kept cell, their cell and
        distance to its centre."""
        ijk = np.floor((points - self.origin) / self.cell).astype(np.int64)
        inside = np.flatnonzero(np.all((ijk >= 0) & (ijk < self.dims), axis=1))
        if not len(self._keys):
            inside = inside[:0]
        ijk = ijk[inside]
        key = (ijk[:, 0] * self.dims[1] + ijk[:, 1]) * self.dims[2] + ijk[:, 2]
        rank = np.minimum(np.searchsorted(self._keys, key), len(self._keys) - 1)
        hit = np.flatnonzero(self._keys[rank] == key)
        rows, rank, ijk = inside[hit], rank[hit], ijk[hit]
        diff = points[rows] - (self.origin + (ijk + 0.5) * self.cell)
        rho = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        fits = np.flatnonzero(rho <= self.half_diagonal * (1 + _EPS))  # (rounding at a cell's face)
        return rows[fits], rank[fits], rho[fits]

    def candidates(self, pt, rows, rank, rho, upper):
        """Flat ``(entry rows, triangles)``, grouped by row in the order of ``rows``: the triangles
        that can be nearer to the points ``pt[:, rows]`` (``pt`` (3, N)) than ``upper`` (R,) (an
        upper bound of the distance) or hold its closest point."""
        bound = np.minimum(upper, self._centre_distance[rank] + rho)
        threshold = (bound + rho) * (1 + _EPS) + _EPS * self.cell
        start = self._offsets[rank]
        # the sorted prefix with d(c, T) <= threshold, from the table of prefix lengths
        level = np.minimum(np.ceil(threshold / self.step).astype(np.int64), self._prefix.shape[1] - 1)
        count = self._prefix[rank, level].astype(np.int64)
        first = np.cumsum(count) - count
        entry = np.repeat(np.arange(len(rows)), count)
        position = np.arange(len(entry)) + np.repeat(start - first, count)
        tri = self._tri[position].astype(np.int64)
        # and whose enclosing ball comes within the bound of the point: |x - b| <= bound + radius
        x = np.take(pt, np.take(rows, entry), axis=1)
        x -= np.take(self._ball, tri, axis=1)
        x *= x
        gap2 = x[0] + x[1] + x[2]
        reach = np.take(bound, entry) * (1 + _EPS) + _EPS * self.cell + np.take(self._ball_radius, tri)
        near = np.flatnonzero(gap2 <= reach * reach)
        return entry[near], tri[near]


def closest_from_grid(grid, points, pt, hint, evaluate):
    """Exact closest triangles of the ``points`` (N, 3) (``pt``: the same as (3, N)) inside the
    grid's kept cells.

    ``hint``: ``(d2, tri, v, w)`` (N,) each, the best found so far (``d2`` inf where none), whose
    distance bounds the search and whose triangle is not evaluated again. ``evaluate(pt, rows,
    triangles)``: squared distances and barycentric ``(v, w)`` of the pairs. Returns ``(rows, d2,
    tri, v, w)`` of the points answered; ties between equally near triangles go to the lowest id.
    """
    hd2, htri, hv, hw = hint
    rows, rank, rho = grid.locate(points)
    entry, tri = grid.candidates(pt, rows, rank, rho, np.sqrt(hd2[rows]))
    at = rows[entry]
    other = np.flatnonzero((tri != htri[at]) | np.isinf(hd2[at]))  # the hint's triangle is evaluated already
    entry, tri = entry[other], tri[other]
    d2, v, w = evaluate(pt, rows[entry], tri)
    out = hd2[rows], htri[rows], hv[rows], hw[rows]
    if len(entry):
        starts = np.flatnonzero(np.r_[True, entry[1:] != entry[:-1]])
        best = np.minimum.reduceat(d2, starts)
        counts = np.diff(np.r_[starts, len(entry)])
        tied = d2 == np.repeat(best, counts)
        lowest = np.minimum.reduceat(np.where(tied, tri, np.iinfo(np.int64).max), starts)
        pick = np.flatnonzero(tied & (tri == np.repeat(lowest, counts)))
        at = entry[starts]
        won = np.flatnonzero((best < out[0][at]) | ((best == out[0][at]) & (lowest < out[1][at])))
        at, pick = at[won], pick[won]
        for column, value in zip(out, (d2, tri, v, w)):
            column[at] = value[pick]
    answered = np.flatnonzero(np.isfinite(out[0]))  # (all: a point's closest triangle is a candidate)
    return (rows[answered], *(column[answered] for column in out))
