"""The paper's Fig. 7 (ICP vs single-scale CPD vs CPD-MM against the number of points) and Fig. 8
(the four Laplacian weights) on faces of a shared statistical model, and partial range scans of a
deformed reference under a known similarity (``--partial``).

    .venv/bin/python benchmarks/deformation_comparison.py [--model ict|surrey] [--sizes 500 1000 2000 3000]
        [--scans 2] [--bases 3 30] [--weights-size 1500] [--recognition K]
        [--partial development|held-out|both] [--pairs 5]
        [--json benchmarks/out/deformation_comparison.json]

Partial pairs (``--partial``, both models, ``--pairs`` per model and split; the Fig. 7/8 parts are
skipped unless asked for with ``--sizes`` / ``--weights-size``): the reference is a clean neutral
model face (a random identity, the model's whole face region); the scan is that face deformed by
3-5 Gaussian bumps (width sigma 30-45 mm, 1.5-4 mm, random directions, centred on vertices the
scanner sees), range-scanned from the front at the pitch that gives 3,000-4,500 points (0.1-0.2 mm
noise along the view), then moved by a similarity (scale 0.9-1.1, up to 15 deg, up to 30 mm). The
error is the RMS over the reference vertices the scanner saw (within 1 mm of the scan) of the
recovered motion ``s R (y + v) + t`` against the true one. "zero field" is the true similarity
with no field, "sim-only" the method's own similarity with no field, "along surface" the part of
the true field along the reference surface after its best similarity is taken out (a field along
the normals cannot follow it; the 3-D surface fit recovers it where the surface is curved), "S=30 normal"
CPD-MM with the EM's field along the normals alone (``field="normal"``, no 3-D surface fit). Development seeds 0.. were
used to choose the method's parameters; held-out seeds 1000.. (other identities, bumps, poses)
were not looked at until the method was fixed.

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


SPLITS = {"development": 0, "held-out": 1000}


def bumps(V, centres, rng):
    """3-5 Gaussian bumps (sigma 30-45 mm, 1.5-4 mm, random unit directions) centred on ``centres``."""
    field = np.zeros_like(V)
    for _ in range(int(rng.integers(3, 6))):
        c = centres[rng.integers(len(centres))]
        width, amp = rng.uniform(30.0, 45.0), rng.uniform(1.5, 4.0)
        d = rng.normal(size=3)
        field += amp * d / np.linalg.norm(d) * np.exp(-np.sum((V - c) ** 2, 1) / (2 * width**2))[:, None]
    return field


def partial_pair(model, seed):
    """One partial-scan pair (module doc): reference (V, F), scan (V, F), truth (M, 3), seen (M,), pose."""
    from facerecon.core.geometry.surface import Surface

    rng = np.random.default_rng(seed)
    V, F = model.face(model.random_identity(rng, n_modes=min(20, model.n_identity)), region="face")
    front = scanner.range_scan(V, F, spacing=1.5)
    _, near, _ = Surface(*front).closest_points(V)
    D = V + bumps(V, V[near < 0.5], rng)
    target = rng.uniform(3000, 4500)
    spacing = 1.5 * np.sqrt(len(front[0]) / target)
    Vs, Fs = scanner.range_scan(D, F, spacing=spacing, offset=tuple(rng.uniform(0, spacing, 2)),
                                noise=rng.uniform(0.1, 0.2), rng=rng)
    seen = Surface(Vs, Fs).closest_points(D)[1] < 1.0
    s = rng.uniform(0.9, 1.1)
    R = rigid.random_rotation(rng, max_degrees=15.0)
    t = rng.normal(size=3)
    t *= rng.uniform(0, 30) / np.linalg.norm(t)
    return (V, F), (rigid.apply(Vs, R, t, s), Fs), rigid.apply(D, R, t, s), seen, (s, R, t)


def sliding_floor(ref, truth, seen, similarity):
    """RMS (scan units, over the seen vertices) of the true motion's part along the reference surface
    once its best similarity is taken out: what a field along the normals cannot follow."""
    from facerecon.core.geometry.mesh import vertex_normals
    from facerecon.core.registration import cpd

    s, R, t = similarity
    V, F = ref
    field = (truth - t) @ R / s - V
    _, _, _, rest = cpd.separate_similarity(V, field, 1.0, np.eye(3), np.zeros(3), weights=seen.astype(float))
    n = vertex_normals(V, F)
    along = rest - np.einsum("ij,ij->i", rest, n)[:, None] * n
    return float(s * np.sqrt(np.mean(np.sum(along[seen] ** 2, axis=1))))


def partial(split, pairs, bases):
    """The partial-scan table of one split on both models; rows as dicts."""
    methods = [("icp", {"method": "icp"}), ("cpd", {"method": "cpd"})] + [
        (f"cpd-mm S={b}", {"method": "cpd-mm", "bases": b}) for b in bases] + [
        (f"S={bases[-1]} normal", {"method": "cpd-mm", "bases": bases[-1], "field": "normal"})]
    rows = []
    for name in MODELS:
        if not MODELS[name].exists():
            print(f"face model not found, skipped: {MODELS[name]}")
            continue
        model = load_face_model(MODELS[name])
        for seed in range(SPLITS[split], SPLITS[split] + pairs):
            ref, scan, truth, seen, (s, R, t) = partial_pair(model, seed)

            def motion_error(moved):
                return float(np.sqrt(np.mean(np.sum((moved - truth)[seen] ** 2, axis=1))))

            zero = motion_error(rigid.apply(ref[0], R, t, s))
            floor = sliding_floor(ref, truth, seen, (s, R, t))
            print(f"{split} {name} seed {seed}: reference {len(ref[0])}, scan {len(scan[0])} points, seen "
                  f"{seen.mean():.2f}, true scale {s:.3f}; zero field {zero:.2f} mm, along the surface "
                  f"{floor:.2f} mm", flush=True)
            for label, kw in methods:
                t0 = time.perf_counter()
                res = deformation.recover_deformation(*ref, *scan, **kw)
                seconds = time.perf_counter() - t0
                row = {"split": split, "model": name, "seed": seed, "method": label,
                       "error": motion_error(res.reconstructed_scan),
                       "similarity_error": motion_error(rigid.apply(ref[0], res.rotation, res.translation, res.scale)),
                       "zero_field": zero, "along_surface": floor, "scale_error": res.scale / s - 1.0,
                       "rotation_error_deg": rigid.rotation_angle_deg(res.rotation, R),
                       "counterpart_share": res.counterpart_share, "seen_share": float(seen.mean()),
                       "iterations": res.iterations, "converged": res.converged, "seconds": seconds,
                       "ref_points": len(ref[0]), "scan_points": len(scan[0])}
                rows.append(row)
                print(f"   {label:14s} error {row['error']:.2f} mm (similarity alone {row['similarity_error']:.2f}), "
                      f"scale {row['scale_error']:+.4f}, rotation {row['rotation_error_deg']:.2f} deg, counterparts "
                      f"{row['counterpart_share']:.2f}, {row['iterations']} it, {seconds:.1f} s", flush=True)
    print(f"\n## Partial scans, {split} split: motion error (mm) over the seen reference vertices")
    print(f"{'method':16s} {'median':>7s} {'max':>7s} {'sim-only':>9s} {'|scale-1|':>10s} {'iter':>6s} "
          f"{'max it':>7s} {'median s':>9s} {'max s':>7s}")
    for key, label in (("zero_field", "zero field"), ("along_surface", "along surface")):
        ref_rows = [r[key] for r in rows if r["method"] == "icp"]
        if ref_rows:
            print(f"{label:16s} {np.median(ref_rows):7.2f} {np.max(ref_rows):7.2f}")
    for label, _ in methods:
        sel = [r for r in rows if r["method"] == label]
        if sel:
            print(f"{label:16s} {np.median([r['error'] for r in sel]):7.2f} {np.max([r['error'] for r in sel]):7.2f} "
                  f"{np.median([r['similarity_error'] for r in sel]):9.2f} "
                  f"{np.median([abs(r['scale_error']) for r in sel]):10.4f} "
                  f"{np.median([r['iterations'] for r in sel]):6.0f} {np.max([r['iterations'] for r in sel]):7d} "
                  f"{np.median([r['seconds'] for r in sel]):9.1f} {np.max([r['seconds'] for r in sel]):7.1f}")
    return rows


def similarity_stages(split, pairs):
    """The similarity stage's choices on the partial pairs: error of the similarity alone against the
    true one (RMS over the seen vertices of ``s R y + t``), |scale - 1| and time per variant."""
    from facerecon.core.deformation import overlap, similarity
    from facerecon.core.geometry.surface import Surface
    from facerecon.core.registration import cpd
    from facerecon.core.registration.icp import partial_icp

    variants = ("cpd w=0.1", "cpd robust", "cpd robust + p2plane", "icp auto + p2plane")
    rows = []
    for name in MODELS:
        if not MODELS[name].exists():
            continue
        model = load_face_model(MODELS[name])
        for seed in range(SPLITS[split], SPLITS[split] + pairs):
            (V, F), (X, Fx), _, seen, (s, R, t) = partial_pair(model, seed)
            iy, ix = overlap.voxel_subsample(V, 1200), overlap.voxel_subsample(X, 1200)
            surface = Surface(X, Fx)
            for label in variants:
                t0 = time.perf_counter()
                if label.startswith("icp"):  # rigid partial ICP (no scale) as the start instead of CPD
                    # the kept pairs steer: the pair differs by a deformation (see icp.default_steer)
                    fit = partial_icp(V, surface, "auto", initial=(np.eye(3), X.mean(0) - V.mean(0)), steer="kept")
                    start = (1.0, fit.rotation, fit.translation)
                else:
                    opts = {} if label == "cpd w=0.1" else {"w": "auto", "mixing": "estimated"}
                    r = cpd.rigid_cpd(X[ix], V[iy], step_tolerance=5e-3, tolerance=1e-4, **opts)
                    start = (r.scale, r.rotation, r.translation)
                if label.endswith("p2plane"):
                    start = similarity.refine_similarity(V, surface, start)[:3]
                sec = time.perf_counter() - t0
                err = float(np.sqrt(np.mean(np.sum((rigid.apply(V, start[1], start[2], start[0])
                                                    - rigid.apply(V, R, t, s))[seen] ** 2, 1))))
                rows.append({"split": split, "model": name, "seed": seed, "variant": label, "error": err,
                             "scale_error": abs(start[0] / s - 1.0), "seconds": sec})
    print(f"\n## Similarity stage on the partial pairs ({split}): the similarity alone against the true one")
    print(f"{'variant':24s} {'median mm':>10s} {'max mm':>8s} {'|scale-1|':>10s} {'max':>8s} {'s':>6s}")
    for label in variants:
        sel = [r for r in rows if r["variant"] == label]
        if sel:
            print(f"{label:24s} {np.median([r['error'] for r in sel]):10.2f} {np.max([r['error'] for r in sel]):8.2f} "
                  f"{np.median([r['scale_error'] for r in sel]):10.4f} {np.max([r['scale_error'] for r in sel]):8.4f} "
                  f"{np.median([r['seconds'] for r in sel]):6.1f}")
    return rows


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
    ap.add_argument("--partial", choices=("development", "held-out", "both"),
                    help="partial range scans of a deformed reference on both models (module doc); "
                         "runs only these unless --sizes / --weights-size are given too")
    ap.add_argument("--pairs", type=int, default=5, help="partial pairs per model and split")
    ap.add_argument("--similarity-stages", action="store_true",
                    help="with --partial: also compare the similarity stage's variants (CPD with fixed w, "
                         "robust CPD, + point-to-plane refinement, partial ICP start)")
    ap.add_argument("--json", type=Path, default=Path(__file__).parent / "out" / "deformation_comparison.json")
    args = ap.parse_args()
    if args.partial:
        given = set(a.split("=")[0] for a in sys.argv[1:])
        if "--sizes" not in given:
            args.sizes = []
        if "--weights-size" not in given:
            args.weights_size = 0
    partial_rows = []
    for split in (("development", "held-out") if args.partial == "both" else (args.partial,) if args.partial else ()):
        partial_rows += partial(split, args.pairs, args.bases)
        if args.similarity_stages:
            partial_rows += similarity_stages(split, args.pairs)
    if not (args.sizes or args.weights_size or args.recognition):
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps({"partial": partial_rows}, indent=1))
        print(f"\nwrote {args.json}")
        return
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
                                     "model": args.model, "partial": partial_rows}, indent=1))
    print(f"\nwrote {args.json}")


if __name__ == "__main__":
    main()
