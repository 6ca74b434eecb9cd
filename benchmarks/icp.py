"""Partial ICP timing and accuracy, with Open3D's ICP on the same data when it is installed.

Data: a procedural face (``core.face.synthetic``) as the reference surface and a probe of N random
points on its triangles (``evaluation.probes``): "clean" (every point on the surface, no noise) or
"partial" (80 % on a reference that lacks the top of the forehead, 15 % beyond it, 5 % outliers
8-25 mm off the surface, 0.05 mm noise). The probe starts at a random pose 3 deg / 3 mm from the
truth (a different one per run). Reported: median wall time (the reference's index is built
once, outside the timing, as for a gallery face), median rotation / translation error of the
found transform, iterations, and ratios against Open3D point-to-plane in the same process. CPU
time (process time, every thread) is reported beside wall time: on a loaded machine it is the
steadier figure, and Open3D's counts all its threads.

Open3D gets the reference's vertices with their (area-weighted) normals as target, the same
probe, the same start, at most 50 iterations and default convergence criteria. It has no
trimming: its maximum correspondence distance is its outlier rejection. The ratio columns use
10 mm, which covers the start's misalignment (3 mm plus 3 deg over a face's radius, up to about
8 mm). The row "open3d point-to-plane 3 mm" uses a distance about the start's translation: it
drops the lifted outliers (8-25 mm off) and most points beyond the reference, and is markedly
more accurate on the partial case (it still converges from these starts, not from farther ones).

Scan scenes ("scan-clean", "scan-partial", see ``benchmarks/icp_scenes.py``): a range scan as the
reference and samples of the whole face as the probe, unequal coverage as in every real pair of
scans; partial_icp at p = 1, the scene's fixed p < 1 and "auto" with their default steering (the
kept pairs at a fixed p-rate, the inliers with "auto"), and each of the last two with the other
(``steer="inliers"`` at p < 1, ``steer="kept"`` with "auto"), against Open3D point-to-plane at
3, 10 and 15 mm and small_gicp ICP, PLANE_ICP and GICP (2 threads, 10 mm, no downsampling, 20
neighbours for normals and covariances), on the same data in the same process. Reported: medians
(and the largest) over the scenes of the rotation / translation error, wall and CPU time with the
reference's index (our ``Surface``; small_gicp's tree and covariances) built inside the timing
and without it (Open3D builds its tree inside every call, so its two figures differ only by the
target cloud's construction), the ratio of wall time with index to Open3D at 15 mm, and scene by
scene against Open3D at 3 mm the median ratios of the errors and the scenes where both are smaller
(a paired comparison: medians over a few scenes rank two methods near the noise floor by chance,
while the errors of both on one scene move together).
``--split development`` are the scenes the method was tuned on; the default, ``held-out``, were
only run for the report.

    python benchmarks/icp.py [--runs 5] [--sizes 2000 20000] [--cases scan-clean scan-partial clean partial]
        [--split held-out|development|development-surrey] [--scenes 3] [--first-scene 0] [--repeats 3]
        [--json benchmarks/out/icp.json]
"""

import sys, os; sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts")); import _bootstrap  # noqa

import argparse
import time

# Open3D's OpenMP threads otherwise spin after each call and slow whatever runs next
os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")
from pathlib import Path

import numpy as np

from facerecon.core.face.synthetic import synthetic_face
from facerecon.core.geometry import rigid
from facerecon.core.geometry.mesh import vertex_normals
from facerecon.core.geometry.surface import Surface
from facerecon.core.registration.icp import partial_icp
from facerecon.evaluation.probes import partial_probe, sample_surface

OUT = Path(__file__).resolve().parent / "out"
MAX_ITERATIONS = 50
OPEN3D_DISTANCE = 10.0  # the baseline of the ratio columns (see the module docstring)
OPEN3D_TIGHT_DISTANCE = 3.0
OPEN3D_SCENE_DISTANCES = (3.0, 10.0, 15.0)  # scan scenes: the ratio column uses the last
SMALL_GICP_DISTANCE = 10.0  # mm: covers the scan scenes' start (5 deg + 5 mm)


def make_case(kind, size, rng):
    """(probe points in the face frame, reference Surface, reference vertices, normals, p-rate)."""
    face = synthetic_face(n_vertices=size)
    if kind == "clean":
        points, _ = sample_surface(face.vertices, face.faces, size, rng)
        ref_v, ref_f, p_rate = face.vertices, face.faces, 1.0
    else:
        probe = partial_probe(face.vertices, face.faces, size, rng, noise=0.05)
        points, ref_v, ref_f, p_rate = probe.points, probe.reference_vertices, probe.reference_faces, 0.8
    surface = Surface(ref_v, ref_f)
    return points, surface, p_rate


def ours(step, p_rate):
    def run(probe, surface, _target):
        r = partial_icp(probe, surface, p_rate, step=step, max_iterations=MAX_ITERATIONS)
        return r.rotation, r.translation, r.iterations

    return run


def open3d_method(kind, distance=OPEN3D_DISTANCE):
    import open3d as o3d

    reg = o3d.pipelines.registration
    estimation = (
        reg.TransformationEstimationPointToPlane() if kind == "plane" else reg.TransformationEstimationPointToPoint()
    )
    criteria = reg.ICPConvergenceCriteria(max_iteration=MAX_ITERATIONS)

    def run(probe, _surface, target):
        source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(probe))
        result = reg.registration_icp(source, target, distance, np.eye(4), estimation, criteria)
        r, t = rigid.from_matrix4(np.asarray(result.transformation))
        return r, t, -1

    return run


def open3d_target(surface):
    import open3d as o3d

    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(surface.vertices)))
    target.normals = o3d.utility.Vector3dVector(np.array(surface.vertex_normals))
    return target


def methods(p_rate, have_open3d):
    out = {
        "point-to-plane": ours("point_to_plane", p_rate),
        "point-to-point": ours("point_to_point", p_rate),
        "auto overlap": ours("point_to_plane", "auto"),
    }
    if have_open3d:
        out["open3d point-to-plane"] = open3d_method("plane")
        out[f"open3d point-to-plane {OPEN3D_TIGHT_DISTANCE:g} mm"] = open3d_method("plane", OPEN3D_TIGHT_DISTANCE)
        out["open3d point-to-point"] = open3d_method("point")
    return out


def bench(kind, size, runs, have_open3d, seed=0):
    rng = np.random.default_rng(seed)
    points, surface, p_rate = make_case(kind, size, rng)
    target = open3d_target(surface) if have_open3d else None
    poses = []
    for _ in range(runs):
        axis = rng.normal(size=3)
        r_true = rigid.rotation_about_axis(axis, 3.0)
        direction = rng.normal(size=3)
        t_true = 3.0 * direction / np.linalg.norm(direction)
        r_inv, t_inv = rigid.invert(r_true, t_true)
        poses.append((r_true, t_true, rigid.apply(points, r_inv, t_inv)))
    runners = methods(p_rate, have_open3d)
    for run in runners.values():
        run(poses[0][2], surface, target)  # warm-up: first-call costs (imports, allocations)
    samples = {name: {"time": [], "cpu": [], "rot": [], "trans": [], "its": []} for name in runners}
    for r_true, t_true, probe in poses:  # methods interleaved, so load changes hit all alike
        for name, run in runners.items():
            start, cpu = time.perf_counter(), time.process_time()
            r, t, n = run(probe, surface, target)
            s = samples[name]
            s["time"].append(time.perf_counter() - start)
            s["cpu"].append(time.process_time() - cpu)
            s["rot"].append(rigid.rotation_angle_deg(r, r_true))
            s["trans"].append(float(np.linalg.norm(t - t_true)))
            s["its"].append(n)
    rows = {
        name: {
            "time_ms": 1000 * float(np.median(s["time"])),
            "cpu_ms": 1000 * float(np.median(s["cpu"])),
            "rotation_deg": float(np.median(s["rot"])),
            "translation_mm": float(np.median(s["trans"])),
            "iterations": float(np.median(s["its"])),
        }
        for name, s in samples.items()
    }
    return {"case": kind, "points": len(points), "triangles": surface.triangle_count, "p_rate": p_rate, "methods": rows}


def _accuracy_ratio(reference, row):
    """How many times smaller ``row``'s rotation and translation errors are than ``reference``'s
    (the smaller of the two), as a table cell."""
    if reference is None:
        return "-"
    ratio = min(
        reference["rotation_deg"] / max(row["rotation_deg"], 1e-12),
        reference["translation_mm"] / max(row["translation_mm"], 1e-12),
    )
    return f"{ratio:.1f}"


def print_table(result):
    """Wall and CPU times (all threads of the process: Open3D runs on every core, partial ICP on
    one) with ratios against Open3D point-to-plane (10 mm); error ratios against it and against
    its 3 mm run."""
    rows = result["methods"]
    base = rows.get("open3d point-to-plane")
    tight = rows.get(f"open3d point-to-plane {OPEN3D_TIGHT_DISTANCE:g} mm")
    print(f"\n{result['case']}: {result['points']} probe points, {result['triangles']} reference triangles, p-rate {result['p_rate']}")
    print(
        f"{'method':28s} {'time ms':>9s} {'x o3d':>7s} {'cpu ms':>8s} {'x o3d':>7s} {'rot deg':>10s} {'trans mm':>10s} "
        f"{'o3d err / err':>14s} {'3 mm err / err':>15s} {'iters':>6s}"
    )
    for name, r in rows.items():
        ratio = f"{r['time_ms'] / base['time_ms']:.2f}" if base else "-"
        cpu_ratio = f"{r['cpu_ms'] / base['cpu_ms']:.2f}" if base else "-"
        its = f"{r['iterations']:.0f}" if r["iterations"] >= 0 else "-"
        print(
            f"{name:28s} {r['time_ms']:9.1f} {ratio:>7s} {r['cpu_ms']:8.1f} {cpu_ratio:>7s} {r['rotation_deg']:10.2e} "
            f"{r['translation_mm']:10.2e} {_accuracy_ratio(base, r):>14s} {_accuracy_ratio(tight, r):>15s} {its:>6s}"
        )


def open3d_plane(distance):
    """Open3D point-to-plane ICP at ``distance`` mm onto the reference vertices and their normals.
    Its KD-tree is built inside every call, so its time always includes the index."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    criteria = reg.ICPConvergenceCriteria(max_iteration=MAX_ITERATIONS)

    def prepare(vertices, faces):
        target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(vertices)))
        target.normals = o3d.utility.Vector3dVector(vertex_normals(vertices, faces))
        return target

    def run(probe, target):
        source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(probe))
        result = reg.registration_icp(source, target, distance, np.eye(4),
                                      reg.TransformationEstimationPointToPlane(), criteria)
        return (*rigid.from_matrix4(np.asarray(result.transformation)), -1)

    return prepare, run


def small_gicp_method(kind, distance=SMALL_GICP_DISTANCE, threads=2):
    """small_gicp ``kind`` ("ICP", "PLANE_ICP", "GICP") on the reference vertices, no downsampling,
    normals / covariances of 20 neighbours (the source's are estimated inside the timed run)."""
    import small_gicp

    def prepare(vertices, _faces):
        cloud = small_gicp.PointCloud(np.array(vertices))
        tree = small_gicp.KdTree(cloud, num_threads=threads)
        small_gicp.estimate_normals_covariances(cloud, tree, num_neighbors=20, num_threads=threads)
        return cloud, tree

    def run(probe, target):
        cloud, tree = target
        source = small_gicp.PointCloud(probe)
        if kind == "GICP":
            small_gicp.estimate_covariances(source, num_neighbors=20, num_threads=threads)
        result = small_gicp.align(cloud, source, tree, registration_type=kind, max_correspondence_distance=distance,
                                  num_threads=threads, max_iterations=MAX_ITERATIONS)
        return (*rigid.from_matrix4(np.asarray(result.T_target_source)), int(result.iterations))

    return prepare, run


def ours_scene(p_rate, steer=None):
    def prepare(vertices, faces):
        return Surface(vertices, faces)

    def run(probe, surface):
        r = partial_icp(probe, surface, p_rate, max_iterations=MAX_ITERATIONS, steer=steer)
        return r.rotation, r.translation, r.iterations

    return prepare, run


def scene_methods(p_rate, have):
    out = {"partial_icp p=1": ours_scene(1.0), f"partial_icp p={p_rate:g}": ours_scene(p_rate),
           "partial_icp auto": ours_scene("auto"), f"p={p_rate:g} steer=inliers": ours_scene(p_rate, "inliers"),
           "auto steer=kept": ours_scene("auto", "kept")}
    if have["open3d"]:
        for distance in OPEN3D_SCENE_DISTANCES:
            out[f"open3d plane {distance:g} mm"] = open3d_plane(distance)
    if have["small_gicp"]:
        for kind in ("ICP", "PLANE_ICP", "GICP"):
            out[f"small_gicp {kind}"] = small_gicp_method(kind)
    return out


def _timed(fn, *args):
    start, cpu = time.perf_counter(), time.process_time()
    out = fn(*args)
    return out, time.perf_counter() - start, time.process_time() - cpu


def bench_scenes(kind, size, split, count, have, repeats=3, first=0):
    """Every method on ``count`` scenes (one identity each, from scene ``first`` on) of ``kind``:
    median errors and times, with (``build``) and without the reference index built inside the
    timing. Each scene is timed ``repeats`` times per method (its median kept); the errors are the
    first run's."""
    import icp_scenes

    scenes = [icp_scenes.make_scene(kind, size, split, i) for i in range(first, first + count)]
    runners = scene_methods(scenes[0].p_rate, have)
    for prepare, run in runners.values():  # warm-up: first-call costs (imports, allocations)
        run(scenes[0].probe, prepare(*scenes[0].reference))
    keys = ("wall", "cpu", "wall_build", "cpu_build", "rot", "trans", "its")
    samples = {name: {k: [] for k in keys} for name in runners}
    for scene in scenes:
        times = {name: [] for name in runners}
        for repeat in range(repeats):  # methods interleaved, so load changes hit all alike
            for name, (prepare, run) in runners.items():
                target, build_wall, build_cpu = _timed(prepare, *scene.reference)
                (r, t, n), wall, cpu = _timed(run, scene.probe, target)
                times[name].append((wall, cpu, wall + build_wall, cpu + build_cpu))
                if repeat == 0:
                    s = samples[name]
                    s["rot"].append(rigid.rotation_angle_deg(r, scene.rotation))
                    s["trans"].append(float(np.linalg.norm(t - scene.translation)))
                    s["its"].append(n)
        for name, runs in times.items():
            for key, value in zip(("wall", "cpu", "wall_build", "cpu_build"), np.median(runs, axis=0)):
                samples[name][key].append(float(value))
    rows = {name: {k: float(np.median(v)) for k, v in s.items()} | {"rot_max": float(np.max(s["rot"])),
                                                                  "trans_max": float(np.max(s["trans"])),
                                                                  "rot_scenes": s["rot"], "trans_scenes": s["trans"]}
            for name, s in samples.items()}
    return {"case": kind, "split": split, "points": size, "scenes": [sc.name for sc in scenes],
            "reference_vertices": int(np.median([len(sc.reference[0]) for sc in scenes])),
            "p_rate": scenes[0].p_rate, "methods": rows}


def paired(row, other) -> str:
    """Scene by scene against ``other`` (Open3D 3 mm): the median ratio of the rotation errors and of
    the translation errors, and in how many scenes both were smaller (the errors of two methods on
    one scene move together; their medians over a few scenes rank them partly by chance)."""
    if other is None or row is other:
        return "-"
    rot = np.array(row["rot_scenes"]) / np.array(other["rot_scenes"])
    trans = np.array(row["trans_scenes"]) / np.array(other["trans_scenes"])
    return f"{np.median(rot):.2f} {np.median(trans):.2f} {int(((rot < 1) & (trans < 1)).sum())}/{len(rot)}"


def print_scene_table(result):
    rows = result["methods"]
    base = rows.get(f"open3d plane {OPEN3D_SCENE_DISTANCES[-1]:g} mm")
    tight = rows.get(f"open3d plane {OPEN3D_SCENE_DISTANCES[0]:g} mm")
    print(f"\n{result['case']} scan scenes, {result['split']} ({', '.join(result['scenes'])}): {result['points']} probe "
          f"points, reference scans of about {result['reference_vertices']} vertices; medians (max) over the scenes")
    print(f"{'method':24s} {'rot deg':>18s} {'trans mm':>18s} {'wall+idx':>9s} {'x o3d15':>8s} {'cpu+idx':>8s} "
          f"{'wall':>7s} {'cpu':>7s} {'iters':>6s}  {'/ o3d3 rot trans both':>21s}")
    for name, r in rows.items():
        ratio = f"{r['wall_build'] / base['wall_build']:.2f}" if base else "-"
        its = f"{r['its']:.0f}" if r["its"] >= 0 else "-"
        print(f"{name:24s} {r['rot']:8.3f} ({r['rot_max']:7.3f}) {r['trans']:8.3f} ({r['trans_max']:7.3f}) "
              f"{1000 * r['wall_build']:9.1f} {ratio:>8s} {1000 * r['cpu_build']:8.1f} {1000 * r['wall']:7.1f} "
              f"{1000 * r['cpu']:7.1f} {its:>6s}  {paired(r, tight):>21s}")


def _importable(name):
    try:
        __import__(name)
        return True
    except ImportError:
        print(f"{name} not importable: its rows are skipped (pip install -r requirements-bench.txt)")
        return False


def main(argv=None):
    import icp_scenes

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=5, help="poses per synthetic case (median over them)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[2000, 20000])
    parser.add_argument("--cases", nargs="+", default=["scan-clean", "scan-partial", "clean", "partial"],
                        choices=["scan-clean", "scan-partial", "clean", "partial"])
    parser.add_argument("--split", choices=list(icp_scenes.SPLITS), default="held-out",
                        help="scan scenes: the identities tuned on, or the held-out ones (see icp_scenes)")
    parser.add_argument("--scenes", type=int, default=3, help="scan scenes per case (one identity each)")
    parser.add_argument("--first-scene", type=int, default=0,
                        help="the scan scenes from this one on (identity seed = the split's first seed + it)")
    parser.add_argument("--repeats", type=int, default=3, help="timed runs per scan scene and method (median)")
    parser.add_argument("--json", type=Path, default=OUT / "icp.json")
    args = parser.parse_args(argv)
    have = {name: _importable(name) for name in ("open3d", "small_gicp")}

    results = []
    for size in args.sizes:
        for kind in args.cases:
            if kind.startswith("scan-"):
                if not icp_scenes.available():
                    print(f"{icp_scenes.SHARED} has no face models: scan scenes skipped")
                    continue
                result = bench_scenes(kind[5:], size, args.split, args.scenes, have, args.repeats, args.first_scene)
                print_scene_table(result)
            else:
                result = bench(kind, size, args.runs if size <= 5000 else max(3, args.runs // 2), have["open3d"])
                print_table(result)
            results.append(result)
            sys.stdout.flush()
    args.json.parent.mkdir(parents=True, exist_ok=True)
    import json

    args.json.write_text(json.dumps(results, indent=2))
    print(f"\nwritten {args.json}")


if __name__ == "__main__":
    main()
