"""The paper's elliptical-cylinder crop of an aligned face (Wang et al. 2006, section 3.2, eq. 6).

In the canonical frame (origin at the nose tip, +x the symmetry normal, +y toward the forehead,
+z out of the face) the face region is the inside of the cylinder

    (x - x1)^2 / a^2 + (y - y1)^2 / b^2 <= 1,   defaults x1 = 0, y1 = 20, a = 60, b = 80 mm,

which spans cheek to cheek and chin to forehead with the nose tip 20 mm below its centre. A
triangle is kept when its three corners are inside; unreferenced vertices are dropped. The paper's
scans were front views only; a complete head also meets the cylinder at the back of the head, so
only the piece holding the nose tip is kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import NoOverlap

from ..geometry.mesh import submesh, validate_mesh
from .segment import piece_nearest

# the crop's one home (mm, canonical frame): the functions below, the Crop Face operator and scripts/align.py
DEFAULT_ELLIPSE = {"x1": 0.0, "y1": 20.0, "a": 60.0, "b": 80.0}
_X1, _Y1, _A, _B = (DEFAULT_ELLIPSE[k] for k in ("x1", "y1", "a", "b"))


@dataclass(frozen=True)
class Crop:
    """A cropped face: ``vertices`` (K, 3), ``faces`` (L, 3), ``kept`` (K,) the input vertex index
    of every kept vertex (per-vertex data follows with ``data[kept]``)."""

    vertices: np.ndarray
    faces: np.ndarray
    kept: np.ndarray


def _check_ellipse(x1, y1, a, b) -> None:
    for name, value in (("x1", x1), ("y1", y1), ("a", a), ("b", b)):
        if not np.isfinite(value):
            raise ValueError(f"ellipse parameter {name} must be finite, got {value}")
    if a <= 0 or b <= 0:
        raise ValueError(f"ellipse half-axes must be positive, got a={a}, b={b}")


def inside_ellipse(canonical_points, x1=_X1, y1=_Y1, a=_A, b=_B) -> np.ndarray:
    """Boolean (N,): points of the canonical frame inside the elliptical cylinder."""
    _check_ellipse(x1, y1, a, b)
    p = np.asarray(canonical_points, dtype=np.float64)
    return ((p[:, 0] - x1) / a) ** 2 + ((p[:, 1] - y1) / b) ** 2 <= 1.0


def crop_face(vertices, faces, alignment=None, x1=_X1, y1=_Y1, a=_A, b=_B) -> Crop:
    """The face inside the elliptical cylinder, see the module docstring.

    With an ``alignment`` (``core.face.align.Alignment``), ``vertices`` are in the input's coordinates
    and the result is the aligned crop in canonical coordinates; without one, ``vertices`` are
    taken to be canonical already. Raises ValueError when no triangle is inside.
    """
    v, f = validate_mesh(vertices, faces, "face")
    canon = v if alignment is None else alignment.to_canonical(v)
    inside = inside_ellipse(canon, x1, y1, a, b)
    mask = inside[f].all(axis=1)
    if not mask.any():
        raise NoOverlap(
            f"no triangle lies inside the crop ellipse (x1={x1}, y1={y1}, a={a}, b={b} mm): "
            "is the face aligned to the canonical frame?"
        )
    mask &= piece_nearest(canon, f, mask, np.zeros(3))
    cv, cf, kept = submesh(canon, f, mask)
    return Crop(vertices=cv, faces=cf, kept=kept)
