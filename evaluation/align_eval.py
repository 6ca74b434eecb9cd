"""Robustness evaluation of the alignment on simulated raw scans whose truth is known.

A case is a face (procedural, or from the ICT / Surrey model) with a random identity and
expression, given a head (neck, shoulders, hair cap, ears), turned into a random pose (yaw +-45,
pitch +-30, roll +-30 degrees, +-200 mm), range-scanned (re-meshed, noise, occlusion), then given
holes and spikes. ``evaluate`` aligns every case and measures the nose-tip error (mm) and the
symmetry-plane normal error (degrees, sign included: a normal pointing to the subject's right is
180 degrees off). The tests run a handful of cases, ``benchmarks/align_robustness.py`` 200.

True nose tip: the face's pronasale, its most prominent midline vertex along +z in the face's own
frame (the procedural faces' ``nose_tip``; for the models the same rule applied to each face), moved
by the pose.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..core.face.align import align_face
from ..core.face.synthetic import FaceExpression, random_identity, synthetic_face
from ..core.geometry import rigid
from . import scanner

SOURCES = ("synthetic", "ict", "surrey")


@dataclass(frozen=True)
class AlignCase:
    """One simulated scan and its truth (scan coordinates)."""

    vertices: np.ndarray = field(repr=False)
    faces: np.ndarray = field(repr=False)
    nose_tip: np.ndarray
    normal: np.ndarray  # the face's +x (subject's left) in the scan frame
    source: str
    expression: str
    pose_deg: tuple  # (yaw, pitch, roll) drawn


@dataclass(frozen=True)
class AlignEvaluation:
    """Per-case results; ``failed`` cases (ValueError) count as errors of ``inf``."""

    tip_errors: np.ndarray  # mm
    normal_errors: np.ndarray  # degrees
    seconds: np.ndarray
    failed: np.ndarray  # bool
    messages: tuple
    sources: tuple

    def summary(self) -> dict:
        t, n = self.tip_errors, self.normal_errors
        return {
            "cases": int(len(t)),
            "failed": int(self.failed.sum()),
            "tip_median_mm": float(np.median(t)),
            "tip_p95_mm": float(np.percentile(t, 95)),
            "tip_max_mm": float(np.max(t)),
            "beyond_10mm": int((t > 10.0).sum()),
            "normal_median_deg": float(np.median(n)),
            "normal_p95_deg": float(np.percentile(n, 95)),
            "seconds_median": float(np.median(self.seconds)),
        }


def _pronasale(v: np.ndarray) -> np.ndarray:
    midline = np.abs(v[:, 0]) < 2.0
    near = midline & (np.linalg.norm(v, axis=1) < 20.0)
    pool = np.flatnonzero(near if near.any() else midline)
    return v[pool[np.argmax(v[pool, 2])]]


def _face(source: str, rng: np.random.Generator, models: dict, expression: str, strength: float):
    if source == "synthetic":
        kw = {} if expression == "neutral" else {expression: strength}
        face = synthetic_face(random_identity(rng), FaceExpression(**kw), n_vertices=8000)
        return face.vertices, face.faces, face.nose_tip
    model = models[source]
    expr = None if expression == "neutral" else {expression: strength}
    v, f = model.face(model.random_identity(rng), expr, region="face")
    tip = _pronasale(v)
    return v - tip, f, np.zeros(3)


def make_case(rng: np.random.Generator, source: str = "synthetic", models: dict | None = None,
              spacing: float = 2.0, holes: int | None = None) -> AlignCase:
    """One random case (see the module docstring). ``models`` maps "ict"/"surrey" to loaded
    ``evaluation.face_model.FaceModel`` objects (needed for those sources)."""
    models = models or {}
    if source not in SOURCES:
        raise ValueError(f"source must be one of {SOURCES}, got {source!r}")
    if source != "synthetic" and source not in models:
        raise ValueError(f"make_case: no {source} model loaded")
    expression = str(rng.choice(["neutral", "smile", "surprise", "sad"]))
    v, f, tip = _face(source, rng, models, expression, float(rng.uniform(0.5, 1.0)))
    angles = rng.uniform(-1.0, 1.0, 3) * (45.0, 30.0, 30.0)
    r = (rigid.rotation_about_axis((0, 1, 0), angles[0]) @ rigid.rotation_about_axis((1, 0, 0), angles[1])
         @ rigid.rotation_about_axis((0, 0, 1), angles[2]))
    t = rng.uniform(-200.0, 200.0, 3)
    n_holes = int(rng.integers(0, 4)) if holes is None else holes
    raw = scanner.raw_head_scan(v, f, rng, pose=(r, t), spacing=spacing, noise=float(rng.uniform(0.1, 0.4)),
                                holes=n_holes)
    sv, _ = scanner.add_spikes(raw.vertices, raw.faces, 0.003, rng=rng)
    return AlignCase(vertices=sv, faces=raw.faces, nose_tip=rigid.apply(tip[None], r, t)[0],
                     normal=r[:, 0].copy(), source=source, expression=expression,
                     pose_deg=tuple(float(a) for a in angles))


def make_cases(count: int, rng: np.random.Generator, sources=("synthetic",), models: dict | None = None,
               spacing: float = 2.0) -> list[AlignCase]:
    """``count`` cases cycling through ``sources``."""
    return [make_case(rng, sources[i % len(sources)], models, spacing) for i in range(count)]


def evaluate(cases, **align_kwargs) -> AlignEvaluation:
    """Align every case with ``align_face`` and measure it against the truth."""
    tips, normals, secs, failed, messages = [], [], [], [], []
    for case in cases:
        start = time.perf_counter()
        try:
            a = align_face(case.vertices, case.faces, **align_kwargs)
        except ValueError as exc:
            secs.append(time.perf_counter() - start)
            tips.append(np.inf)
            normals.append(180.0)
            failed.append(True)
            messages.append(str(exc))
            continue
        secs.append(time.perf_counter() - start)
        tips.append(float(np.linalg.norm(a.nose_tip - case.nose_tip)))
        cos = float(np.clip(a.plane_normal @ case.normal, -1.0, 1.0))
        normals.append(float(np.degrees(np.arccos(cos))))
        failed.append(False)
        messages.append("")
    return AlignEvaluation(
        tip_errors=np.array(tips), normal_errors=np.array(normals), seconds=np.array(secs),
        failed=np.array(failed), messages=tuple(messages), sources=tuple(c.source for c in cases),
    )
