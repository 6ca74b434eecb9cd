"""Statistical face models (ICT FaceKit light, Surrey) as face generators for tests and experiments.

Both files hold a mean shape, identity modes and expression blendshapes sharing one vertex order
(see the shared data README). ``FaceModel.face`` builds ``mean + identity + expression`` with
identity coefficients ~ N(0, 1) per mode and expression weights in [0, 1], optionally cropped to
the face proper (the ICT region also has ears and the upper neck) and moved so the nose tip sits
at the origin (the frame of ``synthetic``: +y up, +z out of the face, +x the subject's left).

Expression classes (``smile``, ``surprise``, ``sad``) are weight sets: for ICT the ones in the data
README, for Surrey its ``happiness``, ``surprise`` and ``sadness`` blendshapes.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

EXPRESSION_CLASSES = ("smile", "surprise", "sad")

_ICT_CLASSES = {
    "smile": {"mouthSmile_L": 1.0, "mouthSmile_R": 1.0, "cheekSquint_L": 0.5, "cheekSquint_R": 0.5},
    "surprise": {
        "jawOpen": 0.6,
        "browInnerUp_L": 1.0,
        "browInnerUp_R": 1.0,
        "browOuterUp_L": 1.0,
        "browOuterUp_R": 1.0,
        "eyeWide_L": 0.8,
        "eyeWide_R": 0.8,
    },
    "sad": {
        "mouthFrown_L": 1.0,
        "mouthFrown_R": 1.0,
        "browInnerUp_L": 0.7,
        "browInnerUp_R": 0.7,
        "browDown_L": 0.3,
        "browDown_R": 0.3,
        "mouthShrugLower": 0.4,
    },
}
_SURREY_CLASSES = {"smile": {"happiness": 1.0}, "surprise": {"surprise": 1.0}, "sad": {"sadness": 1.0}}

# The face proper, relative to the mean's nose tip (mm): inside the elliptical cylinder
# (x / A)^2 + ((y - Y0) / B)^2 <= 1 and less than DEPTH behind the tip. For ICT this keeps
# forehead to chin and cheek to cheek and drops the ears, the back of the jaw and the neck.
_FACE_REGION = {"A": 78.0, "Y0": 15.0, "B": 105.0, "DEPTH": 75.0}


@dataclass(frozen=True)
class FaceModel:
    """A linear face model: ``V = mean + c @ identity_basis + w @ expression_deltas`` (mm)."""

    name: str  # "ict" or "surrey"
    mean: np.ndarray = field(repr=False)  # (N, 3)
    identity_basis: np.ndarray = field(repr=False)  # (K, N, 3): mm per unit coefficient, c ~ N(0, 1)
    expression_deltas: np.ndarray = field(repr=False)  # (E, N, 3) at full activation
    expression_names: tuple[str, ...] = field(repr=False)
    triangles: np.ndarray = field(repr=False)  # (M, 3) int64
    nose_tip_index: int  # the mean's most prominent vertex (largest z on the midline)
    landmarks68: np.ndarray | None = field(default=None, repr=False)  # ICT only: Multi-PIE ids
    classes: dict = field(default_factory=dict, repr=False)  # class -> {blendshape: weight}

    @property
    def n_vertices(self) -> int:
        return len(self.mean)

    @property
    def n_identity(self) -> int:
        return len(self.identity_basis)

    def random_identity(self, rng: np.random.Generator | None = None, n_modes: int | None = None) -> np.ndarray:
        """Identity coefficients (K,): N(0, 1) for the first ``n_modes`` modes (all by default), 0 after."""
        rng = np.random.default_rng() if rng is None else rng
        k = self.n_identity if n_modes is None else int(n_modes)
        if not 0 <= k <= self.n_identity:
            raise ValueError(f"n_modes must be in [0, {self.n_identity}], got {n_modes}")
        c = np.zeros(self.n_identity)
        c[:k] = rng.normal(size=k)
        return c

    def expression_weights(self, expression) -> np.ndarray:
        """Blendshape weights (E,) from ``None``, an (E,) array, or a dict of class strengths
        (``{"smile": 0.8}``) and/or blendshape weights (``{"jawOpen": 0.3}``), all in [0, 1]."""
        w = np.zeros(len(self.expression_names))
        if expression is None:
            return w
        if isinstance(expression, dict):
            index = {n: i for i, n in enumerate(self.expression_names)}
            for key, value in expression.items():
                value = float(value)
                if not 0.0 <= value <= 1.0:
                    raise ValueError(f"expression strength of {key!r} must be in [0, 1], got {value}")
                if key in self.classes:
                    for shape, weight in self.classes[key].items():
                        w[index[shape]] += value * weight
                elif key in index:
                    w[index[key]] += value
                else:
                    raise ValueError(
                        f"unknown expression {key!r} for the {self.name} model: use a class "
                        f"{tuple(self.classes)} or a blendshape name, e.g. {self.expression_names[:3]}"
                    )
            return w
        arr = np.asarray(expression, dtype=np.float64)
        if arr.shape != w.shape:
            raise ValueError(f"expression weights must have shape {w.shape}, got {arr.shape}")
        if not np.isfinite(arr).all() or arr.min() < 0 or arr.max() > 1:
            raise ValueError("expression weights must be finite and in [0, 1]")
        return arr.copy()

    def region_vertices(self, region: str = "face") -> np.ndarray:
        """Indices of the vertices a region keeps (``"whole"``: all; ``"face"``: the face proper)."""
        if region == "whole":
            return np.arange(self.n_vertices)
        if region != "face":
            raise ValueError(f"region must be 'whole' or 'face', got {region!r}")
        rel = self.mean - self.mean[self.nose_tip_index]
        r = _FACE_REGION
        inside = (rel[:, 0] / r["A"]) ** 2 + ((rel[:, 1] - r["Y0"]) / r["B"]) ** 2 <= 1.0
        keep = inside & (rel[:, 2] > -r["DEPTH"])
        tri_keep = keep[self.triangles].all(axis=1)
        return np.unique(self.triangles[tri_keep])

    def face(
        self,
        identity_coeffs=None,
        expression=None,
        rng: np.random.Generator | None = None,
        *,
        region: str = "whole",
        centred: bool = True,
    ) -> tuple[np.ndarray, np.ndarray]:
        """A face mesh ``(V (N, 3) float64 mm, F (M, 3) int64)``.

        ``identity_coeffs``: (k,) coefficients of the first k modes; ``None`` gives the mean, or a
        random identity when ``rng`` is given. ``expression``: see ``expression_weights``.
        ``region="face"`` crops to the face proper (vertex i of the crop is
        ``region_vertices("face")[i]``). ``centred`` moves this face's nose-tip vertex to the origin.
        """
        if identity_coeffs is None:
            coeffs = self.random_identity(rng) if rng is not None else np.zeros(0)
        else:
            coeffs = np.asarray(identity_coeffs, dtype=np.float64).ravel()
            if len(coeffs) > self.n_identity or not np.isfinite(coeffs).all():
                raise ValueError(
                    f"identity_coeffs must be at most {self.n_identity} finite numbers, got {len(coeffs)}"
                )
        v = self.mean.copy()
        if len(coeffs):
            v += np.tensordot(coeffs, self.identity_basis[: len(coeffs)], axes=1)
        w = self.expression_weights(expression)
        if w.any():
            v += np.tensordot(w, self.expression_deltas, axes=1)
        if centred:
            v -= v[self.nose_tip_index]
        f = self.triangles
        if region != "whole":
            kept = self.region_vertices(region)
            remap = np.full(self.n_vertices, -1, dtype=np.int64)
            remap[kept] = np.arange(len(kept))
            f = remap[f[(remap[f] >= 0).all(axis=1)]]
            v = v[kept]
        return v, f.copy()


def _npz_path(path) -> Path:
    p = Path(path)
    if p.is_dir():
        found = sorted(p.glob("*.npz"))
        if len(found) != 1:
            raise ValueError(f"{p} must hold exactly one .npz face model, found {len(found)}")
        p = found[0]
    if not p.exists():
        raise FileNotFoundError(f"face model file not found: {p}")
    return p


def _check_model_arrays(p, mean, basis, deltas, names, tris) -> None:
    """ValueError naming what is wrong: shapes, NaN/inf values, triangle indices, empty arrays."""
    if mean.ndim != 2 or mean.shape[1] != 3 or len(mean) < 3:
        raise ValueError(f"{p}: the mean shape must be (N, 3) with N >= 3, got {mean.shape}")
    if basis.ndim != 3 or deltas.ndim != 3 or basis.shape[1:] != mean.shape or deltas.shape[1:] != mean.shape \
            or len(names) != len(deltas):
        raise ValueError(f"{p}: model arrays have inconsistent shapes (mean {mean.shape}, identity {basis.shape}, "
                         f"expressions {deltas.shape}, {len(names)} expression names)")
    for what, arr in (("mean", mean), ("identity basis", basis), ("expression deltas", deltas)):
        bad = int(np.count_nonzero(~np.isfinite(arr)))
        if bad:
            raise ValueError(f"{p}: the {what} has {bad} NaN or infinite value(s)")
    if tris.ndim != 2 or tris.shape[1] != 3 or len(tris) == 0 or not np.issubdtype(tris.dtype, np.integer):
        raise ValueError(f"{p}: triangles must be a non-empty (M, 3) integer array, got {tris.shape} {tris.dtype}")
    if tris.min() < 0 or tris.max() >= len(mean):
        raise ValueError(f"{p}: triangles index vertices {int(tris.min())}..{int(tris.max())}, "
                         f"but the mean has {len(mean)} vertices (0..{len(mean) - 1})")


def _read_arrays(p, data):
    """The model's arrays from an open .npz: (kind, classes, landmarks, mean, basis, deltas, names, triangles)."""
    keys = set(data.files)
    if "expression_names" not in keys:
        raise ValueError(f"{p} is not a known face model: it lacks 'expression_names' (holds {sorted(keys)})")
    if {"mean", "identity_deltas", "expression_deltas", "triangles"} <= keys:
        name, basis = "ict", data["identity_deltas"].astype(np.float64)
        classes = _ICT_CLASSES
        landmarks = data["landmarks68"].astype(np.int64) if "landmarks68" in keys else None
    elif {"mean", "identity_basis", "identity_eigenvalues", "expression_deltas", "triangles"} <= keys:
        name, classes, landmarks = "surrey", _SURREY_CLASSES, None
        sd = np.sqrt(np.clip(data["identity_eigenvalues"].astype(np.float64), 0.0, None))
        basis = data["identity_basis"].astype(np.float64) * sd[:, None, None]
    else:
        raise ValueError(
            f"{p} is not a known face model (ICT or Surrey): it holds arrays {sorted(keys)}"
        )
    mean = data["mean"].astype(np.float64)
    deltas = data["expression_deltas"].astype(np.float64)
    names = tuple(str(n) for n in np.atleast_1d(data["expression_names"]))
    tris = data["triangles"]
    return name, classes, landmarks, mean, basis, deltas, names, tris


def load_face_model(path) -> FaceModel:
    """Load the ICT or Surrey model from its .npz file (or the folder holding it); the kind is
    detected from the arrays. Raises FileNotFoundError / ValueError with the reason."""
    p = _npz_path(path)
    try:
        data = np.load(p, allow_pickle=False)
    except (OSError, ValueError, EOFError) as exc:
        raise ValueError(f"{p} is not a readable .npz file: {exc or 'empty file'}") from None
    if not hasattr(data, "files"):  # a plain .npy array saved under .npz
        raise ValueError(f"{p} is not a face model: it holds one array, not the model's named arrays")
    try:
        with data:
            name, classes, landmarks, mean, basis, deltas, names, tris = _read_arrays(p, data)
    except (KeyError, IndexError, EOFError, OSError, zipfile.BadZipFile) as exc:
        raise ValueError(f"{p}: the model's arrays cannot be read ({type(exc).__name__}: {exc})") from None
    _check_model_arrays(p, mean, basis, deltas, names, tris)
    tris = tris.astype(np.int64)
    missing = {s for c in classes.values() for s in c} - set(names)
    if missing:
        raise ValueError(f"{p}: expression blendshapes {sorted(missing)} are missing")
    midline = np.abs(mean[:, 0]) < 2.0
    if not midline.any():
        raise ValueError(f"{p}: no vertex of the mean lies within 2 mm of the midline x = 0: not a face model in mm")
    tip = int(np.flatnonzero(midline)[np.argmax(mean[midline, 2])])
    return FaceModel(
        name=name,
        mean=mean,
        identity_basis=basis,
        expression_deltas=deltas,
        expression_names=names,
        triangles=tris,
        nose_tip_index=tip,
        landmarks68=landmarks,
        classes=classes,
    )
