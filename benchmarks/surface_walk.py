"""The mesh walk (``SurfaceWalker.closest_points``) of a git revision against the work tree's, in one process.

Per scan scene of ``benchmarks/icp.py`` (``icp_scenes``, 2k and 20k probe points): the probe is
walked along 12 poses from its start to the truth (as ICP steps move it, about 0.4 deg and 0.4 mm a
step) on each version's surface. Reported (CPU ms, medians over the scenes of the medians over
``--repeats`` runs): the first call (its start: each point's nearest proxy, one tree pass), a warm
step (from the last answers), their ratios, and whether every output (closest points, distances,
triangles, barycentric coordinates) equals the revision's bit for bit on every step. The process's
first walk (machine code loaded from the disk cache, or compiled on a fresh install) is timed once,
before the table.

    python benchmarks/surface_walk.py [--baseline main] [--split held-out] [--sizes 2000 20000] [--repeats 5]
"""

import sys, os; sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts")); import _bootstrap  # noqa

import time

import numpy as np

from _revision import comparison_parser, load_revision, submodule
from facerecon.core.geometry import rigid
from facerecon.core.geometry.surface import Surface

POSES = 12


def poses(scene):
    """The probe at ``POSES`` poses from its start to the truth (the rotation a fraction of its angle)."""
    from scipy.spatial.transform import Rotation

    turn = Rotation.from_matrix(scene.rotation).as_rotvec()
    return [rigid.apply(scene.probe, Rotation.from_rotvec(k / POSES * turn).as_matrix(), k / POSES * scene.translation)
            for k in range(1, POSES + 1)]


def run(surface_class, reference, steps, repeats):
    """(first-call CPU s, warm-step CPU s, outputs of every step) of one version, medians of ``repeats``."""
    first, warm, outputs = [], [], None
    for _ in range(repeats):
        surface = surface_class(*reference)
        walker = surface.walker()
        t = time.process_time()
        out = [walker.closest_points(steps[0])]
        first.append(time.process_time() - t)
        t = time.process_time()
        out += [walker.closest_points(q) for q in steps[1:]]
        warm.append((time.process_time() - t) / (len(steps) - 1))
        outputs = out
    return float(np.median(first)), float(np.median(warm)), outputs


def same(a, b):
    return all(np.array_equal(x, y) and x.flags.c_contiguous == y.flags.c_contiguous for x, y in zip(a, b))


def main(argv=None):
    import icp_scenes

    parser = comparison_parser(__doc__, repeats=5)
    parser.add_argument("--sizes", type=int, nargs="+", default=[2000, 20000])
    args = parser.parse_args(argv)
    if not icp_scenes.available():
        print(f"{icp_scenes.SHARED} has no face models: nothing to measure")
        return
    base = submodule(load_revision(args.baseline), "core.geometry.surface").Surface
    warm_up = icp_scenes.make_scene("clean", 2000, args.split, 0)
    t = time.process_time()
    Surface(*warm_up.reference).walker().closest_points(warm_up.probe)
    print(f"baseline {args.baseline} against the work tree; the process's first walk {1000 * (time.process_time() - t):.0f} ms "
          f"CPU (index build included)")
    base(*warm_up.reference).walker().closest_points(warm_up.probe)
    print(f"\n{args.split} scan scenes, {POSES} poses each: CPU ms per call, medians over 3 scenes")
    print(f"{'case':>8s} {'points':>6s} {'first base':>10s} {'now':>6s} {'ratio':>6s} {'step base':>9s} {'now':>6s} "
          f"{'ratio':>6s} {'equal':>6s}")
    for size in args.sizes:
        for kind in ("clean", "partial"):
            rows, equal = [], 0
            for index in range(3):
                scene = icp_scenes.make_scene(kind, size, args.split, index)
                steps = poses(scene)
                old, new = run(base, scene.reference, steps, args.repeats), run(Surface, scene.reference, steps, args.repeats)
                rows.append((old[0], new[0], old[1], new[1]))
                equal += all(same(a, b) for a, b in zip(old[2], new[2]))
            r = np.array(rows)
            print(f"{kind:>8s} {size:6d} {1000 * np.median(r[:, 0]):10.2f} {1000 * np.median(r[:, 1]):6.2f} "
                  f"{np.median(r[:, 1] / r[:, 0]):6.3f} {1000 * np.median(r[:, 2]):9.3f} {1000 * np.median(r[:, 3]):6.3f} "
                  f"{np.median(r[:, 3] / r[:, 2]):6.3f} {equal:4d}/3")
            sys.stdout.flush()


if __name__ == "__main__":
    main()
