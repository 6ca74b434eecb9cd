"""Accuracy of photo -> depth against the true depth of rendered faces, on a held-out split.

Scenes (``_photo_scenes``): ICT heads (ears, neck, eyeballs) and Surrey faces, random identities,
neutral / smile / sad, a painted albedo with brows, eyes, lips and a hair-line, one sun frontal,
from above or from the side, random scale and position in a 640 x 800 frame, rendered by Cycles;
true depth ray-cast per pixel. Three splits with their own seeds, light angles and framings
(written down in ``_photo_scenes.SPLITS``): ``development`` was looked at while choosing the
method and its settings; ``held-out`` was looked at once before the last change (the detector's
CLAHE, chosen on a development failure); ``held-out-2`` was rendered and evaluated only after it.

The pipeline runs on the PNG with its own detection (face, then eyes). Reported per variant,
inside the face ellipse of the crop: Pearson r with the true depth, and the RMSE after the
least-squares scale and offset that best maps the reconstruction onto the truth, in % of the
true depth range there (max - min). The face-model prior is built from the same two models the
scenes are drawn from (other identities): the row "other model's prior" builds it from the model
the scene is not drawn from, the fairer figure for a face neither model has seen.

    OPENBLAS_NUM_THREADS=1 .venv/bin/python benchmarks/photo_depth.py [--split held-out] [--limit N]
        [--json benchmarks/out/photo_depth.json] [--pictures] [--timing]
"""

import sys, os; sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts")); import _bootstrap  # noqa

import argparse
import json
import time
from pathlib import Path

import numpy as np
from scipy.spatial import cKDTree

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import _face_render as fr  # noqa: E402
import _photo_scenes as ps  # noqa: E402

from facerecon.core.face.synthetic import FaceExpression, random_identity, synthetic_face  # noqa: E402
from facerecon.core.photo import photo  # noqa: E402

DATA = _bootstrap.SHARED_DATA
OUT = Path(__file__).resolve().parent / "out"
CACHE = OUT / "prior_cache"

def synthetic_marks(face) -> fr.FaceMarks:
    """Brows, eyes and lips of a procedural face from its identity (eye centres at
    (+-eye_spacing / 2, nose_length - 3), brows 10 mm above them) and its mouth corners."""
    ident = face.identity
    ye, xe = ident.nose_length - 3.0, ident.eye_spacing / 2.0
    t = np.linspace(0, 2 * np.pi, 6, endpoint=False)
    eyes = tuple(np.c_[sx * xe + 13.0 * np.cos(t), ye + 5.0 * np.sin(t), np.zeros(6)] for sx in (-1, 1))
    brows = tuple(np.c_[sx * xe + np.array([-18.0, -6.0, 6.0, 18.0]), ye + 10.0 + np.array([0.0, 3.0, 3.0, 0.5]),
                        np.zeros(4)] for sx in (-1, 1))
    (lx, ly, _), (rx, ry, _) = face.mouth_corners
    u = np.linspace(0, 2 * np.pi, 12, endpoint=False)
    lips = np.c_[(lx + rx) / 2 + (lx - rx) / 2 * np.cos(u), (ly + ry) / 2 + 6.0 * np.sin(u), np.zeros(12)]
    tree = cKDTree(face.vertices[:, :2])

    def on_surface(points):  # z of the nearest vertex in x-y
        return np.c_[points[:, :2], face.vertices[tree.query(points[:, :2])[1], 2]]

    return fr.FaceMarks(brows=tuple(map(on_surface, brows)), eyes=tuple(map(on_surface, eyes)), lips=on_surface(lips))


def benchmark_faces(quick: bool):
    """(label, vertices, faces, albedo) of procedural, ICT and Surrey faces, nose tip at the origin
    (the faces of ``photo_thesis.py``'s experiments)."""
    rng = np.random.default_rng(5)
    out = []
    exprs = [None, FaceExpression(smile=0.8), FaceExpression(surprise=0.8)]
    for k, expr in enumerate(exprs[: 2 if quick else 3]):
        face = synthetic_face(random_identity(rng), expr, n_vertices=20000)
        name = "neutral" if expr is None else ("smile" if expr.smile else "surprise")
        out.append((f"procedural{k}_{name}", face.vertices, face.faces,
                    fr.painted_albedo(face.vertices, synthetic_marks(face))))
    from facerecon.evaluation.face_model import load_face_model

    ict_path = DATA / "ict_face_model" / "ict_face_model.npz"
    if ict_path.exists():
        model = load_face_model(ict_path)
        for k, expr in enumerate([None, {"smile": 0.8}, {"surprise": 0.8}, {"sad": 0.8}][: 2 if quick else 4]):
            coeffs = None if k == 0 else model.random_identity(rng)
            v, f = model.face(coeffs, expr)
            marks = fr.FaceMarks.from_landmarks68(v[model.landmarks68])
            v, f = fr.with_eyeballs(v, f, marks)
            out.append((f"ict{k}_{next(iter(expr)) if expr else 'neutral'}", v, f, fr.painted_albedo(v, marks)))
    surrey_path = DATA / "surrey_face_model" / "sfm_shape_3448.npz"
    if surrey_path.exists():
        model = load_face_model(surrey_path)
        for k, expr in enumerate([None, {"smile": 0.8}, {"surprise": 0.6}][: 2 if quick else 3]):
            coeffs = None if k == 0 else model.random_identity(rng)
            v, f = model.face(coeffs, expr)
            out.append((f"surrey{k}_{next(iter(expr)) if expr else 'neutral'}", v, f,
                        fr.painted_albedo(v, fr.FaceMarks.from_surrey(v))))
    return out


def truth_on_crop(cloud, true_depth: np.ndarray) -> np.ndarray:
    """The true depth at the centre of each crop pixel (nearest render pixel), NaN off the render."""
    x0, y0, x1, y1 = cloud.crop_box
    u = np.floor(x0 + (np.arange(photo.CROP_WIDTH) + 0.5) * (x1 - x0) / photo.CROP_WIDTH).astype(int)
    v = np.floor(y0 + (np.arange(photo.CROP_HEIGHT) + 0.5) * (y1 - y0) / photo.CROP_HEIGHT).astype(int)
    h, w = true_depth.shape
    out = np.full((photo.CROP_HEIGHT, photo.CROP_WIDTH), np.nan)
    ok_u, ok_v = (u >= 0) & (u < w), (v >= 0) & (v < h)
    out[np.ix_(ok_v, ok_u)] = true_depth[np.ix_(v[ok_v], u[ok_u])]
    return out


def accuracy(reconstructed: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Pearson r and RMSE (mm) after the best least-squares scale and offset, on pixels where both exist."""
    m = np.isfinite(reconstructed) & np.isfinite(truth)
    a, b = reconstructed[m].astype(np.float64), truth[m]
    design = np.c_[a, np.ones_like(a)]
    coef, *_ = np.linalg.lstsq(design, b, rcond=None)
    return float(np.corrcoef(a, b)[0, 1]), float(np.sqrt(np.mean((design @ coef - b) ** 2)))


VARIANTS = {
    "Brightness (thesis)": dict(mode="brightness"),
    "Face Prior, procedural, Haar box (old depth)": dict(mode="prior", box="detected"),
    "Face Prior, procedural, eye box": dict(mode="prior"),
    "Face Prior, face models: placed only": dict(mode="prior", models="both", fit_shape=False, refine=False),
    "Face Prior, face models: + shading fit (default)": dict(mode="prior", models="both"),
    "Face Prior, face models: + fit + refine": dict(mode="prior", models="both", refine=True),
    "Face Prior, other model's prior: shading fit": dict(mode="prior", models="other"),
}
REPORTED = "Face Prior, face models: + shading fit (default)"


def _models_for(which: str, scene_model: str) -> tuple[str, ...]:
    files = {k: str(v) for k, v in ps.MODEL_FILES.items() if v.exists()}
    if which == "both":
        return tuple(files.values())
    return tuple(v for k, v in files.items() if k != scene_model)


def accuracy_pct(reconstructed: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    """Pearson r and the RMSE after the best scale and offset in % of the true depth range."""
    r, rmse = accuracy(reconstructed, truth)
    m = np.isfinite(reconstructed) & np.isfinite(truth)
    return r, 100.0 * rmse / float(np.ptp(truth[m]))


def evaluate(scene, variants=VARIANTS) -> dict:
    """{variant: (r, rmse %)} of one scene, plus whether the face and the eyes were found."""
    loaded = photo.load_photo(str(scene.render.path))
    row = {"scene": scene.label, "model": scene.model, "light": scene.light, "found": True, "eyes": False,
           "metrics": {}}
    try:
        face = photo.find_faces(loaded)[0]
    except photo.NoFaceFound:  # the user gets no cloud: counted as r 0, RMSE 100 %
        row["found"] = False
        row["metrics"] = {name: (0.0, 100.0) for name in variants}
        return row
    row["eyes"] = face.eyes is not None
    for name, spec in variants.items():
        spec = dict(spec)
        box = face.detected_box if spec.pop("box", None) == "detected" else face.box
        which = spec.pop("models", None)
        models = _models_for(which, scene.model) if which else ()
        cloud = photo.photo_to_points(loaded, face_box=box, face_models=models, cache_dir=str(CACHE), **spec)
        row["metrics"][name] = accuracy_pct(cloud.depth, truth_on_crop(cloud, scene.render.true_depth))
    return row


def run(split: str, limit=None) -> list[dict]:
    rows = []
    for scene in ps.scenes(split, limit):
        row = evaluate(scene)
        rows.append(row)
        r = {k: v[0] for k, v in row["metrics"].items()}
        print(f"  {scene.label:40s} face {'yes' if row['found'] else 'NO '} eyes {'yes' if row['eyes'] else 'no '}"
              f"  r thesis {r['Brightness (thesis)']:6.3f}"
              f"  old {r['Face Prior, procedural, Haar box (old depth)']:6.3f}  reported {r[REPORTED]:6.3f}",
              flush=True)
    return rows


def table(rows: list[dict], title: str) -> str:
    """Per variant: median r [lowest] and median RMSE % per model and per light set-up, and over all."""
    groups = {"all": rows}
    for key in ("model", "light"):
        for value in dict.fromkeys(r[key] for r in rows):
            groups[value] = [r for r in rows if r[key] == value]
    head = (f"{title}: {len(rows)} renders, face found in {sum(r['found'] for r in rows)} (a miss counts as "
            f"r 0, RMSE 100 %), both eyes in {sum(r['eyes'] for r in rows)}")
    header = f"{'variant':48s}" + "".join(f"{g + ' (' + str(len(sel)) + ')':>27s}" for g, sel in groups.items())
    lines = [head, header, "-" * len(header)]
    for name in VARIANTS:
        cells = []
        for sel in groups.values():
            r = np.array([x["metrics"][name][0] for x in sel])
            e = np.array([x["metrics"][name][1] for x in sel])
            cells.append(f"{np.median(r):.3f} [{r.min():.2f}] {np.median(e):4.1f} [{e.max():4.1f}]%")
        lines.append(f"{name:48s}" + "".join(f"{c:>27s}" for c in cells))
    lines.append("cells: median r [lowest r], median [largest] RMSE after scale + offset in % of the true depth range")
    return "\n".join(lines)


# the side views: three renders of the last held-out split, one per light set-up (label prefix, light)
PICTURE_SPLIT = "held-out-2"
PICTURES = (("held-out-2_ict0", "frontal"), ("held-out-2_surrey0", "side"), ("held-out-2_ict1", "above"))


def side_view(cloud, truth=None, size=400) -> np.ndarray:
    """(size, 2 * size, 3) BGR: the crop beside the cloud seen from the subject's left (z to the
    right, y up): every point grey, the points within 3 mm of the nose's vertical line dark blue,
    the true surface there red (the cloud mapped onto the truth by its best scale and offset)."""
    import cv2

    pts = cloud.points
    z = pts[:, 2].copy()
    if truth is not None:
        t = truth.ravel()[cloud.pixel_index]
        ok = np.isfinite(t) & np.isfinite(z)
        a, b = np.polyfit(z[ok], t[ok], 1)
        z = a * z + b
    d = cloud.depth
    nose_col = int(np.nanargmax(np.nanmax(np.where(cloud.face_mask, d, np.nan), axis=0)))
    line = np.abs(pts[:, 0] - (nose_col - (photo.CROP_WIDTH - 1) / 2) * cloud.mm_per_pixel) < 3.0
    canvas = np.full((size, size, 3), 255, np.uint8)
    span = max(float(np.ptp(pts[:, 1])), 1.0) * 1.1
    zc, yc = float(np.nanmedian(z)), float(np.mean(pts[:, 1]))

    def px(zz, yy):
        return np.c_[(zz - zc) / span * size + size / 2, size / 2 - (yy - yc) / span * size].astype(int)

    for sel, colour in ((np.ones(len(z), bool), (200, 200, 200)), (line, (150, 60, 20))):
        for u, v in px(z[sel], pts[sel, 1]):
            if 0 <= u < size and 0 <= v < size:
                canvas[v, u] = colour
    if truth is not None:
        tl = t[line & np.isfinite(t)]
        for u, v in px(tl, pts[line & np.isfinite(t), 1]):
            if 0 <= u < size and 0 <= v < size:
                cv2.circle(canvas, (int(u), int(v)), 1, (40, 40, 220), -1)
    crop = cv2.cvtColor((np.clip(cloud.crop_rgb, 0, 1) * 255).astype(np.uint8), cv2.COLOR_RGB2BGR)
    crop = cv2.resize(crop, (int(size * photo.CROP_WIDTH / photo.CROP_HEIGHT), size))
    return np.hstack([crop, canvas])


def pictures(out_dir=OUT / "photo_side_views") -> list[Path]:
    """Side views of three held-out renders (with the true profile) and of the faces of the real
    photos in ../shared/data/real_photos (no truth there), reported prior; PNGs in ``out_dir``."""
    import cv2

    out_dir.mkdir(parents=True, exist_ok=True)
    models = _models_for("both", "")
    written = []
    for scene in ps.scenes(PICTURE_SPLIT):
        if not any(scene.label.startswith(p) and scene.light == li for p, li in PICTURES):
            continue
        loaded = photo.load_photo(str(scene.render.path))
        cloud = photo.photo_to_points(loaded, face_models=models, cache_dir=str(CACHE))
        path = out_dir / f"{scene.label}.png"
        cv2.imwrite(str(path), side_view(cloud, truth_on_crop(cloud, scene.render.true_depth)))
        written.append(path)
    for image in sorted((DATA / "real_photos").glob("*.jpg")):
        loaded = photo.load_photo(str(image))
        faces = photo.find_faces(loaded)
        for k, face in enumerate(faces):
            path = out_dir / f"real_{image.stem}_face{k}.png"
            try:
                photo.choose_face(faces, k)
            except photo.NotAFace as exc:
                print(f"  {image.name} face {k}: refused ({exc})")
                continue
            cloud = photo.photo_to_points(loaded, face_box=face.box, face_models=models, cache_dir=str(CACHE))
            cv2.imwrite(str(path), side_view(cloud))
            written.append(path)
    return written


TIMED = {"Brightness (thesis)": dict(mode="brightness"),
         "Face Prior, procedural (fit + refine)": dict(mode="prior"),
         "Face Prior, face models (fit, default)": dict(mode="prior", models="both"),
         "Face Prior, face models, fit + refine": dict(mode="prior", models="both", refine=True)}


def timing(repeats: int = 15) -> str:
    """Warm time of crop -> points (cell size 1, after detection) per mode, medians over ``repeats``
    runs on three development renders, in one process, with the ratio to the procedural prior;
    then what a standalone script run adds to its resident memory, with and without face models."""
    import subprocess
    import tempfile

    lines = [f"{'mode':42s}{'median ms':>11s}{'ratio':>8s}"]
    crops = []
    for scene in ps.scenes("development")[::4][:3]:
        loaded = photo.load_photo(str(scene.render.path))
        g = photo.crop_geometry(photo.find_faces(loaded)[0].box)
        crops.append((photo.crop_image(loaded, g), g))
    medians = {}
    for name, spec in TIMED.items():
        spec = dict(spec)
        models = _models_for(spec.pop("models"), "") if "models" in spec else ()
        times = []
        for crop, g in crops:
            photo.cloud_from_crop(crop, g, face_models=models, cache_dir=str(CACHE), **spec)  # warm
            for _ in range(repeats):
                t = time.perf_counter()
                photo.cloud_from_crop(crop, g, face_models=models, cache_dir=str(CACHE), **spec)
                times.append(time.perf_counter() - t)
        medians[name] = 1000 * float(np.median(times))
    base = medians["Face Prior, procedural (fit + refine)"]
    lines += [f"{n:42s}{m:11.1f}{m / base:8.2f}" for n, m in medians.items()]
    script = Path(__file__).resolve().parents[1] / "scripts" / "photo_to_points.py"
    image = ps.scenes("development")[0].render.path
    env = dict(os.environ, FACERECON_CACHE=str(CACHE), OPENBLAS_NUM_THREADS="1")
    lines.append("")
    with tempfile.TemporaryDirectory() as tmp:
        for label, extra in (("procedural prior", []), ("face models", sum((["--face-model", m] for m in
                                                                           _models_for("both", "")), []))):
            for k in range(3):  # the first run may build and cache the model
                report = Path(tmp) / f"r{k}.json"
                subprocess.run([sys.executable, str(script), str(image), "--out", str(Path(tmp) / "c.ply"),
                                "--json", str(report), *extra], check=True, capture_output=True, env=env)
            memory = json.loads(report.read_text())["memory_mb"]
            lines.append(f"script run, {label}: {memory['added']:.1f} MB added over numpy + OpenCV "
                         f"(peak {memory['peak_rss']:.0f} MB)")
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--split", choices=("development", "held-out", "held-out-2", "both", "all"), default="all")
    parser.add_argument("--limit", type=int, default=None, help="only the first N scenes of each split")
    parser.add_argument("--json", type=Path, default=None, help="write all numbers here")
    parser.add_argument("--pictures", action="store_true",
                        help=f"only write side views of three held-out renders and the real photos to {OUT}")
    parser.add_argument("--timing", action="store_true", help="only the time and memory table")
    args = parser.parse_args(argv)
    if args.timing:
        print(timing())
        return
    if args.pictures:
        for path in pictures():
            print(path)
        return
    t0 = time.perf_counter()
    splits = {"both": ("development", "held-out"), "all": tuple(ps.SPLITS)}.get(args.split, (args.split,))
    result = {}
    for split in splits:
        print(split, flush=True)
        result[split] = run(split, args.limit)
    for split in splits:
        print()
        print(table(result[split], split))
    print(f"\n{time.perf_counter() - t0:.0f} s (renders are cached in {fr.OUT})")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
