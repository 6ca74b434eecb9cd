"""A virtual range scanner and scan defects: test data without vertex correspondence.

``range_scan`` re-meshes what an orthographic depth camera looking along ``view_direction`` sees:
the surface is rasterised into a depth buffer (front-most surface wins, so occlusion is exact),
every covered pixel becomes a vertex, and the pixel grid is re-triangulated, dropping triangles
seen at grazing angles or across depth discontinuities. The output shares no vertex order with
the input, like a real scan. Defects: Gaussian depth noise, holes, outlier points, spikes, and the
extra surfaces of a raw head scan (neck, shoulders, hair cap, ears) in ``raw_head_scan``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.geometry import rigid
from ..core.geometry.depth_image import DepthGrid, depth_image
from ..core.geometry.mesh import as_points, face_areas, remove_unreferenced, submesh, validate_mesh, vertex_normals


def _view_basis(view_direction, up=(0.0, 1.0, 0.0)) -> np.ndarray:
    """Rows (e1, e2, n): image axes and the unit vector toward the scanner (n = -view, e1 x e2 = n)."""
    d = np.asarray(view_direction, dtype=np.float64)
    if d.shape != (3,) or not np.isfinite(d).all() or np.linalg.norm(d) == 0:
        raise ValueError(f"view_direction must be a non-zero 3-vector, got {view_direction!r}")
    n = -d / np.linalg.norm(d)
    for hint in (up, (0.0, 0.0, 1.0), (1.0, 0.0, 0.0)):
        h = np.asarray(hint, dtype=np.float64)
        e2 = h - (h @ n) * n
        if np.linalg.norm(e2) > 1e-6:
            break
    e2 /= np.linalg.norm(e2)
    e1 = np.cross(e2, n)
    return np.stack([e1, e2, n])


def _grid_triangles(valid: np.ndarray, points: np.ndarray) -> np.ndarray:
    """Two triangles per 2x2 block of valid pixels (shorter diagonal), counter-clockwise in the
    image plane; ``points`` is (H, W, 3). Returns (M, 3) flat pixel indices."""
    h, w = valid.shape
    idx = np.arange(h * w).reshape(h, w)
    p00, p01, p10, p11 = idx[:-1, :-1], idx[:-1, 1:], idx[1:, :-1], idx[1:, 1:]
    v00, v01, v10, v11 = valid[:-1, :-1], valid[:-1, 1:], valid[1:, :-1], valid[1:, 1:]
    flat = points.reshape(-1, 3)
    with np.errstate(invalid="ignore"):
        d_main = np.linalg.norm(flat[p11] - flat[p00], axis=-1)
        d_anti = np.linalg.norm(flat[p10] - flat[p01], axis=-1)
    main = ~(d_anti < d_main)  # split along 00-11 unless the other diagonal is shorter
    tris = [
        (np.stack([p00, p01, p11], -1), main & v00 & v01 & v11),
        (np.stack([p00, p11, p10], -1), main & v00 & v11 & v10),
        (np.stack([p00, p01, p10], -1), ~main & v00 & v01 & v10),
        (np.stack([p01, p11, p10], -1), ~main & v01 & v11 & v10),
    ]
    return np.concatenate([t[m] for t, m in tris]).reshape(-1, 3)


def range_scan(
    vertices,
    faces,
    view_direction=(0.0, 0.0, -1.0),
    spacing: float = 1.5,
    noise: float = 0.0,
    rng: np.random.Generator | None = None,
    *,
    up=(0.0, 1.0, 0.0),
    max_angle: float = 80.0,
    offset=(0.0, 0.0),
    labels=None,
    backfaces: bool = False,
):
    """What an orthographic range scanner looking along ``view_direction`` sees, re-meshed.

    ``spacing`` (mm) is the pixel pitch in the image plane (``up`` fixes its orientation, ``offset``
    shifts the pixel grid, in mm); ``noise`` is the standard deviation (mm) of Gaussian error along
    the viewing direction. Triangles whose normal is more than ``max_angle`` degrees from the
    direction back to the scanner are dropped: grazing surfaces and depth discontinuities, which
    real scanners lose too. Triangles facing away from the scanner are ignored unless ``backfaces``:
    a face mesh is skin seen from outside, so through an open mouth or eye hole the scanner sees
    nothing rather than the inside of the head. Output triangles face the scanner; vertices no
    triangle uses are dropped.
    Returns ``(V, F)`` in the input's frame, or ``(V, F, vertex_labels)`` when per-triangle
    ``labels`` are given (each scan vertex gets the label of the surface it sampled).
    """
    v, f = validate_mesh(vertices, faces, "scanned mesh")
    if not (np.isfinite(spacing) and spacing > 0):
        raise ValueError(f"spacing must be > 0 mm, got {spacing}")
    if not (np.isfinite(noise) and noise >= 0):
        raise ValueError(f"noise must be >= 0 mm, got {noise}")
    if not 0 < max_angle <= 90:
        raise ValueError(f"max_angle must be in (0, 90] degrees, got {max_angle}")
    basis = _view_basis(view_direction, up)
    local = v @ basis.T  # (a, b, height toward the scanner)
    front = np.ones(len(f), bool)
    if not backfaces:
        a, b, c = (local[f[:, k]] for k in range(3))
        front = (b[:, 0] - a[:, 0]) * (c[:, 1] - a[:, 1]) - (b[:, 1] - a[:, 1]) * (c[:, 0] - a[:, 0]) > 0
        if not front.any():
            raise ValueError("the scanner sees no surface: every triangle faces away from it")
    ox, oy = (float(o) for o in offset)
    lo = np.floor((local[:, :2].min(axis=0) - (ox, oy)) / spacing) * spacing + (ox, oy)
    hi = local[:, :2].max(axis=0)
    if np.prod((hi - lo) / spacing + 1) > 40e6:
        raise ValueError(f"spacing {spacing} mm is too fine for a {np.ptp(local[:, 0]):.0f} mm wide mesh")
    grid = DepthGrid(lo[0], max(hi[0], lo[0] + spacing), lo[1], max(hi[1], lo[1] + spacing), spacing)
    if labels is None:
        depth = depth_image(local, f[front], grid)
        label_image = None
    else:
        lab = np.asarray(labels)
        if lab.shape != (len(f),):
            raise ValueError(f"labels must give one value per triangle ({len(f)}), got shape {lab.shape}")
        depth, label_image = _labelled_depth(local, f[front], grid, lab[front])
    valid = np.isfinite(depth)
    gx, gy = grid.centres()
    pts_local = np.stack([gx, gy, np.where(valid, depth, 0.0)], axis=-1)
    tris = _grid_triangles(valid, pts_local)
    flat = pts_local.reshape(-1, 3)
    if len(tris):
        a, b, c = (flat[tris[:, k]] for k in range(3))
        normal = np.cross(b - a, c - a)
        cos = normal[:, 2] / np.maximum(np.linalg.norm(normal, axis=1), 1e-300)
        tris = tris[cos > np.cos(np.radians(max_angle))]
    if len(tris) == 0:
        raise ValueError("the scanner sees no surface (mesh edge-on, or spacing larger than the mesh)")
    out_v, out_f, kept = remove_unreferenced(flat, tris)
    if noise > 0:
        rng = np.random.default_rng() if rng is None else rng
        out_v[:, 2] += noise * rng.normal(size=len(out_v))
    world = out_v @ basis
    if label_image is None:
        return world, out_f
    return world, out_f, label_image.ravel()[kept]


def _labelled_depth(local, faces, grid, labels):
    """Depth image and, per pixel, the label of the front-most surface (one raster per label)."""
    lab = np.asarray(labels)
    values = np.unique(lab)
    stack = np.stack([depth_image(local, faces[lab == val], grid) for val in values])
    front = np.where(np.isnan(stack), -np.inf, stack)
    best = np.argmax(front, axis=0)
    depth = np.take_along_axis(stack, best[None], axis=0)[0]
    return depth, values[best]


def add_holes(vertices, faces, count: int, radius: float, rng: np.random.Generator | None = None):
    """Punch ``count`` round holes of ``radius`` mm: drop the triangles whose centroid lies within
    ``radius`` of a random surface point (area-weighted). Returns ``(V, F)`` without loose vertices."""
    out_v, out_f, _ = _punch_holes(vertices, faces, count, radius, rng)
    return out_v, out_f


def _punch_holes(vertices, faces, count, radius, rng):
    """``add_holes`` plus the input index of every kept vertex."""
    v, f = validate_mesh(vertices, faces, "mesh")
    if count < 0 or not radius > 0:
        raise ValueError(f"add_holes needs count >= 0 and radius > 0, got {count}, {radius}")
    rng = np.random.default_rng() if rng is None else rng
    hit = np.zeros(len(f), bool)
    if count:
        from scipy.spatial import cKDTree

        area = face_areas(v, f)
        centres = v[f[rng.choice(len(f), size=count, p=area / area.sum())]].mean(axis=1)
        hit = np.isfinite(cKDTree(centres).query(v[f].mean(axis=1), distance_upper_bound=radius)[0])
    if hit.all():
        raise ValueError("the holes would remove the whole mesh")
    return submesh(v, f, ~hit)


def add_outliers(points, fraction: float, scale: float = 20.0, rng: np.random.Generator | None = None):
    """Append ``round(fraction * N)`` outlier points, each a random input point moved by an isotropic
    Gaussian offset of standard deviation ``scale`` mm. Returns ``(points (N + K, 3), is_outlier)``;
    the first N rows are the input unchanged."""
    p = as_points(points)
    if not 0 <= fraction <= 10:
        raise ValueError(f"outlier fraction must be in [0, 10], got {fraction}")
    if not scale > 0:
        raise ValueError(f"outlier scale must be > 0 mm, got {scale}")
    rng = np.random.default_rng() if rng is None else rng
    k = int(round(fraction * len(p)))
    extra = p[rng.integers(0, len(p), size=k)] + scale * rng.normal(size=(k, 3))
    mask = np.r_[np.zeros(len(p), bool), np.ones(k, bool)]
    return np.vstack([p, extra]), mask


def add_spikes(vertices, faces, fraction: float, height: float = 15.0, rng: np.random.Generator | None = None):
    """Move a random ``fraction`` of the vertices along their normal by 0.5-1 x ``height`` mm (out of
    the surface: the spikes a scanner produces on specular or dark spots). Returns
    ``(V, is_spike)``; the triangles are unchanged."""
    v, f = validate_mesh(vertices, faces, "mesh")
    if not 0 <= fraction <= 1 or not height > 0:
        raise ValueError(f"add_spikes needs fraction in [0, 1] and height > 0, got {fraction}, {height}")
    rng = np.random.default_rng() if rng is None else rng
    spike = np.zeros(len(v), bool)
    spike[rng.choice(len(v), size=int(round(fraction * len(v))), replace=False)] = True
    out = v.copy()
    out[spike] += vertex_normals(v, f)[spike] * (height * rng.uniform(0.5, 1.0, size=int(spike.sum())))[:, None]
    return out, spike


def random_pose(
    rng: np.random.Generator | None = None,
    yaw: float = 45.0,
    pitch: float = 30.0,
    roll: float = 30.0,
    translation=200.0,
) -> tuple[np.ndarray, np.ndarray]:
    """A random head pose ``(R, t)`` (acting as ``x @ R.T + t``): yaw about y, pitch about x and
    roll about z, each uniform in +-range degrees, ``R = Ry(yaw) Rx(pitch) Rz(roll)``; ``t`` uniform
    in +-``translation`` mm per axis (a scalar or a 3-vector of ranges)."""
    rng = np.random.default_rng() if rng is None else rng
    ranges = np.array([yaw, pitch, roll], dtype=np.float64)
    tr = np.broadcast_to(np.asarray(translation, dtype=np.float64), (3,))
    if (ranges < 0).any() or (tr < 0).any() or not (np.isfinite(ranges).all() and np.isfinite(tr).all()):
        raise ValueError("random_pose ranges must be finite and >= 0")
    a_yaw, a_pitch, a_roll = rng.uniform(-ranges, ranges)
    r = (
        rigid.rotation_about_axis((0, 1, 0), a_yaw)
        @ rigid.rotation_about_axis((1, 0, 0), a_pitch)
        @ rigid.rotation_about_axis((0, 0, 1), a_roll)
    )
    return r, rng.uniform(-tr, tr)


# ----------------------------------------------------------------- raw head scans

FACE, NECK, SHOULDERS, HAIR, EARS = 0, 1, 2, 3, 4
PART_NAMES = {FACE: "face", NECK: "neck", SHOULDERS: "shoulders", HAIR: "hair", EARS: "ears"}


@dataclass(frozen=True)
class RawScan:
    """A simulated raw scan and its ground truth, in the scan's (posed) frame."""

    vertices: np.ndarray  # (N, 3)
    faces: np.ndarray  # (M, 3), facing the scanner
    labels: np.ndarray  # (N,) int: FACE, NECK, SHOULDERS, HAIR or EARS
    rotation: np.ndarray  # (3, 3) canonical face frame -> scan frame
    translation: np.ndarray  # (3,)
    nose_tip: np.ndarray  # (3,) true nose tip in the scan frame
    symmetry_normal: np.ndarray  # (3,) true symmetry-plane normal (the face's +x) in the scan frame

    def to_scan(self, points) -> np.ndarray:
        """Canonical-frame points (e.g. a true nose base) in the scan frame."""
        return rigid.apply(points, self.rotation, self.translation)


def _sheet(u, v, fn, orient_to):
    """A grid surface ``fn(U, V) -> (H, W, 3)`` over ``u x v``, triangles turned so their normals
    point toward ``orient_to(points)`` (a (K, 3) outward reference direction)."""
    uu, vv = np.meshgrid(u, v)
    pts = fn(uu, vv)
    h, w = uu.shape
    idx = np.arange(h * w).reshape(h, w)
    t = np.concatenate(
        [
            np.stack([idx[:-1, :-1], idx[:-1, 1:], idx[1:, 1:]], -1).reshape(-1, 3),
            np.stack([idx[:-1, :-1], idx[1:, 1:], idx[1:, :-1]], -1).reshape(-1, 3),
        ]
    )
    flat = pts.reshape(-1, 3)
    a, b, c = (flat[t[:, k]] for k in range(3))
    flip = (np.cross(b - a, c - a) * orient_to((a + b + c) / 3)).sum(axis=1) < 0
    t[flip] = t[flip][:, ::-1]
    return flat, t


def head_extras(vertices, faces, *, neck=True, shoulders=True, hair=True, ears=True, step=3.0):
    """Neck, shoulders, hair cap and ears around a face in the canonical frame (nose tip at the
    origin, +y up, +z out), sized from the face's extent. They sit behind the face's border, so a
    frontal scan shows them around it. Give it the face proper (for the ICT model ``region="face"``;
    its whole region already has ears and a neck: switch those off). Returns ``(V, F,
    triangle_labels)`` of the extras only."""
    v, f = validate_mesh(vertices, faces, "face")
    x_half = 0.5 * np.ptp(v[:, 0])
    y_lo, y_hi = v[:, 1].min(), v[:, 1].max()
    top_z = float(v[np.argmax(v[:, 1] - 0.2 * np.abs(v[:, 0])), 2])  # forehead top, midline
    chin_z = float(v[np.argmin(v[:, 1] + 0.2 * np.abs(v[:, 0])), 2])
    side_z = float(np.median(v[np.abs(v[:, 0]) > 0.9 * x_half, 2]))
    # head: an ellipsoid behind the face whose front passes just behind the forehead top
    rx, ry, rz = x_half + 6.0, 0.6 * (y_hi - y_lo), 0.5 * (y_hi - y_lo) + 5.0
    yc = y_hi - 0.55 * ry
    zc = top_z - 3.0 - rz * np.sqrt(max(1.0 - ((y_hi - yc) / ry) ** 2, 0.05))
    centre = np.array([0.0, yc, zc])
    parts = []

    def ellipsoid(theta, phi, r=(rx, ry, rz), c=centre):
        # theta: azimuth about y from +z; phi: elevation from the horizontal plane
        return np.stack(
            [c[0] + r[0] * np.cos(phi) * np.sin(theta), c[1] + r[1] * np.sin(phi), c[2] + r[2] * np.cos(phi) * np.cos(theta)],
            axis=-1,
        )

    def n_steps(length):
        return max(int(np.ceil(length / step)), 4)

    if hair:  # cap from just below the hairline over the top and down the sides of the head
        hair_r = (rx + 6.0, ry + 6.0, rz + 6.0)
        phi0 = np.arcsin(np.clip((y_hi - 25.0 - yc) / hair_r[1], -1, 1))
        theta = np.linspace(-0.85 * np.pi, 0.85 * np.pi, n_steps(np.pi * rx * 1.7))
        phi = np.linspace(np.arcsin(np.clip((y_lo + 40.0 - yc) / hair_r[1], -1, 1)), 0.49 * np.pi, n_steps(ry * 2))
        hv, hf = _sheet(theta, phi, lambda t, p: ellipsoid(t, p, hair_r), lambda p: p - centre)
        # the hairline: above the forehead in front, lower toward the temples, down to the ears behind
        temple = np.clip((np.abs(hv[:, 0]) - 0.5 * rx) / (0.5 * rx), 0.0, 1.0)
        keep_v = (hv[:, 1] > y_hi - 25.0 - 50.0 * temple) | (hv[:, 2] < zc - 0.3 * rz)
        hv, hf, _ = submesh(hv, hf, keep_v[hf].all(axis=1))
        parts.append((hv, hf, HAIR))
    if ears:
        for sgn in (-1.0, 1.0):
            ec = np.array([sgn * (x_half + 4.0), 0.2 * y_hi, side_z - 25.0])
            er = (10.0, 30.0, 18.0)
            theta = np.linspace(-0.5 * np.pi, 0.5 * np.pi, n_steps(np.pi * er[2]))
            phi = np.linspace(-0.45 * np.pi, 0.45 * np.pi, n_steps(np.pi * er[1]))

            def ear(t, p, c=ec, s=sgn, r=er):
                return np.stack([c[0] + s * r[0] * np.cos(p) * np.cos(t), c[1] + r[1] * np.sin(p), c[2] + r[2] * np.cos(p) * np.sin(t)], axis=-1)

            ev, ef = _sheet(theta, phi, ear, lambda p, c=ec, s=sgn: (p - c) * (1.0, 0.3, 0.3))
            parts.append((ev, ef, EARS))
    neck_r = (0.36 * 2 * x_half, 0.32 * 2 * x_half)
    neck_c = np.array([0.0, 0.0, chin_z - 30.0 - neck_r[1]])
    if neck:  # an elliptic cylinder from behind the chin down to the shoulders
        theta = np.linspace(-0.6 * np.pi, 0.6 * np.pi, n_steps(np.pi * neck_r[0] * 1.2))
        yy = np.linspace(y_lo - 110.0, y_lo + 70.0, n_steps(180.0))

        def cyl(t, y):
            return np.stack([neck_r[0] * np.sin(t), y, neck_c[2] + neck_r[1] * np.cos(t)], axis=-1)

        nv, nf = _sheet(theta, yy, cyl, lambda p: (p - neck_c) * (1.0, 0.0, 1.0))
        parts.append((nv, nf, NECK))
    if shoulders:  # upper chest and shoulders: a sheet curving back at the sides, sloping down
        width = 2.4 * x_half

        def torso(x, t):
            top = y_lo - 75.0 - 0.45 * np.clip(np.abs(x) - 0.45 * x_half * 2, 0, None)
            y = top - t * 80.0
            z = neck_c[2] + neck_r[1] + 12.0 - 70.0 * (x / width) ** 2
            return np.stack([x, y, z], axis=-1)

        sv, sf = _sheet(np.linspace(-width, width, n_steps(2 * width)), np.linspace(0, 1, n_steps(80.0)), torso,
                        lambda p: np.tile([0.0, 0.0, 1.0], (len(p), 1)))
        parts.append((sv, sf, SHOULDERS))
    if not parts:
        raise ValueError("head_extras: every extra surface is switched off")
    out_v, out_f, out_l, base = [], [], [], 0
    for pv, pf, lab in parts:
        out_v.append(pv)
        out_f.append(pf + base)
        out_l.append(np.full(len(pf), lab))
        base += len(pv)
    return np.vstack(out_v), np.vstack(out_f), np.concatenate(out_l)


def raw_head_scan(
    vertices,
    faces,
    rng: np.random.Generator | None = None,
    *,
    pose=None,
    view_direction=(0.0, 0.0, -1.0),
    spacing: float = 1.5,
    noise: float = 0.1,
    holes: int = 0,
    hole_radius: float = 6.0,
    neck: bool = True,
    shoulders: bool = True,
    hair: bool = True,
    ears: bool = True,
) -> RawScan:
    """Scan a face (canonical frame, nose tip at the origin) with a head around it, as a scanner sees it.

    The face plus ``head_extras`` is moved by ``pose`` = ``(R, t)`` (default: ``random_pose(rng)``;
    pass ``(np.eye(3), np.zeros(3))`` for none), then scanned along ``view_direction`` with the given
    ``spacing`` and ``noise`` (so a turned head hides part of itself, as in a real scan), and
    ``holes`` holes of ``hole_radius`` mm are punched. Every scan vertex is labelled with the surface
    it came from."""
    v, f = validate_mesh(vertices, faces, "face")
    rng = np.random.default_rng() if rng is None else rng
    r, t = random_pose(rng) if pose is None else (np.asarray(pose[0], float), np.asarray(pose[1], float))
    if r.shape != (3, 3) or t.shape != (3,):
        raise ValueError("pose must be (R (3, 3), t (3,))")
    ev, ef, el = head_extras(v, f, neck=neck, shoulders=shoulders, hair=hair, ears=ears) if (
        neck or shoulders or hair or ears
    ) else (np.zeros((0, 3)), np.zeros((0, 3), np.int64), np.zeros(0, np.int64))
    all_v = rigid.apply(np.vstack([v, ev]), r, t)
    all_f = np.vstack([f, ef + len(v)])
    labels = np.concatenate([np.full(len(f), FACE), el])
    sv, sf, sl = range_scan(all_v, all_f, view_direction, spacing, noise, rng, labels=labels)
    if holes:
        sv, sf, kept = _punch_holes(sv, sf, holes, hole_radius, rng)
        sl = sl[kept]
    return RawScan(
        vertices=sv,
        faces=sf,
        labels=sl,
        rotation=r,
        translation=t,
        nose_tip=t.copy(),
        symmetry_normal=r[:, 0].copy(),
    )
