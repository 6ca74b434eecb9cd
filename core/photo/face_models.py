"""Linear 3D face models (ICT FaceKit, Surrey Face Model) read from their ``.npz`` files, as the
shapes behind the photo's depth prior.

Only what the prior needs: the mean, the first identity modes in mm per unit coefficient
(coefficients ~ N(0, 1)), a few expression shapes, the triangles. The files are the user's
(neither model ships with the add-on; the Surrey model's licence is non-commercial); the kind is
told from the arrays the file holds. Frame: mm, +y up, +z toward the viewer, nose tip the
largest z.
"""

from __future__ import annotations

import zipfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import BadMesh

N_IDENTITY = 12  # identity modes kept per model
# expression shapes of the prior: ICT's ARKit blendshapes summed per shape, Surrey's own deltas
_ICT_EXPRESSIONS = {
    "smile": ("mouthSmile_L", "mouthSmile_R"),
    "frown": ("mouthFrown_L", "mouthFrown_R"),
    "jaw_open": ("jawOpen",),
    "brows_up": ("browInnerUp_L", "browInnerUp_R"),
}


@dataclass(frozen=True)
class ShapeModel:
    """A face model's mean (N, 3), identity modes (K, N, 3) and expression shapes (E, N, 3), mm."""

    name: str
    mean: np.ndarray
    identity: np.ndarray
    expressions: np.ndarray
    expression_names: tuple[str, ...]
    triangles: np.ndarray


def load_shape_model(path, n_identity: int = N_IDENTITY) -> ShapeModel:
    """The ICT or Surrey model in ``path`` (.npz); :class:`BadMesh` naming what is wrong otherwise."""
    p = Path(path)
    try:
        with np.load(p, allow_pickle=False) as data:
            keys = set(data.files)
            if {"mean", "identity_deltas", "expression_deltas", "expression_names", "triangles"} <= keys:
                name = "ict"
                identity = data["identity_deltas"][:n_identity].astype(np.float64)
                names = [str(n) for n in data["expression_names"]]
                deltas = data["expression_deltas"]
                expressions = np.stack([sum(deltas[names.index(s)].astype(np.float64) for s in shapes)
                                        for shapes in _ICT_EXPRESSIONS.values()])
                labels = tuple(_ICT_EXPRESSIONS)
            elif {"mean", "identity_basis", "identity_eigenvalues", "expression_deltas", "triangles"} <= keys:
                name = "surrey"
                sd = np.sqrt(np.clip(data["identity_eigenvalues"][:n_identity].astype(np.float64), 0.0, None))
                identity = data["identity_basis"][:n_identity].astype(np.float64) * sd[:, None, None]
                expressions = data["expression_deltas"].astype(np.float64)
                labels = tuple(str(n) for n in data["expression_names"]) if "expression_names" in keys else \
                    tuple(f"expression{k}" for k in range(len(expressions)))
            else:
                raise BadMesh(f"{p.name} is not an ICT or Surrey face model (it holds {sorted(keys)})")
            mean = data["mean"].astype(np.float64)
            triangles = data["triangles"].astype(np.int64)
    except (OSError, EOFError, KeyError, zipfile.BadZipFile) as exc:
        raise BadMesh(f"{p}: not a readable face model file ({type(exc).__name__}: {exc})") from None
    except ValueError as exc:
        if isinstance(exc, BadMesh):
            raise
        raise BadMesh(f"{p}: not a readable face model file ({exc})") from None
    if mean.ndim != 2 or mean.shape[1] != 3 or identity.shape[1:] != mean.shape \
            or expressions.shape[1:] != mean.shape or not np.isfinite(mean).all():
        raise BadMesh(f"{p.name}: inconsistent model arrays (mean {mean.shape}, identity {identity.shape}, "
                      f"expressions {expressions.shape})")
    if triangles.ndim != 2 or triangles.shape[1] != 3 or triangles.min() < 0 or triangles.max() >= len(mean):
        raise BadMesh(f"{p.name}: the triangles do not index the mean's {len(mean)} vertices")
    return ShapeModel(name=name, mean=mean, identity=identity, expressions=expressions, expression_names=labels,
                      triangles=triangles)


def file_digest(path) -> str:
    """SHA-1 of a model file's bytes (names the cached prior built from it)."""
    import hashlib

    h = hashlib.sha1()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()
