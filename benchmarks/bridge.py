"""Bridge throughput on a 1M-vertex mesh: read and write positions and one float attribute.

    python benchmarks/bridge.py [--vertices 1000000] [--runs 7]

Goal: read + write of positions and one float attribute <= 50 ms (median). The object has a
non-identity world matrix, so reads and writes include the world <-> local transform. Baseline
in the same process: Blender's ``vertices.foreach_get/set("co")`` with float64 buffers, the
obvious slow path.
"""

import sys, os; sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts")); import _bootstrap  # noqa

import argparse
import statistics
import tempfile
import time

os.environ.setdefault("BLENDER_USER_RESOURCES", tempfile.mkdtemp(prefix="facerecon-bench-"))
import bpy  # noqa: E402
import numpy as np  # noqa: E402

from facerecon.core.geometry import rigid  # noqa: E402
from facerecon.facerecon_addon import bridge  # noqa: E402


def grid(n_side):
    x, y = np.meshgrid(np.arange(n_side, dtype=float), np.arange(n_side, dtype=float))
    v = np.column_stack([x.ravel(), y.ravel(), np.sin(x.ravel() / 40.0) * 10.0])
    i = np.arange(n_side * n_side).reshape(n_side, n_side)
    a, b, c, d = i[:-1, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel(), i[1:, :-1].ravel()
    return v, np.concatenate([np.column_stack([a, b, c]), np.column_stack([a, c, d])])


def timed(fn, runs):
    """(median wall ms, min wall ms, median CPU ms); CPU time is what a shared, loaded machine distorts least."""
    wall, cpu = [], []
    for _ in range(runs):
        t, c = time.perf_counter(), time.process_time()
        fn()
        wall.append((time.perf_counter() - t) * 1e3)
        cpu.append((time.process_time() - c) * 1e3)
    return statistics.median(wall), min(wall), statistics.median(cpu)


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--vertices", type=int, default=1_000_000)
    parser.add_argument("--runs", type=int, default=7)
    args = parser.parse_args()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    n_side = int(round(np.sqrt(args.vertices)))
    v, f = grid(n_side)
    n = len(v)
    values = np.random.default_rng(0).random(n)
    co = np.empty(n * 3)
    print(f"bridge on {n:,} vertices, {len(f):,} triangles; wall median, wall min, CPU median of {args.runs} runs (ms); "
          f"load average {os.getloadavg()[0] if hasattr(os, 'getloadavg') else float('nan'):.1f} "
          f"on {os.cpu_count()} cores; Blender {bpy.app.version_string}, Python {sys.version.split()[0]}, "
          f"numpy {np.__version__}")
    for label, matrix in (("identity world matrix", None),
                          ("rotated + translated object", (rigid.euler_xyz(10, 20, 30), [1.0, 2.0, 3.0]))):
        obj = bridge.new_mesh_object(label, v, f)
        if matrix is not None:
            bridge.set_world_matrix(obj, *matrix)
        world = bridge.read_positions(obj)
        bridge.write_attribute(obj, "fr_value", values)
        rows = {
            "read positions (world, float64)": lambda: bridge.read_positions(obj),
            "write positions (world -> local)": lambda: bridge.write_positions(obj, world),
            "write float attribute": lambda: bridge.write_attribute(obj, "fr_value", values),
            "read float attribute": lambda: bridge.read_attribute(obj, "fr_value"),
        }
        results = {name: timed(fn, args.runs) for name, fn in rows.items()}
        mesh_read = timed(lambda: bridge.read_mesh(obj), args.runs)

        def baseline():
            obj.data.vertices.foreach_get("co", co)
            obj.data.vertices.foreach_set("co", co)

        base = timed(baseline, max(3, args.runs // 2))
        total = sum(r[0] for r in results.values())
        total_cpu = sum(r[2] for r in results.values())
        positions = results["read positions (world, float64)"][0] + results["write positions (world -> local)"][0]
        print(f"\n{label}")
        print(f"  {'operation':40s} {'median':>8s} {'min':>8s} {'cpu':>8s}")
        for name, (med, lo, c) in results.items():
            print(f"  {name:40s} {med:8.1f} {lo:8.1f} {c:8.1f}")
        print(f"  {'= read+write positions and one attribute':40s} {total:8.1f} {'':8s} {total_cpu:8.1f}"
              f"   goal <= 50 ms: {'met' if total <= 50 else 'MISSED'}")
        print(f"  {'read_mesh (positions + triangles)':40s} {mesh_read[0]:8.1f} {mesh_read[1]:8.1f} {mesh_read[2]:8.1f}")
        print(f"  {'baseline: vertices co get+set, float64':40s} {base[0]:8.1f} {base[1]:8.1f} {base[2]:8.1f}"
              f"   (bridge positions read+write {base[0] / positions:.1f}x faster)")
        bpy.data.objects.remove(obj)

if __name__ == "__main__":
    main()
