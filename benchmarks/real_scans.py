"""The real GavabDB laser scans (``../shared/data/real_scans``, research use only): each point cloud
triangulated as a range image, aligned, cropped and simplified to 2,000 vertices, with a picture.

Per scan: points, triangles, symmetry residual and overlap, nose prominence, the time of each step
(median of ``--runs``; wall and, for the alignment, CPU time), and in ``--png`` one tile per scan: the aligned crop seen from the front
(shaded depth, the symmetry plane as a line) and its central profile from the side. None of these
scans was used to tune anything (they carry no landmarks).

Then recognition at two resolutions: each crop is a gallery face, and its probe is a copy re-sampled
at random on its surface (70 % of its vertex count), one cheek beyond x = 35 mm removed, 0.1 mm noise,
moved 3 degrees and 3 mm; every probe is ranked against every gallery face by partial ICP (p = 0.8)
with the crops at the scanner's resolution and simplified to 2,000 vertices (the probe subsampled to at
most 2,000 points), as ``scripts/identify.py --prepare align+crop --vertices 0 | 2000`` prepares them.
The table gives rank-1, the true match's E against the best other one, and the median CPU time of one
comparison (index built once per gallery face, outside the timing).

Then rigid registration with a known answer on the real geometry, as ``benchmarks/icp.py``'s partial
scan scenes: the reference is each crop at the scanner's resolution less one cheek (x > 35 mm: it covers
less than the probe), the probe 2,000 points sampled on the whole crop but its forehead (y > 60 mm),
5 % of them lifted 5-25 mm off along the normal, 0.1 mm noise, started 5 deg + 5 mm off (three starts
per scan). partial_icp at p = 1, p = 0.7 and auto (its default steering, and steered by the kept
pairs) against Open3D point-to-plane at 3 and 15 mm when it is installed: the median (max) rotation
and translation errors, and scene by scene against Open3D 3 mm (`icp.paired`).

    python benchmarks/real_scans.py [--runs 3] [--png benchmarks/out/real_scans.png]
"""

import sys, os; sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts")); import _bootstrap  # noqa

import argparse
import time
from pathlib import Path

import numpy as np

from facerecon.core.face.align import align_face
from facerecon.core.face.crop import crop_face
from facerecon.core.geometry import rigid
from facerecon.core.geometry.depth_image import DepthGrid, depth_image
from facerecon.core.geometry.mesh import submesh
from facerecon.core.geometry.point_text import read_point_text
from facerecon.core.geometry.range_image import range_image_triangles
from facerecon.core.geometry.simplify import simplify
from facerecon.core.geometry.surface import Surface
from facerecon.core.registration.icp import partial_icp
from facerecon.evaluation.probes import sample_surface

SCANS = _bootstrap.SHARED_DATA / "real_scans" / "gavabdb"
OUT = Path(__file__).resolve().parent / "out"


def _timed(fn, runs):
    """(result, median wall seconds, median CPU seconds of this process)."""
    wall, cpu, out = [], [], None
    for _ in range(runs):
        t, c = time.perf_counter(), time.process_time()
        out = fn()
        wall.append(time.perf_counter() - t)
        cpu.append(time.process_time() - c)
    return out, float(np.median(wall)), float(np.median(cpu))


def _tile(name, crop, alignment):
    """Front view (shaded depth, 1 px per mm) beside the central profile, with the name."""
    import cv2

    grid = DepthGrid(-70.0, 70.0, -70.0, 110.0, 1.0)
    depth = depth_image(crop.vertices, crop.faces, grid)[::-1]  # forehead up
    gy, gx = np.gradient(np.nan_to_num(depth, nan=np.nanmin(depth)))
    shade = np.clip(1.0 / np.sqrt(1 + gx ** 2 + gy ** 2) + 0.3 * gx, 0, 1)
    front = np.where(np.isnan(depth), 1.0, 0.15 + 0.85 * shade)
    front = cv2.cvtColor((front * 255).astype(np.uint8), cv2.COLOR_GRAY2BGR)
    cv2.line(front, (70, 0), (70, front.shape[0] - 1), (60, 60, 220), 1)  # x = 0: the symmetry plane
    side = np.full((front.shape[0], 110, 3), 255, np.uint8)
    mid = crop.vertices[np.abs(crop.vertices[:, 0]) < 1.0]
    for x, y, z in mid:
        col, row = int(round(100 + z)), int(round(110 - y))
        if 0 <= col < side.shape[1] and 0 <= row < side.shape[0]:
            side[row, col] = (40, 40, 40)
    tile = np.hstack([front, side])
    label = f"{name}  res {alignment.symmetry_residual:.2f} mm"
    cv2.putText(tile, label, (4, 14), cv2.FONT_HERSHEY_SIMPLEX, 0.38, (0, 0, 160), 1, cv2.LINE_AA)
    return tile


def _probe(crop, rng):
    """A re-sampled, partial, noisy, moved copy of a cropped face (see the module docstring)."""
    points, _ = sample_surface(crop.vertices, crop.faces, int(0.7 * len(crop.vertices)), rng)
    points = points[points[:, 0] < 35.0]
    points = points + rng.normal(0.0, 0.1, points.shape)
    return rigid.apply(points, rigid.euler_xyz(*rng.uniform(-3, 3, 3)), rng.uniform(-3, 3, 3))


def _recognition(crops):
    rng = np.random.default_rng(11)
    probes = [_probe(c, rng) for c in crops]
    print(f"\n{len(crops)} real scans as gallery, a re-sampled partial copy of each as probe, partial ICP p = 0.8")
    print(f"{'resolution':>12} {'gallery v':>9} {'probe pts':>9} {'rank-1':>7} {'true E':>7} {'best other':>10} "
          f"{'ms/comparison cpu':>17}")
    for target in (0, 2000):
        gallery = [c if not target else simplify(c.vertices, c.faces, target) for c in crops]
        surfaces = [Surface(g.vertices, g.faces) for g in gallery]
        subsets = [p if not target or len(p) <= target else p[rng.choice(len(p), target, replace=False)]
                   for p in probes]
        scores, cpu = np.zeros((len(crops), len(crops))), []
        for i, probe in enumerate(subsets):
            for j, surface in enumerate(surfaces):
                c = time.process_time()
                scores[i, j] = partial_icp(probe, surface, p_rate=0.8).rms
                cpu.append(time.process_time() - c)
        true = np.diag(scores)
        other = np.where(np.eye(len(crops), dtype=bool), np.inf, scores).min(axis=1)
        print(f"{target or 'scanner':>12} {int(np.median([len(g.vertices) for g in gallery])):9d} "
              f"{int(np.median([len(p) for p in subsets])):9d} {np.mean(scores.argmin(axis=1) == np.arange(len(crops))):7.0%} "
              f"{np.median(true):7.3f} {np.median(other):10.3f} {1000 * np.median(cpu):17.1f}")


def _registration_scene(crop, rng):
    """(probe, reference (vertices, faces), true rotation, true translation): see the module docstring."""
    from icp_scenes import lift_outliers, noisy_start  # benchmarks/icp_scenes.py: the scan scenes' perturbation

    v, f = crop.vertices, crop.faces
    rv, rf, _ = submesh(v, f, ~(v[f].max(axis=1)[:, 0] > 35.0))
    points, tri = sample_surface(v, f, 2800, rng)
    below = points[:, 1] < 60.0
    points, tri = points[below][:2000], tri[below][:2000]
    points = lift_outliers(points, tri, v, f, int(round(0.05 * len(points))), rng)
    probe, r_true, t_true = noisy_start(points, rng)
    return probe, (rv, rf), r_true, t_true


def _registration(crops, starts=3):
    from icp import open3d_plane, ours_scene, paired  # benchmarks/icp.py: its methods and its comparison

    methods = {"partial_icp p=1": ours_scene(1.0), "partial_icp p=0.7": ours_scene(0.7),
               "partial_icp auto": ours_scene("auto"), "auto steer=kept": ours_scene("auto", "kept")}
    try:
        import open3d  # noqa: F401

        methods.update({f"open3d plane {d:g} mm": open3d_plane(d) for d in (3.0, 15.0)})
    except ImportError:
        print("open3d not importable: its rows are skipped (pip install -r requirements-bench.txt)")
    rng = np.random.default_rng(16)
    errors = {name: {"rot_scenes": [], "trans_scenes": []} for name in methods}
    for crop in crops:
        for _ in range(starts):
            probe, reference, r_true, t_true = _registration_scene(crop, rng)
            for name, (prepare, run) in methods.items():
                rotation, translation, _ = run(probe, prepare(*reference))
                errors[name]["rot_scenes"].append(rigid.rotation_angle_deg(rotation, r_true))
                errors[name]["trans_scenes"].append(float(np.linalg.norm(translation - t_true)))
    tight = errors.get("open3d plane 3 mm")
    print(f"\nrigid registration on the real scans ({len(crops)} scans x {starts} starts): reference the crop less "
          f"a cheek, probe 2,000 points of the crop but the forehead, 5 % outliers, 0.1 mm noise, 5 deg + 5 mm off")
    print(f"{'method':22s} {'rot deg':>17s} {'trans mm':>17s}  {'/ o3d3 rot trans both':>21s}")
    for name, e in errors.items():
        rot, trans = np.array(e["rot_scenes"]), np.array(e["trans_scenes"])
        print(f"{name:22s} {np.median(rot):7.3f} ({rot.max():7.3f}) {np.median(trans):7.3f} ({trans.max():7.3f})  "
              f"{paired(e, tight):>21s}")


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--png", default=str(OUT / "real_scans.png"))
    args = p.parse_args()
    files = sorted(SCANS.glob("*.xyz"))
    if not files:
        sys.exit(f"no real scans in {SCANS}")
    print(f"{'scan':20} {'points':>6} {'tris':>6} {'residual':>8} {'overlap':>7} {'nose':>5} "
          f"{'read s':>6} {'tri s':>6} {'align s':>7} {'cpu s':>7} {'crop s':>6} {'2k s':>5} {'crop v':>6}")
    tiles, crops = [], []
    for path in files:
        points, t_read, _ = _timed(lambda: read_point_text(path), args.runs)
        faces, t_tri, _ = _timed(lambda: range_image_triangles(points), args.runs)
        alignment, t_align, c_align = _timed(lambda: align_face(points, faces), args.runs)
        crop, t_crop, _ = _timed(lambda: crop_face(points, faces, alignment), args.runs)
        simple, t_simple, _ = _timed(lambda: simplify(crop.vertices, crop.faces, 2000), args.runs)
        print(f"{path.stem:20} {len(points):6d} {len(faces):6d} {alignment.symmetry_residual:8.2f} "
              f"{alignment.symmetry_overlap:7.2f} {alignment.nose_prominence:5.1f} {t_read:6.2f} {t_tri:6.2f} "
              f"{t_align:7.2f} {c_align:7.2f} {t_crop:6.2f} {t_simple:5.2f} {len(simple.vertices):6d}")
        tiles.append(_tile(path.stem, crop, alignment))
        crops.append(crop)
    _recognition(crops)
    _registration(crops)
    import cv2

    rows = [np.hstack(tiles[i:i + 4] + [np.full_like(tiles[0], 255)] * (4 - len(tiles[i:i + 4])))
            for i in range(0, len(tiles), 4)]
    Path(args.png).parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(args.png, np.vstack(rows))
    print(f"picture: {args.png}")


if __name__ == "__main__":
    main()
