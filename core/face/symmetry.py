"""The mirror-symmetry plane of a face by mirror registration (Wang et al. 2006, section 3.1, eq. 2).

Mirror the surface's points about a candidate plane, register the mirror image back onto the
surface with partial ICP (``core.registration.icp``), and the midpoints ``(p_i + p_i')/2`` of each point and its
registered mirror image lie on the true symmetry plane, whatever the candidate was: the registered
mirror is the reflection about the true plane. The plane is fitted to the midpoints by least
squares, then the mirror-and-register step is repeated about the fitted plane to refine it.

Candidates: given a point on the plane and an axis lying in it (a nose tip and the way the nose
points), the planes through that axis every 30 degrees; otherwise planes through the centroid
normal to each principal axis of the points and of their normals (a face's width axis is one of
them, roughly). Each candidate gets a short registration of a small sample, the two most symmetric
(smallest RMS of the best half of the mirror-to-surface distances) a longer one; the better of
these is refined with more points. The axis family matters for scans turned 45 degrees: half of the far cheek is hidden
and the principal axes of what is left are far from the face's.

The final plane of an alignment comes from ``symmetry_plane_fit`` instead: started in the basin
mirror registration found, it minimises a smooth, area-weighted loss of every vertex's mirror image
over the plane itself, so it does not depend on a point sample or on where an iteration stopped.

Symmetry residual: after refinement, the RMS distance from the registered mirror image to the
surface over the points that have a counterpart (within ``OVERLAP_MM``), and ``overlap``, the share
of points that have one. A face scan is symmetric to about 1 mm plus noise; a face with one side
missing has little overlap.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry.mesh import face_areas, validate_mesh, vertex_normals
from ..geometry.simplify import simplify
from ..geometry.surface import Surface
from ..registration.icp import partial_icp

OVERLAP_MM = 3.0  # a mirrored point this close to the surface has a counterpart
_CANDIDATE_POINTS = 200
_CELL_STEPS = 8  # sample_points' voxel sizes are powers of 2 ** (1 / _CELL_STEPS) mm
_COARSE_VERTICES = 800  # the candidate search's copy of the surface
_SCREEN_ITERATIONS = 2
_FINALISTS = 4
_CANDIDATE_ITERATIONS = 4
_REFINE_POINTS = 500
_REFINE_ITERATIONS = 15
_REFINE_ROUNDS = 1
_CANDIDATE_P_RATE = 0.7
_REFINE_P_RATE = 0.8  # at most; less when the mirror image overlaps less (see _refine_rate)
_AXIS_LEAN_DEG = 30.0
_SCORE_RATE = 0.5
_DUPLICATE_COS = np.cos(np.radians(10.0))
_ALTERNATIVES = 3  # planes ``symmetry_planes`` offers after the first
_ALTERNATIVE_ROUNDS = 2  # refinement rounds of the search's best plane at a low overlap or offered again
_LOW_OVERLAP = 0.6  # below this overlap the first plane gets _ALTERNATIVE_ROUNDS too
_DISTINCT_DEG = 2.0  # refined planes closer than this are one
_TILT_DEG = 12.0  # ``symmetry_plane_near``: the extra starts lean this far from the given plane ...
_TILTS = 6  # ... in this many directions evenly around it
_FIT_SCALE_MM = 1.0  # ``symmetry_plane_fit``: the Cauchy loss's scale (a pair this far off counts half)
_FIT_ITERATIONS = 12
_FIT_STEP_DEG = 0.01  # ... stops when a step turns the normal less than this and ...
_FIT_STEP_MM = 0.01  # ... moves the plane less than this


@dataclass(frozen=True)
class SymmetryPlane:
    """A symmetry plane: ``point`` (3,) on it, unit ``normal`` (3,) (sign arbitrary), ``residual``
    (RMS mm of the mirror-to-surface distances of the points with a counterpart), ``overlap`` (share
    of points with a counterpart), ``candidates`` (how many starting planes were tried), ``score``
    (``_symmetry_score`` of the mirror-to-surface distances: lower is more symmetric)."""

    point: np.ndarray
    normal: np.ndarray
    residual: float
    overlap: float
    candidates: int
    score: float = float("nan")

    def mirror(self, points) -> np.ndarray:
        """``points`` reflected about the plane."""
        return _mirror(np.asarray(points, dtype=np.float64), self.point, self.normal)


def sample_points(vertices: np.ndarray, faces: np.ndarray, count: int) -> np.ndarray:
    """About ``count`` vertices spread evenly over the surface: per voxel of a grid sized from the
    surface area, the vertex nearest the voxel's centre (ties by coordinates), in voxel order. The
    choice and the order depend on where the vertices are, not on their order in the mesh, so a
    shuffled copy of a mesh gets the same sample."""
    used = np.unique(faces)
    area = float(face_areas(vertices, faces).sum())
    if len(used) <= count or area <= 0:
        return used
    pts = vertices[used]
    cell = np.sqrt(area / count)
    for _ in range(8):
        # on a ladder of sizes: a slightly different region of one surface keeps the same voxels
        cell = 2.0 ** (np.round(_CELL_STEPS * np.log2(cell)) / _CELL_STEPS)
        keys = np.floor(pts / cell).astype(np.int64)
        off_centre = np.sum((pts - (keys + 0.5) * cell) ** 2, axis=1)
        order = np.lexsort((pts[:, 2], pts[:, 1], pts[:, 0], off_centre, keys[:, 2], keys[:, 1], keys[:, 0]))
        k = keys[order]
        first = order[np.r_[True, np.any(k[1:] != k[:-1], axis=1)]]
        if len(first) <= 1.3 * count:
            break
        cell *= np.sqrt(len(first) / count)
    return used[first]


def _mirror(points, point, normal):
    return points - 2.0 * np.outer((points - point) @ normal, normal)


def _perpendicular_basis(axis: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors perpendicular to the unit ``axis`` and to each other."""
    helper = np.eye(3)[int(np.argmin(np.abs(axis)))]
    e1 = np.cross(axis, helper)
    e1 /= np.linalg.norm(e1)
    return e1, np.cross(axis, e1)


def _candidate_normals(points: np.ndarray, normals: np.ndarray) -> list[np.ndarray]:
    centred = points - points.mean(axis=0)
    axes = [np.linalg.eigh(centred.T @ centred)[1][:, k] for k in range(3)]
    axes += [np.linalg.eigh(normals.T @ normals)[1][:, k] for k in range(3)]
    out: list[np.ndarray] = []
    for a in axes:
        if all(abs(a @ b) < _DUPLICATE_COS for b in out):
            out.append(a)
    return out


def _register_mirror(points, surface, point, normal, p_rate, iterations):
    """Mirror ``points`` about the plane and register them onto ``surface``: (result, mirrored).
    The mirror image of a face turned away reaches past the region's border on the hidden side; those
    pairs steer as before (``border_pairs_steer``): the p-rate trims them, and on turned faces letting
    them go moved the plane by degrees."""
    mirrored = _mirror(points, point, normal)
    result = partial_icp(mirrored, surface, p_rate, max_iterations=iterations, score_rate=_SCORE_RATE,
                         border_pairs_steer=True)
    return result, mirrored


def _fit_plane(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    centre = points.mean(axis=0)
    _, _, vt = np.linalg.svd(points - centre, full_matrices=False)
    return centre, vt[2]


def _axis_family(axis) -> list[np.ndarray]:
    """Unit normals perpendicular to ``axis`` every 30 degrees (planes containing the axis), and
    each also leaning +-``_AXIS_LEAN_DEG`` toward the axis (for an axis that is itself that far off
    the plane: the way a nose points is only known roughly)."""
    a = np.asarray(axis, dtype=np.float64)
    a = a / np.linalg.norm(a)
    e1, e2 = _perpendicular_basis(a)
    out = []
    for lean in np.radians([0.0, _AXIS_LEAN_DEG, -_AXIS_LEAN_DEG]):
        for t in np.radians(np.arange(0.0, 180.0, 30.0)):
            out.append(np.cos(lean) * (np.cos(t) * e1 + np.sin(t) * e2) + np.sin(lean) * a)
    return out


def symmetry_plane(
    vertices,
    faces,
    surface: Surface | None = None,
    initial=None,
    rounds: int = _REFINE_ROUNDS,
    through=None,
) -> SymmetryPlane:
    """The mirror-symmetry plane of a surface, see the module docstring.

    ``surface``: a ``Surface`` of the same mesh, to reuse its index. ``initial``: ``(point, normal)``
    of a plane already close to the answer; it skips the candidate search. ``through``:
    ``(point, axis)`` known to lie in the plane (see the module docstring). ``rounds``: how often
    the plane is re-fitted to the midpoints.
    """
    v, f = validate_mesh(vertices, faces, "surface")
    surface = Surface(v, f) if surface is None else surface
    if initial is None:
        hypotheses, n_candidates = _search(v, f, through)
        point, normal = hypotheses[0]
    else:
        point, normal = (np.asarray(x, dtype=np.float64) for x in initial)
        normal = normal / np.linalg.norm(normal)
        n_candidates = 0
    return _refine(v, f, surface, point, normal, rounds, n_candidates)


def symmetry_plane_fit(vertices, faces, surface: Surface | None = None, initial=None) -> SymmetryPlane:
    """The plane nearest ``initial`` = ``(point, normal)`` whose mirror image of every vertex lies
    closest to the surface: the minimum over the plane (normal and offset) of the area-weighted sum
    of a Cauchy loss (scale ``_FIT_SCALE_MM``) of the mirrored vertices' distances to the surface,
    by iteratively reweighted Gauss-Newton on their point-to-plane residuals (closest points walked on
    from the last step's, ``SurfaceWalker``: a certified query per step cost ten times as much, and a
    pair the walk leaves a little off is far off and weighs little).

    Mirror registration (``symmetry_plane``) moves the mirror image freely and fits a plane to the
    midpoints; on a face turned far away its answer depends on which points were sampled and where
    the registration stopped (up to 1-2 degrees on one region). Here every vertex takes part, with
    its share of the area, the loss is smooth (points without a counterpart fade out instead of
    being trimmed) and the iteration runs to convergence, so the plane is a continuous function of
    the vertices and the same from any start in its basin. ``residual``, ``overlap`` and ``score``
    are measured as ``symmetry_plane``'s, on its point sample: the face checks' thresholds hold
    for them (the area-weighted share of a turned face's region that has a counterpart is a few
    points lower, the long triangles a range scan spans over a depth step weighing in)."""
    v, f = validate_mesh(vertices, faces, "surface")
    surface = Surface(v, f) if surface is None else surface
    point, normal = (np.asarray(x, dtype=np.float64) for x in initial)
    normal = normal / np.linalg.norm(normal)
    used = np.unique(f)
    pts = v[used]
    weights = np.bincount(f.ravel(), np.repeat(face_areas(v, f) / 3.0, 3), minlength=len(v))[used]
    weights = weights / weights.mean()
    offset = float(point @ normal)
    walker = surface.walker()
    for _ in range(_FIT_ITERATIONS):
        e1, e2 = _perpendicular_basis(normal)
        side = pts @ normal - offset
        mirrored = pts - 2.0 * side[:, None] * normal
        closest, d, tri, _, _ = walker.closest_points(mirrored)
        m = np.take(surface.face_normals, tri, axis=0)
        r = np.einsum("ij,ij->i", mirrored - closest, m)
        # d mirrored / d(normal += a e) = -2 (side e + (p.e) normal); d mirrored / d offset = 2 normal
        jac = np.stack([-2.0 * (side * (m @ e) + (pts @ e) * (m @ normal)) for e in (e1, e2)]
                       + [2.0 * (m @ normal)], axis=1)
        w = weights / (1.0 + (d / _FIT_SCALE_MM) ** 2)
        lhs = jac.T @ (jac * w[:, None])
        step = np.linalg.solve(lhs + 1e-12 * np.trace(lhs) * np.eye(3), -jac.T @ (w * r))
        turned = normal + step[0] * e1 + step[1] * e2
        length = np.linalg.norm(turned)
        normal, offset = turned / length, (offset + step[2]) / length
        if np.degrees(np.hypot(step[0], step[1])) < _FIT_STEP_DEG and abs(step[2]) < _FIT_STEP_MM:
            break
    centre = pts.mean(axis=0)
    point = centre - (centre @ normal - offset) * normal  # the point of the plane nearest the vertices' centre
    return _measured(surface, v[sample_points(v, f, _REFINE_POINTS)], point, normal, 0)


def _measured(surface, pts, point, normal, n_candidates) -> SymmetryPlane:
    """The plane with its measures on the points ``pts`` (see ``SymmetryPlane``)."""
    _, d, _ = surface.closest_points(_mirror(pts, point, normal))
    good = d <= OVERLAP_MM
    residual = float(np.sqrt(np.mean(d[good] ** 2))) if good.any() else float("inf")
    return SymmetryPlane(
        point=point, normal=normal, residual=residual, overlap=float(good.mean()), candidates=n_candidates,
        score=_symmetry_score(d),
    )


def symmetry_plane_near(vertices, faces, surface: Surface | None = None, initial=None, rounds: int = _REFINE_ROUNDS,
                        tilt_deg: float = _TILT_DEG, tilts: int = _TILTS,
                        tilt_rounds: int = _ALTERNATIVE_ROUNDS, screen_vertices: int | None = None) -> SymmetryPlane:
    """The most symmetric (lowest ``score``) of the plane refined from ``initial`` = ``(point,
    normal)`` and of ``tilts`` planes through ``point`` leaning ``tilt_deg`` from it all around,
    refined for ``tilt_rounds`` rounds (at least ``rounds``). On a face turned far away (much of one cheek
    hidden) refinement can stop in a basin 10-15 degrees off the symmetry plane whose mirror
    image overlaps as much as the right one's but fits it roughly; a start leaning toward the
    right plane falls into its basin, and the scores (same sample of the same surface) tell them
    apart.

    ``screen_vertices``: compare the starts on a copy simplified to about this many vertices
    (``core.geometry.simplify``), then refine only the winner on the full surface: the full surface's
    closest-point queries dominate the time, and the basins are as far apart on the copy.
    """
    v, f = validate_mesh(vertices, faces, "surface")
    surface = Surface(v, f) if surface is None else surface
    point, normal = (np.asarray(x, dtype=np.float64) for x in initial)
    normal = normal / np.linalg.norm(normal)
    if screen_vertices is not None and screen_vertices < len(v):
        coarse = simplify(v, f, screen_vertices)
        winner = symmetry_plane_near(coarse.vertices, coarse.faces, None, (point, normal), rounds, tilt_deg, tilts,
                                     tilt_rounds)
        return _refine(v, f, surface, winner.point, winner.normal, rounds, 0)
    best = _refine(v, f, surface, point, normal, rounds, 0)
    e1, e2 = _perpendicular_basis(normal)
    lean = np.radians(tilt_deg)
    for t in np.arange(tilts) * (2.0 * np.pi / max(tilts, 1)):
        tilted = np.cos(lean) * normal + np.sin(lean) * (np.cos(t) * e1 + np.sin(t) * e2)
        plane = _refine(v, f, surface, point, tilted, max(rounds, tilt_rounds), 0)
        if plane.score < best.score:
            best = plane
    return best


def symmetry_planes(vertices, faces, surface: Surface | None = None, rounds: int = _REFINE_ROUNDS, through=None,
                    alternatives: int = _ALTERNATIVES):
    """Planes that may be the symmetry plane, likeliest first (a generator).

    The first is ``symmetry_plane(vertices, faces, surface, rounds=rounds, through=through)``,
    refined for ``_ALTERNATIVE_ROUNDS`` rounds instead when its mirror image overlaps the surface on
    less than ``_LOW_OVERLAP`` of the points: on a face turned far away the search's plane can be
    several degrees off, one round can stop in a basin a few degrees off that a second leaves, and a
    profile cut beside the nose ridge can still look like a nose. Then, once the caller asks for
    a second, the search's best finalist refined for ``_ALTERNATIVE_ROUNDS`` rounds (unless the
    first already was) and its next ``alternatives`` finalists, refined for at least one round,
    ranked by ``score``, without the ones that ended within ``_DISTINCT_DEG`` of a plane given
    before (finalists a few degrees apart can lie in different basins, so they are told apart after
    refining). When much of one half of a face is hidden the coarse search's scores are close, and
    the right plane can be a finalist that is not the best one; refined on the full surface, its
    mirror image fits far better than a wrong one's (a wrong plane of a partly cylindrical head
    still overlaps half of it, but only roughly).
    """
    v, f = validate_mesh(vertices, faces, "surface")
    surface = Surface(v, f) if surface is None else surface
    hypotheses, n_candidates = _search(v, f, through)
    first = _refine(v, f, surface, *hypotheses[0], rounds, n_candidates)
    refined = rounds >= _ALTERNATIVE_ROUNDS
    if first.overlap < _LOW_OVERLAP and not refined:
        first, refined = _refine(v, f, surface, *hypotheses[0], _ALTERNATIVE_ROUNDS, n_candidates), True
    yield first
    others = [] if refined else [_refine(v, f, surface, *hypotheses[0], _ALTERNATIVE_ROUNDS, n_candidates)]
    others += [_refine(v, f, surface, point, normal, max(rounds, 1), n_candidates)
               for point, normal in hypotheses[1 : 1 + alternatives]]
    seen = [first.normal]
    for plane in sorted(others, key=lambda plane: plane.score):
        if all(plane_angle_deg(plane.normal, n) >= _DISTINCT_DEG for n in seen):
            seen.append(plane.normal)
            yield plane


def _search(v, f, through):
    """Coarse candidate search: ``([(point, normal), ...] best first, number of candidates)``."""
    # the search runs on a coarse copy: its mirror images start far off the surface, where
    # closest-point queries on the full mesh are slow, and it only needs to find the basin
    coarse = simplify(v, f, _COARSE_VERTICES)
    cv, cf = coarse.vertices, coarse.faces
    search = Surface(cv, cf)
    idx = sample_points(cv, cf, _CANDIDATE_POINTS)
    pts = cv[idx]
    if through is None:
        centre = pts.mean(axis=0)
        cands = _candidate_normals(pts, vertex_normals(cv, cf)[idx])
    else:
        centre = np.asarray(through[0], dtype=np.float64)
        cands = _axis_family(through[1])
    # successive halving: a few steps for every candidate, more for the best few
    trials = []
    for n in cands:
        result, mirrored = _register_mirror(pts, search, centre, n, _CANDIDATE_P_RATE, _SCREEN_ITERATIONS)
        trials.append((_symmetry_score(result.distances), n, result, mirrored))
    trials.sort(key=lambda trial: trial[0])
    finals = []
    for _, n, first, mirrored in trials[:_FINALISTS]:
        result = partial_icp(
            mirrored, search, _CANDIDATE_P_RATE, max_iterations=_CANDIDATE_ITERATIONS,
            score_rate=_SCORE_RATE, initial=(first.rotation, first.translation), border_pairs_steer=True,
        )
        finals.append((_symmetry_score(result.distances), n, result, mirrored))
    finals.sort(key=lambda trial: trial[0])
    return [_midplane(pts, result, mirrored, n) for _, n, result, mirrored in finals], len(cands)


def _refine(v, f, surface, point, normal, rounds, n_candidates) -> SymmetryPlane:
    """``rounds`` of mirror registration on the full surface from a plane, and its measures."""
    pts = v[sample_points(v, f, _REFINE_POINTS)]
    for _ in range(rounds):
        _, d, _ = surface.closest_points(_mirror(pts, point, normal))
        rate = _refine_rate(d)
        result, mirrored = _register_mirror(pts, surface, point, normal, rate, _REFINE_ITERATIONS)
        point, normal = _midplane(pts, result, mirrored, normal)
    return _measured(surface, pts, point, normal, n_candidates)


def _symmetry_score(distances: np.ndarray, lam: float = 2.0) -> float:
    """How well a mirror image fits, allowing for partial overlap: the smallest
    ``sqrt(e(xi) / xi^(1 + lam))`` over kept shares xi in [0.3, 1], with e(xi) the mean squared
    distance of the best xi of the points (the trimmed-ICP criterion of Chetverikov et al. 2005).
    A fixed share would favour a wrong plane whenever occlusion leaves the right one less overlap."""
    d2 = np.sort(np.square(distances))
    n = len(d2)
    k = np.arange(1, n + 1)
    first = max(1, int(np.ceil(0.3 * n)))
    mse = np.cumsum(d2)[first - 1 :] / k[first - 1 :]
    return float(np.sqrt(np.min(mse / (k[first - 1 :] / n) ** (1.0 + lam))))


def _refine_rate(distances: np.ndarray) -> float:
    """p-rate for refining a plane: 90% of the share of mirrored points that have a counterpart
    now, within [0.4, ``_REFINE_P_RATE``]. A face turned 45 degrees hides part of one cheek; pairs
    landing in that shadow must not pull the mirror image off."""
    return float(np.clip(0.9 * np.mean(distances <= OVERLAP_MM), 0.4, _REFINE_P_RATE))


def _midplane(pts, result, mirrored, previous_normal):
    """The plane fitted to the midpoints of the points and their registered mirror images (eq. 2),
    over the pairs that ended within ``OVERLAP_MM`` (the kept pairs when too few did)."""
    moved = result.transform(mirrored)
    good = result.distances <= OVERLAP_MM
    use = good if good.sum() >= 10 else result.kept
    point, normal = _fit_plane(0.5 * (pts[use] + moved[use]))
    return point, (-normal if normal @ previous_normal < 0 else normal)


def plane_angle_deg(normal_a, normal_b) -> float:
    """Angle (degrees, 0-90) between two plane normals, ignoring their signs."""
    a = np.asarray(normal_a, dtype=np.float64)
    b = np.asarray(normal_b, dtype=np.float64)
    c = abs(a @ b) / (np.linalg.norm(a) * np.linalg.norm(b))
    return float(np.degrees(np.arccos(np.clip(c, 0.0, 1.0))))

