"""Fill the compiled kernels' on-disk cache: one call of every kernel of ``core`` on tiny inputs.

After an install (new source files) each kernel compiles at its first call, about 14 s in all; a
new process then loads them from numba's cache (``__pycache__`` beside the sources, or numba's
user-wide folder where that is read-only) in about 0.3 s. ``run()`` makes those first calls up
front, through the public paths the operators and scripts take (a ``Surface``, partial ICP cold
and warm-started, exact and signed closest points, the candidate grid), so the cached type
signatures are the ones real calls use. The Blender add-on runs it in a child process when it is
enabled (``facerecon_addon/warm_up.py``); from a shell: ``python scripts/warm_up.py``.

``kernels()`` lists every kernel of the imported ``core`` modules; ``run()`` first imports every
module whose source defines one (``kernel_modules()``) and afterwards checks that each was called
or is named by one that was, so a kernel added to ``core`` that these calls do not reach is
reported rather than left to compile at its first use.
"""

import importlib
import re
import sys
import time
from pathlib import Path

import numpy as np


def kernels() -> dict:
    """``{"module.function": dispatcher}`` of every numba kernel in the imported ``core`` modules."""
    from numba.core.registry import CPUDispatcher

    prefix = __package__ + "."
    found = {}
    for name, module in list(sys.modules.items()):
        if name.startswith(prefix) and module is not None:
            for value in vars(module).values():
                if isinstance(value, CPUDispatcher) and value.py_func.__module__ == name:
                    found[f"{name[len(prefix):]}.{value.py_func.__name__}"] = value
    return found


def _calls():
    """The first calls: a tiny face and a moved half of its vertices through every kernel path."""
    from .face.synthetic import synthetic_face
    from .geometry.mesh import vertex_normals
    from .geometry.surface import Surface
    from .registration.icp import partial_icp

    face = synthetic_face(n_vertices=300)
    surface = Surface(face.vertices, face.faces)  # the index kernels (on its read-only copies)
    vertex_normals(face.vertices, face.faces)  # on writable faces (the face alignment's)
    angle = np.radians(2.0)
    turn = np.array([[np.cos(angle), -np.sin(angle), 0.0], [np.sin(angle), np.cos(angle), 0.0], [0.0, 0.0, 1.0]])
    points = face.vertices[::2] @ turn.T + [0.5, -0.3, 0.2]
    first = partial_icp(points, surface, 0.9)  # coarse vertex steps, walk, certified query (proxy tree)
    partial_icp(points, surface, "auto", coarse_points=None)  # no coarse start: the walk starts by the column grid
    partial_icp(points, surface, 0.8, initial=first)  # warm start: the tangent-plane re-trims
    _, _, tri = surface.closest_points(points)
    surface.closest_points(points, hint=tri)  # a hint's pairs first (keep_nearest)
    surface.signed_distances(points)
    surface.prepare_for_queries()  # the candidate grid: its build and its queries
    surface.closest_points(points)
    surface.grid.locate(points)


def run() -> dict:
    """Call every kernel once; ``{"module.function": how}`` with ``how`` "compiled" (here), "loaded" (from
    the on-disk cache) or "in its caller" (a kernel only other kernels call: its code is in theirs).
    Raises RuntimeError naming the kernels the calls do not reach."""
    for name in kernel_modules():
        importlib.import_module(f"{__package__}.{name}")
    _calls()
    found = kernels()
    reached = _reached(found)
    missed = sorted(set(found) - reached)
    if missed:
        raise RuntimeError(f"the warm-up calls do not reach {', '.join(missed)}: add a call to core/warm_up.py")
    return {name: "compiled" if k.stats.cache_misses else "loaded" if k.stats.cache_hits else "in its caller"
            for name, k in sorted(found.items())}


def _reached(found: dict) -> set:
    """The kernels called from Python in this process (a cache hit or miss) and, transitively, the
    kernels their functions name (compiled into the caller's machine code)."""
    names = {id(k): name for name, k in found.items()}
    reached = {name for name, k in found.items() if k.stats.cache_hits or k.stats.cache_misses}
    todo = list(reached)
    while todo:
        func = found[todo.pop()].py_func
        for global_name in func.__code__.co_names:
            callee = names.get(id(func.__globals__.get(global_name)))
            if callee is not None and callee not in reached:
                reached.add(callee)
                todo.append(callee)
    return reached


def kernel_modules() -> list[str]:
    """The ``core`` modules (dotted, below ``core``) whose source decorates a function with ``@kernel``."""
    root = Path(__file__).resolve().parent
    return sorted(".".join(p.relative_to(root).with_suffix("").parts) for p in root.rglob("*.py")
                  if re.search(r"^@kernel\b", p.read_text(encoding="utf-8"), re.MULTILINE))


def main() -> int:
    """Warm the cache and print one line: the kernels, how many compiled, the wall and CPU time."""
    wall, cpu = time.perf_counter(), time.process_time()
    try:
        done = run()
    except Exception as exc:  # a script's one line on stderr; the kernels still compile at first use
        print(f"warm-up failed: {type(exc).__name__}: {exc}", file=sys.stderr)
        return 1
    count = {how: sum(v == how for v in done.values()) for how in ("compiled", "loaded", "in its caller")}
    print(f"{len(done)} kernels: {count['compiled']} compiled, {count['loaded']} loaded from the cache, "
          f"{count['in its caller']} only inside others; "
          f"{time.perf_counter() - wall:.1f} s wall, {time.process_time() - cpu:.1f} s CPU")
    return 0
