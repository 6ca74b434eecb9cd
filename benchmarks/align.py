"""Time to align and crop a 10k-vertex raw scan (goal: at most 1 s median), and optional render.

Data: procedural faces with random identities and expressions, a head around them (neck,
shoulders, hair cap, ears), a random pose (yaw +-45, pitch +-30, roll +-30 degrees), range-scanned
with 0.2 mm noise at the pixel pitch that gives about 10,000 vertices, two holes, 0.3 % spikes.
Each run is a new scan. Columns: ``align_face`` (segmentation, symmetry plane, landmarks, frame),
``crop_face``, simplification to 2,000 vertices (``core.geometry.simplify``), their sum, and, as the
baseline measured in the same process, aligning the already-cropped face with segmentation off
(the cost of the raw-scan handling is the ratio).

``--render PNG`` also renders one aligned raw scan from the front (canonical +z) with the crop in
colour and the rest grey, next to the cropped face alone (Blender's Workbench engine, bpy module).

    python benchmarks/align.py [--runs 9] [--render benchmarks/out/align_crop.png] [--json benchmarks/out/align.json]
"""

import sys, os; sys.path.insert(0, os.path.join(os.path.dirname(os.path.abspath(__file__)), "..", "scripts")); import _bootstrap  # noqa

import argparse
import time
from pathlib import Path

import numpy as np

import _cli
from facerecon.core.face.align import align_face
from facerecon.core.face.crop import crop_face
from facerecon.core.face.synthetic import FaceExpression, random_identity, synthetic_face
from facerecon.core.geometry import rigid
from facerecon.core.geometry.simplify import simplify
from facerecon.evaluation import scanner

OUT = Path(__file__).resolve().parent / "out"
TARGET_VERTICES = 10_000


def raw_scan(rng, target=TARGET_VERTICES):
    """A raw scan of about ``target`` vertices and its true nose tip."""
    kind = rng.choice(["neutral", "smile", "surprise", "sad"])
    expr = FaceExpression() if kind == "neutral" else FaceExpression(**{str(kind): float(rng.uniform(0.5, 1.0))})
    face = synthetic_face(random_identity(rng), expr, n_vertices=8000)
    pose = scanner.random_pose(rng)
    spacing = 2.6
    for _ in range(6):  # the scan's size depends on the pose: adjust the pixel pitch
        raw = scanner.raw_head_scan(face.vertices, face.faces, np.random.default_rng(0), pose=pose,
                                    spacing=spacing, noise=0.2, holes=2)
        ratio = len(raw.vertices) / target
        if abs(ratio - 1.0) < 0.05:
            break
        spacing *= np.sqrt(ratio)
    v, _ = scanner.add_spikes(raw.vertices, raw.faces, 0.003, rng=rng)
    return v, raw.faces, raw.nose_tip


def timed(fn, *args, **kwargs):
    t0 = time.perf_counter()
    out = fn(*args, **kwargs)
    return out, time.perf_counter() - t0


def render(path: Path, rng) -> None:
    """Front view of an aligned raw scan, crop coloured, beside the cropped face alone."""
    from _face_render import bpy_module

    bpy = bpy_module()
    v, f, _ = raw_scan(rng)
    a = align_face(v, f)
    crop = crop_face(v, f, a)
    canon = a.to_canonical(v)
    inside = np.zeros(len(v), bool)
    inside[crop.kept] = True
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene

    def add(name, verts, faces, colours, shift):
        mesh = bpy.data.meshes.new(name)
        mesh.vertices.add(len(verts))
        mesh.attributes["position"].data.foreach_set("vector", (verts + shift).astype(np.float32).ravel())
        mesh.loops.add(len(faces) * 3)
        mesh.loops.foreach_set("vertex_index", faces.astype(np.int32).ravel())
        mesh.polygons.add(len(faces))
        mesh.polygons.foreach_set("loop_start", np.arange(0, len(faces) * 3, 3, dtype=np.int32))
        mesh.update(calc_edges=True)
        col = mesh.color_attributes.new("colour", "FLOAT_COLOR", "POINT")
        col.data.foreach_set("color", colours.astype(np.float32).ravel())
        obj = bpy.data.objects.new(name, mesh)
        scene.collection.objects.link(obj)

    grey, skin = np.array([0.35, 0.35, 0.38, 1.0]), np.array([0.85, 0.62, 0.45, 1.0])
    add("scan", canon, f, np.where(inside[:, None], skin, grey), np.array([-110.0, 0.0, 0.0]))
    add("face", crop.vertices, crop.faces, np.tile(skin, (len(crop.vertices), 1)), np.array([110.0, 0.0, 0.0]))
    cam = bpy.data.cameras.new("cam")
    cam.type = "ORTHO"
    cam.ortho_scale = 500.0
    cam_obj = bpy.data.objects.new("cam", cam)
    cam_obj.location = (0.0, 0.0, 600.0)
    scene.collection.objects.link(cam_obj)
    scene.camera = cam_obj
    scene.render.engine = "BLENDER_WORKBENCH"
    scene.display.shading.light = "STUDIO"
    scene.display.shading.color_type = "VERTEX"
    scene.render.resolution_x, scene.render.resolution_y = 920, 560
    scene.render.filepath = str(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    bpy.ops.render.render(write_still=True)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--runs", type=int, default=9)
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--render", help="also write a PNG of an aligned raw scan and its crop")
    p.add_argument("--json", default=str(OUT / "align.json"))
    args = p.parse_args()
    rng = np.random.default_rng(args.seed)
    rows = []
    align_face(*raw_scan(rng)[:2])  # warm-up: imports, caches
    for _ in range(args.runs):
        v, f, tip = raw_scan(rng)
        a, t_align = timed(align_face, v, f)
        crop, t_crop = timed(crop_face, v, f, a)
        s, t_simplify = timed(simplify, crop.vertices, crop.faces, 2000)
        _, t_base = timed(align_face, crop.vertices, crop.faces, segment=False)
        rows.append((len(v), t_align, t_crop, t_simplify, t_base, float(np.linalg.norm(a.nose_tip - tip)), len(s.vertices)))
    r = np.array(rows)
    med = np.median(r, axis=0)
    total = r[:, 1] + r[:, 2] + r[:, 3]
    print(f"{args.runs} raw scans, median {med[0]:.0f} vertices (range {r[:, 0].min():.0f}-{r[:, 0].max():.0f})")
    print(f"{'stage':34} {'median s':>9}")
    print(f"{'align_face (raw scan)':34} {med[1]:9.3f}")
    print(f"{'crop_face':34} {med[2]:9.4f}")
    print(f"{'simplify to 2000 vertices':34} {med[3]:9.4f}  (-> {med[6]:.0f} vertices)")
    print(f"{'align + crop + simplify':34} {np.median(total):9.3f}  goal <= 1 s")
    print(f"{'baseline: cropped face, no segment':34} {med[4]:9.3f}  ratio raw/baseline {np.median(total / r[:, 4]):.2f}")
    print(f"nose tip error median {med[5]:.2f} mm, max {r[:, 5].max():.2f} mm")
    _cli.write_json(args.json, {"runs": args.runs, "vertices": r[:, 0], "align_s": r[:, 1], "crop_s": r[:, 2],
                                "simplify_s": r[:, 3], "total_s": total, "baseline_s": r[:, 4],
                                "median_total_s": float(np.median(total)), "tip_error_mm": r[:, 5]})
    if args.render:
        render(Path(args.render), rng)
        print(f"render: {args.render}")


if __name__ == "__main__":
    main()
