"""Procedural faces with known landmarks. Product code, shipped in the extension: Add > Mesh >
Synthetic Face builds them and the photo prior (``core.photo.photo_prior``) is made from them;
tests, the demo and ``evaluation`` use them as data with a known answer.

A face is a smooth height field ``z = h(x, y)`` (neutral geometry) sampled on a triangular
lattice over an egg-shaped domain, plus smooth expression displacement fields in 3-D. The
lattice lives in normalised arc-length coordinates ``uv`` of the face's base shape, so triangles
stay close to equilateral where the face curves back at the sides, and so **vertex i is the same
anatomical point on every face built with the same ``n_vertices``** (known correspondences).

Frame (the shared data's): millimetres, nose tip at the origin, +y toward the forehead, +z out of
the face, +x the subject's left. A neutral face with these parameters is exactly mirror-symmetric
about x = 0 (vertex set and triangle set), and its nose tip is its highest-z vertex.

Landmarks:
- ``nose_tip``: the maximum of z (pronasale); always a vertex, always the origin (expression fields
  are faded to zero around the nose, as a real nose barely moves with expression).
- ``nose_base``: the point of the central profile (x = 0) where its distance to the line through the
  profile's two end points (chin bottom and forehead top) has its first extremum going from the nose
  tip toward the forehead: a minimum on the nose bridge between the eyes (near the nasion). This is
  the definition the alignment code uses; it is computed on the analytic profile of the (possibly
  expression-deformed) face, so it lies on the surface but need not be a vertex.

Expressions: ``smile`` (mouth corners up, out and back, cheeks and lower lids raised), ``surprise``
(jaw dropped with a real gap between the lips, brows and upper lids raised), ``sad`` (mouth corners
down, lower lip pushed up, inner brows raised, outer brows lowered). Strengths in [0, 1] add up.
"""

from __future__ import annotations

from dataclasses import dataclass, field, fields
from functools import lru_cache

import numpy as np

_EGG_TAPER = 0.1  # the domain is wider toward the forehead than at the chin
_CHIN_SHARE = 0.39  # share of the face height below the nose tip (chin bottom to hairline)


@dataclass(frozen=True)
class FaceIdentity:
    """Shape parameters of one person, millimetres. Defaults: an average adult face."""

    face_width: float = 140.0  # cheek to cheek at the widest
    face_height: float = 190.0  # chin bottom to hairline
    nose_length: float = 40.0  # nose tip to nasion, along y
    nose_width: float = 34.0  # alar width
    nose_projection: float = 24.0  # tip height above the surrounding face
    brow_ridge: float = 8.0  # glabella / brow prominence
    cheeks: float = 8.0  # cheek fullness
    chin: float = 7.0  # chin (pogonion) prominence
    lips: float = 5.0  # lip prominence
    eye_spacing: float = 64.0  # between the eye centres
    eye_depth: float = 10.0  # depth of the eye sockets
    mouth_width: float = 50.0  # corner to corner

    _LIMITS = {  # (low, high), generous but excluding self-intersecting nonsense
        "face_width": (90.0, 200.0),
        "face_height": (130.0, 260.0),
        "nose_length": (25.0, 75.0),
        "nose_width": (18.0, 55.0),
        "nose_projection": (8.0, 40.0),
        "brow_ridge": (0.0, 20.0),
        "cheeks": (0.0, 20.0),
        "chin": (0.0, 20.0),
        "lips": (0.0, 12.0),
        "eye_spacing": (45.0, 85.0),
        "eye_depth": (2.0, 20.0),
        "mouth_width": (30.0, 75.0),
    }

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            lo, hi = self._LIMITS[f.name]
            if not isinstance(value, (int, float, np.floating, np.integer)) or not np.isfinite(value):
                raise ValueError(f"FaceIdentity.{f.name} must be a finite number, got {value!r}")
            if not lo <= value <= hi:
                raise ValueError(f"FaceIdentity.{f.name} = {value} mm is outside [{lo}, {hi}] mm")
        if self.eye_spacing > 0.6 * self.face_width:
            raise ValueError("FaceIdentity.eye_spacing must be at most 0.6 * face_width")
        if self.mouth_width > 0.55 * self.face_width:
            raise ValueError("FaceIdentity.mouth_width must be at most 0.55 * face_width")


# Population spread (standard deviations, mm) used by random_identity. Chosen so two random
# identities differ by a few mm RMS over corresponding vertices, like two people in the ICT model.
_IDENTITY_SD = {
    "face_width": 9.0,
    "face_height": 12.0,
    "nose_length": 4.5,
    "nose_width": 3.0,
    "nose_projection": 3.0,
    "brow_ridge": 2.0,
    "cheeks": 2.5,
    "chin": 2.0,
    "lips": 1.2,
    "eye_spacing": 3.0,
    "eye_depth": 2.0,
    "mouth_width": 4.0,
}


def random_identity(rng: np.random.Generator | None = None) -> FaceIdentity:
    """A random adult face: each parameter normal about the default (SDs in ``_IDENTITY_SD``),
    clipped to 2.5 SD and to the valid ranges."""
    rng = np.random.default_rng() if rng is None else rng
    base = FaceIdentity()
    values = {}
    for name, sd in _IDENTITY_SD.items():
        z = float(np.clip(rng.normal(), -2.5, 2.5))
        lo, hi = FaceIdentity._LIMITS[name]
        values[name] = float(np.clip(getattr(base, name) + sd * z, lo, hi))
    # keep the features inside the face for the narrowest draws
    values["eye_spacing"] = min(values["eye_spacing"], 0.6 * values["face_width"])
    values["mouth_width"] = min(values["mouth_width"], 0.55 * values["face_width"])
    return FaceIdentity(**values)


@dataclass(frozen=True)
class FaceExpression:
    """Expression strengths in [0, 1]; they combine additively. ``surprise`` opens the mouth."""

    smile: float = 0.0
    surprise: float = 0.0
    sad: float = 0.0

    def __post_init__(self):
        for f in fields(self):
            value = getattr(self, f.name)
            if not isinstance(value, (int, float, np.floating, np.integer)) or not 0.0 <= value <= 1.0:
                raise ValueError(f"FaceExpression.{f.name} must be in [0, 1], got {value!r}")

    @property
    def is_neutral(self) -> bool:
        return self.smile == 0 and self.surprise == 0 and self.sad == 0


@dataclass(frozen=True)
class SyntheticFace:
    """A generated face and its true landmarks (canonical frame, mm)."""

    vertices: np.ndarray = field(repr=False)  # (N, 3) float64
    faces: np.ndarray = field(repr=False)  # (M, 3) int64, counter-clockwise seen from +z (normals out of the face)
    nose_tip: np.ndarray  # (3,), the origin
    nose_base: np.ndarray  # (3,), see the module docstring
    symmetry_normal: np.ndarray  # (3,), +x
    uv: np.ndarray = field(repr=False)  # (N, 2) lattice coordinates; equal uv = same anatomical point
    mouth_corners: np.ndarray = field(repr=False)  # (2, 3): subject's left (+x) then right
    identity: FaceIdentity = field(default_factory=FaceIdentity)
    expression: FaceExpression = field(default_factory=FaceExpression)


# --------------------------------------------------------------------------- helpers


def _g(dx, dy, sx, sy):
    return np.exp(-0.5 * ((dx / sx) ** 2 + (dy / sy) ** 2))


def _pair(ax, y, xc, yc, sx, sy):
    """Two Gaussian bumps at (+-xc, yc), evaluated on |x| so the sum is exactly even in x."""
    return _g(ax - xc, y - yc, sx, sy) + _g(ax + xc, y - yc, sx, sy)


def _smoothstep(t):
    t = np.clip(t, 0.0, 1.0)
    return t * t * (3.0 - 2.0 * t)


def _pchip(xk, yk):
    from scipy.interpolate import PchipInterpolator

    return PchipInterpolator(np.asarray(xk, float), np.asarray(yk, float), extrapolate=False)


# Central nose profile (height over the face, as a share of nose_projection) and cross-section
# width (share of nose_width), both against y / nose_length. PCHIP keeps them monotone between
# knots, so the tip (u = 0) is the only maximum.
_NOSE_U = (-0.42, -0.28, -0.17, -0.07, 0.0, 0.2, 0.45, 0.7, 0.9, 1.0, 1.15)
_NOSE_R = (0.0, 0.10, 0.45, 0.88, 1.0, 0.86, 0.64, 0.40, 0.18, 0.05, 0.0)
_NOSE_WU = (-0.45, -0.1, 0.0, 0.3, 0.7, 1.0, 1.2)
_NOSE_WQ = (0.48, 0.48, 0.42, 0.34, 0.3, 0.33, 0.4)


@lru_cache(maxsize=1)
def _nose_curves():
    return _pchip(_NOSE_U, _NOSE_R), _pchip(_NOSE_WU, _NOSE_WQ)


class _Geometry:
    """Positions of one identity's features and its height field / expression fields."""

    def __init__(self, ident: FaceIdentity):
        self.p = p = ident
        W, H, L = p.face_width, p.face_height, p.nose_length
        self.y_bot, self.y_top = -_CHIN_SHARE * H, (1.0 - _CHIN_SHARE) * H
        self.half_w = W / 2
        self.rx, self.dx = 1.1 * W / 2, 0.5 * W  # horizontal base curvature
        self.y_cy = 0.35 * L  # level where the base faces straight out
        self.ry, self.dy_top, self.dy_bot = 0.75 * H, 0.45 * H, 0.2 * H
        self.y_n = L  # nasion
        self.y_e, self.x_e = L - 3.0, p.eye_spacing / 2
        self.y_b = L + 12.0  # brow ridge
        self.y_s = -0.28 * L  # subnasale
        self.y_m = self.y_s - 0.3 * (self.y_s - self.y_bot)  # mouth line
        self.hw = p.mouth_width / 2
        self.y_c = self.y_bot + 0.3 * (self.y_m - self.y_bot)  # chin point
        self.y_tip = self._tip_y()

    # --- base shape (separable, also drives the arc-length lattice map)
    def base_x(self, ax):
        return -self.dx * (1.0 - np.sqrt(np.clip(1.0 - (ax / self.rx) ** 2, 0.0, None)))

    def base_y(self, y):
        t = (y - self.y_cy) / self.ry
        depth = np.where(y >= self.y_cy, self.dy_top, self.dy_bot)
        return -depth * (1.0 - np.sqrt(np.clip(1.0 - t * t, 0.0, None)))

    def height(self, x, y):
        """Neutral height field h(x, y)."""
        p, ax = self.p, np.abs(x)
        W, L = p.face_width, p.nose_length
        z = self.base_x(ax) + self.base_y(y)
        # lower face narrows toward the jaw
        z -= 15.0 * (ax / self.half_w) ** 2 * _smoothstep((self.y_cy - y) / (self.y_cy - self.y_bot))
        # nose: ridge with a PCHIP profile and a Gaussian cross-section, plus alae
        ridge, width = _nose_curves()
        u = y / L
        r = np.nan_to_num(ridge(u), nan=0.0)
        sig = p.nose_width / 2 * np.nan_to_num(width(np.clip(u, _NOSE_WU[0], _NOSE_WU[-1])))
        z += p.nose_projection * r * np.exp(-0.5 * (ax / sig) ** 2)
        z += 0.3 * p.nose_projection * _pair(ax, y, 0.4 * p.nose_width, -0.12 * L, 5.0, 4.5)
        # nasion dip, brow ridge (glabella and the two brows), eye sockets with eyeballs and lids
        z -= 1.5 * _g(ax, y - self.y_n, 10.0, 5.0)
        z += 0.6 * p.brow_ridge * _g(ax, y - self.y_b, 12.0, 7.0)
        z += 0.7 * p.brow_ridge * _pair(ax, y, self.x_e, self.y_b - 1.0, 17.0, 6.5)
        z -= p.eye_depth * _pair(ax, y, self.x_e, self.y_e, 15.0, 10.0)
        z += 0.55 * p.eye_depth * _pair(ax, y, self.x_e, self.y_e, 9.0, 6.0)
        z -= 0.15 * p.eye_depth * _pair(ax, y, self.x_e, self.y_e - 0.5, 9.0, 1.6)
        # cheeks and cheekbones
        z += p.cheeks * _pair(ax, y, 0.27 * W, -0.1 * L, 16.0, 14.0)
        z += 0.6 * p.cheeks * _pair(ax, y, 0.34 * W, 0.35 * L, 12.0, 9.0)
        # muzzle (dental arch), lips, mouth groove, chin
        z += 8.0 * _g(ax, y - (self.y_m + 3.0), 22.0, 14.0)
        z += p.lips * _g(ax, y - (self.y_m + 5.0), 0.8 * self.hw, 4.0)
        z += p.lips * _g(ax, y - (self.y_m - 6.0), 0.7 * self.hw, 4.5)
        z -= 0.5 * p.lips * np.exp(-0.5 * ((y - self.y_m) / 2.0) ** 2) / (1.0 + (ax / self.hw) ** 8)
        z += p.chin * _g(ax, y - self.y_c, 16.0, 7.0)
        return z

    # --- expressions
    def jaw_weight(self, ax, y):
        """Share (0..1) of the jaw drop a point follows. Zero above the mouth line inside the
        mouth and continuous everywhere else, so dropping the jaw opens a slit between the lips."""
        ramp = 10.0
        inside = ax < self.hw
        t_in = 1.0 - (ax / self.hw) ** 2 + (self.y_m - y) / ramp
        t_out = -2.0 * (ax - self.hw) / self.hw + (self.y_m - y) / ramp
        t = np.where(inside, t_in, t_out)
        w = _smoothstep(t)
        return np.where(inside & (y >= self.y_m), 0.0, w)

    def upper_lip_weight(self, ax, y):
        band = np.clip(1.0 - (ax / self.hw) ** 2, 0.0, None) ** 2
        return np.where(y >= self.y_m, band * np.exp(-0.5 * ((y - self.y_m) / 8.0) ** 2), 0.0)

    def displacement(self, x, y, e: FaceExpression):
        """Expression displacement (N, 3) at neutral positions (x, y)."""
        p, ax, sx = self.p, np.abs(x), np.sign(x)
        W = p.face_width
        d = np.zeros((len(x), 3))

        def add(weight, vx, vy, vz):
            d[:, 0] += weight * vx
            d[:, 1] += weight * vy
            d[:, 2] += weight * vz

        if e.smile:
            s = e.smile
            add(s * _pair(ax, y, self.hw, self.y_m, 14.0, 12.0), 7.0 * sx, 11.0, -7.0)
            add(s * _g(ax, y - self.y_m, 1.3 * self.hw, 12.0), 4.0 * x / self.hw, 0.0, -2.0)
            add(s * _g(ax, y - (self.y_m + 8.0), self.hw, 10.0), 0.0, 3.0, -1.0)
            add(s * _pair(ax, y, 0.27 * W, -0.05 * p.nose_length, 18.0, 16.0), 2.0 * sx, 7.5, 5.0)
            add(s * _pair(ax, y, self.x_e, self.y_e - 7.0, 10.0, 5.0), 0.0, 2.5, 1.5)
        if e.surprise:
            s = e.surprise
            drop = 20.0 * s
            add(self.jaw_weight(ax, y), 0.0, -drop, -0.35 * drop)
            add(self.upper_lip_weight(ax, y), 0.0, 0.15 * drop, 0.0)
            add(s * _pair(ax, y, 0.22 * W, self.y_b + 2.0, 22.0, 12.0), 0.0, 10.0, 0.5)
            add(s * _g(ax, y - (self.y_b + 25.0), 0.4 * W, 25.0), 0.0, 4.0, 0.0)
            add(s * _pair(ax, y, self.x_e, self.y_e + 5.0, 10.0, 4.0), 0.0, 3.0, 0.5)
        if e.sad:
            s = e.sad
            add(s * _pair(ax, y, self.hw, self.y_m, 12.0, 10.0), -1.5 * sx, -7.0, -2.5)
            add(s * _g(ax, y - (self.y_m - 12.0), 0.9 * self.hw, 11.0), 0.0, 4.0, 3.0)
            add(s * _pair(ax, y, 0.09 * W, self.y_b, 10.0, 9.0), -0.7 * sx, 7.0, 1.5)
            add(s * _pair(ax, y, 0.26 * W, self.y_b, 10.0, 7.0), 0.0, -2.0, 0.0)
        # the nose stays put: fade every field to zero at the nose tip
        d *= (1.0 - np.exp(-0.5 * (x * x + (y - self.y_tip) ** 2) / 9.0**2))[:, None]
        return d

    def _tip_y(self) -> float:
        """y of the maximum of h on the central profile (near 0 by construction)."""
        from scipy.optimize import minimize_scalar

        res = minimize_scalar(
            lambda y: -float(self.height(np.zeros(1), np.array([y]))[0]),
            bounds=(-0.1 * self.p.nose_length, 0.1 * self.p.nose_length),
            method="bounded",
            options={"xatol": 1e-9},
        )
        return float(res.x)


def _arc_length(f, a, b, n=4001):
    """Samples t in [a, b] and the arc length s(t) of the curve (t, f(t)) from a."""
    t = np.linspace(a, b, n)
    z = f(t)
    s = np.concatenate([[0.0], np.cumsum(np.hypot(np.diff(t), np.diff(z)))])
    return t, s


class _LatticeMap:
    """Identity-specific map from lattice coordinates uv to the neutral (x, y) plane.

    u in [-1, 1] is normalised arc length of the horizontal base curve (u = +-1 at +-face_width/2);
    v in [-_CHIN_SHARE, 0] is normalised arc length from the chin bottom to the nose tip, and
    v in [0, 1 - _CHIN_SHARE] from the nose tip to the hairline.
    """

    def __init__(self, geo: _Geometry, y_tip: float):
        self.xt, xs = _arc_length(geo.base_x, 0.0, geo.half_w)
        self.half_arc_x = xs[-1]
        self.xs = xs / xs[-1]
        yt_lo, ys_lo = _arc_length(geo.base_y, y_tip, geo.y_bot)
        yt_hi, ys_hi = _arc_length(geo.base_y, y_tip, geo.y_top)
        self.arc_y = ys_lo[-1] + ys_hi[-1]
        self.lo = (yt_lo, ys_lo / ys_lo[-1] * _CHIN_SHARE)
        self.hi = (yt_hi, ys_hi / ys_hi[-1] * (1.0 - _CHIN_SHARE))

    def __call__(self, uv):
        u, v = uv[:, 0], uv[:, 1]
        x = np.sign(u) * np.interp(np.abs(u), self.xs, self.xt)
        y = np.where(
            v >= 0, np.interp(v, self.hi[1], self.hi[0]), np.interp(-v, self.lo[1], self.lo[0])
        )
        return x, y


@lru_cache(maxsize=1)
def _default_spans() -> tuple[float, float]:
    geo = _Geometry(FaceIdentity())
    m = _LatticeMap(geo, geo.y_tip)
    return m.half_arc_x, m.arc_y


def _in_domain(uv):
    centre, half = 0.5 - _CHIN_SHARE, 0.5
    t = (uv[:, 1] - centre) / half
    return t * t + (uv[:, 0] / (1.0 + _EGG_TAPER * t)) ** 2 <= 1.0


def _lattice_for(hx: float, aspect: float):
    """Offset triangular lattice (row 0 through v = 0, a vertex at uv = 0) clipped to the domain.

    Returns (uv (N, 2), triangles (M, 3)), counter-clockwise in the uv plane; mirror-symmetric
    about u = 0 (rows alternate offsets 0 and hx/2, both symmetric sets)."""
    hy = hx * aspect
    k = np.arange(int(np.floor(-_CHIN_SHARE / hy)) - 1, int(np.ceil((1 - _CHIN_SHARE) / hy)) + 2)
    jmax = int(np.ceil(1.2 / hx)) + 1
    j = np.arange(-jmax, jmax + 1)
    kk, jj = np.meshgrid(k, j, indexing="ij")
    odd = (kk % 2).astype(float)
    uv = np.stack([(jj + 0.5 * odd) * hx, kk * hy], axis=-1).reshape(-1, 2)
    nj = len(j)
    idx = np.arange(uv.shape[0]).reshape(len(k), nj)
    inside = _in_domain(uv).reshape(len(k), nj)
    tris = []
    for r in range(len(k) - 1):
        a, b = idx[r], idx[r + 1]
        if k[r] % 2 == 0:  # this row offset 0, next row offset 1/2
            t1 = np.stack([a[:-1], a[1:], b[:-1]], 1)
            t2 = np.stack([a[1:], b[1:], b[:-1]], 1)
        else:
            t1 = np.stack([a[:-1], a[1:], b[1:]], 1)
            t2 = np.stack([a[:-1], b[1:], b[:-1]], 1)
        tris += [t1, t2]
    tris = np.concatenate(tris)
    flat_inside = inside.ravel()
    tris = tris[flat_inside[tris].all(axis=1)]
    used = np.unique(tris)
    remap = np.full(uv.shape[0], -1, dtype=np.int64)
    remap[used] = np.arange(len(used))
    return uv[used], remap[tris]


@lru_cache(maxsize=8)
def _lattice(n_vertices: int):
    half_arc_x, arc_y = _default_spans()
    # equilateral triangles in arc-length millimetres of the default face
    aspect = np.sqrt(3.0) / 2.0 * half_arc_x / arc_y
    area = np.pi * 1.0 * 0.5  # area of the uv domain (the taper changes it by well under 1 %)
    hx = np.sqrt(area / (n_vertices * aspect))
    for _ in range(2):
        uv, tris = _lattice_for(hx, aspect)
        hx *= np.sqrt(len(uv) / n_vertices)
    uv, tris = _lattice_for(hx, aspect)
    uv.setflags(write=False)
    tris.setflags(write=False)
    return uv, tris, hx * half_arc_x


def _nose_base(geo: _Geometry, expression: FaceExpression, y_tip: float, origin: np.ndarray):
    """First extremum (a minimum) of the central profile's distance to its end-point chord,
    going from the nose tip toward the forehead."""
    y = np.linspace(geo.y_bot, geo.y_top, 8001)
    x = np.zeros_like(y)
    pts = np.stack([x, y, geo.height(x, y)], axis=1) + geo.displacement(x, y, expression)
    pts -= origin
    a, b = pts[0, 1:], pts[-1, 1:]
    chord = (b - a) / np.linalg.norm(b - a)
    rel = pts[:, 1:] - a
    dist = np.abs(rel[:, 0] * chord[1] - rel[:, 1] * chord[0])
    i_tip = int(np.argmin(np.abs(y - y_tip)))
    up = np.diff(dist[i_tip:])
    turn = np.flatnonzero((up[:-1] < 0) & (up[1:] >= 0))
    if len(turn) == 0:
        raise ValueError("the central profile has no nose bridge (no distance minimum above the tip)")
    i = i_tip + int(turn[0]) + 1
    # refine with a parabola through the three samples around the minimum
    d0, d1, d2 = dist[i - 1 : i + 2]
    denom = d0 - 2 * d1 + d2
    frac = 0.5 * (d0 - d2) / denom if denom > 0 else 0.0
    yy = np.array([y[i] + frac * (y[1] - y[0])])
    p = np.c_[np.zeros(1), yy, geo.height(np.zeros(1), yy)] + geo.displacement(np.zeros(1), yy, expression)
    return p[0] - origin


def synthetic_face(
    identity: FaceIdentity | None = None,
    expression: FaceExpression | None = None,
    n_vertices: int = 5000,
) -> SyntheticFace:
    """A procedural face mesh of about ``n_vertices`` vertices (the exact count is returned).

    Faces built with the same ``n_vertices`` share their vertex order (same ``uv``); an opened mouth
    (``surprise`` > 0) only drops the triangles that bridge the lips.
    """
    identity = FaceIdentity() if identity is None else identity
    expression = FaceExpression() if expression is None else expression
    if not isinstance(identity, FaceIdentity):
        raise ValueError(f"identity must be a FaceIdentity, got {type(identity).__name__}")
    if not isinstance(expression, FaceExpression):
        raise ValueError(f"expression must be a FaceExpression, got {type(expression).__name__}")
    if isinstance(n_vertices, bool) or not isinstance(n_vertices, (int, np.integer)):
        raise ValueError(f"n_vertices must be an integer, got {n_vertices!r}")
    if not 200 <= n_vertices <= 2_000_000:
        raise ValueError(f"n_vertices must be in [200, 2000000], got {n_vertices}")

    uv, tris, spacing = _lattice(int(n_vertices))
    geo = _Geometry(identity)
    y_tip = geo.y_tip
    x, y = _LatticeMap(geo, y_tip)(uv)
    z = geo.height(x, y)
    neutral = np.stack([x, y, z], axis=1)
    origin = np.array([0.0, y_tip, float(geo.height(np.zeros(1), np.array([y_tip]))[0])])
    disp = geo.displacement(x, y, expression)
    vertices = neutral + disp - origin
    vertices[np.abs(vertices) < 1e-12] = 0.0  # the tip vertex exactly at the origin
    faces = np.array(tris, dtype=np.int64)
    if expression.surprise > 0:
        faces = faces[~_lip_bridges(faces, x, y, disp, geo, spacing)]
    corners_xy = np.array([[geo.hw, geo.y_m], [-geo.hw, geo.y_m]])
    corners = np.c_[corners_xy, geo.height(corners_xy[:, 0], corners_xy[:, 1])]
    corners = corners + geo.displacement(corners_xy[:, 0], corners_xy[:, 1], expression) - origin
    return SyntheticFace(
        vertices=vertices,
        faces=faces,
        nose_tip=np.zeros(3),
        nose_base=_nose_base(geo, expression, y_tip, origin),
        symmetry_normal=np.array([1.0, 0.0, 0.0]),
        uv=np.array(uv),
        mouth_corners=corners,
        identity=identity,
        expression=expression,
    )


def _lip_bridges(faces, x, y, disp, geo: _Geometry, spacing: float) -> np.ndarray:
    """Triangles joining the upper and the lower lip that the opened jaw stretches apart."""
    ys = y[faces]
    straddle = (ys.min(axis=1) < geo.y_m) & (ys.max(axis=1) >= geo.y_m)
    in_mouth = np.abs(x[faces]).mean(axis=1) < geo.hw
    dy = disp[:, 1][faces]
    opened = (dy.max(axis=1) - dy.min(axis=1)) > 0.35 * spacing
    return straddle & in_mouth & opened


def sphere_mesh(radius: float = 80.0, n: int = 22, center=(0.0, 0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """A triangulated sphere without its two polar caps (``n`` rings of ``2n`` vertices), mm:
    a surface that is not a face, for checks that must refuse one."""
    th, ph = np.meshgrid(np.linspace(0.1, np.pi - 0.1, n), np.linspace(0, 2 * np.pi, 2 * n, endpoint=False),
                         indexing="ij")
    v = radius * np.c_[(np.sin(th) * np.cos(ph)).ravel(), (np.sin(th) * np.sin(ph)).ravel(), np.cos(th).ravel()]
    i = np.arange(n * 2 * n).reshape(n, 2 * n)
    j = np.roll(i, -1, axis=1)
    a, b, c, d = i[:-1].ravel(), j[:-1].ravel(), j[1:].ravel(), i[1:].ravel()
    return v + np.asarray(center, dtype=np.float64), np.r_[np.c_[a, b, c], np.c_[a, c, d]]


def plane_mesh(size: float = 200.0, n: int = 30, z: float = 0.0) -> tuple[np.ndarray, np.ndarray]:
    """A flat square ``size`` mm wide at height ``z``, ``n`` x ``n`` vertices: not a face either."""
    x, y = np.meshgrid(np.linspace(-size / 2, size / 2, n), np.linspace(-size / 2, size / 2, n))
    v = np.c_[x.ravel(), y.ravel(), np.full(n * n, float(z))]
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()
    return v, np.r_[np.c_[a, b, c], np.c_[a, c, d]]
