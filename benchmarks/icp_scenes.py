"""Unequal-coverage scenes for ``benchmarks/icp.py``: a range scan as the reference, samples of the
whole face as the probe, as every real pair of scans is.

Reference: what the virtual range scanner (``evaluation.scanner.range_scan``, 1.5 mm pitch) sees of a
model face (``../shared/data``, the face region) from a view turned 15 deg about the vertical axis
and 10 deg about the horizontal one: the sides of the nose, under the chin and the far cheek are
missing. Probe: N points sampled uniformly by area on the model face's whole surface (not on the
scan's vertices), 0.1 mm Gaussian noise. Variant "partial": the reference also lacks the near
cheek (scan triangles reaching more than 45 mm to the far side), the probe lacks the forehead (above 60 mm), and
5 % of the probe are outliers lifted 5-25 mm off the surface along its normal. The probe starts
5 deg (random axis through the nose tip) and 5 mm (random direction) off the truth.

Splits (see ``SPLITS``; scene ``i`` is identity seed ``first_seed + i``): "development", the ICT model
with identity seeds 0, 1, 2 ..., is what the method was tuned on; "development-surrey", the Surrey
model with identity seeds 10, 11 ... and the ICT view, is where the coarser model's scans were
studied; "held-out", the Surrey model with identity seeds 100, 101 ... and the view turned the other
way, was run only for the report (scene 8's 20k p = 1 run, 25 deg off, was then looked at: the
far-off steering's X84 rule came from it and was checked on the development splits);
"held-out-ict", the ICT model with identity seeds 200, 201 ... and that view, was first run
after that change. Scenes 20-39 of both held-out splits (``benchmarks/icp.py --first-scene 20``)
were first run after the automatic overlap's default steering changed to the inliers.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from facerecon.core.geometry import rigid
from facerecon.core.geometry.mesh import submesh, vertex_normals
from facerecon.evaluation.face_model import load_face_model
from facerecon.evaluation.probes import sample_surface
from facerecon.evaluation.scanner import range_scan

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"
MODELS = {"ict": SHARED / "ict_face_model", "surrey": SHARED / "surrey_face_model"}
SPLITS = {
    "development": {"model": "ict", "first_seed": 0, "yaw": 15.0},
    "development-surrey": {"model": "surrey", "first_seed": 10, "yaw": 15.0},
    "held-out": {"model": "surrey", "first_seed": 100, "yaw": -15.0},
    "held-out-ict": {"model": "ict", "first_seed": 200, "yaw": -15.0},
}
START_DEG, START_MM = 5.0, 5.0
NOISE = 0.1
SPACING = 1.5
CHEEK, FOREHEAD = 45.0, 60.0  # mm from the nose tip: the partial scene's cuts


@dataclass(frozen=True)
class Scene:
    """One scene: ``probe`` (N, 3) already moved off the truth; (``rotation``, ``translation``)
    maps it back. ``reference`` = (vertices, faces) of the range scan."""

    name: str
    probe: np.ndarray
    reference: tuple
    rotation: np.ndarray
    translation: np.ndarray
    p_rate: float  # the fixed p-rate below 1 for this scene: about its overlap (0.8 clean, 0.7 partial)
    on_face: np.ndarray = None  # (N, 3) the probe's points at the true pose before the noise (outliers lifted)
    face_normals: np.ndarray = None  # (N, 3) the model face's normal under each of them
    outlier: np.ndarray = None  # (N,) bool: lifted off the face


_models: dict = {}


def _model(name):
    if name not in _models:
        _models[name] = load_face_model(MODELS[name])
    return _models[name]


def available() -> bool:
    return all(p.exists() for p in MODELS.values())


def lift_outliers(points, tri, vertices, faces, count, rng):
    """``points`` (sampled on ``faces``' triangles ``tri``) with the first ``count`` lifted 5-25 mm
    off the surface along its normal (a scan's stray points)."""
    normals = vertex_normals(vertices, faces)[faces[tri[:count], 0]]
    lifted = points.copy()
    lifted[:count] += normals * rng.uniform(5.0, 25.0, size=(count, 1))
    return lifted


def noisy_start(points, rng):
    """``(probe, true rotation, true translation)``: ``points`` with ``NOISE`` mm of noise, moved
    ``START_DEG`` about a random axis and ``START_MM`` in a random direction off the truth (the
    probe's true pose maps it back onto ``points``)."""
    noisy = points + rng.normal(scale=NOISE, size=points.shape)
    r_true = rigid.rotation_about_axis(rng.normal(size=3), START_DEG)
    direction = rng.normal(size=3)
    t_true = START_MM * direction / np.linalg.norm(direction)
    return rigid.apply(noisy, *rigid.invert(r_true, t_true)), r_true, t_true


def make_scene(kind: str, size: int, split: str, index: int) -> Scene:
    """Scene ``index`` (0, 1, 2 ...: one identity each) of ``kind`` "clean" or "partial"."""
    spec = SPLITS[split]
    seed = spec["first_seed"] + index
    model = _model(spec["model"])
    v, f = model.face(model.random_identity(np.random.default_rng(seed)), None, region="face")
    rng = np.random.default_rng([seed, size, 0 if kind == "clean" else 1])
    view = rigid.apply(np.array([0.0, 0.0, -1.0]),
                       rigid.rotation_about_axis((0, 1, 0), spec["yaw"]) @ rigid.rotation_about_axis((1, 0, 0), 10.0),
                       np.zeros(3))
    rv, rf = range_scan(v, f, view_direction=view, spacing=SPACING)
    points, tri = sample_surface(v, f, size if kind == "clean" else int(size * 1.4), rng)
    p_rate, n_out = 0.8, 0
    if kind == "partial":
        side = -np.sign(spec["yaw"])  # the far cheek, which the scan has only in part
        keep = ~(side * rv[rf].max(axis=1)[:, 0] > CHEEK)
        rv, rf, _ = submesh(rv, rf, keep)
        below = points[:, 1] < FOREHEAD
        points, tri = points[below][:size], tri[below][:size]
        n_out = int(round(0.05 * len(points)))
        points = lift_outliers(points, tri, v, f, n_out, rng)
        p_rate = 0.7
    outlier = np.arange(len(points)) < n_out
    on_face = points
    probe, r_true, t_true = noisy_start(points, rng)
    cross = np.cross(v[f[tri, 1]] - v[f[tri, 0]], v[f[tri, 2]] - v[f[tri, 0]])
    return Scene(f"{kind} {split} {spec['model']} seed {seed}", probe, (rv, rf), r_true, t_true, p_rate,
                 on_face, cross / np.linalg.norm(cross, axis=1)[:, None], outlier)
