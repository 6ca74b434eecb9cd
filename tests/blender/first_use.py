"""The first operators after an install, in a fresh bpy process with an empty kernel cache; prints one JSON line.

    python tests/blender/first_use.py ZIP WORKDIR [--warm-up] [--no-wait]

Installs ZIP into a Blender user folder under WORKDIR (enabled) with ``NUMBA_CACHE_DIR`` an empty
folder there, so every kernel is new to this process and the disk. ``--warm-up``: the add-on starts
its warm-up child (``FACERECON_WARM_UP=1``; off by default in background mode) and the script
waits for it before the operators run (``--no-wait``: they run at once, beside it). Then Match
Faces, Identify (two gallery faces), Align Face and Recover Deformation, each timed, and which kernels this process
compiled or loaded from the cache. With ``--warm-up`` the child then runs once more (as at the
next Blender start: it only loads the cache). Last, the warm-up is started again and the add-on
disabled at once, to show unregister ends the child. Used by tests/blender/test_warm_up.py and benchmarks/first_use.py.
"""

import argparse
import glob
import importlib
import json
import os
import resource
import sys
import time

parser = argparse.ArgumentParser()
parser.add_argument("zip")
parser.add_argument("workdir")
parser.add_argument("--warm-up", action="store_true")
parser.add_argument("--no-wait", action="store_true")
args = parser.parse_args()

CACHE = os.path.join(args.workdir, "numba-cache")
os.environ["BLENDER_USER_RESOURCES"] = os.path.join(args.workdir, "blender-user")
os.environ["NUMBA_CACHE_DIR"] = CACHE
os.environ["FACERECON_WARM_UP"] = "1" if args.warm_up else "0"

import bpy  # noqa: E402  (first: it puts addon_utils on the path)
import addon_utils  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from helpers import PACKAGE, install_extension, select  # noqa: E402


def index_files():
    return len(glob.glob(os.path.join(CACHE, "**", "*.nbi"), recursive=True))


def children_cpu():
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def timed(operator, **kwargs):
    start = time.perf_counter()
    result = operator(**kwargs)
    return result, round(time.perf_counter() - start, 2)


out = {}
cpu0 = children_cpu()
install_extension(args.zip)
warm = importlib.import_module(f"{PACKAGE}.facerecon_addon.warm_up")
bridge = importlib.import_module(f"{PACKAGE}.facerecon_addon.bridge")
out["state_after_enable"] = warm.state()
if args.warm_up and not args.no_wait:
    start = time.perf_counter()
    out["state"] = warm.wait(900)
    out["warm_up_wall_s"] = round(time.perf_counter() - start, 2)  # from the end of the install
    out["warm_up_cpu_s"] = round(children_cpu() - cpu0, 2)
    out["child_output"] = warm.output()
out["index_files_before"] = index_files()

syn = importlib.import_module(f"{PACKAGE}.core.face.synthetic")
rigid = importlib.import_module(f"{PACKAGE}.core.geometry.rigid")
bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
scene = bpy.context.scene
rng = np.random.default_rng(3)
faces = [syn.synthetic_face(syn.random_identity(rng), n_vertices=1500) for _ in range(2)]
gallery = bpy.data.collections.new("Gallery")
scene.collection.children.link(gallery)
refs = [bridge.new_mesh_object(f"Face {i}", f.vertices, f.faces, collection=gallery) for i, f in enumerate(faces)]
moved = rigid.apply(faces[0].vertices, rigid.euler_xyz(1.5, -1.0, 1.0), [1.0, -2.0, 1.5])
probe = bridge.new_mesh_object("Probe", moved, faces[0].faces, collection=scene.collection)

select(probe, refs[0])
out["match"], out["match_s"] = timed(bpy.ops.facerecon.match_faces)
select(probe)
scene.facerecon_identify.gallery = gallery
out["identify"], out["identify_s"] = timed(bpy.ops.facerecon.identify)
out["best"] = scene.facerecon_identify.results[0].name if len(scene.facerecon_identify.results) else None
select(refs[1])
out["align"], out["align_s"] = timed(bpy.ops.facerecon.align_face)
select(probe, refs[0])
out["deformation"], out["deformation_s"] = timed(bpy.ops.facerecon.recover_deformation)
for key in ("match", "identify", "align", "deformation"):
    out[key] = sorted(out[key])

kernels = importlib.import_module(f"{PACKAGE}.core.warm_up").kernels()
out["kernels"] = len(kernels)
out["compiled"] = {n: [str(sig) for sig in k.stats.cache_misses] for n, k in sorted(kernels.items()) if k.stats.cache_misses}
out["loaded"] = sorted(n for n, k in kernels.items() if k.stats.cache_hits)
out["index_files_after"] = index_files()

# the next Blender start, nothing changed: the child only loads the cache
if args.warm_up:
    cpu0, start = children_cpu(), time.perf_counter()
    warm.start(python=sys.executable)
    out["rewarm_state"] = warm.wait(900)
    out["rewarm_wall_s"] = round(time.perf_counter() - start, 2)
    out["rewarm_cpu_s"] = round(children_cpu() - cpu0, 2)
    out["rewarm_output"] = warm.output()

# unregister ends a running child: start one and disable at once
warm.start(python=sys.executable)
child, out["restarted"] = warm._child, warm.running()
addon_utils.disable(PACKAGE, default_set=True)
out["child_ended"] = child.poll() is not None
out["state_after_disable"] = warm.state()
print(json.dumps(out))
