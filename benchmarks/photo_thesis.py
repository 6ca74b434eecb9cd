"""The thesis's three experiments, measured: brightness levels, cell sizes 1-12, memory; plus timing.

1. Brightness: the same rendered face at three exposures (mean face brightness < 40 %, 40-60 %,
   > 60 %, by scaling the PNG's values): is the face found, how deep is the thesis-mode cloud,
   and how well does each mode's depth correlate with the true depth (Pearson r).
2. Cell size 1-12: points kept, spacing between neighbouring points (mm), r of the kept points,
   and a figure of the clouds as Blender renders them (``benchmarks/out/photo_cell_sizes.png``).
   The thesis saw a "cubic look" above cell size 6.
3. Memory: peak resident memory of standalone ``scripts/photo_to_points.py`` runs (thesis: 30-60
   MB), and what a run adds to the resident size after importing numpy and OpenCV (goal <= 30
   MB); everything else counts as added, this package and scipy included. The prior's shape
   model is built (with scipy) by one run before the measured ones and then read from the cache.
4. Timing: 320 x 400 crop to points, after detection, per mode (goal <= 20 ms), medians.

    .venv/bin/python benchmarks/photo_thesis.py [--no-figure] [--json benchmarks/out/photo_thesis.json]
"""

import sys, os; sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts")); import _bootstrap  # noqa

import argparse
import json
import subprocess
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _face_render as fr  # noqa: E402
import photo_depth as accuracy_bench  # noqa: E402

from facerecon.core.photo import photo, photo_depth  # noqa: E402
from facerecon.core.photo.photo_image import load_photo  # noqa: E402

OUT = Path(__file__).resolve().parent / "out"
SCRIPT = Path(__file__).resolve().parents[1] / "scripts" / "photo_to_points.py"
LEVELS = {"dark (< 40 %)": 0.30, "medium (40-60 %)": 0.50, "bright (> 60 %)": 0.70}
MODES = {"brightness (thesis)": dict(mode="brightness"), "brightness, normalised": dict(mode="brightness",
                                                                                           normalize=True),
         "prior (default)": dict(mode="prior")}
SCRIPT_MODES = {"brightness": (), "smoothed": (), "prior": (), "prior --no-refine": ("--no-refine",)}


def test_faces():
    """Two rendered faces with true depth: an ICT face (when the data is present) and a procedural one."""
    faces = [f for f in accuracy_bench.benchmark_faces(quick=True) if f[0].endswith("neutral")]
    return [fr.render_face(v, f, a, f"{label}_l0", light_degrees=0.0) for label, v, f, a in faces]


def face_brightness(rgb: np.ndarray, box) -> float:
    g = photo.crop_geometry(box)
    crop = photo.crop_image(load_photo(rgb), g)
    return float(photo_depth.luminance(crop)[photo.face_mask(g.margin)].mean())


def exposed(rgb8: np.ndarray, box, target: float) -> np.ndarray:
    """The photo with its values scaled so the face's mean brightness is ``target`` (clipped at white)."""
    gain = 1.0
    for _ in range(6):  # clipping makes the mean sub-linear in the gain: a few fixed-point steps
        img = np.clip(rgb8.astype(np.float32) * gain, 0, 255).astype(np.uint8)
        gain *= target / max(face_brightness(img, box), 1e-3)
    return np.clip(rgb8.astype(np.float32) * gain, 0, 255).astype(np.uint8)


def _face_box(loaded) -> np.ndarray:
    """The box the pipeline uses for the largest face (``photo.find_faces``)."""
    return np.asarray(photo.find_faces(loaded)[0].box)


def brightness_experiment(renders):
    rows = []
    for render in renders:
        rgb8 = cv2.imread(str(render.path))[:, :, ::-1]
        box0 = _face_box(load_photo(rgb8))
        for level, target in LEVELS.items():
            img = exposed(rgb8, box0, target)
            row = {"face": render.label, "level": level, "mean": face_brightness(img, box0)}
            try:
                box, row["detected"] = _face_box(load_photo(img)), True
            except photo.NoFaceFound:
                box, row["detected"] = box0, False
            for name, params in MODES.items():
                cloud = photo.photo_to_points(img, face_box=box, **params)
                truth = accuracy_bench.truth_on_crop(cloud, render.true_depth)
                row[name] = accuracy_bench.accuracy(cloud.depth, truth)[0]
                if name.startswith("brightness"):
                    row[f"{name} depth range mm"] = float(np.nanmax(cloud.depth) - np.nanmin(cloud.depth))
            rows.append(row)
    return rows


def cell_size_experiment(render):
    from scipy.spatial import cKDTree

    loaded = load_photo(str(render.path))
    box = _face_box(loaded)
    geometry = photo.crop_geometry(box)
    crop = photo.crop_image(loaded, geometry)
    rows, clouds = [], {}
    for c in range(1, 13):
        times = []
        for _ in range(5):
            t = time.perf_counter()
            cloud = photo.cloud_from_crop(crop, geometry, mode="prior", cell_size=c)
            times.append(time.perf_counter() - t)
        truth = accuracy_bench.truth_on_crop(cloud, render.true_depth).ravel()[cloud.pixel_index]
        ok = np.isfinite(truth)
        spacing = np.median(cKDTree(cloud.points[:, :2]).query(cloud.points[:, :2], k=2)[0][:, 1])
        rows.append({"cell size": c, "points": len(cloud.points), "spacing mm": float(spacing),
                     "r": float(np.corrcoef(cloud.points[ok, 2], truth[ok])[0, 1]),
                     "ms": float(np.median(times) * 1000)})
        clouds[c] = cloud
    return rows, clouds


def cell_size_figure(clouds, path: Path):
    """Cycles renders of the clouds (Blender point clouds, radius growing with the cell size),
    seen 35 degrees from the side, tiled 6 x 2 with the cell size written on each."""
    bpy = fr.bpy_module()
    import math

    from facerecon.core.geometry.colormap import srgb_to_linear
    from facerecon.facerecon_addon import bridge, shading

    tiles = []
    for c, cloud in clouds.items():
        bpy.ops.wm.read_factory_settings(use_empty=True)
        scene = bpy.context.scene
        radius = 0.6 * c * cloud.mm_per_pixel
        obj = bridge.new_point_cloud_object("cloud", cloud.points, colors=srgb_to_linear(cloud.colors, np.float32),
                                            radius=radius, collection=scene.collection)
        shading.show_attribute(obj, "fr_color")
        angle = math.radians(35)
        out = Path(tempfile.mkdtemp()) / f"c{c}.png"
        fr.render_orthographic(scene, out, camera_location=(400 * math.sin(angle), 0.0, 400 * math.cos(angle) + 30),
                               camera_rotation=(0.0, angle, 0.0), ortho_scale=190.0, sun_rotation=(0.3, 0.4, 0.0),
                               sun_energy=3.0, background=0.25, samples=8, size=(220, 260))
        tile = cv2.imread(str(out))
        cv2.putText(tile, f"cell size {c}: {len(cloud.points)} pts", (6, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.45,
                    (255, 255, 255), 1, cv2.LINE_AA)
        tiles.append(tile)
    grid = np.vstack([np.hstack(tiles[:6]), np.hstack(tiles[6:12])])
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), grid)


def _script_run(image: Path, mode: str, cache: Path, extra=()):
    report = cache / "report.json"
    res = subprocess.run([sys.executable, str(SCRIPT), str(image), "--out", str(cache / "out.ply"), "--mode", mode,
                          "--json", str(report), *extra], capture_output=True, text=True,
                         env={**os.environ, "FACERECON_CACHE": str(cache)})
    if res.returncode != 0:
        return {"error": res.stderr.strip()}
    return json.loads(report.read_text())


def memory_experiment(runs: int = 3):
    from skimage import data

    work = Path(tempfile.mkdtemp(prefix="facerecon_mem_"))
    astro = work / "astronaut_512.png"
    cv2.imwrite(str(astro), data.astronaut()[:, :, ::-1])
    hd = work / "portrait_1920x1080.jpg"
    canvas = np.full((1080, 1920, 3), 120, np.uint8)
    canvas[40:1040, 460:1460] = cv2.resize(data.astronaut()[:, :, ::-1], (1000, 1000))
    cv2.imwrite(str(hd), canvas)
    huge = {}
    big = np.full((10000, 10000, 3), 110, np.uint8)
    big[2000:8000, 2000:8000] = cv2.resize(data.astronaut()[:, :, ::-1], (6000, 6000))
    for ext in ("jpg", "png"):
        huge[ext] = work / f"huge_10000x10000.{ext}"
        cv2.imwrite(str(huge[ext]), big)
    del big
    images = [("astronaut 512 x 512 PNG", astro), ("portrait 1920 x 1080 JPEG", hd),
              ("10,000 x 10,000 JPEG", huge["jpg"]), ("10,000 x 10,000 PNG", huge["png"])]
    _script_run(astro, "prior", work)  # builds and caches the face model once, as a first run would
    rows = []
    for label, image in images:
        for mode, extra in SCRIPT_MODES.items():
            reports = [_script_run(image, mode.split()[0], work, extra) for _ in range(runs)]
            if "error" in reports[0]:
                rows.append({"image": label, "mode": mode, "error": reports[0]["error"]})
                continue
            rows.append({
                "image": label, "mode": mode, "points": reports[0]["points"],
                "peak MB": float(np.median([r["memory_mb"]["peak_rss"] for r in reports])),
                "numpy+cv2 MB": float(np.median([r["memory_mb"]["rss_after_imports"] for r in reports])),
                "added MB": float(np.median([r["memory_mb"]["added"] for r in reports])),
                "scipy": any(r["memory_mb"]["scipy_imported"] for r in reports),
                "load ms": float(np.median([r["timing"]["load_ms"] for r in reports])),
                "detect ms": float(np.median([r["timing"]["detect_ms"] for r in reports])),
                "total ms": float(np.median([r["timing"]["total_ms"] for r in reports])),
            })
    return rows


def timing_experiment(repeats: int = 21):
    from skimage import data

    loaded = load_photo(data.astronaut())
    t = time.perf_counter()
    box = _face_box(loaded)
    detect_ms = (time.perf_counter() - t) * 1000
    geometry = photo.crop_geometry(box)
    rows = [{"step": "face detection (512 x 512)", "ms": detect_ms}]
    times = []
    for _ in range(repeats):
        t = time.perf_counter()
        photo.crop_image(loaded, geometry)
        times.append(time.perf_counter() - t)
    rows.append({"step": "crop to 320 x 400", "ms": float(np.median(times) * 1000)})
    crop = photo.crop_image(loaded, geometry)
    variants = {"brightness": dict(mode="brightness"), "smoothed": dict(mode="smoothed"),
                "prior, box only": dict(mode="prior", fit_shape=False, refine=False),
                "prior, shading fit": dict(mode="prior", refine=False), "prior (default)": dict(mode="prior")}
    base = None
    for name, params in variants.items():
        photo.cloud_from_crop(crop, geometry, **params)  # caches (shuffle order, model) outside the timing
        times = []
        for _ in range(repeats):
            t = time.perf_counter()
            photo.cloud_from_crop(crop, geometry, **params)
            times.append(time.perf_counter() - t)
        ms = float(np.median(times) * 1000)
        base = base or ms
        rows.append({"step": f"crop -> points, {name}", "ms": ms, "x brightness": ms / base})
    return rows


def _print_table(title, rows, columns):
    print(f"\n{title}")
    widths = [max(len(c), 10) for c in columns]
    print("  ".join(c.rjust(w) for c, w in zip(columns, widths)))
    for row in rows:
        cells = []
        for c, w in zip(columns, widths):
            v = row.get(c, "")
            cells.append((f"{v:.3f}" if isinstance(v, float) else str(v)).rjust(w))
        print("  ".join(cells))


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--no-figure", action="store_true", help="skip the Blender renders of the cell sizes")
    parser.add_argument("--json", type=Path, default=OUT / "photo_thesis.json")
    args = parser.parse_args(argv)
    renders = test_faces()
    result = {"brightness": brightness_experiment(renders)}
    _print_table("1. Brightness levels (Pearson r with the true depth inside the face)", result["brightness"],
                 ["face", "level", "mean", "detected", *MODES, "brightness (thesis) depth range mm",
                  "brightness, normalised depth range mm"])
    result["cell_size"], clouds = cell_size_experiment(renders[-1])
    _print_table(f"2. Cell size (prior mode, {renders[-1].label})", result["cell_size"],
                 ["cell size", "points", "spacing mm", "r", "ms"])
    if not args.no_figure:
        figure = OUT / "photo_cell_sizes.png"
        cell_size_figure(clouds, figure)
        print(f"   figure: {figure}")
    result["memory"] = memory_experiment()
    _print_table("3. Memory of standalone runs of scripts/photo_to_points.py (median of 3)", result["memory"],
                 ["image", "mode", "points", "peak MB", "numpy+cv2 MB", "added MB", "scipy", "detect ms", "total ms",
                  "error"])
    result["timing"] = timing_experiment()
    _print_table("4. Timing in one process (median of 21 runs)", result["timing"], ["step", "ms", "x brightness"])
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
