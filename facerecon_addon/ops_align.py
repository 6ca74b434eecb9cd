"""Align Face and Crop Face: the canonical frame and the paper's face crop, in the sidebar's
FaceRecon > Align & Crop panel.

Align Face, on every selected mesh: finds the symmetry plane, nose tip and nose base
(``core.face.align``) and sets the object's matrix so the face sits in the canonical frame in world
space (origin at the nose tip, +x the subject's left, +y toward the forehead, +z out of the face);
the mesh data is untouched unless "Apply to Mesh" is on. It adds, parented to the face and in the
FaceRecon collection, the empties "<name> nose tip" / "<name> nose base" and optionally the
symmetry plane and the central profile as objects. The object keeps the frame as the custom
property ``fr_canonical_matrix`` (mesh coordinates -> canonical, 16 numbers, row by row) and the
symmetry residual as ``fr_symmetry_residual``; a high residual is reported as a warning.

Crop Face, on every selected mesh: keeps the triangles inside the elliptical cylinder
(x - x1)^2/a^2 + (y - y1)^2/b^2 <= 1 of the canonical frame (the stored one, or a fresh alignment)
as a new object "<name>_face" (mesh data in canonical coordinates, placed over its source), or,
when asked, in place. Optionally Blender's Decimate modifier brings it to about N vertices.
"Preview Cylinder" shows the cylinder around the active face and follows the panel's values.

Bad input (not a mesh, not a face) cancels with the reason and leaves the scene unchanged.
"""

import bpy
from bpy.props import BoolProperty, FloatProperty, IntProperty, PointerProperty, StringProperty

from ..core.face.crop import DEFAULT_ELLIPSE  # numpy-only modules: cheap at registration
from ..core.face.frame import DEFAULT_TILT_DEG
from . import inputs, panel, warm_up

CANONICAL_MATRIX = "fr_canonical_matrix"
RESIDUAL = "fr_symmetry_residual"
ROLE = "fr_role"  # marks the helper objects this module creates (replaced on a new alignment)
PREVIEW_NAME = "FaceRecon Crop Cylinder"
_CYLINDER_DEPTH = (-120.0, 40.0)  # z range of the preview, canonical mm
_PLANE_HALF = (90.0, 120.0)  # half extent of the symmetry-plane object along canonical y and z


def _update_preview(self, context):
    if self.show_cylinder:
        show_cylinder(context)


class FaceReconAlignSettings(bpy.types.PropertyGroup):
    """Align & Crop settings and the last alignment's figures (``Scene.facerecon_align``)."""

    segment: BoolProperty(
        name="Raw Scan", default=True,
        description="Find the face in a scan with hair, neck and shoulders first (off: the mesh is a face only)",
    )
    tilt: FloatProperty(name="Tilt", default=DEFAULT_TILT_DEG, min=-60.0, max=60.0,
                        description=f"Turn about x after alignment, degrees (the paper's {DEFAULT_TILT_DEG:g}: "
                                    "the face stands upright)")
    apply_to_mesh: BoolProperty(name="Apply to Mesh", default=False,
                                description="Write the canonical coordinates into the mesh data instead of the object matrix")
    add_plane: BoolProperty(name="Symmetry Plane", default=True, description="Add the symmetry plane as an object")
    add_profile: BoolProperty(name="Central Profile", default=True, description="Add the central profile as an object")
    x1: FloatProperty(name="x1", default=DEFAULT_ELLIPSE["x1"],
                      unit="LENGTH", update=_update_preview, description="Cylinder centre x (mm)")
    y1: FloatProperty(name="y1", default=DEFAULT_ELLIPSE["y1"],
                      unit="LENGTH", update=_update_preview, description="Cylinder centre y (mm)")
    a: FloatProperty(name="a", default=DEFAULT_ELLIPSE["a"],
                     min=1.0, unit="LENGTH", update=_update_preview, description="Half-width (mm)")
    b: FloatProperty(name="b", default=DEFAULT_ELLIPSE["b"],
                     min=1.0, unit="LENGTH", update=_update_preview, description="Half-height (mm)")
    decimate: BoolProperty(name="Decimate", default=False, description="Simplify the crop with the Decimate modifier")
    target_vertices: IntProperty(name="Vertices", default=2000, min=50, description="Vertex count after decimation")
    in_place: BoolProperty(name="In Place", default=False, description="Crop the selected mesh itself instead of a copy")
    show_cylinder: BoolProperty(name="Preview Cylinder", default=False, update=lambda s, c: toggle_cylinder(s, c),
                                description="Show the crop cylinder around the active face (follows the values above)")
    last_object: StringProperty(name="Object", options={"SKIP_SAVE"})
    last_residual: FloatProperty(name="Symmetry residual (mm)")
    last_overlap: FloatProperty(name="Overlap", subtype="FACTOR", min=0.0, max=1.0)
    last_high: BoolProperty(name="High residual")


def _settings(context):
    return context.scene.facerecon_align


def _selected_meshes(context):
    """The selected mesh objects, or (None, reason)."""
    objects = [o for o in context.selected_objects if o.get(ROLE) is None]
    if not objects:
        return None, "Select one or more face meshes"
    try:
        return [inputs.mesh(o) for o in objects], None
    except ValueError as exc:
        return None, str(exc)


def canonical_matrix(obj):
    """The stored mesh -> canonical matrix (4, 4) of an aligned object, or None."""
    import numpy as np

    values = obj.get(CANONICAL_MATRIX)
    if values is None or len(values) != 16:
        return None
    return np.array(list(values), dtype=np.float64).reshape(4, 4)


def _remove_helpers(obj, roles):
    from . import bridge

    for child in list(obj.children):
        if child.get(ROLE) in roles:
            bridge.remove_object(child)


def _child(name, data, parent, local_matrix, role, collection):
    from . import scene

    return scene.new_child(name, data, parent, local_matrix, collection, **{ROLE: role})


def _add_helpers(obj, alignment, local_to_canonical, settings, collection):
    """Empties at the landmarks, and the plane / profile objects, all in the face's mesh space."""
    import numpy as np

    from ..core.geometry import rigid
    from . import scene

    canonical_to_local = np.linalg.inv(local_to_canonical)
    tip, base = rigid.apply(np.stack([alignment.nose_tip, alignment.nose_base]), *alignment_world_to_local(obj))
    for role, label, where in (("nose_tip", "nose tip", tip), ("nose_base", "nose base", base)):
        m = np.eye(4)
        m[:3, 3] = where
        empty = _child(f"{obj.name} {label}", None, obj, m, role, collection)
        empty.empty_display_type = "SPHERE" if role == "nose_tip" else "PLAIN_AXES"
        empty.empty_display_size = 3.0
    if settings.add_plane:
        hy, hz = _PLANE_HALF
        corners = [(0.0, y, z) for y, z in ((-hy, -hz), (hy, -hz), (hy, hz), (-hy, hz))]
        mesh = scene.edge_mesh(f"{obj.name} symmetry plane", corners, polygons=[(0, 1, 2, 3)])
        plane = _child(f"{obj.name} symmetry plane", mesh, obj, canonical_to_local, "symmetry_plane", collection)
        plane.display_type = "WIRE"
    if settings.add_profile:
        points = rigid.apply(alignment.profile, *alignment_world_to_local(obj))
        _child(f"{obj.name} central profile", scene.polyline_mesh(f"{obj.name} central profile", points),
               obj, np.eye(4), "central_profile", collection)


def alignment_world_to_local(obj):
    """``(R, t)`` from world coordinates (as the alignment saw them) to the object's mesh space."""
    import numpy as np

    from ..core.geometry import rigid
    from . import bridge

    return rigid.from_matrix4(np.linalg.inv(bridge.world_matrix(obj)))


class _EachSelectedFace(warm_up.WaitsForKernels, inputs.ObjectModeOperator):
    """Align Face and Crop Face share this: Object Mode, every selected face mesh, all or nothing
    (each mesh is planned first; a mesh that fails cancels the whole with the scene unchanged)."""

    def execute(self, context):
        objects, problem = _selected_meshes(context)
        if problem:
            self.report({"ERROR"}, problem)
            return {"CANCELLED"}
        plans = []
        for obj in objects:
            try:
                plans.append((obj, self.plan(context, obj)))
            except ValueError as exc:
                self.report({"ERROR"}, f"'{obj.name}': {exc}")
                return {"CANCELLED"}
        return self.apply(context, plans)


class FACERECON_OT_align_face(_EachSelectedFace, bpy.types.Operator):
    """Bring each selected face mesh into the canonical frame (nose tip at the origin, +y up, +z out)"""

    bl_idname = "facerecon.align_face"
    bl_label = "Align Face"
    poll_action = "align faces"

    def plan(self, context, obj):
        from ..core.face.align import align_face
        from ..core.geometry.mesh import check_millimetres
        from . import bridge

        settings = _settings(context)
        v, f = bridge.read_mesh(obj)
        check_millimetres(v, f"'{obj.name}'")
        return align_face(v, f, tilt_deg=settings.tilt, segment=settings.segment)

    def apply(self, context, results):
        import numpy as np

        from ..core.geometry import rigid
        from . import bridge, scene

        settings = _settings(context)
        collection = bridge.facerecon_collection(context)
        warnings = []
        for obj, alignment in results:
            world_to_canonical = rigid.to_matrix4(alignment.rotation, alignment.translation)
            local_to_canonical = world_to_canonical @ bridge.world_matrix(obj)
            _remove_helpers(obj, ("nose_tip", "nose_base", "symmetry_plane", "central_profile"))
            _add_helpers(obj, alignment, local_to_canonical, settings, collection)
            if settings.apply_to_mesh:
                base = rigid.apply(bridge.read_positions(obj, evaluated=False), *alignment_world_to_local(obj))
                for child in obj.children:  # helpers were placed in the old mesh space
                    scene.premultiply(child, local_to_canonical)
                bridge.set_world_matrix(obj, np.eye(4))
                bridge.write_positions(obj, base @ local_to_canonical[:3, :3].T + local_to_canonical[:3, 3])
                local_to_canonical = np.eye(4)
            else:
                bridge.set_world_matrix(obj, local_to_canonical)
            obj[CANONICAL_MATRIX] = local_to_canonical.ravel().tolist()
            obj[RESIDUAL] = float(alignment.symmetry_residual)
            if alignment.high_residual:
                warnings.append(obj.name)
        last = results[-1][1]
        settings.last_object = results[-1][0].name
        settings.last_residual = last.symmetry_residual
        settings.last_overlap = last.symmetry_overlap
        settings.last_high = last.high_residual
        residuals = ", ".join(f"{o.name} {a.symmetry_residual:.2f} mm" for o, a in results)
        if warnings:
            self.report({"WARNING"}, f"Aligned; symmetry residual {residuals}: high for {', '.join(warnings)} "
                                     "(a bad scan, or not a face?)")
        else:
            self.report({"INFO"}, f"Aligned {len(results)} face(s); symmetry residual {residuals}")
        if settings.show_cylinder:
            show_cylinder(context)
        return {"FINISHED"}


class FACERECON_OT_crop_face(_EachSelectedFace, bpy.types.Operator):
    """Keep the face inside the crop cylinder of the canonical frame, as a new object or in place"""

    bl_idname = "facerecon.crop_face"
    bl_label = "Crop Face"
    poll_action = "crop faces"

    def plan(self, context, obj):
        from ..core.face.align import align_face
        from ..core.face.crop import crop_face
        from ..core.geometry import rigid
        from ..core.geometry.mesh import check_millimetres
        from . import bridge

        settings = _settings(context)
        local, f = bridge.read_local_mesh(obj)
        check_millimetres(local, f"'{obj.name}'")
        m = canonical_matrix(obj)
        if m is None:  # not aligned yet: align on the fly
            world = bridge.world_matrix(obj)
            a = align_face(local @ world[:3, :3].T + world[:3, 3], f, tilt_deg=settings.tilt, segment=settings.segment)
            m = rigid.to_matrix4(a.rotation, a.translation) @ world
        crop = crop_face(local @ m[:3, :3].T + m[:3, 3], f, x1=settings.x1, y1=settings.y1, a=settings.a, b=settings.b)
        return m, crop, local

    def apply(self, context, plans):
        import numpy as np

        from . import bridge, scene

        settings = _settings(context)
        collection = bridge.facerecon_collection(context)
        made = []
        for obj, (m, crop, local) in plans:
            if settings.in_place:
                scene.replace_data(obj, bridge.new_mesh(obj.data.name, local[crop.kept], crop.faces))
                target = obj
                target[CANONICAL_MATRIX] = m.ravel().tolist()
            else:
                target = bridge.new_mesh_object(f"{obj.name}_face", crop.vertices, crop.faces, collection)
                bridge.set_world_matrix(target, bridge.world_matrix(obj) @ np.linalg.inv(m))  # over the source
                target[CANONICAL_MATRIX] = np.eye(4).ravel().tolist()
            if settings.decimate:
                scene.apply_decimate(target, settings.target_vertices)
            made.append(f"{target.name} ({len(target.data.vertices)} vertices)")
        self.report({"INFO"}, "Cropped: " + ", ".join(made))
        return {"FINISHED"}


def _cylinder_mesh(settings, segments=64):
    """The crop cylinder as a wireframe mesh in canonical coordinates."""
    import numpy as np

    from . import scene

    t = np.linspace(0.0, 2.0 * np.pi, segments, endpoint=False)
    x = settings.x1 + settings.a * np.cos(t)
    y = settings.y1 + settings.b * np.sin(t)
    lo, hi = _CYLINDER_DEPTH
    verts = np.r_[np.c_[x, y, np.full(segments, lo)], np.c_[x, y, np.full(segments, hi)]]
    ring = [(i, (i + 1) % segments) for i in range(segments)]
    edges = ring + [(i + segments, j + segments) for i, j in ring] + [(i, i + segments) for i in range(0, segments, 8)]
    return scene.edge_mesh(PREVIEW_NAME, verts, edges)


def show_cylinder(context):
    """Create or refresh the preview cylinder, in the canonical frame of the active aligned face
    (parented to it), or around the world origin when the active object is not aligned."""
    import numpy as np

    from . import bridge, scene

    settings = _settings(context)
    mesh = _cylinder_mesh(settings)
    preview = bpy.data.objects.get(PREVIEW_NAME)
    if preview is None:
        preview = scene.new_child(PREVIEW_NAME, mesh, None, np.eye(4), bridge.facerecon_collection(context),
                                  **{ROLE: "crop_cylinder"})
        preview.display_type = "WIRE"
        preview.hide_select = True
    else:
        scene.replace_data(preview, mesh)
    active = context.active_object
    m = canonical_matrix(active) if active is not None and active != preview else None
    scene.place_under(preview, active if m is not None else None, np.linalg.inv(m) if m is not None else np.eye(4))
    return preview


def toggle_cylinder(settings, context):
    if settings.show_cylinder:
        show_cylinder(context)
        return
    preview = bpy.data.objects.get(PREVIEW_NAME)
    if preview is not None:
        from . import bridge

        bridge.remove_object(preview)


class FACERECON_PT_align(panel.SubPanel, bpy.types.Panel):
    bl_idname = "FACERECON_PT_align"
    bl_label = "Align & Crop"

    def draw(self, context):
        layout = self.property_layout()
        settings = _settings(context)
        col = layout.column(heading="Align")
        col.prop(settings, "segment")
        col.prop(settings, "tilt")
        col.prop(settings, "apply_to_mesh")
        col.prop(settings, "add_plane")
        col.prop(settings, "add_profile")
        layout.operator(FACERECON_OT_align_face.bl_idname, icon="ORIENTATION_GIMBAL")
        if settings.last_object:
            box = layout.box()
            box.label(text=settings.last_object)
            box.label(text=f"Symmetry residual {settings.last_residual:.2f} mm, overlap {100 * settings.last_overlap:.0f}%",
                      icon="ERROR" if settings.last_high else "CHECKMARK")
        col = layout.column(heading="Crop")
        col.prop(settings, "x1")
        col.prop(settings, "y1")
        col.prop(settings, "a")
        col.prop(settings, "b")
        col.prop(settings, "show_cylinder")
        col.prop(settings, "decimate")
        row = col.row()
        row.enabled = settings.decimate
        row.prop(settings, "target_vertices")
        col.prop(settings, "in_place")
        layout.operator(FACERECON_OT_crop_face.bl_idname, icon="MOD_BOOLEAN")


classes = (FaceReconAlignSettings, FACERECON_OT_align_face, FACERECON_OT_crop_face, FACERECON_PT_align)


def register_properties():
    bpy.types.Scene.facerecon_align = PointerProperty(type=FaceReconAlignSettings)


def unregister_properties():
    del bpy.types.Scene.facerecon_align
