"""Align face scans to the canonical frame (and crop them), headless.

    python scripts/align.py INPUT [INPUT ...] --out DIR --json OUT.json [--crop] [--decimate N]
        [--ellipse X1 Y1 A B] [--tilt DEG] [--no-segment] [--max-residual MM]

Mesh files: .ply/.obj/.stl (read through Blender's importers, file coordinates kept; millimetres);
point clouds (.xyz/.txt/.pts/.asc, vertex-only .ply) whose points lie on a range scanner's grid are
triangulated as range images first (``core.geometry.range_image``; the JSON's ``input_kind`` says which).
Per input, written to ``--out``: ``<name>_aligned.ply`` (the whole scan in the canonical frame:
origin at the nose tip, +x the subject's left, +y toward the forehead, +z out of the face) or, with
``--crop``, ``<name>_face.ply`` (the paper's elliptical-cylinder crop, default X1=0 Y1=20 A=60 B=80
mm), optionally simplified to about N vertices (vertex clustering, ``core.geometry.simplify``: every output
vertex is an input vertex).

The JSON holds, per input and in THE INPUT FILE'S COORDINATES: the nose tip, nose base, symmetry
plane (point, unit normal = the canonical +x), the 4x4 transform input -> canonical (column
vectors: ``c = M @ [x, y, z, 1]``), the symmetry residual and overlap, whether the residual is high
enough to deserve a look, and the timing. An input that is not a face is listed with its reason;
the script then exits 2 after writing the JSON. Two inputs with the same name without extension
(``a/p0.ply`` and ``b/p0.ply``) are refused before any work, as are an output that could not be
written, an unreadable file and a mesh whose size is not that of a face in millimetres.
"""

import sys, os; sys.path.insert(0, os.path.dirname(os.path.abspath(__file__))); import _bootstrap  # noqa

import time
from pathlib import Path

import _cli

from facerecon.core.face.align import MAX_RESIDUAL_MM, align_face
from facerecon.core.face.crop import DEFAULT_ELLIPSE, crop_face
from facerecon.core.face.frame import DEFAULT_TILT_DEG
from facerecon.core.geometry.simplify import simplify


def parse_args(argv):
    p = _cli.ArgumentParser(description="Align face scans to the canonical frame (and crop them).")
    p.add_argument("inputs", nargs="+", metavar="INPUT", help="face scan mesh file(s) (.ply/.obj/.stl)")
    p.add_argument("--out", required=True, help="folder for the aligned / cropped meshes")
    p.add_argument("--json", required=True, help="write landmarks, plane, transform and timing here")
    p.add_argument("--crop", action="store_true", help="keep only the face inside the crop cylinder")
    p.add_argument("--decimate", type=int, metavar="N", help="simplify the output to about N vertices")
    p.add_argument("--ellipse", type=_cli.finite_float, nargs=4, metavar=("X1", "Y1", "A", "B"),
                   default=[DEFAULT_ELLIPSE[k] for k in ("x1", "y1", "a", "b")],
                   help="crop cylinder (x-X1)^2/A^2 + (y-Y1)^2/B^2 <= 1, mm (default %(default)s)")
    p.add_argument("--tilt", type=_cli.finite_float, default=DEFAULT_TILT_DEG, help="turn about x after alignment, degrees (default %(default)s)")
    p.add_argument("--no-segment", action="store_true", help="the inputs are faces only: skip the raw-scan segmentation")
    p.add_argument("--max-residual", type=_cli.finite_float, default=MAX_RESIDUAL_MM,
                   help=f"symmetry residual (mm) above which an input is not taken for a face (default {MAX_RESIDUAL_MM})")
    args = p.parse_args(argv)
    if args.decimate is not None and args.decimate < 4:
        p.error(f"--decimate must be at least 4 vertices, got {args.decimate}")
    x1, y1, a, b = args.ellipse
    if not (a > 0 and b > 0):
        p.error(f"--ellipse half-axes A and B must be > 0, got {a} and {b}")
    if not args.max_residual > 0:
        p.error(f"--max-residual must be > 0, got {args.max_residual}")
    return args


def align_one(vertices, faces, args) -> tuple[dict, object, object]:
    """Align (crop, simplify) one mesh: the JSON record, output vertices and faces."""
    t0 = time.perf_counter()
    a = align_face(vertices, faces, tilt_deg=args.tilt, segment=not args.no_segment, max_residual=args.max_residual)
    t1 = time.perf_counter()
    if args.crop:
        x1, y1, ea, eb = args.ellipse
        crop = crop_face(vertices, faces, a, x1=x1, y1=y1, a=ea, b=eb)
        out_v, out_f = crop.vertices, crop.faces
    else:
        out_v, out_f = a.to_canonical(vertices), faces
    t2 = time.perf_counter()
    if args.decimate is not None:
        s = simplify(out_v, out_f, args.decimate)
        out_v, out_f = s.vertices, s.faces
    t3 = time.perf_counter()
    record = {
        "nose_tip": a.nose_tip, "nose_base": a.nose_base,
        "symmetry_plane": {"point": a.plane_point, "normal": a.plane_normal},
        "matrix": a.matrix4, "tilt_deg": a.tilt_deg,
        "symmetry_residual_mm": a.symmetry_residual, "symmetry_overlap": a.symmetry_overlap,
        "high_residual": a.high_residual, "nose_prominence_mm": a.nose_prominence,
        "output_vertices": len(out_v), "output_faces": len(out_f),
        "seconds": {"align": t1 - t0, "crop": t2 - t1, "decimate": t3 - t2, "total": t3 - t0},
    }
    return record, out_v, out_f


def main(argv):
    args = parse_args(argv)
    import _meshdir
    from facerecon.facerecon_addon.mesh_io import save_mesh

    # everything that can fail does so before any work: outputs, names, files, units
    _cli.check_output_folder(args.out, "--out")
    _cli.check_output(args.json, "--json")
    _meshdir.distinct_stems(args.inputs)
    meshes = list(zip(map(Path, args.inputs), _meshdir.read_scans(args.inputs)))
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    results, refused = [], []
    suffix = "_face" if args.crop else "_aligned"
    for path, scan in meshes:
        v, f = scan.vertices, scan.faces
        entry = {"input": str(path), "input_kind": scan.kind, "vertices": len(v), "faces": len(f)}
        try:
            record, out_v, out_f = align_one(v, f, args)
        except ValueError as exc:
            entry["error"] = str(exc)
            refused.append(f"{path.name}: {exc}")
            print(f"{path.name}: {exc}", file=sys.stderr)
            results.append(entry)
            continue
        target = out / f"{path.stem}{suffix}.ply"
        save_mesh(target, out_v, out_f)
        entry.update(record, output=str(target))
        results.append(entry)
        warn = "  (high residual: check the scan)" if record["high_residual"] else ""
        print(f"{path.name}: symmetry residual {record['symmetry_residual_mm']:.2f} mm, "
              f"{record['output_vertices']} vertices, {record['seconds']['total']:.2f} s{warn}")
    _cli.write_json(args.json, {
        "crop": args.crop, "ellipse": dict(zip(("x1", "y1", "a", "b"), args.ellipse)) if args.crop else None,
        "decimate": args.decimate, "segment": not args.no_segment,
        "frame": "canonical = matrix @ input: origin nose tip, +x subject's left, +y forehead, +z out of the face",
        "results": results,
    })
    if refused:
        raise ValueError(f"{len(refused)} of {len(meshes)} inputs not aligned; {refused[0]}")
    return 0


if __name__ == "__main__":
    _cli.run(main)
