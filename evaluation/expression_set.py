"""The partial-ICP paper's expression protocol, and a database like its ZJU-3DFED made from a face model.

Protocol (Wang et al. 2006, sec. 4.1): each subject has scans labelled neutral, smile, surprise or sad; the
gallery holds one neutral scan per subject (here: the lowest-numbered neutral take); every other
scan is a probe, grouped into one probe set per expression plus the "whole" set of all probes.

``generate_expression_set`` builds the paper's 40 subjects x 9 scans (3 neutral, 2 smile,
2 surprise, 2 sad) from a statistical face model (``evaluation.face_model``): a random identity per
subject, each expression class at a random strength in [0.6, 1.0], a small random head pose, then
a virtual range scan (``evaluation.scanner``) with a randomly shifted pixel grid and 0.1-0.2 mm noise,
so no two scans share vertices. Each scan is then prepared as the paper prepares its data:
``prepare="align"`` runs the automatic canonical alignment (``core.face.align``) and the elliptical
crop (``core.face.crop``); ``prepare="truth"`` instead places the scan in the canonical frame built from
the model's true landmarks (nose tip, nasion as the nose base, the model's symmetry normal) moved by
a small random error, which separates recognition from alignment. A scan whose automatic alignment
fails is placed by the truth frame and says so in ``Scan.prepared_by``.

The scanner's pixel pitch sets the resolution: 2.75 mm gives about 2,000 vertices inside the
crop, the paper's size after simplification.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import numpy as np

from ..core.face.align import align_face
from ..core.face.crop import crop_face
from ..core.face.frame import canonical_frame
from ..core.geometry import rigid
from .scanner import random_pose, range_scan

EXPRESSIONS = ("neutral", "smile", "surprise", "sad")
PAPER_TAKES = {"neutral": 3, "smile": 2, "surprise": 2, "sad": 2}
PROBE_SETS = ("smile", "surprise", "sad", "neutral", "whole")


_NAME = re.compile(r"^(?P<subject>[^_]+)_(?P<expression>[A-Za-z]+)_(?P<take>\d+)$")


def parse_scan_name(stem: str) -> tuple[str, str, int]:
    """``(subject, expression, take)`` from a file stem ``SUBJECT_EXPRESSION_TAKE``, e.g.
    ``s07_smile_2`` or ``anna-b_neutral_1`` (subject without underscores, expression letters only,
    lower-cased; take a number). ValueError for any other name."""
    m = _NAME.match(stem)
    if m is None:
        raise ValueError(
            f"scan name {stem!r} does not follow SUBJECT_EXPRESSION_TAKE (e.g. s07_smile_2)")
    return m["subject"], m["expression"].lower(), int(m["take"])


@dataclass(frozen=True)
class Protocol:
    """Gallery and probe sets as indices into a list of scans."""

    gallery: np.ndarray  # (S,) one neutral scan per subject
    probe_sets: dict  # name -> (n,) scan indices; "whole" = every scan not in the gallery


def protocol(subjects, expressions, takes) -> Protocol:
    """The paper's split of labelled scans (three parallel sequences).

    The gallery scan of a subject is its neutral scan with the lowest take; ValueError when a
    subject has no neutral scan or no scans at all are given.
    """
    subjects = np.asarray(subjects)
    expressions = np.asarray(expressions)
    takes = np.asarray(takes)
    if len(subjects) == 0:
        raise ValueError("no scans given")
    if not (len(subjects) == len(expressions) == len(takes)):
        raise ValueError("subjects, expressions and takes must have the same length")
    gallery = []
    for s in dict.fromkeys(subjects.tolist()):
        neutral = np.flatnonzero((subjects == s) & (expressions == "neutral"))
        if neutral.size == 0:
            raise ValueError(f"subject {s!r} has no neutral scan for the gallery")
        gallery.append(int(neutral[np.argmin(takes[neutral])]))
    gallery = np.array(gallery)
    probes = np.setdiff1d(np.arange(len(subjects)), gallery)
    sets = {}
    for name in PROBE_SETS[:-1]:
        members = probes[expressions[probes] == name]
        if members.size:
            sets[name] = members
    for name in sorted(set(expressions[probes].tolist()) - set(EXPRESSIONS)):
        sets[name] = probes[expressions[probes] == name]
    sets["whole"] = probes
    return Protocol(gallery=gallery, probe_sets=sets)


@dataclass(frozen=True)
class Scan:
    """One prepared scan: canonical-frame, cropped ``vertices``/``faces``, and its labels."""

    subject: int
    expression: str
    take: int
    strength: float  # expression strength (0 for neutral)
    vertices: np.ndarray = field(repr=False)
    faces: np.ndarray = field(repr=False)
    prepared_by: str  # "align", "truth" or "truth (alignment failed: ...)"

    @property
    def name(self) -> str:
        return f"s{self.subject:02d}_{self.expression}_{self.take}"


@dataclass(frozen=True)
class ScanSettings:
    """How scans are made: pixel pitch (mm), noise range (mm), pose ranges (deg, mm), expression
    strength range, the truth-frame error (deg, mm) used by ``prepare="truth"``, and
    ``identity_scale``, a factor on every identity coefficient: below 1 the subjects look more
    alike (a harder gallery from few subjects), 1 is the model's own spread of people."""

    identity_scale: float = 1.0
    spacing: float = 2.75
    noise: tuple = (0.1, 0.2)
    pose_degrees: float = 5.0
    pose_mm: float = 5.0
    strength: tuple = (0.6, 1.0)
    truth_error: tuple = (1.0, 1.0)


def _truth_frame(model, identity, expression, rng, settings: ScanSettings):
    """Canonical frame of a model face (in the face's own, unposed frame) from its true landmarks,
    moved by a random error of up to ``truth_error`` degrees / mm. The nose base is the nasion
    (Multi-PIE landmark 27) where the model has landmarks, else 40 mm up and 20 mm back."""
    whole, _ = model.face(identity, expression)  # full vertex order: landmark ids apply
    tip = whole[model.nose_tip_index]
    base = whole[model.landmarks68[27]] if model.landmarks68 is not None else tip + (0.0, 40.0, -20.0)
    r, t = canonical_frame(tip, base, (1.0, 0.0, 0.0), (0.0, 0.0, 1.0))
    deg, mm = settings.truth_error
    er, et = rigid.random_rotation(rng, deg), rng.uniform(-mm, mm, 3)
    return rigid.compose(er, et, r, t)


def make_scan(model, identity, expression: str, strength: float, rng, prepare: str = "align",
              settings: ScanSettings = ScanSettings()):
    """One prepared scan ``(vertices, faces, prepared_by)`` of a model face; see the module doc."""
    if prepare not in ("align", "truth"):
        raise ValueError(f"prepare must be 'align' or 'truth', got {prepare!r}")
    expr = None if expression == "neutral" else {expression: float(strength)}
    v, f = model.face(identity, expr, region="face")
    pose_r, pose_t = random_pose(rng, settings.pose_degrees, settings.pose_degrees, settings.pose_degrees,
                                 settings.pose_mm)
    sv, sf = range_scan(rigid.apply(v, pose_r, pose_t), f, spacing=settings.spacing,
                        noise=rng.uniform(*settings.noise), rng=rng,
                        offset=rng.uniform(0.0, settings.spacing, 2))
    truth = rigid.compose(*_truth_frame(model, identity, expr, rng, settings), *rigid.invert(pose_r, pose_t))
    how = "truth"
    if prepare == "align":
        try:
            alignment = align_face(sv, sf)
            frame = (alignment.rotation, alignment.translation)
            how = "align"
        except ValueError as exc:
            frame, how = truth, f"truth (alignment failed: {exc})"
    else:
        frame = truth
    crop = crop_face(rigid.apply(sv, *frame), sf)
    return crop.vertices, crop.faces, how


_WORKER_MODEL = None


def _init_worker(model):
    global _WORKER_MODEL
    _WORKER_MODEL = model


def _scan_job(job, model=None):
    seed, subject, expression, take, prepare, settings = job
    model = _WORKER_MODEL if model is None else model
    identity = settings.identity_scale * model.random_identity(np.random.default_rng([seed, subject]))
    code = EXPRESSIONS.index(expression) if expression in EXPRESSIONS else len(EXPRESSIONS)
    rng = np.random.default_rng([seed, subject, code, take])
    strength = 0.0 if expression == "neutral" else float(rng.uniform(*settings.strength))
    v, f, how = make_scan(model, identity, expression, strength, rng, prepare, settings)
    return Scan(subject, expression, take, strength, v, f, how)


def generate_expression_set(model, subjects: int = 40, takes=None, *, seed: int = 0, prepare: str = "align",
                            settings: ScanSettings = ScanSettings(), workers: int = 1, progress=None):
    """``subjects`` x sum(takes) prepared scans (default: the paper's 40 x 9), reproducible from ``seed``.

    ``takes`` maps expression -> number of scans (default ``PAPER_TAKES``). Every scan has its own
    random stream, so the set does not depend on ``workers`` (process pool size; the model goes
    to each worker once). ``progress`` is called with (done, total) after each scan.
    """
    takes = dict(PAPER_TAKES if takes is None else takes)
    if subjects < 1:
        raise ValueError(f"subjects must be >= 1, got {subjects}")
    if takes.get("neutral", 0) < 1:
        raise ValueError("every subject needs at least one neutral scan (the gallery)")
    unknown = set(takes) - set(model.classes) - {"neutral"}
    if unknown:
        raise ValueError(f"unknown expressions {sorted(unknown)}; the model has {sorted(model.classes)}")
    jobs = [(seed, s, e, k, prepare, settings)
            for s in range(subjects) for e, n in takes.items() for k in range(1, n + 1)]
    scans = []
    pool = None
    if workers == 1:
        results = (_scan_job(job, model) for job in jobs)
    else:
        from concurrent.futures import ProcessPoolExecutor

        from ..core.parallel import pool_context

        pool = ProcessPoolExecutor(max_workers=workers, mp_context=pool_context(),
                                   initializer=_init_worker, initargs=(model,))
        results = pool.map(_scan_job, jobs, chunksize=2)
    try:
        for scan in results:
            scans.append(scan)
            if progress is not None:
                progress(len(scans), len(jobs))
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)
    return tuple(scans)
