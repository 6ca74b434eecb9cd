"""The cost of building a ``Surface`` (the exact-query index) against a git revision's, in one process.

The references of ``benchmarks/icp_scenes.py`` (range scans of 7-10k vertices, clean and with the
cheek cut, three identities per split): CPU and wall time of the index a registration uses,
``Surface(vertices, faces)`` and its proxy tree (built with the index on two threads, at the first
certified query on one), the work tree's and the revision's interleaved (medians of ``--repeats``
builds after a warm-up), and the part of the work tree's build that is its vertex tree
(``vertex_tree.VertexTree``, rebuilt from the surface's own points; the proxies' cKDTree is built
at its first use, not by the build). The wall time shows what the second thread gives
(``core.parallel``: none in a pool's worker process). The first build in a fresh process (numba's start and the compiled kernels' cache
loads; ``core.jit``) is timed in a subprocess, once.

    python benchmarks/index_build.py [--baseline main] [--split held-out|development] [--repeats 15]
"""

import sys, os; sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts")); import _bootstrap  # noqa

import subprocess
import time

import numpy as np

import icp_scenes
from _revision import comparison_parser, load_revision, submodule
from facerecon.core.geometry.surface import Surface

_FIRST = """
import sys, time
sys.path.insert(0, {scripts!r}); import _bootstrap
start = time.perf_counter()
from facerecon.core.geometry.surface import Surface
imported = time.perf_counter()
import numpy as np
data = np.load({path!r})
first = time.perf_counter(); Surface(data["v"], data["f"]); second = time.perf_counter(); Surface(data["v"], data["f"])
print(imported - start, second - first, time.perf_counter() - second)
"""


def _times(fn, repeats):
    """Median (CPU, wall) seconds of ``fn()`` over ``repeats`` calls."""
    samples = []
    for _ in range(repeats):
        wall, cpu = time.perf_counter(), time.process_time()
        fn()
        samples.append((time.process_time() - cpu, time.perf_counter() - wall))
    return np.median(samples, axis=0)


def _trees(surface):
    """The vertex tree of ``surface``'s index, built again from its own points."""
    from facerecon.core.geometry.vertex_tree import VertexTree

    vertices = surface.vertices[surface.vertex_ids]
    return lambda: VertexTree(vertices)


def first_build(reference):
    """(import, first build, second build) seconds in a fresh process of the work tree."""
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        path = os.path.join(folder, "mesh.npz")
        np.savez(path, v=reference[0], f=reference[1])
        scripts = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts")
        out = subprocess.run([sys.executable, "-c", _FIRST.format(scripts=scripts, path=path)], check=True,
                             capture_output=True, text=True).stdout
    return [float(x) for x in out.split()]


def main(argv=None):
    parser = comparison_parser(__doc__, repeats=15)
    args = parser.parse_args(argv)
    if not icp_scenes.available():
        print(f"{icp_scenes.SHARED} has no face models: nothing to measure")
        return
    old = submodule(load_revision(args.baseline), "core.geometry.surface").Surface
    references = [icp_scenes.make_scene(kind, 2000, args.split, i).reference for kind in ("clean", "partial") for i in range(3)]
    print(f"Surface build + proxy tree, {args.split} scan references, baseline {args.baseline}: ms, medians of {args.repeats}")
    print(f"{'vertices':>8s} {'triangles':>9s} {'base CPU':>8s} {'now CPU':>7s} {'ratio':>6s} {'base wall':>9s} "
          f"{'now wall':>8s} {'ratio':>6s} {'vtree':>6s} {'rest':>6s}")
    rows = []
    for v, f in references:
        old(v, f).proxy_tree, Surface(v, f).proxy_tree  # warm-up: compiled kernels loaded
        base, now = np.zeros(2), np.zeros(2)
        for _ in range(3):  # interleaved, a third of the repeats each
            base += _times(lambda: old(v, f).proxy_tree, args.repeats // 3 or 1) / 3
            now += _times(lambda: Surface(v, f).proxy_tree, args.repeats // 3 or 1) / 3
        trees = _times(_trees(Surface(v, f)), args.repeats)[0]
        rows.append((*base, *now, trees))
        print(f"{len(v):8d} {len(f):9d} {1000 * base[0]:8.2f} {1000 * now[0]:7.2f} {now[0] / base[0]:6.3f} "
              f"{1000 * base[1]:9.2f} {1000 * now[1]:8.2f} {now[1] / base[1]:6.3f} {1000 * trees:6.2f} "
              f"{1000 * (now[0] - trees):6.2f}")
        sys.stdout.flush()
    r = np.array(rows)
    print(f"median CPU {1000 * np.median(r[:, 0]):.2f} -> {1000 * np.median(r[:, 2]):.2f} ms "
          f"(ratio {np.median(r[:, 2] / r[:, 0]):.3f}), of which the vertex tree {1000 * np.median(r[:, 4]):.2f} ms; "
          f"wall {1000 * np.median(r[:, 1]):.2f} -> {1000 * np.median(r[:, 3]):.2f} ms (ratio {np.median(r[:, 3] / r[:, 1]):.3f})")
    imported, first, second = first_build(references[0])
    print(f"fresh process: import {1000 * imported:.0f} ms, first build {1000 * first:.0f} ms "
          f"(numba's start and the kernels' cache loads), second {1000 * second:.1f} ms")


if __name__ == "__main__":
    main()
