"""Broken files and arguments through the scripts: exit code, first stderr line, files left.

    python benchmarks/bad_input.py [--keep DIR] [--only WORD] [--scripts DIR]

Every case of issue 14 (wrong results with exit 0, lost files, tracebacks and wrong messages) is
built in a temporary folder from a procedural face (``core.synthetic``; no shared data needed) and
run as a user would run it, one subprocess per case. Prints a Markdown table: the case, the
command, the exit code, the first line on stderr and the files the run left in its output folder.
``--scripts`` runs another checkout's scripts on the same inputs (the table before a change).
"""

import sys, os; sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts")); import _bootstrap  # noqa

import argparse
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
SCRIPTS = ROOT / "scripts"


def _ascii_ply(path, v, f):
    head = (f"ply\nformat ascii 1.0\nelement vertex {len(v)}\nproperty float x\nproperty float y\nproperty float z\n"
            f"element face {len(f)}\nproperty list uchar int vertex_indices\nend_header\n")
    body = "".join(f"{x!r} {y!r} {z!r}\n" for x, y, z in v) + "".join(f"3 {a} {b} {c}\n" for a, b, c in f)
    path.write_text(head + body)


def _patch_float32(path, offset, values):
    blob = bytearray(path.read_bytes())
    blob[offset:offset + 4 * len(values)] = np.asarray(values, "<f4").tobytes()
    path.write_bytes(bytes(blob))


def _ply_data_start(path) -> int:
    blob = path.read_bytes()
    return blob.index(b"end_header\n") + len(b"end_header\n")


def build_inputs(work: Path) -> dict:
    """Every input file of the table, written into ``work``; returns named paths."""
    import cv2

    from facerecon.core.face.synthetic import FaceExpression, plane_mesh, random_identity, sphere_mesh, synthetic_face
    from facerecon.evaluation import face_model
    from facerecon.facerecon_addon.mesh_io import save_mesh

    p = {}
    face = synthetic_face(n_vertices=3000)
    v, f = face.vertices, face.faces
    for ext in (".ply", ".obj", ".stl"):
        save_mesh(work / f"good{ext}", v, f)
    (work / "a").mkdir(exist_ok=True)
    (work / "b").mkdir(exist_ok=True)
    save_mesh(work / "a" / "p0.ply", v, f)
    save_mesh(work / "b" / "p0.ply", v, f)
    # non-finite coordinates in the file
    _ascii_ply(work / "nan_ascii.ply", np.where(np.arange(len(v))[:, None] == 7, np.nan, v), f)
    shutil.copy(work / "good.ply", work / "nan_binary.ply")
    _patch_float32(work / "nan_binary.ply", _ply_data_start(work / "nan_binary.ply"), [np.nan, np.inf, np.nan])
    text = (work / "good.obj").read_text().replace("\nv ", "\nv inf ", 1).replace("\nv inf ", "\nv inf 0 0 #", 1)
    (work / "inf.obj").write_text(text)
    shutil.copy(work / "good.stl", work / "nan.stl")
    _patch_float32(work / "nan.stl", 84 + 12, [np.nan])
    # binary PLY faces out of range: the first face's second index
    for name, index in (("face_past_end.ply", len(v) + 5), ("face_negative.ply", -3)):
        blob = (work / "good.ply").read_bytes().replace(b"uchar uint vertex_indices", b"uchar int vertex_indices")
        (work / name).write_bytes(blob)  # signed indices, so a negative one can be written
        blob = bytearray(blob)
        at = _ply_data_start(work / name) + 12 * len(v) + 1 + 4
        blob[at:at + 4] = np.int32(index).tobytes()
        (work / name).write_bytes(bytes(blob))
    # units
    save_mesh(work / "metres.ply", v / 1000.0, f)
    save_mesh(work / "micrometres.ply", v * 1000.0, f)
    # recognition: a gallery of two faces, probes that are not faces
    for k, seed in enumerate((1, 2)):
        g = synthetic_face(random_identity(np.random.default_rng(seed)), n_vertices=2000)
        (work / "gallery").mkdir(exist_ok=True)
        save_mesh(work / "gallery" / f"g{k}.ply", g.vertices, g.faces)
    (work / "probe_sphere").mkdir(exist_ok=True)
    save_mesh(work / "probe_sphere" / "sphere.ply", *sphere_mesh(center=(0, 0, -80)))
    (work / "probe_plane").mkdir(exist_ok=True)
    save_mesh(work / "probe_plane" / "plane.ply", *plane_mesh(z=-20))
    (work / "probe_face").mkdir(exist_ok=True)
    smile = synthetic_face(random_identity(np.random.default_rng(1)), FaceExpression(smile=0.7), n_vertices=2000)
    save_mesh(work / "probe_face" / "smile.ply", smile.vertices, smile.faces)
    # deformation: a small reference onto a sphere and a plane
    ref = synthetic_face(n_vertices=800)
    save_mesh(work / "ref.ply", ref.vertices, ref.faces)
    save_mesh(work / "sphere.ply", *sphere_mesh(n=18, center=(0, 0, -80)))
    save_mesh(work / "plane.ply", *plane_mesh(n=24, z=-20))
    # face models: ICT-like files (the blendshapes its expression classes need), one flaw each
    names = sorted({s for weights in face_model._ICT_CLASSES.values() for s in weights})
    model = dict(mean=v, identity_deltas=np.zeros((1, len(v), 3)), expression_names=np.array(names),
                 expression_deltas=np.zeros((len(names), len(v), 3)), triangles=f)
    np.savez(work / "neg_triangles.npz", **{**model, "triangles": np.where(np.arange(len(f))[:, None] == 0, -1, f)})
    np.savez(work / "nan_mean.npz", **{**model, "mean": np.where(np.arange(len(v))[:, None] == 3, np.nan, v)})
    (work / "empty.npz").write_bytes(b"")
    np.savez(work / "no_names.npz", **{k: a for k, a in model.items() if k != "expression_names"})
    # a small expression-experiment folder: two people, neutral twice and smiling once
    (work / "expr").mkdir(exist_ok=True)
    for s, seed in (("s01", 11), ("s02", 12)):
        person = random_identity(np.random.default_rng(seed))
        for name, expression in (("neutral_1", None), ("neutral_2", None), ("smile_1", FaceExpression(smile=0.8))):
            scan = synthetic_face(person, expression, n_vertices=600)
            save_mesh(work / "expr" / f"{s}_{name}.ply", scan.vertices, scan.faces)
    # photos
    photo = sorted((ROOT.parent / "shared" / "data" / "real_photos").glob("*.jpg"))
    if photo:
        grey = cv2.imread(str(photo[0]), cv2.IMREAD_GRAYSCALE)
        cv2.imwrite(str(work / "grey.jpg"), grey)
        ok, png = cv2.imencode(".png", cv2.imread(str(photo[0])))
        (work / "truncated.png").write_bytes(png.tobytes()[: len(png) // 2])
    (work / "a_file.txt").write_text("not a folder\n")
    return p


def cases(w: Path):
    """(case, script, arguments, output folder) of every row."""
    out = str(w / "out")
    js = ["--json", str(w / "out" / "r.json")]
    unwritable = str(w / "a_file.txt" / "r.json")
    align = lambda *inputs: ["align.py", *map(str, inputs), "--out", out, *js]  # noqa: E731
    rows = [
        ("PLY ascii with a NaN coordinate", align(w / "nan_ascii.ply")),
        ("PLY binary with NaN and inf", align(w / "nan_binary.ply")),
        ("OBJ with an inf coordinate", align(w / "inf.obj")),
        ("STL with a NaN coordinate", align(w / "nan.stl")),
        ("binary PLY, face index past the end", align(w / "face_past_end.ply")),
        ("binary PLY, negative face index", align(w / "face_negative.ply")),
        ("identify --prepare none, sphere probe", ["identify.py", "--gallery", str(w / "gallery"), "--probes",
                                                   str(w / "probe_sphere"), "--prepare", "none", *js]),
        ("identify --prepare none, plane probe", ["identify.py", "--gallery", str(w / "gallery"), "--probes",
                                                  str(w / "probe_plane"), "--prepare", "none", *js]),
        ("identify --prepare none, face probe (control)", ["identify.py", "--gallery", str(w / "gallery"),
                                                           "--probes", str(w / "probe_face"), *js]),
        ("recover_deformation, face onto a sphere", ["recover_deformation.py", "--reference", str(w / "ref.ply"),
                                                     "--scan", str(w / "sphere.ply"), "--out", out,
                                                     "--max-iterations", "60", *js]),
        ("recover_deformation, face onto a plane", ["recover_deformation.py", "--reference", str(w / "ref.ply"),
                                                    "--scan", str(w / "plane.ply"), "--out", out,
                                                    "--max-iterations", "60", *js]),
        ("model .npz, negative triangle index", ["expression_experiment.py", "--model", str(w / "neg_triangles.npz"), *js]),
        ("model .npz, NaN in the mean", ["expression_experiment.py", "--model", str(w / "nan_mean.npz"), *js]),
        ("model .npz, empty file", ["expression_experiment.py", "--model", str(w / "empty.npz"), *js]),
        ("model .npz without expression_names", ["expression_experiment.py", "--model", str(w / "no_names.npz"), *js]),
        ("align, a/p0.ply and b/p0.ply", align(w / "a" / "p0.ply", w / "b" / "p0.ply")),
        ("align, good.ply and good.obj", align(w / "good.ply", w / "good.obj")),
        ("recover_deformation, good.ply and good.obj", ["recover_deformation.py", "--reference", str(w / "ref.ply"),
                                                        "--scan", str(w / "good.ply"), str(w / "good.obj"),
                                                        "--out", out, *js]),
        ("align, unwritable --json", ["align.py", str(w / "good.ply"), "--out", out, "--json", unwritable]),
        ("identify, unwritable --csv", ["identify.py", "--gallery", str(w / "gallery"), "--probes",
                                        str(w / "probe_face"), *js, "--csv", unwritable]),
        ("expression_experiment, unwritable --npz", ["expression_experiment.py", "--data", str(w / "expr"),
                                                     *js, "--npz", str(w / "a_file.txt" / "s.npz")]),
        ("expression_experiment, --npz without .npz", ["expression_experiment.py", "--data", str(w / "expr"),
                                                       *js, "--npz", str(w / "out" / "scores.dat")]),
        ("expression_experiment, --plot out.xyz", ["expression_experiment.py", "--data", str(w / "expr"),
                                                   *js, "--plot", str(w / "out" / "fig.xyz")]),
        ("photo_to_points, unwritable --depth-map", ["photo_to_points.py", str(w / "grey.jpg"), "--out",
                                                     str(w / "out" / "p.ply"), "--depth-map",
                                                     str(w / "a_file.txt" / "d.npy")]),
        ("recover_deformation --beta nan", ["recover_deformation.py", "--reference", str(w / "ref.ply"), "--scan",
                                            str(w / "good.ply"), "--out", out, *js, "--beta", "nan"]),
        ("recover_deformation --lambda nan", ["recover_deformation.py", "--reference", str(w / "ref.ply"), "--scan",
                                              str(w / "good.ply"), "--out", out, *js, "--lambda", "nan"]),
        ("align, face in metres", align(w / "metres.ply")),
        ("align, face in 1/1000 mm", align(w / "micrometres.ply")),
    ]
    for mode in ("prior", "brightness", "smoothed"):
        rows.append((f"greyscale JPEG, --mode {mode}", ["photo_to_points.py", str(w / "grey.jpg"), "--out",
                                                        str(w / "out" / f"grey_{mode}.ply"), "--mode", mode]))
    rows.append(("truncated PNG", ["photo_to_points.py", str(w / "truncated.png"), "--out", str(w / "out" / "t.ply")]))
    return rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--keep", help="build the inputs in this folder and keep it")
    parser.add_argument("--only", help="run only the cases whose name contains this")
    parser.add_argument("--scripts", default=str(SCRIPTS), help="the scripts folder to run (default: this checkout's)")
    parser.add_argument("--timeout", type=float, default=600.0,
                        help="seconds before a run is stopped and reported as still working (default 600)")
    args = parser.parse_args()
    work = Path(args.keep) if args.keep else Path(tempfile.mkdtemp(prefix="facerecon-bad-input-"))
    work.mkdir(parents=True, exist_ok=True)
    build_inputs(work)
    print("| case | command | exit | first stderr line (and the last, when a failing run wrote more) | files left in the output folder |")
    print("|---|---|---|---|---|")
    for name, argv in cases(work):
        if args.only and args.only not in name:
            continue
        shutil.rmtree(work / "out", ignore_errors=True)
        t0 = time.perf_counter()
        try:
            run = subprocess.run([sys.executable, str(Path(args.scripts) / argv[0]), *argv[1:]], capture_output=True,
                                 text=True, timeout=args.timeout)
        except subprocess.TimeoutExpired as stopped:
            err = stopped.stderr.decode() if isinstance(stopped.stderr, bytes) else (stopped.stderr or "")
            run = subprocess.CompletedProcess(argv, f"still working after {args.timeout:g} s, stopped", "", err)
        seconds = time.perf_counter() - t0
        lines = [line for line in run.stderr.splitlines() if line.strip()]
        first = lines[0] if lines else ""
        if len(lines) > 1 and run.returncode:  # progress lines first: the reason is the last line
            first += f" ... last: {lines[-1]}"
        left = sorted(p.name for p in (work / "out").iterdir()) if (work / "out").is_dir() else []
        shown = " ".join(a.replace(str(work) + "/", "") for a in argv)
        print(f"| {name} | `{shown}` | {run.returncode} | {first[:400].replace('|', '/')} | "
              f"{', '.join(left) or '-'} ({seconds:.0f} s) |", flush=True)
    if not args.keep:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
