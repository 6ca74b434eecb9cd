"""Partial ICP: rigid matching of a probe point set onto a surface, using the best pairs only.

Each iteration pairs every probe point with its closest point on the surface
(``core.geometry.surface``), sorts the pair distances, keeps the best ``p_rate`` fraction, and computes
both the transform step and the registration error E from the kept pairs only (Wang et al.,
"Exploring facial expression effects in 3D face recognition using partial ICP", sec. 2): with
``p_rate < 1`` the regions an expression deformed drop out of the match, so E stays small for two
scans of one person.

E is reported as an RMS in millimetres, ``sqrt(mean(d_kept^2))``: the square root of the paper's
eq. (1), so rankings by it are the paper's.

Steps: ``"point_to_plane"`` (default), a Gauss-Newton step on the distance to the surface, each
pair's residual measured on the Phong tessellation (Boubekeur & Alexa 2008) of its closest point's
triangle, along the interpolated vertex normal (``_phong_step_pairs``: a scan's triangles are
chords of the face, and exact point-to-chord residuals shift the fixed point by their systematic
offsets), the pairs that steer ranked by that residual; pairs beyond the border or far off keep the
exact residual along ``(q - c) / |q - c|``, and so do all pairs unless more than half are kept
(``_PHONG_KEPT``; so at p <= 0.5, recognition's default included: the kept pairs are the nearest
ones, the chords' offsets would rank them more than the noise does, and the pose stays E's
minimum, the paper's score). ``"point_to_point"``, the paper's closed-form least-squares step
(Kabsch) onto the closest points.

Automatic overlap (``p_rate="auto"``): each iteration keeps the fraction ``xi`` that minimises
``e(xi) / xi^(1 + lambda)`` with ``e`` the trimmed mean squared distance and ``lambda = 2``
(Chetverikov et al., "Robust Euclidean alignment of 3D point sets: the trimmed iterative closest
point algorithm", 2005), with ``xi`` bounded to ``overlap_range`` (default [0.4, 1]). The
criterion is scale-free: on residuals that are pure noise along the normal (half-normal) it keeps
about 85 %, so it trims a noise tail on top of the true non-overlap. Its choice is exact from the
smallest distances alone.

No overlap: ICP is a local method. A match whose kept pairs end with an RMS above ``max_rms``
(default 5 % of the surface's bounding-box diagonal, about 12 mm on a face), and whose nearest
half of the points does too (``_far``: far outliers kept at p = 1 raise E, not that), is reported with
``overlap=False``, ``converged=False`` and ``status="no_overlap"`` (its numbers are still filled
in). A probe whose every point starts farther from the surface's bounding box than that
diagonal is not iterated at all: it comes back the same way, with the box distances (lower
bounds of the true ones, so rms and score are large and finite, safe to rank) as ``distances``,
NaN ``closest`` and ``triangle_ids`` of -1.

Pairs that steer (``_steering``): E, the kept pairs and every reported distance are exact
point-to-surface, but a step is computed from the kept pairs less two kinds (Turk & Levoy 1994;
Rusinkiewicz & Levoy 2001): pairs whose closest point lies on the reference's open border with
the residual running along the surface (a probe point beyond the border, whose pull drags the
pose sideways: probe and gallery scans never cover the same region), and pairs farther than 2.5
robust standard deviations of the others. While the probe is still far off (median kept distance
above 3 triangle sizes) every pair off the border steers, as in classic ICP, but for the outliers
of Hampel's X84 rule (stray points kept at p = 1 would turn the first steps). With
``steer="inliers"`` (rigid scans; the default with ``"auto"``, see ``default_steer``) the near steps
take every pair within that band, kept or not: a trimming below the overlap (``"auto"`` cuts the
noise's tail) then chooses E's pairs but not the pose, which is the more accurate fit to all the
inliers (least trimmed squares' reweighting step). A fixed p-rate steers with the kept pairs.

Cost (profiled on a recognition comparison, 2k probe points onto a 2k-vertex gallery face: before,
~60 % of the time went to certified exact closest-point queries, ~7 per match, and ~25 % to the
coarse steps' tree queries). The first steps pair each point of a fixed subsample
(``coarse_points``, the whole of a probe of up to twice that size) with its nearest reference
vertex (a tree query at the first step, then a walk to nearer neighbouring vertices) and take
point-to-plane steps on the vertex normals, until a step moves the probe by less than a fiftieth of
a triangle or stops lowering E. The steps after them pair all points with closest points found by
walking the mesh (``SurfaceWalker``: about one triangle evaluation per point and step; exact
nearly always, an upper bound otherwise); they, the stopping tests and the trimming use those
distances. The final pose gets one certified exact query (seeded with the walk's triangles), and
E, the kept pairs and every reported distance come from it: all exact. Where two successive steps
point the same way and shrink (a slide along the flat valley of the trimmed error), the pose is
extrapolated along them (``_Accelerator``, Besl & McKay 1992) and the jump undone if E rises. A
match whose E (and nearest half, ``_far``) is above ``max_rms`` and whose E falls by less than
5 % in a step stops there as ``no_overlap``. A step's per-pair work (the vertex walk and the
brute-force lookup of its few stragglers, the residuals on vertex normals, the border tests, the steering pairs, the point-to-plane
normal equations and their solution, the re-trims' tangent planes) runs in compiled kernels
(``plane_kernel``, ``geometry.vertex_walk``, ``geometry.border_kernel``): at 1-2k points each of the
~20 numpy calls a step made cost about as much as its arithmetic, and the coarse stage was mostly
that. The answers are the numpy code's bit for bit except the normal equations' sums (accumulated
pair by pair, not in BLAS's order: E moves at about 1e-15).

Steps after the coarse start (``_plane_steps``): a point-to-plane step solves the kept pairs it was
given, but moving the probe changes which pairs the trimming keeps, so plain trimmed ICP crawls to
its fixed point a kept set at a time (at ~1e-3 of E per step on a face, the pose moving 0.1-0.2 E a
step in a steady direction). In a warm-started run (below), where that crawl from a neighbour's
converged pose is the whole cost, each step is therefore followed by up to ``_PLANE_ROUNDS`` re-trims on
the pairs' tangent planes (the distance of each moved point to the plane through its closest point
across its residual: exact to first order, no closest-point query), each with a further step on the
pairs kept there, while that changes the kept set (a cold run's coarse start has already rolled most of
the kept set: there they cost a recognition comparison 7 % more CPU at a fixed p-rate). The stop: E changed by at most ``tolerance`` over the
last step, or came back to within it of E two steps before while the probe turned back (a pose
cycling between two kept sets, which otherwise runs to ``max_iterations``).

Warm start (``initial`` = a previous ``IcpResult`` of the same points on the same surface, as the
p-rate sweep of ``core.recognition`` chains them): the pose is that result's, a converged neighbour,
so the coarse start is skipped, and the first closest points are that result's certified ones (the
walk starts on its triangles and ends there: the same distances, at one triangle per point).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..geometry import rigid
from ..geometry.mesh import as_points
from ..geometry.surface import Surface
from .plane_kernel import normal_equations as _normal_equations, plane_distances as _plane_distances
from .plane_kernel import plane_motion as _plane_motion, steering as _steering_pairs, surface_pairs as _surface_pairs
from .plane_kernel import phong_pairs as _phong_pairs, tangent_planes as _tangent_planes, vertex_pairs as _vertex_pairs
from .point_order import order_free
from .trim import DEFAULT_P_RATE, check_p_rate, kept_count, rms as _rms, trimmed_rms
from .trim_kernel import auto_count as _auto_count

STEPS = ("point_to_plane", "point_to_point")
STATUSES = ("converged", "max_iterations", "no_overlap")
STEER = ("kept", "inliers")
_COARSE_KEPT = 50  # the coarse subsample keeps at least this many pairs
_APPROXIMATE_GAIN = 1e-4  # coarse steps stop when E drops by less than this fraction
_COARSE_TRIM = 0.9  # the coarse subsample keeps this x a fixed p-rate (see _coarse_rate)
_COARSE_STOP = 0.02  # coarse steps stop below this x the surface's cover (about 0.03 mm on a scan)
_REJECT_SIGMAS = 2.5  # pairs beyond this many robust sigmas do not steer (see _steering)
_NO_OVERLAP_GAIN = 0.05  # above max_rms, a step must lower E by this fraction or the match stops
_SIDEWAYS_COS = 0.3  # a border pair steers unless its residual is within 17.5 deg of the surface
_REJECT_FLOOR = 0.25  # x cover: nearer pairs always steer (see _steering)
_NEAR = 3.0  # far pairs steer while the kept pairs' median distance exceeds this x cover (see _steering)
_X84 = 5.2  # ... but for those beyond this many median absolute deviations above it (Hampel's X84 rule)
_ALIGNED_COS = 0.95  # two steps this aligned (18 deg) may be extrapolated (_Accelerator)
_MAX_RATIO = 0.95  # ... when the second is shorter than this x the first
_MAX_JUMP = 4.0  # an extrapolation moves at most this x the last step
_PLANE_ROUNDS = 4  # re-trims on the tangent planes after a step (see _plane_steps)
_TURNED_COS = -0.9  # a step this opposed to the one before turns the probe back (a cycle, see _cycle)
_CYCLE_SHARE = float(np.sqrt((1.0 + _TURNED_COS) / 2.0))  # 3- and 4-step cycles (see _cycle)
_PHONG_KEPT = 0.5  # point-to-plane steps measure on Phong patches while more than this fraction is kept
_PHONG_ALPHA = 0.75  # Phong tessellation's shape factor (Boubekeur & Alexa's default; see _phong_step_pairs)


@dataclass(frozen=True)
class IcpResult:
    """Outcome of ``partial_icp``. ``rotation``/``translation`` map the probe onto the surface
    (``x' = x @ R.T + t``); the per-point arrays describe the final pose."""

    rotation: np.ndarray  # (3, 3)
    translation: np.ndarray  # (3,)
    rms: float  # E: RMS distance of the kept pairs at the final pose, surface units (mm)
    distances: np.ndarray  # (N,) point-to-surface distance of every probe point at the final pose
    kept: np.ndarray  # (N,) bool, the pairs E and the last step used
    iterations: int  # transform steps taken, coarse ones included
    coarse_iterations: int  # of which on the coarse subsample (see ``coarse_points``)
    converged: bool  # a stopping tolerance was met and the probe overlaps the surface
    score: float  # dissimilarity: RMS of the best ``score_rate`` fraction (= rms by default)
    p_rate_used: float  # kept fraction at the final pose (the chosen one with "auto")
    overlap: bool  # False: the probe does not overlap the surface (see module docstring)
    status: str  # "converged", "max_iterations" or "no_overlap"
    history: np.ndarray  # E of the whole probe at each pose it was evaluated at, after the coarse start
    closest: np.ndarray  # (N, 3) closest surface point of every transformed probe point
    triangle_ids: np.ndarray  # (N,) surface triangle holding each closest point

    @property
    def matrix(self) -> np.ndarray:
        """The transform as a 4x4 matrix (column-vector convention, like Blender's)."""
        return rigid.to_matrix4(self.rotation, self.translation)

    def transform(self, points) -> np.ndarray:
        """``points`` moved by the found transform."""
        return rigid.apply(as_points(points), self.rotation, self.translation)


def default_steer(p_rate) -> str:
    """The pairs that steer when the caller does not say (``partial_icp``'s ``steer=None``):
    ``"inliers"`` with the automatic overlap, ``"kept"`` with a fixed p-rate. A fixed p-rate is the
    paper's partial ICP, chosen for faces that may differ in expression: the pose is E's minimum.
    The automatic overlap estimates an unknown overlap of rigid scans, and its criterion also cuts
    the noise's tail (about 15 % of pure noise): the kept pairs alone give the less accurate pose.
    Recognition (``core.recognition``) steers with the kept pairs at every p-rate unless told."""
    return "inliers" if p_rate == "auto" else "kept"


@order_free("distances", "kept", "closest", "triangle_ids")  # the same answer for any order of the points
def partial_icp(
    points,
    surface: Surface,
    p_rate: float | str = DEFAULT_P_RATE,
    *,
    step: str = "point_to_plane",
    max_iterations: int = 50,
    initial=None,
    score_rate: float | None = None,
    score_pairs: int | None = None,
    tolerance: float = 1e-3,
    step_tolerance: float = 1e-7,
    overlap_range: tuple[float, float] = (0.4, 1.0),
    overlap_lambda: float = 2.0,
    max_rms: float | None = None,
    coarse_points: int | None = 1000,
    border_pairs_steer: bool = False,
    steer: str | None = None,
) -> IcpResult:
    """Match ``points`` (N, 3) onto ``surface`` by partial ICP; see the module docstring.

    ``p_rate``: kept fraction of pairs in (0, 1], or ``"auto"``. ``initial``: starting transform,
    ``(R, t)`` or a 4x4 matrix, or the ``IcpResult`` of these points (in this order) on this surface
    for a warm start (module docstring: no coarse start, its closest points first). ``score_rate`` /
    ``score_pairs``: compute the returned ``score`` from the best fraction / number of final pairs
    (the paper's scoring variants, down to the single best pair) while ICP itself runs on ``p_rate``.
    Stops after ``max_iterations`` steps, when E changes by at most ``tolerance`` (relative) in a
    step or comes back to within it of its value two poses before as the probe turns back (a
    cycle), or when a step moves no probe point by more than ``step_tolerance`` x the surface's
    diagonal.

    ``coarse_points``: the first steps run on a fixed random subsample of that size (all points of
    a probe of at most twice as many; larger for small p-rates, so that at least 50 pairs are kept;
    a p-rate below 1 trimmed 10 % further on a subsample), paired with nearest vertices (see the
    module docstring); the rest of the iterations use all points and closest points found by
    walking the mesh, E and every reported array all points and exact closest points. ``None``
    disables them.

    ``border_pairs_steer``: True lets the pairs beyond the reference's border steer too (the far
    pairs are still rejected), as before border-aware pairs; E and the kept pairs are the same.

    ``steer``: which pairs the steps solve once the probe is near. ``"kept"`` (the paper's partial
    ICP): the kept pairs (less the border and far ones, ``_steering``), so the pose is E's minimum.
    ``"inliers"``: every pair off the border within ``_REJECT_SIGMAS`` robust sigmas of the kept
    ones, kept or not (the reweighting step of least trimmed squares, Rousseeuw & Leroy 1987): for
    rigid scans, where the trimming (``"auto"``, or p below the overlap) cuts the noise's tail too
    and a pose fitted to the trimmed pairs alone is less accurate; E, the kept pairs and the
    distances are the p-rate's, at that pose. Not for faces that differ in expression: the
    pairs a deformation moved by a little steer too. ``None`` (default): ``default_steer(p_rate)``.
    """
    p = as_points(points, "probe points", min_count=3)
    if not isinstance(surface, Surface):
        raise TypeError(f"surface must be a core.geometry.surface.Surface, got {type(surface).__name__}")
    n = len(p)
    p_rate = check_p_rate(p_rate)
    select = _selector(p_rate, n, overlap_range, overlap_lambda, 1e-9 * surface.diagonal)
    if step not in STEPS:
        raise ValueError(f"step must be one of {STEPS}, got {step!r}")
    if isinstance(max_iterations, bool) or not isinstance(max_iterations, (int, np.integer)) or max_iterations < 0:
        raise ValueError(f"max_iterations must be a non-negative integer, got {max_iterations!r}")
    score_count = _score_count(score_rate, score_pairs, n)
    if not isinstance(border_pairs_steer, (bool, np.bool_)):
        raise ValueError(f"border_pairs_steer must be True or False, got {border_pairs_steer!r}")
    sideways = 0.0 if border_pairs_steer else _SIDEWAYS_COS  # 0: no border pair counts as beyond
    if steer is None:
        steer = default_steer(p_rate)
    if steer not in STEER:
        raise ValueError(f"steer must be one of {STEER}, got {steer!r}")
    pool = np.arange(n) if steer == "inliers" else None  # the pairs that may steer besides the kept ones
    warm = _warm_triangles(initial, n, surface)
    if isinstance(initial, IcpResult):
        initial = (initial.rotation, initial.translation)
    rotation, translation = _initial_transform(initial)
    limit = 0.05 * surface.diagonal if max_rms is None else float(max_rms)
    step_limit = step_tolerance * surface.diagonal
    centre = p.mean(axis=0)
    radius = float(np.linalg.norm(p - centre, axis=1).max())

    gap = surface.box_distances(rigid.apply(p, rotation, translation))
    if gap.min() > surface.diagonal:  # out of reach: see the module docstring
        kept = select(gap)
        nowhere = np.full((n, 3), np.nan), np.full(n, -1, dtype=np.int64)
        return _result(rotation, translation, gap, kept, score_count, 0, 0, "no_overlap", [_rms(gap[kept])], *nowhere)

    def step_from(q, closest, dist, normals, pairs):
        if step == "point_to_plane":
            return _point_to_plane_step(q, closest, dist, normals, pairs)
        return rigid.kabsch(np.take(q, pairs, axis=0), np.take(closest, pairs, axis=0))  # (3x faster than q[pairs])

    # coarse start: steps on a subsample (all of a small probe) paired with nearest vertices,
    # point-to-plane on their normals, until the pose moves less than the exact steps refine
    coarse_steps = 0
    subset = _coarse_subset(n, coarse_points, p_rate)
    if warm is not None:  # a converged neighbour's pose: no coarse start
        subset = None
    nearest = None
    if subset is not None:
        coarse_rate = _coarse_rate(p_rate) if len(subset) < n else p_rate
        select_sub = _selector(coarse_rate, len(subset), overlap_range, overlap_lambda, 1e-9 * surface.diagonal)
        rotation, translation, taken, nearest = _vertex_steps(
            p[subset], surface, rotation, translation, select_sub, step_from, max_iterations,
            _COARSE_STOP * surface.cover, sideways,
        )
        coarse_steps += taken

    walker = surface.walker()
    if warm is not None:  # the warm start's certified closest points, where the walk starts and stays
        walker.seed(warm)
    # the coarse steps' last vertices start the walk when they ran on every point
    start = nearest if subset is not None and len(subset) == n else None
    accelerator = _Accelerator(radius)
    phong_from = kept_count(_PHONG_KEPT, n)  # more kept pairs than this: Phong steps
    half = kept_count(0.5, n)  # the overlap test's nearest pairs (see _far)
    history = []
    motions = []  # the steps as 6-vectors (_motion), for the cycle test
    poses = []  # the pose of each E in history (the cycle test's way back)
    status = "max_iterations"
    moved = np.inf
    steps, evaluated = 0, False
    for iteration in range(max_iterations - coarse_steps + 1):
        q = rigid.apply(p, rotation, translation)
        closest, dist, tri, v, w = walker.closest_points(q, start=start)  # near-exact: see the module docstring
        kept = select(dist)
        e = _rms(dist[kept])
        back = accelerator.overshot(e)
        if back is not None:  # back to the pose before the jump, E not recorded
            rotation, translation = back
            evaluated = False
            continue
        history.append(e)
        poses.append((rotation, translation))
        evaluated = True  # history[-1] is E at the current pose
        if len(history) > 1 and (abs(history[-2] - history[-1]) <= tolerance * history[-2] or moved <= step_limit):
            status = "converged"
            break
        period = _cycle(history, motions, tolerance)
        if period:  # the cycle's pose of least E
            best = int(np.argmin(history[-1 - period:]))
            if best != period:
                rotation, translation = poses[-1 - period + best]
                evaluated = False
            status = "converged"
            break
        hardly_closer = len(history) > 1 and e > (1.0 - _NO_OVERLAP_GAIN) * history[-2]
        if hardly_closer and _far(e, dist, kept, half, limit):
            break  # far from the surface and hardly approaching it: no overlap, decided now
        if iteration == max_iterations - coarse_steps:
            break
        normals, beyond = _surface_pairs(q, closest, dist, tri, surface.face_normals, surface.on_border(tri, v, w),
                                         sideways)
        foot, residual, ranked = closest, dist, kept
        if step == "point_to_plane" and len(kept) > phong_from:  # see _phong_step_pairs
            foot, residual, normals, ranked = _phong_step_pairs(q, closest, dist, tri, v, w, normals, beyond, kept,
                                                                surface)
        pairs = _steering(ranked, residual, beyond, surface.cover, pool)
        d_rot, d_trans = step_from(q, foot, residual, normals, pairs)
        if step == "point_to_plane" and warm is not None:  # re-trims: see the module docstring
            d_rot, d_trans = _plane_steps(q, foot, residual, normals, beyond, ranked, select, surface.cover,
                                          d_rot, d_trans, pool)
        now = rigid.apply(centre, rotation, translation)
        parts = _step_parts(d_rot, d_trans, now)
        moved = _displacement(parts, radius)
        motions.append(_motion(parts, radius))
        rotation, translation = rigid.compose(d_rot, d_trans, rotation, translation)
        rotation, translation = accelerator.extrapolate(parts, now, rotation, translation, e)
        evaluated = False
        steps += 1

    # the final pose: exact distances of every point, and E and the kept pairs from them
    if not evaluated:  # a step or an undone jump after the last evaluation
        q = rigid.apply(p, rotation, translation)
        walker.closest_points(q)
        history.append(None)
    closest, dist, tri = walker.exact()  # = surface.closest_points(q, hint=the walk's triangles)
    kept = select(dist)
    history[-1] = _rms(dist[kept])
    if _far(history[-1], dist, kept, half, limit):
        status = "no_overlap"
    return _result(rotation, translation, dist, kept, score_count, coarse_steps + steps, coarse_steps,
                   status, history, closest, tri)


def _far(e, dist, kept, half, limit) -> bool:
    """The overlap test: E ``e`` above ``limit`` (``max_rms``) and, where more than ``half`` pairs
    are kept, the RMS of the nearest ``half`` too. A probe with far outliers kept (p = 1 on a scan
    with stray points) has an E of ~10 mm at the right pose, however well its face part matches;
    its nearest half is as near as the overlap's. A probe that overlaps nothing has even its
    nearest half far."""
    return e > limit and (len(kept) <= half or trimmed_rms(dist, half) > limit)


def _plane_steps(q, closest, dist, face_normals, beyond, kept, select, cover, d_rot, d_trans, pool):
    """The step ``(d_rot, d_trans)`` from the pairs ``kept`` at the points ``q``, refined
    ``_PLANE_ROUNDS`` times while the kept set moves: each moved point's distance to the plane
    through its closest point across its residual (the face normal where it lies on the surface)
    re-trims the pairs, and a point-to-plane step on those planes follows (module docstring)."""
    n = len(q)
    across, offset = _tangent_planes(q, closest, dist, face_normals)
    used = _mask(kept, n)
    for _ in range(_PLANE_ROUNDS):
        moved = rigid.apply(q, d_rot, d_trans)
        d, on_plane = _plane_distances(moved, across, offset)
        now = select(d)
        mask = _mask(now, n)
        if np.array_equal(mask, used):
            break  # the step already solved these pairs
        used = mask
        pairs = _steering(now, d, beyond, cover, pool)
        r2, t2 = _point_to_plane_step(moved, on_plane, d, across, pairs)
        d_rot, d_trans = rigid.compose(r2, t2, d_rot, d_trans)
    return d_rot, d_trans


def _phong_step_pairs(q, closest, dist, tri, v, w, normals, beyond, kept, surface):
    """``(foot, residual, direction, ranked)``: the pairs a point-to-plane step solves. Each residual
    is measured on the Phong tessellation of its closest point's triangle (``plane_kernel.phong_pairs``,
    shape factor ``_PHONG_ALPHA``), along the interpolated vertex normal: a scan's flat triangles are
    chords of the face, inside it where it bulges and outside where it dips (by up to about a tenth
    of a millimetre at 1.5 mm spacing), and the steps' fixed point follows those systematic offsets
    (0.005-0.01 deg of rotation on a 20k-point scan scene, about the noise's own share); the
    patch through the corners along their normals follows the face more closely. Pairs beyond
    the border (``beyond``) or farther than ``_NEAR`` x cover keep their exact residual. ``ranked``:
    as many pairs as ``kept`` (the trimming of the exact distances), the ones with the smallest
    step residuals (a trimming of exact distances would prefer, among the chords' offsets, the
    pairs whose noise cancels them, and bring the offsets back). E and the kept pairs are not
    touched. Used while more than ``_PHONG_KEPT`` of the pairs are kept (module docstring): on the
    p-rate sweep's ICT scans, Phong steps at p <= 0.4 lowered the nearest impostor's E over the
    genuine one's by 3-10 % and took up to 50 % more warm-started steps (p = 0.05)."""
    exact = beyond | (dist > _NEAR * surface.cover)
    foot, residual, direction = _phong_pairs(q, closest, dist, tri, v, w, surface.faces, surface.vertices,
                                             surface.vertex_normals, normals, exact, _PHONG_ALPHA)
    count = len(kept)
    ranked = kept if count == len(q) else np.argpartition(residual, count - 1)[:count]
    return foot, residual, direction, ranked


def _cycle(history, motions, tolerance) -> int:
    """The period of the cycle the pose runs in between kept sets, 0 for none: 2 when E came back to
    within ``tolerance`` (relative) of its value two poses before while the last step turned the
    probe back (``_TURNED_COS``); ``k`` = 3 or 4 when E came back to its value ``k`` poses before while
    the last ``k`` steps brought the probe back about where it was (their sum no longer than
    ``_CYCLE_SHARE`` of their lengths' sum: the two-step test's bound for equal steps)."""
    if len(history) < 3 or len(motions) < 2:
        return 0
    if abs(history[-3] - history[-1]) <= tolerance * history[-3]:
        a, b = motions[-1], motions[-2]
        if float(a @ b) < _TURNED_COS * float(np.linalg.norm(a) * np.linalg.norm(b)):
            return 2
    for k in (3, 4):
        if len(history) > k and len(motions) >= k and abs(history[-1 - k] - history[-1]) <= tolerance * history[-1 - k]:
            last = motions[-k:]
            if np.linalg.norm(np.sum(last, axis=0)) <= _CYCLE_SHARE * sum(float(np.linalg.norm(m)) for m in last):
                return k
    return 0


def _motion(parts, radius) -> np.ndarray:
    """A step (its ``_step_parts``) as a 6-vector for comparing directions: the skew part of its
    rotation (sin of its angle about its axis) x ``radius``, and the motion of its centre point."""
    _, skew, shift = parts
    return np.concatenate([skew * (0.5 * radius), shift])


def _step_parts(d_rot, d_trans, centre):
    """``(angle (radians), 2 sin(angle) x the rotation's axis, the motion of the point centre)`` of
    the step ``(d_rot, d_trans)``: the skew part of ``d_rot`` and ``d_rot @ centre + d_trans - centre``,
    once per step for the stopping tests and the accelerator."""
    skew = np.array([d_rot[2, 1] - d_rot[1, 2], d_rot[0, 2] - d_rot[2, 0], d_rot[1, 0] - d_rot[0, 1]])
    return np.radians(rigid.rotation_angle_deg(d_rot)), skew, d_rot @ centre + d_trans - centre


def _warm_triangles(initial, n, surface):
    """The final triangles of a warm start's ``IcpResult`` (None for any other ``initial``, or a
    result that never reached the surface); ValueError when it is not a result of ``n`` points on
    ``surface``."""
    if not isinstance(initial, IcpResult):
        return None
    tri = np.asarray(initial.triangle_ids)
    if tri.shape != (n,):
        raise ValueError(f"initial is the IcpResult of {len(tri)} points, not of these {n}")
    if tri.min() < 0:
        return None  # out of reach (no closest points): a plain start at its pose
    if tri.max() >= surface.triangle_count:
        raise ValueError("initial is the IcpResult of another surface (triangle ids beyond this one's)")
    return tri


def _steering(kept, dist, border, cover, pool):
    """The kept pairs that steer a step (Turk & Levoy 1994; Rusinkiewicz & Levoy 2001): not those
    ``border`` marks (closest point on the surface's open border, residual within 17.5 deg of the
    surface: a point beyond the border, whose pull along the surface drags the pose sideways), nor
    those farther than ``_REJECT_SIGMAS`` robust standard deviations (1.4826 x the median distance)
    of the others and than ``_REJECT_FLOOR`` x ``cover`` (nearer pairs carry the misalignment
    itself; point-to-point steps converge slowly without them). E and the kept set are unchanged.
    While their median distance (of those off the border) exceeds ``_NEAR`` x ``cover``, a probe
    that far off is pulled in as by classic ICP (near pairs alone would leave it stranded): every
    pair off the border steers but the outliers of Hampel's X84 rule (farther than ``_X84`` median
    absolute deviations above the median; as in Trucco et al. 1999): points tens of millimetres off
    (stray points, a probe that covers twice the reference, kept at p = 1) turned the first steps
    by up to 20 deg. ``pool``: the pairs near ones are chosen from (None: ``kept``; all pairs for
    ``steer="inliers"``), the robust sigma still the kept ones'. Compiled (``plane_kernel.steering``):
    the same pairs in the same order as numpy's masks give (``tests/core/test_icp_kernels.py``)."""
    return _steering_pairs(kept, dist, border, _NEAR * cover, _REJECT_FLOOR * cover, _REJECT_SIGMAS * 1.4826,
                           _X84, kept if pool is None else pool)


def _result(rotation, translation, dist, kept, score_count, iterations, coarse, status, history, closest, tri):
    n = len(dist)
    return IcpResult(
        rotation=rotation,
        translation=translation,
        rms=float(history[-1]),
        distances=dist,
        kept=_mask(kept, n),
        iterations=iterations,
        coarse_iterations=coarse,
        converged=status == "converged",
        score=_rms(dist[kept]) if score_count is None else trimmed_rms(dist, score_count),
        p_rate_used=len(kept) / n,
        overlap=status != "no_overlap",
        status=status,
        history=np.asarray(history, dtype=np.float64),
        closest=closest,
        triangle_ids=tri,
    )


def _vertex_steps(points, surface, rotation, translation, select, step_from, budget, stop, sideways):
    """At most ``budget`` point-to-plane steps with each point paired to its nearest vertex, the
    residual measured along that vertex's normal (the distance to its tangent plane; beyond a
    border vertex or farther than ``_NEAR`` x cover, the distance to the vertex), border vertices and far pairs not steering
    (``_steering``), until a step moves no point by more than ``stop`` or stops lowering E.
    Returns ``(rotation, translation, steps taken, the last step's nearest vertices)``."""
    normals, border, vertices = surface.vertex_normals, surface.boundary_vertices, surface.vertices
    far = _NEAR * surface.cover
    centre = points.mean(axis=0)
    radius = float(np.linalg.norm(points - centre, axis=1).max())
    previous = np.inf
    nearest = None
    accelerator = _Accelerator(radius)
    for taken in range(1, budget + 1):
        q = rigid.apply(points, rotation, translation)
        if nearest is None:
            gap, rows = surface.nearest_vertices(q)
            nearest = surface.vertex_ids[rows]
        else:  # the last step's vertices are near: walk from them
            gap, nearest = surface.walk_vertices(q, nearest)
        # beyond a border vertex or far from the surface: the vertex itself, the residual along
        # the direction to it (the tangent plane there says little about where the surface is)
        dist, target, n, on_border = _vertex_pairs(q, nearest, gap, normals, vertices, border, sideways, far)
        kept = select(dist)
        e = _rms(dist[kept])
        back = accelerator.overshot(e)
        if back is not None:
            rotation, translation = back
            continue
        pairs = _steering(kept, dist, on_border, surface.cover, None)
        d_rot, d_trans = step_from(q, target, dist, n, pairs)
        now = rigid.apply(centre, rotation, translation)
        parts = _step_parts(d_rot, d_trans, now)
        moved = _displacement(parts, radius)
        rotation, translation = rigid.compose(d_rot, d_trans, rotation, translation)
        if moved <= stop or e >= previous * (1.0 - _APPROXIMATE_GAIN):
            return rotation, translation, taken, nearest
        previous = e
        rotation, translation = accelerator.extrapolate(parts, now, rotation, translation, e)
    return rotation, translation, max(budget, 0), nearest


class _Accelerator:
    """Extrapolation of a slowly converging ICP (Besl & McKay 1992, sec. IV-B): where two successive
    steps point the same way (within ``_ALIGNED_COS``) and shrink by a ratio ``rho``, the probe is
    moved on by the rest of their geometric series, ``rho / (1 - rho)`` x the last step (at most
    ``_MAX_JUMP`` x). A jump whose pose has an E no lower than the pose it left is undone
    (``overshot``) and the next two steps are taken plainly. On a face the trimmed error's valley
    is long and flat, and plain steps slide down it by a nearly constant fraction: this halves the
    steps to convergence. Steps are compared as 6-vectors, rotation vector x the probe's radius
    and the motion of its centroid."""

    def __init__(self, radius):
        self.radius = radius
        self.last = self.saved = None
        self.pause = 0

    def overshot(self, e):
        """After a jump: the pose ``(rotation, translation)`` before it when E at the jumped pose
        ``e`` is not below E where the jump started, else None."""
        back, self.saved = self.saved, None
        if back is None or e < back[2]:
            return None
        self.pause = 2
        return back[:2]

    def extrapolate(self, parts, centre, rotation, translation, e):
        """The pose after the step of ``_step_parts`` ``parts`` (already in ``rotation, translation``),
        moved on when the last two steps allow (see the class docstring); ``centre``: the probe's
        centroid before the step, ``e``: E before the step."""
        angle, axis, shift = parts
        norm = float(np.linalg.norm(axis))
        omega = axis * (angle / norm) if norm > 0 else np.zeros(3)
        step = np.concatenate([omega * self.radius, shift])
        last, self.last = self.last, step
        if _MAX_JUMP <= 0:
            return rotation, translation
        if self.pause:
            self.pause -= 1
            return rotation, translation
        if last is None:
            return rotation, translation
        size, before = float(np.linalg.norm(step)), float(np.linalg.norm(last))
        if size == 0.0 or before == 0.0 or step @ last < _ALIGNED_COS * size * before or size >= _MAX_RATIO * before:
            return rotation, translation
        ratio = size / before
        factor = min(ratio / (1.0 - ratio), _MAX_JUMP)
        moved = centre + shift
        jump = rigid.rotation_about_axis(omega, np.degrees(factor * angle)) if angle > 0 else np.eye(3)
        self.saved, self.last = (rotation, translation, e), None
        return rigid.compose(jump, moved - jump @ moved + factor * shift, rotation, translation)


def _coarse_rate(p_rate):
    """The kept fraction of the coarse subsample: ``_COARSE_TRIM`` x a fixed ``p_rate`` below 1.
    A subsample's share of overlapping points differs from the probe's by a few percent, so
    trimming it at exactly ``p_rate`` may keep non-overlapping pairs, which pull its solution
    millimetres off; a margin keeps only overlap."""
    if isinstance(p_rate, str) or float(p_rate) >= 1.0:
        return p_rate
    return _COARSE_TRIM * float(p_rate)


def _coarse_subset(n, coarse_points, p_rate):
    """Sorted indices of a fixed pseudo-random subsample (every point of a probe less than twice
    its size), or None when ``coarse_points`` is None. It is enlarged so that its kept pairs number at least ``_COARSE_KEPT`` (small p-rates)."""
    if coarse_points is None:
        return None
    if isinstance(coarse_points, bool) or not isinstance(coarse_points, (int, np.integer)) or coarse_points < 3:
        raise ValueError(f"coarse_points must be an integer >= 3 or None, got {coarse_points!r}")
    fraction = 0.4 if isinstance(p_rate, str) else _coarse_rate(p_rate)  # "auto" keeps at least 40 %
    size = max(int(coarse_points), int(np.ceil(_COARSE_KEPT / fraction)))
    if n <= 2 * size:
        return np.arange(n)
    return np.sort(np.random.default_rng(0).choice(n, size, replace=False))


def _mask(indices, n):
    out = np.zeros(n, dtype=bool)
    out[indices] = True
    return out


def _selector(p_rate, n, overlap_range, lam, resolution):
    """``select(dist)``: indices of the pairs the trimming of ``p_rate`` (as ``check_p_rate``
    returns it) keeps of ``n`` (with "auto" smallest first, ``trim_kernel.auto_count``). With
    "auto", distances below ``resolution`` count as zero: the overlap criterion is scale-free, and
    rounding noise on an exact match would otherwise decide the overlap."""
    if p_rate == "auto":
        lo, hi = (float(x) for x in overlap_range)
        if not 0.0 < lo <= hi <= 1.0:
            raise ValueError(f"overlap_range must satisfy 0 < low <= high <= 1, got {overlap_range!r}")
        first = min(max(3, int(np.ceil(lo * n))), n)
        last = max(first, int(np.floor(hi * n)))
        penalty = (np.arange(first, last + 1) / n) ** (1.0 + lam)
        resolution = float(resolution)

        def select_auto(dist):  # ascending; equal objectives: the larger overlap
            order, count = _auto_count(np.ascontiguousarray(dist, dtype=np.float64), resolution, first, last, penalty)
            return order[:count]

        return select_auto
    count = kept_count(p_rate, n)
    if count == n:
        everything = np.arange(n)
        return lambda dist: everything
    return lambda dist: np.argpartition(dist, count - 1)[:count]


def _score_count(score_rate, score_pairs, n):
    """Number of best final pairs the score uses, or None for 'the kept pairs'."""
    if score_rate is not None and score_pairs is not None:
        raise ValueError("give score_rate or score_pairs, not both")
    if score_pairs is not None:
        if isinstance(score_pairs, bool) or not isinstance(score_pairs, (int, np.integer)) or not 1 <= score_pairs <= n:
            raise ValueError(f"score_pairs must be an integer in [1, {n}], got {score_pairs!r}")
        return int(score_pairs)
    if score_rate is not None:
        return kept_count(check_p_rate(score_rate, "score_rate", auto=False), n, at_least=1)
    return None


def _initial_transform(initial):
    if initial is None:
        return np.eye(3), np.zeros(3)
    if isinstance(initial, (tuple, list)) and len(initial) == 2:
        rotation = np.asarray(initial[0], dtype=np.float64)
        translation = np.asarray(initial[1], dtype=np.float64)
    else:
        m = np.asarray(initial, dtype=np.float64)
        if m.shape != (4, 4):
            raise ValueError(f"initial must be (R, t) or a 4x4 matrix, got shape {m.shape}")
        rotation, translation = rigid.from_matrix4(m)
    if rotation.shape != (3, 3) or translation.shape != (3,):
        raise ValueError(f"initial (R, t) must have shapes (3, 3) and (3,), got {rotation.shape} and {translation.shape}")
    if not (np.isfinite(rotation).all() and np.isfinite(translation).all()):
        raise ValueError("initial transform has NaN or infinite entries")
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=1e-6) or np.linalg.det(rotation) < 0:
        raise ValueError("initial rotation is not a proper rotation matrix (no scale, no reflection)")
    return rotation, translation


def _point_to_plane_step(q, c, d, face_normals, pairs):
    """Gauss-Newton step of the pairs ``pairs`` (rows of ``q``, ``c``, ``d``, ``face_normals``)
    minimising ``sum (n . (R q + t - c))^2`` linearised about their centroid; ``n = (q - c) / |q - c|``
    (``face_normals`` where q is on the surface).

    The 6 x 6 normal equations, with the rotation columns scaled by the points' RMS radius (well
    conditioned), are accumulated in one pass over the pairs (``plane_kernel.normal_equations``)
    and solved by eigendecomposition (``plane_kernel.plane_motion``): directions the data do not
    constrain (points on a plane or a line) get no motion, the least-norm solution. (``lstsq`` on
    the N x 6 system, or LAPACK ``gesv`` through a threaded BLAS, costs milliseconds here; this
    costs microseconds.)
    """
    a, b, centre, scale = _normal_equations(q, c, d, face_normals, pairs)
    values, vectors = np.linalg.eigh(a)
    return _plane_motion(values, vectors, b, centre, scale)


def _displacement(parts, radius) -> float:
    """Upper bound on how far the step of ``_step_parts`` ``parts`` moves any probe point (all lie
    within ``radius`` of the centre point)."""
    angle, _, shift = parts
    return float(np.linalg.norm(shift) + 2 * np.sin(angle / 2) * radius)
