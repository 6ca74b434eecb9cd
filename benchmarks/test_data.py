"""How big identity and expression differences are in the test-data generators, and scanner speed.

    python benchmarks/test_data.py [--faces 20] [--runs 7]

Identity spread: RMS distance (mm) between corresponding vertices of pairs of random neutral faces,
nose tips at the origin. Expression size: RMS and maximum displacement (mm) of each expression class
at full strength from the same face's neutral. Rows for the procedural faces (``core.face.synthetic``) and,
when ``../shared/data`` is present, for the ICT (face region) and Surrey models. Then the time of
``range_scan`` on a 10k-vertex procedural face at 1 mm spacing and of a full ``raw_head_scan``.
"""

import sys, os; sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts")); import _bootstrap  # noqa

import argparse
import time

import numpy as np

from facerecon.core.face import synthetic
from facerecon.evaluation import scanner
from facerecon.evaluation.face_model import load_face_model

CLASSES = ("smile", "surprise", "sad")


def _rms(a, b):
    return float(np.sqrt(np.mean(np.sum((a - b) ** 2, axis=1))))


def _spread(faces):
    return [_rms(faces[i], faces[j]) for i in range(len(faces)) for j in range(i)]


def synthetic_rows(n, rng):
    idents = [synthetic.random_identity(rng) for _ in range(n)]
    neutral = [synthetic.synthetic_face(i, n_vertices=5000).vertices for i in idents]
    moved = {
        c: [synthetic.synthetic_face(i, synthetic.FaceExpression(**{c: 1.0}), 5000).vertices for i in idents]
        for c in CLASSES
    }
    return neutral, moved


def model_rows(model, n, rng):
    coeffs = [model.random_identity(rng) for _ in range(n)]
    neutral = [model.face(c, region="face")[0] for c in coeffs]
    moved = {c: [model.face(k, {c: 1.0}, region="face")[0] for k in coeffs] for c in CLASSES}
    return neutral, moved


def report(name, neutral, moved):
    spread = _spread(neutral)
    cells = [f"{name:<10}", f"{np.median(spread):6.2f} [{np.percentile(spread, 10):5.2f}-{np.percentile(spread, 90):5.2f}]"]
    for c in CLASSES:
        d = [np.linalg.norm(m - v, axis=1) for m, v in zip(moved[c], neutral)]
        cells.append(f"{np.median([np.sqrt(np.mean(x ** 2)) for x in d]):5.2f} / {np.median([x.max() for x in d]):5.1f}")
    print(" | ".join(cells))


def _median_ms(fn, runs):
    times = []
    for _ in range(runs):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return 1e3 * float(np.median(times)), out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--faces", type=int, default=20, help="random faces per generator")
    ap.add_argument("--runs", type=int, default=7, help="timing repetitions (median reported)")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    print("generator  | identity RMS median [p10-p90] mm | " + " | ".join(f"{c}: RMS / max mm" for c in CLASSES))
    report("synthetic", *synthetic_rows(args.faces, rng))
    for path in (
        _bootstrap.SHARED_DATA / "ict_face_model" / "ict_face_model.npz",
        _bootstrap.SHARED_DATA / "surrey_face_model" / "sfm_shape_3448.npz",
    ):
        if path.exists():
            model = load_face_model(path)
            report(model.name, *model_rows(model, args.faces, rng))
        else:
            print(f"(skipped: {path} not present)")

    face = synthetic.synthetic_face(n_vertices=10000)
    scan_rng = np.random.default_rng(1)
    ms, (sv, sf) = _median_ms(
        lambda: scanner.range_scan(face.vertices, face.faces, spacing=1.0, noise=0.1, rng=scan_rng), args.runs
    )
    print(f"\nrange_scan, {len(face.vertices)}-vertex face, 1 mm: {ms:.1f} ms median -> {len(sv)} vertices, {len(sf)} triangles")
    ms_gen, _ = _median_ms(lambda: synthetic.synthetic_face(n_vertices=10000), args.runs)
    print(f"synthetic_face(n_vertices=10000): {ms_gen:.1f} ms median")
    ms, raw = _median_ms(lambda: scanner.raw_head_scan(face.vertices, face.faces, scan_rng, spacing=1.0, holes=5), args.runs)
    counts = np.bincount(raw.labels, minlength=len(scanner.PART_NAMES))
    parts = ", ".join(f"{scanner.PART_NAMES[k]} {counts[k]}" for k in sorted(scanner.PART_NAMES))
    print(f"raw_head_scan, 1 mm, random pose, 5 holes: {ms:.1f} ms median -> {len(raw.vertices)} vertices ({parts})")


if __name__ == "__main__":
    main()
