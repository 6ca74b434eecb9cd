"""Photo to Point Cloud and Capture from Camera, and the sidebar's FaceRecon > Photo panel.

A face photo (an image file, or an image already in Blender) becomes a coloured point cloud
(or a triangulated grid mesh) in the "FaceRecon" collection: face detection, the 320 x 400
crop, depth by the chosen mode, Linear Pixel Shuffling with the cell size, then scale,
rotation and depth strength (``core.photo.photo``). Each point carries the photo's colour in the
``fr_color`` attribute (linear, as Blender stores colours) and a ``radius`` that grows with the
cell size, so sparse clouds still close up; the material "FaceRecon fr_color" shows the
colours in Material Preview and renders. Running again updates the same object.

Capture from Camera takes one frame from a webcam (OpenCV) into the image "FaceRecon Capture"
and runs the same pipeline on it.
"""

import math

import bpy
from bpy.props import BoolProperty, EnumProperty, FloatProperty, FloatVectorProperty, IntProperty, PointerProperty
from bpy.props import StringProperty

from . import inputs, panel

COLOR_ATTRIBUTE = "fr_color"
CAPTURE_IMAGE = "FaceRecon Capture"
RADIUS_PER_CELL = 0.6  # point radius in crop pixels per unit cell size: neighbours overlap a little


def _is_mesh(self, obj):
    return obj.type == "MESH"


class FaceReconPhotoSettings(bpy.types.PropertyGroup):
    """The Photo panel's settings and the last result (``Scene.facerecon_photo``)."""

    source: EnumProperty(
        name="Source",
        items=(
            ("FILE", "File", "An image file on disk"),
            ("IMAGE", "Image", "An image already loaded in Blender"),
        ),
        default="FILE",
    )
    filepath: StringProperty(name="Photo", description="Image file with a frontal face", subtype="FILE_PATH")
    image: PointerProperty(name="Image", type=bpy.types.Image, description="Image with a frontal face")
    mode: EnumProperty(
        name="Depth",
        description="How depth is obtained from the photo",
        items=(
            ("prior", "Face Prior", "A face shape fitted to the photo's shading (most accurate)"),
            ("brightness", "Brightness", "The thesis formula: depth proportional to pixel brightness"),
            ("smoothed", "Smoothed Brightness", "Brightness after an edge-preserving blur"),
        ),
        default="prior",
    )
    prior_object: PointerProperty(
        name="Prior Mesh", type=bpy.types.Object, poll=_is_mesh,
        description="Optional mesh used as the face prior (canonical frame: +Y to the forehead, +Z toward the "
                    "viewer, millimetres); empty: the built-in procedural face",
    )
    refine: BoolProperty(
        name="Shading Detail", default=True,
        description="Refine the fitted face pixel by pixel from the shading (more accurate with the built-in "
                    "or a mesh prior, a few ms more; not used with face model files, where it measured less accurate)",
    )
    face_model: StringProperty(
        name="Face Model", subtype="FILE_PATH",
        description="Optional ICT or Surrey face model file (.npz) the prior is built from (statistical shapes of "
                    "real faces, more accurate than the built-in procedural face); empty: the procedural face",
    )
    face_model_2: StringProperty(
        name="Second Face Model", subtype="FILE_PATH",
        description="Optional second face model file (.npz): both models' shapes make the prior",
    )
    face_index: IntProperty(
        name="Face", default=0, min=0, max=64,
        description="Which face in the photo, largest first (0: the largest)",
    )
    all_faces: BoolProperty(
        name="All Faces", default=False,
        description="One result object per face found (faces turned to profile are skipped and reported)",
    )
    cell_size: IntProperty(
        name="Cell Size", description="Keep one pixel in cell size squared (evenly spread by Linear Pixel Shuffling)",
        default=1, min=1, max=32, soft_max=12,
    )
    scale: FloatProperty(name="Scale", description="Scale of the cloud", default=1.0, min=1e-3, soft_max=10.0)
    rotation: FloatVectorProperty(
        name="Rotation", description="Rotation of the points about X, Y and Z", subtype="EULER", size=3,
        default=(0.0, 0.0, 0.0),
    )
    depth_strength: FloatProperty(
        name="Depth Strength", description="Depth of the face relief (mm): white in the brightness modes, the "
                                           "outline-to-nose-tip depth in Face Prior",
        default=60.0, min=0.0, soft_max=200.0, unit="LENGTH",
    )
    margin: FloatProperty(
        name="Margin", description="Crop margin around the detected face box, in box widths per side",
        default=0.15, min=0.0, max=1.0, subtype="FACTOR",
    )
    normalize: BoolProperty(
        name="Normalise Brightness", description="Stretch the face's brightness to the full range first", default=False,
    )
    output: EnumProperty(
        name="Output",
        items=(("POINTS", "Point Cloud", "Coloured points"), ("MESH", "Mesh", "A triangulated grid mesh")),
        default="POINTS",
    )
    camera_index: IntProperty(name="Camera", description="OpenCV camera index", default=0, min=0, max=16)
    last_object: StringProperty(name="Object", options={"SKIP_SAVE"})
    last_points: IntProperty(name="Points")
    last_crop: StringProperty(name="Crop", options={"SKIP_SAVE"})


def _settings(context):
    return context.scene.facerecon_photo


def _source(context, settings, filepath: str):
    """The photo as a path or an array, and a short name for the result object."""
    import os

    if filepath:
        path = bpy.path.abspath(filepath)
        return path, os.path.splitext(os.path.basename(path))[0]
    if settings.source == "FILE":
        if not settings.filepath:
            raise ValueError("choose a photo file first")
        path = bpy.path.abspath(settings.filepath)
        return path, os.path.splitext(os.path.basename(path))[0]
    if settings.image is None:
        raise ValueError("choose an image first")
    from . import bridge

    return bridge.read_image(settings.image), settings.image.name


def _prior_mesh(context, settings):
    """The prior object's mesh in its own (local) frame: a face modelled in the canonical frame
    stays usable however the object is placed in the scene."""
    if settings.mode != "prior" or settings.prior_object is None:
        return None
    from . import bridge

    return bridge.read_local_mesh(settings.prior_object)


def _replace_data(context, settings, name: str, new_obj):
    """Move ``new_obj``'s data into the last result object (same name, place, selection); drop ``new_obj``."""
    from . import bridge, scene

    old = bpy.data.objects.get(settings.last_object) if settings.last_object else None
    if old is None or old.type != new_obj.type:
        if old is not None:
            bridge.remove_object(old)
        new_obj.name = name
        return new_obj
    scene.take_data(old, new_obj)
    return old


def build_result(context, cloud, settings, name: str):
    """Create or update the result object from a core ``PhotoCloud`` with the panel's settings."""
    import numpy as np

    from ..core.geometry.colormap import srgb_to_linear
    from ..core.photo.photo import grid_mesh
    from . import bridge, shading

    rotation = tuple(math.degrees(a) for a in settings.rotation)
    if settings.output == "MESH":
        v, f, colors = grid_mesh(cloud, settings.cell_size, settings.scale, rotation)
        obj = bridge.new_mesh_object(f"{name} (new)", v, f)
        bridge.write_color_attribute(obj, COLOR_ATTRIBUTE, srgb_to_linear(colors, np.float32))
        obj.data.shade_smooth()
    else:
        radius = RADIUS_PER_CELL * settings.cell_size * cloud.mm_per_pixel * settings.scale
        obj = bridge.new_point_cloud_object(f"{name} (new)", cloud.points,
                                            colors=srgb_to_linear(cloud.colors, np.float32), radius=radius)
    obj = _replace_data(context, settings, name, obj)
    shading.show_attribute(obj, COLOR_ATTRIBUTE)
    obj.data.name = obj.name
    settings.last_object = obj.name
    settings.last_points = len(obj.data.vertices) if obj.type == "MESH" else len(obj.data.points)
    x0, y0, x1, y1 = cloud.crop_box
    settings.last_crop = f"{x0:.0f}, {y0:.0f} - {x1:.0f}, {y1:.0f} px"
    obj["fr_crop_box"] = [float(c) for c in cloud.crop_box]
    obj["fr_face_box"] = [float(c) for c in cloud.face_box]
    obj["fr_mm_per_pixel"] = float(cloud.mm_per_pixel)
    return obj


def _model_cache_dir():
    """Where the built face-prior model is kept (saves 1.5 s per session): the extension's user
    folder, not the home cache the scripts use; None (memory only) when there is no such folder
    (not installed as an extension, or not writable)."""
    try:
        return bpy.utils.extension_path_user(__package__.rpartition(".")[0], path="cache", create=True)
    except (ValueError, RuntimeError, OSError):
        return None  # not installed as an extension (e.g. run from the source tree): memory only


def _face_models(settings) -> tuple[str, ...]:
    """The face model files of the prior (absolute paths); ValueError for one that does not exist."""
    import os

    paths = []
    for value in (settings.face_model, settings.face_model_2):
        if settings.mode == "prior" and value:
            path = bpy.path.abspath(value)
            if not os.path.isfile(path):
                raise ValueError(f"face model file not found: {path}")
            paths.append(path)
    return tuple(paths)


def _chosen_faces(photo_data, settings):
    """[(suffix, face box)] of the faces to turn into clouds and the refusal messages of the others."""
    from ..core.errors import NotAFace
    from ..core.photo import photo

    faces = photo.find_faces(photo_data)
    if not settings.all_faces:
        return [("", photo.choose_face(faces, settings.face_index).box)], []
    chosen, refused = [], []
    for k in range(len(faces)):
        try:
            chosen.append((f" face {k}", photo.choose_face(faces, k).box))
        except NotAFace as exc:
            refused.append(str(exc))
    if not chosen:
        raise NotAFace(refused[0])
    return chosen, refused


def run_pipeline(operator, context, source_override: str = ""):
    """Shared by both operators: photo -> cloud(s) -> object(s). Returns the operator's result set.

    Every face is detected and its cloud made before any object is touched, so a refusal
    (no face, a profile face, a bad index) changes nothing in the scene."""
    from ..core.photo.photo import cloud_from_crop, crop_geometry, crop_image
    from ..core.photo.photo_image import load_photo

    settings = _settings(context)
    try:
        source, name = _source(context, settings, source_override)
        face_models = _face_models(settings)
        loaded = load_photo(source)
        faces, refused = _chosen_faces(loaded, settings)
        prior_mesh = _prior_mesh(context, settings)
        clouds = []
        for suffix, box in faces:
            geometry = crop_geometry(box, settings.margin)
            clouds.append((suffix, cloud_from_crop(
                crop_image(loaded, geometry), geometry, mode=settings.mode, cell_size=settings.cell_size,
                scale=settings.scale, rotation=tuple(math.degrees(a) for a in settings.rotation),
                strength=settings.depth_strength, normalize=settings.normalize, prior_mesh=prior_mesh,
                refine=settings.refine and not face_models, face_models=face_models, cache_dir=_model_cache_dir())))
        objects = []
        for suffix, cloud in clouds:
            if settings.all_faces:
                settings.last_object = f"Photo {name}{suffix}"  # each face updates its own object
            objects.append(build_result(context, cloud, settings, f"Photo {name}{suffix}"))
    except ValueError as exc:
        operator.report({"ERROR"}, str(exc))
        return {"CANCELLED"}
    for message in refused:
        operator.report({"WARNING"}, f"skipped: {message}")
    operator.report({"INFO"}, f"{', '.join(o.name for o in objects)}: {settings.last_points} points from the face "
                              f"at {settings.last_crop}")
    return {"FINISHED"}


class FACERECON_OT_photo_to_points(inputs.ObjectModeOperator, bpy.types.Operator):
    """Turn the face in a photo into a coloured 3D point cloud (or grid mesh)"""

    bl_idname = "facerecon.photo_to_points"
    bl_label = "Photo to Point Cloud"
    poll_action = "make a point cloud"

    filepath: StringProperty(name="Photo", subtype="FILE_PATH", options={"SKIP_SAVE"},
                             description="Image file (overrides the panel's source)")
    filter_image: BoolProperty(default=True, options={"HIDDEN", "SKIP_SAVE"})
    filter_folder: BoolProperty(default=True, options={"HIDDEN", "SKIP_SAVE"})

    def invoke(self, context, event):
        settings = _settings(context)
        ready = settings.filepath if settings.source == "FILE" else settings.image is not None
        if self.filepath or ready:
            return self.execute(context)
        context.window_manager.fileselect_add(self)  # no photo chosen yet: ask for one
        return {"RUNNING_MODAL"}

    def execute(self, context):
        if self.filepath:
            settings = _settings(context)
            settings.source, settings.filepath = "FILE", self.filepath
        return run_pipeline(self, context, self.filepath)


class FACERECON_OT_capture_photo(inputs.ObjectModeOperator, bpy.types.Operator):
    """Take one frame from a camera and turn the face in it into a point cloud"""

    bl_idname = "facerecon.capture_photo"
    bl_label = "Capture from Camera"
    poll_action = "capture a photo"

    def execute(self, context):
        from ..core.photo.photo_image import capture_frame
        from . import bridge

        settings = _settings(context)
        try:
            frame = capture_frame(settings.camera_index)
        except ValueError as exc:
            self.report({"ERROR"}, f"{exc}; connect a camera or choose a photo file instead")
            return {"CANCELLED"}
        settings.source, settings.image = "IMAGE", bridge.write_image(CAPTURE_IMAGE, frame)
        return run_pipeline(self, context)


class FACERECON_PT_photo(panel.SubPanel, bpy.types.Panel):
    bl_idname = "FACERECON_PT_photo"
    bl_label = "Photo"
    bl_options = {"DEFAULT_CLOSED"}

    def draw(self, context):
        settings = _settings(context)
        layout = self.property_layout()
        layout.prop(settings, "source", expand=True)
        layout.prop(settings, "filepath" if settings.source == "FILE" else "image")
        layout.prop(settings, "mode")
        if settings.mode == "prior":
            layout.prop(settings, "prior_object")
            layout.prop(settings, "face_model")
            layout.prop(settings, "face_model_2")
            layout.prop(settings, "refine")
        else:
            layout.prop(settings, "normalize")
        row = layout.row(align=True)
        row.prop(settings, "face_index")
        row.prop(settings, "all_faces")
        col = layout.column(align=True)
        col.prop(settings, "margin")
        col.prop(settings, "cell_size")
        col.prop(settings, "scale")
        col.prop(settings, "depth_strength")
        layout.prop(settings, "rotation")
        layout.prop(settings, "output", expand=True)
        layout.operator(FACERECON_OT_photo_to_points.bl_idname, icon="POINTCLOUD_DATA")
        row = layout.row(align=True)
        row.operator(FACERECON_OT_capture_photo.bl_idname, icon="OUTLINER_OB_CAMERA")
        row.prop(settings, "camera_index", text="")
        if settings.last_object:
            box = layout.box()
            box.label(text=f"{settings.last_object}: {settings.last_points} points")
            box.label(text=f"Crop {settings.last_crop}")


classes = (FaceReconPhotoSettings, FACERECON_OT_photo_to_points, FACERECON_OT_capture_photo, FACERECON_PT_photo)


def register_properties():
    bpy.types.Scene.facerecon_photo = PointerProperty(type=FaceReconPhotoSettings)


def unregister_properties():
    del bpy.types.Scene.facerecon_photo
