"""The rendered scenes of the photo-depth benchmark: a development split and a held-out split.

Each split has its own seed, light angles and framings, written down here, so what was looked at
while tuning (``development``) stays apart from what is reported (``held-out``). A scene is a
model face (ICT head with ears, neck and eyeballs, or a Surrey face), a random identity (all modes
N(0, 1)), neutral / smile / sad at a random strength, a skin albedo with brows, eyes, lips and a
hair-line painted on, one light set-up (frontal, from above, from the side: one sun and a grey
world for ambient light) and a random framing (scale and where the nose sits in the 640 x 800
frame). Rendered by Cycles (``_face_render``); the true depth is ray-cast per pixel.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

import _bootstrap  # noqa: F401  (facerecon on the path)
import _face_render as fr

from facerecon.evaluation.face_model import load_face_model

DATA = _bootstrap.SHARED_DATA
MODEL_FILES = {"ict": DATA / "ict_face_model" / "ict_face_model.npz",
               "surrey": DATA / "surrey_face_model" / "sfm_shape_3448.npz"}
WIDTH, HEIGHT = 640, 800
SAMPLES = 12

# light set-up -> sun Euler rotation in degrees (x < 0: from above, y > 0: from the subject's left)
SPLITS = {
    "development": dict(seed=101, per_cell=2, mm_per_pixel=(0.34, 0.44), shift_mm=25.0,
                        lights={"frontal": (4.0, -6.0, 0.0), "above": (-22.0, 3.0, 0.0),
                                "side": (0.0, 38.0, 0.0)}),
    "held-out": dict(seed=202, per_cell=2, mm_per_pixel=(0.30, 0.48), shift_mm=30.0,
                     lights={"frontal": (0.0, 0.0, 0.0), "above": (-30.0, 0.0, 0.0),
                             "side": (0.0, 45.0, 0.0)}),
    # rendered and first evaluated after the last change of method or setting (the detector's CLAHE)
    "held-out-2": dict(seed=303, per_cell=2, mm_per_pixel=(0.30, 0.48), shift_mm=30.0,
                       lights={"frontal": (0.0, 0.0, 0.0), "above": (-30.0, 0.0, 0.0),
                               "side": (0.0, -45.0, 0.0)}),
}
EXPRESSIONS = (None, "smile", "sad")


@dataclass(frozen=True)
class Scene:
    label: str
    model: str
    light: str
    render: fr.RenderedFace


_MODELS = {}


def _model(name):
    if name not in _MODELS:
        _MODELS[name] = load_face_model(MODEL_FILES[name])
    return _MODELS[name]


def _face(model_name, rng):
    """(vertices, faces, albedo) of a random identity and expression of one model, nose tip at 0."""
    model = _model(model_name)
    expression = EXPRESSIONS[rng.integers(len(EXPRESSIONS))]
    strength = float(rng.uniform(0.6, 1.0))
    v, f = model.face(model.random_identity(rng), None if expression is None else {expression: strength})
    if model_name == "ict":
        marks = fr.FaceMarks.from_landmarks68(v[model.landmarks68])
        v, f = fr.with_eyeballs(v, f, marks)
    else:
        marks = fr.FaceMarks.from_surrey(v)
    albedo = fr.with_hair(fr.painted_albedo(v, marks) * rng.uniform(0.85, 1.1), v, marks, rng)
    return v, f, np.clip(albedo, 0.0, 1.0), expression or "neutral"


def scenes(split: str, limit: int | None = None):
    """The split's scenes in a fixed order (rendered on first use, cached by ``_face_render``)."""
    spec = SPLITS[split]
    rng = np.random.default_rng(spec["seed"])
    out = []
    for model_name in ("ict", "surrey"):
        if not MODEL_FILES[model_name].exists():
            continue
        for light, rotation in spec["lights"].items():
            for k in range(spec["per_cell"]):
                v, f, albedo, expression = _face(model_name, rng)
                mm = float(rng.uniform(*spec["mm_per_pixel"]))
                centre = (float(rng.uniform(-1, 1) * spec["shift_mm"]), float(rng.uniform(-1, 0.4) * spec["shift_mm"]))
                label = f"{split}_{model_name}{k}_{expression}_{light}"
                if limit is not None and len(out) >= limit:
                    return out
                render = fr.render_face(v, f, albedo, label, width=WIDTH, height=HEIGHT, mm_per_pixel=mm,
                                        centre_xy=centre, samples=SAMPLES, suns=[(rotation, 3.0)], background=0.12)
                out.append(Scene(label=label, model=model_name, light=light, render=render))
    return out
