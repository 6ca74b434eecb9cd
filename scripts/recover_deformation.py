"""Recover the deformation from a reference face to each scan, headless.

    python scripts/recover_deformation.py --reference REF --scan SCAN [SCAN ...] --out DIR --json OUT.json
        [--bases S] [--weight symmetric|cotangent|uniform|distance] [--method cpd-mm|cpd|icp]
        [--beta B] [--lambda L] [--outliers W] [--max-iterations N] [--field surface|normal]

Mesh files: .ply/.obj/.stl (read through Blender's importers, file coordinates kept; millimetres
for the reference). Per scan, written to ``--out``:

- ``<scan>_deformation.ply``: the reference mesh with the point attributes ``fr_deformation``
  (vector ``_x/_y/_z``, mm) and ``fr_deformation_mm`` (its length);
- ``<scan>_deformation.npy``: the (M, 3) field, float64;
- ``<scan>_reconstructed.ply``: the reference plus the field, placed on the scan.

The JSON holds per scan the similarity (scale, rotation matrix and angle, translation; also
grouped under ``similarity``), ``counterpart_share`` (the share of reference vertices that have a
counterpart on the scan: the rest lie where the scan has no surface, and their field is only a
smooth continuation), the estimated outlier weight, the metrics (repetition rate, distance error to the scan surface along the normal), the field's RMS
and maximum, the EM iterations, the time and ``placed_gap`` (``core.deformation.deformation.check_plausible``:
how far the reference placed by the similarity alone lies from the scan, a share of its radius).
A scan over ``max_placed_gap`` (not the same kind of surface: a face onto a sphere or a plane) gets
no files, is listed with its reason, and the script exits 2 after writing the JSON. Two scans with
the same name without extension are refused before any work. The distance error here has no ground truth, so only
its part along the scan normal is observable (``core.deformation.deformation``).
"""

import sys, os; sys.path.insert(0, os.path.dirname(os.path.abspath(__file__))); import _bootstrap  # noqa

import time
from pathlib import Path

import numpy as np

import _cli

from facerecon.core.deformation import deformation
from facerecon.core.deformation.options import DEFAULTS, FIELDS, METHODS, WEIGHTS
from facerecon.core.geometry import rigid


def _outliers(text):
    return "auto" if text == "auto" else _cli.finite_float(text)


def parse_args(argv):
    p = _cli.ArgumentParser(description="Recover the nonrigid deformation from a reference face to scans.")
    p.add_argument("--reference", required=True, help="reference face mesh (.ply/.obj/.stl)")
    p.add_argument("--scan", required=True, nargs="+", help="scan mesh file(s)")
    p.add_argument("--out", required=True, help="folder for the per-scan PLY and .npy files")
    p.add_argument("--json", required=True, help="write the parameters, metrics and timing here")
    p.add_argument("--bases", type=int, default=DEFAULTS.bases,
                   help="low-frequency bases S of cpd-mm (default %(default)s)")
    p.add_argument("--weight", choices=WEIGHTS, default=DEFAULTS.weight, help="Laplacian weight (default %(default)s)")
    p.add_argument("--method", choices=METHODS, default=DEFAULTS.method)
    p.add_argument("--beta", type=_cli.finite_float, default=DEFAULTS.beta,
                   help="field kernel width, fraction of the reference size (default %(default)s)")
    p.add_argument("--lambda", dest="lam", type=_cli.finite_float, default=DEFAULTS.lam,
                   help="field regularisation (default %(default)s)")
    p.add_argument("--outliers", type=_outliers, default=DEFAULTS.w,
                   help="uniform outlier weight w in [0, 1), or 'auto' to estimate it (default %(default)s)")
    p.add_argument("--max-iterations", type=int, default=DEFAULTS.max_iterations)
    p.add_argument("--field", choices=FIELDS, default=DEFAULTS.field,
                   help="surface: the CPD field refined in 3-D on the scan surface; normal: along the "
                        "reference's normals only (default %(default)s)")
    args = p.parse_args(argv)
    if args.bases < 1:
        p.error(f"--bases must be >= 1, got {args.bases}")
    if args.max_iterations < 1:
        p.error(f"--max-iterations must be >= 1, got {args.max_iterations}")
    if args.outliers != "auto" and not 0 <= args.outliers < 1:
        p.error(f"--outliers must be in [0, 1) or 'auto', got {args.outliers}")
    if not (args.beta > 0 and args.lam > 0):
        p.error("--beta and --lambda must be > 0")
    return args


def main(argv):
    args = parse_args(argv)
    import _meshdir
    from facerecon.facerecon_addon.mesh_io import save_mesh

    # everything that can fail does so before any work: outputs, names, files, units
    _cli.check_output_folder(args.out, "--out")
    _cli.check_output(args.json, "--json")
    _meshdir.distinct_stems(args.scan, "scans")
    ref_v, ref_f = _meshdir.read_meshes([args.reference])[0]
    # the scans may be in other units: cpd-mm and cpd estimate the scale (ICP refuses a mismatch)
    scans = list(zip(map(Path, args.scan), _meshdir.read_meshes(args.scan, millimetres=False)))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results, refused = [], []
    for path, (scan_v, scan_f) in scans:
        t0 = time.perf_counter()
        try:
            res = deformation.recover_deformation(
                ref_v, ref_f, scan_v, scan_f, method=args.method, bases=args.bases, weight=args.weight,
                beta=args.beta, lam=args.lam, w=args.outliers, max_iterations=args.max_iterations,
                field=args.field)
        except ValueError as exc:
            raise ValueError(f"{path.name}: {exc}") from None
        seconds = time.perf_counter() - t0
        try:
            gap = deformation.check_plausible(res, ref_v, scan_v, scan_f)
        except ValueError as exc:  # a field that bends one shape into another: no files, listed, exit 2
            refused.append(f"{path.name}: {exc}")
            print(refused[-1], file=sys.stderr)
            results.append({"scan": str(path), "vertices": len(scan_v), "error": str(exc),
                            "placed_gap": deformation.placed_gap(res, ref_v, scan_v, scan_f)})
            continue
        err = deformation.distance_error(res.reconstructed_scan, scan_v, scan_f)
        stem = path.stem
        save_mesh(out / f"{stem}_deformation.ply", ref_v, ref_f,
                  {"fr_deformation": res.deformation, "fr_deformation_mm": res.magnitude})
        np.save(out / f"{stem}_deformation.npy", res.deformation)
        save_mesh(out / f"{stem}_reconstructed.ply", res.reconstructed_scan, ref_f)
        results.append({
            "scan": str(path), "vertices": len(scan_v),
            "scale": res.scale, "rotation": res.rotation, "rotation_deg": rigid.rotation_angle_deg(res.rotation),
            "translation": res.translation,
            "repetition_rate": res.repetition_rate,
            "distance_error_normal_mm": err.mean_normal,
            "deformation_rms_mm": float(np.sqrt(np.mean(res.magnitude**2))),
            "deformation_max_mm": float(res.magnitude.max()),
            "iterations": res.iterations, "converged": res.converged, "seconds": seconds,
            "placed_gap": gap,
            "similarity": {"scale": res.scale, "rotation": res.rotation,
                           "rotation_deg": rigid.rotation_angle_deg(res.rotation), "translation": res.translation},
            "counterpart_share": res.counterpart_share, "outlier_weight": res.outlier_weight,
            "files": {"ply": str(out / f"{stem}_deformation.ply"), "npy": str(out / f"{stem}_deformation.npy"),
                      "reconstructed": str(out / f"{stem}_reconstructed.ply")},
        })
        print(f"{path.name}: deformation RMS {results[-1]['deformation_rms_mm']:.2f} mm, scale {res.scale:.4f}, "
              f"rotation {results[-1]['rotation_deg']:.2f} deg, translation "
              f"({', '.join(f'{float(x):.2f}' for x in res.translation)}), counterparts "
              f"{100 * res.counterpart_share:.0f} %, repetition {res.repetition_rate:.3f}, "
              f"{res.iterations} iterations, {seconds:.1f} s")
    _cli.write_json(args.json, {
        "reference": args.reference, "reference_vertices": len(ref_v), "method": args.method,
        "bases": args.bases if args.method == "cpd-mm" else None, "weight": args.weight,
        "beta": args.beta, "lambda": args.lam, "outliers": args.outliers,
        "field": args.field if args.method != "icp" else None,
        "max_placed_gap": deformation.MAX_PLACED_GAP, "scans": results})
    if refused:
        raise ValueError(f"{len(refused)} of {len(scans)} scans refused; {refused[0]}")
    return 0


if __name__ == "__main__":
    _cli.run(main)
