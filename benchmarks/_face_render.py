"""Rendered test photos of faces with known depth, for the photo-to-depth benchmarks.

A face mesh (mm, +y up, +z toward the viewer) is rendered by Blender's Cycles on the CPU through
an orthographic camera looking along -z, lit by one sun (frontal, or turned about the vertical
axis), with a skin-like albedo that has the features a face detector looks for: dark brows,
eyes with iris and pupil, reddish lips. Its true depth is the same mesh rasterised on the
render's pixel grid (``core.geometry.depth_image``), so every pixel of the PNG has the z of the surface
it shows. Only triangles facing the camera count: where an open model (no mouth cavity, eye
holes) lets the camera see the inside of the head, the true depth is NaN, not the skull's back.

Renders are cached in ``benchmarks/out/renders`` by a key of the inputs. bpy is imported with
``BLENDER_USER_RESOURCES`` pointing at a temporary folder, so no user config is touched.
"""

from __future__ import annotations

import hashlib
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from facerecon.core.geometry.depth_image import DepthGrid, depth_image
from facerecon.core.geometry.mesh import face_normals

OUT = Path(__file__).resolve().parent / "out" / "renders"
SKIN = np.array([0.72, 0.50, 0.40])
BROW = np.array([0.16, 0.10, 0.06])
LIPS = np.array([0.58, 0.26, 0.24])
SCLERA = np.array([0.80, 0.78, 0.74])
IRIS = np.array([0.14, 0.08, 0.05])
PUPIL = np.array([0.02, 0.02, 0.02])


@dataclass(frozen=True)
class RenderedFace:
    """A rendered PNG and the true surface z (mm) at each of its pixels (NaN where no surface)."""

    path: Path
    true_depth: np.ndarray  # (H, W) float64, image row order (row 0 at the top)
    mm_per_pixel: float
    label: str


def bpy_module():
    """The bpy module, imported with a throw-away BLENDER_USER_RESOURCES."""
    import sys

    if "bpy" not in sys.modules:
        os.environ["BLENDER_USER_RESOURCES"] = tempfile.mkdtemp(prefix="facerecon_bench_")
    import bpy

    return bpy


def uv_sphere(centre, radius: float, rings: int = 16, segments: int = 24):
    """A closed UV sphere (V, F) with its poles on the z axis (the +z pole faces the camera)."""
    theta = np.linspace(0, np.pi, rings + 1)[1:-1]
    phi = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    t, p = np.meshgrid(theta, phi, indexing="ij")
    ring = np.stack([np.sin(t) * np.cos(p), np.sin(t) * np.sin(p), np.cos(t)], -1).reshape(-1, 3)
    v = np.vstack([[0, 0, 1], ring, [0, 0, -1]]) * radius + np.asarray(centre, float)
    faces = []
    n_ring = len(theta)
    idx = lambda r, s: 1 + r * segments + s % segments  # noqa: E731
    for s in range(segments):
        faces.append((0, idx(0, s), idx(0, s + 1)))
        faces.append((len(v) - 1, idx(n_ring - 1, s + 1), idx(n_ring - 1, s)))
        for r in range(n_ring - 1):
            faces.append((idx(r, s), idx(r + 1, s), idx(r + 1, s + 1)))
            faces.append((idx(r, s), idx(r + 1, s + 1), idx(r, s + 1)))
    return v, np.array(faces, dtype=np.int64)


def _points_in_polygon(points_xy: np.ndarray, polygon_xy: np.ndarray) -> np.ndarray:
    """Even-odd rule, vectorised over points."""
    x, y = points_xy[:, 0:1], points_xy[:, 1:2]
    a, b = polygon_xy, np.roll(polygon_xy, -1, axis=0)
    crosses = ((a[:, 1] > y) != (b[:, 1] > y)) & (
        x < (b[:, 0] - a[:, 0]) * (y - a[:, 1]) / (b[:, 1] - a[:, 1] + 1e-12) + a[:, 0])
    return crosses.sum(axis=1) % 2 == 1


def _distance_to_polyline(points_xy: np.ndarray, line_xy: np.ndarray) -> np.ndarray:
    a, b = line_xy[:-1], line_xy[1:]
    ab = b - a
    t = np.clip(((points_xy[:, None] - a) * ab).sum(-1) / (ab * ab).sum(-1), 0, 1)
    closest = a + t[..., None] * ab
    return np.linalg.norm(points_xy[:, None] - closest, axis=-1).min(axis=1)


# 0-based vertex ids of the 68 Multi-PIE landmarks on the Surrey model (eos share/ibug_to_sfm.txt);
# only the ones used here: brows 18-27, eyes 37-48, outer lips 49-60 (1-based ibug numbers).
SURREY_LANDMARKS = {
    "brows": ([225, 229, 233, 2086, 157], [590, 2091, 666, 662, 658]),
    "eyes": ([177, 172, 191, 181, 173, 174], [614, 624, 605, 610, 607, 606]),
    "lips": [398, 315, 413, 329, 825, 736, 812, 841, 693, 411, 264, 431],
    "nose_tip": 114,
}


@dataclass(frozen=True)
class FaceMarks:
    """Feature outlines (mm) used to paint the albedo: two brow polylines, two eye contours, outer lips."""

    brows: tuple
    eyes: tuple
    lips: np.ndarray

    @classmethod
    def from_landmarks68(cls, lm: np.ndarray) -> "FaceMarks":
        return cls(brows=(lm[17:22], lm[22:27]), eyes=(lm[36:42], lm[42:48]), lips=lm[48:60])

    @classmethod
    def from_surrey(cls, vertices: np.ndarray) -> "FaceMarks":
        ids = SURREY_LANDMARKS
        return cls(brows=tuple(vertices[i] for i in ids["brows"]), eyes=tuple(vertices[i] for i in ids["eyes"]),
                   lips=vertices[ids["lips"]])


def painted_albedo(vertices: np.ndarray, marks: FaceMarks) -> np.ndarray:
    """Skin albedo (N, 3) with dark brows, reddish lips and eyes (sclera, iris, pupil) painted on.

    Painting uses x-y positions only and is limited to the front of the face (z above the
    brow ends minus 25 mm), so the back of the head keeps the skin colour.
    """
    v = np.asarray(vertices, float)
    xy = v[:, :2]
    front = v[:, 2] > min(b[:, 2].min() for b in marks.brows) - 25.0
    albedo = np.tile(SKIN, (len(v), 1))
    brow = np.zeros(len(v), bool)
    for line in marks.brows:
        brow |= _distance_to_polyline(xy, line[:, :2] + [0.0, 1.5]) < 4.0
    albedo[brow & front] = BROW
    albedo[_points_in_polygon(xy, marks.lips[:, :2]) & front] = LIPS
    for eye in marks.eyes:
        centre = eye[:, :2].mean(axis=0)
        inside = _points_in_polygon(xy, eye[:, :2]) & front
        r = np.linalg.norm(xy - centre, axis=1)
        albedo[inside] = SCLERA
        albedo[inside & (r < 5.5)] = IRIS
        albedo[inside & (r < 2.3)] = PUPIL
    return albedo


HAIR = np.array([0.10, 0.06, 0.035])


def with_hair(albedo: np.ndarray, vertices: np.ndarray, marks: FaceMarks, rng: np.random.Generator) -> np.ndarray:
    """Hair painted above a wavy hair-line 30-45 mm above the brows and behind the ears' front."""
    v = np.asarray(vertices, float)
    brow_y = max(b[:, 1].max() for b in marks.brows)
    brow_z = min(b[:, 2].min() for b in marks.brows)
    rise = rng.uniform(30.0, 45.0)
    phase, wave = rng.uniform(0, 2 * np.pi), rng.uniform(2.0, 6.0)
    line = brow_y + rise + wave * np.sin(v[:, 0] / 18.0 + phase) - 0.004 * v[:, 0] ** 2
    hair = (v[:, 1] > line) | ((v[:, 2] < brow_z - 45.0) & (v[:, 1] > brow_y - 10.0))
    out = np.array(albedo, float, copy=True)
    out[hair] = HAIR * rng.uniform(0.8, 2.5)
    return out


def with_eyeballs(vertices: np.ndarray, faces: np.ndarray, marks: FaceMarks, radius: float = 11.5):
    """The mesh plus two eyeball spheres behind its eye openings (for models with open eye holes)."""
    vs, fs, n = [vertices], [faces], len(vertices)
    for eye in marks.eyes:
        centre = eye.mean(axis=0) - [0.0, 0.0, radius - 1.0]
        v, f = uv_sphere(centre, radius, rings=24, segments=32)
        vs.append(v), fs.append(f + n)
        n += len(v)
    return np.vstack(vs), np.vstack(fs)


def _key(*arrays, **params) -> str:
    h = hashlib.sha1()
    for a in arrays:
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(repr(sorted(params.items())).encode())
    return h.hexdigest()[:16]


def render_face(vertices, faces, albedo, label: str, light_degrees: float = 0.0, width: int = 384,
                height: int = 480, mm_per_pixel: float = 0.55, centre_xy=(0.0, 0.0), samples: int = 24,
                out_dir: Path = OUT, suns=None, background: float = 0.03) -> RenderedFace:
    """Render (cached) and return the PNG with its true depth; ``light_degrees`` turns the sun about +y.

    ``suns``: instead, a list of ((x, y, z) Euler rotation in degrees, energy) suns (a sun with
    rotation 0 shines along -z, onto the face; -30 about x lights it from 30 degrees above);
    ``background``: the grey world's level, the ambient light.
    """
    v = np.asarray(vertices, np.float64)
    f = np.asarray(faces, np.int64)
    a = np.asarray(albedo, np.float64)
    params = dict(light=float(light_degrees), w=width, h=height, mm=mm_per_pixel, c=tuple(map(float, centre_xy)),
                  s=samples, v=2)
    if suns is not None:
        params.update(suns=repr([(tuple(map(float, r)), float(e)) for r, e in suns]), bg=float(background))
    key = _key(v, f, a, **params)
    out_dir.mkdir(parents=True, exist_ok=True)
    png = out_dir / f"{label}_{key}.png"
    x_left = centre_xy[0] - width * mm_per_pixel / 2
    y_top = centre_xy[1] + height * mm_per_pixel / 2
    grid = DepthGrid(x_min=x_left + mm_per_pixel / 2, x_max=x_left + (width - 0.5) * mm_per_pixel,
                     y_min=y_top - (height - 0.5) * mm_per_pixel, y_max=y_top - mm_per_pixel / 2,
                     spacing=mm_per_pixel)
    front = face_normals(v, f)[:, 2] > 0.0  # through a hole in an open model one sees back faces
    truth = depth_image(v, f[front], grid)[::-1]
    assert truth.shape == (height, width), truth.shape
    if not png.exists():
        _render(v, f, a, png, light_degrees, width, height, mm_per_pixel, centre_xy, samples, suns, background)
    return RenderedFace(path=png, true_depth=truth, mm_per_pixel=mm_per_pixel, label=label)


def _render(v, f, albedo, png, light_degrees, width, height, mm_per_pixel, centre_xy, samples, suns=None,
            background=0.03):
    bpy = bpy_module()
    bpy.ops.wm.read_factory_settings(use_empty=True)
    scene = bpy.context.scene
    mesh = bpy.data.meshes.new("face")
    mesh.vertices.add(len(v))
    mesh.attributes["position"].data.foreach_set("vector", v.astype(np.float32).ravel())
    mesh.loops.add(len(f) * 3)
    mesh.loops.foreach_set("vertex_index", f.astype(np.int32).ravel())
    mesh.polygons.add(len(f))
    mesh.polygons.foreach_set("loop_start", np.arange(0, len(f) * 3, 3, dtype=np.int32))
    mesh.update(calc_edges=True)
    mesh.polygons.foreach_set("use_smooth", np.ones(len(f), dtype=bool))
    rgba = np.hstack([albedo, np.ones((len(v), 1))]).astype(np.float32)
    mesh.color_attributes.new("albedo", "FLOAT_COLOR", "POINT").data.foreach_set("color", rgba.ravel())
    obj = bpy.data.objects.new("face", mesh)
    scene.collection.objects.link(obj)

    mat = bpy.data.materials.new("skin")
    nodes = mat.node_tree.nodes if mat.node_tree else None
    if nodes is None:
        mat.use_nodes = True
        nodes = mat.node_tree.nodes
    bsdf = nodes["Principled BSDF"]
    attr = nodes.new("ShaderNodeAttribute")
    attr.attribute_name, attr.attribute_type = "albedo", "GEOMETRY"
    mat.node_tree.links.new(attr.outputs["Color"], bsdf.inputs["Base Color"])
    bsdf.inputs["Roughness"].default_value = 0.55
    mesh.materials.append(mat)

    if suns is None:
        suns = [((0.0, light_degrees, 0.0), 2.2)]
    rotations = [(tuple(np.radians(r)), e) for r, e in suns]
    render_orthographic(scene, png, camera_location=(centre_xy[0], centre_xy[1], 1000.0), camera_rotation=(0, 0, 0),
                        ortho_scale=width * mm_per_pixel, sun_rotation=rotations[0][0], sun_energy=rotations[0][1],
                        background=background, samples=samples, size=(width, height), extra_suns=rotations[1:])


def render_orthographic(scene, png, camera_location, camera_rotation, ortho_scale, sun_rotation, sun_energy,
                        background, samples, size, extra_suns=()):
    """Add an orthographic camera (``ortho_scale`` mm wide), one sun (plus ``extra_suns``, each
    (rotation, energy)) and a grey world to ``scene`` and render it with Cycles on the CPU
    (Standard view transform) to ``png``."""
    bpy = bpy_module()
    cam = bpy.data.cameras.new("camera")
    cam.type, cam.sensor_fit = "ORTHO", "HORIZONTAL"
    cam.ortho_scale, cam.clip_end = ortho_scale, 5000.0
    cam_obj = bpy.data.objects.new("camera", cam)
    cam_obj.location, cam_obj.rotation_euler = camera_location, camera_rotation
    scene.collection.objects.link(cam_obj)
    scene.camera = cam_obj
    for k, (rotation, energy) in enumerate([(sun_rotation, sun_energy), *extra_suns]):
        sun = bpy.data.lights.new(f"sun{k}", "SUN")
        sun.energy = energy
        sun_obj = bpy.data.objects.new(f"sun{k}", sun)
        sun_obj.rotation_euler = rotation
        scene.collection.objects.link(sun_obj)
    world = bpy.data.worlds.new("world")
    scene.world = world
    if world.node_tree is None:
        world.use_nodes = True
    world.node_tree.nodes["Background"].inputs["Color"].default_value = (background, background, background, 1.0)
    render = scene.render
    render.engine = "CYCLES"
    scene.cycles.device = "CPU"
    scene.cycles.samples = samples
    scene.view_settings.view_transform = "Standard"
    render.resolution_x, render.resolution_y, render.resolution_percentage = size[0], size[1], 100
    render.image_settings.file_format = "PNG"
    render.filepath = str(png)
    render.threads_mode, render.threads = "FIXED", 2
    bpy.ops.render.render(write_still=True)
