"""The paper's Fig. 7 (ICP vs single-scale CPD vs CPD-MM against the number of points) and Fig. 8
(the four Laplacian weights) on faces of a shared statistical model.

    .venv/bin/python benchmarks/deformation_comparison.py [--model ict|surrey] [--sizes 500 1000 2000 3000]
        [--scans 2] [--bases 3 30] [--weights-size 1500] [--recognition K]
        [--json benchmarks/out/deformation_comparison.json]

Data: the reference is the model's mean face, the scans are random identities with an expression
(smile, surprise, sad; strength 0.6-1.0) under a small random pose. Both are re-meshed by the
virtual range scanner (``evaluation.scanner``, different pixel grids) at the spacing that gives the
requested point count inside the paper-000 crop ellipse, so vertex order carries no correspondence.
The true scan position of every reference vertex is known (same model topology: barycentric
transfer), so the distance error is measured against the truth and split into its parts along
the scan normal and along the surface; "surf" is the paper-style error to the scan surface (no
truth needed, normal part only). Repetition rate: share of chosen scan points chosen more than once.
``--recognition K``: rank-1 / CMC / ROC of K people from their fields (neutral gallery, expression probes).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import sys; sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts")); import _bootstrap  # noqa

import argparse
import json
import time
from pathlib import Path

import numpy as np

from facerecon.core.deformation import deformation, harmonics
from facerecon.core.face import crop
from facerecon.core.geometry import rigid
from facerecon.core.recognition import metrics
from facerecon.evaluation import scanner
from facerecon.evaluation.face_model import load_face_model

SHARED = _bootstrap.SHARED_DATA
MODELS = {"ict": SHARED / "ict_face_model" / "ict_face_model.npz",
          "surrey": SHARED / "surrey_face_model" / "sfm_shape_3448.npz"}
CROP_AREA = np.pi * 60.0 * 80.0  # mm^2, the default crop ellipse seen from the front
EXPRESSIONS = ("smile", "surprise", "sad")


def scanned(V, F, points, rng):
    """Range scan at the spacing that gives about ``points`` vertices in the crop, then the crop."""
    spacing = np.sqrt(CROP_AREA / points) * 0.99  # the face's slope adds about 2 % more samples
    offset = tuple(rng.uniform(0, spacing, 2))
    Vs, Fs = scanner.range_scan(V, F, spacing=spacing, offset=offset)
    c = crop.crop_face(Vs, Fs)
    return c.vertices, c.faces


def make_case(model, points, k, rng):
    """(reference V, F, model mesh), (scan V, F in the scan frame), truth (M, 3) in the scan frame."""
    mean_v, mean_f = model.face(region="face")
    Vr, Fr = scanned(mean_v, mean_f, points, rng)
    coeffs = model.random_identity(rng, n_modes=min(20, model.n_identity))
    expression = {EXPRESSIONS[k % 3]: float(rng.uniform(0.6, 1.0))}
    src_v, src_f = model.face(coeffs, expression, region="face")
    Vs, Fs = scanned(src_v, src_f, points, rng)
    R = rigid.random_rotation(rng, max_degrees=5.0)
    t = rng.uniform(-5, 5, 3)
    truth = rigid.apply(deformation.transfer_points(Vr, mean_v, mean_f, src_v), R, t)
    return (Vr, Fr), (rigid.apply(Vs, R, t), Fs), truth, expression


def evaluate(ref, scan, truth, **kwargs):
    t = time.perf_counter()
    res = deformation.recover_deformation(*ref, *scan, **kwargs)
    seconds = time.perf_counter() - t
    err = deformation.distance_error(res.reconstructed_scan, *scan, truth=truth)
    surf = deformation.distance_error(res.reconstructed_scan, *scan)
    return {"repetition_rate": res.repetition_rate, "error": err.mean, "normal": err.mean_normal,
            "tangential": err.mean_tangential, "surface": surf.mean, "iterations": res.iterations,
            "seconds": seconds}


def table(title, rows, keys):
    print(f"\n## {title}")
    cols = ("repetition_rate", "error", "normal", "tangential", "surface", "iterations", "seconds")
    print(f"{'':22s}" + "".join(f"{c[:10]:>11s}" for c in cols))
    for key in keys:
        vals = [r for r in rows if r["key"] == key]
        if vals:
            print(f"{key:22s}" + "".join(f"{np.mean([v[c] for v in vals]):11.3f}" for c in cols))


def identify(model, people, bases, rng, points=1500):
    """Rank-1, CMC and ROC from deformation fields: each person's neutral scan is the gallery,
    an expression scan the probe; the score is the RMS difference of the two fields on the mean
    face (``core.deformation.deformation.field_scores``, ``core.recognition.metrics``)."""
    mean_v, mean_f = model.face(region="face")
    ref = scanned(mean_v, mean_f, points, rng)
    scans = []
    for person in range(people):
        coeffs = model.random_identity(rng, n_modes=min(20, model.n_identity))
        for expression in (None, {EXPRESSIONS[person % 3]: float(rng.uniform(0.6, 1.0))}):
            V, F = scanned(*model.face(coeffs, expression, region="face"), points, rng)
            scans.append((rigid.apply(V, rigid.random_rotation(rng, 5.0), rng.uniform(-5, 5, 3)), F))
    labels = np.arange(people)
    out = {}
    print(f"\n## Recognition from deformation fields: {people} people, neutral gallery, expression probes, "
          f"reference {len(ref[0])} points")
    print(f"{'method':16s} {'rank-1':>7s} {'rank-3':>7s} {'EER':>7s} {'VR@FAR0.1':>10s}")
    for name, kw in (("icp", {"method": "icp"}), ("cpd", {"method": "cpd"}),
                     (f"cpd-mm S={bases}", {"method": "cpd-mm", "bases": bases})):
        fields = np.array([deformation.recover_deformation(*ref, *scans[i], **kw).deformation
                           for i in range(len(scans))])
        scores = deformation.field_scores(fields[1::2], fields[0::2])
        curve = metrics.roc(scores, metrics.same_identity_mask(labels, labels))
        cmc = metrics.cmc(scores, labels, labels)
        out[name] = {"cmc": cmc.tolist(), "eer": metrics.equal_error_rate(curve),
                     "vr_far_0.1": metrics.verification_rate_at_far(curve, 0.1)}
        print(f"{name:16s} {cmc[0]:7.3f} {cmc[min(2, len(cmc) - 1)]:7.3f} {out[name]['eer']:7.3f} "
              f"{out[name]['vr_far_0.1']:10.3f}", flush=True)
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--model", choices=tuple(MODELS), default="ict")
    ap.add_argument("--sizes", type=int, nargs="*", default=[500, 1000, 2000, 3000],
                    help="point counts for Fig. 7 (none: skip it)")
    ap.add_argument("--scans", type=int, default=2, help="scans per size (expressions cycle)")
    ap.add_argument("--bases", type=int, nargs="+", default=[3, 30], help="S for CPD-MM")
    ap.add_argument("--weights-size", type=int, default=1500, help="point count for Fig. 8 (0: skip it)")
    ap.add_argument("--recognition", type=int, default=0, metavar="K",
                    help="also identify K people: neutral gallery, expression probes, fields as features")
    ap.add_argument("--json", type=Path, default=Path(__file__).parent / "out" / "deformation_comparison.json")
    args = ap.parse_args()
    if not MODELS[args.model].exists():
        sys.exit(f"face model not found: {MODELS[args.model]}")
    model = load_face_model(MODELS[args.model])
    rng = np.random.default_rng(2012)
    methods = [("icp", {"method": "icp"}), ("cpd", {"method": "cpd"})] + [
        (f"cpd-mm S={s}", {"method": "cpd-mm", "bases": s}) for s in args.bases]
    fig7 = []
    for points in args.sizes:
        for k in range(args.scans):
            ref, scan, truth, expr = make_case(model, points, k, rng)
            deform = float(np.sqrt(np.mean(np.sum((rigid.apply(ref[0], np.eye(3), np.zeros(3)) - truth) ** 2, 1))))
            print(f"size {points}: reference {len(ref[0])}, scan {len(scan[0])} points, {expr}, "
                  f"true motion RMS {deform:.2f} mm", flush=True)
            for name, kw in methods:
                row = evaluate(ref, scan, truth, **kw)
                row.update(key=f"{points} {name}", size=points, method=name, ref_points=len(ref[0]),
                           scan_points=len(scan[0]))
                fig7.append(row)
                print(f"   {name:14s} rep {row['repetition_rate']:.3f}  err {row['error']:.3f} "
                      f"(normal {row['normal']:.3f}, along {row['tangential']:.3f})  surf {row['surface']:.3f}  "
                      f"{row['iterations']} it {row['seconds']:.1f} s", flush=True)
    if fig7:
        table("Fig. 7: mean over scans per size (errors in mm)", fig7,
              [f"{p} {m}" for p in args.sizes for m, _ in methods])
        table("Fig. 7: mean over all sizes", [dict(r, key=r["method"]) for r in fig7], [m for m, _ in methods])

    fig8 = []
    for k in range(args.scans if args.weights_size else 0):
        ref, scan, truth, _ = make_case(model, args.weights_size, k, rng)
        for s in args.bases:
            for weight in harmonics.WEIGHTS:
                row = evaluate(ref, scan, truth, method="cpd-mm", bases=s, weight=weight)
                row.update(key=f"S={s} {weight}", weight=weight, bases=s)
                fig8.append(row)
                print(f"   S={s} {weight:10s} rep {row['repetition_rate']:.3f}  err {row['error']:.3f}  "
                      f"surf {row['surface']:.3f}", flush=True)
    if fig8:
        table(f"Fig. 8: CPD-MM with the four weights, {args.weights_size} points, mean over {args.scans} scans",
              fig8, [f"S={s} {w}" for s in args.bases for w in harmonics.WEIGHTS])
    recognition = identify(model, args.recognition, args.bases[-1], rng) if args.recognition else {}
    args.json.parent.mkdir(parents=True, exist_ok=True)
    args.json.write_text(json.dumps({"fig7": fig7, "fig8": fig8, "recognition": recognition,
                                     "model": args.model}, indent=1))
    print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
