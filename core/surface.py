"""A triangle surface indexed once for exact point-to-surface queries (closest point on triangles).

Matching a probe against a surface asks, many times, for the closest point of each probe point on
the surface's triangles (the paper computes "the nearest distance from point to surface instead of
nearest distance between vertices"). The index is built once per surface and reused by every
query, so a gallery face is indexed once and matched against every probe.

Why a query is exact: every triangle is represented in a scipy cKDTree by proxy points (its
centroid; large triangles are split into ``s x s`` similar sub-triangles and contribute each
sub-centroid), such that every point of the triangle lies within ``cover`` of one of its proxies.
A point's ``k`` nearest proxies give candidate triangles, whose exact distances are computed;
any triangle not among them is at least ``d_k - cover`` away (``d_k`` = k-th proxy distance). When
the best exact distance is within that bound the answer is certified; otherwise ``k`` doubles for
the uncertified points only, until certified or every triangle has been examined.

``ClosestPointTracker`` keeps each point's candidates between calls for a point set that moves a
little at a time (ICP): a point that moved by ``delta`` since its candidates were found is still
certified while its best distance is within ``d_k - delta - cover``, so most ICP iterations need
no tree query at all.
"""

from __future__ import annotations

import numpy as np

from . import mesh as _mesh
from .mesh import as_points, validate_mesh

_DEGENERATE_SIN2 = 1e-12  # |ab x ac|^2 <= this * |ab|^2 |ac|^2: the triangle has (near) zero area
_SPLIT_RADIUS = 1.5  # triangles larger than this x the median enclosing radius get several proxies
_MAX_SPLIT = 32  # at most 32 x 32 proxies per triangle (exactness holds beyond; only speed drops)


def closest_on_triangles(points, a, b, c):
    """Exact closest points of ``points[i]`` on triangles ``(a[i], b[i], c[i])``, all (K, 3).

    Returns ``(closest (K, 3), squared_distances (K,))``. Degenerate triangles (zero area,
    repeated vertices) are handled as the union of their edges.
    """
    p, a, b, c = (np.asarray(x, dtype=np.float64) for x in (points, a, b, c))
    data = _triangle_data(a, b, c)
    closest, d2, _, _ = _closest(p.T, data, _degenerate(data))
    return closest.T, d2


def _triangle_data(a, b, c):
    """Per-triangle constants of the region test, field-major (12, M): a, ab, ac (x, y, z each),
    |ab|^2, |ac|^2, ab.ac. Field-major so that a gather gives contiguous arrays per field."""
    ab, ac = b - a, c - a
    dots = [np.einsum("ij,ij->i", x, y) for x, y in ((ab, ab), (ac, ac), (ab, ac))]
    return np.ascontiguousarray(np.column_stack([a, ab, ac] + dots).T)


def _degenerate(data):
    aa, cc, bc = data[9], data[10], data[11]
    return aa * cc - bc * bc <= _DEGENERATE_SIN2 * aa * cc


def _closest(p, data, degenerate):
    """Ericson's region method ("Real-Time Collision Detection", 5.1.5), elementwise.

    ``p`` (3, ...) points and ``data`` (12, ...) triangles (see ``_triangle_data``), broadcast
    against each other. Only two dot products per pair: the other four region tests follow from
    the precomputed ``|ab|^2, |ac|^2, ab.ac``. Regions are blended arithmetically (masked
    selection is several times slower in numpy). Returns ``(closest (3, ...), squared distance,
    v, w)`` with ``closest = a + v ab + w ac``.
    """
    ax, ay, az, bx, by, bz, cx, cy, cz, aa, cc, bc = data
    px, py, pz = p[0] - ax, p[1] - ay, p[2] - az  # ap
    d1 = bx * px + by * py + bz * pz
    d2 = cx * px + cy * py + cz * pz
    d3, d4 = d1 - aa, d2 - bc  # ab.bp, ac.bp
    d5, d6 = d1 - bc, d2 - cc  # ab.cp, ac.cp
    va = d3 * d6 - d5 * d4
    vb = d5 * d2 - d1 * d6
    vc = d1 * d4 - d3 * d2
    with np.errstate(divide="ignore", invalid="ignore"):
        den = va + vb + vc  # = |ab x ac|^2 > 0 unless degenerate
        v, w = vb / den, vc / den  # interior; the regions below take priority in Ericson's order
        e_bc, f_bc = d4 - d3, d5 - d6
        t_bc = e_bc / (e_bc + f_bc)
        regions = (  # lowest priority first: a later region overrides an earlier one
            ((va <= 0) & (e_bc >= 0) & (f_bc >= 0), 1.0 - t_bc, t_bc),  # edge bc
            ((vb <= 0) & (d2 >= 0) & (d6 <= 0), 0.0, d2 / cc),  # edge ac
            ((d6 >= 0) & (d5 <= d6), 0.0, 1.0),  # vertex c
            ((vc <= 0) & (d1 >= 0) & (d3 <= 0), d1 / aa, 0.0),  # edge ab
            ((d3 >= 0) & (d4 <= d3), 1.0, 0.0),  # vertex b
            ((d1 <= 0) & (d2 <= 0), 0.0, 0.0),  # vertex a
        )
        for mask, rv, rw in regions:
            keep = ~mask
            v = v * keep + mask * rv
            w = w * keep + mask * rw
    if degenerate.any():
        v[degenerate], w[degenerate] = _closest_on_edges(
            np.stack([px, py, pz])[:, degenerate].T,
            np.stack([bx, by, bz])[:, degenerate].T,
            np.stack([cx, cy, cz])[:, degenerate].T,
        )
    ox, oy, oz = v * bx + w * cx, v * by + w * cy, v * bz + w * cz
    dx, dy, dz = px - ox, py - oy, pz - oz
    return np.stack([ax + ox, ay + oy, az + oz]), dx * dx + dy * dy + dz * dz, v, w


def _closest_on_edges(ap, ab, ac):
    """Barycentric ``(v, w)`` of the closest point on the three edges (for degenerate triangles,
    where the region method divides by a zero area)."""
    best = np.full(len(ap), np.inf)
    v = np.zeros(len(ap))
    w = np.zeros(len(ap))
    # edges a->b, a->c, b->c as (start, direction) in (v, w) coordinates
    for (sv, sw), (ev, ew) in (((0, 0), (1, 0)), ((0, 0), (0, 1)), ((1, 0), (-1, 1))):
        start = sv * ab + sw * ac
        edge = ev * ab + ew * ac
        length2 = np.einsum("ij,ij->i", edge, edge)
        rel = ap - start
        with np.errstate(divide="ignore", invalid="ignore"):
            t = np.where(length2 > 0, np.einsum("ij,ij->i", rel, edge) / length2, 0.0)
        t = np.clip(t, 0.0, 1.0)
        diff = rel - t[:, None] * edge
        d2 = np.einsum("ij,ij->i", diff, diff)
        better = d2 < best
        best = np.where(better, d2, best)
        v = np.where(better, sv + t * ev, v)
        w = np.where(better, sw + t * ew, w)
    return v, w


def _enclosing_balls(a, b, c):
    """Smallest ball around each triangle: centre as barycentric ``(v, w)`` and radius.

    Acute triangles: the circumcircle; right, obtuse and degenerate ones: the longest edge's
    midpoint. Tighter than the centroid ball, so fewer candidates per query.
    """
    la, lb, lc = (np.einsum("ij,ij->i", x, x) for x in (c - b, a - c, b - a))  # |bc|^2, |ca|^2, |ab|^2
    wa, wb, wc = la * (lb + lc - la), lb * (lc + la - lb), lc * (la + lb - lc)
    total = wa + wb + wc
    acute = (wa > 0) & (wb > 0) & (wc > 0) & (total > 0)
    v = np.zeros(len(a))
    w = np.zeros(len(a))
    with np.errstate(divide="ignore", invalid="ignore"):
        v[acute], w[acute] = wb[acute] / total[acute], wc[acute] / total[acute]
    longest = np.argmax(np.stack([la, lb, lc]), axis=0)  # edge opposite a, b or c
    mid = ~acute
    v[mid] = np.choose(longest[mid], [0.5, 0.0, 0.5])
    w[mid] = np.choose(longest[mid], [0.5, 0.5, 0.0])
    centre = a + v[:, None] * (b - a) + w[:, None] * (c - a)
    radius = np.sqrt(np.max([np.einsum("ij,ij->i", q - centre, q - centre) for q in (a, b, c)], axis=0))
    return v, w, radius


def _proxies(a, b, c):
    """Proxy points for the tree: (points (P, 3), owner triangle (P,), radius (P,)).

    Every point of a triangle lies within its proxies' radius of one of them: the centre of its
    smallest enclosing ball, or, for a triangle larger than ``_SPLIT_RADIUS`` x the median, the
    ball centres of its ``s x s`` similar sub-triangles (radius ``r / s``).
    """
    bv, bw, radius = _enclosing_balls(a, b, c)
    ab, ac = b - a, c - a
    limit = _SPLIT_RADIUS * max(float(np.median(radius)), 1e-300)
    splits = np.clip(np.ceil(radius / limit), 1, _MAX_SPLIT).astype(np.int64)
    points, owners, radii = [], [], []
    for s in np.unique(splits):
        tri = np.flatnonzero(splits == s)
        i, j = np.divmod(np.arange(s * s), s)
        up, down = i + j <= s - 1, i + j <= s - 2
        # sub-triangle (i, j) up: corners (i, j) + unit triangle; down: (i+1, j+1) - unit triangle
        sv = (np.r_[i[up], i[down] + 1][None, :] + np.r_[1.0 * up[up], -1.0 * down[down]][None, :] * bv[tri, None]) / s
        sw = (np.r_[j[up], j[down] + 1][None, :] + np.r_[1.0 * up[up], -1.0 * down[down]][None, :] * bw[tri, None]) / s
        pts = a[tri, None, :] + sv[..., None] * ab[tri, None, :] + sw[..., None] * ac[tri, None, :]
        points.append(pts.reshape(-1, 3))
        owners.append(np.repeat(tri, sv.shape[1]))
        radii.append(np.repeat(radius[tri] / s, sv.shape[1]))
    return np.concatenate(points), np.concatenate(owners), np.concatenate(radii)


class Surface:
    """A triangle mesh with an index for exact closest-point queries; build once, query often.

    ``vertices`` (N, 3) and ``faces`` (M, 3) are validated by ``core.mesh.validate_mesh``.
    Attributes: ``vertices``, ``faces``, ``face_normals`` (M, 3, zero for degenerate triangles),
    ``vertex_normals`` (N, 3, area-weighted), ``diagonal`` (bounding-box diagonal of the used
    vertices), ``cover`` (largest distance from a triangle point to its nearest proxy).
    """

    def __init__(self, vertices, faces):
        from scipy.spatial import cKDTree

        v, f = validate_mesh(vertices, faces, "surface")
        v.flags.writeable = False
        f.flags.writeable = False
        self.vertices, self.faces = v, f
        a, b, c = v[f[:, 0]], v[f[:, 1]], v[f[:, 2]]
        self._data = _triangle_data(a, b, c)
        self._degenerate = _degenerate(self._data)
        self.face_normals = _mesh.face_normals(v, f)
        self.vertex_normals = _mesh.vertex_normals(v, f)
        used = v[np.unique(f)]
        self.diagonal = float(np.linalg.norm(used.max(axis=0) - used.min(axis=0)))
        proxies, self._owner, self._radius = _proxies(a, b, c)
        self.cover = float(self._radius.max())
        self._tree = cKDTree(proxies)
        # first-pass candidates: the proxies within 1.5 x cover on a flat patch (an estimate;
        # exactness does not depend on it)
        area = float(_mesh.face_areas(v, f).sum())
        self._density = density = len(proxies) / area if area > 0 else 1.0
        k = int(np.clip(np.ceil(np.pi * (1.5 * self.cover) ** 2 * density), 4, 48))
        self._k_start = min(k, len(proxies))

    @property
    def triangle_count(self) -> int:
        return len(self.faces)

    def closest_points(self, points):
        """Exact closest point on the surface for every point.

        Returns ``(closest (N, 3), distances (N,), triangle_ids (N,))``.
        """
        hit = _Query(self, as_points(points)).run()
        return hit.closest, np.sqrt(hit.d2), hit.tri

    def closest_points_and_normals(self, points):
        """``closest_points`` plus the smooth normal at each closest point (N, 3): the vertex
        normals interpolated with the closest point's barycentric coordinates."""
        hit = _Query(self, as_points(points)).run()
        return hit.closest, np.sqrt(hit.d2), hit.tri, self.normals_at(hit.tri, hit.v, hit.w)

    def signed_distances(self, points) -> np.ndarray:
        """Point-to-surface distance (N,), positive on the side the normals point to.

        The sign comes from the smooth normal at the closest point, which is stable on edges and
        vertices where neighbouring face normals disagree.
        """
        p = as_points(points)
        closest, d, _, normals = self.closest_points_and_normals(p)
        return np.where(np.einsum("ij,ij->i", p - closest, normals) < 0, -d, d)

    def normals_at(self, triangle_ids, v, w) -> np.ndarray:
        """Unit vertex normals interpolated at barycentric ``(v, w)`` in ``triangle_ids``
        (face normal where the interpolation vanishes)."""
        f = self.faces[triangle_ids]
        vn = self.vertex_normals
        u = 1.0 - v - w
        n = u[:, None] * vn[f[:, 0]] + v[:, None] * vn[f[:, 1]] + w[:, None] * vn[f[:, 2]]
        length = np.linalg.norm(n, axis=1)
        ok = length > 1e-12
        n[ok] /= length[ok, None]
        n[~ok] = self.face_normals[triangle_ids[~ok]]
        return n

    def tracker(self) -> "ClosestPointTracker":
        """A closest-point query that remembers candidates for a point set moving step by step."""
        return ClosestPointTracker(self)


_CHUNK = 8192  # pairs per evaluation chunk: temporaries stay small enough to be reused by malloc


class _Hits:
    """Best closest point found so far for each of ``n`` query points."""

    def __init__(self, n):
        self.d2 = np.full(n, np.inf)
        self.tri = np.zeros(n, dtype=np.int64)
        self.v = np.zeros(n)
        self.w = np.zeros(n)
        self.closest = np.zeros((n, 3))


class _Query:
    """One exact closest-point query of ``points``; the tracker seeds it with cached candidates."""

    def __init__(self, surface: Surface, points: np.ndarray):
        self.s = surface
        self.p = points
        self.hits = _Hits(len(points))
        self.idx = None  # (R, k) proxies of the last tree pass per point, for the tracker
        self.dist = None  # (R, k) their distances
        self.kth = None  # (R,) k-th proxy distance of that pass (inf: every proxy examined)

    def consider(self, rows, tri, active=None):
        """Evaluate triangles ``tri`` (R, k) for points ``rows`` (R,) where ``active`` (R, k);
        keep improvements."""
        s, h = self.s, self.hits
        rr, jj = np.nonzero(np.ones(tri.shape, dtype=bool) if active is None else active)
        n = len(rr)
        if n == 0:
            return
        ids, pts = tri[rr, jj], self.p[rows[rr]].T
        d2 = np.empty(n)
        vw = np.empty((2, n))
        closest = np.empty((3, n))
        for lo in range(0, n, _CHUNK):
            hi = min(lo + _CHUNK, n)
            sel = ids[lo:hi]
            closest[:, lo:hi], d2[lo:hi], vw[0, lo:hi], vw[1, lo:hi] = _closest(
                pts[:, lo:hi], np.take(s._data, sel, axis=1), s._degenerate[sel]
            )
        full = np.full(tri.shape, np.inf)
        full[rr, jj] = d2
        pair = np.zeros(tri.shape, dtype=np.int64)
        pair[rr, jj] = np.arange(n)
        j = np.argmin(full, axis=1)
        local = np.arange(len(rows))
        best = full[local, j]
        better = best < h.d2[rows]
        pick = pair[local[better], j[better]]
        r = rows[better]
        h.d2[r] = best[better]
        h.tri[r] = ids[pick]
        h.v[r], h.w[r] = vw[0, pick], vw[1, pick]
        h.closest[r] = closest[:, pick].T

    def consider_near(self, rows, idx, lower):
        """Evaluate proxies ``idx`` (R, k) whose triangle may beat the best so far: its distance is
        at least ``lower`` (R, k)."""
        reach = np.sqrt(self.hits.d2[rows])
        self.consider(rows, self.s._owner[idx], lower < reach[:, None])

    def search(self, rows, k, examined=None):
        """Tree pass over ``rows`` with ``k`` proxies: the nearest one first, then every candidate
        that can still beat the best so far. Proxies nearer than ``examined`` (R,) were evaluated
        by an earlier pass and are skipped. Returns the k-th proxy distance (R,)."""
        s = self.s
        dist, idx = s._tree.query(self.p[rows], k=k)
        dist, idx = dist.reshape(len(rows), k), idx.reshape(len(rows), k)
        lower = dist - s._radius[idx]
        if examined is None:
            self.consider(rows, s._owner[idx[:, :1]])
            self.idx, self.dist = idx, dist
        else:
            lower[dist < examined[:, None]] = np.inf
        self.consider_near(rows, idx, lower)
        return dist[:, -1] if k < len(s._owner) else np.full(len(rows), np.inf)

    def certified(self, rows, bound):
        """Mask of ``rows`` whose best distance is no more than ``bound - cover``: the least
        distance of any triangle without a proxy within ``bound``."""
        lower = np.maximum(bound - self.s.cover, 0.0)
        return self.hits.d2[rows] <= lower * lower

    def run(self, rows=None):
        """Exact answers for ``rows`` (all points by default): a first pass, then larger passes for
        the points it does not certify, sized from the density of proxies and the distance found
        (a point at height h over a flat patch needs the proxies of a disc of radius
        sqrt(cover^2 + 2 h cover)), doubling when that estimate falls short."""
        s = self.s
        rows = np.arange(len(self.p)) if rows is None else rows
        k = np.full(len(rows), s._k_start)
        kth = self.kth = self.search(rows, s._k_start)
        total = len(s._owner)
        while len(rows):
            open_ = ~self.certified(rows, kth)
            rows, k, kth = rows[open_], k[open_], kth[open_]
            if not len(rows):
                break
            h = np.sqrt(self.hits.d2[rows])
            estimate = 1.5 * np.pi * (s.cover**2 + 2.0 * h * s.cover) * s._density
            want = np.maximum(2 * k, estimate)
            # one tree pass per power-of-two size class, so a far point does not enlarge the rest
            k = np.minimum(s._k_start * 2 ** np.ceil(np.log2(want / s._k_start)), total).astype(np.int64)
            for size in np.unique(k):
                group = k == size
                kth[group] = self.search(rows[group], int(size), examined=kth[group])
        return self.hits


class ClosestPointTracker:
    """Exact closest points for a point set queried repeatedly as it moves (ICP iterations).

    Same answers as ``Surface.closest_points``. Between calls each point keeps its first-pass
    proxies (ids and distances), its anchor position and best triangle; after a move by
    ``delta``, a cached proxy's triangle is at least ``distance - delta - radius`` away and any
    other triangle at least ``kth - delta - cover``, so most points need no tree query. A call
    with a different number of points starts afresh.
    """

    def __init__(self, surface: Surface):
        self.surface = surface
        self._anchor = None

    def closest_points(self, points):
        """``(closest (N, 3), distances (N,), triangle_ids (N,))``, exact."""
        hit = self._run(as_points(points))
        return hit.closest, np.sqrt(hit.d2), hit.tri

    def _run(self, p):
        s = self.surface
        q = _Query(s, p)
        if self._anchor is None or len(self._anchor) != len(p):
            hits = q.run()
            self._anchor, self._idx, self._dist, self._kth = p.copy(), q.idx, q.dist, q.kth
            self._best = hits.tri.copy()
            return hits
        rows = np.arange(len(p))
        moved = np.linalg.norm(p - self._anchor, axis=1)
        q.consider(rows, self._best[:, None])
        q.consider_near(rows, self._idx, self._dist - moved[:, None] - s._radius[self._idx])
        stale = rows[~q.certified(rows, self._kth - moved)]
        if len(stale):
            q.run(stale)
            self._anchor[stale] = p[stale]
            self._idx[stale], self._dist[stale], self._kth[stale] = q.idx, q.dist, q.kth
        self._best = q.hits.tri.copy()
        return q.hits
