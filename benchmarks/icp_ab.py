"""Partial ICP of a git revision against the work tree's, side by side in one process.

The revision's tree (``git archive``) is imported as a second package beside ``facerecon``, so both
versions run on the same data, interleaved, under the same load: the time ratios are the figure a
change of ``core/registration/icp.py`` or ``core/geometry/surface.py`` should be judged by, not
absolute times of runs made at different moments on a shared machine.

Two workloads: one recognition comparison (``benchmarks/identify.py --comparisons``: a prepared
probe onto a prebuilt gallery face, CPU time of ``partial_icp``) at p = 0.5 and auto, with and
without the gallery faces' candidate grids (``Surface.prepare_for_queries``), and the scan
scenes of ``benchmarks/icp.py`` (``icp_scenes``; CPU time of the index build plus ``partial_icp``)
at p = 1, the scene's p < 1 and auto. Reported: medians of the per-case time ratio (work tree /
revision, each the median of ``--repeats`` runs; scenes: CPU and wall time, the wall time showing
what a second thread gives), the index build alone, and how far the results
moved: rotation / translation error (scenes) and E (both); scenes: "same" counts the scenes whose
pose, distances and kept pairs equal the revision's bit for bit.

    python benchmarks/icp_ab.py [--baseline main] [--comparisons 60 --seed 5]
        [--split held-out --sizes 2000 20000] [--repeats 3] [--skip-comparisons] [--skip-scenes]
"""

import sys, os; sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts")); import _bootstrap  # noqa

import importlib.util
import time
from pathlib import Path

import numpy as np

from _revision import comparison_parser, load_revision, recognition_icp, submodule
from facerecon.core.geometry import rigid
from facerecon.core.geometry.surface import Surface
from facerecon.core.registration.icp import partial_icp

def _identify_benchmark():
    """benchmarks/identify.py as a module (``import identify`` would find scripts/identify.py)."""
    spec = importlib.util.spec_from_file_location("identify_bench", Path(__file__).resolve().parent / "identify.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def baseline(revision):
    """``(Surface, partial_icp)`` of git revision ``revision`` (``_revision.load_revision``)."""
    package = load_revision(revision)
    return (submodule(package, "core.geometry.surface").Surface,
            submodule(package, "core.registration.icp").partial_icp)


def _cpu(fn, *args, **kwargs):
    start = time.process_time()
    out = fn(*args, **kwargs)
    return out, time.process_time() - start


def comparisons(base, count, seed, repeats):
    """Time ratios and E change of one recognition comparison, per p-rate: the revision, the work
    tree, and the work tree with the gallery faces' candidate grids built beforehand
    (``Surface.prepare_for_queries``, as a gallery that calls it); the grid's distances must
    equal the work tree's without it bit for bit."""
    from facerecon.core.geometry import surface as surface_module
    from facerecon.evaluation.face_model import load_face_model

    bench = _identify_benchmark()
    surface_module._GRID_AFTER = np.inf  # the work tree's grids only where built explicitly
    meshes, pairs = bench.comparison_pairs(load_face_model(bench.ICT), count, seed)
    gridded = [Surface(*m) for m in meshes]
    built = [_cpu(s.prepare_for_queries)[1] for s in gridded]
    ours = recognition_icp(partial_icp)
    versions = [(recognition_icp(base[1]), [base[0](*m) for m in meshes]), (ours, [Surface(*m) for m in meshes]),
                (ours, gridded)]
    for icp, surfaces in versions:  # warm-up
        icp(pairs[0][0], surfaces[0], 0.5)
    print(f"\none comparison, {count} pairs of seed {seed}: CPU ms of partial_icp (index prebuilt), medians; "
          f"grid: {len(meshes[0][0])}-vertex faces' grids built beforehand, {np.median(built) * 1000:.0f} ms CPU "
          f"and {np.median([s.grid.nbytes for s in gridded]) / 1e6:.2f} MB each (median)")
    print(f"{'p-rate':>7s} {'baseline':>9s} {'now':>7s} {'grid':>7s} {'now/base':>9s} {'grid/base':>9s} {'grid/now':>9s} "
          f"{'E equal':>8s} {'E rel. change (max up / down)':>30s} {'grid = now':>10s}")
    for p_rate in (0.5, "auto"):
        times, change, equal, same = [], [], 0, 0
        for v, j in pairs:
            runs = [[_cpu(icp, v, surfaces[j], p_rate) for _ in range(repeats)] for icp, surfaces in versions]
            times.append([float(np.median([t for _, t in r])) for r in runs])
            old, new, grid = (r[0][0] for r in runs)
            change.append(new.rms / old.rms - 1.0)
            equal += new.rms == old.rms
            same += new.rms == grid.rms and np.array_equal(new.distances, grid.distances) and np.array_equal(new.kept, grid.kept)
        t = np.array(times)
        print(f"{p_rate!s:>7s} {1000 * np.median(t[:, 0]):9.1f} {1000 * np.median(t[:, 1]):7.1f} {1000 * np.median(t[:, 2]):7.1f} "
              f"{np.median(t[:, 1] / t[:, 0]):9.3f} {np.median(t[:, 2] / t[:, 0]):9.3f} {np.median(t[:, 2] / t[:, 1]):9.3f} "
              f"{equal:4d}/{len(pairs):<3d} {float(np.max(change)):+14.2e} / {float(np.min(change)):+.2e} "
              f"{same:6d}/{len(pairs):<3d}")
        sys.stdout.flush()


def scenes(base, split, sizes, repeats):
    """Time ratio (index build included), build ratio and error change on the scan scenes."""
    import icp_scenes

    if not icp_scenes.available():
        print(f"{icp_scenes.SHARED} has no face models: scan scenes skipped")
        return
    versions = ((base[0], base[1]), (Surface, partial_icp))
    print(f"\nscan scenes, {split}: CPU ms with the index built, medians over 3 scenes (wall ratio: the same runs' "
          f"wall time, index included); errors now (baseline)")
    print(f"{'case':>8s} {'points':>6s} {'p':>5s} {'baseline':>9s} {'now':>7s} {'ratio':>6s} {'index ratio':>11s} {'wall ratio':>10s} "
          f"{'rot deg':>16s} {'trans mm':>16s} {'E max rel. change':>17s} {'same':>5s}")
    for size in sizes:
        for kind in ("clean", "partial"):
            cases = [icp_scenes.make_scene(kind, size, split, i) for i in range(3)]
            for p_rate in (1.0, cases[0].p_rate, "auto"):
                rows, same = [], 0
                for scene in cases:
                    runs, results = [], []
                    for build, icp in versions:
                        samples = []
                        for _ in range(repeats):
                            wall = time.perf_counter()
                            surface, t_build = _cpu(build, *scene.reference)
                            result, t_icp = _cpu(icp, scene.probe, surface, p_rate, max_iterations=50)
                            samples.append((t_build + t_icp, t_build, time.perf_counter() - wall))
                        err = (rigid.rotation_angle_deg(result.rotation, scene.rotation),
                               float(np.linalg.norm(result.translation - scene.translation)))
                        runs.append((*np.median(samples, axis=0), *err, result.rms))
                        results.append(result)
                    rows.append(runs)
                    same += all(np.array_equal(getattr(results[0], k), getattr(results[1], k))
                                for k in ("rotation", "translation", "distances", "kept"))
                r = np.array(rows)  # (scene, version, [time, build, wall, rot, trans, E])
                print(f"{kind:>8s} {size:6d} {p_rate!s:>5s} {1000 * np.median(r[:, 0, 0]):9.1f} "
                      f"{1000 * np.median(r[:, 1, 0]):7.1f} {np.median(r[:, 1, 0] / r[:, 0, 0]):6.3f} "
                      f"{np.median(r[:, 1, 1] / r[:, 0, 1]):11.3f} {np.median(r[:, 1, 2] / r[:, 0, 2]):10.3f} "
                      f"{np.median(r[:, 1, 3]):7.4f} ({np.median(r[:, 0, 3]):.4f}) "
                      f"{np.median(r[:, 1, 4]):7.4f} ({np.median(r[:, 0, 4]):.4f}) "
                      f"{np.max(np.abs(r[:, 1, 5] / r[:, 0, 5] - 1)):17.1e} {same:3d}/{len(cases)}")
                sys.stdout.flush()


def main(argv=None):
    parser = comparison_parser(__doc__, repeats=3)
    parser.add_argument("--comparisons", type=int, default=60)
    parser.add_argument("--seed", type=int, default=5, help="comparisons: faces from this seed (5: held-out)")
    parser.add_argument("--sizes", type=int, nargs="+", default=[2000, 20000])
    parser.add_argument("--skip-comparisons", action="store_true")
    parser.add_argument("--skip-scenes", action="store_true")
    args = parser.parse_args(argv)
    base = baseline(args.baseline)
    print(f"baseline {args.baseline} against the work tree")
    if not args.skip_comparisons:
        comparisons(base, args.comparisons, args.seed, args.repeats)
    if not args.skip_scenes:
        scenes(base, args.split, args.sizes, args.repeats)


if __name__ == "__main__":
    main()
