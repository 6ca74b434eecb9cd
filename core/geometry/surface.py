"""A triangle surface indexed once for exact point-to-surface queries (closest point on triangles).

Matching a probe against a surface asks, many times, for the closest point of each probe point on
the surface's triangles (the paper computes "the nearest distance from point to surface instead of
nearest distance between vertices"). The index is built once per surface and reused by every
query, so a gallery face is indexed once and matched against every probe.

Why a query is exact: every triangle is represented by proxy points (the centre of its smallest
enclosing ball; a triangle much larger than the median is split into ``s x s`` similar
sub-triangles and contributes each one's centre), such that every point of the triangle lies
within its proxy's radius, at most ``cover``, of a proxy: a triangle at distance ``d`` has a proxy
with ``proxy distance - radius <= d``. ``closest_points`` and ``SurfaceWalker.exact`` search a
compiled tree over the triangles' boxes (``proxy_tree.ProxyTree``, in the order of their first
proxies) from the best distance so far (a hint's triangle), evaluating exactly (Ericson's region
method) every triangle whose box can still beat it, the bound shrinking as better triangles turn
up: one compiled pass per query, certified. Degenerate (zero-area) triangles are evaluated as
their three edges.

``ClosestPointTracker`` keeps each point's candidates between calls for a point set that moves a
little at a time, from cKDTree passes over the same proxies (``_Query.run``: the ``k`` nearest
proxies, within ``3 cover``; any triangle without a proxy among them is at least ``d_k - cover``
away, ``d_k`` the k-th proxy distance; a point not certified by that gets one more pass over
every proxy within ``best + cover``): a point that moved by ``delta`` since its candidates were
found is still certified while its best distance is within ``d_k - delta - cover``, so most
calls need no tree query at all. Each cached candidate keeps a lower bound of its triangle's
distance (the exact distance once evaluated), so after a small move only the near-ties of the
last best triangle are evaluated again. Ball passes reach a little further than needed (twice
the last move) so that far points stay certified too. With ``exact_count`` it refines only the
points that may be among the ``exact_count`` nearest (what trimmed ICP keeps), from lower bounds
of the others' distances; a later call at the very same positions completes only the points left
open. Its candidates are flat (point, proxy) pairs (tree pass, ragged ball lists, the cache): one
lower-bound filter and one compiled evaluation keeping each point's nearest per pass.

A surface that answers many queries (a gallery face) also gets a candidate grid
(``surface_grid.CandidateGrid``: per cell of a grid near the surface, the triangles that can be
closest to a point in it), built by ``prepare_for_queries`` or by itself once its certified
queries have asked for ``_GRID_AFTER`` points per triangle: ``closest_points`` and
``SurfaceWalker.exact`` then answer the points inside it from their cell's list (compiled), the
others from the proxy tree, the same answers. Equally near triangles go to the lowest id, with
the grid or without, by the proxy tree or the tracker.

The build is compiled passes over the triangles and corners (``index_kernel``: triangle
constants, normals, enclosing balls and boxes, vertex rings and neighbours, the triangle across
each edge, the border) and the vertices' compiled tree (``vertex_tree``). The proxies, their
cKDTree (the tracker's passes, the grid's build) and their column grid (the walk's first start,
``_nearest_triangles``) are made at their first use.

Two threads in the main process (``core.parallel``; a single registration: wall time is what its
user waits for), one in a pool's worker process: the build runs the topology and the vertex tree
beside the triangles' arrays and the proxy tree (on one thread the proxy tree is built at the
first certified query); the compiled trees' queries of a few hundred points or more share their
points between the two threads, a cKDTree pass of ``_PARALLEL_POINTS`` or more runs on two workers. The
answers are the same bit for bit.
"""

from __future__ import annotations

import itertools

import numpy as np

from . import index_kernel as _index
from ..parallel import beside, threads
from .mesh import as_points, row_norms, validate_mesh
from .border_kernel import on_border as _on_border
from .surface_walk import walk as _surface_walk
from .triangle_kernel import evaluate_pairs as _evaluate
from .triangle_kernel import keep_nearest as _keep_nearest
from .vertex_tree import VertexTree
from .vertex_walk import walk as _vertex_walk

_DEGENERATE_SIN2 = 1e-12  # |ab x ac|^2 <= this * |ab|^2 |ac|^2: the triangle has (near) zero area
_SPLIT_RADIUS = 1.5  # triangles larger than this x the median enclosing radius get several proxies
_BALL_SLACK = 1.0  # tracker ball passes reach this x cover further (the k-pass reaches about as far)
_MAX_SPLIT = 32  # at most 32 x 32 proxies per triangle (exactness holds beyond; only speed drops)
_GRID_CELL = 1.5  # candidate grid: cube side, x the mean edge length
_GRID_BAND = 3.0  # candidate grid: cells whose centre is within this x cover of the surface
# a surface builds its candidate grid by itself once its certified queries have asked for this many
# points per triangle: the build costs about what the grid saves on 15 (a 2k-vertex face) to 35
# (a 9k-vertex scan) points per triangle, so a surface queried that much has paid at most twice
# the build, one queried less (a single registration: a few points per triangle) never builds it
_GRID_AFTER = 32
# a cKDTree pass over at least this many points runs on two threads (see _tree_workers): below it
# starting the threads costs about what the split saves
_PARALLEL_POINTS = 4096
# the walk's first start (column_grid): cells of this x cover (0.5 - 1.5 on the development scans: within
# 10 % of each other; smaller cells settle fewer points, larger ones look at more proxies per point)
_COLUMN_CELL = 0.75


def _tree_workers(points: int) -> int:
    """Threads for one cKDTree pass over ``points`` points: ``core.parallel.threads()`` for a big
    pass (two in the main process: a single registration's wall time is what its user waits for;
    one in a pool's worker process, the pool already filling every core), 1 for a small one.
    cKDTree answers every point on its own, so the results are the same bit for bit for any count."""
    return 1 if points < _PARALLEL_POINTS else threads()


def closest_on_triangles(points, a, b, c):
    """Exact closest points of ``points[i]`` on triangles ``(a[i], b[i], c[i])``, all (K, 3).

    Returns ``(closest (K, 3), squared_distances (K,))``. Degenerate triangles (zero area,
    repeated vertices) are handled as the union of their edges.
    """
    p, a, b, c = (np.asarray(x, dtype=np.float64) for x in (points, a, b, c))
    if not (p.ndim == 2 and p.shape[1] == 3 and p.shape == a.shape == b.shape == c.shape):
        raise ValueError(f"points and triangle corners must be (K, 3) arrays of one shape, got "
                         f"{p.shape}, {a.shape}, {b.shape}, {c.shape}")
    if not all(np.isfinite(x).all() for x in (p, a, b, c)):
        raise ValueError("points and triangle corners must be finite (NaN or infinite coordinates given)")
    data, table = _triangle_arrays(a, b, c)[:2]
    every = np.arange(len(p))
    d2, v, w = _evaluate(np.ascontiguousarray(p.T), every, table, _degenerate(data), every)
    return a + v[:, None] * (b - a) + w[:, None] * (c - a), d2


def _triangle_arrays(a, b, c):
    """``index_kernel.triangle_arrays`` of the triangles ``(a[i], b[i], c[i])`` (M, 3 each)."""
    m = len(a)
    corners = np.ascontiguousarray(np.concatenate([a, b, c]), dtype=np.float64)
    return _index.triangle_arrays(corners, np.arange(3 * m, dtype=np.int64).reshape(3, m).T.copy())


def _triangle_data(a, b, c):
    """Per-triangle constants of the region test, one column per triangle (12, M): a, ab, ac
    (x, y, z each), |ab|^2, |ac|^2, ab.ac. Field-major for the index's vectorised steps (a field of
    every triangle at once); the compiled evaluation reads its transpose (``Surface._table``)."""
    return _triangle_arrays(a, b, c)[0]


def _degenerate(data):
    aa, cc, bc = data[9], data[10], data[11]
    return aa * cc - bc * bc <= _DEGENERATE_SIN2 * aa * cc


def _splits(radius):
    """(M,) int: the ``s`` of each triangle's ``s x s`` proxies (``index_kernel.proxies``): 1, or,
    for a triangle whose enclosing radius is larger than ``_SPLIT_RADIUS`` x the median, enough
    that its sub-triangles' radius ``r / s`` is within that (at most ``_MAX_SPLIT``)."""
    limit = _SPLIT_RADIUS * max(float(np.median(radius)), 1e-300)
    return np.clip(np.ceil(radius / limit), 1, _MAX_SPLIT).astype(np.int64)


def _topology_and_vertex_tree(v, f):
    """``index_kernel.topology``'s arrays but ``used``, then the ids of the vertices triangles use
    (``np.unique(f)``) and the compiled tree over them (``vertex_tree.VertexTree``)."""
    *tables, used = _index.topology(v, f)
    ids = np.flatnonzero(used)
    return (*tables, ids, VertexTree(np.take(v, ids, axis=0)))


class Surface:
    """A triangle mesh with an index for exact closest-point queries; build once, query often.

    ``vertices`` (N, 3) and ``faces`` (M, 3) are validated by ``core.geometry.mesh.validate_mesh``.
    Attributes: ``vertices``, ``faces``, ``face_normals`` (M, 3, zero for degenerate triangles),
    ``vertex_normals`` (N, 3, area-weighted), ``bounds`` (min, max corners of the used vertices),
    ``diagonal`` (their distance), ``cover`` (largest distance from a triangle point to its
    nearest proxy).
    """

    _proxy_tree = None  # built by the first certified query (see proxy_tree)
    _column_grid = None  # built by the walk's first start (see _nearest_triangles)

    def __init__(self, vertices, faces):

        v, f = validate_mesh(vertices, faces, "surface")
        v.flags.writeable = False
        f.flags.writeable = False
        self.vertices, self.faces = v, f
        v = np.ascontiguousarray(v)
        # the topology and the vertex tree on the helper thread (core.parallel), the triangles'
        # arrays and the proxy tree here: independent compiled passes, the same arrays
        topology = beside(_topology_and_vertex_tree, v, f)
        (data, self._table, cross, norm, self.face_normals, bv, bw, centres, radius,
         self._boxes) = _index.triangle_arrays(v, f)
        self._data = data
        self._degenerate = _degenerate(data)
        self._ball_centres, self._ball_radius = centres, radius  # (M, 3), (M,): the proxy tree's order, surface_grid
        self.vertex_normals = _index.vertex_normal_sums(f, cross, len(v))  # (= mesh.vertex_normals)
        self._ball_bary, self._splits = (bv, bw), _splits(radius)
        self.cover = float((radius / self._splits).max())  # the proxies' largest radius
        self._proxy_set = None  # (points, owner, radius), made at their first use (see _proxy_arrays)
        if threads() > 1:  # beside the topology: free; else at the first certified query
            self._proxy_tree = self._build_proxy_tree()
        self._proxy_kdtree = None  # built by its first use (see _tree)
        # first-pass candidates: the proxies within 1.25 x cover on a flat patch (an estimate;
        # exactness does not depend on it; 1.5 x certifies a few more points but costs more
        # tree time than they save)
        area = 0.5 * float(norm.sum())
        count = int(np.dot(self._splits, self._splits))  # proxies
        density = count / area if area > 0 else 1.0
        k = int(np.clip(np.ceil(np.pi * (1.25 * self.cover) ** 2 * density), 4, 48))
        self._k_start = min(k, count)
        (self._rings, self._neighbour_vertices, self._stay2, self._neighbours, self._boundary_edge,
         self._boundary_vertex, self._border_triangle, self._vertex_ids, self._vertex_tree) = topology()
        for table in (self._rings, self._neighbour_vertices, self._neighbours):
            table.flags.writeable = False
        self._vertex_columns = np.ascontiguousarray(v.T)  # (3, V): one gather per coordinate (walk_vertices)
        used = np.take(self._vertex_columns, self._vertex_ids, axis=1)  # (3, U): reductions along rows are faster
        self.bounds = (used.min(axis=1), used.max(axis=1))
        self.diagonal = float(np.linalg.norm(self.bounds[1] - self.bounds[0]))
        self._grid = None
        self._queried = 0  # points of the certified queries so far (see _count_query)

    @property
    def triangle_count(self) -> int:
        return len(self.faces)

    def _proxy_arrays(self):
        """The proxies of the cKDTree passes (tracker, the grid's build) and the column grid:
        ``(points (P, 3), owner triangle (P,), radius (P,))``, made at their first use. Every point
        of a triangle lies within its proxy's radius (at most ``cover``) of one of them: the centre
        of its smallest enclosing ball (``index_kernel.triangle_arrays``: acute triangles the
        circumcircle, right, obtuse and degenerate ones the longest edge's midpoint), or for a
        large triangle the ball centres of its ``s x s`` similar sub-triangles (``_splits``)."""
        if self._proxy_set is None:
            self._proxy_set = _index.proxies(self._data, *self._ball_bary, self._ball_centres, self._ball_radius,
                                             self._splits)
        return self._proxy_set

    @property
    def _proxies(self):
        return self._proxy_arrays()[0]

    @property
    def _owner(self):
        return self._proxy_arrays()[1]

    @property
    def _radius(self):
        return self._proxy_arrays()[2]

    def prepare_for_queries(self, cell: float | None = None, band: float | None = None):
        """Build the candidate grid (``surface_grid.CandidateGrid``) that answers exact closest-point
        queries near the surface without a tree pass; returns it. Worth it for a surface that
        answers many queries (a gallery face matched against every probe), not for one
        registration. ``cell``: the cube side (default ``_GRID_CELL`` x the mean edge length),
        ``band``: cells whose centre is within it of the surface are kept (default
        ``_GRID_BAND`` x cover). The answers are the same as without it (ties between equally
        near triangles: the lowest id)."""
        from .surface_grid import CandidateGrid

        if cell is None:
            ab, ac = self._data[3:6], self._data[6:9]
            edges = [np.sqrt(np.einsum("ij,ij->j", x, x)) for x in (ab, ac, ac - ab)]
            cell = _GRID_CELL * float(np.mean(edges))
        band = _GRID_BAND * self.cover if band is None else band
        if not (np.isfinite(cell) and cell > 0 and np.isfinite(band) and band >= 0):
            raise ValueError(f"cell must be > 0 and band >= 0, got {cell!r} and {band!r}")
        self._grid = None  # its build queries the tree
        self._grid = CandidateGrid(self, cell, band)
        return self._grid

    def _evaluate_pairs(self, points, rows, tri):
        """``_evaluate`` of the pairs (column ``rows[i]`` of ``points`` (3, N), triangle ``tri[i]``)."""
        return _evaluate(points, rows, self._table, self._degenerate, tri)

    @property
    def _tree(self):
        """cKDTree of the proxies, for the tracker's passes and the candidate grid's build; built at
        its first use (one registration never asks for it: the walk starts from the coarse stage's
        vertices or from ``_nearest_triangles``, and the compiled ``proxy_tree`` certifies)."""
        if self._proxy_kdtree is None:
            from scipy.spatial import cKDTree

            # leaves of 32: ball passes of far points take 15 % less tree time than with 16; the
            # sliding-midpoint split (not balanced) builds in 60 % of the time and queries as fast
            self._proxy_kdtree = cKDTree(self._proxies, leafsize=32, balanced_tree=False)
        return self._proxy_kdtree

    @property
    def proxy_tree(self):
        """The compiled tree over the triangles (``proxy_tree.ProxyTree``) that certifies the
        closest points the candidate grid does not answer; built with the index on two threads,
        else at the first certified query."""
        if self._proxy_tree is None:
            self._proxy_tree = self._build_proxy_tree()
        return self._proxy_tree

    def _build_proxy_tree(self):
        from .proxy_tree import ProxyTree

        return ProxyTree(self._ball_centres, self._boxes, self.cover)

    @property
    def grid(self):
        """The candidate grid, or None until ``prepare_for_queries`` (called by the surface itself
        once its certified queries have asked for ``_GRID_AFTER`` points per triangle)."""
        return self._grid

    def _count_query(self, points: int):
        """A certified query of ``points`` points (``closest_points``, ``SurfaceWalker.exact``): the
        grid is built once they add up to ``_GRID_AFTER`` per triangle."""
        self._queried += points
        if self._grid is None and self._queried >= _GRID_AFTER * len(self.faces):
            self.prepare_for_queries()

    @property
    def vertex_tree(self) -> VertexTree:
        """The compiled tree (``vertex_tree.VertexTree``) of the vertices triangles use
        (``vertex_ids`` maps its rows to vertex indices), built with the index (a gallery face
        builds it once): partial ICP's coarse steps pair points with their nearest vertex."""
        return self._vertex_tree

    def nearest_vertices(self, points) -> tuple[np.ndarray, np.ndarray]:
        """``(distances (N,), rows (N,))``: each point's nearest vertex, as a row of ``vertex_tree``
        (equally near vertices: the lowest row); cKDTree's ``query`` answers bit for bit, one
        compiled call (``vertex_tree.VertexTree.nearest``)."""
        return self._vertex_tree.nearest(points)

    def walk_vertices(self, points, start, rounds: int = 6) -> tuple[np.ndarray, np.ndarray]:
        """``(distances (N,), vertex indices (N,))``: from vertices ``start`` (N,), each point walks
        to the nearest of its vertex's neighbours while that is nearer, at most ``rounds`` times
        (``vertex_walk.walk``, compiled); points still walking then, and those that walked to an
        inner vertex farther than ``2 cover``, are looked up in ``vertex_tree``. A local minimum of
        the vertex distance near the surface, the nearest vertex whenever the mesh leads there
        (nearly always for a point that moved by less than an edge since ``start``): partial ICP's
        coarse steps. (Beyond a border the nearest vertex is on it and the walk follows the border;
        far at an inner vertex, the walk may have stopped short at a fold.)"""
        nbrs = self.vertex_neighbours
        points = np.ascontiguousarray(points, dtype=np.float64)
        d2, near, lookup = _vertex_walk(points, np.ascontiguousarray(start, dtype=np.int64), self._vertex_columns, nbrs,
                                 self._stay2, max(int(rounds), 1), (2.0 * self.cover) ** 2, self.boundary_vertices)
        rows = np.flatnonzero(lookup)
        if len(rows):
            gap, found = self.nearest_vertices(points[rows])
            near[rows], d2[rows] = self.vertex_ids[found], gap * gap
        return np.sqrt(d2), near

    @property
    def vertex_neighbours(self) -> np.ndarray:
        """(V, D) int: the vertices sharing an edge with each vertex, those of higher index first,
        then the lower ones, each ascending, a row padded with the vertex itself (D = the largest
        degree). Built with the index (``index_kernel.topology``)."""
        return self._neighbour_vertices

    def _nearest_triangles(self, points) -> np.ndarray:
        """(N,) the triangle of each point's nearest proxy (equally near ones: the lowest triangle
        id): the walk's first start. A grid of columns over the proxies (``column_grid``, cells of
        ``_COLUMN_CELL`` x ``cover``, built at the first call) answers the points near the surface,
        a compiled tree over the proxies the others."""
        if self._column_grid is None:
            from .column_grid import ColumnGrid

            self._column_grid = ColumnGrid(self._proxies, self._owner, _COLUMN_CELL * self.cover)
        return self._column_grid.nearest_owners(points)

    @property
    def vertex_ids(self) -> np.ndarray:
        return self._vertex_ids

    @property
    def boundary_vertices(self) -> np.ndarray:
        """(N,) bool: the vertex lies on an open border of the mesh (an edge one triangle uses)."""
        return self._boundary_vertex

    @property
    def triangle_neighbours(self) -> np.ndarray:
        """(M, 3) int: the triangle across edge ab, bc and ca of each triangle (itself across an
        open border or an edge more than two triangles share)."""
        return self._neighbours

    def on_border(self, triangle_ids, v, w) -> np.ndarray:
        """(K,) bool: the surface points at barycentric ``(v, w)`` of ``triangle_ids`` (closest points,
        as the region method clamps them onto edges and corners exactly) lie on an open border: on a
        boundary edge, or at a boundary vertex. Beyond a border the residual to such a point runs
        along the surface rather than across it. Only the triangles with a corner on the border are
        looked at (a boundary edge has both ends there): ``border_kernel.on_border``, compiled."""
        return _on_border(np.ascontiguousarray(triangle_ids, dtype=np.int64), np.ascontiguousarray(v, dtype=np.float64),
                          np.ascontiguousarray(w, dtype=np.float64), self._border_triangle, self._boundary_edge,
                          self._boundary_vertex, self.faces)

    def _point_at(self, triangle_ids, v, w):
        """Points at barycentric ``(v, w)`` of triangles: ``a + v ab + w ac`` (K, 3)."""
        d = np.take(self._data, triangle_ids, axis=1)
        return (d[0:3] + v * d[3:6] + w * d[6:9]).T

    def closest_points(self, points, hint=None):
        """Exact closest point on the surface for every point.

        Returns ``(closest (N, 3), distances (N,), triangle_ids (N,))``. ``hint`` (N,): a triangle
        per point likely to hold its closest point (e.g. ``SurfaceWalker``'s): evaluated first, its
        distance bounds the search from the start (fewer triangles evaluated); the answer is the
        same.
        """
        p = as_points(points)
        self._count_query(len(p))
        q = _Query(self, p)
        if hint is not None:
            hint = np.asarray(hint, dtype=np.int64)
            if hint.shape != (len(p),) or (len(hint) and (hint.min() < 0 or hint.max() >= len(self.faces))):
                raise ValueError(f"hint must be ({len(p)},) triangle indices in [0, {len(self.faces)})")
            q.consider(np.arange(len(p)), hint)
        hit = q.run_hinted()
        return hit.closest(self), np.sqrt(hit.d2), hit.tri

    def closest_points_and_normals(self, points):
        """``closest_points`` plus the smooth normal at each closest point (N, 3): the vertex
        normals interpolated with the closest point's barycentric coordinates."""
        hit = _Query(self, as_points(points)).run_hinted()
        return hit.closest(self), np.sqrt(hit.d2), hit.tri, self.normals_at(hit.tri, hit.v, hit.w)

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
        length = row_norms(n)
        ok = length > 1e-12
        n[ok] /= length[ok, None]
        n[~ok] = self.face_normals[triangle_ids[~ok]]
        return n

    def box_distances(self, points) -> np.ndarray:
        """Distance (N,) of each point to the surface's bounding box: a cheap lower bound of its
        distance to the surface."""
        p = as_points(points)
        gap = np.maximum(np.maximum(self.bounds[0] - p, p - self.bounds[1]), 0.0)
        return row_norms(gap)

    def tracker(self) -> "ClosestPointTracker":
        """A closest-point query that remembers candidates for a point set moving step by step."""
        return ClosestPointTracker(self)

    def walker(self) -> "SurfaceWalker":
        """Near-exact closest points for a point set moving step by step, by walking the mesh."""
        return SurfaceWalker(self)

    @property
    def vertex_rings(self) -> np.ndarray:
        """(V, D) int: the triangles around each vertex in ascending order, a row padded by repeating
        its first one (D = the largest valence; rows of vertices no triangle uses are 0). Built with
        the index (``index_kernel.topology``)."""
        return self._rings


class _Hits:
    """Best closest point found so far for each of ``n`` query points: squared distance, triangle
    and barycentric ``(v, w)`` (the point is ``closest``, computed once at the end)."""

    def __init__(self, n):
        self.d2 = np.full(n, np.inf)
        self.tri = np.zeros(n, dtype=np.int64)
        self.v = np.zeros(n)
        self.w = np.zeros(n)

    def closest(self, surface):
        return surface._point_at(self.tri, self.v, self.w)


class _Query:
    """One exact closest-point query of ``points``; the tracker seeds it with cached candidates.

    Candidates are flat (point row, proxy) pairs, so that a tree pass, a ball pass of ragged
    neighbour lists and the tracker's cache are all evaluated the same way: a filter on the
    pairs' lower bounds, one batched triangle evaluation, a per-point minimum. Each pair keeps
    its best lower bound (its exact triangle distance once evaluated) for the tracker.
    """

    def __init__(self, surface: Surface, points: np.ndarray, slack=None):
        self.s = surface
        self.p = points
        self.pt = np.ascontiguousarray(points.T)  # (3, N): what triangle evaluations gather from
        n = len(points)
        self.hits = _Hits(n)
        self.exact = np.zeros(n, dtype=bool)  # the point's answer is certified
        self.slack = np.zeros(n) if slack is None else slack  # (N,) extra ball reach (see run)
        # (rows (R,), reach (R,), entry rows (E,), proxy ids (E,), lower bounds (E,)): every proxy
        # nearer to point ``rows[i]`` than ``reach[i]`` is among its entries, each with a lower
        # bound of its triangle's distance
        self.passes = []

    def consider(self, rows, tri):
        """Evaluate the pairs (point ``rows[i]``, triangle ``tri[i]``) and keep each point's least
        (squared distance, triangle id) (``triangle_kernel.keep_nearest``; rows may repeat).
        Returns the pairs' squared distances."""
        s, h = self.s, self.hits
        return _keep_nearest(self.pt, np.asarray(rows, dtype=np.int64), np.asarray(tri, dtype=np.int64),
                             s._table, s._degenerate, h.d2, h.tri, h.v, h.w)

    def consider_near(self, rows, idx, lower, reach=None):
        """Evaluate the proxies ``idx`` of points ``rows`` (flat) whose triangle may beat the
        point's best so far (or ``reach`` (E,), an upper bound of it): its distance is at least
        ``lower``, which is raised to the exact distance where evaluated (in place)."""
        if reach is None:
            m = np.flatnonzero(lower * np.abs(lower) < self.hits.d2[rows])  # lower < best distance
        else:
            m = np.flatnonzero(lower <= reach)
        d2 = self.consider(rows[m], self.s._owner[idx[m]])
        lower[m] = np.sqrt(d2)

    def search(self, rows, k):
        """Tree pass over ``rows`` with the ``k`` nearest proxies within ``3 cover`` (farther
        ones cannot certify a point that has no proxy within that distance; such a point gets
        its nearest proxy and a ball pass next): the nearest one first, then every candidate
        that can still beat the best so far. Returns the distance (R,) within which the pass
        holds every proxy."""
        s = self.s
        limit = 3.0 * s.cover
        dist, idx = s._tree.query(self.p[rows], k=k, distance_upper_bound=limit, workers=_tree_workers(len(rows)))
        dist, idx = dist.reshape(len(rows), k), idx.reshape(len(rows), k)
        full = np.isfinite(dist[:, -1])
        kth = np.where(full, dist[:, -1], limit) if k < len(s._owner) else np.full(len(rows), np.inf)
        if not full.all():
            missing = ~np.isfinite(dist)
            idx[missing] = 0
            alone = np.flatnonzero(missing[:, 0])
            if len(alone):  # nothing within the limit: the nearest proxy, wherever it is
                dist[alone, 0], idx[alone, 0] = s._tree.query(self.p[rows[alone]], k=1)
                kth[alone] = np.maximum(kth[alone], dist[alone, 0])
        lower = dist - s._radius[idx]
        lower[:, 0] = np.sqrt(self.consider(rows, s._owner[idx[:, 0]]))
        entry_rows, idx, lower = np.repeat(rows, k), idx.ravel(), lower.ravel()
        rest = np.flatnonzero(np.arange(len(lower)) % k)  # the nearest ones are done
        part = lower[rest]
        self.consider_near(entry_rows[rest], idx[rest], part)
        lower[rest] = part
        if not full.all():  # the cache keeps the proxies found
            found = np.flatnonzero(np.isfinite(dist.ravel()))
            entry_rows, idx, lower = entry_rows[found], idx[found], lower[found]
        self.passes.append((rows, kth, entry_rows, idx, lower))
        return kth

    def certified(self, rows, bound, exact_count=None):
        """Mask of ``rows`` done: the best distance is no more than ``bound - cover`` (the least
        distance of any triangle without a proxy within ``bound``; these are marked exact), or,
        with ``exact_count``, that lower bound exceeds the ``exact_count``-th smallest best
        distance of all points."""
        lower = np.maximum(bound - self.s.cover, 0.0) ** 2
        done = self.hits.d2[rows] <= lower
        self.exact[rows[done]] = True
        if exact_count is not None and exact_count < len(self.p):
            cut = np.partition(self.hits.d2, exact_count - 1)[exact_count - 1]
            done |= lower > cut
        return done

    def run(self, rows=None, exact_count=None, searched=False, kth=None):
        """Exact answers for ``rows`` (all points by default): a first k-nearest pass, then, for the
        points it does not certify, one pass over every proxy within their best distance + cover
        (+ ``slack``, which keeps the pass certifying while the point moves by up to slack / 2).

        ``exact_count``: only the points that may be among the ``exact_count`` nearest of all need
        an exact answer; a point whose lower bound exceeds the current ``exact_count``-th smallest
        distance is left with its upper bound. ``searched``/``kth``: ``rows`` already had a pass
        whose k-th proxy distance is ``kth`` (the tracker's cache).
        """
        s = self.s
        rows = np.arange(len(self.p)) if rows is None else rows
        if not searched:
            kth = self.search(rows, s._k_start)
        open_ = ~self.certified(rows, kth, exact_count)
        if open_.any():
            rows, kth = rows[open_], kth[open_]
            reach = np.sqrt(self.hits.d2[rows]) + s.cover * (1.0 + 1e-9) + self.slack[rows]
            self.search_ball(rows, reach, examined=kth)
        return self.hits

    def run_hinted(self):
        """Exact answers for every point, from ``hits`` as the best so far (a hint, its triangle
        evaluated, or nothing: infinite): the candidate grid for the points inside it, the
        compiled proxy tree (``proxy_tree.ProxyTree``) for the others, one pass each, the bound
        shrinking as better triangles turn up."""
        s, h = self.s, self.hits
        left = self.run_grid()
        if len(left):
            s.proxy_tree.closest(self.pt, left, h.d2, h.tri, h.v, h.w, s._table, s._degenerate)
        self.exact[:] = True
        return h

    def run_grid(self):
        """Exact answers from the surface's candidate grid (if built) for the points inside it,
        the best so far as their upper bounds; returns the rows left (all without a grid)."""
        s, h = self.s, self.hits
        if s._grid is None:
            return np.arange(len(self.p))
        answered = s._grid.closest(self.pt, h.d2, h.tri, h.v, h.w, s._table, s._degenerate)
        self.exact |= answered
        return np.flatnonzero(~answered)

    def search_ball(self, rows, reach, examined):
        """Tree pass over ``rows`` with every proxy within ``reach`` (R,): the points are certified
        afterwards. Proxies nearer than ``examined`` were evaluated before and are skipped."""
        s = self.s
        lists = s._tree.query_ball_point(self.p[rows], r=reach, return_sorted=False, workers=_tree_workers(len(rows)))
        counts = np.fromiter(map(len, lists), dtype=np.int64, count=len(rows))
        idx = np.fromiter(itertools.chain.from_iterable(lists), dtype=np.int64, count=int(counts.sum()))
        entry_rows = np.repeat(rows, counts)
        diff = self.p[entry_rows] - s._proxies[idx]
        dist = np.sqrt(np.einsum("ij,ij->i", diff, diff))
        lower = dist - s._radius[idx]
        # the earlier pass held every proxy nearer than ``examined``; the margin keeps a proxy tied
        # with its last one (grid meshes: two triangles share a proxy point) despite rounding
        examined = examined - 1e-9 * (examined + s.cover)
        fresh = np.flatnonzero(dist >= np.repeat(examined, counts))
        part = lower[fresh]
        self.consider_near(entry_rows[fresh], idx[fresh], part)
        lower[fresh] = part
        self.exact[rows] = True
        self.passes.append((rows, reach, entry_rows, idx, lower))

    def last_passes(self, n):
        """The passes restricted to each point's last one (the one that certified it), in the
        layout of ``passes``: every examined point appears once."""
        if len(self.passes) == 1:
            return self.passes
        last = np.full(n, -1)
        for i, (rows, *_) in enumerate(self.passes):
            last[rows] = i
        out = []
        for i, (rows, kth, entry_rows, idx, dist) in enumerate(self.passes):
            mine, entries = last[rows] == i, last[entry_rows] == i
            if mine.any():
                out.append((rows[mine], kth[mine], entry_rows[entries], idx[entries], dist[entries]))
        return out


class ClosestPointTracker:
    """Exact closest points for a point set queried repeatedly as it moves (ICP iterations).

    Same answers as ``Surface.closest_points``. Between calls each point keeps the proxies of the
    tree pass that certified it, each with a lower bound of its triangle's distance, its anchor
    position, and its last answer; after a move by ``delta``, a cached proxy's triangle is at least
    ``bound - delta`` away and any other triangle at least ``kth - delta - cover``, so most points
    need no tree query, far ones included, and only candidates that can beat the last best
    triangle are evaluated. A point queried again at the very same position with a certified
    answer keeps it without any work (the exact distances of the last trimmed ICP pose). A call
    with a different number of points starts afresh.
    """

    def __init__(self, surface: Surface):
        self.surface = surface
        self._anchor = None

    def on_border(self) -> np.ndarray:
        """(N,) bool for the last call's answers: the closest point lies on the surface's open border
        (``Surface.on_border``)."""
        last = self._last
        return self.surface.on_border(last.tri, last.v, last.w)

    def closest_points(self, points, exact_count=None):
        """``(closest (N, 3), distances (N,), triangle_ids (N,))``, exact.

        With ``exact_count`` (trimmed ICP), only the ``exact_count`` smallest distances are
        guaranteed exact: the other points may get a farther surface point (an upper bound), and
        every one of them is truly farther than the ``exact_count``-th smallest distance.
        """
        if exact_count is not None and not 1 <= exact_count <= len(points):
            raise ValueError(f"exact_count must be in [1, {len(points)}], got {exact_count}")
        hit = self._run(as_points(points), exact_count)
        return hit.closest(self.surface), np.sqrt(hit.d2), hit.tri

    def _run(self, p, exact_count):
        s = self.surface
        n = len(p)
        if self._anchor is None or len(self._anchor) != n:
            q = _Query(s, p, np.full(n, _BALL_SLACK * s.cover))
            q.run(exact_count=exact_count)
            self._anchor = None
            self._remember(q, p)
            return q.hits
        moved = np.linalg.norm(p - self._anchor, axis=1)
        step = np.linalg.norm(p - self._last_points, axis=1)
        # a ball pass now reaches twice the last move further, for a next move as large
        q = _Query(s, p, np.minimum(2.0 * step, _BALL_SLACK * s.cover))
        last, h = self._last, q.hits
        same = np.flatnonzero(step == 0.0)
        h.d2[same], h.tri[same], h.v[same], h.w[same] = last.d2[same], last.tri[same], last.v[same], last.w[same]
        q.exact[same] = self._last_exact[same]
        reach = np.sqrt(last.d2) + step  # the last best triangle is no farther than this now
        active = ~q.exact
        if exact_count is not None and exact_count < n:
            # points that cannot be among the exact_count nearest keep an upper bound
            cut = np.partition(reach, exact_count - 1)[exact_count - 1]
            active &= np.maximum(self._floor - moved, 0.0) <= cut
            idle = np.flatnonzero(~active & (step > 0.0))
            q.consider(idle, last.tri[idle])  # the last best triangle: an upper bound
        entry_rows, idx, lower = self._entries
        mine = np.flatnonzero(active[entry_rows])
        r = entry_rows[mine]
        part = lower[mine] - moved[r]
        # every candidate that can beat the last best triangle (it is among them)
        q.consider_near(r, idx[mine], part, reach[r] + 1e-9 * (reach[r] + s.cover))
        lower[mine] = np.maximum(lower[mine], part - moved[r])  # a bound at the anchor again
        lost = np.flatnonzero(active & np.isinf(h.d2))  # (none: the last best is a candidate)
        q.consider(lost, last.tri[lost])
        rows = np.flatnonzero(active)
        bound = self._kth[rows] - moved[rows]
        open_ = np.flatnonzero(~q.certified(rows, bound, exact_count))
        if len(open_):
            # near the surface (moved further than the cache reaches): a new tree pass, which
            # certifies most; far off: the ball pass they need anyway
            near = h.d2[rows[open_]] <= s.cover**2
            q.run(rows[open_[near]], exact_count)
            far = open_[~near]
            q.run(rows[far], exact_count, searched=True, kth=bound[far])
        self._remember(q, p)
        return h

    def _remember(self, q, p):
        """Cache the certifying passes of the points that had one (replacing what they had), and
        this call's answers."""
        fresh = q.last_passes(len(p))
        if self._anchor is None:
            self._anchor, self._kth, self._floor = p.copy(), np.empty(len(p)), np.empty(len(p))
            kept = []
        else:
            refreshed = np.zeros(len(p), dtype=bool)
            for rows, *_ in fresh:
                refreshed[rows] = True
                self._anchor[rows] = p[rows]
            entry_rows, idx, lower = self._entries
            stay = np.flatnonzero(~refreshed[entry_rows])
            kept = [(entry_rows[stay], idx[stay], lower[stay])]
        for rows, kth, entry_rows, idx, lower in fresh:
            kept.append((entry_rows, idx, lower))
            self._kth[rows] = kth
            # a lower bound of the true distance at the anchor: the best found if certified,
            # else the bound of the triangles not examined
            self._floor[rows] = np.minimum(np.sqrt(q.hits.d2[rows]), np.maximum(kth - self.surface.cover, 0.0))
        self._entries = tuple(np.concatenate(parts) for parts in zip(*kept)) if len(kept) > 1 else kept[0]
        self._last, self._last_points, self._last_exact = q.hits, p.copy(), q.exact


class SurfaceWalker:
    """Closest points of a point set that moves a little at a time (ICP steps), by walking the mesh.

    Each point keeps the triangle of its last answer. A call evaluates that triangle at the new
    position; where the closest point on it lies on an edge, the triangle across that edge is
    tried, where it lies on a corner, every triangle around that vertex, and the walk goes on
    (at most ``rounds`` times) while a better triangle turns up. The first call starts from the
    triangles around a start vertex given for each point, or from the triangle of its nearest
    proxy (``Surface._nearest_triangles``). The answer is a surface point, so its distance
    bounds the exact one from above, and it is the exact one whenever the walk ends on the
    closest triangle: nearly always near the surface, where a step moves a point by less than a
    triangle. It is not certified (``Surface.closest_points`` is, and takes the walk's triangles
    as a hint). Cost: about one triangle per point and call, no tree query after the first call.
    A call with a different number of points starts afresh.
    """

    def __init__(self, surface: Surface):
        self.surface = surface
        self._tri = None

    def seed(self, triangle_ids):
        """Start the next call of as many points from these triangles, one per point (a previous
        answer for them, e.g. certified closest triangles at this pose: the walk then stays there)."""
        tri = np.array(triangle_ids, dtype=np.int64)
        if tri.ndim != 1 or (len(tri) and (tri.min() < 0 or tri.max() >= len(self.surface.faces))):
            raise ValueError(f"seed needs (N,) triangle indices in [0, {len(self.surface.faces)})")
        self._tri = tri

    def closest_points(self, points, rounds: int = 8, start=None):
        """``(closest (N, 3), distances (N,), triangle_ids (N,), v (N,), w (N,))`` with ``closest``
        at barycentric ``(v, w)`` of its triangle (see the class docstring). ``start`` (N,): at the
        first call, a vertex near each point (its nearest, or one the vertex walk found) instead of
        a tree query. One compiled call (``surface_walk.walk``) after the first call's start."""
        s, p = self.surface, as_points(points)
        n = len(p)
        fresh = self._tri is None or len(self._tri) != n
        if not fresh:  # each point from its last triangle
            cand, index = self._tri[:, None], np.arange(n)
        elif start is None:  # the triangle of each point's nearest proxy
            cand, index = s._nearest_triangles(p)[:, None], np.arange(n)
        else:  # the triangles around each point's start vertex
            cand, index = s.vertex_rings, np.ascontiguousarray(start, dtype=np.int64)
            if index.shape != (n,) or (n and (index.min() < 0 or index.max() >= len(cand))):
                raise ValueError(f"start must be ({n},) vertex indices in [0, {len(cand)})")
        cand = cand.view()
        cand.flags.writeable = False  # one type signature whatever the start (vertex_rings is read-only)
        d2, tri, v, w, closest, dist = _surface_walk(np.ascontiguousarray(p.T), cand, index, fresh, max(int(rounds), 1),
                                             s._table, s._degenerate, s.triangle_neighbours, s.vertex_rings,
                                             s.faces)
        self._tri = tri
        self._last = p, d2, tri, v, w
        return closest.T, dist, tri, v, w

    def exact(self):
        """Certified exact ``(closest (N, 3), distances (N,), triangle_ids (N,))`` of the last
        call's points: ``Surface.closest_points`` with the walk's triangles as the hint, whose
        evaluations the walk has already done."""
        p, d2, tri, v, w = self._last
        self.surface._count_query(len(p))
        q = _Query(self.surface, p)
        h = q.hits
        h.d2[:], h.tri[:], h.v[:], h.w[:] = d2, tri, v, w
        hit = q.run_hinted()
        return hit.closest(self.surface), np.sqrt(hit.d2), hit.tri
