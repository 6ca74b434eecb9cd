"""make demo: procedural faces through the whole FaceRecon pipeline, saved and rendered headless.

    python demo/make_demo.py          # (= make demo) writes demo/out/demo.blend and demo/out/demo.png

Runs on the bpy module with a throw-away Blender user folder: the extension is enabled from
this source tree as a development repository, so the demo uses the operators a user has.

The pipeline is the list ``STEPS``: each step is one function ``step(demo) -> list[str]``
that adds objects or attributes to ``demo.scene`` and returns its summary lines. Add a
feature's step by writing one such function and appending it to ``STEPS``. Framing, lighting,
saving and rendering come after the last step and adapt to whatever the steps created.
"""

from __future__ import annotations

import math
import os
import sys
import tempfile
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
OUT = HERE / "out"

os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="facerecon-demo-")  # before bpy
import bpy  # noqa: E402  (first: it makes Blender's own modules importable)
import addon_utils  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(ROOT / "scripts"))
import _bootstrap  # noqa: E402,F401  (the repository as package ``facerecon``)
from facerecon.core.face import synthetic  # noqa: E402
from facerecon.core.geometry import colormap, rigid  # noqa: E402
from facerecon.core.geometry.surface import Surface  # noqa: E402
from facerecon.facerecon_addon import bridge, shading  # noqa: E402

RENDER_SIZE = (960, 540)
RENDER_SAMPLES = 24
SPACING = 175.0  # mm between neighbouring faces
UPRIGHT = (math.pi / 2, 0.0, 0.0)  # face frame (+y up, +z out) -> Blender front view (+z up, facing -y)


@dataclass
class Demo:
    """What the steps share: the scene, named objects, and the summary so far."""

    scene: object
    objects: dict = field(default_factory=dict)  # key -> object name (names survive undo, references may not)
    summary: list = field(default_factory=list)
    captions: dict = field(default_factory=dict)  # object key -> text shown under it in the render

    def obj(self, key):
        return bpy.data.objects[self.objects[key]]

    def local_mesh(self, key):
        """The object's evaluated mesh in its own (canonical face) frame."""
        obj = self.obj(key)
        v, f = bridge.read_mesh(obj)
        r, t = rigid.from_matrix4(bridge.world_matrix(obj))
        return rigid.apply(v, *rigid.invert(r, t)), f


PEOPLE = {"A": 11, "B": 23}  # person -> seed of its random identity
EXPRESSIONS = {"neutral": synthetic.FaceExpression(), "smile": synthetic.FaceExpression(smile=1.0)}


def step_faces(demo: Demo) -> list[str]:
    """Two people, neutral and smiling, side by side, through Add > Mesh > Synthetic Face."""
    x = -SPACING * (len(PEOPLE) * len(EXPRESSIONS) - 1) / 2
    for person, seed in PEOPLE.items():
        identity = synthetic.random_identity(np.random.default_rng(seed))
        for label, expression in EXPRESSIONS.items():
            params = {**asdict(identity), **asdict(expression)}
            bpy.ops.facerecon.face_add(n_vertices=6000, align="WORLD", location=(x, 0.0, 0.0),
                                       rotation=UPRIGHT, **params)
            obj = bpy.context.active_object
            obj.name = f"Person {person} {label}"
            demo.objects[(person, label)] = obj.name
            demo.captions[(person, label)] = f"person {person}, {label}"
            x += SPACING
    n = len(demo.obj(("A", "neutral")).data.vertices)
    return [f"faces: {len(demo.objects)} ({len(PEOPLE)} people x {', '.join(EXPRESSIONS)}), {n} vertices each"]


def step_expression_distance(demo: Demo) -> list[str]:
    """Signed distance between each person's neutral and smiling surfaces, shown blue-white-red.

    On both faces, red means the smiling surface lies outside the neutral one there, blue inside.
    """
    signed = {}
    for person in PEOPLE:
        vn, fn = demo.local_mesh((person, "neutral"))
        vs, fs = demo.local_mesh((person, "smile"))
        signed[(person, "smile")] = Surface(vn, fn).signed_distances(vs)
        signed[(person, "neutral")] = -Surface(vs, fs).signed_distances(vn)
    limit = max(float(np.abs(d).max()) for d in signed.values())
    lines = []
    for key, d in signed.items():
        obj = demo.obj(key)
        bridge.write_attribute(obj, "fr_expression_distance", d)
        bridge.write_color_attribute(obj, "fr_expression_color", colormap.diverging(d, limit=limit))
        shading.show_attribute(obj, "fr_expression_color")
        if key[1] == "smile":
            lines.append(f"expression distance, person {key[0]}: {d.min():+.1f} .. {d.max():+.1f} mm, "
                         f"RMS {np.sqrt(np.mean(d ** 2)):.1f} mm")
    lines.append(f"colour: blue -{limit:.1f} mm - white 0 - red +{limit:.1f} mm")
    return lines


def step_match(demo: Demo) -> list[str]:
    """Person A's smile matched onto their neutral face with Match Faces (partial ICP, p-rate 0.8).

    A copy of the smiling face starts 3-4 degrees and about 7 mm off the neutral face, is moved
    onto it, then shown below it: grey where partial ICP kept the pair, red where it discarded
    it (the paper's Fig. 1b), which is where the smile deformed the face.
    """
    neutral, smile = demo.obj(("A", "neutral")), demo.obj(("A", "smile"))
    probe = bpy.data.objects.new("Person A smile matched", smile.data.copy())
    bridge.facerecon_collection(demo.scene).objects.link(probe)
    start = rigid.to_matrix4(rigid.euler_xyz(3.0, -4.0, 2.0), [4.0, -3.0, 5.0])
    bridge.set_world_matrix(probe, bridge.world_matrix(neutral) @ start)
    for o in demo.scene.objects:
        o.select_set(o in (probe, neutral))
    bpy.context.view_layer.objects.active = neutral
    settings = demo.scene.facerecon_match
    settings.overlap, settings.p_rate, settings.apply_transform = "FIXED", 0.8, True
    bpy.ops.facerecon.match_faces()
    landed = np.linalg.inv(bridge.world_matrix(neutral)) @ bridge.world_matrix(probe)
    below = bridge.world_matrix(probe)
    below[2, 3] -= 1.3 * SPACING
    bridge.set_world_matrix(probe, below)
    shading.show_attribute(probe, "fr_kept_color")
    demo.objects[("A", "matched")] = probe.name
    demo.captions[("A", "matched")] = "Match Faces: kept / discarded"
    return [
        f"match: person A smile onto neutral, p-rate 0.8: E = {settings.last_e:.2f} mm, "
        f"{settings.last_iterations} iterations; lands {rigid.rotation_angle_deg(landed[:3, :3]):.2f} deg / "
        f"{np.linalg.norm(landed[:3, 3]):.2f} mm from the neutral pose (started 5.5 deg / 7.1 mm off)",
        "match colours (below person A): grey = pair kept, red = discarded",
    ]


def step_photo(demo: Demo) -> list[str]:
    """A real photo (scikit-image's astronaut) through Photo to Point Cloud, right of the faces.

    Face prior fitted to the photo's shading, cell size 2 (a quarter of the face pixels, spread
    evenly by Linear Pixel Shuffling); upright like the faces and turned 35 degrees about the vertical.
    """
    try:
        from skimage import data
    except ImportError:
        return ["photo: skipped (scikit-image, which ships the test photo, is not installed)"]
    import cv2

    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / "astronaut.png"
    cv2.imwrite(str(path), data.astronaut()[:, :, ::-1])
    settings = demo.scene.facerecon_photo
    settings.mode, settings.cell_size, settings.depth_strength = "prior", 2, 60.0
    bpy.ops.facerecon.photo_to_points(filepath=str(path))
    obj = bpy.data.objects[settings.last_object]
    x = SPACING * (len(PEOPLE) * len(EXPRESSIONS) + 1) / 2
    obj.location = (x, settings.depth_strength, 0.0)
    obj.rotation_euler = (UPRIGHT[0], UPRIGHT[1], math.radians(-35.0))  # turned, so the relief shows
    bpy.context.view_layer.update()  # matrix_world, which the framing reads
    demo.objects[("photo",)] = obj.name
    demo.captions[("photo",)] = "Photo to Point Cloud"
    return [f"photo: astronaut -> {settings.last_points} coloured points (face prior, cell size 2), "
            f"crop {settings.last_crop}"]


def step_deformation(demo: Demo) -> list[str]:
    """Person B's smile as a deformation of their neutral face (Recover Deformation, CPD-MM, S = 30).

    The reference is person B's neutral face at 1,500 vertices, shown below it; the scan is the
    smiling face. The field's length is coloured on the reference (the paper's Fig. 6).
    """
    neutral, smile = demo.obj(("B", "neutral")), demo.obj(("B", "smile"))
    identity = synthetic.random_identity(np.random.default_rng(PEOPLE["B"]))  # as in step_faces
    face = synthetic.synthetic_face(identity, n_vertices=1500)
    reference = bridge.new_mesh_object("Person B deformation", face.vertices, face.faces,
                                       collection=bridge.facerecon_collection(demo.scene))
    below = bridge.world_matrix(neutral)
    below[2, 3] -= 1.3 * SPACING
    bridge.set_world_matrix(reference, below)
    bpy.context.view_layer.update()
    for o in demo.scene.objects:
        o.select_set(o in (reference, smile))
    bpy.context.view_layer.objects.active = reference
    settings = demo.scene.facerecon_deformation
    settings.method, settings.bases, settings.reconstruct = "cpd-mm", 30, False
    bpy.ops.facerecon.recover_deformation()
    shading.show_attribute(reference, "fr_deformation_color")
    demo.objects[("B", "deformation")] = reference.name
    demo.captions[("B", "deformation")] = "Recover Deformation"
    return [f"deformation: person B smile from the neutral face (CPD-MM, S = 30): RMS {settings.last_rms:.2f} mm, "
            f"max {settings.last_max:.2f} mm, {settings.last_iterations} EM iterations, {settings.last_seconds:.0f} s",
            "deformation colours (below person B neutral): viridis, |field| in mm"]


def step_align(demo: Demo) -> list[str]:
    """A raw head scan of person A through Align Face and Crop Face, left of the faces.

    The scan has a neck, shoulders, hair cap and ears, 0.2 mm noise and two holes, and is turned
    25 degrees (yaw), -15 (pitch), 10 (roll). Align Face puts it in the canonical frame (shown
    upright like the faces), with its nose empties, symmetry plane and central profile; Crop
    Face cuts the paper's cylinder and decimates it to 2,000 vertices, shown below the scan.
    """
    from facerecon.evaluation import scanner

    identity = synthetic.random_identity(np.random.default_rng(PEOPLE["A"]))
    face = synthetic.synthetic_face(identity, n_vertices=6000)
    pose = (rigid.euler_xyz(-15.0, 25.0, 10.0), np.zeros(3))
    raw = scanner.raw_head_scan(face.vertices, face.faces, np.random.default_rng(5), pose=pose,
                                spacing=2.0, noise=0.2, holes=2)
    scan = bridge.new_mesh_object("Person A raw scan", raw.vertices, raw.faces,
                                  collection=bridge.facerecon_collection(demo.scene))
    for o in demo.scene.objects:
        o.select_set(o == scan)
    bpy.context.view_layer.objects.active = scan
    settings = demo.scene.facerecon_align
    settings.decimate, settings.target_vertices = True, 2000
    bpy.ops.facerecon.align_face()
    to_canonical = np.array(list(scan["fr_canonical_matrix"])).reshape(4, 4)
    place = rigid.to_matrix4(rigid.euler_xyz(*np.degrees(UPRIGHT)), [-SPACING * 3.5, 0.0, 0.0])
    bridge.set_world_matrix(scan, place @ to_canonical)  # the canonical frame, shown upright
    bpy.ops.facerecon.crop_face()
    crop = bpy.data.objects[f"{scan.name}_face"]
    below = place.copy()
    below[2, 3] -= 2.4 * SPACING  # clear of the shoulders and their caption
    bridge.set_world_matrix(crop, below)
    bpy.context.view_layer.update()
    demo.objects[("A", "raw scan")] = scan.name
    demo.objects[("A", "crop")] = crop.name
    demo.captions[("A", "raw scan")] = "Align Face (raw scan)"
    demo.captions[("A", "crop")] = "Crop Face"
    tip = np.array(bpy.data.objects[f"{scan.name} nose tip"].matrix_world.translation)
    true_tip = (place @ to_canonical @ np.r_[raw.nose_tip, 1.0])[:3]
    normal = (to_canonical[:3, :3] @ raw.symmetry_normal) @ [1.0, 0.0, 0.0]
    return [f"align: raw scan ({len(raw.vertices)} vertices, turned 25/-15/10 deg) -> symmetry residual "
            f"{settings.last_residual:.2f} mm, nose tip {np.linalg.norm(tip - true_tip):.1f} mm and plane normal "
            f"{np.degrees(np.arccos(np.clip(normal, -1, 1))):.2f} deg from the truth",
            f"crop: {crop.name}, {len(crop.data.vertices)} vertices (cylinder x1 0, y1 20, a 60, b 80 mm; Decimate)"]


STEPS = [step_faces, step_expression_distance, step_match, step_photo, step_deformation, step_align]


def enable_extension() -> str:
    """Enable this source tree as extension ``bl_ext.demo.facerecon`` (a development repository)."""
    repo_dir = Path(tempfile.mkdtemp(prefix="facerecon-demo-repo-"))
    (repo_dir / _bootstrap.load_package().__name__).symlink_to(ROOT, target_is_directory=True)
    bpy.context.preferences.extensions.repos.new(
        name="demo", module="demo", custom_directory=str(repo_dir), source="USER")
    addon_utils.extensions_refresh(ensure_wheels=False)  # scipy/cv2 come from the venv here
    module = "bl_ext.demo.facerecon"
    addon_utils.enable(module, default_set=True, handle_error=None)
    if module not in bpy.context.preferences.addons:
        raise RuntimeError(f"could not enable {module}")
    return module




def _extent(obj) -> tuple[np.ndarray, np.ndarray]:
    """World-space bounds of a mesh's vertices (a turned object's bound_box corners reach far
    beyond them), or of the bound_box of anything else."""
    if obj.type == "MESH" and len(obj.data.vertices):
        co = np.empty(3 * len(obj.data.vertices), dtype=np.float32)
        obj.data.vertices.foreach_get("co", co)
        m = np.array(obj.matrix_world)
        pts = co.reshape(-1, 3) @ m[:3, :3].T + m[:3, 3]
    else:
        pts = np.array([np.array(obj.matrix_world) @ np.r_[c[:], 1.0] for c in obj.bound_box])[:, :3]
    return pts.min(axis=0), pts.max(axis=0)


def _bounds(scene) -> tuple[np.ndarray, np.ndarray]:
    extents = [_extent(o) for o in scene.objects if o.type in ("MESH", "POINTCLOUD", "FONT")]
    return np.min([lo for lo, _ in extents], axis=0), np.max([hi for _, hi in extents], axis=0)


CAPTION_SIZE = 14.0  # mm


def add_captions(demo: Demo) -> None:
    """A text object under each captioned object, facing the camera (Blender's front view)."""
    material = bpy.data.materials.new("Caption")
    material.diffuse_color = (0.85, 0.85, 0.85, 1.0)
    bsdf = material.node_tree and material.node_tree.nodes.get("Principled BSDF")
    if bsdf is not None:
        bsdf.inputs["Base Color"].default_value = (0.85, 0.85, 0.85, 1.0)
        bsdf.inputs["Emission Color"].default_value = (1.0, 1.0, 1.0, 1.0)
        bsdf.inputs["Emission Strength"].default_value = 0.6
    for key, text in demo.captions.items():
        obj = demo.obj(key)
        lo, hi = _extent(obj)
        curve = bpy.data.curves.new(f"Caption {obj.name}", "FONT")
        curve.body, curve.size, curve.align_x, curve.align_y = text, CAPTION_SIZE, "CENTER", "TOP"
        curve.materials.append(material)
        label = bpy.data.objects.new(curve.name, curve)
        label.location = ((lo[0] + hi[0]) / 2, lo[1], lo[2] - 0.6 * CAPTION_SIZE)
        label.rotation_euler = UPRIGHT
        demo.scene.collection.objects.link(label)
    bpy.context.view_layer.update()


def stage(scene) -> None:
    """Millimetre units, a camera framing every object, key/fill lights, Cycles CPU."""
    scene.unit_settings.system = "METRIC"
    scene.unit_settings.scale_length = 0.001
    scene.unit_settings.length_unit = "MILLIMETERS"
    lo, hi = _bounds(scene)
    centre, size = (lo + hi) / 2, hi - lo
    cam_data = bpy.data.cameras.new("Camera")
    cam_data.lens = 50.0
    cam_data.clip_start, cam_data.clip_end = 10.0, 100_000.0
    aspect = RENDER_SIZE[0] / RENDER_SIZE[1]
    width = max(size[0], size[2] * aspect) * 1.12
    distance = width * cam_data.lens / cam_data.sensor_width
    cam = bpy.data.objects.new("Camera", cam_data)
    scene.collection.objects.link(cam)
    elevation = math.radians(8.0)
    cam.location = centre + distance * np.array([0.0, -math.cos(elevation), math.sin(elevation)])
    cam.rotation_euler = (math.pi / 2 - elevation, 0.0, 0.0)
    scene.camera = cam

    for name, energy, rot in (("Key", 2.4, (45, 0, -50)), ("Fill", 0.5, (75, 0, 55))):
        light = bpy.data.lights.new(name, "SUN")
        light.energy = energy
        light.angle = math.radians(8.0)
        obj = bpy.data.objects.new(name, light)
        obj.rotation_euler = tuple(math.radians(a) for a in rot)
        scene.collection.objects.link(obj)
    world = scene.world or bpy.data.worlds.new("World")
    scene.world = world
    world.color = (0.03, 0.03, 0.035)
    if world.node_tree is not None:
        background = world.node_tree.nodes.get("Background")
        if background is not None:
            background.inputs["Color"].default_value = (0.03, 0.03, 0.035, 1.0)

    scene.render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = RENDER_SAMPLES
    scene.cycles.use_denoising = True
    scene.cycles.denoiser = "OPENIMAGEDENOISE"
    scene.render.resolution_x, scene.render.resolution_y = RENDER_SIZE
    scene.render.resolution_percentage = 100
    scene.render.image_settings.file_format = "PNG"
    scene.render.image_settings.compression = 90
    scene.view_settings.view_transform = "Standard"  # keep the colour maps' colours as designed

    # Solid viewport shading shows the active colour attribute when the .blend is opened.
    for screen in bpy.data.screens:
        for area in screen.areas:
            for space in area.spaces:
                if space.type == "VIEW_3D":
                    space.shading.color_type = "VERTEX"
                    space.clip_end = 100_000.0


def main() -> int:
    start = time.perf_counter()
    enable_extension()
    bpy.ops.wm.read_homefile(use_empty=True, use_factory_startup=True)
    demo = Demo(scene=bpy.context.scene)
    for step in STEPS:
        t = time.perf_counter()
        lines = step(demo)
        demo.summary += lines
        print(f"[{time.perf_counter() - t:5.1f} s] {step.__name__}: {lines[0] if lines else 'done'}", flush=True)
    add_captions(demo)
    stage(demo.scene)
    OUT.mkdir(parents=True, exist_ok=True)
    blend, png = OUT / "demo.blend", OUT / "demo.png"
    bpy.ops.wm.save_as_mainfile(filepath=str(blend), compress=True)
    t = time.perf_counter()
    demo.scene.render.filepath = str(png)
    bpy.ops.render.render(write_still=True)
    render_s = time.perf_counter() - t
    print("\nfacerecon demo")
    for line in demo.summary:
        print(f"  {line}")
    print(f"  saved {blend.relative_to(ROOT)}")
    print(f"  rendered {png.relative_to(ROOT)} ({RENDER_SIZE[0]}x{RENDER_SIZE[1]}, Cycles CPU, "
          f"{RENDER_SAMPLES} samples, denoised) in {render_s:.1f} s; total {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
