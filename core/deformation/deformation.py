"""Nonrigid-deformation recovery on a reference face (Cai and Da 2012, Fig. 4) and its metrics.

The scan ``X`` is modelled as the reference ``Y`` deformed by ``v`` and moved by a similarity:
``X = s R (Y + v) + t``. The CPD methods run in stages, built for a scan that covers only part of
the reference (a front range scan misses the sides, under the chin, the inside of holes) or holds
more surface than it:

1. Similarity: rigid CPD with scale on even subsamples of both sets (``overlap.voxel_subsample``),
   with the outlier weight ``w`` and the mixing weights of the reference points estimated (BCPD,
   Hirose 2021; ``cpd`` module doc), so reference points with no data stop pulling; then point-to-plane
   ICP with scale on the exact scan surface (``similarity.refine_similarity``), which removes the
   mixture's bias on a surface sampled at a few millimetres.
2. Overlap: the reference vertices whose closest scan point, so placed, lies inside the scan and
   near it have a counterpart (``has_counterpart``, ``counterpart_share``); likewise the scan's.
   Only these are fitted.
3. Field, in the reference's frame (the scan moved back by the similarity), in two steps that
   both methods share:

   a. nonrigid CPD with the field along the reference's normals, ``v_m = n_m (G w)_m``
      (``cpd.nonrigid_cpd(normals=)``): a free 3-D field between two differently sampled point
      sets slides along them following the sampling density (points of one surface, sampled twice
      at 4 mm, drift millimetres apart), so the EM, which sees points, moves along the normals only;
   b. (``field="surface"``, the default) the full 3-D field refined against the scan's exact
      surface by point-to-plane nonrigid ICP in the same Gaussian kernel plus a linearised
      similarity (``surface_fit``, after Amberg et al. 2007), weighted by the reference's vertex
      areas: the closest point on a triangle mesh does not depend on its sampling, and with a
      smooth field the motion along the surface is pinned where the normal turns (nose, chin, eye
      sockets), so the part of the motion along the surface that the shape shows is recovered.
      ``field="normal"`` stops after a.

   Methods (``method=``):

   - ``"cpd-mm"`` (multiscale): the overlaps are split by manifold harmonics with ``bases`` (S)
     frequencies, ``X_L`` and ``Y_L``; the EM of a runs between the low-pass shapes; b refines it
     on the shapes themselves (the low-pass shapes of two differently bounded meshes disagree near
     their borders, the meshes do not: fitted on the low-pass shapes, b was off by 1.8-3.8 mm);
     the detail is added back by Eq. 2, ``X_H = s R (Y_H + v_H)``, with the correspondence ``c(m)``
     the scan surface point closest to the reference vertex moved by the smooth field: so
     ``Y + v_L + v_H`` lies on the scan (with its noise).
   - ``"cpd"`` (single scale): a and b between the overlaps themselves, no detail stage.
4. The vertices without a counterpart take the field's harmonic continuation
   (``overlap.harmonic_extension``), and the best similarity of the field over the vertices with a
   counterpart moves into ``s, R, t`` (``cpd.separate_similarity``): a smooth field can imitate a
   small rotation or scaling, so only the part no similarity explains is a well-defined deformation.

- ``"icp"`` (baseline): rigid point-to-plane ICP of the reference onto the scan surface
  (``core.registration.icp``), then each reference vertex takes its closest scan point;
  ``v[m] = R^T (x_c(m) - t) - y_m`` (ICP has no scale: ``s = 1``).

Measures:

- Correspondence ``c(m)``: the scan vertex nearest to the reconstructed point of each reference
  vertex. Repetition rate: the share of the scan vertices chosen by more than one reference
  vertex with a counterpart, among the scan vertices they chose (1 - rate is the share chosen once).
- Distance error (reconstructed minus scan, per reference vertex), split into the part along the
  scan's surface normal and the part along the surface. Against the true scan positions of the
  reference vertices when they are known (synthetic data; the tangential part measures sliding);
  otherwise against the closest scan surface point, where only the normal part is observable.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from ..errors import BadMesh, NoOverlap
from ..geometry import rigid
from ..geometry.mesh import remove_unreferenced, validate_mesh, vertex_normals
from ..registration import cpd
from . import harmonics
from . import overlap as overlap_mod
from . import surface_fit
from .similarity import refine_similarity
from .options import DEFAULTS, FIELDS, METHODS, WEIGHTS

MAX_PLACED_GAP = 0.1  # see ``check_plausible``
MIN_PIECE_FRACTION = overlap_mod.MIN_PIECE_FRACTION  # scan pieces smaller than this share are clutter
_FIT_STEPS = 30  # cap of the 3-D surface fit's steps (and never more than max_iterations)
MIN_OVERLAP = 0.1  # below this share of vertices with a counterpart the whole mesh is fitted


@dataclass(frozen=True)
class DeformationResult:
    """Deformation of a reference onto a scan: ``scan ~ s R (reference + deformation) + t``.

    Per reference vertex (M,): ``deformation``, ``low_frequency`` and ``high_frequency`` (M, 3) in
    reference units (``deformation = low + high``; ``high`` is zero for "cpd" and "icp");
    ``reconstructed`` = reference + deformation (reference frame) and ``reconstructed_scan`` the same
    moved into the scan frame; ``correspondence`` the chosen scan vertex (index into the scan given).
    """

    method: str
    weight: str
    bases: int
    scale: float
    rotation: np.ndarray
    translation: np.ndarray
    deformation: np.ndarray
    low_frequency: np.ndarray
    high_frequency: np.ndarray
    reconstructed: np.ndarray
    reconstructed_scan: np.ndarray
    correspondence: np.ndarray
    repetition_rate: float
    iterations: int
    converged: bool
    has_counterpart: np.ndarray | None = None  # (M,) bool: the vertex lies where the scan has surface
    outlier_weight: float = 0.0  # CPD's final w (estimated with w="auto")

    @property
    def counterpart_share(self) -> float:
        """Share of the reference vertices that have a counterpart on the scan."""
        return 1.0 if self.has_counterpart is None else float(np.mean(self.has_counterpart))

    @property
    def magnitude(self) -> np.ndarray:
        """|deformation| per reference vertex (M,)."""
        return np.linalg.norm(self.deformation, axis=1)


@dataclass(frozen=True)
class DistanceError:
    """Reconstructed-minus-scan error per reference vertex: ``vectors`` (M, 3), ``normal`` (M,)
    signed part along the scan normal, ``tangential`` (M,) length of the part along the surface."""

    vectors: np.ndarray
    normal: np.ndarray
    tangential: np.ndarray

    @property
    def mean(self) -> float:
        return float(np.mean(np.linalg.norm(self.vectors, axis=1)))

    @property
    def mean_normal(self) -> float:
        return float(np.mean(np.abs(self.normal)))

    @property
    def mean_tangential(self) -> float:
        return float(np.mean(self.tangential))

    @property
    def rms(self) -> float:
        return float(np.sqrt(np.mean(np.sum(self.vectors**2, axis=1))))


def repetition_rate(correspondence, scan_count: int) -> float:
    """Share of the chosen scan vertices that more than one reference vertex chose."""
    c = np.asarray(correspondence, dtype=np.int64)
    if c.size == 0:
        raise ValueError("no correspondences given")
    if c.min() < 0 or c.max() >= scan_count:
        raise ValueError(f"correspondences index 0..{int(c.max())}, but the scan has {scan_count} vertices")
    counts = np.bincount(c, minlength=scan_count)
    chosen = counts > 0
    return float((counts > 1).sum() / chosen.sum())


def distance_error(reconstructed_scan, scan_vertices, scan_faces, truth=None) -> DistanceError:
    """Error of reconstructed points (in the scan frame) against the scan (module doc).

    ``truth`` (M, 3): the true scan-frame positions of the reference vertices; without it each point
    is compared with its closest point on the scan surface.
    """
    from ..geometry.surface import Surface

    p = np.asarray(reconstructed_scan, dtype=np.float64)
    surface = Surface(scan_vertices, scan_faces)
    if truth is None:
        target, _, _, normals = surface.closest_points_and_normals(p)
    else:
        target = np.asarray(truth, dtype=np.float64)
        if target.shape != p.shape:
            raise ValueError(f"truth has shape {target.shape}, reconstructed points {p.shape}")
        _, _, _, normals = surface.closest_points_and_normals(target)
    e = p - target
    along = np.einsum("ij,ij->i", e, normals)
    tangential = np.linalg.norm(e - along[:, None] * normals, axis=1)
    return DistanceError(vectors=e, normal=along, tangential=tangential)


def field_distance(field_a, field_b, weights=None) -> float:
    """RMS difference of two deformation fields on the same reference (optionally weighted, e.g.
    by vertex areas so dense regions do not dominate): the dissimilarity of two scans."""
    a = np.asarray(field_a, dtype=np.float64)
    b = np.asarray(field_b, dtype=np.float64)
    if a.shape != b.shape:
        raise ValueError(f"fields on different references: shapes {a.shape} and {b.shape}")
    d2 = np.sum((a - b) ** 2, axis=-1)
    w = np.ones(len(d2)) if weights is None else np.asarray(weights, dtype=np.float64)
    return float(np.sqrt(np.sum(w * d2) / np.sum(w)))


def field_scores(probe_fields, gallery_fields, weights=None) -> np.ndarray:
    """(P, G) matrix of ``field_distance`` between probe and gallery fields (lower = more alike),
    ready for ``core.recognition.metrics`` (``cmc``, ``roc``)."""
    p = np.asarray(probe_fields, dtype=np.float64)
    g = np.asarray(gallery_fields, dtype=np.float64)
    if p.ndim != 3 or g.ndim != 3 or p.shape[1:] != g.shape[1:]:
        raise ValueError(f"fields must be (K, M, 3) on one reference, got {p.shape} and {g.shape}")
    w = np.ones(p.shape[1]) if weights is None else np.asarray(weights, dtype=np.float64)
    w = w / w.sum()
    pf = p.reshape(len(p), -1) * np.repeat(np.sqrt(w), 3)
    gf = g.reshape(len(g), -1) * np.repeat(np.sqrt(w), 3)
    d2 = (pf**2).sum(1)[:, None] + (gf**2).sum(1)[None, :] - 2.0 * pf @ gf.T
    return np.sqrt(np.maximum(d2, 0.0))


def _clean_scan(vertices, faces):
    """Scan without unused vertices and small loose pieces; returns ``(V, F, kept_indices)``."""
    v, f, kept = remove_unreferenced(vertices, faces)
    v, f, kept2 = overlap_mod.sub_mesh(v, f, overlap_mod.largest_pieces(v, f, np.ones(len(v), bool)))
    return v, f, kept[kept2]


def _check_scale(Y, X, method):
    size_y = float(np.sqrt(np.mean(np.sum((Y - Y.mean(0)) ** 2, axis=1))))
    size_x = float(np.sqrt(np.mean(np.sum((X - X.mean(0)) ** 2, axis=1))))
    for size, name in ((size_y, "reference"), (size_x, "scan")):
        if not size > 0:
            raise BadMesh(f"all vertices of the {name} coincide: it has no extent to register")
    if method == "icp" and not 0.5 < size_x / size_y < 2.0:
        raise ValueError(
            f"scan is {size_x / size_y:.3g} times the size of the reference: ICP has no scale, so the "
            "two must share units (use cpd-mm or cpd, which estimate the scale)"
        )


def recover_deformation(reference_vertices, reference_faces, scan_vertices, scan_faces,
                        **options) -> DeformationResult:
    """The deformation field that maps the reference onto the scan (module doc); the options are
    those of ``iter_recover_deformation``."""
    steps = iter_recover_deformation(reference_vertices, reference_faces, scan_vertices, scan_faces, **options)
    while True:
        try:
            next(steps)
        except StopIteration as stop:
            return stop.value


def iter_recover_deformation(
    reference_vertices, reference_faces, scan_vertices, scan_faces, *, method: str = DEFAULTS.method,
    bases: int = DEFAULTS.bases, weight: str = DEFAULTS.weight, beta: float = DEFAULTS.beta,
    lam: float = DEFAULTS.lam, w=DEFAULTS.w, rank: int | None = DEFAULTS.rank,
    max_iterations: int = DEFAULTS.max_iterations, tolerance: float = DEFAULTS.tolerance,
    step_tolerance: float = DEFAULTS.step_tolerance, min_sigma: float = DEFAULTS.min_sigma,
    sample: int = DEFAULTS.sample, rounds: int = DEFAULTS.rounds, field: str = DEFAULTS.field,
    fit_beta: float = DEFAULTS.fit_beta, fit_lam: float = DEFAULTS.fit_lam, fit_eps: float = DEFAULTS.fit_eps,
):
    """``recover_deformation`` as a generator: yields the estimated fraction done (0..1) between
    steps (an EM converges early, so the fraction can jump), returns the ``DeformationResult``.

    ``bases``/``weight``: the manifold-harmonic low-pass of "cpd-mm"; ``beta``, ``lam``, ``w``
    (a number, or "auto": estimated), ``rank``, ``min_sigma``, ``max_iterations``, ``tolerance``,
    ``step_tolerance``: the CPD parameters (``core.registration.cpd``). ``sample``: points of each
    set the EM runs on (``overlap.voxel_subsample``; 0: all). ``rounds``: field stages, each after the
    first starting from the similarity refined on the deformed reference. ``field``: "surface" refines
    the EM's normal field in 3-D on the scan surface with the kernel width ``fit_beta`` (a share of
    the reference's RMS radius), ``fit_lam`` and ``fit_eps`` (``surface_fit``), "normal" keeps it (module doc).
    Raises ValueError for bad meshes, an unknown method, weight or field, more bases than the
    smaller mesh has vertices, a reference in more pieces than ``bases``, or (ICP) very different
    sizes.
    """
    if field not in FIELDS:
        raise ValueError(f"unknown field {field!r}; choose one of {', '.join(FIELDS)}")
    if method not in METHODS:
        raise ValueError(f"unknown method {method!r}; choose one of {', '.join(METHODS)}")
    if weight not in WEIGHTS:
        raise ValueError(f"unknown Laplacian weight {weight!r}; choose one of {', '.join(WEIGHTS)}")
    Y, Fy = validate_mesh(reference_vertices, reference_faces, "reference")
    X0, Fx0 = validate_mesh(scan_vertices, scan_faces, "scan")
    X, Fx, kept = _clean_scan(X0, Fx0)
    _check_scale(Y, X, method)
    M = len(Y)
    if method == "cpd-mm":  # what the harmonics would refuse, before any work
        _check_bases(bases, Y, "reference")
        _check_bases(bases, X, "scan")
        harmonics.laplacian(Y, Fy, weight)
        pieces = harmonics.connected_components(Fy, M)[0]
        if int(bases) < pieces:
            raise ValueError(f"{int(bases)} bases cannot represent a mesh in {pieces} disconnected pieces "
                             f"(each needs its own constant basis): use at least {pieces} bases")
    zeros = np.zeros_like(Y)
    em = dict(w=w, max_iterations=max_iterations, tolerance=tolerance, min_sigma=min_sigma,
              step_tolerance=step_tolerance)
    yield 0.0
    if method == "icp":
        s, R, t, closest, _, iterations, converged = _icp(Y, X, Fx, max_iterations)
        known = _overlap(Y, Fy, X, Fx, (s, R, t))[0]
        counterpart = known
        v_low, v_high, w_final = (closest - t) @ R - Y, zeros, 0.0
    else:
        from ..geometry.surface import Surface

        # 1. similarity: robust CPD on even subsamples, then point-to-plane ICP with scale
        iy, ix = overlap_mod.voxel_subsample(Y, sample), overlap_mod.voxel_subsample(X, sample)
        # (a start for the ICP refinement: stopped 10x sooner than the field's EM)
        coarse = dict(em, tolerance=10 * tolerance, step_tolerance=10 * step_tolerance)
        sim = yield from _em(cpd.iter_rigid_cpd(X[ix], Y[iy], with_scale=True, mixing="estimated", **coarse),
                             0.0, 0.3)
        s, R, t, _ = refine_similarity(Y, Surface(X, Fx), (sim.scale, sim.rotation, sim.translation))
        if not abs(s / sim.scale - 1.0) < 0.25:  # no surface to refine on (not a face onto a face): CPD's
            s, R, t = sim.scale, sim.rotation, sim.translation
        # 2. where both exist
        ref_in, scan_in = _overlap(Y, Fy, X, Fx, (s, R, t))
        Yo, Fyo, ro = _piece(Y, Fy, ref_in)
        Xo, Fxo, _ = _piece(X, Fx, scan_in if method == "cpd" else np.ones(len(X), bool))
        yield 0.35
        # 3. the field along the normals (cpd-mm: on the low-pass shapes), then the similarity again
        # on the deformed reference: a bump pulls a similarity fitted to the undeformed one
        iterations, converged = sim.iterations, sim.converged
        scan_surface = Surface(X, Fx)
        for round_ in range(rounds):
            steps = _field(method, Yo, Fyo, (Xo - t) @ R / s, Fxo, bases, weight, sample,
                           dict(em, beta=beta, lam=lam, rank=rank), dict(field=field, beta=fit_beta, lam=fit_lam, eps=fit_eps))
            v_o, v_h, reg = yield from _em(steps, 0.35 + 0.65 * round_ / rounds, 0.35 + 0.65 * (round_ + 1) / rounds)
            iterations, converged = iterations + reg.iterations, converged and reg.converged
            if round_ + 1 < rounds:
                s, R, t, _ = refine_similarity(Yo + v_o, scan_surface, (s, R, t))
        v_low, v_high = zeros.copy(), zeros.copy()
        v_low[ro], v_high[ro] = v_o, v_h
        known = np.zeros(M, bool)
        known[ro] = True
        counterpart = known & ref_in
        # 4. the vertices without a counterpart follow smoothly; the field's similarity part moves to s, R, t
        v_low = overlap_mod.harmonic_extension(Y, Fy, v_low, known)
        s, R, t, v_low, (s2, r2, _) = cpd.separate_similarity(Y, v_low + v_high, s, R, t, weights=known,
                                                              return_split=True)
        v_high = v_high @ r2 / s2
        v_low = v_low - v_high
        w_final = reg.outlier_weight
    v = v_low + v_high
    recon = Y + v
    placed = rigid.apply(recon, R, t, s)
    corr = cKDTree(X).query(placed)[1]
    return DeformationResult(
        method=method, weight=weight, bases=int(bases) if method == "cpd-mm" else 0,
        scale=float(s), rotation=R, translation=np.asarray(t, dtype=np.float64), deformation=v,
        low_frequency=v_low, high_frequency=v_high, reconstructed=recon,
        reconstructed_scan=placed, correspondence=kept[corr],
        repetition_rate=repetition_rate(corr[known] if known.any() else corr, len(X)),
        iterations=int(iterations), converged=bool(converged), has_counterpart=counterpart, outlier_weight=float(w_final),
    )


def _overlap(Y, Fy, X, Fx, similarity):
    """``(reference mask, scan mask)``: the vertices whose closest point on the other mesh, placed
    by ``similarity = (s, R, t)``, is inside it and within ``NEAR_FRACTION`` of its RMS radius."""
    from ..geometry.surface import Surface

    s, R, t = similarity
    placed = rigid.apply(Y, R, t, s)
    ref_in = overlap_mod.counterparts(placed, Surface(X, Fx), overlap_mod.NEAR_FRACTION * overlap_mod.rms_radius(X))
    back = (X - t) @ R / s
    scan_in = overlap_mod.counterparts(back, Surface(Y, Fy), overlap_mod.NEAR_FRACTION * overlap_mod.rms_radius(Y))
    return ref_in, scan_in


def _piece(V, F, mask):
    """The sub-mesh of the masked vertices (small pieces dropped) and its vertex indices in ``V``;
    the whole mesh when less than ``MIN_OVERLAP`` of it has a counterpart (no overlap to restrict
    to: the registration then bends one surface onto the other, which ``check_plausible`` refuses)."""
    kept = overlap_mod.largest_pieces(V, F, mask)
    if len(kept) < MIN_OVERLAP * len(V):
        return V, F, np.arange(len(V))
    return overlap_mod.sub_mesh(V, F, kept)


def _field(method, Yo, Fyo, Xb, Fxo, bases, weight, sample, options, fit):
    """The field stage on the overlaps, the scan ``Xb`` already in the reference's frame (module doc,
    step 3): a normal field by CPD between the shapes (cpd) or their low-pass shapes (cpd-mm), the
    3-D surface fit on the shapes (``fit``: field, beta, lam, eps), and for cpd-mm the detail of
    Eq. 2. A generator like the EM's; returns ``(v_low, v_high, CpdResult)`` on ``Yo``."""
    from ..geometry.surface import Surface

    if method == "cpd-mm":
        Y_L = harmonics.manifold_harmonics(Yo, Fyo, _check_bases(bases, Yo, "reference overlap"), weight).low_pass(Yo)
        X_L = harmonics.manifold_harmonics(Xb, Fxo, _check_bases(bases, Xb, "scan overlap"), weight).low_pass(Xb)
        A, B = X_L, Y_L
    else:
        A, B = Xb, Yo
    normals = vertex_normals(Yo, Fyo)  # the surface's own normals, also for its low-pass shape
    jy, jx = overlap_mod.voxel_subsample(B, sample), overlap_mod.voxel_subsample(A, sample)
    reg = yield from cpd.iter_nonrigid_cpd(A[jx], B[jy], same_frame=True, normals=normals[jy], **options)
    v = reg.displacement_at(B, normals)
    scan = Surface(Xb, Fxo)
    if fit["field"] == "surface":  # the full 3-D field on the exact surfaces, from the EM's (both methods)
        basis = surface_fit.KernelBasis.on(Yo, fit["beta"], centres=sample or 1000)
        done = surface_fit.fit_surface_field(Yo, scan, basis, start=v, areas=harmonics.mixed_areas(Yo, Fyo),
                                             lam=fit["lam"], eps=fit["eps"],
                                             iterations=min(_FIT_STEPS, options["max_iterations"]))
        v, reg = done.displacement, dataclasses.replace(reg, converged=reg.converged and done.converged)
    high = scan.closest_points(Yo + v)[0] - Yo - v if method == "cpd-mm" else np.zeros_like(v)
    return v, high, reg


def _em(steps, start, stop):
    """Run an EM generator of ``(iteration, sigma2)`` or ``(stage, iteration, sigma2)``, yielding the
    fraction done between ``start`` and ``stop`` (the iteration cap counts as the end); its result."""
    while True:
        try:
            item = next(steps)
        except StopIteration as done:
            return done.value
        yield start + (stop - start) * min(1.0, 0.25 + 0.75 * item[-2] / 150.0)


def placed_gap(result: DeformationResult, reference_vertices, scan_vertices, scan_faces) -> float:
    """Median distance from the reference, moved by the found similarity alone (no field), to the
    scan surface, as a share of the reference's RMS radius: how far the two surfaces are apart
    before the field bends one onto the other."""
    from ..geometry.surface import Surface

    y = np.asarray(reference_vertices, dtype=np.float64)
    placed = rigid.apply(y, result.rotation, result.translation, result.scale)
    _, dist, _ = Surface(scan_vertices, scan_faces).closest_points(placed)
    radius = float(np.sqrt(np.mean(np.sum((y - y.mean(axis=0)) ** 2, axis=1))))
    return float(np.median(dist)) / (result.scale * radius)  # scan units over the placed radius


def check_plausible(result: DeformationResult, reference_vertices, scan_vertices, scan_faces) -> float:
    """``placed_gap``, or a NoOverlap (a ValueError) when it exceeds ``MAX_PLACED_GAP``: the field then does not
    describe a face changing its shape but one surface bent onto another (a face onto a sphere
    or a plane: CPD fits it all the same, with a field of 40 mm). Two faces, even of different
    people with expressions, stay within 0.04 (median 2.4 mm for a 64 mm RMS radius); a face
    onto a sphere or plane gives 0.2-0.25."""
    gap = placed_gap(result, reference_vertices, scan_vertices, scan_faces)
    if gap > MAX_PLACED_GAP:
        raise NoOverlap(
            f"the scan does not look like the reference's kind of surface: placed by the found similarity, "
            f"the reference lies a median {100 * gap:.0f} % of its radius from the scan (a face onto a face "
            f"stays under {100 * MAX_PLACED_GAP:.0f} %), so the {float(np.sqrt(np.mean(result.magnitude ** 2))):.1f} mm "
            f"RMS field would bend one shape into another")
    return gap


def _check_bases(bases, points, name):
    b = int(bases)
    if b < 1:
        raise ValueError(f"the number of bases must be at least 1, got {b}")
    if b > len(points):
        raise ValueError(f"{b} bases requested, but the {name} has only {len(points)} vertices")
    return b


def _icp(Y, X, Fx, max_iterations):
    """Rigid ICP of the reference onto the scan surface from a centroid-aligned start, then
    closest-vertex correspondences."""
    from ..geometry.surface import Surface
    from ..registration.icp import partial_icp

    start = (np.eye(3), X.mean(axis=0) - Y.mean(axis=0))
    fit = partial_icp(Y, Surface(X, Fx), 1.0, max_iterations=max_iterations, initial=start)
    moved = rigid.apply(Y, fit.rotation, fit.translation)
    _, corr = cKDTree(X).query(moved)
    return 1.0, fit.rotation, fit.translation, fit.closest, corr, fit.iterations, fit.converged


def _sample(vertices, faces, values, points) -> np.ndarray:
    """Per-vertex ``values`` interpolated at the closest surface point of each of ``points``."""
    from ..geometry.surface import Surface

    closest, _, tri = Surface(vertices, faces).closest_points(points)
    f = faces[tri]
    bary = _barycentric(closest, vertices[f[:, 0]], vertices[f[:, 1]], vertices[f[:, 2]])
    return np.einsum("ij,ijk->ik", bary, values[f])


def transfer_points(points, source_vertices, faces, target_vertices) -> np.ndarray:
    """Points lying on the mesh ``(source_vertices, faces)`` carried to the same barycentric
    position on ``(target_vertices, faces)``, a mesh of the same topology (e.g. the same face
    model with another expression): the true correspondences for evaluating a registration."""
    from ..geometry.surface import Surface

    src = np.asarray(source_vertices, dtype=np.float64)
    tgt = np.asarray(target_vertices, dtype=np.float64)
    if src.shape != tgt.shape:
        raise ValueError(f"source and target meshes differ in size: {src.shape} and {tgt.shape}")
    return _sample(src, np.asarray(faces), tgt, points)


def _barycentric(p, a, b, c) -> np.ndarray:
    """(N, 3) barycentric coordinates of points ``p`` in triangles ``(a, b, c)`` (least squares,
    so points slightly off the plane are projected; degenerate triangles give their first corner)."""
    v0, v1, v2 = b - a, c - a, p - a
    d00 = np.einsum("ij,ij->i", v0, v0)
    d01 = np.einsum("ij,ij->i", v0, v1)
    d11 = np.einsum("ij,ij->i", v1, v1)
    d20 = np.einsum("ij,ij->i", v2, v0)
    d21 = np.einsum("ij,ij->i", v2, v1)
    den = d00 * d11 - d01 * d01
    ok = den > 1e-300
    v = np.where(ok, (d11 * d20 - d01 * d21) / np.where(ok, den, 1.0), 0.0)
    w = np.where(ok, (d00 * d21 - d01 * d20) / np.where(ok, den, 1.0), 0.0)
    return np.stack([1.0 - v - w, v, w], axis=1)
