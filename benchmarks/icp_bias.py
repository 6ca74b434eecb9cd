"""Rotation error of partial ICP on the scan scenes, scene by scene, against the noise's own share.

The scan scenes' errors (``benchmarks/icp_scenes.py``: 20k points, 0.1 mm noise) are a few
thousandths of a degree, the size of what the noise alone leaves: medians of three scenes then
rank two methods by luck. Per scene this prints the rotation error of partial ICP (p = 1, the
scene's p < 1, "auto") and of Open3D point-to-plane at 3 mm (when installed), and beside each, in
brackets, its distance from the "oracle" estimate: the linear least-squares step of the true pairs
(each probe point with its own noise-free position on the model face and the face's normal there;
the points that are not outliers and lie within 0.25 mm of the reference), which is what the
noise leaves any estimator with. The bracketed figure is a method's own error, the part a better
estimator could remove; "oracle" is the noise's share. ``--from-truth`` starts partial ICP at the
true pose (tolerance 1e-7, 200 steps): its fixed point, without the convergence from the start.

    python benchmarks/icp_bias.py [--split development-surrey] [--kind partial] [--size 20000] [--scenes 6]
        [--from-truth]
"""

import sys, os; sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts")); import _bootstrap  # noqa

import argparse

os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

import numpy as np
from scipy.spatial.transform import Rotation

import icp_scenes
from facerecon.core.geometry import rigid
from facerecon.core.geometry.surface import Surface
from facerecon.core.registration.icp import STEER, partial_icp

ON_REFERENCE = 0.25  # mm: the oracle's points lie this near the reference


def oracle(scene, surface) -> np.ndarray:
    """Rotation vector (deg) of the least-squares point-to-plane step of the true pairs at the true
    pose, about their centroid (see the module docstring)."""
    use = ~scene.outlier & (surface.closest_points(scene.on_face)[1] < ON_REFERENCE)
    x, n = scene.on_face[use], scene.face_normals[use]
    q = rigid.apply(scene.probe[use], scene.rotation, scene.translation)  # noisy, at the true pose
    u = q - q.mean(axis=0)
    jac = np.hstack([np.cross(u, n), n])
    step = -np.linalg.solve(jac.T @ jac, jac.T @ np.einsum("ij,ij->i", n, q - x))
    return np.degrees(step[:3])


def error_vector(rotation, scene) -> np.ndarray:
    """Rotation vector (deg) of the found rotation after the true one."""
    return np.degrees(Rotation.from_matrix(rotation @ scene.rotation.T).as_rotvec())


def open3d_rotation(scene, surface, distance=3.0):
    """Open3D point-to-plane ICP's rotation at ``distance`` mm onto the reference's vertices and
    normals (as ``benchmarks/icp.py``), or None without Open3D."""
    try:
        import open3d as o3d
    except ImportError:
        return None
    reg = o3d.pipelines.registration
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.array(surface.vertices)))
    target.normals = o3d.utility.Vector3dVector(np.array(surface.vertex_normals))
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(scene.probe))
    result = reg.registration_icp(source, target, distance, np.eye(4), reg.TransformationEstimationPointToPlane(),
                                  reg.ICPConvergenceCriteria(max_iteration=50))
    return np.asarray(result.transformation)[:3, :3]


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--split", choices=list(icp_scenes.SPLITS), default="development-surrey")
    parser.add_argument("--kind", choices=["clean", "partial"], default="partial")
    parser.add_argument("--size", type=int, default=20000)
    parser.add_argument("--scenes", type=int, default=6)
    parser.add_argument("--from-truth", action="store_true", help="start at the true pose (the fixed point)")
    parser.add_argument("--steer", choices=STEER, default=None,
                        help="partial_icp's steer (default: its own, icp.default_steer)")
    args = parser.parse_args(argv)
    if not icp_scenes.available():
        print("the face models are not in ../shared/data", file=sys.stderr)
        return 2
    start = "from the truth" if args.from_truth else "from the scenes' start"
    print(f"{args.kind} scan scenes, {args.split}, {args.size} points, {start}: rotation error deg "
          f"(distance from the oracle)")
    options = {"steer": args.steer}
    if args.from_truth:
        options.update(tolerance=1e-7, max_iterations=200)
    columns, rows = None, []
    for i in range(args.scenes):
        scene = icp_scenes.make_scene(args.kind, args.size, args.split, i)
        surface = Surface(*scene.reference)
        best = oracle(scene, surface)
        found = {}
        initial = {"initial": (scene.rotation, scene.translation)} if args.from_truth else {}
        for p in (1.0, scene.p_rate, "auto"):
            name = f"p={p:g}" if p != "auto" else "auto"
            found[name] = partial_icp(scene.probe, surface, p, **options, **initial).rotation
        o3d = open3d_rotation(scene, surface)
        if o3d is not None:
            found["open3d 3 mm"] = o3d
        errors = {k: error_vector(r, scene) for k, r in found.items()}
        row = [float(np.linalg.norm(best))] + [x for e in errors.values()
                                                for x in (float(np.linalg.norm(e)), float(np.linalg.norm(e - best)))]
        if columns is None:
            columns = list(errors)
            print(f"{'scene':<10} {'oracle':>7} " + " ".join(f"{k:>17}" for k in columns))
        rows.append(row)
        cells = " ".join(f"{row[1 + 2 * k]:7.4f} ({row[2 + 2 * k]:.4f})" for k in range(len(columns)))
        print(f"seed {icp_scenes.SPLITS[args.split]['first_seed'] + i:<5} {row[0]:7.4f} {cells}", flush=True)
    table = np.array(rows)
    for label, stat in (("median", np.median), ("mean", np.mean)):
        cells = " ".join(f"{stat(table[:, 1 + 2 * k]):7.4f} ({stat(table[:, 2 + 2 * k]):.4f})" for k in range(len(columns)))
        print(f"{label:<10} {stat(table[:, 0]):7.4f} {cells}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
