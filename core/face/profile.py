"""Plane sections of a triangle surface, the central profile and its two landmarks.

The central profile is where the face's symmetry plane cuts the surface (Wang et al. 2006, section 3.1).
``plane_section`` returns the cut as ordered polylines (vectorised edge crossings, chained through
the triangles they share); ``central_profile`` joins the pieces a hole or an open mouth breaks it
into; ``nose_landmarks`` finds the nose tip and nose base on it.

Landmarks (the paper's eq. 3-5, whose text is garbled; this is the clear intent):
- nose tip = the profile point farthest from the line through the profile's two end points;
- nose base = the first extremum of that distance going from the nose tip toward the forehead,
  i.e. the bottom of the valley at the root of the nose between the eyes (the nasion).
The paper reads "toward the forehead" off the scanner's y axis. Here the profile's own shape decides,
so a face may arrive in any orientation: above the tip the profile runs nearly straight along the
nose ridge, below it bends back under the nose and again at the lips. Within ``_TURN_ARC_MM`` of
arc from the tip, the profile (smoothed over 2 mm) turns by at least 95 degrees more on the chin
side than on the forehead side on every procedural, ICT and Surrey face tried (45 faces, with
expressions). A face pitched toward the scanner hides the underside of its nose (and a Surrey-like
flat profile bends little anyway), so this difference can be small; then a second cue decides, the
nose's length: going away from the tip, the profile first turns concave (by ``_ROOT_TURN_DEG``,
the root of the nose) 30-50 mm along the ridge on the forehead side (the nasion) but only 15-35 mm
away on the chin side (the subnasale, or where a bridge across the hidden underside meets the lip).
On 400 simulated raw scans cut by their true symmetry plane this puts the chin side first in every
case whose tip is the nose (margin >= 10 mm in 99 %), including those whose bending differs by only
11-30 degrees. Either cue must be clear (``_MIN_TURN_DIFF_DEG``, ``_MIN_ROOT_DIFF_MM``) and two
clear cues must agree; otherwise there is no face. Valleys of the distance
are looked for on the smoothed distance (scanner noise makes false ones). When the forehead side
has no valley within ``_BASE_MAX_ARC_MM`` (the end-point line leans, e.g. when a neck is part of
the profile) the nose base is the deepest point of the nose root under the line from the tip to
the forehead end of the profile.

Which peak is the tip: eq. 3 takes the farthest point; an expression that pushes the lips forward
can put them as far out as the nose. ``tip_candidates`` lists the peaks of the distance near a
given point, so a caller can try the next one when the farthest has no nose ridge.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..errors import NotAFace
from ..geometry.mesh import validate_mesh

_RESAMPLE_MM = 0.5  # arc-length step of the resampled profile
_SMOOTH_MM = 2.0  # Gaussian smoothing of the distance function along the arc
_VALLEY_RISE_MM = 1.0  # a valley counts once the distance climbs this much back out of it
_VALLEY_MIN_ARC_MM = 5.0  # valleys closer to the tip than this are the tip's own noise
_BASE_MAX_ARC_MM = 90.0  # the root of the nose is within this arc length of the tip
_TURN_ARC_MM = (5.0, 50.0)  # arc window (from the tip) where the bending of each side is compared
_TURN_STEP_MM = 5.0
_TURN_SMOOTH_MM = 3.0
_MIN_TURN_DIFF_DEG = 30.0
_WEAK_TURN_DIFF_DEG = 10.0  # below the clear difference: still counts against a contradicting root cue
_ROOT_TURN_DEG = 20.0  # concave turning (opposite to the tip's own turn) that marks the root of the nose
_ROOT_MAX_ARC_MM = 100.0
_MIN_ROOT_DIFF_MM = 10.0
_PEAK_SEPARATION_MM = 10.0  # distinct peaks of the distance (tip candidates) are this far apart in arc
_NEAR_MM = 35.0  # how far from a given nose candidate the tip may be
_MAX_GAP_MM = 40.0  # pieces of a broken profile are joined across gaps up to this length

def plane_section(vertices, faces, point, normal) -> list[np.ndarray]:
    """Ordered polylines (each (K, 3)) where the plane through ``point`` with ``normal`` cuts the mesh.

    A closed loop is returned with its first point repeated at the end. Vertices lying exactly on
    the plane count as being on its positive side, which keeps every crossing a clean edge crossing.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    v, f = validate_mesh(vertices, faces, "section mesh")
    n = np.asarray(normal, dtype=np.float64)
    n = n / np.linalg.norm(n)
    s = (v - np.asarray(point, dtype=np.float64)) @ n
    pos = s >= 0
    side = pos[f]
    cut = side.any(axis=1) & ~side.all(axis=1)
    fc = f[cut]
    if len(fc) == 0:
        return []
    # the three edges of each cut triangle, as (a, b) pairs
    ea = fc[:, [0, 1, 2]]
    eb = fc[:, [1, 2, 0]]
    crosses = pos[ea] != pos[eb]  # exactly two per cut triangle
    lo, hi = np.minimum(ea, eb), np.maximum(ea, eb)
    key = lo * len(v) + hi
    keys, node = np.unique(key[crosses], return_inverse=True)
    node = node.reshape(-1, 2)  # rows keep triangle order since crosses has two per row
    k_lo, k_hi = keys // len(v), keys % len(v)
    t = s[k_lo] / (s[k_lo] - s[k_hi])
    points = v[k_lo] + t[:, None] * (v[k_hi] - v[k_lo])
    m = len(keys)
    adj = coo_matrix((np.ones(len(node)), (node[:, 0], node[:, 1])), shape=(m, m)).tocsr()
    adj = ((adj + adj.T) > 0).astype(np.int8)
    count, labels = connected_components(adj, directed=False)
    degree = np.asarray(adj.sum(axis=1)).ravel()
    return [_ordered_chain(adj, degree, np.flatnonzero(labels == c), points) for c in range(count)]


def _ordered_chain(adj, degree, members: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Walk one connected piece of the section from an end (or anywhere, for a loop)."""
    from scipy.sparse.csgraph import depth_first_order

    ends = members[degree[members] == 1]
    start = ends[0] if len(ends) else members[0]
    order = depth_first_order(adj, start, directed=False, return_predecessors=False)
    chain = points[order]
    if len(ends) == 0 and len(order) > 2:
        chain = np.vstack([chain, chain[:1]])
    return chain


def _split_at_gaps(polyline: np.ndarray, max_gap: float) -> list[np.ndarray]:
    """``polyline`` cut at segments longer than ``max_gap``: a section through a triangle that
    spans more than a gap (a stray vertex far off) is no measured surface, and its length would
    set the resampled profile's size. Pieces of one point are dropped."""
    long_ = np.flatnonzero(np.linalg.norm(np.diff(polyline, axis=0), axis=1) > max_gap)
    if len(long_) == 0:
        return [polyline]
    parts = np.split(polyline, long_ + 1)
    return [p for p in parts if len(p) > 1]


def polyline_length(polyline: np.ndarray) -> float:
    return float(np.linalg.norm(np.diff(polyline, axis=0), axis=1).sum())


def central_profile(vertices, faces, point, normal, anchor=None, max_gap: float = _MAX_GAP_MM) -> np.ndarray:
    """The central profile: the plane section through ``anchor``'s piece, rejoined across gaps.

    Starts from the piece nearest ``anchor`` (the longest piece when None), then repeatedly attaches
    the piece whose end is nearest one of the profile's ends, while that gap is at most ``max_gap``
    mm: holes and an open mouth break the section, and the nose landmarks need the whole curve.
    A closed loop (a complete head) is opened at the point farthest from ``anchor``.
    Raises ValueError when the plane misses the surface.
    """
    pieces = [part for p in plane_section(vertices, faces, point, normal) for part in _split_at_gaps(p, max_gap)]
    if not pieces:
        raise NotAFace("could not find a face: the symmetry plane does not cut the surface")
    if anchor is None:
        first = int(np.argmax([polyline_length(p) for p in pieces]))
    else:
        a = np.asarray(anchor, dtype=np.float64)
        first = int(np.argmin([np.linalg.norm(p - a, axis=1).min() for p in pieces]))
    chain = pieces.pop(first)
    if len(chain) > 2 and np.array_equal(chain[0], chain[-1]):
        ref = chain.mean(axis=0) if anchor is None else np.asarray(anchor, dtype=np.float64)
        cut = int(np.argmax(np.linalg.norm(chain[:-1] - ref, axis=1)))
        chain = np.vstack([chain[cut + 1 : -1], chain[: cut + 1]])
    while pieces:
        best = None
        for i, p in enumerate(pieces):
            ends = np.array([[np.linalg.norm(chain[-1] - p[0]), np.linalg.norm(chain[-1] - p[-1])],
                             [np.linalg.norm(chain[0] - p[-1]), np.linalg.norm(chain[0] - p[0])]])
            j = np.unravel_index(np.argmin(ends), ends.shape)
            if best is None or ends[j] < best[0]:
                best = (ends[j], i, j)
        gap, i, (at_start, flip) = best
        if gap > max_gap:
            break
        p = pieces.pop(i)
        p = p[::-1] if flip else p
        chain = np.vstack([p, chain]) if at_start else np.vstack([chain, p])
    return chain


@dataclass(frozen=True)
class NoseLandmarks:
    """Nose tip and nose base found on a profile, with the evidence for them.

    ``tip``/``base``: points (3,) on the profile. ``prominence``: distance of the tip from the
    end-point line minus that of the nose base, in mm (how far the nose stands out of the face).
    ``profile``: the profile resampled every 0.5 mm and oriented from the chin end to the forehead
    end. ``measured`` (K,) is False for samples on a straight bridge across a gap (a hole, an open
    mouth). ``tip_index``/``base_index`` index it. ``bridge_arc``: arc length (mm) from the tip to the
    nose base. ``bend_forehead``/``bend_chin``: how much (degrees) the profile turns within
    ``_TURN_ARC_MM`` of the tip on either side (see the module docstring).
    ``root_forehead``/``root_chin``: arc length (mm) from the tip at which the profile first turns
    concave by ``_ROOT_TURN_DEG`` on either side (inf if it does not within ``_ROOT_MAX_ARC_MM``).
    ``outward``: unit vector from the end-point line toward the tip (out of the face).
    """

    tip: np.ndarray
    base: np.ndarray
    prominence: float
    profile: np.ndarray
    measured: np.ndarray
    tip_index: int
    base_index: int
    bridge_arc: float
    bend_forehead: float
    bend_chin: float
    root_forehead: float
    root_chin: float
    outward: np.ndarray


def resample_polyline(polyline: np.ndarray, step: float = _RESAMPLE_MM) -> np.ndarray:
    """Points every ``step`` mm of arc length along ``polyline`` (both ends kept)."""
    return _resample(polyline, step)[0]


def _resample(polyline: np.ndarray, step: float):
    """``resample_polyline`` plus a mask of the samples that lie on measured surface: False inside
    a segment much longer than the section's typical one (a bridge across a hole or an open mouth)."""
    seg = np.linalg.norm(np.diff(polyline, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    keep = np.concatenate([[True], seg > 0])
    arc, pts = arc[keep], polyline[keep]
    if arc[-1] <= 0:
        return pts[:1], np.ones(1, dtype=bool)
    samples = np.linspace(0.0, arc[-1], max(2, int(np.ceil(arc[-1] / step)) + 1))
    out = np.column_stack([np.interp(samples, arc, pts[:, k]) for k in range(3)])
    lengths = np.diff(arc)
    long_ = lengths > max(3.0, 4.0 * float(np.median(lengths)))
    seg_of = np.clip(np.searchsorted(arc, samples, side="right") - 1, 0, len(lengths) - 1)
    inside = (samples > arc[seg_of] + 1e-9) & (samples < arc[seg_of + 1] - 1e-9)
    return out, ~(long_[seg_of] & inside)


def _first_valley(d: np.ndarray, start: int, step: int, min_offset: int, rise: float):
    """Index of the first valley of ``d`` walking from ``start`` in direction ``step`` (+1/-1).

    A valley is a running minimum after which ``d`` climbs back by at least ``rise``. Returns None
    when ``d`` never climbs back (no valley before the end of the profile).
    """
    idx = np.arange(start + step * min_offset, -1 if step < 0 else len(d), step)
    if len(idx) < 2:
        return None
    seq = d[idx]
    run_min = np.minimum.accumulate(seq)
    above = np.flatnonzero(seq - run_min >= rise)
    if len(above) == 0:
        return None
    first_rise = above[0]
    return int(idx[int(np.argmin(seq[: first_rise + 1]))])


def _distance(profile: np.ndarray):
    """Resampled profile, measured mask, the smoothed distance of every sample to the end-point
    line and the samples' offsets from that line."""
    from scipy.ndimage import gaussian_filter1d

    pts, measured = _resample(np.asarray(profile, dtype=np.float64), _RESAMPLE_MM)
    if len(pts) < 20:
        raise NotAFace("could not find a face: the central profile is too short")
    a, b = pts[0], pts[-1]
    axis = b - a
    length = np.linalg.norm(axis)
    if length <= 0:
        raise NotAFace("could not find a face: the central profile is closed")
    axis /= length
    rel = pts - a
    perp = rel - np.outer(rel @ axis, axis)
    d = gaussian_filter1d(np.linalg.norm(perp, axis=1), _SMOOTH_MM / _RESAMPLE_MM, mode="nearest")
    return pts, measured, d, perp


def _allowed(pts: np.ndarray, near, near_mm: float) -> np.ndarray:
    if near is None:
        return np.ones(len(pts), bool)
    allowed = np.linalg.norm(pts - np.asarray(near, dtype=np.float64), axis=1) <= near_mm
    if not allowed.any():
        raise NotAFace("could not find a face: the central profile does not pass by the nose candidate")
    return allowed


def tip_candidates(profile: np.ndarray, near=None, near_mm: float = _NEAR_MM, count: int = 3) -> np.ndarray:
    """Up to ``count`` peaks (K, 3) of the distance to the end-point line within ``near_mm`` of
    ``near``, farthest first, at least ``_PEAK_SEPARATION_MM`` of arc apart: eq. 3's tip, then the
    next candidates (see the module docstring)."""
    pts, _, d, _ = _distance(profile)
    allowed = _allowed(pts, near, near_mm)
    inner = np.zeros(len(d), bool)
    inner[1:-1] = (d[1:-1] >= d[:-2]) & (d[1:-1] >= d[2:])
    best = int(np.flatnonzero(allowed)[np.argmax(d[allowed])])
    inner[best] = True  # the window's maximum may lie on its edge
    order = np.flatnonzero(inner & allowed)
    order = order[np.argsort(-d[order], kind="stable")]
    sep = _PEAK_SEPARATION_MM / _RESAMPLE_MM
    chosen: list[int] = []
    for i in order:
        if len(chosen) == count:
            break
        if all(abs(i - j) >= sep for j in chosen):
            chosen.append(int(i))
    return pts[chosen].copy()


def nose_landmarks(profile: np.ndarray, forehead=None, near=None, near_mm: float = _NEAR_MM) -> NoseLandmarks:
    """Nose tip and nose base on a central profile (ordered (K, 3) polyline), see the module doc.

    ``forehead``: a vector pointing roughly from the chin to the forehead, when the caller knows
    (e.g. from a previous alignment); otherwise the profile's shape decides. ``near``: a point
    known to be near the nose tip (the tip is sought within ``near_mm`` of it); a profile that runs
    on over the chin and neck can have its farthest point from the end-point line at the chin.
    Raises ValueError "could not find a face" when the profile has no nose.
    """
    pts, measured, d, perp = _distance(profile)
    allowed = _allowed(pts, near, near_mm)
    tip = int(np.flatnonzero(allowed)[np.argmax(d[allowed])])
    out = perp[tip] / max(np.linalg.norm(perp[tip]), 1e-300)
    min_off = int(round(_VALLEY_MIN_ARC_MM / _RESAMPLE_MM))
    bend_fwd, bend_bwd = _bending(pts, tip, +1), _bending(pts, tip, -1)
    root_fwd, root_bwd = _root_arc(pts, tip, +1), _root_arc(pts, tip, -1)
    if forehead is None:
        flip = _chin_side_forward(bend_fwd, bend_bwd, root_fwd, root_bwd)
    else:
        flip = float((pts[-1] - pts[0]) @ np.asarray(forehead, dtype=np.float64)) < 0
    if flip:
        pts, d, measured = pts[::-1].copy(), d[::-1].copy(), measured[::-1].copy()
        tip = len(pts) - 1 - tip
        bend_fwd, bend_bwd = bend_bwd, bend_fwd
        root_fwd, root_bwd = root_bwd, root_fwd
    base = _first_valley(d, tip, +1, min_off, _VALLEY_RISE_MM)
    max_off = int(round(_BASE_MAX_ARC_MM / _RESAMPLE_MM))
    if base is None or base - tip > max_off:
        base = _deepest_below_chord(pts, tip, min(len(pts) - 1, tip + max_off))
    return NoseLandmarks(
        tip=pts[tip].copy(),
        base=pts[base].copy(),
        prominence=float(d[tip] - d[base]),
        profile=pts,
        measured=measured,
        tip_index=tip,
        base_index=base,
        bridge_arc=float((base - tip) * _RESAMPLE_MM),
        bend_forehead=float(bend_fwd),
        bend_chin=float(bend_bwd),
        root_forehead=root_fwd[0] if root_fwd[1] else float("inf"),
        root_chin=root_bwd[0] if root_bwd[1] else float("inf"),
        outward=out,
    )


def _chin_side_forward(bend_fwd: float, bend_bwd: float, root_fwd, root_bwd) -> bool:
    """Whether the profile's forward side is the chin side, from its bending and the root of the
    nose (see the module docstring). ``root_*``: ``_root_arc`` of either side."""
    bend = bend_fwd - bend_bwd  # > 0: the forward side bends more, like a chin side
    by_bend = abs(bend) >= _MIN_TURN_DIFF_DEG
    # a side's concave turn is the chin's when the other side runs clearly longer without one
    fwd_root = root_fwd[1] and root_fwd[0] + _MIN_ROOT_DIFF_MM <= root_bwd[0]
    bwd_root = root_bwd[1] and root_bwd[0] + _MIN_ROOT_DIFF_MM <= root_fwd[0]
    by_root = fwd_root or bwd_root
    if by_bend and by_root and (bend > 0) != fwd_root:
        raise NotAFace(
            "could not find a face: the central profile's bending and the length of its nose disagree on "
            f"which side is the chin (bending {bend_fwd:.0f} and {bend_bwd:.0f} degrees, concave turns "
            f"{root_fwd[0]:.0f} and {root_bwd[0]:.0f} mm from the peak)"
        )
    if by_bend:
        return bend > 0
    if by_root and not (abs(bend) >= _WEAK_TURN_DIFF_DEG and (bend > 0) != fwd_root):
        return fwd_root
    raise NotAFace(
        "could not find a face: the central profile bends alike on both sides of its peak "
        f"({bend_fwd:.0f} and {bend_bwd:.0f} degrees) and does not show which side the nose's ridge is "
        f"on (concave turns {root_fwd[0]:.0f} and {root_bwd[0]:.0f} mm from it), so it has no nose"
    )


def _side_steps(pts: np.ndarray, tip: int, step: int, arcs_mm):
    """Unit directions of the profile (smoothed over ``_TURN_SMOOTH_MM``) between the samples at
    the given arc lengths from the tip, walking away from it in direction ``step`` (+1/-1)."""
    from scipy.ndimage import gaussian_filter1d

    idx = tip + step * np.round(np.asarray(arcs_mm) / _RESAMPLE_MM).astype(int)
    idx = idx[(idx >= 0) & (idx < len(pts))]
    if len(idx) < 3:
        return None, idx
    smooth = gaussian_filter1d(pts, _TURN_SMOOTH_MM / _RESAMPLE_MM, axis=0, mode="nearest")[idx]
    seg = np.diff(smooth, axis=0)
    seg /= np.maximum(np.linalg.norm(seg, axis=1), 1e-300)[:, None]
    return seg, idx


def _root_arc(pts: np.ndarray, tip: int, step: int) -> tuple[float, bool]:
    """Where the root of the nose is on one side: ``(arc, True)``, the arc length (mm) from the tip
    at which the profile's concave turning, walking away from the tip in direction ``step``
    (+1/-1), first adds up to ``_ROOT_TURN_DEG``; ``(arc, False)`` when it does not within the
    ``arc`` mm searched (``_ROOT_MAX_ARC_MM`` or the end of the profile). Concave: turning the
    other way than the profile turns at the tip (the farthest point from the end-point line, where
    the profile is convex)."""
    arcs = np.arange(0.0, _ROOT_MAX_ARC_MM + _TURN_STEP_MM, _TURN_STEP_MM)
    seg, idx = _side_steps(pts, tip, step, arcs)
    searched = float(arcs[max(len(idx) - 1, 0)])
    before = tip - step * int(round(_TURN_STEP_MM / _RESAMPLE_MM))
    if seg is None or not 0 <= before < len(pts):
        return searched, False
    across, _ = _side_steps(pts, before, step, [0.0, _TURN_STEP_MM, 2 * _TURN_STEP_MM])
    if across is None:
        return searched, False
    axis = np.cross(across[0], across[1])  # the turn at the tip, convex by construction
    if np.linalg.norm(axis) < 1e-9:
        return searched, False
    sin = np.cross(seg[:-1], seg[1:]) @ (axis / np.linalg.norm(axis))
    cos = np.einsum("ij,ij->i", seg[:-1], seg[1:])
    concave = np.cumsum(np.clip(-np.degrees(np.arctan2(sin, cos)), 0.0, None))
    hit = np.flatnonzero(concave >= _ROOT_TURN_DEG)
    return (float(arcs[hit[0] + 1]), True) if len(hit) else (searched, False)


def _bending(pts: np.ndarray, tip: int, step: int) -> float:
    """Total turning angle (degrees) of the profile within ``_TURN_ARC_MM`` of the tip, one side.

    ``pts`` is sampled every ``_RESAMPLE_MM``; it is smoothed over ``_TURN_SMOOTH_MM`` and walked
    in ``_TURN_STEP_MM`` steps, so scanner noise adds little turning (at 2 mm steps, 0.3 mm of
    noise alone turns a profile by 100 degrees over 45 mm). A straight bridge across a gap counts
    as profile: its corners stand for the turning of the missing part (a scan turned away loses
    the underside of the nose, whose turn is what tells the chin side).
    """
    seg, _ = _side_steps(pts, tip, step, np.arange(_TURN_ARC_MM[0], _TURN_ARC_MM[1] + 1e-9, _TURN_STEP_MM))
    if seg is None:
        return 0.0
    cos = np.clip(np.einsum("ij,ij->i", seg[1:], seg[:-1]), -1.0, 1.0)
    return float(np.degrees(np.arccos(cos)).sum())


def _deepest_below_chord(pts: np.ndarray, tip: int, end: int) -> int:
    """Index in (tip, end] farthest from the line through ``pts[tip]`` and ``pts[end]``."""
    if end <= tip + 1:
        raise NotAFace("could not find a face: the central profile ends at the nose tip")
    axis = pts[end] - pts[tip]
    axis /= max(np.linalg.norm(axis), 1e-300)
    rel = pts[tip + 1 : end + 1] - pts[tip]
    dist = np.linalg.norm(rel - np.outer(rel @ axis, axis), axis=1)
    return tip + 1 + int(np.argmax(dist))
