"""1:N face recognition by partial-ICP matching: gallery, probe x gallery scores, p-rate sweeps.

A probe's dissimilarity to a gallery face is the final registration error E of partial ICP that
maps the probe's points onto the gallery face's surface (lower = better). Each gallery surface is
indexed once (``Surface``) and reused for every probe.

A ``Scoring`` says how one score column is made: the p-rate ICP trims with, and which final
pair distances E is taken from (the pairs ICP kept, the best fraction of all pairs, or the single
best pair - the paper's "extreme instance" that runs ICP on all pairs). Several scorings that share
a p-rate share one ICP run per probe/gallery pair, so the paper's sweep (12 p-rates plus the single
pair) costs 12 ICP runs per pair, and any number of extra score rates cost nothing.

The paper starts every run from the canonical alignment (``warm_start=False``). With
``warm_start=True`` the p-rates of one pair run from the largest down, each starting from the
previous one's result (its transform, and its final closest points without a coarse start:
``partial_icp``'s warm start): a continuation that needs about a third of the iterations and, at low
p-rates, ends in lower minima than a cold start (the trimmed error has more local minima the
fewer pairs it keeps). "auto" always starts cold.

Identification runs in a process pool (``Matcher(gallery, workers=N)``): the gallery surfaces go
to each worker once, when the worker starts; a task ships one probe and a slice of gallery
indices. ``workers=1`` computes in-process without a pool.
"""

from __future__ import annotations

import math
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field

import numpy as np

from ..geometry.depth_image import DepthGrid, depth_image, sample_depth
from ..geometry.mesh import as_points
from ..geometry.surface import Surface
from ..parallel import pool_context
from ..registration.depth_registration import depth_stack, register_to_depth
from ..registration.icp import STATUSES, partial_icp
from ..registration.point_order import canonical_order
from ..registration.trim import DEFAULT_P_RATE, check_p_rate, kept_count, trimmed_rms

DEPTH_GRID = DepthGrid(-70.0, 70.0, -70.0, 110.0, 2.0)  # the crop ellipse with 10 mm to spare
PAPER_P_RATES = (0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 0.95, 1.0)
SINGLE_PAIR = "single"  # score_rate: E from the single best pair
OVERLAP_MM = 2.0  # a probe point this close to the gallery surface at the final pose overlaps it
# A probe overlapping no gallery face by this share is not a face (or not in the gallery's frame).
# Measured with p = 0.5: ICT faces of other people, smiling or surprised, overlap 0.44-0.66 (the
# same person 0.72-1.0); a sphere or a plane 0.03-0.13 (procedural gallery faces).
MIN_FACE_OVERLAP = 0.25


def as_probe(points, name: str = "probe") -> np.ndarray:
    """Probe points as a finite (N, 3) float64 array with N >= 3 (a rigid fit needs three)."""
    return as_points(points, name, min_count=3)


def rate_rms(distances: np.ndarray, rate) -> float:
    """RMS of the best ``rate`` fraction of ``distances`` (the count ``partial_icp`` uses for its
    ``score_rate``, ``core.registration.trim``); ``SINGLE_PAIR`` -> the smallest distance."""
    d = np.asarray(distances, dtype=np.float64).ravel()
    if len(d) == 0:
        raise ValueError("rate_rms needs at least one distance, got none")
    if not np.isfinite(d).all():
        raise ValueError("rate_rms needs finite distances (NaN or infinite given)")
    if rate == SINGLE_PAIR:
        return float(d.min())
    rate = check_p_rate(rate, "rate")
    if rate == "auto":
        raise ValueError("rate_rms needs a rate in (0, 1] or SINGLE_PAIR, got 'auto'")
    return trimmed_rms(d, kept_count(rate, len(d), at_least=1))


@dataclass(frozen=True)
class Scoring:
    """One way to turn a partial-ICP match into a score.

    ``p_rate``: fraction of pairs ICP keeps each iteration (or "auto"). ``score_rate``: None ->
    E is the ICP's own RMS over the pairs it kept; a fraction -> RMS of that best fraction of the
    final pair distances; ``SINGLE_PAIR`` -> the smallest final pair distance.
    """

    p_rate: float | str = DEFAULT_P_RATE
    score_rate: float | str | None = None

    def __post_init__(self):
        object.__setattr__(self, "p_rate", check_p_rate(self.p_rate))
        if self.score_rate not in (None, SINGLE_PAIR):
            object.__setattr__(self, "score_rate", check_p_rate(self.score_rate, "score_rate", auto=False))

    @property
    def label(self) -> str:
        base = "p=auto" if self.p_rate == "auto" else f"p={self.p_rate:g}"
        if self.score_rate is None:
            return base
        if self.score_rate == SINGLE_PAIR:
            return "single pair" if self.p_rate == 1.0 else f"{base}, single pair"
        return f"{base}, E from best {self.score_rate:g}"

    def score(self, result) -> float:
        if self.score_rate is None:
            return float(result.rms)
        return rate_rms(result.distances, self.score_rate)


def paper_sweep() -> tuple[Scoring, ...]:
    """The paper's sweep: the 12 p-rates, then ICP on all pairs with E from the single best pair."""
    return tuple(Scoring(p) for p in PAPER_P_RATES) + (Scoring(1.0, SINGLE_PAIR),)


class Gallery:
    """Enrolled faces: names, identity labels and one ``Surface`` index per face, built once."""

    def __init__(self, meshes, names=None, labels=None):
        meshes = list(meshes)
        if not meshes:
            raise ValueError("the gallery is empty: enrol at least one face")
        self.names = tuple(str(n) for n in (names if names is not None else range(len(meshes))))
        self.labels = np.asarray(labels if labels is not None else self.names)
        if len(self.names) != len(meshes) or len(self.labels) != len(meshes):
            raise ValueError(f"{len(meshes)} gallery meshes but {len(self.names)} names / {len(self.labels)} labels")
        self.surfaces = tuple(Surface(v, f) for v, f in meshes)
        self._depth = None

    def __len__(self) -> int:
        return len(self.surfaces)

    @property
    def depth(self) -> np.ndarray:
        """(G, H, W, 3) float32 depth images of the faces on ``DEPTH_GRID`` with their slopes
        (``core.registration.depth_registration.depth_stack``; NaN off the face), made on first use: the
        pruning stages read them."""
        if self._depth is None:
            images = np.stack([depth_image(s.vertices, s.faces, DEPTH_GRID) for s in self.surfaces])
            self._depth = depth_stack(images, DEPTH_GRID)
        return self._depth

    def prefilter_scores(self, probe, p_rate, indices=None) -> np.ndarray:
        """Trimmed RMS height of the probe points above each face's depth image, as they lie (no
        registration; points off a face count as infinitely far); ``"auto"`` trims at 0.5.
        (G,), or (len(indices),) for the faces ``indices``."""
        p = as_probe(probe)
        images = self.depth[..., 0] if indices is None else self.depth[indices, ..., 0]
        heights = np.abs(p[:, 2] - sample_depth(images, DEPTH_GRID, p))
        heights[np.isnan(heights)] = np.inf
        with np.errstate(invalid="ignore"):
            return trimmed_rms(heights, kept_count(_trim(p_rate), len(p), at_least=1))

    def registered_scores(self, probe, p_rate, indices, iterations: int = 4) -> np.ndarray:
        """(len(indices),) trimmed RMS distance after registering the probe points onto the depth
        images of the faces ``indices`` (``core.registration.depth_registration``, all faces in one batch)."""
        fit = register_to_depth(as_probe(probe), self.depth[indices], DEPTH_GRID, _trim(p_rate), iterations)
        return fit.rms


def _trim(p_rate) -> float:
    """The kept fraction the depth stages use: the p-rate, or 0.5 for "auto"."""
    return 0.5 if p_rate == "auto" else float(p_rate)


def match_scores(probe: np.ndarray, surfaces, scorings, icp_options=None, warm_start: bool = False,
                 details: bool = False):
    """(len(scorings), len(surfaces)) scores of one probe against each surface.

    One ``partial_icp`` run per distinct p-rate and surface; every scoring with that p-rate reads
    its E from that run. ``warm_start``: see the module docstring. ``details``: also return the
    run's status (index into ``core.registration.icp.STATUSES``, int8), its kept share of the pairs and its
    overlap (share of probe points within ``OVERLAP_MM`` of the surface), each of the same shape.
    The kept pairs steer at every p-rate unless ``icp_options`` say otherwise (``steer``; faces that
    differ in expression: the pose is E's minimum, as the paper's partial ICP).
    """
    icp_options = {"steer": "kept", **(icp_options or {})}
    first_initial = icp_options.pop("initial", None)
    out = np.empty((len(scorings), len(surfaces)))
    status = np.empty(out.shape, dtype=np.int8)
    kept, overlap = np.empty(out.shape), np.empty(out.shape)
    by_rate: dict = {}
    for k, s in enumerate(scorings):
        by_rate.setdefault(s.p_rate, []).append(k)
    rates = sorted(by_rate, key=lambda p: -1.0 if p == "auto" else p, reverse=True)
    for j, surface in enumerate(surfaces):
        initial = first_initial
        for p_rate in rates:
            start = first_initial if p_rate == "auto" else initial
            result = partial_icp(probe, surface, p_rate=p_rate, initial=start, **icp_options)
            if warm_start and p_rate != "auto":
                initial = result  # its pose and its final closest points (partial_icp's warm start)
            for k in by_rate[p_rate]:
                out[k, j] = scorings[k].score(result)
                status[k, j] = STATUSES.index(result.status)
                kept[k, j] = result.p_rate_used
                overlap[k, j] = float(np.mean(result.distances <= OVERLAP_MM))
    return (out, status, kept, overlap) if details else out


# --- process pool ----------------------------------------------------------------------------

_WORKER_SURFACES: tuple = ()


def _init_worker(surfaces):
    global _WORKER_SURFACES
    _WORKER_SURFACES = surfaces


def _worker_ready() -> int:
    return len(_WORKER_SURFACES)


def _worker_block(probe, indices, scorings, icp_options, warm_start, details=False):
    return match_scores(probe, [_WORKER_SURFACES[i] for i in indices], scorings, icp_options, warm_start, details)


@dataclass(frozen=True)
class Ranking:
    """One probe's gallery ranking.

    ``scores`` (G,) in gallery order (lower = better); ``stage`` (G,) which stage of a pruned
    ranking scored each entry (``FULL`` for all without pruning); ``order`` (G,) gallery indices
    best first: fully matched entries by score, then the registered ones, then the prefiltered ones;
    ``seconds`` wall time. Of each fully matched entry (NaN / -1 for the others): ``status`` (G,)
    index into ``core.registration.icp.STATUSES``, ``kept`` (G,) the kept share of the pairs, ``overlap`` (G,)
    the share of probe points within ``OVERLAP_MM`` of that face at the final pose.
    """

    scores: np.ndarray
    stage: np.ndarray
    order: np.ndarray
    seconds: float
    status: np.ndarray | None = None
    kept: np.ndarray | None = None
    overlap: np.ndarray | None = None

    def status_name(self, j: int) -> str | None:
        """"converged", "max_iterations", "no_overlap", or None when entry ``j`` was not matched."""
        return None if self.status is None or self.status[j] < 0 else STATUSES[int(self.status[j])]

    @property
    def not_a_face(self) -> bool:
        """True when the probe overlaps none of the matched gallery faces (all ``no_overlap``, or
        under ``MIN_FACE_OVERLAP`` of its points near each): a sphere or a plane, not a face."""
        if self.status is None:
            return False
        matched = self.status >= 0
        if not matched.any():
            return False
        none = np.all(self.status[matched] == STATUSES.index("no_overlap"))
        return bool(none or np.max(self.overlap[matched]) < MIN_FACE_OVERLAP)

    @property
    def best(self) -> int:
        return int(self.order[0])

    @property
    def refined(self) -> np.ndarray:
        """(G,) bool: entries scored by the full match."""
        return self.stage == FULL


PREFILTER, REGISTERED, FULL = 0, 1, 2


@dataclass(frozen=True)
class Pruning:
    """Three-stage ranking for large galleries; the final scores are those of the exhaustive ranking.

    1. Prefilter, every gallery face: the trimmed RMS (the scoring's p-rate; 0.5 with "auto") of
       ``points`` probe points' heights above the face's depth image as they lie.
    2. Registered, the ``shortlist`` best: the same trimmed RMS after ``iterations`` steps of
       depth-image registration (``core.registration.depth_registration``), every face in one numpy batch.
    3. Full, the ``candidates`` best of those: exact partial ICP, as without pruning.
    Each count is ``max(minimum, ceil(fraction * G))``. Stages 1-2 use a fixed random subset of
    ``points`` probe points (drawn from them in ``canonical_order``, so the same for any order of
    them) and the gallery's depth images (made once per gallery).
    """

    shortlist: tuple = (100, 0.15)  # (minimum, fraction of the gallery)
    candidates: tuple = (4, 0.004)
    points: int = 300
    iterations: int = 4

    def counts(self, gallery_size: int) -> tuple[int, int]:
        def n(spec):
            return min(gallery_size, max(int(spec[0]), math.ceil(float(spec[1]) * gallery_size)))

        return n(self.shortlist), min(n(self.candidates), n(self.shortlist))


@dataclass
class Matcher:
    """Scores probes against a gallery, in-process (``workers=1``) or in a process pool.

    Use as a context manager so the pool (created on first use) is shut down. ``icp_options`` go
    to ``partial_icp`` (e.g. ``step``, ``max_iterations``, ``tolerance``); ``warm_start`` chains the
    p-rates of a pair (module docstring).
    """

    gallery: Gallery
    workers: int = 1
    icp_options: dict = field(default_factory=dict)
    warm_start: bool = False
    _pool: ProcessPoolExecutor | None = field(default=None, init=False, repr=False)

    def __post_init__(self):
        if int(self.workers) < 1:
            raise ValueError(f"workers must be >= 1, got {self.workers}")
        self.workers = int(self.workers)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def close(self):
        if self._pool is not None:
            self._pool.shutdown(cancel_futures=True)
            self._pool = None

    def start(self) -> "Matcher":
        """Start the worker processes now (they start on first use otherwise), so timing a
        ranking does not include the pool start-up; the gallery is in every worker afterwards."""
        if self.workers > 1:
            pool = self._get_pool()
            for fut in [pool.submit(_worker_ready) for _ in range(self.workers)]:
                fut.result()
        return self

    def _get_pool(self) -> ProcessPoolExecutor:
        if self._pool is None:
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers, mp_context=pool_context(),
                initializer=_init_worker, initargs=(self.gallery.surfaces,),
            )
        return self._pool

    def iter_blocks(self, probes, scorings, indices=None, icp_options=None, chunk: int | None = None,
                    details: bool = False):
        """Yield ``(probe_index, gallery_indices, block (K, len))`` as blocks finish.

        ``indices`` restricts the gallery (default: all of it); ``chunk`` gallery faces per task
        (default: about 4 tasks per worker and probe; 1 in-process so progress is smooth).
        ``details``: the block is ``match_scores``'s tuple (scores, status, kept, overlap).
        """
        probes = [as_probe(p, f"probe {i}") for i, p in enumerate(probes)]
        scorings = tuple(scorings)
        if not scorings:
            raise ValueError("no scorings given")
        options = {**self.icp_options, **(icp_options or {})}
        idx = np.arange(len(self.gallery)) if indices is None else np.asarray(indices, dtype=np.int64)
        if chunk is None:
            chunk = 1 if self.workers == 1 else max(1, math.ceil(len(idx) / (4 * self.workers)))
        slices = [idx[s:s + chunk] for s in range(0, len(idx), chunk)]
        if self.workers == 1:
            surfaces = self.gallery.surfaces
            for i, probe in enumerate(probes):
                for sl in slices:
                    yield i, sl, match_scores(probe, [surfaces[j] for j in sl], scorings, options, self.warm_start,
                                              details)
            return
        pool = self._get_pool()
        futures = {pool.submit(_worker_block, probe, sl, scorings, options, self.warm_start, details): (i, sl)
                   for i, probe in enumerate(probes) for sl in slices}
        try:
            from concurrent.futures import as_completed

            for fut in as_completed(futures):
                i, sl = futures[fut]
                yield i, sl, fut.result()
        finally:
            for fut in futures:
                fut.cancel()

    def scores(self, probes, scorings, icp_options=None) -> np.ndarray:
        """(K, P, G) score tensor: scoring k, probe i, gallery face j."""
        probes = list(probes)
        scorings = tuple(scorings)
        out = np.full((len(scorings), len(probes), len(self.gallery)), np.nan)
        for i, sl, block in self.iter_blocks(probes, scorings, icp_options=icp_options):
            out[:, i, sl] = block
        return out

    def rank(self, probe, scoring: Scoring = Scoring(), pruning: Pruning | None = None) -> Ranking:
        """Rank the gallery for one probe, exhaustively or with ``pruning`` (see ``Pruning``)."""
        start = time.perf_counter()
        probe = as_probe(probe)
        g = len(self.gallery)
        stage = np.full(g, FULL, dtype=np.int8)
        status = np.full(g, -1, dtype=np.int8)
        kept, overlap = np.full(g, np.nan), np.full(g, np.nan)
        shortlist, candidates = pruning.counts(g) if pruning is not None else (g, g)
        best = np.arange(g)
        if candidates < g:
            # a fixed random draw from the points in canonical order: the same subset for any point order
            ordered = probe[canonical_order(probe)]
            subset = ordered[np.random.default_rng(0).permutation(len(probe))[: max(3, pruning.points)]]
            scores = self.gallery.prefilter_scores(subset, scoring.p_rate)
            stage[:] = PREFILTER
            short = np.argsort(scores, kind="stable")[:shortlist]
            scores[short] = self.gallery.registered_scores(subset, scoring.p_rate, short, pruning.iterations)
            stage[short] = REGISTERED
            best = short[np.argsort(scores[short], kind="stable")[:candidates]]
            stage[best] = FULL
        else:
            scores = np.full(g, np.nan)
        for _, sl, (block, st, kp, ov) in self.iter_blocks([probe], [scoring], indices=best, details=True):
            scores[sl], status[sl], kept[sl], overlap[sl] = block[0], st[0], kp[0], ov[0]
        order = np.lexsort((scores, -stage))
        return Ranking(scores=scores, stage=stage, order=order, seconds=time.perf_counter() - start,
                       status=status, kept=kept, overlap=overlap)


PREPARE_MODES = ("none", "align", "align+crop")
PREPARE_VERTICES = 2000  # the paper simplifies every cropped face to about this many vertices


def prepare_face(vertices, faces, mode: str = "align+crop",
                 target_vertices: int | None = PREPARE_VERTICES) -> tuple[np.ndarray, np.ndarray]:
    """A face mesh made ready for matching, as the paper prepares its data.

    ``"none"``: as given (already in the canonical frame); ``"align"``: moved to the canonical
    frame by ``core.face.align.align_face``; ``"align+crop"``: then cut to the elliptical cylinder by
    ``core.face.crop.crop_face`` and simplified to about ``target_vertices`` (``core.geometry.simplify``;
    None or 0 keeps the scanner's resolution): every face at one resolution, and a comparison costs
    what ~2,000 points cost, not what a 30k-point scan does. ValueError when no face is found.
    """
    if mode not in PREPARE_MODES:
        raise ValueError(f"prepare mode must be one of {PREPARE_MODES}, got {mode!r}")
    if target_vertices is not None and (not float(target_vertices).is_integer() or target_vertices < 0):
        raise ValueError(f"target_vertices must be a whole number >= 0 (0: no simplification), got {target_vertices}")
    if mode == "none":
        return np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64)
    from ..face.align import align_face
    from ..face.crop import crop_face
    from ..geometry import rigid

    alignment = align_face(vertices, faces)
    if mode == "align":
        return rigid.apply(vertices, alignment.rotation, alignment.translation), np.asarray(faces, dtype=np.int64)
    crop = crop_face(vertices, faces, alignment)
    if not target_vertices or len(crop.vertices) <= target_vertices:
        return crop.vertices, crop.faces
    from ..geometry.simplify import simplify

    simple = simplify(crop.vertices, crop.faces, int(target_vertices))
    return simple.vertices, simple.faces
