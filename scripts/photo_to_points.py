"""Turn the face in a photo into a coloured point cloud (binary PLY), headless.

    python scripts/photo_to_points.py IMAGE --out OUT.ply [--mode brightness|smoothed|prior]
        [--cell-size C] [--scale S] [--rotate X Y Z] [--strength MM] [--normalize] [--no-refine]
        [--margin M] [--box X Y W H] [--face-index N | --all-faces] [--face-model NPZ ...]
        [--prior-mesh MESH] [--depth-map OUT.npy] [--json OUT.json]

``--face-index N`` picks the N-th face found (0, the default: the largest); ``--all-faces`` writes
one cloud per face, OUT with ``_face0``, ``_face1`` ... before ``.ply``. A face turned to profile
is refused (exit 2, the reason on stderr; with ``--all-faces`` it is skipped and reported).
``--face-model`` (repeatable): the ICT / Surrey face model ``.npz`` files the prior is built from
(statistical shapes of real faces; without it the procedural face model is used).

The same pipeline as the Photo to Point Cloud operator (``core.photo.photo``). The PLY is written by
numpy (``core.geometry.point_ply``: x y z float32 in mm, red green blue uchar), so a run needs neither
bpy nor its memory; only ``--prior-mesh`` imports bpy, to read the mesh with Blender's
importers. The JSON report holds the face and crop boxes (source pixels), the point count,
the time of each step (ms) and the process's peak memory (MB): the peak resident size and what
the run added to the resident size after importing numpy and OpenCV, the two libraries every
mode needs (everything else counts as added, this package's own modules included; scipy is
imported only to build the prior's shape model, which happens once: the model is then kept in
$FACERECON_CACHE, default ~/.cache/facerecon; an unwritable folder means building it each run).
"""

import sys, os; sys.path.insert(0, os.path.dirname(os.path.abspath(__file__))); import _bootstrap  # noqa

import time

import _cli


def _rss_mb() -> float:
    """Current resident set size in MB (Linux /proc, Windows working set; elsewhere the peak so far)."""
    if sys.platform == "win32":
        return _windows_memory_mb()[0]
    try:
        with open("/proc/self/statm") as fh:
            return int(fh.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
    except (OSError, ValueError, IndexError):
        return _peak_mb()


def _peak_mb() -> float:
    """Peak resident size in MB: Linux's VmHWM of this program (ru_maxrss can carry the peak of
    the process that started it across exec), Windows' peak working set, else ru_maxrss."""
    if sys.platform == "win32":
        return _windows_memory_mb()[1]
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except (OSError, ValueError):
        pass
    import resource  # POSIX only

    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return peak / 2**20 if sys.platform == "darwin" else peak / 1024


def _windows_memory_mb() -> tuple[float, float]:
    """(working set, peak working set) of this process in MB, from psapi's GetProcessMemoryInfo."""
    import ctypes
    from ctypes import wintypes

    class Counters(ctypes.Structure):
        _fields_ = [("cb", wintypes.DWORD), ("PageFaultCount", wintypes.DWORD)] + [
            (name, ctypes.c_size_t) for name in (
                "PeakWorkingSetSize", "WorkingSetSize", "QuotaPeakPagedPoolUsage", "QuotaPagedPoolUsage",
                "QuotaPeakNonPagedPoolUsage", "QuotaNonPagedPoolUsage", "PagefileUsage", "PeakPagefileUsage")]

    counters = Counters(cb=ctypes.sizeof(Counters))
    process = ctypes.windll.kernel32.GetCurrentProcess()
    if not ctypes.windll.psapi.GetProcessMemoryInfo(process, ctypes.byref(counters), counters.cb):
        raise OSError("GetProcessMemoryInfo failed")
    return counters.WorkingSetSize / 2**20, counters.PeakWorkingSetSize / 2**20


def parse_args(argv):
    from facerecon.core.photo import photo
    from facerecon.core.photo.photo_depth import MODES

    p = _cli.ArgumentParser(description="Photo of a face -> coloured 3D point cloud (PLY).")
    p.add_argument("image", help="photo with a frontal face (PNG, JPEG, TIFF, ...)")
    p.add_argument("--out", required=True, help="output point cloud, .ply")
    p.add_argument("--mode", choices=MODES, default="prior", help="depth mode (default: prior)")
    p.add_argument("--cell-size", type=int, default=1, help="keep one pixel in C*C (default 1: all)")
    p.add_argument("--scale", type=_cli.finite_float, default=1.0)
    p.add_argument("--rotate", type=_cli.finite_float, nargs=3, default=(0.0, 0.0, 0.0), metavar=("X", "Y", "Z"),
                   help="rotation in degrees about x, y, z")
    p.add_argument("--strength", type=_cli.finite_float, default=photo.DEFAULT_STRENGTH, help="depth strength in mm")
    p.add_argument("--normalize", action="store_true", help="stretch the face's brightness to 0..1 first")
    p.add_argument("--no-refine", action="store_true",
                   help="prior mode: skip the per-pixel shading refinement (about 40 %% less time, less accurate)")
    p.add_argument("--margin", type=_cli.finite_float, default=photo.DEFAULT_MARGIN,
                   help=f"crop margin around the face box, in box widths per side (default {photo.DEFAULT_MARGIN})")
    p.add_argument("--box", type=_cli.finite_float, nargs=4, metavar=("X", "Y", "W", "H"),
                   help="face box in pixels (skips face detection)")
    which = p.add_mutually_exclusive_group()
    which.add_argument("--face-index", type=int, default=0, help="which face, largest first (default 0)")
    which.add_argument("--all-faces", action="store_true", help="one cloud per face found")
    p.add_argument("--face-model", action="append", default=[], metavar="NPZ",
                   help="ICT or Surrey face model file to build the prior from (repeatable)")
    p.add_argument("--prior-mesh", help="mesh (.ply/.obj/.stl, canonical frame, mm) used as the face prior")
    p.add_argument("--depth-map", help="also save the 400 x 320 depth map (mm, NaN off the face) as .npy")
    p.add_argument("--json", help="write a report here")
    args = p.parse_args(argv)
    if not args.out.lower().endswith(".ply"):
        p.error("--out must be a .ply file")
    if args.depth_map and not args.depth_map.lower().endswith(".npy"):
        p.error("--depth-map must be a .npy file")
    if args.face_index < 0:
        p.error("--face-index must be >= 0")
    if args.box is not None and (args.all_faces or args.face_index):
        p.error("--box gives the face: it excludes --face-index and --all-faces")
    for path in args.face_model:
        if not os.path.isfile(path):
            p.error(f"--face-model {path}: no such file")
    return args


def _cache_dir() -> str:
    """Where the built face-prior model is kept between runs: $FACERECON_CACHE or the user cache."""
    if os.environ.get("FACERECON_CACHE"):
        return os.environ["FACERECON_CACHE"]
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "facerecon")


def _numbered(path: str, k: int) -> str:
    """``path`` with ``_face<k>`` before its suffix."""
    stem, suffix = os.path.splitext(path)
    return f"{stem}_face{k}{suffix}"


def main(argv):
    import cv2  # noqa: F401  (numpy and OpenCV are the baseline; all imported later counts as added)
    import numpy as np

    baseline = _rss_mb()
    from facerecon.core.geometry.point_ply import write_point_ply
    from facerecon.core.photo import face_detect, photo
    from facerecon.core.photo.photo_image import load_photo

    args = parse_args(argv)
    for path, what in ((args.out, "--out"), (args.depth_map, "--depth-map"), (args.json, "--json")):
        _cli.check_output(path, what)  # before any work
    times = {}
    t0 = time.perf_counter()
    loaded = load_photo(args.image)
    times["load_ms"] = (time.perf_counter() - t0) * 1000
    t = time.perf_counter()
    refused = []
    if args.box is not None:
        jobs = [(None, np.asarray(args.box, dtype=float))]
    else:
        faces = photo.find_faces(loaded)
        if args.all_faces:
            jobs = []
            for k in range(len(faces)):
                try:
                    jobs.append((k, np.asarray(photo.choose_face(faces, k).box)))
                except photo.NotAFace as exc:
                    refused.append({"face": k, "reason": str(exc)})
                    print(f"skipped: {exc}", file=sys.stderr)
            if not jobs:
                raise photo.NotAFace(f"no usable face: {refused[0]['reason']}")
        else:
            jobs = [(None, np.asarray(photo.choose_face(faces, args.face_index).box))]
    times["detect_ms"] = (time.perf_counter() - t) * 1000
    face_detect.release_detectors()  # done with them: their memory serves the depth stage
    prior = None
    if args.prior_mesh:
        from facerecon.core.geometry.mesh import check_millimetres
        from facerecon.facerecon_addon.mesh_io import load_mesh

        prior = load_mesh(args.prior_mesh)
        check_millimetres(prior[0], os.path.basename(args.prior_mesh))
    clouds = []
    times["crop_depth_points_ms"] = times["write_ms"] = 0.0
    for k, box in jobs:
        t = time.perf_counter()
        geometry = photo.crop_geometry(box, args.margin)
        cloud = photo.cloud_from_crop(photo.crop_image(loaded, geometry), geometry, mode=args.mode,
                                      cell_size=args.cell_size, scale=args.scale, rotation=tuple(args.rotate),
                                      strength=args.strength, normalize=args.normalize, prior_mesh=prior,
                                      refine=False if args.no_refine else None, face_models=tuple(args.face_model),
                                      cache_dir=_cache_dir() if args.mode == "prior" else None)
        times["crop_depth_points_ms"] += (time.perf_counter() - t) * 1000
        t = time.perf_counter()
        out, depth_map = (args.out, args.depth_map) if k is None else (
            _numbered(args.out, k), args.depth_map and _numbered(args.depth_map, k))
        write_point_ply(_cli.with_folder(out), cloud.points, cloud.colors)
        if depth_map:
            np.save(_cli.with_folder(depth_map), cloud.depth)
        times["write_ms"] += (time.perf_counter() - t) * 1000
        clouds.append((k, out, cloud))
    k, out, cloud = clouds[0]
    times["total_ms"] = (time.perf_counter() - t0) * 1000
    peak = _peak_mb()
    report = {
        "image": os.path.abspath(args.image),
        "out": os.path.abspath(out),
        "mode": args.mode,
        "cell_size": args.cell_size,
        "refine": args.mode == "prior" and not args.no_refine and not args.face_model,
        "face_models": [os.path.abspath(p) for p in args.face_model],
        "source_size": loaded.source_size,
        "face_box": cloud.face_box,
        "face_detected": args.box is None,
        "crop_box": cloud.crop_box,
        "mm_per_pixel": cloud.mm_per_pixel,
        "points": len(cloud.points),
        "timing": times,
        "memory_mb": {"peak_rss": peak, "rss_after_imports": baseline, "added": peak - baseline,
                      "baseline": "numpy + OpenCV imported", "scipy_imported": "scipy" in sys.modules},
    }
    if args.all_faces:
        report["faces"] = [{"face": k, "out": os.path.abspath(out), "face_box": c.face_box, "crop_box": c.crop_box,
                            "points": len(c.points)} for k, out, c in clouds]
        report["refused"] = refused
    if args.json:
        _cli.write_json(args.json, report)
    for k, out, c in clouds:
        print(f"{len(c.points)} points -> {out} ({times['total_ms']:.0f} ms, peak {peak:.0f} MB)")
    return 0


if __name__ == "__main__":
    _cli.run(main)
