"""Accuracy of photo -> depth against the true depth of rendered faces.

Faces: procedural (``core.face.synthetic``), ICT and Surrey model faces (``evaluation.face_model``, from
../shared/data when present), neutral and with expressions, each rendered by Cycles (CPU,
orthographic front camera) under a frontal sun and a sun turned 30 degrees about the vertical
axis, with a painted skin albedo (brows, eyes, lips). The pipeline runs on the rendered PNG with
its own face detection; the true depth is the mesh rasterised on the render's pixels and sampled
at the crop pixels. Reported per variant, inside the face ellipse: Pearson r, and the RMSE (mm)
after the least-squares scale and offset that best maps the reconstruction onto the truth.

The procedural faces come from the same generator as the default prior's shape model, so their
numbers flatter the prior; the ICT and Surrey faces are independent of it.

    .venv/bin/python benchmarks/photo_depth.py [--quick] [--json benchmarks/out/photo_depth.json]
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

from facerecon.core.face.synthetic import FaceExpression, random_identity, synthetic_face  # noqa: E402
from facerecon.core.photo import photo  # noqa: E402

DATA = _bootstrap.SHARED_DATA
OUT = Path(__file__).resolve().parent / "out"

VARIANTS = {
    "brightness (thesis)": dict(mode="brightness"),
    "brightness, normalised": dict(mode="brightness", normalize=True),
    "smoothed": dict(mode="smoothed"),
    "prior: box only": dict(mode="prior", fit_shape=False, refine=False),
    "prior: box + high-pass detail": dict(mode="prior", fit_shape=False, refine=False, detail=1.0),
    "prior: shading fit": dict(mode="prior", fit_shape=True, refine=False),
    "prior: fit + refine (default)": dict(mode="prior"),
    "prior: fit + refine + high-pass": dict(mode="prior", detail=1.0),
}
# the same with the box the crop expects, from the known nose position: the error left without detection error
KNOWN_BOX = ("brightness (thesis)", "prior: box only", "prior: shading fit", "prior: fit + refine (default)")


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
    """(label, vertices, faces, albedo) of the test faces, nose tip at the origin."""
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


def known_box(render: fr.RenderedFace) -> tuple[float, float, float, float]:
    """The face box the crop geometry expects, from the known nose-tip pixel (the render centre)."""
    h, w = render.true_depth.shape
    side = photo.FACE_BOX_MM / render.mm_per_pixel
    nx, ny = w / 2, h / 2
    return (nx - photo.NOSE_IN_BOX[0] * side, ny - photo.NOSE_IN_BOX[1] * side, side, side)


def run(quick: bool = False) -> dict:
    rows = []
    for label, v, f, albedo in benchmark_faces(quick):
        for light in (0.0, 30.0):
            render = fr.render_face(v, f, albedo, f"{label}_l{int(light)}", light_degrees=light)
            loaded = photo.load_photo(str(render.path))
            try:
                box, detected = photo.largest_face(loaded.grey8()) / loaded.scale, True
            except photo.NoFaceFound:
                box, detected = known_box(render), False
            row = {"face": label, "light": light, "detected": detected, "metrics": {}}
            for name, params in VARIANTS.items():
                cloud = photo.photo_to_points(loaded, face_box=box, **params)
                row["metrics"][name] = accuracy(cloud.depth, truth_on_crop(cloud, render.true_depth))
            for name in KNOWN_BOX:
                cloud = photo.photo_to_points(loaded, face_box=known_box(render), **VARIANTS[name])
                row["metrics"][name + ", known box"] = accuracy(cloud.depth, truth_on_crop(cloud, render.true_depth))
            rows.append(row)
            print(f"  {label:22s} light {light:4.0f}  {'detected' if detected else 'known box'}  r(thesis) "
                  f"{row['metrics']['brightness (thesis)'][0]:.3f}  r(default) "
                  f"{row['metrics']['prior: fit + refine (default)'][0]:.3f}", flush=True)
    return {"rows": rows}


def table(result: dict) -> str:
    rows = result["rows"]
    groups = {"all": rows}
    for prefix in ("procedural", "ict", "surrey"):
        sel = [r for r in rows if r["face"].startswith(prefix)]
        if sel:
            groups[prefix] = sel
    independent = [r for r in rows if not r["face"].startswith("procedural")]
    if independent:
        groups["ict+surrey"] = independent
    lines = [f"{len(rows)} renders, {sum(r['detected'] for r in rows)} faces found by the detector "
             f"(the others use the known box)", ""]
    header = f"{'variant':45s}" + "".join(f"{g + ' r':>16s}" for g in groups) + f"{'RMSE mm (all)':>16s}"
    lines += [header, "-" * len(header)]
    for name in list(VARIANTS) + [k + ", known box" for k in KNOWN_BOX]:
        cells = []
        for sel in groups.values():
            r = np.array([x["metrics"][name][0] for x in sel])
            cells.append(f"{np.median(r):6.3f} [{r.min():5.2f}]")
        rmse = np.median([x["metrics"][name][1] for x in rows])
        lines.append(f"{name:45s}" + "".join(f"{c:>16s}" for c in cells) + f"{rmse:16.2f}")
    lines.append("")
    lines.append("cells: median r [lowest r]; RMSE: median over all renders")
    for light in (0.0, 30.0):
        sel = [x for x in rows if x["light"] == light]
        r_t = np.median([x["metrics"]["brightness (thesis)"][0] for x in sel])
        r_d = np.median([x["metrics"]["prior: fit + refine (default)"][0] for x in sel])
        lines.append(f"light {light:3.0f} deg: median r thesis {r_t:.3f}, default {r_d:.3f}")
    return "\n".join(lines)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="fewer faces (2 of each kind)")
    parser.add_argument("--json", type=Path, default=None, help="write all numbers here")
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    result = run(args.quick)
    print()
    print(table(result))
    print(f"\n{time.perf_counter() - t0:.0f} s (renders are cached in {fr.OUT})")
    if args.json:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
