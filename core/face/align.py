"""Canonical alignment of a face scan in any pose (Wang et al. 2006, section 3.1), fully automatic.

1. Clean: drop small floating pieces, repair spikes (``core.face.segment``).
2. Segment: nose-tip candidates by local prominence (``core.face.segment.nose_candidates``); the sphere of
   ``SEGMENT_RADIUS_MM`` around the best one is the face region, so the symmetry search does not
   see shoulders, hair or the back of the head.
3. Symmetry plane by mirror registration (``core.face.symmetry``), searched among the planes through
   the candidate that contain the way the nose points.
4. Central profile, nose tip and nose base (``core.face.profile``), canonical frame (``core.face.frame``:
   origin at the nose tip, +x the subject's left, +y toward the forehead, +z out of the face, turned
   by ``tilt_deg`` about x).
5. Twice: re-cut the region around the face with the crop cylinder enlarged by ``_RECROP_SCALE``
   (and at most ``_RECROP_DEPTH_MM`` behind the tip), refine the plane from the current one, and
   find the landmarks again, so the result does not depend on where the scan happens to end. In the
   second round, when the mirror image overlaps less than ``_NEAR_OVERLAP`` (a face turned far away),
   the plane is the most symmetric of it and its tilted neighbours
   (``core.face.symmetry.symmetry_plane_near``): such faces have basins 8-15 degrees beside the right
   plane that pass every check, and which one the search stopped in must not decide the answer. Then
   re-cut and fit the plane to every vertex of the region (``core.face.symmetry.symmetry_plane_fit``;
   from the second re-cut on when the first refined the plane by mirror registration) until two fits
   in a row differ by less than ``_SETTLED_DEG`` (at most ``_RECROP_ROUNDS + _SETTLE_ROUNDS`` re-cuts
   in all): region, plane and landmarks depend on each other. Mirror registration finds the basin, but on a face
   turned far away its plane depends on the point sample by up to 1-2 degrees, so a 0.01 mm jitter
   (which changes the sample) moved it by 0.4-0.5 degrees; the fit is a smooth function of the
   vertices, the same from any start in the basin, and the settled answer is the same for a
   shuffled (bit for bit), jittered or differently threaded run (``benchmarks/align_reproducibility.py``).
6. Nose tip: the paper's eq. 3 point (farthest from the line through the profile's ends) depends
   on where the profile ends. The paper's profiles end where its crop does, so the tip is found
   again by eq. 3 on the part of the profile inside the crop cylinder's y range (chin to forehead:
   the line through its ends is close to the face's vertical, and the farthest point is the
   pronasale, the face data's nose tip). Samples bridging a hole are not candidates, and the
   farthest point is the centre of the peak within ``_TIP_BAND_MM`` of its top (a nose's top is flat
   within the scanner's noise).
7. Checks, else NotAFace("could not find a face: ...", a ValueError): the mirror image overlaps the surface on
   at least ``MIN_OVERLAP`` of the points; the symmetry residual is at most ``max_residual``
   (default ``MAX_RESIDUAL_MM``); the nose stands at least ``MIN_NOSE_MM`` out of the nose base's
   line; its ridge (tip to nose base) is at least ``MIN_BRIDGE_MM`` long; the cheeks beside the nose
   tip lie well behind it (``_BESIDE_TIP``: spheres, planes, boxes, bumps and chins have no such
   narrow, long nose); the tip found lies within
   ``_MAX_DRIFT_MM`` of the nose candidate the attempt started from.

If a candidate fails, the next ones are tried; when every candidate's likeliest plane fails, the
other planes of each candidate's search (``core.face.symmetry.symmetry_planes``), and then all of it
again on regions of ``NARROW_RADIUS_MM``: a face turned far away shows more hair, ear and neck
within the wider sphere, and their mirror images can hold the plane search in a wrong basin.
Last, the planes that failed only because their mirror image overlaps the candidate's sphere on
less than ``MIN_OVERLAP`` (but at least ``_OFF_CENTRE_OVERLAP``): turned about 50 degrees, the
prominence peak lies beside the nose tip and the sphere around it is off the midline. These are
re-cut around the nose found, with planes leaning beside the refined one also tried
(``core.face.symmetry.symmetry_plane_near``), and must pass every check, ``MIN_OVERLAP`` included.

The signs of the frame come from the face's shape only (the nose's side is +z, the long straight
nose ridge is +y, x = y cross z), so a face arriving upside down, turned away or mirrored comes
out the same. Residual threshold: aligned procedural, ICT and Surrey scans (noise up to 0.4 mm,
expressions, 45-degree turns) have symmetry residuals of 0.3-1.3 mm; 2 mm leaves room for noisier
scanners while a surface that is not mirror-symmetric fails the overlap check or exceeds it.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from ..errors import NotAFace
from ..geometry import rigid
from ..geometry.mesh import submesh, validate_mesh
from ..geometry.surface import Surface
from ..registration.point_order import canonical_mesh
from .crop import DEFAULT_ELLIPSE, inside_ellipse
from .frame import DEFAULT_TILT_DEG, canonical_frame
from .profile import central_profile, nose_landmarks, tip_candidates
from .segment import clean_pieces, despike, nose_candidates, piece_nearest, sphere_region
from .symmetry import plane_angle_deg, symmetry_plane, symmetry_plane_fit, symmetry_plane_near, symmetry_planes

MAX_RESIDUAL_MM = 2.0  # symmetry residual above which the surface is not taken for a face
WARN_RESIDUAL_MM = 1.5  # above this the result stands but deserves a look (bad scan?)
MIN_OVERLAP = 0.44  # share of mirrored points that must land on the surface
# a plane whose mirror image overlaps its candidate's sphere on less than MIN_OVERLAP but at least
# this much is tried last, re-cut around its nose (see align_face)
_OFF_CENTRE_OVERLAP = 0.35
MIN_NOSE_MM = 8.0  # how far the nose must stand out
SEGMENT_RADIUS_MM = 100.0
NARROW_RADIUS_MM = 80.0  # the face region tried when no plane holds on the SEGMENT_RADIUS_MM one
_RECROP_SCALE = 1.25  # the re-cut cylinder is the crop ellipse enlarged by this factor
_RECROP_DEPTH_MM = 100.0  # ... and keeps what lies at most this far behind the nose tip
_RECROP_ROUNDS = 2
_FIRST_ROUNDS = 0  # plane refinements before the first re-cut
_X1, _Y1, _A, _B = DEFAULT_ELLIPSE["x1"], DEFAULT_ELLIPSE["y1"], DEFAULT_ELLIPSE["a"], DEFAULT_ELLIPSE["b"]
_MAX_CANDIDATES = 5
_NEAR_OVERLAP = 0.6  # below this overlap (much of one side hidden) the final plane is checked against its neighbours
_SETTLE_ROUNDS = 4  # re-cuts after _RECROP_ROUNDS at most, until two fitted planes differ by less than ...
_SETTLED_DEG = 0.05  # ... this in one re-cut
_TILT_ROUNDS = 1  # refinement rounds of each leaning start of the final plane check ...
_SCREEN_VERTICES = 2000  # ... compared on a copy of the face region simplified to this many vertices
_DISTINCT_DEG = 2.0  # _second_opinion: planes closer than this are one answer
_MAX_DRIFT_MM = 30.0  # the nose tip found may lie this far from the candidate it started from
_ALTERNATIVE_PLANES = 3  # symmetry planes tried per nose candidate after its likeliest one
_TIP_BAND_MM = 0.5  # the nose tip is the centre of the profile's peak within this of its top
_TRACK_MM = 20.0  # once found, the nose tip is sought again only this close to where it was
_PEAK_MM = 2.0  # nose_landmarks' window around a chosen peak of the profile (peaks are 10 mm apart)
_PROFILE_DEPTH_MM = 60.0  # profile samples farther behind the tip are not the face (a neck)
# a nose is narrow: beside its tip the face falls back (|x| range, |y| half-height, least depth mm).
# Aligned faces (200 simulated raw scans): cheeks 25-45 mm out are at least 17 mm behind the tip.
_BESIDE_TIP = (((25.0, 45.0), 10.0, 12.0, "cheeks"),)
# the nose ridge, tip to nose base along the profile: adults 40-60 mm (41 mm is the 5th percentile of
# the aligned simulated faces); a chin taken for a nose has a "ridge" of about 25 mm (the lower lip)
MIN_BRIDGE_MM = 30.0


@dataclass(frozen=True)
class Alignment:
    """Where a face is and how to bring it into the canonical frame (see the module docstring).

    ``rotation``/``translation`` map input coordinates to canonical ones: ``c = x @ R.T + t``.
    Landmarks, plane and profile are in the input's coordinates. ``symmetry_residual`` (mm) and
    ``symmetry_overlap`` and ``symmetry_score`` come from ``core.face.symmetry``; ``nose_prominence`` (mm) from
    ``core.face.profile``.
    """

    rotation: np.ndarray
    translation: np.ndarray
    nose_tip: np.ndarray
    nose_base: np.ndarray
    plane_point: np.ndarray
    plane_normal: np.ndarray
    profile: np.ndarray = field(repr=False)
    symmetry_residual: float
    symmetry_overlap: float
    nose_prominence: float
    tilt_deg: float
    symmetry_score: float = float("nan")

    @property
    def matrix4(self) -> np.ndarray:
        """Input -> canonical as a 4x4 matrix (column vectors, Blender's convention)."""
        return rigid.to_matrix4(self.rotation, self.translation)

    @property
    def high_residual(self) -> bool:
        """True when the symmetry residual is above ``WARN_RESIDUAL_MM`` (a look is advised)."""
        return self.symmetry_residual > WARN_RESIDUAL_MM

    def to_canonical(self, points) -> np.ndarray:
        return rigid.apply(points, self.rotation, self.translation)

    def to_input(self, points) -> np.ndarray:
        r, t = rigid.invert(self.rotation, self.translation)
        return rigid.apply(points, r, t)


def align_face(
    vertices,
    faces,
    *,
    tilt_deg: float = DEFAULT_TILT_DEG,
    segment: bool = True,
    max_residual: float = MAX_RESIDUAL_MM,
) -> Alignment:
    """Align a face scan (any pose, raw or cropped) to the canonical frame; see the module doc.

    ``segment=False`` skips the nose-candidate segmentation (the whole mesh is the face region to
    start from; use it for meshes that are known to be a face only). Raises ValueError naming what is
    wrong ("could not find a face: ...") rather than return a frame it cannot vouch for.
    """
    if not np.isfinite(tilt_deg):
        raise ValueError(f"tilt_deg must be finite, got {tilt_deg}")
    v, f = canonical_mesh(*validate_mesh(vertices, faces, "face"))  # the same answer for any vertex order
    f = f[clean_pieces(v, f)]
    v = despike(v, f)
    if segment:
        cands = nose_candidates(v, f, max_candidates=_MAX_CANDIDATES)
        starts = list(zip(cands.points, cands.outward))
    else:
        starts = [None]
    errors, off_centre = [], []
    # every candidate's likeliest plane first; the other planes of the search only when none holds;
    # the narrower regions only when no plane of the wider ones does
    for radius in (SEGMENT_RADIUS_MM, NARROW_RADIUS_MM) if segment else (None,):
        regions = [_Region(v, f, start, radius) for start in starts]
        for _ in range(1 + _ALTERNATIVE_PLANES):
            for region in regions:
                try:
                    plane = region.next_plane()
                    if plane is None:
                        continue
                    found = _align_from(v, f, region, plane, float(tilt_deg), float(max_residual))
                    if radius == SEGMENT_RADIUS_MM and found.symmetry_overlap < _NEAR_OVERLAP:
                        found = _second_opinion(v, f, region, found, float(tilt_deg), float(max_residual))
                    return found
                except _OffCentre as exc:
                    errors.append(str(exc))
                    off_centre.append((region, plane))
                except ValueError as exc:
                    errors.append(str(exc))
    # last, the planes that failed only on the overlap with their candidate's sphere: a face turned
    # about 50 degrees puts the prominence peak beside the nose tip, toward the side the scanner
    # sees, and the sphere around it is then off the midline, so even the right plane's mirror image
    # overlaps it too little. The re-cut around the nose found re-centres it and the final check holds
    # the full MIN_OVERLAP. Last, because the lower bar lets wrong planes of other candidates reach
    # the re-cut too, where some pass (a plane 60 degrees off through a cheek has been seen to). Their
    # plane refined from the off-centre sphere can stop 10-15 degrees off the right one, so the re-cut
    # also tries planes leaning beside it (``symmetry_plane_near``); that search is kept to this pass:
    # on the planes of the first pass it also makes some wrong planes fit well enough to pass.
    for region, plane in off_centre:
        try:
            return _align_from(v, f, region, plane, float(tilt_deg), float(max_residual), off_centre=True)
        except ValueError as exc:
            errors.append(str(exc))
    tried = f" (nose candidates tried: {len(starts)})" if len(starts) > 1 else ""
    raise NotAFace(errors[0] + tried)


def _second_opinion(v, f, region, found: Alignment, tilt_deg, max_residual) -> Alignment:
    """``found`` or the alignment from the same nose candidate's ``NARROW_RADIUS_MM`` region, whichever
    is more symmetric (lower ``symmetry_score``) when their planes are more than ``_DISTINCT_DEG``
    apart. An alignment whose mirror image overlaps little may be
    a wrong plane that passed every check (a plane 60 degrees off through the cheek of a face turned
    away and up has been seen to, overlap 0.52, residual 1.1 mm); the narrower region sees less hair,
    ear and neck, and there the right plane (overlap 0.76, residual 0.7 mm) is the likelier one.
    Planes closer than that settled in one basin on regions cut alike: their scores differ by the
    region's edge (within 0.2 % on a face turned 39 degrees), which is no reason to move the answer."""
    narrow = _Region(v, f, region.start, NARROW_RADIUS_MM)
    for _ in range(1 + _ALTERNATIVE_PLANES):
        try:
            plane = narrow.next_plane()
            if plane is None:
                break
            other = _align_from(v, f, narrow, plane, tilt_deg, max_residual)
        except ValueError:
            continue
        if plane_angle_deg(other.plane_normal, found.plane_normal) < _DISTINCT_DEG:
            return found
        return other if other.symmetry_score < found.symmetry_score else found
    return found


class _Region:
    """The face region around one nose candidate (the whole mesh without one) and the symmetry
    planes proposed for it, handed out one at a time (``core.face.symmetry.symmetry_planes``)."""

    def __init__(self, v, f, start, radius):
        self.start, self.radius = start, radius
        self.anchor = None if start is None else start[0]
        self._planes = None
        self._done = False
        self._v, self._f = v, f

    def next_plane(self):
        """The next plane to try, None when there is none left. Raises ValueError (once) when the
        candidate has too little surface around it."""
        if self._done:
            return None
        if self._planes is None:
            if self.start is None:
                mask = np.ones(len(self._f), dtype=bool)
            else:
                mask = sphere_region(self._v, self._f, self.anchor, self.radius)
            if mask.sum() < 50:
                self._done = True
                raise NotAFace("could not find a face: too little surface around the nose candidate")
            self.vertices, self.faces, _ = submesh(self._v, self._f, mask)
            self.surface = Surface(self.vertices, self.faces)
            self._planes = symmetry_planes(self.vertices, self.faces, self.surface, through=self.start,
                                           rounds=_FIRST_ROUNDS, alternatives=_ALTERNATIVE_PLANES)
        plane = next(self._planes, None)
        if plane is None:
            self._done = True
        return plane


class _OffCentre(NotAFace):
    """A plane that passed the first checks but for the overlap with its candidate's sphere."""


def _align_from(v, f, region, plane, tilt_deg, max_residual, off_centre=False) -> Alignment:
    rv, rf, anchor = region.vertices, region.faces, region.anchor
    lm = _nose(central_profile(rv, rf, plane.point, plane.normal, anchor=anchor), near=anchor)
    frame = canonical_frame(lm.tip, lm.base, plane.normal, lm.outward, tilt_deg)
    _check_face(plane, lm, rigid.apply(rv, *frame), max_residual, _OFF_CENTRE_OVERLAP)  # fail fast on a wrong candidate
    if plane.overlap < MIN_OVERLAP and not off_centre:
        raise _OffCentre(_overlap_message(plane.overlap))
    fitted = False  # the plane was fitted (``symmetry_plane_fit``) in the round before
    for k in range(_RECROP_ROUNDS + _SETTLE_ROUNDS):
        rv, rf = _recrop(v, f, frame)
        surface = Surface(rv, rf)
        before = plane.normal
        near = k < _RECROP_ROUNDS and (off_centre or (k == _RECROP_ROUNDS - 1 and plane.overlap < _NEAR_OVERLAP))
        if near:
            # the plane must be the most symmetric one around it, whatever basin the search and the
            # refinement stopped in: a face turned far away has basins 8-15 degrees beside the right
            # plane whose mirror images overlap as much and fit roughly (``symmetry_plane_near``)
            screen = {} if off_centre else {"tilt_rounds": _TILT_ROUNDS, "screen_vertices": _SCREEN_VERTICES}
            plane = symmetry_plane_near(rv, rf, surface, initial=(lm.tip, plane.normal), rounds=1, **screen)
        elif k == 0:
            plane = symmetry_plane(rv, rf, surface, initial=(plane.point, plane.normal), rounds=1)
        else:  # settle on the plane fitted to every vertex: it does not depend on a sample
            plane = symmetry_plane_fit(rv, rf, surface, initial=(plane.point, plane.normal))
        up = frame[0].T @ np.array([0.0, 1.0, 0.0])  # the way up found on the whole segment
        profile = central_profile(rv, rf, plane.point, plane.normal, anchor=lm.tip)
        lm = _nose(profile, forehead=up, near=lm.tip, near_mm=_TRACK_MM)
        frame = canonical_frame(lm.tip, lm.base, plane.normal, lm.outward, tilt_deg)
        # then re-cut and fit until the plane settles: region, plane and frame depend on each other,
        # and stopping while they still move would leave the answer to the vertex order's last digits
        if fitted and plane_angle_deg(plane.normal, before) < _SETTLED_DEG:
            break
        fitted = k > 0 and not near
    tip = _refined_tip(lm, frame)
    frame = canonical_frame(tip, lm.base, plane.normal, lm.outward, tilt_deg)
    _check_face(plane, lm, rigid.apply(rv, *frame), max_residual)
    if anchor is not None and np.linalg.norm(tip - anchor) > _MAX_DRIFT_MM:
        raise NotAFace(
            f"could not find a face: the nose tip found lies {np.linalg.norm(tip - anchor):.0f} mm from "
            "the nose candidate it started from"
        )
    r, t = frame
    return Alignment(
        rotation=r,
        translation=t,
        nose_tip=tip,
        nose_base=lm.base,
        plane_point=tip - ((tip - plane.point) @ plane.normal) * plane.normal,
        plane_normal=r[0].copy(),
        profile=lm.profile,
        symmetry_residual=plane.residual,
        symmetry_overlap=plane.overlap,
        symmetry_score=plane.score,
        nose_prominence=lm.prominence,
        tilt_deg=tilt_deg,
    )


def _nose(profile, forehead=None, near=None, near_mm=None):
    """``nose_landmarks`` at the farthest peak of the profile near ``near`` that has a nose (it
    stands out at least ``MIN_NOSE_MM``, its ridge is at least ``MIN_BRIDGE_MM`` long), trying the
    next peaks when the farthest one has none (lips pushed forward by an expression)."""
    window = {} if near_mm is None else {"near_mm": near_mm}
    errors = []
    for peak in tip_candidates(profile, near, **window):
        try:
            lm = nose_landmarks(profile, forehead, near=peak, near_mm=_PEAK_MM)
            _check_nose(lm)
            return lm
        except ValueError as exc:
            errors.append(exc)
    raise errors[0]


def _recrop(v, f, frame):
    """The face region around a frame: the crop cylinder enlarged, cut at a depth behind the tip."""
    canon = rigid.apply(v, *frame)
    s = _RECROP_SCALE
    inside = inside_ellipse(canon, _X1, _Y1, _A * s, _B * s) & (canon[:, 2] > -_RECROP_DEPTH_MM)
    mask = inside[f].all(axis=1)
    mask &= piece_nearest(canon, f, mask, np.zeros(3))
    if mask.sum() < 50:
        raise NotAFace("could not find a face: too little surface around the nose")
    rv, rf, _ = submesh(v, f, mask)
    return rv, rf


def _refined_tip(lm, frame) -> np.ndarray:
    """Eq. 3 again, on the part of the profile inside the crop cylinder's y range and at most
    ``_PROFILE_DEPTH_MM`` behind the tip (a neck below the chin is no end of the face): the
    measured profile within ``_TRACK_MM`` of the current tip farthest from the line through that
    part's two ends. Farthest is taken as the centre of the peak, the distance-weighted mean arc
    position of the samples within ``_TIP_BAND_MM`` of the largest distance (interpolated on the
    profile): the top of a nose is flat within the scanner's noise, and the single farthest sample
    would jump along it with the noise, the vertex order or the plane's last digits."""
    canon = rigid.apply(lm.profile, *frame)
    lo, hi = _Y1 - _B, _Y1 + _B
    inside = np.flatnonzero((canon[:, 1] >= lo) & (canon[:, 1] <= hi) & (canon[:, 2] >= -_PROFILE_DEPTH_MM))
    if len(inside) < 20:
        return lm.tip.copy()
    i0, i1 = inside.min(), inside.max()
    part = canon[i0 : i1 + 1, 1:]
    axis = part[-1] - part[0]
    axis /= max(np.linalg.norm(axis), 1e-300)
    rel = part - part[0]
    dist = np.abs(rel[:, 0] * axis[1] - rel[:, 1] * axis[0])
    dist[~lm.measured[i0 : i1 + 1] | (np.linalg.norm(canon[i0 : i1 + 1], axis=1) > _TRACK_MM)] = -1.0
    if dist.max() < 0:
        return lm.tip.copy()
    return _along(lm.profile[i0 : i1 + 1], _peak_centre(dist, _TIP_BAND_MM))


def _peak_centre(values: np.ndarray, band: float) -> float:
    """Index (fractional) of the centre of the highest peak of ``values``: the mean index of the
    contiguous run of samples within ``band`` of the maximum around it, weighted by their height
    above the band's floor."""
    top = int(np.argmax(values))
    floor = values[top] - band
    low = np.flatnonzero(values < floor)
    start = low[low < top].max() + 1 if (low < top).any() else 0
    stop = low[low > top].min() if (low > top).any() else len(values)
    weight = values[start:stop] - floor
    return float(np.arange(start, stop) @ weight / weight.sum()) if weight.sum() > 0 else float(top)


def _along(polyline: np.ndarray, index: float) -> np.ndarray:
    """The point at fractional sample ``index`` of a polyline (linear between samples)."""
    k = min(int(np.floor(index)), len(polyline) - 2)
    frac = index - k
    return (1.0 - frac) * polyline[k] + frac * polyline[k + 1]


def _check_face(plane, lm, canon_region: np.ndarray, max_residual: float, min_overlap: float = MIN_OVERLAP) -> None:
    if plane.overlap < min_overlap:
        raise NotAFace(_overlap_message(plane.overlap))
    if plane.residual > max_residual:
        raise NotAFace(
            f"could not find a face: symmetry residual {plane.residual:.2f} mm exceeds {max_residual:.2f} mm"
        )
    _check_nose(lm)
    for (lo, hi), half_height, least, where in _BESIDE_TIP:
        depth = _depth_beside(canon_region, lo, hi, half_height)
        if depth is None:
            raise NotAFace(f"could not find a face: no surface {lo:.0f}-{hi:.0f} mm beside the nose tip")
        if depth < least:
            raise NotAFace(
                f"could not find a face: the {where} {lo:.0f}-{hi:.0f} mm beside the nose tip lie only {depth:.1f} mm "
                f"behind it (at least {least:.0f} mm for a nose)"
            )


def _overlap_message(overlap) -> str:
    return (f"could not find a face: the surface is not mirror-symmetric (only {overlap:.0%} of it has a "
            f"mirror counterpart, need {MIN_OVERLAP:.0%})")


def _check_nose(lm) -> None:
    if lm.prominence < MIN_NOSE_MM:
        raise NotAFace(
            f"could not find a face: the nose stands only {lm.prominence:.1f} mm out (need {MIN_NOSE_MM:.0f} mm)"
        )
    if lm.bridge_arc < MIN_BRIDGE_MM:
        raise NotAFace(
            f"could not find a face: the nose ridge is only {lm.bridge_arc:.0f} mm long (at least {MIN_BRIDGE_MM:.0f} mm)"
        )


def _depth_beside(canon: np.ndarray, lo: float, hi: float, half_height: float):
    """Median depth behind the tip (mm) of the surface at |x| in [lo, hi], |y| <= half_height."""
    x, y, z = canon.T
    beside = (np.abs(x) >= lo) & (np.abs(x) <= hi) & (np.abs(y) <= half_height)
    return -float(np.median(z[beside])) if beside.sum() >= 4 else None
