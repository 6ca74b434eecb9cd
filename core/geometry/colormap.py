"""Per-vertex colours for result attributes: perceptual colour maps as linear-RGB RGBA.

Blender colour attributes (FLOAT_COLOR) hold scene-linear values, so the maps are defined
by sRGB anchors, interpolated in sRGB (where they were designed to be even) and converted
to linear at the end.

- ``sequential``: viridis (van der Walt & Smith, CC0), the 9 anchors of viridis(9); dark
  blue-purple for low values, yellow for high ones, monotonic in lightness.
- ``diverging``: ColorBrewer RdBu reversed, blue (negative) - white (0) - red (positive).

Missing values (NaN) are drawn grey in both.
"""

from __future__ import annotations

import numpy as np

_VIRIDIS = ("440154", "472D7B", "3B528B", "2C728E", "21908C", "27AD81", "5DC863", "AADC32", "FDE725")
_BLUE_WHITE_RED = ("053061", "2166AC", "4393C3", "92C5DE", "D1E5F0", "F7F7F7",
                   "FDDBC7", "F4A582", "D6604D", "B2182B", "67001F")
NAN_COLOR = (0.2, 0.2, 0.2)  # linear grey (about 50 % sRGB)


def _anchors(hex_colors) -> np.ndarray:
    return np.array([[int(h[i:i + 2], 16) / 255.0 for i in (0, 2, 4)] for h in hex_colors])


def srgb_to_linear(srgb, dtype=np.float64) -> np.ndarray:
    """The sRGB transfer function inverted (IEC 61966-2-1): display values -> linear light,
    elementwise, clipped to [0, 1] and computed in ``dtype`` (photo colours use float32, the
    precision Blender stores them in)."""
    c = np.clip(np.asarray(srgb, dtype=dtype), 0.0, 1.0)
    return np.where(c <= 0.04045, c / 12.92, ((c + 0.055) / 1.055) ** 2.4).astype(dtype, copy=False)


def linear_to_srgb(linear, dtype=np.float64) -> np.ndarray:
    """Linear light -> sRGB display values, the inverse of ``srgb_to_linear`` (clipped to [0, 1])."""
    v = np.clip(np.asarray(linear, dtype=dtype), 0.0, 1.0)
    return np.where(v <= 0.0031308, v * 12.92, 1.055 * v ** (1 / 2.4) - 0.055).astype(dtype, copy=False)


def _values(values) -> np.ndarray:
    v = np.asarray(values, dtype=np.float64)
    if v.ndim != 1:
        raise ValueError(f"values must be a 1-D array (one per vertex), got shape {v.shape}")
    return v


def _lookup(t: np.ndarray, anchors: np.ndarray) -> np.ndarray:
    """RGBA (N, 4) float32 for positions ``t`` in [0, 1] (NaN -> grey) along sRGB ``anchors``."""
    out = np.empty((len(t), 4), dtype=np.float32)
    out[:, 3] = 1.0
    grid = np.linspace(0.0, 1.0, len(anchors))
    ok = ~np.isnan(t)
    tc = np.clip(t[ok], 0.0, 1.0)
    srgb = np.column_stack([np.interp(tc, grid, anchors[:, k]) for k in range(3)])
    out[ok, :3] = srgb_to_linear(srgb)
    out[~ok, :3] = NAN_COLOR
    return out


def sequential(values, vmin=None, vmax=None) -> np.ndarray:
    """Viridis colours (N, 4) for ``values`` scaled from ``vmin`` (dark) to ``vmax`` (yellow).

    The range defaults to the finite values' min and max; values outside it are clamped;
    a constant input maps to the middle colour.
    """
    v = _values(values)
    finite = v[np.isfinite(v)]
    if vmin is None:
        vmin = finite.min() if finite.size else 0.0
    if vmax is None:
        vmax = finite.max() if finite.size else 1.0
    lo, hi = float(vmin), float(vmax)
    if not (np.isfinite(lo) and np.isfinite(hi)) or hi < lo:
        raise ValueError(f"colour range must be finite with vmin <= vmax, got [{lo}, {hi}]")
    with np.errstate(invalid="ignore"):
        t = np.full_like(v, 0.5) if hi == lo else (v - lo) / (hi - lo)
    t[np.isnan(v)] = np.nan
    return _lookup(t, _anchors(_VIRIDIS))


def diverging(values, limit=None) -> np.ndarray:
    """Blue-white-red colours (N, 4), white at 0, full blue/red at -limit/+limit.

    ``limit`` defaults to the largest finite absolute value; signed distances and
    displacements keep their sign readable.
    """
    v = _values(values)
    finite = np.abs(v[np.isfinite(v)])
    lim = (float(finite.max()) if finite.size else 0.0) if limit is None else float(limit)
    if not np.isfinite(lim) or lim < 0:
        raise ValueError(f"limit must be a finite non-negative number, got {limit}")
    with np.errstate(invalid="ignore", divide="ignore"):
        t = np.full_like(v, 0.5) if lim == 0 else 0.5 + 0.5 * v / lim
    t[np.isnan(v)] = np.nan
    return _lookup(t, _anchors(_BLUE_WHITE_RED))


def mask_colors(mask, kept=(0.8, 0.8, 0.8), discarded=(0.9, 0.1, 0.1)) -> np.ndarray:
    """Two-colour RGBA (N, 4): ``kept`` where ``mask`` is true, ``discarded`` elsewhere (linear RGB)."""
    m = np.asarray(mask)
    if m.ndim != 1:
        raise ValueError(f"mask must be a 1-D array (one per vertex), got shape {m.shape}")
    colors = np.array([discarded, kept], dtype=np.float32)
    if colors.shape != (2, 3) or (colors < 0).any() or (colors > 1).any():
        raise ValueError("kept and discarded must be RGB triples in [0, 1]")
    out = np.ones((len(m), 4), dtype=np.float32)
    out[:, :3] = colors[m.astype(bool).astype(np.intp)]
    return out
